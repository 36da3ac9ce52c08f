"""Decoded IMU samples, the counters every driver exposes, and sequence accounting.

Shared by the codecs (bytes -> rows), the device readers (rows + host time) and the ring
buffer.  Units are SI (see :mod:`solver`): gyro in rad/s (rate output) or rad (increment
output), accel in m/s^2 or m/s, temperatures in deg C, times in s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import numpy as np

# One decoded sample.  align=True keeps the float fields 8-byte aligned (faster access).
#   seq          unwrapped device counter (codecs put the raw counter here, see SequenceTracker)
#   t_device     s, (seq - first seq) / configured rate; 0 straight out of a codec
#   t_host       s, host receive time (time.monotonic() or capture time), filled by the reader
#   gyro         rad/s (rate) or rad (delta angle over the sample interval)
#   accel        m/s^2 (rate) or m/s (delta velocity over the sample interval)
#   temperature  deg C; the gyro temperature when the IMU reports two
#   temperature_accel  deg C; accelerometer temperature, NaN when the format has only one
#   status       raw status word of the format
#   valid        every per-axis valid bit set and no fault bit (format specific)
SAMPLE_DTYPE = np.dtype(
    [
        ("seq", np.int64),
        ("t_device", np.float64),
        ("t_host", np.float64),
        ("gyro", np.float64, (3,)),
        ("accel", np.float64, (3,)),
        ("temperature", np.float64),
        ("temperature_accel", np.float64),
        ("status", np.uint16),
        ("valid", np.bool_),
    ],
    align=True,
)


def empty_samples(n: int = 0) -> np.ndarray:
    """``n`` zeroed samples (temperature_accel NaN)."""
    out = np.zeros(n, SAMPLE_DTYPE)
    out["temperature_accel"] = np.nan
    return out


class _Counters:
    def as_dict(self) -> dict[str, int]:
        return {k: int(v) for k, v in asdict(self).items()}  # type: ignore[call-overload]

    def reset(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            setattr(self, f.name, 0)


@dataclass
class CodecCounters(_Counters):
    """Byte-level accounting of one codec.

    frames        frames with a valid CRC that were decoded
    crc_errors    candidate frames at a sync word (not inside a decoded frame) whose CRC failed
    bytes_skipped bytes that are in no decoded frame (garbage, corrupted frames, a torn tail
                  after flush); frames * frame_size + bytes_skipped == bytes fed, after flush
    resyncs       times a frame was found after at least one skipped byte (sync re-acquired)
    """

    frames: int = 0
    crc_errors: int = 0
    bytes_skipped: int = 0
    resyncs: int = 0


@dataclass
class DriverCounters(_Counters):
    """What every driver reports: the codec counters plus sequence and link accounting.

    gaps         discontinuities of the device counter (each run of missing samples is one)
    lost         samples missing by sequence
    duplicates   samples whose counter repeated the previous one (dropped)
    invalid      delivered samples with ``valid`` False (status bits); they are not dropped
    reconnects   times the device link was re-opened
    """

    frames: int = 0
    crc_errors: int = 0
    bytes_skipped: int = 0
    resyncs: int = 0
    gaps: int = 0
    lost: int = 0
    duplicates: int = 0
    invalid: int = 0
    reconnects: int = 0

    def add_codec(self, c: CodecCounters) -> None:
        """Add a codec's counters (e.g. a codec that is replaced on reconnect)."""
        self.frames += c.frames
        self.crc_errors += c.crc_errors
        self.bytes_skipped += c.bytes_skipped
        self.resyncs += c.resyncs


class SequenceTracker:
    """Unwraps a device sample counter of ``counter_bits`` bits and accounts for gaps.

    Each step between consecutive samples is taken forward modulo ``2**counter_bits``:
    0 is a duplicate (dropped), 1 is normal, k > 1 is one gap with k - 1 lost samples.
    An 8-bit counter (KVH) wraps every 256 samples, so an outage longer than that is
    ambiguous from the counter alone: pass ``t_host`` to :meth:`update` and whole wraps are
    added to match the host-time gap (host time only resolves wraps; device time always
    comes from the counter).  For counters of 16 bits or more, a step backwards by more than
    half the range is a device restart: counted in ``restarts`` and in ``gaps``, the
    unwrapped sequence continues at previous + 1 so device time stays monotonic.

    Device time is ``(seq - first seq) / rate_hz``.
    """

    def __init__(self, counter_bits: int, rate_hz: float) -> None:
        if not 1 <= int(counter_bits) <= 62:
            raise ValueError(f"counter_bits must be in 1..62, got {counter_bits!r}")
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"rate_hz must be a positive finite number, got {rate_hz!r}")
        self.counter_bits = int(counter_bits)
        self.rate_hz = float(rate_hz)
        self.modulus = 1 << self.counter_bits
        self.gaps = 0
        self.lost = 0
        self.duplicates = 0
        self.restarts = 0
        # The last update's counter jumps: their positions in its input (the first sample
        # after each jump) and the samples lost there (restarts are not jumps).
        self.jumps: tuple[np.ndarray, np.ndarray] = (np.zeros(0, np.int64),
                                                     np.zeros(0, np.int64))
        self._first: int | None = None
        self._last_raw = 0
        self._last_seq = 0
        self._last_t: float | None = None

    @property
    def first_seq(self) -> int | None:
        return self._first

    def update(
        self, raw_seq: np.ndarray, t_host: np.ndarray | None = None,
        last_t: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Unwrap one batch.  Returns ``(seq, keep)``: int64 unwrapped counters (duplicates
        carry their predecessor's value) and the mask of samples to keep.  ``last_t``
        (without ``t_host``): the time of the batch's last sample, for a batch whose times
        follow its counter exactly (nothing to resolve) and a later batch that has times."""
        raw = np.asarray(raw_seq).astype(np.int64, copy=False).ravel()
        n = raw.size
        if n == 0:
            self.jumps = (np.zeros(0, np.int64), np.zeros(0, np.int64))
            return np.zeros(0, np.int64), np.zeros(0, bool)
        if raw.min() < 0 or raw.max() >= self.modulus:
            raise ValueError(
                f"raw sequence values must be in 0..{self.modulus - 1} "
                f"for a {self.counter_bits}-bit counter"
            )
        th = None if t_host is None else np.asarray(t_host, np.float64).ravel()
        if th is not None and th.size != n:
            raise ValueError(f"t_host has {th.size} values for {n} sequence values")
        steps = np.empty(n, np.int64)
        start = 0
        if self._first is None:
            # The first sample anchors the unwrapped sequence at its raw value.
            self._first = int(raw[0])
            self._last_seq = int(raw[0]) - 1
            steps[0] = 1
            start = 1
        else:
            steps[0] = 0  # filled below with the rest
        prev = np.empty(n, np.int64)
        prev[0] = self._last_raw
        prev[1:] = raw[:-1]
        delta = (raw - prev) % self.modulus
        if th is not None and (self._last_t is not None or n > 1):
            tprev = np.empty(n)
            tprev[0] = np.nan if self._last_t is None else self._last_t
            tprev[1:] = th[:-1]
            expected = (th - tprev) * self.rate_hz
            wraps = np.rint((expected - delta) / self.modulus)
            wraps = np.where(np.isfinite(wraps) & (wraps > 0), wraps, 0).astype(np.int64)
            s = delta + wraps * self.modulus
        else:
            wraps = None
            s = delta
        if self.counter_bits >= 16:
            back = delta > self.modulus // 2
            if wraps is not None:
                back &= wraps == 0
            if start:
                back[0] = False
            nback = int(np.count_nonzero(back))
            if nback:
                self.restarts += nback
                s[back] = 1
                self.gaps += nback
        steps[start:] = s[start:]
        seq = self._last_seq + np.cumsum(steps)
        keep = steps > 0
        jumps = steps > 1
        self.duplicates += int(n - np.count_nonzero(keep))
        self.jumps = (np.flatnonzero(jumps), steps[jumps] - 1)
        self.gaps += int(self.jumps[0].size)
        self.lost += int(np.sum(self.jumps[1]))
        self._last_raw = int(raw[-1])
        self._last_seq = int(seq[-1])
        if th is not None:
            self._last_t = float(th[-1])
        elif last_t is not None:
            self._last_t = float(last_t)
        return seq, keep

    def device_time(self, seq: np.ndarray) -> np.ndarray:
        """Device time [s] of unwrapped counters, relative to the first sample seen."""
        first = 0 if self._first is None else self._first
        return (np.asarray(seq, np.int64) - first) / self.rate_hz


def account(
    samples: np.ndarray,
    tracker: SequenceTracker,
    counters: DriverCounters,
    use_host_time: bool = False,
) -> np.ndarray:
    """Sequence accounting of a batch of codec rows: unwrap ``seq``, set ``t_device``, drop
    duplicates, and add gaps/lost/duplicates/invalid to ``counters``.  Returns the kept rows
    (a new array; ``samples`` is not modified).  ``use_host_time`` lets ``t_host`` resolve
    counter wraps across outages (set it when the reader fills ``t_host``)."""
    if samples.dtype != SAMPLE_DTYPE:
        raise TypeError(f"samples must have SAMPLE_DTYPE, got {samples.dtype}")
    g, lo, d = tracker.gaps, tracker.lost, tracker.duplicates
    seq, keep = tracker.update(samples["seq"], samples["t_host"] if use_host_time else None)
    out = samples[keep]
    out["seq"] = seq[keep]
    out["t_device"] = tracker.device_time(out["seq"])
    counters.gaps += tracker.gaps - g
    counters.lost += tracker.lost - lo
    counters.duplicates += tracker.duplicates - d
    counters.invalid += int(np.count_nonzero(~out["valid"]))
    return out
