"""Simulated IMU devices that the real drivers read: a serial device behind a pty pair and a
CAN device on python-can's virtual bus.

Both are driven by :class:`drivers.sim.imu.SimulatedImu` (the operator's actions are
forwarded: ``sit``, ``start_motion``, ``move_now``) and emit samples on a wall clock that runs
``speed`` times faster than device time; device time (the counter) is unaffected.  A device
can run off its nominal rate (``rate_error_ppm``, e.g. a KVH whose sync ran at 962 Hz) and
inject faults (:class:`Faults`); it records, per sample, exactly what it did (:class:`Record`)
so tests can account for every counter exactly.

The serial device keeps a stable path (a symlink to the current pty slave) so a driver can
reopen it after a simulated disconnect, which closes the pty and removes the link.  It writes
whole frames only and blocks (flow control) when nobody reads, so no byte is silently lost;
before a disconnect it waits until the reader has drained what was written.
"""

from __future__ import annotations

import collections
import fcntl
import os
import select
import sys
import tempfile
import termios
import threading
import time
import tty
from dataclasses import dataclass
from typing import Any

import numpy as np

from drivers.codecs import make_codec
from drivers.sim.imu import SimulatedImu

SENT, LOST, CORRUPT, DOWN, INCOMPLETE = 0, 1, 2, 3, 4
FATES = ("sent", "lost", "corrupt", "down", "incomplete")


@dataclass(frozen=True)
class Faults:
    """Fault injection, probabilities per sample (at most one fate per sample).

    lose          sample not sent (its counter is skipped)
    flip          one byte after the sync word XORed with a random non-zero value (serial);
                  one data bit flipped outside the counter (CAN) -> a CRC error
    drop_byte     one payload byte (after the sync word, before the CRC) removed (serial)
                  -> a CRC error
    duplicate     sample sent twice
    invalid       a valid bit cleared in the status word (delivered, flagged invalid)
    garbage       1..garbage_max random bytes (never the sync's first byte) before the frame
    drop_message  one of the sample's CAN messages not sent -> sample incomplete
    dup_message   one of the sample's CAN messages sent twice (the sample is still complete)
    jitter        emission time jitter, uniform in [0, jitter) sample periods (< 1)
    disconnects   (device time [s], duration [s]) of each disconnect (serial only)
    bus_errors    (sample index k, class bits, controller byte) of CAN error frames sent
                  right after sample k (CAN only; socketcan error classes, e.g. 0x40
                  bus-off, 0x04 controller with byte 0x10 error-passive)
    """

    lose: float = 0.0
    flip: float = 0.0
    drop_byte: float = 0.0
    duplicate: float = 0.0
    invalid: float = 0.0
    garbage: float = 0.0
    garbage_max: int = 16
    drop_message: float = 0.0
    dup_message: float = 0.0
    jitter: float = 0.0
    disconnects: tuple[tuple[float, float], ...] = ()
    bus_errors: tuple[tuple[int, int, int], ...] = ()

    def __post_init__(self) -> None:
        for name in ("lose", "flip", "drop_byte", "duplicate", "invalid", "garbage",
                     "drop_message", "dup_message"):
            p = getattr(self, name)
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"Faults.{name} must be a probability in [0, 1], got {p!r}")
        if not 0.0 <= self.jitter < 1.0:
            raise ValueError(f"Faults.jitter must be in [0, 1) sample periods, got {self.jitter}")
        if self.garbage_max < 1:
            raise ValueError("Faults.garbage_max must be >= 1")


class Record:
    """What the device did, per sample index (0-based, in emission order): ``fate`` (one of
    FATES), ``duplicated``, ``invalid`` (status bit cleared), ``garbage`` (bytes before it).

    Kept in bounded memory: fates as runs (start index, code) and the flags as the sparse
    indices where they are set, so a device emitting without faults holds a constant few
    hundred bytes however long it runs (``benchd serve`` on the simulated bench runs for
    days); memory grows only with the number of injected faults.  The per-sample arrays are
    rebuilt on demand (tests, the soak's final accounting).  Thread-safe: the emission
    thread adds while a test reads.
    """

    _COLUMNS = {"fate": np.int8, "duplicated": bool, "invalid": bool, "garbage": np.int64}

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.n = 0  # samples recorded
        self._run_start: list[int] = []  # fate runs: [start, next start) has _run_code
        self._run_code: list[int] = []
        self._sparse: dict[str, list[np.ndarray]] = {"duplicated": [], "invalid": []}
        self._garbage_at: list[np.ndarray] = []
        self._garbage_n: list[np.ndarray] = []
        self._counts = np.zeros(len(FATES), np.int64)
        self._dup_sent = 0
        self._invalid_sent = 0
        self._garbage_total = 0
        self.junk_bytes = 0  # bytes written that belong to no valid frame (garbage, corrupt)
        self.dup_messages = 0
        self.disconnects = 0
        self.error_frames = 0  # CAN error frames sent (Faults.bus_errors)
        self.undrained_bytes = 0  # bytes still unread when a disconnect closed the pty
        # (host monotonic time a write completed, samples emitted through it): when the data
        # really left the device.  A loaded host can make the device itself late; a test of
        # the driver's clock check compares with this, not with the nominal schedule.
        self.written: collections.deque[tuple[float, int]] = collections.deque(maxlen=8192)

    def add(self, fate: np.ndarray, dup: np.ndarray, invalid: np.ndarray,
            garbage: np.ndarray) -> None:
        fate = np.asarray(fate, np.int8).ravel()
        n = int(fate.size)
        if n == 0:
            return
        dup = np.broadcast_to(np.asarray(dup, bool), (n,))
        invalid = np.broadcast_to(np.asarray(invalid, bool), (n,))
        garbage = np.broadcast_to(np.asarray(garbage, np.int64), (n,))
        with self._lock:
            k0 = self.n
            change = np.flatnonzero(np.diff(fate)) + 1
            starts = np.concatenate(([0], change))
            for s in starts:
                code = int(fate[s])
                if self._run_code and self._run_code[-1] == code:
                    continue  # the previous run goes on
                self._run_start.append(k0 + int(s))
                self._run_code.append(code)
            self._counts += np.bincount(fate, minlength=len(FATES))[: len(FATES)]
            sent = fate == SENT
            for name, flags in (("duplicated", dup), ("invalid", invalid)):
                idx = np.flatnonzero(flags)
                if idx.size:
                    self._sparse[name].append(idx + k0)
            self._dup_sent += int(np.count_nonzero(dup & sent))
            self._invalid_sent += int(np.count_nonzero(invalid & sent))
            gi = np.flatnonzero(garbage)
            if gi.size:
                self._garbage_at.append(gi + k0)
                self._garbage_n.append(garbage[gi].copy())
                self._garbage_total += int(garbage[gi].sum())
            self.n = k0 + n

    def add_down(self, n: int) -> None:
        z = np.zeros(n, bool)
        self.add(np.full(n, DOWN), z, z, np.zeros(n, np.int64))

    def column(self, name: str) -> np.ndarray:
        with self._lock:
            n = self.n
            if name == "fate":
                out = np.zeros(n, np.int8)
                bounds = [*self._run_start[1:], n]
                for s, e, c in zip(self._run_start, bounds, self._run_code, strict=True):
                    out[s:e] = c
                return out
            if name == "garbage":
                out = np.zeros(n, np.int64)
                for i, v in zip(self._garbage_at, self._garbage_n, strict=True):
                    out[i] = v
                return out
            if name not in self._sparse:
                raise KeyError(f"Record has no column {name!r}; columns {list(self._COLUMNS)}")
            out = np.zeros(n, bool)
            for i in self._sparse[name]:
                out[i] = True
            return out

    def nbytes(self) -> int:
        """Memory the record holds (its runs and sparse indices), for the soak."""
        with self._lock:
            arrays = [*self._garbage_at, *self._garbage_n,
                      *(a for v in self._sparse.values() for a in v)]
            return (sum(a.nbytes + 112 for a in arrays)
                    + 2 * 36 * len(self._run_start))

    fate = property(lambda self: self.column("fate"))
    duplicated = property(lambda self: self.column("duplicated"))
    invalid = property(lambda self: self.column("invalid"))
    garbage = property(lambda self: self.column("garbage"))

    def summary(self) -> dict[str, int]:
        with self._lock:
            return {
                "samples": int(self.n),
                **{name: int(self._counts[code]) for code, name in enumerate(FATES)},
                "duplicated": int(sum(a.size for a in self._sparse["duplicated"])),
                "invalid_sent": int(self._invalid_sent),
                "garbage_bytes": int(self._garbage_total),
                "junk_bytes": self.junk_bytes,
                "dup_messages": self.dup_messages,
                "disconnects": self.disconnects,
            }


class _PacedDevice:
    """The emission clock, the IMU and fault decisions shared by the serial and CAN devices."""

    status_ok = 0x77

    def __init__(
        self,
        *,
        rate_hz: float = 1000.0,
        speed: float = 1.0,
        kind: str = "rate",
        plan: str = "standard",
        seed: int = 0,
        faults: Faults | None = None,
        rate_error_ppm: float = 0.0,
        duration_s: float | None = None,
        tick_s: float = 0.002,
        temperature: float = 40.0,
        imu: Any = None,
    ) -> None:
        if not (rate_hz > 0 and speed > 0):
            raise ValueError(f"rate_hz and speed must be > 0, got {rate_hz!r}, {speed!r}")
        self.rate_hz = float(rate_hz)
        self.speed = float(speed)
        self.true_rate_hz = self.rate_hz * (1.0 + rate_error_ppm * 1e-6)
        self.faults = faults or Faults()
        self._f = self.faults  # the faults of the batch being emitted (read once per batch)
        # Fault decisions and the emitted frontier change together under this lock, so a
        # fault scheduled "from now" (schedule_disconnect, inject, finish_after) is never
        # placed behind samples the emission thread has already decided.
        self._decide = threading.Lock()
        self._frontier = 0  # first sample index not yet decided by the emission thread
        self.duration_s = duration_s
        self.n_total = None if duration_s is None else int(round(duration_s * self.rate_hz))
        self.tick_s = tick_s
        self.temperature = temperature
        self.imu = imu if imu is not None else SimulatedImu(
            kind=kind, rate_hz=rate_hz, seed=seed, plan=plan, temperature_c=temperature
        )
        self.record = Record()
        self._rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xFA17]))
        self._lock = threading.Lock()  # the IMU is used by the emitter and the operator
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._k = 0  # next sample index
        self._t0 = 0.0
        self.finished = threading.Event()  # set when duration_s of device time was emitted

    # ---- operator (forwarded to the IMU) -------------------------------------------------
    def sit(self, plate: str) -> None:
        with self._lock:
            self.imu.sit(plate)

    def start_motion(self, motion: Any = None) -> str:
        with self._lock:
            return self.imu.start_motion(motion)

    def move_now(self) -> str:
        with self._lock:
            return self.imu.move_now()

    @property
    def moving(self) -> bool:
        with self._lock:
            return bool(self.imu.moving)

    @property
    def plate(self) -> str:
        return self.imu.plate

    @property
    def device_time(self) -> float:
        return self._k / self.rate_hz

    def expected_next(self) -> tuple[str, str]:
        return self.imu.expected_next()

    # ---- fault control (atomic with respect to the emission thread) ------------------------
    def inject(self, **changes: Any) -> Faults:
        """Change fault settings (fields of :class:`Faults`); they apply from the next
        batch the emission thread decides, never half-way through one."""
        import dataclasses

        with self._decide:
            self.faults = dataclasses.replace(self.faults, **changes)
            return self.faults

    def schedule_disconnect(self, after_s: float, duration_s: float) -> tuple[int, int]:
        """Pull the cable ``after_s`` device seconds after the last sample the device has
        decided (so never in its past, however late the caller runs); returns the sample
        index range [a, b) produced while it is out."""
        import dataclasses

        with self._decide:
            a = self._frontier + max(1, int(round(after_s * self.rate_hz)))
            b = a + max(1, int(round(duration_s * self.rate_hz)))
            self.faults = dataclasses.replace(
                self.faults, disconnects=((a / self.rate_hz, duration_s),))
            return a, b

    def schedule_bus_errors(self, after_s: float, frames: list[tuple[int, int]]) -> int:
        """Send CAN error frames ``(class bits, controller byte)`` right after the sample
        ``after_s`` device seconds past the decided frontier; returns that sample's index."""
        import dataclasses

        with self._decide:
            k = self._frontier + max(1, int(round(after_s * self.rate_hz)))
            self.faults = dataclasses.replace(
                self.faults, bus_errors=tuple((k, b, c) for b, c in frames))
            return k

    def finish_after(self, seconds: float) -> int:
        """End the emission ``seconds`` of device time after the decided frontier; returns
        the total number of samples the device will have produced."""
        with self._decide:
            self.n_total = self._frontier + max(1, int(round(seconds * self.rate_hz)))
            return self.n_total

    # ---- emission loop -------------------------------------------------------------------
    def start(self) -> None:
        if self._thread is not None:
            raise RuntimeError("device already started")
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._thread.start()

    def _emit_time(self, k: np.ndarray) -> np.ndarray:
        """Wall time (relative to start) at which samples k are emitted."""
        j = self._f.jitter
        period = 1.0 / self.true_rate_hz
        jit = self._rng.random(k.size) * j if j else 0.0
        return (k + 1 + jit) * period / self.speed

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                now = time.monotonic() - self._t0
                n = int((now * self.speed) * self.true_rate_hz) - self._k
                if self.n_total is not None:
                    n = min(n, self.n_total - self._k)
                if n > 0:
                    self._step(n)
                elif self.n_total is not None and self._k >= self.n_total:
                    self.finished.set()
                    self._stop.wait(0.01)
                    continue
                self._stop.wait(self.tick_s)
        except BaseException as err:  # noqa: BLE001 - kept for the test/daemon to inspect
            self._error = err
            self.finished.set()

    def _step(self, n: int) -> None:
        """Emit samples k..k+n, splitting at disconnect boundaries."""
        k0 = self._k
        with self._decide:  # decide the batch and its faults in one step
            f = self._f = self.faults
            if self.n_total is not None:
                n = min(n, self.n_total - k0)
            outage = None
            for t_dev, dur in f.disconnects:
                a = int(round(t_dev * self.rate_hz))
                b = a + max(1, int(round(dur * self.rate_hz)))
                if k0 < a < k0 + n:
                    n = a - k0  # stop right before the outage; it starts next step
                    break
                if a <= k0 < b:
                    outage = b
                    break
            self._frontier = outage if outage is not None else k0 + max(n, 0)
        if outage is not None:
            self._outage(k0, outage)
            return
        if n <= 0:
            return
        with self._lock:
            g, a_ = self.imu.generate(n)
        if self._link_ready():
            self._emit_samples(k0, g, a_)
        else:  # nobody listening yet: a real UART sends these into the void
            self.record.add_down(n)
        self._k = k0 + n

    def _link_ready(self) -> bool:
        return True

    def _outage(self, k0: int, b: int) -> None:
        """Samples k0..b-1 are produced while the link is down: wait for them, record them."""
        self._disconnect()
        end = b / self.true_rate_hz / self.speed
        while not self._stop.is_set() and time.monotonic() - self._t0 < end:
            self._stop.wait(min(self.tick_s, max(0.0, end - (time.monotonic() - self._t0))))
        m = b - k0
        with self._lock:
            self.imu.generate(m)  # the IMU keeps running while the cable is out
        self.record.add_down(m)
        self.record.disconnects += 1
        self._k = b
        self._reconnect()

    def _fates(self, k0: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fate, duplicated, invalid) decisions for samples k0..k0+n-1."""
        f = self._f
        u = self._rng.random((n, 4))
        fate = np.full(n, SENT, np.int8)
        fate[u[:, 0] < f.lose] = LOST
        corrupt = (fate == SENT) & (u[:, 1] < f.flip + f.drop_byte)
        fate[corrupt] = CORRUPT
        dup = (fate == SENT) & (u[:, 2] < f.duplicate)
        invalid = u[:, 3] < f.invalid
        # The last sample before an outage or the end is never faulty: a damaged last frame
        # would be indistinguishable from a torn tail.
        if self._is_end(k0 + n - 1):
            fate[-1], dup[-1] = SENT, False
        return fate, dup, invalid

    def _is_end(self, k: int) -> bool:
        ends = {int(round(t * self.rate_hz)) - 1 for t, _ in self._f.disconnects}
        if self.n_total is not None:
            ends.add(self.n_total - 1)
        return k in ends

    def _emit_samples(self, k0: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        raise NotImplementedError

    def _temperatures(self, k0: int, n: int) -> np.ndarray | float:
        """The IMU model's temperature for samples k0..k0+n (constant without a model)."""
        at = getattr(self.imu, "temperature_at", None)
        return self.temperature if at is None else at(np.arange(k0, k0 + n))

    def _wait_until(self, t_rel: float) -> None:
        d = t_rel - (time.monotonic() - self._t0)
        if d > 0:
            self._stop.wait(d)

    def _disconnect(self) -> None:
        """Take the link down (serial); a no-op for CAN."""

    def _reconnect(self) -> None:
        """Bring the link back."""

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        self._close_link()

    def _close_link(self) -> None:
        pass

    def raise_error(self) -> None:
        """Re-raise an exception of the emission thread, if any."""
        if self._error is not None:
            raise RuntimeError(f"{type(self).__name__} failed: {self._error!r}") from self._error

    def __enter__(self) -> _PacedDevice:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SimSerialDevice(_PacedDevice):
    """A serial IMU behind a pty; open :attr:`path` with the serial driver.

    ``format`` is a codec name (``kvh1750``, ``fogq``); ``gyro`` the KVH output setting.
    The configured ``baud`` must carry the frames: rate * frame bits <= baud (8N1: 10 bits a
    byte), as on the real wire.  Frames are sent only while a reader has the port open, from
    ``settle_s`` after it opened it (pyserial's open ends by flushing the input, which would
    discard frames written earlier); before that they are recorded DOWN.
    """

    def __init__(
        self,
        format: str = "kvh1750",
        *,
        baud: int = 921600,
        gyro: str = "rate",
        path: str | None = None,
        settle_s: float = 0.2,
        **kw: Any,
    ) -> None:
        opts = {"gyro": gyro} if format == "kvh1750" else {}
        self.codec = make_codec(format, **opts)
        kind = getattr(self.codec, "kind", "rate")
        super().__init__(kind=kw.pop("kind", kind), **kw)
        self.format = format
        self.baud = int(baud)
        bits = self.true_rate_hz * self.codec.frame_size * 10
        if bits > self.baud:
            raise ValueError(
                f"{format} at {self.true_rate_hz:g} Hz needs {bits:.0f} baud; "
                f"baud={self.baud} cannot carry it"
            )
        self.status_ok = 0x77
        self._sync0 = self.codec.sync[0]
        self._dir = None
        if path is None:
            self._dir = tempfile.mkdtemp(prefix="benchd-sim-")
            path = os.path.join(self._dir, "ttySIM0")
        self.path = path
        self.settle_s = settle_s
        self._master = -1
        self._slave = -1
        self._open_pty()

    # ---- pty -----------------------------------------------------------------------------
    def _open_pty(self) -> None:
        m, s = os.openpty()
        tty.setraw(s)  # no echo, no CR/LF mapping before the driver sets its own mode
        # Mark the line B50: a reader's open sets its own speed, which tells us it is there.
        attrs = termios.tcgetattr(s)
        attrs[4] = attrs[5] = termios.B50
        termios.tcsetattr(s, termios.TCSANOW, attrs)
        self._attached_at: float | None = None
        os.set_blocking(m, False)
        tmp = f"{self.path}.{os.getpid()}.tmp"
        if os.path.lexists(tmp):
            os.unlink(tmp)
        os.symlink(os.ttyname(s), tmp)
        os.replace(tmp, self.path)  # atomic: the path always names a live pty or nothing
        self._master, self._slave = m, s

    def _link_ready(self) -> bool:
        """A reader has opened the slave, and long enough ago that pyserial's
        reset_input_buffer() at the end of its open() can no longer discard our frames."""
        if self._slave < 0:
            return False
        if self._attached_at is None:
            if termios.tcgetattr(self._slave)[5] == termios.B50:
                return False
            self._attached_at = time.monotonic()
        return time.monotonic() - self._attached_at >= self.settle_s

    def _queued(self) -> int:
        """Bytes written and not yet read.  A poll of the slave first: when the line
        discipline holds nothing, n_tty_poll waits for the pty's flip buffer to be pushed to
        it (tty_buffer_flush_work), so FIONREAD also counts bytes a kernel worker had not
        delivered yet (on a loaded host they waited there past any fixed settle time)."""
        select.select([self._slave], [], [], 0)
        buf = fcntl.ioctl(self._slave, termios.FIONREAD, b"\0\0\0\0")
        return int.from_bytes(buf, sys.byteorder)

    def _disconnect(self) -> None:
        # Wait until the reader took everything (_queued counts the flip buffer too; the
        # queue must still stay empty for a moment, for a reader between two reads).  A
        # starved reader may need seconds on a loaded host: bytes left unread are counted.
        deadline = time.monotonic() + 10.0
        empty_since: float | None = None
        while time.monotonic() < deadline and not self._stop.is_set():
            now = time.monotonic()
            if self._queued():
                empty_since = None
            elif empty_since is None:
                empty_since = now
            elif now - empty_since >= self.settle_s / 2:
                break
            time.sleep(0.001)
        self.record.undrained_bytes += self._queued()
        self._close_link()

    def _reconnect(self) -> None:
        if not self._stop.is_set():
            self._open_pty()

    def _close_link(self) -> None:
        if os.path.lexists(self.path) and self._master >= 0:
            os.unlink(self.path)
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def close(self) -> None:
        super().close()
        if self._dir is not None and os.path.isdir(self._dir):
            os.rmdir(self._dir)
            self._dir = None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view and not self._stop.is_set():
            _, w, _ = select.select([], [self._master], [], 0.05)
            if not w:
                continue
            try:
                k = os.write(self._master, view)
            except BlockingIOError:
                continue
            view = view[k:]

    # ---- frames --------------------------------------------------------------------------
    def _emit_samples(self, k0: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        n = gyro.shape[0]
        F = self.codec.frame_size
        fate, dup, invalid = self._fates(k0, n)
        status = np.where(invalid, self.status_ok & ~1, self.status_ok)
        seq = np.arange(k0, k0 + n, dtype=np.int64)
        raw = self.codec.encode(seq, gyro, accel, self._temperatures(k0, n), status)
        frames = np.frombuffer(raw, np.uint8).reshape(n, F)
        f = self._f
        rng = self._rng
        garbage = np.where(rng.random(n) < f.garbage, rng.integers(1, f.garbage_max + 1, n), 0)
        flip = rng.random(n) * (f.flip + f.drop_byte) < f.flip  # flip vs drop among corrupt
        pos = rng.integers(4, F, n)
        # A byte dropped from the CRC itself can leave the payload intact and, 1 time in
        # 256, the next frame's sync byte completes a valid CRC: the codec then rightly
        # takes the frame.  Drop only payload bytes so the injected fault is always one.
        pos = np.where(flip, pos, rng.integers(4, F - 4, n))
        pieces: list[bytes] = []
        if not (np.any(fate != SENT) or np.any(dup) or np.any(garbage)):
            pieces.append(raw)
        else:
            for i in range(n):
                if garbage[i]:
                    g = rng.integers(0, 255, int(garbage[i]), dtype=np.uint8)
                    g[g >= self._sync0] += 1  # never the sync's first byte
                    pieces.append(g.tobytes())
                    self.record.junk_bytes += g.size
                fr = frames[i]
                if fate[i] == LOST:
                    continue
                if fate[i] == CORRUPT:
                    b = bytearray(fr.tobytes())
                    if flip[i]:
                        b[pos[i]] ^= int(rng.integers(1, 256))
                    else:
                        # Dropping byte q leaves b[q+1:] + the next frame's first byte (the
                        # sync's): if every byte from q on equals it, that is the original
                        # frame again, which decodes fine.  Drop a byte that differs.
                        q = int(pos[i])
                        tail = fr[q:] == self._sync0
                        if tail.all():
                            diff = np.flatnonzero(fr[4:q] != self._sync0)
                            q = 4 + int(diff[-1]) if diff.size else 4
                        del b[q]
                    pieces.append(bytes(b))
                    self.record.junk_bytes += len(b)
                    continue
                pieces.append(fr.tobytes())
                if dup[i]:
                    pieces.append(fr.tobytes())
        self.record.add(fate, dup, invalid, garbage)
        self._wait_until(float(self._emit_time(np.array([k0 + n - 1]))[0]))
        self._write(b"".join(pieces))
        self.record.written.append((time.monotonic(), k0 + n))


class SimCanDevice(_PacedDevice):
    """A FOG/Q-Flex IMU sending the four fogq CAN messages per sample on a python-can bus
    (by default the in-process ``virtual`` interface on ``channel``)."""

    status_ok = 0x0077

    def __init__(self, channel: str = "benchd-sim", *, bus: Any = None, dbc: str | None = None,
                 **kw: Any) -> None:
        import can

        from drivers.can_codec import CanEncoder, FogqCanLayout

        super().__init__(kind=kw.pop("kind", "increment"), **kw)
        self.channel = channel
        self._own_bus = bus is None
        self.bus = bus if bus is not None else can.Bus(interface="virtual", channel=channel)
        self.encoder = CanEncoder(FogqCanLayout(dbc))
        self._Message = can.Message

    def _emit_samples(self, k0: int, gyro: np.ndarray, accel: np.ndarray) -> None:
        n = gyro.shape[0]
        fate, dup, invalid = self._fates(k0, n)
        f, rng = self._f, self._rng
        drop = (fate == SENT) & (rng.random(n) < f.drop_message)
        fate[drop] = INCOMPLETE
        if self._is_end(k0 + n - 1) and drop[-1]:
            drop[-1], fate[-1] = False, SENT
        dupm = (fate == SENT) & (rng.random(n) < f.dup_message)
        part = rng.integers(0, 4, n)
        byte = rng.integers(1, 8, n)
        bit = rng.integers(0, 8, n)
        status = np.where(invalid, self.status_ok & ~1, self.status_ok)
        seq = np.arange(k0, k0 + n, dtype=np.int64)
        temp = float(np.mean(self._temperatures(k0, n)))  # the CAN encoder takes one per call
        msgs = self.encoder.encode(seq, gyro, accel, temp, temp, status)
        self.record.add(fate, dup, invalid, np.zeros(n, np.int64))
        self._wait_until(float(self._emit_time(np.array([k0 + n - 1]))[0]))
        ext = self.encoder.layout.extended
        errors: dict[int, list[tuple[int, int]]] = {}
        for k, bits, ctrl in f.bus_errors:
            if k0 <= k < k0 + n:
                errors.setdefault(k - k0, []).append((bits, ctrl))
        for i in range(n):
            for bits, ctrl in errors.get(i - 1, ()):  # right after sample i - 1
                self._send_error_frame(bits, ctrl)
            if fate[i] == LOST:
                continue
            parts = list(msgs[i])
            if fate[i] == CORRUPT:
                aid, d = parts[part[i]]
                b = bytearray(d)
                b[byte[i]] ^= 1 << int(bit[i])
                parts[part[i]] = (aid, bytes(b))
            elif fate[i] == INCOMPLETE:
                del parts[part[i]]
            elif dupm[i]:
                parts.insert(part[i] + 1, parts[part[i]])
                self.record.dup_messages += 1
            if dup[i]:
                self.record.dup_messages += len(parts)
                parts = parts + parts
            for j, (aid, d) in enumerate(parts):
                self.bus.send(self._Message(arbitration_id=aid, data=d,
                                            is_extended_id=ext[j % 4]))
        for bits, ctrl in errors.get(n - 1, ()):
            self._send_error_frame(bits, ctrl)

    def _send_error_frame(self, bits: int, ctrl: int) -> None:
        self.bus.send(self._Message(is_error_frame=True, arbitration_id=bits,
                                    data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0])))
        self.record.error_frames += 1

    def _close_link(self) -> None:
        if self._own_bus and self.bus is not None:
            self.bus.shutdown()
            self.bus = None
