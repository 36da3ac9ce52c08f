"""CAN error frames counted by class (issue 17): Linux socketcan's error classes
(``linux/can/error.h``) as python-can delivers them, in ``arbitration_id`` (the class bits)
and ``data[1]`` (the controller status of class CRTL)."""

from __future__ import annotations

from typing import Any

from drivers.can_codec import CanCounters
from drivers.link import BusErrors

CAN_ERR_LOSTARB = 0x02
CAN_ERR_CRTL = 0x04
CAN_ERR_BUSOFF = 0x40
CAN_ERR_CRTL_WARNING = 0x04 | 0x08  # RX / TX error counter reached the warning level
CAN_ERR_CRTL_PASSIVE = 0x10 | 0x20  # RX / TX error-passive


def error_classes(m: Any) -> list[str]:
    """The classes of :data:`~drivers.link.BUS_ERROR_CLASSES` an error frame carries."""
    i = m.arbitration_id
    ctrl = m.data[1] if (i & CAN_ERR_CRTL) and len(m.data) > 1 else 0
    out = []
    if i & CAN_ERR_BUSOFF:
        out.append("bus_off")
    if ctrl & CAN_ERR_CRTL_PASSIVE:
        out.append("error_passive")
    if ctrl & CAN_ERR_CRTL_WARNING:
        out.append("error_warning")
    if i & CAN_ERR_LOSTARB:
        out.append("arbitration_lost")
    return out or ["other_errors"]


def is_bus_off(m: Any) -> bool:
    return bool(m.is_error_frame and m.arbitration_id & CAN_ERR_BUSOFF)


class ErrorTally:
    """Error frames of one decoded stretch: :meth:`add` each, then :meth:`event`."""

    def __init__(self, counters: CanCounters) -> None:
        self.counters = counters
        self.counts: dict[str, int] = {}

    def add(self, m: Any) -> None:
        self.counters.error_frames += 1
        for name in error_classes(m):
            self.counts[name] = self.counts.get(name, 0) + 1

    def event(self) -> list[BusErrors]:
        """The classes counted into the counters, as one event (none if no error frame)."""
        if not self.counts:
            return []
        self.counters.add_bus_errors(self.counts)
        return [BusErrors(counts=self.counts)]
