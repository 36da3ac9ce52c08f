"""Six-point Lagrange interpolation of uniformly sampled series inside sample intervals.

The attitude and velocity updates need rates and forces *between* samples (at Gauss points).
For ``rate`` samples the series is interpolated directly; for ``increment`` samples the
cumulative integral is interpolated and differentiated, which keeps every interval's
increment exact.  With uniform spacing the weights depend only on the fractional position,
so evaluation is one gather and one weighted sum per position (no Python loop over samples).
Stencils are centred (nodes j-2..j+3 for interval j) and shifted inward at the ends.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

STENCIL = 6


def _lagrange(p: np.ndarray, derivative: bool) -> np.ndarray:
    """Weights (len(p), 6) of the polynomial through nodes 0..5 (or its derivative) at p."""
    p = np.asarray(p, dtype=float)[:, None]
    nodes = np.arange(STENCIL, dtype=float)
    w = np.zeros((p.shape[0], STENCIL))
    for i in range(STENCIL):
        others = [k for k in range(STENCIL) if k != i]
        denom = np.prod([i - k for k in others])
        if not derivative:
            w[:, i] = np.prod(p - nodes[others], axis=1) / denom
        else:
            acc = np.zeros(p.shape[0])
            for m in others:
                rest = [k for k in others if k != m]
                acc += np.prod(p - nodes[rest], axis=1)
            w[:, i] = acc / denom
    return w


class IntervalInterpolator:
    """Evaluates per-sample series at fractional positions inside each sample interval.

    ``sample_kind == "rate"``: N samples at t_j = j h, N - 1 intervals (t_j, t_j+1).
    ``sample_kind == "increment"``: N mean rates x_j over (t_j, t_j+1], N intervals; the value at a
    position is the derivative of the interpolated cumulative integral.
    """

    def __init__(self, n_samples: int, sample_kind: str, fractions: np.ndarray):
        if n_samples < STENCIL:
            raise ValueError(f"need at least {STENCIL} samples, got {n_samples}")
        self.sample_kind = sample_kind
        self.fractions = np.asarray(fractions, dtype=float)
        n_nodes = n_samples if sample_kind == "rate" else n_samples + 1
        self.n_intervals = n_nodes - 1
        j = np.arange(self.n_intervals)
        self.start = np.clip(j - 2, 0, n_nodes - STENCIL)
        # Only a few distinct stencil offsets exist (interior plus the two ends): weights are
        # kept per offset, not per interval (a solve's memory is one dataset's).
        offsets = j - self.start
        uniq, inv = np.unique(offsets, return_inverse=True)
        self.offset_index = inv.astype(np.int64)  # interval -> row of ``table``
        table = []
        for c in self.fractions:
            if sample_kind == "rate":
                w_u = _lagrange(uniq + c, derivative=False)
            else:
                wd = _lagrange(uniq + c, derivative=True)
                # Cumulative-integral nodes -> weights on the mean rates x_{s..s+4}.
                w_u = np.cumsum(wd[:, ::-1], axis=1)[:, ::-1][:, 1:]
            table.append(w_u)
        # (distinct offsets, fractions, width): the weights of interval j at fraction k are
        # table[offset_index[j], k] (for the compiled navigation, :mod:`solver.navkernel`).
        self.table = np.ascontiguousarray(np.stack(table, axis=1))
        self.start = self.start.astype(np.int64)
        self.width = STENCIL if sample_kind == "rate" else STENCIL - 1

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Values at every fraction: shape (n_fractions, n_intervals) + x.shape[1:].

        Interior intervals share one stencil offset, so their weights are scalars applied to
        shifted slices (no gathers); only the two intervals at each end use their own."""
        x = np.asarray(x, dtype=float)
        n = self.n_intervals
        out = np.empty((len(self.fractions), n) + x.shape[1:])
        m = n - 4  # interior intervals j = 2 .. n-3 start their stencil at j - 2
        edge = np.r_[0, 1, n - 2, n - 1]
        g = x[self.start[edge][:, None] + np.arange(self.width)[None, :]]  # (4, width, ...)
        extra = (1,) * (x.ndim - 1)
        rows = self.offset_index[edge]
        mid = self.offset_index[2]
        for k in range(len(self.fractions)):
            wi = self.table[mid, k]
            acc = wi[0] * x[0:m]
            for i in range(1, self.width):
                acc += wi[i] * x[i : i + m]
            out[k, 2 : n - 2] = acc
            we = self.table[rows, k]  # (4, width)
            out[k, edge] = np.sum(we.reshape(we.shape + extra) * g, axis=1)
        return out


    def at(self, x: np.ndarray, intervals: np.ndarray, k: int) -> np.ndarray:
        """Values at fraction ``k`` of the given intervals only: (len(intervals),) +
        x.shape[1:] (the same weights as ``__call__``, no full-length temporaries)."""
        iv = np.asarray(intervals, dtype=np.int64)
        g = np.asarray(x, dtype=float)[self.start[iv][:, None] + np.arange(self.width)]
        w = self.table[self.offset_index[iv], k]  # (m, width)
        return np.einsum("mw,mw...->m...", w, g)


@lru_cache(maxsize=32)
def interpolator(n_samples: int, sample_kind: str,
                 fractions: tuple[float, ...]) -> IntervalInterpolator:
    """Cached interpolators: datasets of one campaign share their length and kind."""
    return IntervalInterpolator(n_samples, sample_kind, np.array(fractions))
