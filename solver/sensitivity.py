"""Linear error model (paper Eq 16, 22-26) and the end-error covariance of one dataset.

End errors of a dataset are the 6-vector e = [psi; dv]: psi is the nav-frame rotation vector
of the end attitude error, C_nav(T) = exp([psi x]) C_plate, and dv the end velocity.  (The
paper stacks the 9 DCM elements; they carry only 3 independent attitude errors, so psi is the
honest measurement.)  To first order in a calibration correction dk,

    d psi/dt = C dw - w_ie x psi,                 dw = dw_c/dk dk
    d dv/dt  = -[F x] psi + C df - 2 w_ie x dv,   df = df_c/dk dk,  F = C f (nav frame)

Both are integrated in closed form with the integrating factors exp(-[w_ie x] t) and
exp(-2 [w_ie x] t) on the Gauss nodes of the navigation (:mod:`solver.strapdown`), using the
per-sample Jacobians of the model interpolated exactly like the samples themselves, so the
12x30 -> 6x30 sensitivity is analytic (no finite differences) and matches the nonlinear
navigation to its own accuracy.  Note exp([w_ie x] s) C(s) = A(s), the nodes' A.

The same machinery propagates white gyro noise (ARW), white accelerometer noise (VRW) and the
plate-repeatability offset (the IMU sits at exp([eps x]) C_plate at start and end of a dataset)
into the 6x6 covariance of e along the dataset's own trajectory: the weights that reach the
Cramer-Rao bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.campaign import Dataset, NoiseModel
from solver.earth import Site
from solver.interp import IntervalInterpolator
from solver.model import Calibration, accel_jacobian, gyro_jacobian
from solver.rotation import skew
from solver.strapdown import FRACTIONS, NavResult, calibrated_mean_rates, earth_rotation


@dataclass(frozen=True)
class Linearization:
    """Sensitivity (6, 30) of [psi; dv] at the dataset end, and the 6x6 noise covariance."""

    jacobian: np.ndarray
    covariance: np.ndarray


def linearize(
    ds: Dataset, cal: Calibration, nav: NavResult, site: Site, noise: NoiseModel | None
) -> Linearization:
    h = nav.h
    scale = ds.dt if ds.kind == "increment" else 1.0
    w_r = ds.gyro / scale
    f_r = ds.accel / scale
    w_c, _ = calibrated_mean_rates(ds, cal)
    Jg = gyro_jacobian(w_r)  # (N, 3, 15)
    Jf = accel_jacobian(f_r, w_c, cal.lever_arm, Jg)  # (N, 3, 30)
    interp = IntervalInterpolator(ds.n, ds.kind, FRACTIONS[:2])
    n = interp.n_intervals
    # Interpolate the Jacobians exactly as the navigation interpolates the samples.
    Jg_nodes = np.moveaxis(interp(Jg.reshape(ds.n, 45)), 0, 1).reshape(n, 2, 3, 15)
    Jf_nodes = np.moveaxis(interp(Jf.reshape(ds.n, 90)), 0, 1).reshape(n, 2, 3, 30)

    T = nav.duration
    wq = 0.5 * h  # Gauss-Legendre weight of each node
    A = nav.node_A
    E1 = earth_rotation(site, nav.node_t, 1.0)
    E1T = earth_rotation(site, np.array(T), -1.0)
    E2T = earth_rotation(site, np.array(T), -2.0)

    # psi(s) = E1(-s) Q(s), Q(s) = int_0^s A dw.  AJ at the nodes:
    AJg = np.einsum("nkij,nkjp->nkip", A, Jg_nodes)  # (n, 2, 3, 15)
    per_interval = wq * AJg.sum(axis=1)  # (n, 3, 15)
    Q_start = np.concatenate([np.zeros((1, 3, 15)), np.cumsum(per_interval, axis=0)[:-1]])
    Q_end = Q_start + per_interval
    frac = np.array([FRACTIONS[0], FRACTIONS[1]])[None, :, None, None]
    Q_nodes = Q_start[:, None] + frac * (Q_end - Q_start)[:, None]  # linear inside interval

    # dv(T) = E2(-T) int E2(s) [-[F x] psi + C df] ds, E2(s) C(s) = E1(s) A(s),
    # and E2(s) [F x] E1(-s) = M(s) with F = C f.
    F = np.einsum("nkij,nkjl,nkl->nki", np.swapaxes(E1, -1, -2), A, nav.node_f)  # C = E1(-s) A
    E2 = earth_rotation(site, nav.node_t, 2.0)
    M = E2 @ skew(F) @ np.swapaxes(E1, -1, -2)  # (n, 2, 3, 3)
    dv_gyro = -wq * np.einsum("nkij,nkjp->ip", M, Q_nodes)
    E1A = E1 @ A
    dv_force = wq * np.einsum("nkij,nkjp->ip", E1A, Jf_nodes)

    J = np.zeros((6, 30))
    J[:3, :15] = E1T @ Q_end[-1]
    J[3:, :] = E2T @ dv_force
    J[3:, :15] += E2T @ dv_gyro

    cov = end_error_covariance(M, wq, T, E1T, E2T, noise)
    return Linearization(J, cov)


def end_error_covariance(
    M: np.ndarray, wq: float, T: float, E1T: np.ndarray, E2T: np.ndarray, noise: NoiseModel | None
) -> np.ndarray:
    """6x6 covariance of [psi; dv] at the end from ARW, VRW and the plate offset.

    Gyro noise n(u) enters psi as E1(-T) A(u) n(u) du and dv as -E2(-T) K(u) A(u) n(u) du with
    K(u) = int_u^T M(s) ds; A is a rotation, so A n is white with the same intensity."""
    if noise is None:
        return np.eye(6)
    Mw = wq * M.reshape(-1, 3, 3)  # node-weighted
    # K at each node: sum of the nodes after it plus half of its own (midpoint of the cell).
    K = np.cumsum(Mw[::-1], axis=0)[::-1] - 0.5 * Mw
    K_int = wq * K.sum(axis=0)  # int K du
    KK_int = wq * np.einsum("nij,nkj->ik", K, K)  # int K K^T du
    K0 = Mw.sum(axis=0)  # K(0)
    arw2, vrw2, p2 = noise.arw**2, noise.vrw**2, noise.plate_sigma**2
    cov = np.zeros((6, 6))
    cov[:3, :3] = arw2 * T * np.eye(3)
    cov[3:, 3:] = arw2 * E2T @ KK_int @ E2T.T + vrw2 * T * np.eye(3)
    cross = -arw2 * E1T @ K_int.T @ E2T.T  # cov(psi, dv)
    cov[:3, 3:] = cross
    cov[3:, :3] = cross.T
    # Plate offset eps: psi(0) = -eps; the end residual is psi(T) + eps.
    B = np.vstack([np.eye(3) - E1T, E2T @ K0])
    cov += p2 * B @ B.T
    return 0.5 * (cov + cov.T)
