"""The exact outputs of an IMU on a trajectory, and the truth calibration inverted.

Truth (stationary site, rotation about the measurement point, no transport rate):
    omega_ib_b = omega_nb_b + C_nb^T omega_ie_n,      f_b = C_nb^T (-g_n)   (f^n = [0, 0, -g]).
Increments are the exact integrals of these over each sample interval (Gauss-Legendre on
every interval, split where the motion is only piecewise smooth).  The truth calibration is
inverted with ``Calibration.invert``'s formulas, row by row (no BLAS kernels whose last bit
depends on the array size), so a stream cut into chunks gives the same rows as one call.
A temperature-dependent truth is a :class:`ThermalTruth`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.campaign import SAMPLE_KINDS
from solver.earth import Site
from solver.model import Calibration
from solver.motion import Trajectory
from solver.units import ARCSEC, DEG_PER_H, MM, PPM, UG

GL_NODES = 4  # per sample interval: relative quadrature error < 1e-15 up to ~3 rad/s at 100 Hz
RATE_RANGE_HZ = (1.0, 10000.0)


def check_kind_rate(sample_kind: str, rate_hz: float) -> None:
    if sample_kind not in SAMPLE_KINDS:
        raise ValueError(f"sample kind {sample_kind!r}: allowed {list(SAMPLE_KINDS)}")
    lo, hi = RATE_RANGE_HZ
    if not (np.isfinite(rate_hz) and lo <= rate_hz <= hi):
        raise ValueError(f"sample rate {rate_hz!r} Hz: allowed {lo:g} to {hi:g} Hz")


def true_imu(traj: Trajectory, site: Site, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact (omega_ib_b (N,3), f_b (N,3)) at times t (s from the trajectory start)."""
    C, w = traj.state(t)
    return w + _to_body(C, site.omega_ie_n), _to_body(C, -site.g_n)


def _to_body(C: np.ndarray, v: np.ndarray) -> np.ndarray:
    """C^T v, elementwise: a chunked stream must compute each row exactly as an unchunked one,
    and BLAS kernels differ by array size in the last bit, hence no matmul/einsum here."""
    return C[:, 0, :] * v[0] + C[:, 1, :] * v[1] + C[:, 2, :] * v[2]


def rows_times(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x @ M for x (N,3), elementwise so each row is independent of N."""
    return x[:, 0:1] * M[0] + x[:, 1:2] * M[1] + x[:, 2:3] * M[2]


def invert_rows(cal: Calibration, gyro: np.ndarray, accel: np.ndarray, sample_kind: str, dt: float):
    """``Calibration.invert`` (same formulas, same fixed-point count) with row-independent
    arithmetic, so a chunked stream reproduces the unchunked one bit for bit."""
    scale = dt if sample_kind == "increment" else 1.0
    w_t, f_t = gyro / scale, accel / scale
    Mi = np.linalg.inv(cal.gyro_matrix).T
    b, e = cal.gyro_bias, cal.gyro_quadratic
    w_r = rows_times(w_t - b, Mi)
    for _ in range(4):
        w_r = rows_times(w_t - b - e * w_r**2, Mi)
    Ai = np.linalg.inv(cal.accel_matrix).T
    s = w_t * w_t
    cent = (s[:, 0:1] + s[:, 1:2] + s[:, 2:3]) - s
    f_r = rows_times(f_t - cal.accel_bias - cal.lever_arm * cent, Ai)
    return w_r * scale, f_r * scale


def invert_rows_varying(V: np.ndarray, gyro: np.ndarray, accel: np.ndarray, sample_kind: str,
                        dt: float):
    """``invert_rows`` with a calibration vector per row, ``V`` (N, 30) (a calibration that
    moves with temperature): the same formulas, per-row matrices."""
    scale = dt if sample_kind == "increment" else 1.0
    w_t, f_t = gyro / scale, accel / scale
    gi = [5 * i + j for i in range(3) for j in range(3)]
    Mg = V[:, gi].reshape(-1, 3, 3)
    Ma = V[:, [15 + k for k in gi]].reshape(-1, 3, 3)
    b, e = V[:, [3, 8, 13]], V[:, [4, 9, 14]]
    Mgi, Mai = np.linalg.inv(Mg), np.linalg.inv(Ma)
    w_r = np.einsum("nij,nj->ni", Mgi, w_t - b)
    for _ in range(4):
        w_r = np.einsum("nij,nj->ni", Mgi, w_t - b - e * w_r**2)
    s = w_t * w_t
    cent = (s[:, 0:1] + s[:, 1:2] + s[:, 2:3]) - s
    f_r = np.einsum("nij,nj->ni", Mai, f_t - V[:, [18, 23, 28]] - V[:, [19, 24, 29]] * cent)
    return w_r * scale, f_r * scale


@dataclass(frozen=True)
class ThermalTruth:
    """Temperature dependence of the true calibration (SI per degC^p, rows p = 1, 2, ...):
    k(T) = k + sum_p coefficients[p-1] (T - reference_c)^p, k the campaign's truth."""

    coefficients: np.ndarray  # (order, 30)
    reference_c: float = 25.0

    def __post_init__(self) -> None:
        c = np.atleast_2d(np.asarray(self.coefficients, dtype=float))
        if c.ndim != 2 or c.shape[1] != 30 or not np.all(np.isfinite(c)):
            raise ValueError("ThermalTruth.coefficients: expected finite (order, 30)")
        object.__setattr__(self, "coefficients", c)

    def vectors(self, base: Calibration, temp_c: np.ndarray) -> np.ndarray:
        """(N, 30) calibration vectors at temperatures ``temp_c`` (N,)."""
        dT = np.asarray(temp_c, dtype=float)[:, None] - self.reference_c
        V = np.repeat(base.vector[None, :], dT.shape[0], axis=0)
        for p, row in enumerate(self.coefficients, start=1):
            V = V + row[None, :] * dT**p
        return V

    def at(self, base: Calibration, temp_c: float) -> Calibration:
        return Calibration(self.vectors(base, np.array([temp_c]))[0])


# Typical temperature coefficients of FOG / Q-Flex units, SI per degC, by parameter group.
TYPICAL_THERMAL = {"gyro_scale": 2 * PPM, "gyro_misalignment": 0.5 * ARCSEC,
                   "gyro_bias": 0.005 * DEG_PER_H, "gyro_quadratic": 0.5 * PPM,
                   "accel_scale": 10 * PPM, "accel_misalignment": 0.5 * ARCSEC,
                   "accel_bias": 20 * UG, "accel_lever_arm": 0.1 * MM}


def typical_thermal_truth(rng: np.random.Generator, order: int = 1,
                          reference_c: float = 25.0) -> ThermalTruth:
    """Random signs, 0.5-1.5x the typical size per degC (k2: a tenth of it per degC^2)."""
    from solver.model import PARAM_GROUPS

    mag = np.array([TYPICAL_THERMAL[g] for g in PARAM_GROUPS])
    return ThermalTruth(np.array([rng.choice([-1.0, 1.0], 30) * mag * rng.uniform(0.5, 1.5, 30)
                                  / 10.0**p for p in range(order)]), reference_c)


def true_increments(
    traj: Trajectory, site: Site, rate_hz: float, n: int, first: int = 0, nodes: int = GL_NODES,
    raw: Calibration | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact (dtheta (n,3), dv (n,3)) over ((first+j) h, (first+j+1) h], j = 0..n-1.

    ``raw``: integrate instead the raw instantaneous outputs of a sensor with that
    calibration (its model inverted at every quadrature node; an (n, 30) array: one
    calibration vector per interval, as ``invert_rows_varying``): an integrating sensor
    integrates its instantaneous output, so the gyro quadratic and the accelerometer size
    effect act on the instantaneous rate, not on the interval's mean rate.

    Interval edges are computed from integer indices, so a stream cut into chunks gets the
    same numbers bit for bit.
    """
    h = 1.0 / rate_hz
    x, wts = np.polynomial.legendre.leggauss(nodes)
    j = np.arange(first, first + n, dtype=float)
    a = j * h
    b = (j + 1.0) * h
    # Midpoints and the exact half-width h/2 (not (b - a)/2, which carries the rounding of
    # t ~ 56 s into the width: 1e-13 relative at 100 Hz).
    out = _gl(traj, site, (j + 0.5) * h, np.full(n, 0.5 * h), x, wts, raw)
    # Intervals holding breakpoints (integrand only C^1 or C^2 there): integrate piecewise.
    cuts: dict[int, list[float]] = {}
    for bp in traj.breakpoints:
        k = int(np.floor(bp * rate_hz)) - first
        for kk in (k - 1, k, k + 1):
            if 0 <= kk < n and a[kk] < bp < b[kk] and min(bp - a[kk], b[kk] - bp) > 1e-12 * h:
                cuts.setdefault(kk, []).append(float(bp))
    for kk, pts in cuts.items():
        edges = np.array([a[kk], *sorted(pts), b[kk]])
        mids, halves = 0.5 * (edges[:-1] + edges[1:]), 0.5 * np.diff(edges)
        raw_k = raw[kk:kk + 1].repeat(mids.size, axis=0) if isinstance(raw, np.ndarray) else raw
        out[kk] = _gl(traj, site, mids, halves, x, wts, raw_k).sum(axis=0)
    return out[:, :3].copy(), out[:, 3:].copy()


def _gl(traj: Trajectory, site: Site, mid: np.ndarray, half: np.ndarray, x, wts,
        raw: Calibration | np.ndarray | None = None) -> np.ndarray:
    """Gauss-Legendre integral of [omega_ib_b, f_b] (or the raw outputs of a sensor with
    calibration ``raw``) over each [mid - half, mid + half]."""
    t = (mid[:, None] + half[:, None] * x[None, :]).ravel()
    om, f = true_imu(traj, site, t)
    if isinstance(raw, np.ndarray):
        om, f = invert_rows_varying(np.repeat(raw, x.shape[0], axis=0), om, f, "rate", 1.0)
    elif raw is not None:
        om, f = invert_rows(raw, om, f, "rate", 1.0)
    vals = np.concatenate([om, f], axis=1).reshape(mid.shape[0], x.shape[0], 6)
    acc = wts[0] * vals[:, 0]
    for k in range(1, x.shape[0]):
        acc = acc + wts[k] * vals[:, k]
    return half[:, None] * acc


def true_samples(
    traj: Trajectory, site: Site, sample_kind: str, rate_hz: float, n: int, first: int = 0,
    raw: Calibration | np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """True samples of either kind (timing as in :mod:`solver.campaign`); ``raw`` as in
    :func:`true_increments` (increment kind only)."""
    if sample_kind == "rate":
        t = np.arange(first, first + n, dtype=float) / rate_hz
        return true_imu(traj, site, t)
    return true_increments(traj, site, rate_hz, n, first, raw=raw)


# --- sensor error options -------------------------------------------------------------------
