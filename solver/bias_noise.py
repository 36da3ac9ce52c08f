"""Bias noise in a dataset's end-error covariance: bias instability and bias random walk.

White noise (ARW, VRW) is in :mod:`solver.sensitivity`'s covariance.  A FOG's or Q-Flex's
bias also moves, and a solve that ignores it claims more precision than the data hold.  Two
terms, per body axis, from a noise report (:func:`solver.noise.noise_model_from_report`) or
campaign.json's ``noise``:

Bias random walk K (gyro rate random walk [rad/s/sqrt(s)], accel random walk
[m/s^2/sqrt(s)]): within a dataset the bias wanders from its value at the start lock,
b(u) = K W(u) with W a Wiener process, W(0) = 0.  To first order the end errors are
e = int_0^T G(u) b(u) du, G(u) the end-error response to a bias at time u, so

    e = int_0^T Gamma(s) K dW(s),   Gamma(s) = int_s^T G(u) du,
    cov e = int_0^T Gamma(s) diag(K^2) Gamma(s)^T ds.

With A(u) ~ C_nb(u) (body to nav) and F = -g_n the nav-frame specific force of a stationary
site, to first order in Earth rate (the exact factors are in :func:`bias_responses`):

    gyro:  G(u) = [A(u); -(T - u) [F x] A(u)]      accel:  G(u) = [0; A(u)]

Gamma(0) is the end-error sensitivity to a constant bias, i.e. the bias columns of the
estimator's 6x30 Jacobian (a test checks they agree).

Bias instability B (the flicker floor of the Allan deviation, avar = (2 ln2 / pi) B^2): the
bias a dataset starts with differs from the calibration's by a random offset, independent
from dataset to dataset, with 1 sigma = sqrt(2 ln2 / pi) B (independent per-dataset offsets
show exactly that Allan deviation at the datasets' length).  It enters through the bias
columns J_b of the estimator's Jacobian: cov e += J_b diag(sigma^2) J_b^T.  The two terms are
complementary: the offset stands for the wander between datasets, the walk for the wander
within one.
"""

from __future__ import annotations

import math

import numpy as np

from solver.campaign import NoiseModel
from solver.earth import Site
from solver.rotation import skew

GYRO_BIAS_COLUMNS = (3, 8, 13)
ACCEL_BIAS_COLUMNS = (18, 23, 28)
# sigma of the per-dataset offset per unit bias instability: sqrt(2 ln2 / pi) ~ 0.664
OFFSET_PER_B = math.sqrt(2.0 * math.log(2.0) / math.pi)
MAX_NODES = 2000  # the response is smooth: ~2000 nodes carry the integrals to < 1e-4


def _tail(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trapezoid integral of y (M+1, ...) from each node t_j to the end."""
    dt = np.diff(t).reshape((-1,) + (1,) * (y.ndim - 1))
    seg = 0.5 * dt * (y[1:] + y[:-1])
    out = np.zeros_like(y)
    out[:-1] = np.cumsum(seg[::-1], axis=0)[::-1]
    return out


def _earth_factor(w_ie: np.ndarray, t: np.ndarray) -> np.ndarray:
    """E1(t) = exp([w_ie x] t) at times t -> (M, 3, 3) (Rodrigues about the fixed axis)."""
    rate = float(np.linalg.norm(w_ie))
    Ku = skew(w_ie / rate)
    a = rate * t
    return (np.eye(3)[None] + np.sin(a)[:, None, None] * Ku
            + (1.0 - np.cos(a))[:, None, None] * (Ku @ Ku))


def bias_responses(A: np.ndarray, duration: float, site: Site
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (M+1,), Gamma_gyro (M+1, 6, 3), Gamma_accel (M+1, 6, 3)) on at most MAX_NODES + 1
    of the dataset's interval boundaries; ``A`` (n+1, 3, 3) the navigation's
    A = exp([w_ie x] t) C_nb there (uniform over [0, duration]).

    The error equations of :mod:`solver.sensitivity` with the stationary site's specific
    force, A f = E1(s) (-g_n):  gyro  G(u) = [E1(-T) A(u); -E2(-T) K(u) A(u)],
    K(u) = int_u^T E1(s) [(E1(s) (-g_n)) x] ds;  accel  G(u) = [0; E2(-T) E1(u) A(u)]."""
    n = A.shape[0] - 1
    if n < 1 or not duration > 0.0:
        raise ValueError("bias_responses: need at least one interval and a positive duration")
    m = max(1, -(-n // MAX_NODES))
    idx = np.arange(0, n + 1, m)
    if idx[-1] != n:
        idx = np.r_[idx, n]
    t = idx * (duration / n)
    Ak = A[idx]
    w_ie = np.asarray(site.omega_ie_n, dtype=float)
    E1 = _earth_factor(w_ie, t)
    E1T, E2T = _earth_factor(w_ie, np.array([-duration, -2.0 * duration]))
    F = E1 @ (-np.asarray(site.g_n, dtype=float))  # (M+1, 3) nav-frame A f
    M = np.einsum("mij,mjk->mik", E1, np.array([skew(f) for f in F]))
    K = _tail(M, t)
    Gg_psi = np.einsum("ij,mjk->mik", E1T, _tail(Ak, t))
    Gg_dv = -np.einsum("ij,mjk->mik", E2T, _tail(np.einsum("mij,mjk->mik", K, Ak), t))
    Ga_dv = np.einsum("ij,mjk->mik", E2T, _tail(np.einsum("mij,mjk->mik", E1, Ak), t))
    Gg = np.concatenate([Gg_psi, Gg_dv], axis=1)
    Ga = np.concatenate([np.zeros_like(Ga_dv), Ga_dv], axis=1)
    return t, Gg, Ga


def random_walk_covariance(A: np.ndarray, duration: float, site: Site,
                           gyro_k: np.ndarray, accel_k: np.ndarray) -> np.ndarray:
    """(6, 6) covariance of [psi; dv] at the end from bias random walks starting at zero
    at the start lock, intensities ``gyro_k`` [rad/s/sqrt(s)], ``accel_k``
    [m/s^2/sqrt(s)] per body axis."""
    t, Gg, Ga = bias_responses(A, duration, site)
    w = np.zeros(t.size)
    dt = np.diff(t)
    w[:-1] += 0.5 * dt
    w[1:] += 0.5 * dt
    cov = np.zeros((6, 6))
    for G, k in ((Gg, np.asarray(gyro_k, float)), (Ga, np.asarray(accel_k, float))):
        if np.any(k):
            Gk = G * k[None, None, :]
            cov += np.einsum("m,mik,mjk->ij", w, Gk, Gk)
    return 0.5 * (cov + cov.T)


def offset_covariance(jacobian: np.ndarray, gyro_b: np.ndarray, accel_b: np.ndarray
                      ) -> np.ndarray:
    """(6, 6) covariance of the end errors from the per-dataset bias offsets that bias
    instability ``gyro_b`` [rad/s], ``accel_b`` [m/s^2] stands for, through the bias
    columns of the estimator's (6, 30) Jacobian."""
    cov = np.zeros((6, 6))
    for cols, b in ((GYRO_BIAS_COLUMNS, gyro_b), (ACCEL_BIAS_COLUMNS, accel_b)):
        s = OFFSET_PER_B * np.asarray(b, float)
        if np.any(s):
            Jb = jacobian[:, list(cols)] * s[None, :]
            cov += Jb @ Jb.T
    return cov


def with_bias_noise(cov: np.ndarray, jacobian: np.ndarray, A: np.ndarray, duration: float,
                    site: Site, noise: NoiseModel) -> np.ndarray:
    """A dataset's white-noise end-error covariance plus its bias-noise terms (unchanged
    when the noise model has none): the estimator's hook."""
    if not noise.has_bias_noise:
        return cov
    out = cov + offset_covariance(jacobian, np.array(noise.gyro_bias_instability),
                                  np.array(noise.accel_bias_instability))
    if any(noise.gyro_rate_random_walk) or any(noise.accel_random_walk):
        out = out + random_walk_covariance(A, duration, site,
                                           np.array(noise.gyro_rate_random_walk),
                                           np.array(noise.accel_random_walk))
    return 0.5 * (out + out.T)
