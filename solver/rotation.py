"""Rotation utilities: skew matrices, SO(3) exponential/logarithm, Euler angles, quaternions.

All functions are vectorized over leading axes.  Quaternions are scalar-first ``[w, x, y, z]``
and ``quat_to_dcm(q)`` gives the matrix ``C`` of the same rotation (``x_n = C @ x_b``).
"""

from __future__ import annotations

import numpy as np


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric matrix of ``v`` (shape (..., 3) -> (..., 3, 3)); ``skew(a) @ b = a x b``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_to_dcm(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``C_nb = Rz(yaw) @ Ry(pitch) @ Rx(roll)`` from angles in radians."""
    return rot_z(yaw) @ rot_y(pitch) @ rot_x(roll)


def plate_dcm(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """``C_nb`` of a plate pose given in degrees."""
    return euler_to_dcm(np.radians(roll_deg), np.radians(pitch_deg), np.radians(yaw_deg))


def dcm_to_euler(C: np.ndarray) -> np.ndarray:
    """Inverse of :func:`euler_to_dcm`: ``[roll, pitch, yaw]`` in radians (shape (..., 3))."""
    C = np.asarray(C, dtype=float)
    roll = np.arctan2(C[..., 2, 1], C[..., 2, 2])
    pitch = -np.arcsin(np.clip(C[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(C[..., 1, 0], C[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def exp_so3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp([phi x])`` (Rodrigues), accurate for tiny angles.

    Written element by element (K^2 = phi phi^T - |phi|^2 I) because it runs on every
    sample interval of every dataset at every iteration."""
    phi = np.asarray(phi, dtype=float)
    x, y, z = phi[..., 0], phi[..., 1], phi[..., 2]
    a2 = x * x + y * y + z * z
    small = a2 < 1e-8
    a = np.sqrt(np.where(small, 1.0, a2))
    # sin(a)/a and (1 - cos a)/a^2 with series near zero (error < 1e-17 for a^2 < 1e-8).
    s1 = np.where(small, 1.0 - a2 / 6.0 + a2 * a2 / 120.0, np.sin(a) / a)
    s2 = np.where(small, 0.5 - a2 / 24.0 + a2 * a2 / 720.0, (1.0 - np.cos(a)) / (a * a))
    out = np.empty(phi.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1.0 - s2 * (y * y + z * z)
    out[..., 1, 1] = 1.0 - s2 * (x * x + z * z)
    out[..., 2, 2] = 1.0 - s2 * (x * x + y * y)
    xy, xz, yz = s2 * x * y, s2 * x * z, s2 * y * z
    out[..., 0, 1] = xy - s1 * z
    out[..., 1, 0] = xy + s1 * z
    out[..., 0, 2] = xz + s1 * y
    out[..., 2, 0] = xz - s1 * y
    out[..., 1, 2] = yz - s1 * x
    out[..., 2, 1] = yz + s1 * x
    return out


def log_so3(C: np.ndarray) -> np.ndarray:
    """Rotation vector ``phi`` with ``exp([phi x]) = C`` (angle < pi), accurate near identity."""
    C = np.asarray(C, dtype=float)
    v = 0.5 * np.stack(
        [C[..., 2, 1] - C[..., 1, 2], C[..., 0, 2] - C[..., 2, 0], C[..., 1, 0] - C[..., 0, 1]],
        axis=-1,
    )
    s = np.linalg.norm(v, axis=-1)
    c = 0.5 * (np.trace(C, axis1=-2, axis2=-1) - 1.0)
    angle = np.arctan2(s, c)
    small = s < 1e-8
    factor = np.where(small, 1.0 + s * s / 6.0, angle / np.where(small, 1.0, s))
    return v * factor[..., None]


def quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q`` (rotation q applied first in the body, i.e. C(p) @ C(q))."""
    return np.stack(_qmul_soa(np.moveaxis(p, -1, 0), np.moveaxis(q, -1, 0)), axis=-1)


def quat_from_rotvec(phi: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector ``phi`` (shape (..., 3) -> (..., 4))."""
    phi = np.asarray(phi, dtype=float)
    a2 = np.sum(phi * phi, axis=-1)
    a = np.sqrt(a2)
    small = a2 < 1e-10
    half = np.where(small, 0.5 - a2 / 48.0, np.sin(0.5 * a) / np.where(small, 1.0, a))
    w = np.cos(0.5 * a)
    return np.concatenate([w[..., None], phi * half[..., None]], axis=-1)


def quat_to_dcm(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion (shape (..., 4) -> (..., 3, 3))."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out


def dcm_to_quat(C: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a single rotation matrix (Shepperd's method)."""
    C = np.asarray(C, dtype=float)
    tr = np.trace(C)
    cands = np.array([tr, C[0, 0], C[1, 1], C[2, 2]])
    k = int(np.argmax(cands))
    if k == 0:
        w = 0.5 * np.sqrt(1 + tr)
        q = [w, (C[2, 1] - C[1, 2]) / (4 * w), (C[0, 2] - C[2, 0]) / (4 * w),
             (C[1, 0] - C[0, 1]) / (4 * w)]
    elif k == 1:
        x = 0.5 * np.sqrt(1 + 2 * C[0, 0] - tr)
        q = [(C[2, 1] - C[1, 2]) / (4 * x), x, (C[0, 1] + C[1, 0]) / (4 * x),
             (C[0, 2] + C[2, 0]) / (4 * x)]
    elif k == 2:
        y = 0.5 * np.sqrt(1 + 2 * C[1, 1] - tr)
        q = [(C[0, 2] - C[2, 0]) / (4 * y), (C[0, 1] + C[1, 0]) / (4 * y), y,
             (C[1, 2] + C[2, 1]) / (4 * y)]
    else:
        z = 0.5 * np.sqrt(1 + 2 * C[2, 2] - tr)
        q = [(C[1, 0] - C[0, 1]) / (4 * z), (C[0, 2] + C[2, 0]) / (4 * z),
             (C[1, 2] + C[2, 1]) / (4 * z), z]
    qv = np.array(q)
    return qv if qv[0] >= 0 else -qv


def _qmul_soa(a, b):
    """Hamilton product on component tuples (w, x, y, z) of equal-shape arrays."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_cumprod(dq: np.ndarray, block: int = 64) -> np.ndarray:
    """Running products ``P_j = dq_0 * dq_1 * ... * dq_j`` (shape (N, 4)).

    Vectorized two-level scan instead of an N-step Python loop: a Hillis-Steele prefix scan
    inside blocks of ``block`` (log2(block) passes), an exclusive scan of the block totals
    (another Hillis-Steele), and one pass applying each block's carry; components are kept
    as separate contiguous arrays.  Quaternion products are associative, so this equals the
    sequential chain to rounding; renormalized once at the end.
    """
    dq = np.asarray(dq, dtype=float)
    n = dq.shape[0]
    nb = -(-n // block)
    pad = np.zeros((nb * block, 4))
    pad[:, 0] = 1.0  # identity padding
    pad[:n] = dq
    P = [np.ascontiguousarray(pad[:, c].reshape(nb, block)) for c in range(4)]
    k = 1
    while k < block:
        new = _qmul_soa([c[:, :-k] for c in P], [c[:, k:] for c in P])
        for c, v in zip(P, new, strict=True):
            c[:, k:] = v
        k *= 2
    # Carries: the product of all previous blocks (an exclusive scan of the block totals,
    # itself a Hillis-Steele scan over nb entries).
    T = [np.r_[1.0 if c == 0 else 0.0, comp[:-1, -1]] for c, comp in enumerate(P)]
    k = 1
    while k < nb:
        new = _qmul_soa([c[:-k] for c in T], [c[k:] for c in T])
        for c, v in zip(T, new, strict=True):
            c[k:] = v
        k *= 2
    out = _qmul_soa([c[:, None] for c in T], P)
    Q = np.stack([c.reshape(-1)[:n] for c in out], axis=1)
    return Q / np.linalg.norm(Q, axis=-1, keepdims=True)
