"""White-noise densities measured from the datasets' own rest windows (issue 10 item 5).

Every dataset starts and ends at rest on its plate.  In a rest the raw outputs are a constant
(Earth rate and gravity in body axes, plus biases) plus white noise, so per window and axis a
straight-line fit removes Earth rate, gravity and any slow drift, and the residual variance
is chi-square with (samples - 2) degrees of freedom.  Pooled over all windows this gives
ARW = sigma_rate * sqrt(h) (rate samples) or sigma_increment / sqrt(h) (increments), and the
same for VRW, per axis, with an exact 95 % interval.

Rest windows are found from the gyro: the longest prefix/suffix whose raw rate stays within
``threshold`` of the window's own first/last second, minus a margin next to the motion.
Each window is cut into blocks of ``BLOCK_S``; a block whose detrended variance exceeds
``REJECT`` times the median block on some axis (a slow creep or a knock during the rest) is
left out, so one disturbed rest cannot inflate the measured noise (under pure white noise a
block passes with probability > 1 - 1e-4 even at 10 Hz).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from solver import chi2
from solver.campaign import Dataset, NoiseModel
from solver.units import DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

RATE_THRESHOLD = 2e-3  # rad/s: far above FOG noise, far below any motion of the plans
MARGIN_S = 0.5  # dropped next to the motion (its smooth start is below the threshold)
MIN_REST_S = 2.0
BLOCK_S = 1.0
REJECT = 4.0


@dataclass(frozen=True)
class MeasuredNoise:
    arw: np.ndarray  # (3,) rad/sqrt(s)
    vrw: np.ndarray  # (3,) m/s/sqrt(s)
    arw_interval: np.ndarray  # (3, 2) 95 %
    vrw_interval: np.ndarray  # (3, 2)
    samples: int  # per axis, after detrending
    windows: int

    def to_human(self) -> dict:
        a, v = DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H
        return {
            "arw_deg_per_sqrt_h": (self.arw / a).tolist(),
            "vrw_m_per_s_per_sqrt_h": (self.vrw / v).tolist(),
            "intervals": {"arw_deg_per_sqrt_h": (self.arw_interval / a).tolist(),
                          "vrw_m_per_s_per_sqrt_h": (self.vrw_interval / v).tolist()},
            "samples_per_axis": int(self.samples), "rest_windows": int(self.windows),
        }

    def model(self, declared: NoiseModel) -> NoiseModel:
        """Isotropic model for the weights (RMS over axes), plate and bias terms as
        declared (white noise is all a rest window measures)."""
        return replace(declared, arw=float(np.sqrt(np.mean(self.arw**2))),
                       vrw=float(np.sqrt(np.mean(self.vrw**2))))


def rest_windows(ds: Dataset) -> list[slice]:
    """The start and end rest windows (row slices) of a dataset; empty when too short."""
    scale = ds.dt if ds.sample_kind == "increment" else 1.0
    w = ds.gyro / scale
    n = ds.n
    one_s = max(int(round(ds.rate_hz)), 2)
    margin = int(round(MARGIN_S * ds.rate_hz))
    out = []
    for ref, order in ((w[:one_s].mean(0), np.arange(n)),
                       (w[-one_s:].mean(0), np.arange(n)[::-1])):
        moving = np.flatnonzero(np.max(np.abs(w[order] - ref), axis=1) > RATE_THRESHOLD)
        k = int(moving[0]) if moving.size else n
        k -= margin
        if k >= MIN_REST_S * ds.rate_hz:
            out.append(slice(0, k) if order[0] == 0 else slice(n - k, n))
    if len(out) == 2 and out[0].stop > out[1].start:  # no motion at all: one window
        out = [slice(0, n)]
    return out


@dataclass(frozen=True)
class RestBlocks:
    """One dataset's share of :func:`measure_noise`: per block the detrended sum of squares
    (b, 6) and degrees of freedom (b,), and its number of rest windows (so a solve can
    measure the noise one dataset at a time)."""

    ss: np.ndarray
    dof: np.ndarray
    windows: int


def rest_blocks(ds: Dataset, windows: list[slice] | None = None) -> RestBlocks:
    """The rest blocks of one dataset (``windows``: its :func:`rest_windows`, if known)."""
    per = np.sqrt(ds.dt) if ds.sample_kind == "rate" else 1.0 / np.sqrt(ds.dt)
    x = np.hstack([ds.gyro, ds.accel]) * per  # density units once squared per sample
    nb = max(int(round(BLOCK_S * ds.rate_hz)), 4)
    blocks_ss, blocks_dof = [], []
    wins = rest_windows(ds) if windows is None else windows
    for sl in wins:
        for k0 in range(sl.start, sl.stop - nb + 1, nb):
            y = x[k0:k0 + nb]
            t = np.arange(nb, dtype=float)
            t -= t.mean()
            yc = y - y.mean(0)
            r = yc - np.outer(t, (t @ yc) / (t @ t))
            blocks_ss.append(np.sum(r * r, axis=0))
            blocks_dof.append(nb - 2)
    return RestBlocks(np.array(blocks_ss).reshape(-1, 6), np.array(blocks_dof, dtype=float),
                      len(wins))


def measure_noise(datasets: Sequence[Dataset]) -> MeasuredNoise | None:
    """Pooled per-axis white-noise densities from every rest window; None without rests."""
    return pool_rest_blocks([rest_blocks(ds) for ds in datasets])


def pool_rest_blocks(parts: Sequence[RestBlocks]) -> MeasuredNoise | None:
    """:func:`measure_noise` from the datasets' :func:`rest_blocks`."""
    windows = sum(p.windows for p in parts)
    blocks_ss = [row for p in parts for row in p.ss]
    blocks_dof = [d for p in parts for d in p.dof]
    if not blocks_ss:
        return None
    bss = np.array(blocks_ss)
    bdof = np.array(blocks_dof, dtype=float)
    bvar = bss / bdof[:, None]
    keep = np.all(bvar <= REJECT * np.median(bvar, axis=0), axis=1)
    ss = bss[keep].sum(0)
    dof = int(bdof[keep].sum())
    if dof < 10:
        return None
    var = ss / dof
    lo_q, hi_q = chi2.ppf(0.975, dof), chi2.ppf(0.025, dof)
    dens = np.sqrt(var)
    interval = np.stack([np.sqrt(ss / lo_q), np.sqrt(ss / hi_q)], axis=-1)
    return MeasuredNoise(dens[:3], dens[3:], interval[:3], interval[3:], dof, windows)
