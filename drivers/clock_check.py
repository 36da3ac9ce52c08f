"""The host-vs-device clock check of a real-time driver (:mod:`drivers.base`): a device
clock off by d ppm scales every rate and increment's time base by d ppm, so the driver
compares the unwrapped sequence counter against host receive time and flags drift."""

from __future__ import annotations

import collections
import itertools
import math

import numpy as np


class ClockCheck:
    """Host-vs-device clock comparison from (host time, unwrapped seq) pairs.

    For each ``window_s`` of host time it keeps the smallest offset ``t_host - seq/rate``
    (the sample that arrived with the least latency; block reads add up to one block of
    delay), then fits the lower envelope of those minima (at most the last 600 windows; see
    :func:`lower_envelope_slope`).
    The slope is ``1 - true/configured``.
    """

    def __init__(
        self, host_rate_hz: float, window_s: float = 1.0, min_span_s: float = 4.0
    ) -> None:
        self.host_rate_hz = host_rate_hz
        self.window_s = window_s
        self.min_span_s = min_span_s
        self._minima: collections.deque[tuple[float, float]] = collections.deque(maxlen=600)
        self._win_start: float | None = None
        self._win_min = math.inf
        self._win_t = 0.0

    def update(self, t_host: np.ndarray, seq: np.ndarray) -> bool:
        """Add a block; True when a window closed (the estimate may have changed)."""
        if t_host.size == 0:
            return False
        closed = False
        off = t_host - seq / self.host_rate_hz
        i = int(np.argmin(off))
        t0 = float(t_host[0])
        if self._win_start is None:
            self._win_start = t0
        if float(t_host[-1]) - self._win_start >= self.window_s:
            if math.isfinite(self._win_min):
                self._minima.append((self._win_t, self._win_min))
                closed = True
            self._win_start = float(t_host[-1])
            self._win_min = math.inf
        if off[i] < self._win_min:
            self._win_min = float(off[i])
            self._win_t = float(t_host[i])
        return closed

    def slope(self) -> float | None:
        # A snapshot: the acquisition thread appends while another thread (the pipeline's
        # drift check) reads; iterating the live deque raised "deque mutated during
        # iteration" and killed the pipeline (found by the 60-minute soak).
        pts = list(self._minima)  # one C call under the GIL: atomic
        if len(pts) < 3:
            return None
        t = np.array([m[0] for m in pts])
        o = np.array([m[1] for m in pts])
        if t[-1] - t[0] < self.min_span_s:
            return None
        return lower_envelope_slope(t, o)


def lower_envelope_slope(t: np.ndarray, o: np.ndarray) -> float:
    """Slope of the line below every (t, o) point that is closest to them on average.

    Latency only ever makes a sample late (o = a + b t + delay, delay >= 0), so the clock
    line is the lower envelope, not a middle: the line under all points minimising the mean
    gap touches the lower convex hull on the edge that spans the mean time (the linear
    programme of Moon, Skelly and Towsley, "Estimation and removal of clock skew from
    network delay measurements", 1999).  A window whose best sample was still late (a loaded
    host stalls the reader or the device for a whole window) lies above the hull and has no
    weight, however many such windows there are, where a median-of-slopes fit bent with them.
    """
    order = np.argsort(t, kind="stable")
    ta, oa = np.asarray(t, float)[order], np.asarray(o, float)[order]
    tm = float(np.mean(ta))
    # Python floats (the same doubles): indexing numpy arrays one element at a time costs
    # several times more, and this runs once a clock window (up to 600 points).
    t, o = ta.tolist(), oa.tolist()
    hull: list[int] = []  # lower convex hull (Andrew's monotone chain)
    for k in range(len(t)):
        while len(hull) >= 2:
            i, j = hull[-2], hull[-1]
            if (t[j] - t[i]) * (o[k] - o[i]) - (o[j] - o[i]) * (t[k] - t[i]) <= 0:
                hull.pop()  # j is on or above the chord i-k
            else:
                break
        hull.append(k)
    for i, j in itertools.pairwise(hull):
        if t[i] <= tm <= t[j] and t[j] > t[i]:
            return float((o[j] - o[i]) / (t[j] - t[i]))
    i, j = hull[0], hull[-1]  # all at one time (cannot happen past min_span_s)
    return float((o[j] - o[i]) / (t[j] - t[i])) if t[j] > t[i] else 0.0
