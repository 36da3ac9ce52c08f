"""What :meth:`drivers.base.Driver.read` returns: samples and link events, in stream order.

A :class:`Batch` holds the rows a read delivered and the link events that happened among them,
each placed by ``at`` (the number of the batch's rows that came before it), the pull-form of
pyserial's ``Protocol`` callbacks (``connection_lost`` / ``connection_made`` /
``data_received``).  A consumer that only wants samples takes ``batch.rows``; one that reacts
to the link walks :meth:`Batch.pieces` and meets every event exactly where it fell::

    for piece in driver.read(timeout=0.2).pieces():
        match piece:
            case np.ndarray():   ...  # samples
            case LinkLost():     ...  # the device vanished after the samples before it
            case LinkRestored(): ...
            case CrcErrors():    ...

Events
------
``LinkLost``       the link went down (serial read error/EOF, CAN bus-off, interface down,
                   adapter removed); ``reason`` names the condition.  Samples after it come
                   from a re-opened link.
``LinkRestored``   the link was re-opened (``reconnects`` so far).
``CrcErrors``      ``count`` frames/messages failed their CRC in the block just before.
``ClockWarning``   a new host-vs-device clock estimate beyond the driver's limit (real-time
                   devices only: a time-accelerated simulation or replay has no clock to hold
                   against host time).
``BusErrors``      CAN error frames and controller-state changes seen in the block just
                   before, counted by class (:data:`BUS_ERROR_CLASSES`).
``SampleGap``      the device counter jumped just before the row at ``at``: ``lost`` samples
                   are missing there (one gap of the driver's ``gaps`` counter).  Consumers
                   count these; nobody recounts gaps from ``seq``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from drivers.frames import SAMPLE_DTYPE

# CAN error classes, in the order they are reported (issue 17).
BUS_ERROR_CLASSES = ("bus_off", "error_passive", "error_warning", "arbitration_lost",
                     "other_errors")


@dataclass(frozen=True, kw_only=True)
class LinkEvent:
    """Base of every link event; ``at`` is the number of rows of its batch before it."""

    at: int = 0


@dataclass(frozen=True, kw_only=True)
class LinkLost(LinkEvent):
    """The link went down after the rows before it; ``reason`` names the condition."""

    reason: str


@dataclass(frozen=True, kw_only=True)
class LinkRestored(LinkEvent):
    """The link was re-opened; ``reconnects`` counts re-opens since the driver opened."""

    reconnects: int


@dataclass(frozen=True, kw_only=True)
class CrcErrors(LinkEvent):
    """``count`` frames (serial) or samples (CAN) failed their CRC in the block before."""

    count: int


@dataclass(frozen=True, kw_only=True)
class ClockWarning(LinkEvent):
    """A new clock estimate: the device runs ``drift_ppm`` off host time, beyond
    ``limit_ppm`` (the driver's ``drift_limit_ppm``)."""

    drift_ppm: float
    limit_ppm: float


@dataclass(frozen=True, kw_only=True)
class BusErrors(LinkEvent):
    """Counts per class of :data:`BUS_ERROR_CLASSES` (only non-zero classes are present)."""

    counts: dict[str, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


@dataclass(frozen=True, kw_only=True)
class SampleGap(LinkEvent):
    """``lost`` samples are missing before the row at ``at`` (the counter jumped by
    ``lost + 1``).  A device restart (a wide counter stepping back) is counted in the
    driver's ``gaps`` but has no SampleGap: the unwrapped sequence runs on without a jump."""

    lost: int


@dataclass(frozen=True)
class Batch:
    """Rows (``SAMPLE_DTYPE``) and the link events among them, in order of ``at``."""

    rows: np.ndarray = field(default_factory=lambda: np.zeros(0, SAMPLE_DTYPE))
    events: tuple[LinkEvent, ...] = ()

    def __len__(self) -> int:
        return int(self.rows.size)

    @property
    def size(self) -> int:
        """Number of rows (as ``ndarray.size``)."""
        return int(self.rows.size)

    def pieces(self) -> Iterator[np.ndarray | LinkEvent]:
        """Non-empty row slices and events, interleaved in stream order."""
        start = 0
        for ev in self.events:
            if ev.at > start:
                yield self.rows[start:ev.at]
                start = ev.at
            yield ev
        if start < self.rows.size:
            yield self.rows[start:]

