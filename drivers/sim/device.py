"""The paced simulated device: the emission clock, the simulated IMU and the fault decisions
shared by the serial device (:mod:`drivers.sim.serial_device`, a pty) and the CAN device
(:mod:`drivers.sim.can_device`, python-can's virtual bus), which the real drivers read.

Both are driven by :class:`drivers.sim.imu.SimulatedImu` (the operator's actions are
forwarded: ``sit``, ``start_motion``, ``move_now``) and emit samples on a wall clock that runs
``speed`` times faster than device time; device time (the counter) is unaffected.  A device
can run off its nominal rate (``rate_error_ppm``, e.g. a KVH whose sync ran at 962 Hz) and
inject faults (:class:`drivers.sim.faults.Faults`); it records, per sample, exactly what it
did (:class:`drivers.sim.faults.Record`) so tests can account for every counter exactly.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from drivers.sim.faults import CORRUPT, LOST, SENT, Faults, Record
from drivers.sim.imu import SimulatedImu


class _PacedDevice:
    """The emission clock, the IMU and fault decisions shared by the serial and CAN devices."""

    status_ok = 0x77

    def __init__(
        self,
        *,
        rate_hz: float = 1000.0,
        speed: float = 1.0,
        sample_kind: str = "rate",
        plan: str = "standard",
        seed: int = 0,
        faults: Faults | None = None,
        rate_error_ppm: float = 0.0,
        duration_s: float | None = None,
        tick_s: float = 0.002,
        temperature: float = 40.0,
        imu: SimulatedImu | None = None,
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
            sample_kind=sample_kind, rate_hz=rate_hz, seed=seed, plan=plan,
            temperature_c=temperature,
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
        """The IMU model's temperature for samples k0..k0+n."""
        return self.imu.temperature_at(np.arange(k0, k0 + n))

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
