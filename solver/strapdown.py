"""Stationary-site strapdown navigation from a plate pose (paper Eq 10-18, fourth order).

    dC_nb/dt = C_nb [w_ib^b x] - [w_ie^n x] C_nb        (no transport rate)
    dv^n/dt  = C_nb f^b + g^n - 2 w_ie^n x v^n           (Coriolis kept, v(0) = 0)

Because the Earth-rate term multiplies from the left and the body rate from the right, the
attitude splits exactly: C_nb(t) = exp(-[w_ie x] t) A(t) with A(t) = C_nb(0) U(t) and
dU/dt = U [w_ib^b x].  U advances per sample interval by fourth-order Magnus with the rates
interpolated at the two Gauss points (six-point Lagrange, :mod:`solver.interp`); the chain of
interval rotations is a vectorized prefix product of quaternions.  The velocity integral uses
two-point Gauss-Legendre quadrature per interval with attitudes at the Gauss points from
partial Magnus steps, and the Coriolis term is solved exactly with the integrating factor
exp(2 [w_ie x] t).  On the paper's sea motion at 4x amplitude, 100 Hz, 56 s, a perfect IMU
closes far below 1e-3 arcsec and 1e-3 mm/s (see tests/test_strapdown.py).

The nominal trajectory quantities at the Gauss points are returned for the linear error model
(:mod:`solver.sensitivity`), which integrates on the same nodes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.campaign import Dataset
from solver.earth import Site
from solver.interp import IntervalInterpolator
from solver.model import Calibration
from solver.rotation import (
    dcm_to_quat,
    exp_so3,
    quat_cumprod,
    quat_from_rotvec,
    quat_mul,
    quat_to_dcm,
)

SQ3 = np.sqrt(3.0)
G1, G2 = 0.5 - SQ3 / 6.0, 0.5 + SQ3 / 6.0
# Fractions inside an interval: the two Gauss points, then the Gauss points of the partial
# intervals [0, G1 h] and [0, G2 h] (for attitudes at the velocity quadrature nodes).
FRACTIONS = np.array([G1, G2, G1 * G1, G1 * G2, G2 * G1, G2 * G2])


def _magnus(w_a: np.ndarray, w_b: np.ndarray, tau: float | np.ndarray) -> np.ndarray:
    """Fourth-order Magnus rotation vector over an interval of length tau from the rates at
    its two Gauss points (body frame, right multiplication: dU = U [w x] dt)."""
    tau = np.asarray(tau)[..., None] if np.ndim(tau) else tau
    return 0.5 * tau * (w_a + w_b) + (SQ3 / 12.0) * tau * tau * np.cross(w_a, w_b)


@dataclass(frozen=True)
class NavResult:
    """End state of one navigated dataset and the nominal trajectory at Gauss points.

    Node arrays have shape (n_intervals, 2, ...): node 0 at G1, node 1 at G2 of each interval.
    """

    C_end: np.ndarray  # (3, 3) C_nb at the dataset end
    v_end: np.ndarray  # (3,) velocity at the end [m/s]
    duration: float
    h: float
    node_t: np.ndarray  # (n, 2) times of the Gauss nodes
    node_A: np.ndarray  # (n, 2, 3, 3) A = exp([w_ie x] t) C_nb at the nodes
    node_f: np.ndarray  # (n, 2, 3) calibrated specific force at the nodes (body)
    v_t: np.ndarray | None = None  # (n + 1,) interval boundary times (keep_trace)
    v: np.ndarray | None = None  # (n + 1, 3) velocity at the boundaries (keep_trace)
    C: np.ndarray | None = None  # (n + 1, 3, 3) attitude at the boundaries (keep_trace)


def earth_rotation(site: Site, t: np.ndarray, factor: float = 1.0) -> np.ndarray:
    """exp(factor [w_ie x] t) for an array of times, shape t.shape + (3, 3)."""
    return exp_so3(factor * np.asarray(t)[..., None] * site.omega_ie_n)


def calibrated_mean_rates(ds: Dataset, cal: Calibration) -> tuple[np.ndarray, np.ndarray]:
    """Calibrated rates and forces per sample (mean rates for increments), SI."""
    scale = ds.dt if ds.kind == "increment" else 1.0
    w_c = cal.gyro_rates(ds.gyro / scale)
    f_c = cal.accel_forces(ds.accel / scale, w_c)
    return w_c, f_c


def navigate(
    ds: Dataset, cal: Calibration, C0: np.ndarray, site: Site, keep_trace: bool = False
) -> NavResult:
    """Navigate ``ds`` with calibration ``cal`` from attitude ``C0`` and zero velocity."""
    h = ds.dt
    w_c, f_c = calibrated_mean_rates(ds, cal)
    interp = IntervalInterpolator(ds.n, ds.kind, FRACTIONS)
    w = interp(w_c)  # (6, n, 3)
    n = interp.n_intervals

    # Attitude: interval rotations, then their running product (prefix scan).
    dq = quat_from_rotvec(_magnus(w[0], w[1], h))
    q0 = dcm_to_quat(np.asarray(C0, dtype=float))
    qA = np.empty((n + 1, 4))
    qA[0] = q0
    qA[1:] = quat_mul(q0[None, :], quat_cumprod(dq))
    A_bound = quat_to_dcm(qA)  # (n + 1, 3, 3) at t_j

    # Attitudes at the Gauss nodes from partial Magnus steps out of each interval start.
    U1 = exp_so3(_magnus(w[2], w[3], G1 * h))
    U2 = exp_so3(_magnus(w[4], w[5], G2 * h))
    node_A = np.stack([A_bound[:-1] @ U1, A_bound[:-1] @ U2], axis=1)  # (n, 2, 3, 3)
    node_f = np.moveaxis(IntervalInterpolator(ds.n, ds.kind, FRACTIONS[:2])(f_c), 0, 1)
    t0 = np.arange(n) * h
    node_t = t0[:, None] + np.array([G1, G2])[None, :] * h

    # Velocity with the integrating factor: v(T) = E2(-T) sum_nodes (h/2) E2(s)[C f + g](s),
    # where E2(s) = exp(2 [w_ie x] s) and C(s) = E1(-s) A(s), so E2(s) C(s) = E1(s) A(s).
    E1 = earth_rotation(site, node_t, 1.0)
    E2 = earth_rotation(site, node_t, 2.0)
    Af = np.einsum("nkij,nkj->nki", node_A, node_f)
    integrand = np.einsum("nkij,nkj->nki", E1, Af) + E2 @ site.g_n  # (n, 2, 3)
    T = n * h
    ET = earth_rotation(site, np.array(T), -2.0)
    contrib = 0.5 * h * integrand.sum(axis=1)  # (n, 3)
    v_end = ET @ contrib.sum(axis=0)
    C_end = earth_rotation(site, np.array(T), -1.0) @ A_bound[-1]

    v_t = v = C = None
    if keep_trace:
        v_t = np.arange(n + 1) * h
        cum = np.vstack([np.zeros(3), np.cumsum(contrib, axis=0)])
        v = np.einsum("nij,nj->ni", earth_rotation(site, v_t, -2.0), cum)
        C = earth_rotation(site, v_t, -1.0) @ A_bound
    return NavResult(C_end, v_end, T, h, node_t, node_A, node_f, v_t, v, C)
