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

from solver.campaign import NoiseModel
from solver.model import Calibration
from solver.rotation import exp_so3, skew
from solver.strapdown import NavResult, Prepared


@dataclass(frozen=True)
class Linearization:
    """Sensitivity (6, 30) of [psi; dv] at the dataset end, and the 6x6 noise covariance."""

    jacobian: np.ndarray
    covariance: np.ndarray


def linearize(
    p: Prepared, cal: Calibration, nav: NavResult, noise: NoiseModel | None
) -> Linearization:
    """Analytic sensitivity and noise covariance of one navigated dataset.

    The model's Jacobian is linear in the raw samples, row i of d w_c/d k_gyro being
    [w_r, 1, w_r,i^2] in columns 5i..5i+4, so its interpolated values at the nodes come from
    the prepared interpolated raw series, and every integral below is one small matrix
    product over the nodes."""
    # Two Gauss nodes per interval with their exact attitudes: the integrands oscillate
    # with the motion and largely cancel, so a midpoint rule's O(h^2) error would show.
    n2 = 2 * p.n
    wq = 0.5 * p.h  # Gauss-Legendre weight of each node
    A = (nav.A[:-1, None] @ exp_so3(nav.node_phi)).reshape(n2, 3, 3)
    E1 = p.E1.reshape(n2, 3, 3)
    w_raw = np.moveaxis(p.w_r[:2], 0, 1).reshape(n2, 3)
    w2_raw = np.moveaxis(p.w2_r[:2], 0, 1).reshape(n2, 3)
    f_raw = np.moveaxis(p.f_r, 0, 1).reshape(n2, 3)
    H = nav.node_H.reshape(n2, 3)
    w_cal = nav.node_w.reshape(n2, 3)
    f_cal = nav.node_f.reshape(n2, 3)
    ones = np.ones((n2, 1))
    ug = [np.hstack([w_raw, ones, w2_raw[:, i : i + 1]]) for i in range(3)]  # (n2, 5)
    ua = [np.hstack([f_raw, ones, H[:, i : i + 1]]) for i in range(3)]

    # psi(T) = E1(-T) int A dw.
    S_psi = np.hstack([wq * A[:, :, i].T @ ug[i] for i in range(3)])  # (3, 15)
    # dv(T) = E2(-T) int [E1 A df - M psi] with M(s) = E1(s) [(A f)(s) x]; swapping the
    # order of the double integral, the psi part is -int K(u) A(u) dw(u), K(u) = int_u^T M.
    Af = (A @ f_cal[..., None])[..., 0]
    M = E1 @ skew(Af)
    K = _tail_integral(wq * M)
    KA = K @ A
    dv = np.zeros((3, 30))
    E1A = E1 @ A
    r = cal.lever_arm
    for i in range(3):
        dv[:, 5 * i : 5 * i + 5] = -wq * KA[:, :, i].T @ ug[i]
        dv[:, 15 + 5 * i : 20 + 5 * i] = wq * E1A[:, :, i].T @ ua[i]
        # Lever arm: df_j = r_j * 2 w_m dw_m for every m != j (calibrated rates).
        c = r * (np.arange(3) != i)
        G = 2.0 * w_cal[:, i : i + 1] * (E1A @ c)
        dv[:, 5 * i : 5 * i + 5] += wq * G.T @ ug[i]
    J = np.zeros((6, 30))
    J[:3, :15] = p.E1T @ S_psi
    J[3:] = p.E2T @ dv
    cov = end_error_covariance(wq * M, K, wq, p.duration, p.E1T, p.E2T, noise)
    return Linearization(J, cov)


def _tail_integral(Mw: np.ndarray) -> np.ndarray:
    """K at each node: the weighted nodes after it plus half of its own (midpoint rule)."""
    return np.cumsum(Mw[::-1], axis=0)[::-1] - 0.5 * Mw


def end_error_covariance(
    Mw: np.ndarray, K: np.ndarray, wq: float, T: float, E1T: np.ndarray, E2T: np.ndarray,
    noise: NoiseModel | None,
) -> np.ndarray:
    """6x6 covariance of [psi; dv] at the end from ARW, VRW and the plate offset.

    Gyro noise n(u) enters psi as E1(-T) A(u) n(u) du and dv as -E2(-T) K(u) A(u) n(u) du with
    K(u) = int_u^T M(s) ds; A is a rotation, so A n is white with the same intensity."""
    if noise is None:
        return np.eye(6)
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
