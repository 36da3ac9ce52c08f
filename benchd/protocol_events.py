"""The dataset protocol's vocabulary (:mod:`benchd.protocol`): its states, the events it is
fed, the transitions it makes.

States (contract)
-----------------
``armed``       declared for plate P, waiting for the technician's "locked".
``plate_start`` recording; waiting for ``min_rest_s`` of device-time stillness.
``ready``       start rest satisfied: "unlock and move".
``motion``      recording the move (from "unlocked" to "locked").
``plate_stop``  technician declared re-locked; waiting for ``min_rest_s`` of stillness again.
``complete``    sealed (terminal).
``aborted``     technician abort (terminal).
``rejected``    a rule broke; ``reason`` says which (terminal).
``interrupted`` device lost or daemon stopped (terminal).
``static``      a static noise run (dataset kind ``static``): recording, locked and still,
                until the technician's "stop" or the set duration (``duration_s``).

Recording (samples go to the dataset's file) is on in ``plate_start``, ``ready``, ``motion``,
``plate_stop`` and ``static``: it starts at the "locked" that leaves ``armed`` and stops at
the transition into any terminal state.

Events:

``locked`` / ``unlocked`` / ``abort`` / ``stop``  technician actions (:class:`Action`);
``still`` / ``moving``                 stillness verdicts (:class:`Stillness`);
``faults``                             device fault counts since the last report (:class:`Faults`);
``device_lost``                        the device disappeared (:class:`DeviceLost`);
``daemon_stop``                        the daemon is shutting down (:class:`DaemonStop`);
``tick``                               device time advanced (:class:`Tick`).

Each is a small frozen value with an ``event_name`` (one of :data:`EVENT_NAMES`); a
:class:`Transition` is one state change, as stored and streamed; :class:`NotAllowed` is the
refusal of an event the current state does not take (nothing changed).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, field
from typing import Any

from benchd.errors import BenchdError

ARMED = "armed"
PLATE_START = "plate_start"
READY = "ready"
MOTION = "motion"
PLATE_STOP = "plate_stop"
COMPLETE = "complete"
ABORTED = "aborted"
REJECTED = "rejected"
INTERRUPTED = "interrupted"
STATIC = "static"

STATES = (ARMED, PLATE_START, READY, MOTION, PLATE_STOP, COMPLETE, ABORTED, REJECTED, INTERRUPTED,
          STATIC)
TERMINAL_STATES = frozenset({COMPLETE, ABORTED, REJECTED, INTERRUPTED})
RECORDING_STATES = frozenset({PLATE_START, READY, MOTION, PLATE_STOP, STATIC})
ACTIVE_STATES = frozenset({ARMED}) | RECORDING_STATES

DATASET_KINDS = ("plate", "static")

ACTIONS = ("locked", "unlocked", "abort", "stop")
EVENT_NAMES = ACTIONS + ("still", "moving", "faults", "device_lost", "daemon_stop", "tick")


class NotAllowed(BenchdError):
    """An event not allowed in the current state; nothing was changed (the API answers 409)."""

    def __init__(self, state: str, event: str, allowed: tuple[str, ...]) -> None:
        self.state = state
        self.event = event
        self.allowed = allowed
        allowed_txt = ", ".join(allowed) if allowed else "none"
        super().__init__(
            f"{event!r} is not allowed in state {state!r}; allowed actions: {allowed_txt}"
        )


@dataclass(frozen=True)
class Action:
    """A technician action: ``locked``, ``unlocked`` or ``abort``."""

    action: str
    actor: str = "technician"
    t: float | None = None  # device time if known; else the last device time seen

    @property
    def event_name(self) -> str:
        if self.action not in ACTIONS:
            raise ValueError(f"action must be one of {ACTIONS}, got {self.action!r}")
        return self.action


@dataclass(frozen=True)
class Stillness:
    """A stillness verdict at device time ``t``; ``still_for`` is the length of the current
    still run (0 when moving)."""

    t: float
    still: bool
    still_for: float = 0.0

    @property
    def verdict(self) -> str:
        """``still`` or ``moving``: the verdict in words, and the event's name."""
        return "still" if self.still else "moving"

    @property
    def event_name(self) -> str:
        return self.verdict


@dataclass(frozen=True)
class Faults:
    """Device faults counted since the previous report."""

    t: float
    gaps: int = 0
    crc_errors: int = 0
    invalid: int = 0
    clock_drift_ppm: float | None = None  # measured device-vs-host clock drift, if known
    bus_errors: int = 0  # CAN error frames (bus-off excepted)
    event_name: str = field(default="faults", init=False)

    def __post_init__(self) -> None:
        for key in ("gaps", "crc_errors", "invalid", "bus_errors"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, numbers.Integral) or v < 0:
                raise ValueError(f"faults.{key} must be an integer >= 0, got {v!r}")
            object.__setattr__(self, key, int(v))  # numpy counts become plain ints
        d = self.clock_drift_ppm
        if d is not None:
            if isinstance(d, bool) or not isinstance(d, numbers.Real) or not math.isfinite(d):
                raise ValueError(f"faults.clock_drift_ppm must be a finite number, got {d!r}")
            object.__setattr__(self, "clock_drift_ppm", float(d))


@dataclass(frozen=True)
class DeviceLost:
    t: float | None = None
    detail: str = "device lost"
    event_name: str = field(default="device_lost", init=False)


@dataclass(frozen=True)
class DaemonStop:
    t: float | None = None
    detail: str = "daemon stopped"
    event_name: str = field(default="daemon_stop", init=False)


@dataclass(frozen=True)
class Tick:
    t: float
    event_name: str = field(default="tick", init=False)


Event = Action | Stillness | Faults | DeviceLost | DaemonStop | Tick


@dataclass(frozen=True)
class Transition:
    """One state change, as stored and streamed."""

    device_t: float | None
    host_t: float
    from_state: str
    to_state: str
    reason: str
    actor: str

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)
