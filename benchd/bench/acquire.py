"""Acquisition: ``driver.read()`` -> ring buffer, and the link log in device time.

The ``acquire`` thread does nothing else: it never waits on disk, the database or a client.
A batch's link events (:mod:`drivers.link`) are placed in device time where they fell among
the rows: a lost link becomes an outage after the last sample before it; CRC errors, clock
warnings and CAN bus errors at the last sample before them; a :class:`SampleGap` at the
first sample after it (the sample that shows the jump).

:class:`RecorderFeed` is the recorder's side of it: it reads the recorder's ring cursor,
cuts what it read at outages, and hands :class:`~benchd.bench.handoff.Rows` (with the link
faults up to their end) and :class:`~benchd.bench.handoff.Outage` steps on, in order.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from benchd.bench.handoff import LinkFault, LinkState, Outage, Publisher, Rows, Stamped, Step
from benchd.settings import Settings
from drivers.base import DeviceError, Driver, DriverClosed
from drivers.link import (
    Batch,
    BusErrors,
    ClockWarning,
    CrcErrors,
    LinkLost,
    LinkRestored,
    SampleGap,
)
from drivers.ringbuffer import Reader, RingBuffer
from drivers.sim.control import SimControl


class LinkLog:
    """Outages and fault events of the link in device time: appended by the acquisition
    thread, taken by the recorder's feed (deque append/popleft are thread-safe)."""

    def __init__(self) -> None:
        self._faults: deque[Stamped] = deque()
        # Samples before an outage's boundary time belong before the outage.
        self._outages: deque[tuple[float, str]] = deque()

    def fault(self, t: float, event: LinkFault) -> None:
        self._faults.append(Stamped(t, event))

    def outage(self, t_boundary: float, detail: str) -> None:
        self._outages.append((t_boundary, detail))

    def next_outage(self) -> tuple[float, str] | None:
        return self._outages[0] if self._outages else None

    def pop_outage(self) -> str:
        return self._outages.popleft()[1]

    def faults_until(self, t_end: float) -> tuple[Stamped, ...]:
        out: list[Stamped] = []
        while self._faults and self._faults[0].t <= t_end:
            out.append(self._faults.popleft())
        return tuple(out)


class RecorderFeed:
    """The recorder's ring cursor and the link log, as steps in device-time order."""

    def __init__(self, reader: Reader, log: LinkLog) -> None:
        self._reader = reader
        self._log = log
        self._fed_t = -np.inf  # last device time handed on

    def next(self, timeout: float) -> list[Step]:
        log = self._log
        if not self._reader.wait(timeout=timeout):
            # Nothing unread: outages after the last sample handed on take effect now.
            out: list[Step] = []
            while (o := log.next_outage()) is not None and o[0] <= self._fed_t + 1e-6:
                out.append(Outage(log.pop_outage()))
            return out
        batch, lost = self._reader.read()
        steps: list[Step] = []
        while batch.size and (o := log.next_outage()) is not None:
            t_b = o[0]
            t = batch["t_device"]
            if t[-1] < t_b:
                break
            k = int(np.searchsorted(t, t_b, "left"))  # rows before the outage
            if k:
                steps.append(self._rows(batch[:k], lost))
                lost = 0
            steps.append(Outage(log.pop_outage()))
            batch = batch[k:]
        if batch.size:
            steps.append(self._rows(batch, lost))
        return steps

    def _rows(self, rows: np.ndarray, lost: int) -> Rows:
        t_end = float(rows["t_device"][-1])
        self._fed_t = t_end
        return Rows(rows, lost, self._log.faults_until(t_end))


class Acquisition:
    """The driver (opened here unless given), the ring buffer and the link log."""

    def __init__(self, settings: Settings, publisher: Publisher, link: LinkState,
                 stop: threading.Event, on_open: Callable[[], None],
                 driver: Driver | None = None) -> None:
        self.settings = settings
        self.url = settings.resolved_device_url
        self.driver = driver
        self.link = link
        self.log = LinkLog()
        self.sample_kind: str | None = None  # sample kind, reported by the driver once open
        self.sim: SimControl | None = None
        self.ring: RingBuffer | None = None
        self.feed: RecorderFeed | None = None
        self.live_reader: Reader | None = None
        self.samples = 0
        self.last_sample: np.ndarray | None = None
        self._publisher = publisher
        self._stop = stop
        self._on_open = on_open

    def run(self) -> None:
        """The acquire thread: open the driver (retrying while the device is absent, so the
        API answers without hardware), then read until stopped."""
        while not self._open():
            if self._stop.wait(2.0):
                return
        drv, ring = self.driver, self.ring
        assert drv is not None and ring is not None
        while not self._stop.is_set():
            try:
                batch = drv.read(timeout=0.2)
            except DriverClosed:
                return
            except DeviceError as err:  # the driver gave up on the link (no reconnect)
                if self.link.connected:
                    self._set_link(False, f"{type(err).__name__}: {err}")
                time.sleep(0.2)
                continue
            self.take(batch, ring)

    def _open(self) -> bool:
        if self.driver is None:
            from drivers.registry import open_driver

            try:
                self.driver = open_driver(self.url)
            except Exception as err:  # absent device, bad URL: say so, keep serving
                self._set_link(False, f"cannot open {self.url}: {type(err).__name__}: {err}")
                return False
        drv = self.driver
        self.sim = drv if isinstance(drv, SimControl) else None
        self.sample_kind = drv.sample_kind  # e.g. sim:// over CAN delivers increments
        ring = RingBuffer(max(1024, int(float(drv.rate_hz) * self.settings.ring_seconds)))
        self.feed = RecorderFeed(ring.reader("recorder"), self.log)
        self.live_reader = ring.reader("live")
        self.link.connected, self.link.error = drv.connected, ""
        self._on_open()
        self.ring = ring  # last: an arm needs the ring, and the recorder knows the device
        self._publisher.device(None)
        return True

    def take(self, batch: Batch, ring: RingBuffer) -> None:
        """Rows into the ring; each link event into the log at its device time."""
        for piece in batch.pieces():
            if isinstance(piece, np.ndarray):
                ring.write(piece)
                self.samples += int(piece.size)
                self.last_sample = piece[-1]
                continue
            last = self.last_sample
            t = -np.inf if last is None else float(last["t_device"])
            match piece:
                case LinkLost(reason=reason):
                    self._set_link(False, reason)
                case LinkRestored():
                    self._set_link(True, "")
                case SampleGap(at=at):
                    # Stamped with the sample after the jump: the one that shows it.
                    if at < batch.size:
                        t = float(batch.rows["t_device"][at])
                    self.log.fault(t, piece)
                case CrcErrors() | ClockWarning() | BusErrors():
                    self.log.fault(t, piece)

    def _set_link(self, up: bool, error: str) -> None:
        self.link.connected, self.link.error = up, error
        self._publisher.device(error or None)
        if not up and self.ring is not None:
            # In band: the dataset ends after the last sample acquired before the outage,
            # once the recorder has recorded it (not at whatever it had processed so far).
            last = self.last_sample
            t_b = -np.inf if last is None else float(last["t_device"]) + 1e-9
            self.log.outage(t_b, f"device lost: {error}")

    def close_driver(self) -> None:
        if self.driver is not None:
            self.driver.close()

    def close_ring(self) -> None:
        """After every reader's thread has stopped."""
        if self.ring is not None:
            self.ring.close()
