"""Overlapping Allan variance of long static records, streamed in chunks (bounded memory).

Input is the sensor output ``y`` (rate samples in rad/s or m/s^2, or increments divided by
the sample interval h, i.e. the mean rate over each interval).  The phase is the running
integral ``x_k = h * sum_{i<k} (y_i - y_ref)``, k = 0..N, and the overlapping Allan variance
at tau = m h is (NIST SP 1065 eq. 11)::

    avar(m) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2 / (2 tau^2 (N - 2m + 1))

over every k (stride 1).  Octave-spaced taus m = 2^j.  For m <= 2^FULL_OVERLAP_LOG2 every k
is used; above, k steps by s = m / 2^FULL_OVERLAP_LOG2 on a phase decimated by s.  Such a
stride (tau/16) keeps the estimator's degrees of freedom within a few percent of full
overlap while the work over all taus stays ~ (FULL_OVERLAP_LOG2 + 2) passes over the data
and the state is ~ 2^(FULL_OVERLAP_LOG2 + 1) phase values per level: a 24 h, 2 kHz record
(172.8 M samples per axis) needs no more memory than one chunk.

A constant (bias, Earth rate, gravity) does not change the Allan variance, but it makes the
phase grow by ~ g t and so costs float64 precision in the second differences: ``y_ref``
(the mean of the first chunk, or one given) is subtracted first and reported.

Pure numerics: no files, clocks or threads.  :class:`AllanAccumulator` is the one stateful
object (the running sums); :func:`overlapping_avar` is the one-shot form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FULL_OVERLAP_LOG2 = 4  # taus up to 16 h use every k; above, stride tau/16


@dataclass(frozen=True)
class AllanCurve:
    """Overlapping Allan variance per axis at octave-spaced taus.

    tau_s      (K,) averaging times [s]
    m          (K,) averaging factors (tau = m h)
    stride     (K,) step of k in samples (1 = fully overlapping)
    n_terms    (K,) number of second differences summed
    avar       (K, A) Allan variance per axis, in (unit of y)^2
    n_samples  N samples per axis
    rate_hz    sample rate 1/h
    y_ref      (A,) constant removed first (mean of the first chunk unless given)
    """

    tau_s: np.ndarray
    m: np.ndarray
    stride: np.ndarray
    n_terms: np.ndarray
    avar: np.ndarray
    n_samples: int
    rate_hz: float
    y_ref: np.ndarray

    @property
    def adev(self) -> np.ndarray:
        return np.sqrt(self.avar)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.rate_hz


class _Level:
    """The phase decimated by 2^level: a tail of the last ``keep`` values and the counters."""

    __slots__ = ("tail", "count")

    def __init__(self, n_axes: int) -> None:
        self.tail = np.zeros((n_axes, 0))
        self.count = 0  # phase values seen at this level


class AllanAccumulator:
    """Running overlapping Allan variance of an (N, A) record fed in chunks.

    ``update(y)`` with consecutive chunks of shape (n, A); ``result()`` any time after.
    The result equals the one-shot estimator on the concatenated record (up to rounding).
    """

    def __init__(self, rate_hz: float, n_axes: int, y_ref: np.ndarray | None = None,
                 full_overlap_log2: int = FULL_OVERLAP_LOG2) -> None:
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.h = 1.0 / self.rate_hz
        self.n_axes = int(n_axes)
        self.p = 1 << int(full_overlap_log2)  # lag (in decimated samples) above level 0
        self.full_log2 = int(full_overlap_log2)
        self.y_ref = None if y_ref is None else np.asarray(y_ref, dtype=float).reshape(n_axes)
        self.n = 0
        self._x_last = np.zeros(n_axes)
        self._levels: list[_Level] = []
        # per octave j: sum of squared second differences (A,) and their count
        self._sums: list[np.ndarray] = []
        self._counts: list[int] = []

    def _octave(self, j: int) -> None:
        while len(self._sums) <= j:
            self._sums.append(np.zeros(self.n_axes))
            self._counts.append(0)

    def _accumulate(self, level: int, new: np.ndarray) -> None:
        """Feed phase values ``new`` (A, n) of decimation ``level``; recurse to the next."""
        if not self._levels:
            self._levels.append(_Level(self.n_axes))
        lv = self._levels[level]
        if new.shape[1] == 0:
            return
        buf = np.concatenate([lv.tail, new], axis=1)
        t = lv.tail.shape[1]
        size = buf.shape[1]
        # lags (in this level's samples) and their octave: level 0 does m = 1..p,
        # level L >= 1 only m = p 2^L (lag p at stride 2^L)
        if level == 0:
            # m = 1, 2, 4, .. 2^full at stride 1, from the moving sums S_m[k] = x[k+m] - x[k]
            # (S_2m[k] = S_m[k] + S_m[k+m]): d_k = S_m[k+m] - S_m[k], one pass per tau
            s_m = buf[:, 1:] - buf[:, :-1]
            for j in range(self.full_log2 + 1):
                lag = 1 << j
                lo = max(t, 2 * lag)  # second differences that end on a new value
                if lo >= size:
                    break
                d = s_m[:, lo - lag:size - lag] - s_m[:, lo - 2 * lag:size - 2 * lag]
                self._octave(j)
                self._sums[j] += np.einsum("ij,ij->i", d, d)
                self._counts[j] += d.shape[1]
                if j < self.full_log2:
                    s_m = s_m[:, :-lag] + s_m[:, lag:]
        else:
            lag = self.p  # m = p 2^level at stride 2^level
            j = self.full_log2 + level
            lo = max(t, 2 * lag)
            if lo < size:
                d = (buf[:, lo:] - 2.0 * buf[:, lo - lag:size - lag]
                     + buf[:, lo - 2 * lag:size - 2 * lag])
                self._octave(j)
                self._sums[j] += np.einsum("ij,ij->i", d, d)
                self._counts[j] += d.shape[1]
        keep = 2 * (self.p if level > 0 else 1 << self.full_log2)
        lv.tail = buf[:, -keep:].copy() if size > keep else buf.copy()
        # The next level takes every other value (even indices of this level's stream).  It
        # exists once the record reaches its first decimated sample; x_0 = 0 starts it.
        first = lv.count
        lv.count += new.shape[1]
        if len(self._levels) == level + 1:
            if self.n < (1 << (level + 1)):
                return
            nl = _Level(self.n_axes)
            nl.tail = np.zeros((self.n_axes, 1))
            nl.count = 1
            self._levels.append(nl)
        start = first % 2  # index within ``new`` of the first even-indexed value
        if first == 0:
            start = 2  # x_0 is already the next level's first value
        nxt = new[:, start::2]
        if nxt.shape[1]:
            self._accumulate(level + 1, np.ascontiguousarray(nxt))

    def update(self, y: np.ndarray) -> None:
        """Feed the next (n, A) chunk."""
        y = np.asarray(y, dtype=float)
        if y.ndim != 2 or y.shape[1] != self.n_axes:
            raise ValueError(f"chunk must have shape (n, {self.n_axes}), got {y.shape}")
        self.update_axes_first(np.ascontiguousarray(y.T))

    def update_axes_first(self, yt: np.ndarray) -> None:
        """Feed the next chunk as an (A, n) array (the faster layout: no transpose)."""
        yt = np.asarray(yt, dtype=float)
        if yt.ndim != 2 or yt.shape[0] != self.n_axes:
            raise ValueError(f"chunk must have shape ({self.n_axes}, n), got {yt.shape}")
        n = yt.shape[1]
        if n == 0:
            return
        if not np.all(np.isfinite(yt)):
            raise ValueError("samples must be finite")
        if self.y_ref is None:
            self.y_ref = yt.mean(axis=1)
        x = yt - self.y_ref[:, None]
        np.cumsum(x, axis=1, out=x)
        x *= self.h
        x += self._x_last[:, None]
        if self.n == 0:
            x = np.concatenate([np.zeros((self.n_axes, 1)), x], axis=1)  # x_0 = 0
        self._x_last = x[:, -1].copy()
        self.n += n
        self._accumulate(0, x)

    def result(self) -> AllanCurve:
        js = [j for j in range(len(self._counts)) if self._counts[j] > 0]
        m = np.array([1 << j for j in js], dtype=np.int64)
        tau = m * self.h
        stride = np.array([max(1, (1 << j) >> self.full_log2) for j in js], dtype=np.int64)
        counts = np.array([self._counts[j] for j in js], dtype=np.int64)
        sums = np.array([self._sums[j] for j in js]).reshape(len(js), self.n_axes)
        avar = sums / (2.0 * (tau ** 2)[:, None] * np.maximum(counts, 1)[:, None])
        ref = np.zeros(self.n_axes) if self.y_ref is None else self.y_ref
        return AllanCurve(tau, m, stride, counts, avar, self.n, self.rate_hz, ref.copy())


def overlapping_avar(y: np.ndarray, rate_hz: float, chunk: int = 1 << 20,
                     full_overlap_log2: int = FULL_OVERLAP_LOG2) -> AllanCurve:
    """Octave-spaced overlapping Allan variance of an (N, A) or (N,) record."""
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    acc = AllanAccumulator(rate_hz, y.shape[1], y.mean(axis=0), full_overlap_log2)
    for i in range(0, y.shape[0], chunk):
        acc.update(y[i:i + chunk])
    return acc.result()
