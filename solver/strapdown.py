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

The nominal attitudes at the interval boundaries are returned for the linear error model
(:mod:`solver.sensitivity`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from solver.campaign import Dataset
from solver.earth import Site
from solver.interp import interpolator
from solver.model import Calibration, centripetal
from solver.rotation import (
    dcm_to_quat,
    quat_cumprod,
    quat_from_rotvec,
    quat_mul,
    quat_to_dcm,
    skew,
)

SQ3 = np.sqrt(3.0)
G1, G2 = 0.5 - SQ3 / 6.0, 0.5 + SQ3 / 6.0
# Fractions inside an interval: the two Gauss points, then the Gauss points of the partial
# intervals [0, G1 h] and [0, G2 h] (for attitudes at the velocity quadrature nodes).
FRACTIONS = np.array([G1, G2, G1 * G1, G1 * G2, G2 * G1, G2 * G2])
CHUNK = 16384  # intervals per navigation chunk (temporaries stay in cache)


def _magnus(w_a: np.ndarray, w_b: np.ndarray, tau: float | np.ndarray) -> np.ndarray:
    """Fourth-order Magnus rotation vector over an interval of length tau from the rates at
    its two Gauss points (body frame, right multiplication: dU = U [w x] dt)."""
    tau = np.asarray(tau)[..., None] if np.ndim(tau) else tau
    return 0.5 * tau * (w_a + w_b) + (SQ3 / 12.0) * tau * tau * np.cross(w_a, w_b)


@dataclass(frozen=True)
class Prepared:
    """What depends only on a dataset's raw samples and site, reused across iterations.

    The raw series themselves (per-sample rates and forces; mean rates for increments), and
    for the error model their values at the boundaries ``lin_idx`` it integrates on
    (:func:`node_selection`); the values at the quadrature nodes are interpolated, and the
    Earth factors there computed, inside the navigation (:mod:`solver.navkernel`), so
    nothing larger than the dataset is kept."""

    sample_kind: str
    n_samples: int
    n: int  # intervals
    h: float
    duration: float
    E1T: np.ndarray  # (3, 3) exp(-[w_ie x] T)
    E2T: np.ndarray  # (3, 3) exp(-2 [w_ie x] T)
    # E1(s) = I + sin(a) Ku + (1 - cos a) Ku^2 with a = |w_ie| s and Ku = [u x], u = w_ie/|w_ie|
    Ku: np.ndarray  # (3, 3)
    earth_rate: float  # |w_ie|
    raw_rates: np.ndarray  # (N, 3) per-sample raw (mean) rates
    raw_forces: np.ndarray  # (N, 3)
    # At the boundaries lin_idx: raw rates, squared rates and forces (the samples themselves
    # for the rate kind; the reconstructed instantaneous values for increments).
    lin_idx: np.ndarray  # (n2,) boundary indices in 0..n
    b_w: np.ndarray  # (n2, 3)
    b_w2: np.ndarray  # (n2, 3)
    b_f: np.ndarray  # (n2, 3)
    b_sin: np.ndarray  # (n2,) sin(|w_ie| t_j)


LIN_RATE_HZ = 200.0


def node_selection(n: int, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Boundaries t_j carrying the sensitivity integrals (every m-th above LIN_RATE_HZ, both
    ends always), their trapezoid weights, and half the step to the next one (0 at the end)."""
    m = max(1, int(1.0 / (h * LIN_RATE_HZ)))
    idx = np.arange(0, n + 1, m)
    if idx[-1] != n:
        idx = np.r_[idx, n]
    t = idx * h
    half = np.diff(t) / 2.0
    w = np.zeros(idx.size)
    w[:-1] += half
    w[1:] += half
    return idx, w[:, None], np.r_[half, 0.0][:, None]


def earth_rotation(site: Site, t: np.ndarray, factor: float = 1.0) -> np.ndarray:
    """exp(factor [w_ie x] t) for an array of times, shape t.shape + (3, 3)."""
    w = site.omega_ie_n
    rate = float(np.linalg.norm(w))
    K = skew(w / rate)
    ang = factor * rate * np.asarray(t, dtype=float)[..., None, None]
    return np.eye(3) + np.sin(ang) * K + (1.0 - np.cos(ang)) * (K @ K)


@lru_cache(maxsize=2)
def _earth_factors(n: int, h: float, site: Site) -> tuple[np.ndarray, ...]:
    """Earth-rate factors on the nodes; shared by the datasets of equal length (few kept:
    ~100 bytes per sample each)."""
    node_t = np.arange(n)[:, None] * h + np.array([G1, G2])[None, :] * h
    T = n * h
    E2 = earth_rotation(site, node_t, 2.0)
    rate = float(np.linalg.norm(site.omega_ie_n))
    a = rate * node_t
    out = (node_t, earth_rotation(site, np.array(T), -1.0),
           earth_rotation(site, np.array(T), -2.0), E2 @ site.g_n,
           skew(site.omega_ie_n / rate), np.sin(a), 1.0 - np.cos(a),
           np.sin(rate * h * np.arange(n + 1)))
    for a in out:
        a.setflags(write=False)
    return out


def prepare(ds: Dataset, site: Site) -> Prepared:
    h = ds.dt
    scale = h if ds.sample_kind == "increment" else 1.0
    w_r = ds.gyro / scale if scale != 1.0 else ds.gyro
    f_r = ds.accel / scale if scale != 1.0 else ds.accel
    n = interpolator(ds.n, ds.sample_kind, tuple(FRACTIONS)).n_intervals
    idx = node_selection(n, h)[0]
    if ds.sample_kind == "rate":
        b_w, b_w2, b_f = w_r[idx], w_r[idx] ** 2, f_r[idx]
    else:
        ends = interpolator(ds.n, ds.sample_kind, (0.0, 1.0))

        def at_bounds(x: np.ndarray) -> np.ndarray:
            out = ends.at(x, np.minimum(idx, n - 1), 0)
            if idx[-1] == n:
                out[-1] = ends.at(x, np.array([n - 1]), 1)[0]
            return out

        b_w, b_f = at_bounds(w_r), at_bounds(f_r)
        # The quadratic term's integrand w^2 as the navigation integrates it (Gauss means of
        # the reconstructed rate squared per interval), centred on the boundaries: the
        # error model's trapezoid sum then equals the navigation's quadrature, also where
        # the reconstruction rings at a kink of the motion's rate.
        gauss = interpolator(ds.n, ds.sample_kind, (G1, G2))

        def mean_sq(iv: np.ndarray) -> np.ndarray:
            return 0.5 * (gauss.at(w_r, iv, 0) ** 2 + gauss.at(w_r, iv, 1) ** 2)

        b_w2 = 0.5 * (mean_sq(np.maximum(idx - 1, 0)) + mean_sq(np.minimum(idx, n - 1)))
    rate = float(np.linalg.norm(site.omega_ie_n))
    T = n * h
    return Prepared(
        sample_kind=ds.sample_kind, n_samples=ds.n, n=n, h=h, duration=T,
        E1T=earth_rotation(site, np.array(T), -1.0), E2T=earth_rotation(site, np.array(T), -2.0),
        Ku=skew(site.omega_ie_n / rate), earth_rate=rate, raw_rates=w_r, raw_forces=f_r,
        lin_idx=idx, b_w=b_w, b_w2=b_w2, b_f=b_f, b_sin=np.sin(rate * h * idx),
    )


@dataclass(frozen=True)
class NavResult:
    """End state of one navigated dataset and the nominal trajectory it followed.

    Node arrays have shape (n_intervals, 2, ...): node 0 at G1, node 1 at G2 of each interval.
    """

    C_end: np.ndarray  # (3, 3) C_nb at the dataset end
    v_end: np.ndarray  # (3,) velocity at the end [m/s]
    A: np.ndarray  # (n + 1, 3, 3) A = exp([w_ie x] t) C_nb at the interval boundaries
    v_t: np.ndarray | None = None  # (n + 1,) interval boundary times (keep_trace)
    v: np.ndarray | None = None  # (n + 1, 3) velocity at the boundaries (keep_trace)
    C: np.ndarray | None = None  # (n + 1, 3, 3) attitude at the boundaries (keep_trace)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis (np.cross is slow on many short vectors)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _rotate(phi: np.ndarray, v: np.ndarray) -> np.ndarray:
    """exp([phi x]) v for many rotation vectors at once (Rodrigues on vectors)."""
    a2 = np.sum(phi * phi, axis=-1, keepdims=True)
    small = a2 < 1e-8
    a = np.sqrt(np.where(small, 1.0, a2))
    s1 = np.where(small, 1.0 - a2 / 6.0 + a2 * a2 / 120.0, np.sin(a) / a)
    s2 = np.where(small, 0.5 - a2 / 24.0 + a2 * a2 / 720.0, (1.0 - np.cos(a)) / (a * a))
    pv = _cross(phi, v)
    return v + s1 * pv + s2 * _cross(phi, pv)


def _mul3(x: np.ndarray, M: np.ndarray) -> np.ndarray:
    """x @ M.T for (..., 3) arrays through one BLAS call."""
    return np.dot(x.reshape(-1, 3), M.T).reshape(x.shape)


def navigate(
    ds: Dataset | None,
    cal: Calibration,
    C0: np.ndarray,
    site: Site,
    keep_trace: bool = False,
    prepared: Prepared | None = None,
    engine: str = "compiled",
) -> NavResult:
    """Navigate dataset ``ds`` with calibration ``cal`` from attitude ``C0`` and zero velocity.

    Pass ``prepared = prepare(ds, site)`` to reuse the raw-data work across calls.
    ``engine="numpy"`` runs the array-at-a-time reference of the compiled loop (the same
    formulas; the tests hold the two together)."""
    if prepared is not None:
        p = prepared
    elif ds is not None:
        p = prepare(ds, site)
    else:
        raise TypeError("navigate: pass the dataset ds or prepared = prepare(ds, site)")
    h, n = p.h, p.n
    A_bound = np.empty((n + 1, 3, 3))  # A at the interval boundaries t_j
    contrib = np.empty((n, 3))
    q = dcm_to_quat(np.asarray(C0, dtype=float))
    if engine == "compiled":
        from solver.navkernel import navigate_kernel

        it = interpolator(p.n_samples, p.sample_kind, tuple(FRACTIONS))
        navigate_kernel(p.raw_rates, p.raw_forces, it.start, it.offset_index, it.table, h, q,
                        cal.gyro_matrix, cal.gyro_bias, cal.gyro_quadratic, cal.accel_matrix,
                        cal.accel_bias, cal.lever_arm, p.earth_rate, p.Ku,
                        np.asarray(site.g_n, dtype=float), A_bound, contrib)
    elif engine == "numpy":
        _navigate_numpy(p, site, cal, q, A_bound, contrib)
    else:
        raise ValueError(f"engine must be 'compiled' or 'numpy', got {engine!r}")
    v_end = p.E2T @ contrib.sum(axis=0)
    C_end = p.E1T @ A_bound[-1]

    v_t = v = C = None
    if keep_trace:
        # exp(k [w_ie x] t) x = x + sin(k a) Ku x + (1 - cos k a) Ku^2 x, a = |w_ie| t: on
        # vectors and matrices in place of (n + 1) rotation matrices (memory of one dataset).
        v_t = np.arange(n + 1) * h
        cum = np.vstack([np.zeros(3), np.cumsum(contrib, axis=0)])
        a = p.earth_rate * v_t
        Ku = p.Ku
        Kc = cum @ Ku.T
        v = cum - np.sin(2.0 * a)[:, None] * Kc + (1.0 - np.cos(2.0 * a))[:, None] * (Kc @ Ku.T)
        C = np.empty_like(A_bound)
        for c0 in range(0, n + 1, CHUNK):  # chunks: temporaries stay small
            c1 = min(n + 1, c0 + CHUNK)
            KA = np.matmul(Ku, A_bound[c0:c1])
            C[c0:c1] = (A_bound[c0:c1] - np.sin(a[c0:c1])[:, None, None] * KA
                        + (1.0 - np.cos(a[c0:c1]))[:, None, None] * np.matmul(Ku, KA))
    return NavResult(C_end, v_end, A_bound, v_t, v, C)


def _navigate_numpy(p: Prepared, site: Site, cal: Calibration, q: np.ndarray,
                    A_bound: np.ndarray, contrib: np.ndarray) -> None:
    """The reference of :func:`solver.navkernel.navigate_kernel` in array passes."""
    h, n = p.h, p.n
    _, _, _, E2g, _, sin_a, cos1_a, _ = _earth_factors(n, h, site)
    M, b, e = cal.gyro_matrix, cal.gyro_bias, cal.gyro_quadratic
    Ma, ba, r = cal.accel_matrix, cal.accel_bias, cal.lever_arm
    # The model acts on the instantaneous raw rate at each node (interpolated samples, or the
    # derivative of the interpolated cumulative increments), the size effect on the
    # calibrated rates there.
    w_nodes = interpolator(p.n_samples, p.sample_kind, tuple(FRACTIONS))(p.raw_rates)
    f_nodes = interpolator(p.n_samples, p.sample_kind, tuple(FRACTIONS[:2]))(p.raw_forces)
    A_bound[0] = quat_to_dcm(q)
    Ku, Ku2 = p.Ku, p.Ku @ p.Ku
    # Chunks of CHUNK intervals keep every temporary in cache; the attitude carries over.
    for a in range(0, n, CHUNK):
        z = min(n, a + CHUNK)
        wr = w_nodes[:, a:z]
        w = _mul3(wr, M) + b + e * (wr * wr)  # (6, c, 3) calibrated rates
        f = _mul3(f_nodes[:, a:z], Ma) + ba + r * centripetal(w[:2])  # (2, c, 3)
        # Attitude: interval rotations (fourth-order Magnus), then their running product.
        qc = quat_mul(q[None, :], quat_cumprod(quat_from_rotvec(_magnus(w[0], w[1], h))))
        A_bound[a + 1 : z + 1] = quat_to_dcm(qc)
        q = qc[-1]
        # Specific force at the Gauss nodes in the frame of the interval start (partial
        # Magnus rotations), then in A's frame, then with the Earth-rate factor about its
        # fixed axis: v(T) = E2(-T) sum_nodes (h/2) [E1(s) A(s) f(s) + E2(s) g], because
        # E2(s) C(s) = E1(s) A(s).
        ph = np.stack([_magnus(w[2], w[3], G1 * h), _magnus(w[4], w[5], G2 * h)], axis=1)
        A0 = A_bound[a:z]
        Ax = np.stack([A0 @ _rotate(ph[:, 0], f[0])[..., None],
                       A0 @ _rotate(ph[:, 1], f[1])[..., None]], axis=1)[..., 0]
        sa, ca = sin_a[a:z, :, None], cos1_a[a:z, :, None]
        integrand = Ax + sa * _mul3(Ax, Ku) + ca * _mul3(Ax, Ku2) + E2g[a:z]
        contrib[a:z] = 0.5 * h * integrand.sum(axis=1)
