"""The one driver interface: ``Driver.read(timeout) -> Batch`` (rows and link events).

Shaped like python-can's ``BusABC``: the base class owns the timeout loop, the sequence
accounting (unwrapped ``seq``, ``t_device``, gaps/lost/duplicates/invalid), the host-vs-device
clock check and the receive-thread plumbing; a backend implements ``_read_internal`` (decode
whatever is available within a timeout, as a list of row blocks and link events in stream
order) and, if it has a receive thread, pushes raw items with :meth:`Driver._push` from
``_receive_step``.  :class:`drivers.link.Batch` carries the rows and the events
(:mod:`drivers.link`: link lost/restored, CRC errors, clock warnings, CAN bus errors, sample
gaps), each placed among the rows where it happened, so a consumer never reconstructs events
from counters.

Errors: everything a driver raises is a :class:`DriverError`; an exception in a receive thread
is stored and re-raised from :meth:`Driver.read` (``from`` the original), never swallowed
(python-can's Notifier swallowed them, issues #1039/#1865).

Time base: device time, ``t_device = (seq - first seq) / rate_hz``.  Host time only resolves
wraps of short counters across outages and is checked against device time: a unit whose sync
runs at 962 Hz instead of the configured 1000 Hz shows ``drift_ppm`` of about -38000 and sets
``drift_flag``.
"""

from __future__ import annotations

import collections
import math
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from drivers.clock_check import ClockCheck
from drivers.frames import SAMPLE_DTYPE, CodecCounters, DriverCounters, SequenceTracker
from drivers.link import (
    Batch,
    ClockWarning,
    CrcErrors,
    LinkEvent,
    LinkLost,
    LinkRestored,
    SampleGap,
)

Piece = np.ndarray | LinkEvent  # what a backend's _read_internal returns, in stream order


def decoded(rows: np.ndarray, crc_before: int, crc_after: int) -> list[Piece]:
    """A decoded block as pieces: its rows, then the CRC errors found in it (if any)."""
    out: list[Piece] = [rows] if rows.size else []
    if crc_after > crc_before:
        out.append(CrcErrors(count=crc_after - crc_before))
    return out


class DriverError(Exception):
    """Base of every error a driver raises."""


class DriverClosed(DriverError):
    """``read`` on a closed driver."""


class DeviceError(DriverError):
    """The device or its link failed (open, read, bus error); raised ``from`` the cause."""


class ReceiveThreadError(DeviceError):
    """The receive thread died; the original exception is ``__cause__``."""


_WAKE = object()  # queue sentinel: close() wakes a blocked read()


class Driver(ABC):
    """A source of IMU samples.

    Parameters
    ----------
    url : the URL it was opened with (for messages and ``benchd`` status).
    rate_hz : configured device sample rate; device time is derived from it.
    counter_bits : width of the device sample counter (8 for KVH, 32 for fogq).
    speed : host-time acceleration of a simulated or replayed device (1 for hardware);
        host time runs ``speed`` times faster than device time.
    drift_limit_ppm : ``drift_flag`` is set when |drift_ppm| exceeds it.
    clock_window_s, clock_span_s : host-time window of the clock check's minimum filter and
        the span it needs before it reports ``drift_ppm``.
    Attributes
    ----------
    sample_kind : solver sample kind of ``gyro``/``accel``: "rate" (rad/s, m/s^2) or "increment"
        (rad, m/s over each sample interval); set by the backend from its format.
    realtime : the device runs on its own clock (``speed`` 1): only then is its clock held
        against host time and :class:`~drivers.link.ClockWarning` events emitted.
    """

    sample_kind: str = "rate"

    def __init__(
        self,
        url: str,
        *,
        rate_hz: float,
        counter_bits: int,
        speed: float = 1.0,
        drift_limit_ppm: float = 500.0,
        use_host_time: bool = True,
        clock_window_s: float = 1.0,
        clock_span_s: float = 4.0,
    ) -> None:
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"{url}: speed must be a positive number, got {speed!r}")
        self.url = url
        self.rate_hz = float(rate_hz)
        self.speed = float(speed)
        self.drift_limit_ppm = float(drift_limit_ppm)
        self._tracker = SequenceTracker(counter_bits, rate_hz)
        self._use_host_time = use_host_time
        self._clock = ClockCheck(self.rate_hz * self.speed, clock_window_s, clock_span_s)
        self._seq = DriverCounters()
        self._reconnects = 0
        self._closed = False
        self._close_lock = threading.Lock()
        self._error: BaseException | None = None
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._vlast: float | None = None  # virtual clock of the last row (device s)
        self._vraw = 0
        self._outage = False
        self._offsets: collections.deque[tuple[float, float]] = collections.deque()
        self._drift: float | None = None  # clock estimate, updated when a window closes
        self._drift_new = False

    # ---- backend hooks ---------------------------------------------------------------
    @abstractmethod
    def _read_internal(self, timeout: float | None) -> Sequence[Piece] | None:
        """What arrived within ``timeout`` seconds (None: wait for data), in stream order:
        codec rows (raw counter in ``seq``, ``t_host`` filled) and link events (their ``at``
        is filled in by :meth:`read`); None or empty on timeout."""

    @abstractmethod
    def _codec_counters(self) -> CodecCounters:
        """Byte/frame counters of every codec this driver used (summed over reconnects)."""

    def _close_internal(self) -> None:
        """Release the device; called once, after every receive thread has been joined."""
        return None

    @property
    def realtime(self) -> bool:
        return self.speed == 1.0

    @property
    def connected(self) -> bool:
        return not self._closed

    @property
    def exhausted(self) -> bool:
        """True when no sample will ever come again (end of a replayed file)."""
        return False

    # ---- receive thread ----------------------------------------------------------------
    def _start_receiver(self, step: Callable[[], None], name: str) -> None:
        """Run ``step()`` repeatedly in a thread until close(); an exception ends the thread
        and is stored for read() to re-raise."""

        def loop() -> None:
            try:
                while not self._stop.is_set():
                    step()
            except BaseException as err:  # noqa: BLE001 - stored and re-raised by read()
                self._error = err
                self._queue.put(_WAKE)

        t = threading.Thread(target=loop, name=f"{name}:{self.url}", daemon=True)
        self._threads.append(t)
        t.start()

    def _push(self, item: Any) -> None:
        self._queue.put(item)

    def _take(self, timeout: float | None) -> list[Any]:
        """Everything queued: waits up to ``timeout`` for the first item, then drains."""
        items: list[Any] = []
        try:
            first = self._queue.get(timeout=timeout) if timeout != 0 else self._queue.get_nowait()
        except queue.Empty:
            return items
        if first is not _WAKE:
            items.append(first)
        while True:
            try:
                it = self._queue.get_nowait()
            except queue.Empty:
                return items
            if it is not _WAKE:
                items.append(it)

    def _raise_stored(self) -> None:
        err = self._error
        if err is not None:
            if isinstance(err, DriverError):
                raise err
            raise ReceiveThreadError(f"{self.url}: receive thread failed: {err!r}") from err

    # ---- the template method -------------------------------------------------------------
    def read(self, timeout: float | None = None) -> Batch:
        """Samples and link events received so far (possibly none).  Waits up to ``timeout``
        seconds for at least one sample or event (None: until one arrives or the driver is
        closed).  A timeout returns an empty batch; a device or receive-thread failure
        raises DriverError."""
        if self._closed:
            raise DriverClosed(f"{self.url}: driver is closed")
        deadline = None if timeout is None else time.monotonic() + max(0.0, timeout)
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            pieces = self._read_internal(left)
            if pieces:
                batch = self._assemble(pieces)
                if batch.rows.size or batch.events:
                    return batch
            if self._closed or self.exhausted:
                return Batch()
            self._raise_stored()
            if deadline is not None and time.monotonic() >= deadline:
                return Batch()

    def _assemble(self, pieces: Sequence[Piece]) -> Batch:
        """Account the row blocks in order and place each event after the rows before it."""
        blocks: list[np.ndarray] = []
        events: list[LinkEvent] = []
        n = 0
        for p in pieces:
            if isinstance(p, LinkEvent):
                if isinstance(p, LinkLost | LinkRestored):
                    self._mark_outage()
                events.append(replace(p, at=n))
            elif p.size:
                out, gaps = self._account(p)
                if out.size:
                    events.extend(replace(g, at=n + g.at) for g in gaps)
                    blocks.append(out)
                    n += int(out.size)
                    warning = self._clock_warning()
                    if warning is not None:
                        events.append(replace(warning, at=n))
        if not blocks:
            rows = np.zeros(0, SAMPLE_DTYPE)
        else:
            rows = blocks[0] if len(blocks) == 1 else np.concatenate(blocks)
        return Batch(rows, tuple(events))

    def _mark_outage(self) -> None:
        """The link was down (a LinkLost/LinkRestored piece): the next block's counter step
        is resolved against host time, since samples may have been missed by whole counter
        wraps."""
        self._outage = True

    def _wrap_times(self, rows: np.ndarray) -> np.ndarray:
        """Times (device seconds) handed to the tracker to resolve counter wraps.

        On a live link samples are only lost a few at a time (corrupt frames, dropped
        messages), so between outages the times follow the counter exactly (a "virtual
        clock") and never add a wrap, however late a block arrives on a loaded host.
        Across an outage the first sample after it gets its real time, back-dated from its
        block's receive time by the counter steps that follow it (a backlog read at once
        then carries the time it was produced), minus the virtual clock's offset from host
        time (minimum over the last seconds before the outage: the least-delayed arrival).
        """
        m = self._tracker.modulus
        r = self.rate_hz
        raw = rows["seq"]
        restart = self._vlast is None or self._outage
        steps = np.empty(raw.size, np.int64)  # np.diff(raw, prepend=...) % m, in fewer steps
        steps[0] = 0 if restart else raw[0] - self._vraw
        np.subtract(raw[1:], raw[:-1], out=steps[1:])
        steps %= m
        cs = np.cumsum(steps)
        t_end = float(rows["t_host"][-1]) * self.speed
        if self._vlast is not None and not restart:
            v0 = self._vlast
        elif self._vlast is None:
            v0 = t_end - cs[-1] / r
        else:
            off = min((o for _, o in self._offsets), default=0.0)
            # Errors are lopsided (a sample arrives late, hardly before it was made): a
            # quarter wrap earlier makes the tracker, which rounds to the nearest wrap,
            # accept -1/4 .. +3/4 wrap of error instead of +-1/2.
            v0 = t_end - cs[-1] / r - off - min(64, m // 4) / r
            self._offsets.clear()
        v = v0 + cs / r
        self._outage = False
        # Back-dated real time minus virtual time is the same for every row of a block.
        t_host = t_end / self.speed
        self._offsets.append((t_host, t_end - float(v[-1])))
        while self._offsets[0][0] < t_host - 2.0:
            self._offsets.popleft()
        self._vlast, self._vraw = float(v[-1]), int(raw[-1])
        return v

    def _account(self, rows: np.ndarray) -> tuple[np.ndarray, list[SampleGap]]:
        """The kept rows (unwrapped ``seq``, ``t_device``) and a :class:`SampleGap` for each
        counter jump, ``at`` the index of the kept row after it."""
        tr = self._tracker
        g, lo, d = tr.gaps, tr.lost, tr.duplicates
        if not self._use_host_time:
            seq, keep = tr.update(rows["seq"])
        elif self._vlast is None or self._outage:
            seq, keep = tr.update(rows["seq"], self._wrap_times(rows))
        else:
            # Between outages the times follow the counter exactly: no wrap to resolve.
            seq, keep = tr.update(rows["seq"], None, last_t=self._wrap_times(rows)[-1])
        out = rows[keep]
        out["seq"] = seq[keep]
        out["t_device"] = tr.device_time(out["seq"])
        where, lost = tr.jumps
        gaps: list[SampleGap] = []
        if where.size:  # a jump is always at a kept sample: its index among the kept ones
            at = np.cumsum(keep)[where] - 1
            gaps = [SampleGap(at=int(i), lost=int(k)) for i, k in zip(at, lost, strict=True)]
        c = self._seq
        c.gaps += tr.gaps - g
        c.lost += tr.lost - lo
        c.duplicates += tr.duplicates - d
        c.invalid += int(np.count_nonzero(~out["valid"]))
        if self._use_host_time and self._clock.update(out["t_host"], out["seq"]):
            s = self._clock.slope()
            self._drift = None if s is None else -s * 1e6
            self._drift_new = True
        return out, gaps

    def _clock_warning(self) -> ClockWarning | None:
        """A warning for a new clock estimate beyond the limit (real-time devices only)."""
        if not self._drift_new:
            return None
        self._drift_new = False
        d = self._drift
        if d is None or not self.realtime or abs(d) <= self.drift_limit_ppm:
            return None
        return ClockWarning(drift_ppm=d, limit_ppm=self.drift_limit_ppm)

    # ---- status ------------------------------------------------------------------------
    @property
    def counters(self) -> DriverCounters:
        """A snapshot of the counters."""
        c = DriverCounters(**self._seq.as_dict())
        c.add_codec(self._codec_counters())
        c.reconnects = self._reconnects
        return c

    @property
    def drift_ppm(self) -> float | None:
        """(measured / configured rate - 1) * 1e6, None until a few seconds were seen."""
        return self._drift

    @property
    def measured_rate_hz(self) -> float | None:
        """Device sample rate measured against host time (device seconds)."""
        d = self.drift_ppm
        return None if d is None else self.rate_hz * (1.0 + d * 1e-6)

    @property
    def drift_flag(self) -> bool:
        d = self.drift_ppm
        return d is not None and abs(d) > self.drift_limit_ppm

    def message_counters(self) -> dict[str, int] | None:
        """Message-level accounting of a message-based link (CAN: incomplete samples,
        repeated parts, error frames by class); None for a byte stream."""
        return None

    def status(self) -> dict[str, Any]:
        return {
            "url": self.url,
            "connected": self.connected,
            "rate_hz": self.rate_hz,
            "measured_rate_hz": self.measured_rate_hz,
            "drift_ppm": self.drift_ppm,
            "drift_flag": self.drift_flag,
            "counters": self.counters.as_dict(),
        }

    # ---- lifetime ----------------------------------------------------------------------
    def close(self) -> None:
        """Stop and join every thread this driver started, then release the device.
        Idempotent; a read() blocked in another thread returns empty."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
        self._stop.set()
        self._wake_receiver()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join()
        self._queue.put(_WAKE)
        self._close_internal()

    def _wake_receiver(self) -> None:
        """Interrupt a receive thread blocked in I/O (e.g. pyserial cancel_read)."""
        return None

    def __enter__(self) -> Driver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.url!r})"
