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
from solver.model import Calibration, centripetal
from solver.rotation import skew
from solver.strapdown import NavResult, Prepared, node_selection


@dataclass(frozen=True)
class Linearization:
    """Sensitivity (6, 30) of [psi; dv] at the dataset end, and the 6x6 noise covariance."""

    jacobian: np.ndarray
    covariance: np.ndarray  # identity when no noise model is given or it was not asked for
    # (6, 3) of the start and the end lock: the IMU seated at exp([eps x]) C_plate at the
    # start moves e by plate_start @ eps, at the end by plate_end @ eps (nav-frame eps).
    plate_start: np.ndarray | None = None
    plate_end: np.ndarray | None = None

    @property
    def plate(self) -> np.ndarray:
        """(6, 3): the same offset at both locks (a plate pose surveyed wrongly)."""
        assert self.plate_start is not None and self.plate_end is not None
        return self.plate_start + self.plate_end


def linearize(
    p: Prepared, cal: Calibration, nav: NavResult, noise: NoiseModel | None,
    covariance: bool = True,
) -> Linearization:
    """Analytic sensitivity and noise covariance of one navigated dataset.

    The model's Jacobian is linear in the raw samples, row i of d w_c/d k_gyro being
    [w_r, 1, w_r,i^2] in columns 5i..5i+4, so its interpolated values at the nodes come from
    the prepared interpolated raw series.  The Earth factor is split as
    E1(s) = I + sin(a) Ku + (1 - cos a) Ku^2 with a constant Ku (the last term, ~1e-5, is
    dropped), so every integral is a few
    (3 x nodes) @ (nodes x 5) products and row-wise cross products: no per-node 3x3 algebra."""
    # The integrands are smooth and, the IMU resting on its plate at both ends, have
    # vanishing derivatives there, so the trapezoid rule on the interval boundaries (where
    # the navigation's attitudes are exact) is accurate far beyond its nominal order; the
    # tail (inner) integrals keep an O(h^2) error, ~1e-4 relative at 100 Hz.  Above
    # LIN_RATE_HZ every m-th boundary is used.
    idx, wn, hn = node_selection(p.n, p.h)  # == p.lin_idx, where p holds the raw values
    n2 = idx.size
    A = nav.A if idx.size == nav.A.shape[0] else nav.A[idx]  # every boundary: no copy
    cols = [np.ascontiguousarray(A[:, :, i]) for i in range(3)]  # A e_i, (n2, 3)
    Ku = p.Ku
    sin_a = p.b_sin[:, None]
    ws = wn * sin_a
    w_raw, w2_raw, f_raw = p.b_w, p.b_w2, p.b_f
    w_cal = w_raw @ cal.gyro_matrix.T + cal.gyro_bias + cal.gyro_quadratic * w2_raw
    H = centripetal(w_cal)
    f_cal = f_raw @ cal.accel_matrix.T + cal.accel_bias + cal.lever_arm * H
    ug = np.empty((3, n2, 5))  # rows of d w_c / d k_gyro per axis: [w_r, 1, w_r,i^2]
    ug[:, :, :3] = w_raw
    ug[:, :, 3] = 1.0
    ug[:, :, 4] = w2_raw.T
    ua = np.empty((3, n2, 5))  # rows of d f_c / d k_accel per axis: [f_r, 1, H_i]
    ua[:, :, :3] = f_raw
    ua[:, :, 3] = 1.0
    ua[:, :, 4] = H.T
    # E1(s) = I + sin(a) Ku + (1 - cos a) Ku^2; the last term is below (w_ie T)^2 / 2 ~ 1e-5
    # of the others and is dropped here (the navigation keeps it).

    def e1_sum(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """sum_nodes w E1(s) x(s) u(s)^T for x (n2, 3), u (n2, k)."""
        return (wn * x).T @ u + Ku @ ((ws * x).T @ u)

    # psi(T) = E1(-T) int A dw.
    S_psi = np.hstack([(wn * cols[i]).T @ ug[i] for i in range(3)])  # (3, 15)
    # dv(T) = E2(-T) int [E1 A df - M psi], M(s) = E1(s) [(A f)(s) x].  Swapping the order of
    # the double integral, the psi part is -int K(u) A(u) dw(u) with the tail integral
    # K(u) = int_u^T M = [t0 x] + Ku [t1 x], t_k tail integrals of the weighted A f.
    Af = cols[0] * f_cal[:, 0:1] + cols[1] * f_cal[:, 1:2] + cols[2] * f_cal[:, 2:3]  # A f
    t0, t1 = _tail(Af, wn, hn), _tail(sin_a * Af, wn, hn)
    dv = np.zeros((3, 30))
    r = cal.lever_arm
    for i in range(3):
        a = cols[i]
        dv[:, 5 * i : 5 * i + 5] = -(
            (wn * _cross(t0, a)).T @ ug[i] + Ku @ ((wn * _cross(t1, a)).T @ ug[i])
        )
        dv[:, 15 + 5 * i : 20 + 5 * i] = e1_sum(a, ua[i])
        # Lever arm: df_j = r_j * 2 w_m dw_m for every m != j (calibrated rates).
        c = r * (np.arange(3) != i)
        y = cols[0] * c[0] + cols[1] * c[1] + cols[2] * c[2]  # A c
        dv[:, 5 * i : 5 * i + 5] += e1_sum(2.0 * w_cal[:, i : i + 1] * y, ug[i])
    J = np.zeros((6, 30))
    J[:3, :15] = p.E1T @ S_psi
    J[3:] = p.E2T @ dv
    K0 = skew((wn * Af).sum(0)) + Ku @ skew((ws * Af).sum(0))
    B_start = np.vstack([-p.E1T, p.E2T @ K0])
    B_end = np.vstack([np.eye(3), np.zeros((3, 3))])
    cov = None if noise is None or not covariance else _covariance(
        t0, t1, wn, Ku, p.duration, p.E1T, p.E2T, noise, B_start, B_end)
    return Linearization(J, np.eye(6) if cov is None else cov, B_start, B_end)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _tail(x: np.ndarray, w: np.ndarray, half_next: np.ndarray) -> np.ndarray:
    """Trapezoid integral of x from each node to the end: the weighted nodes from it on, with
    the node's own weight replaced by half the step to the next node."""
    wx = w * x
    return np.cumsum(wx[::-1], axis=0)[::-1] - wx + half_next * x


def _covariance(t0, t1, wn, Ku, T, E1T, E2T, noise: NoiseModel, B_start, B_end):
    """6x6 covariance of [psi; dv] at the end from ARW, VRW and the plate offset.

    Gyro noise n(u) enters psi as E1(-T) A(u) n(u) du and dv as -E2(-T) K(u) A(u) n(u) du;
    A is a rotation, so A n is white with the same intensity: only int K and int K K^T
    matter."""
    def kmat(a0, a1):
        return skew(a0) + Ku @ skew(a1)

    # Per-node K for int K K^T (constant matrices act from the left).
    Kn = skew(t0) + np.matmul(Ku, skew(t1))
    X = (Kn * np.sqrt(wn)[:, :, None]).transpose(1, 0, 2).reshape(3, -1)
    KK_int = X @ X.T
    K_int = kmat((wn * t0).sum(0), (wn * t1).sum(0))
    arw2, vrw2, p2 = noise.arw**2, noise.vrw**2, noise.plate_sigma**2
    cov = np.zeros((6, 6))
    cov[:3, :3] = arw2 * T * np.eye(3)
    cov[3:, 3:] = arw2 * E2T @ KK_int @ E2T.T + vrw2 * T * np.eye(3)
    cross = -arw2 * E1T @ K_int.T @ E2T.T  # cov(psi, dv)
    cov[:3, 3:] = cross
    cov[3:, :3] = cross.T
    # Plate offset eps: psi(0) = -eps; the end residual is psi(T) + eps.  One offset per
    # dataset (the same at both locks), plus independent seating errors of each lock.
    B = B_start + B_end
    cov += p2 * B @ B.T
    r2 = noise.relock_sigma**2
    if r2 > 0.0:
        cov += r2 * (B_start @ B_start.T + B_end @ B_end.T)
    return 0.5 * (cov + cov.T)
