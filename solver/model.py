"""Calibration model of a FOG/Q-Flex IMU (paper Eq 1-8) and its 30-parameter vector.

Gyro (Eq 6):   w_c = M_g w_r + b_g + diag(e) (w_r * w_r)                     (raw rates)
Accel (Eq 1):  f_c = M_a f_r + b_a + diag(r) [w_cy^2 + w_cz^2, w_cx^2 + w_cz^2, w_cx^2 + w_cy^2]
               (lever arm multiplies the squared *calibrated* rates).

The model acts on instantaneous rates.  An integrating sensor's increments are the integrals
of its instantaneous raw output, so the navigation evaluates the model on the reconstructed
instantaneous raw rate at its quadrature nodes (:mod:`solver.strapdown`), and the simulator
integrates the instantaneous model over each interval.  ``apply``/``invert`` below act on
mean rates (w_r = dtheta_r / h), which is exact for the linear terms only (for rests and
tables).

Vector order (Eq 8, Eq 5, Eq 26): index ``5*i + j`` for gyro row i in (x, y, z):
j = 0..2 -> M_g[i, j] (diagonal = scale, off-diagonal = misalignment ``ij``), 3 -> bias_i,
4 -> e_i; then ``15 + 5*i + j`` for the accelerometer with r_i at j = 4.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.units import GROUP_UNITS

AXES = "xyz"
MIS_KEYS = ("xy", "xz", "yx", "yz", "zx", "zy")
N_PARAMS = 30


def _names_and_groups() -> tuple[tuple[str, ...], tuple[str, ...]]:
    names: list[str] = []
    groups: list[str] = []
    for triad, last in (("gyro", "quadratic"), ("accel", "lever_arm")):
        for i, ai in enumerate(AXES):
            for j, aj in enumerate(AXES):
                if i == j:
                    names.append(f"{triad}.scale.{ai}")
                    groups.append(f"{triad}_scale")
                else:
                    names.append(f"{triad}.misalignment.{ai}{aj}")
                    groups.append(f"{triad}_misalignment")
            names.append(f"{triad}.bias.{ai}")
            groups.append(f"{triad}_bias")
            names.append(f"{triad}.{last}.{ai}")
            groups.append(f"{triad}_{last}")
    return tuple(names), tuple(groups)


PARAM_NAMES, PARAM_GROUPS = _names_and_groups()
SCALE_INDEX = tuple(i for i, g in enumerate(PARAM_GROUPS) if g.endswith("_scale"))
# SI size of one human unit, per parameter (ppm, arcsec, deg/h, ppm per rad/s, ug, mm).
HUMAN_UNIT = np.array([GROUP_UNITS[g][1] for g in PARAM_GROUPS])
HUMAN_LABEL = tuple(GROUP_UNITS[g][0] for g in PARAM_GROUPS)


def _vec3(value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected a list of 3 numbers, got {value!r}") from None
    if arr.shape != (3,):
        raise ValueError(f"{where}: expected a list of 3 numbers, got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{where}: values must be finite, got {value!r}")
    return arr


@dataclass(frozen=True)
class Calibration:
    """The 30 calibration parameters, SI units, stored as the paper's vector (Eq 26)."""

    vector: np.ndarray

    def __post_init__(self) -> None:
        v = np.array(self.vector, dtype=float)
        if v.shape != (N_PARAMS,):
            raise ValueError(f"calibration vector must have {N_PARAMS} elements, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("calibration vector must be finite")
        v.setflags(write=False)
        object.__setattr__(self, "vector", v)

    # --- construction -------------------------------------------------------------------
    @classmethod
    def nominal(cls) -> Calibration:
        """Unit scale factors, everything else zero."""
        v = np.zeros(N_PARAMS)
        v[list(SCALE_INDEX)] = 1.0
        return cls(v)

    @classmethod
    def from_parts(
        cls,
        gyro_matrix: np.ndarray,
        gyro_bias: np.ndarray,
        gyro_quadratic: np.ndarray,
        accel_matrix: np.ndarray,
        accel_bias: np.ndarray,
        lever_arm: np.ndarray,
    ) -> Calibration:
        v = np.zeros(N_PARAMS)
        for off, M, b, last in (
            (0, gyro_matrix, gyro_bias, gyro_quadratic),
            (15, accel_matrix, accel_bias, lever_arm),
        ):
            M = np.asarray(M, dtype=float)
            for i in range(3):
                v[off + 5 * i : off + 5 * i + 3] = M[i]
                v[off + 5 * i + 3] = b[i]
                v[off + 5 * i + 4] = last[i]
        return cls(v)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "calibration") -> Calibration:
        """Parse the CAL object of the campaign/result formats, naming the bad field."""
        if not isinstance(d, Mapping):
            raise ValueError(f"{where}: expected an object with 'gyro' and 'accel'")
        parts = {}
        for triad, last in (("gyro", "quadratic"), ("accel", "lever_arm")):
            t = d.get(triad)
            if not isinstance(t, Mapping):
                raise ValueError(f"{where}.{triad}: missing or not an object")
            allowed = {"scale", "misalignment", "bias", last}
            extra = set(t) - allowed
            if extra:
                raise ValueError(
                    f"{where}.{triad}: unknown field(s) {sorted(extra)}; allowed {sorted(allowed)}"
                )
            for key in allowed:
                if key not in t:
                    raise ValueError(f"{where}.{triad}.{key}: missing")
            scale = _vec3(t["scale"], f"{where}.{triad}.scale")
            mis = t["misalignment"]
            if not isinstance(mis, Mapping) or set(mis) != set(MIS_KEYS):
                raise ValueError(
                    f"{where}.{triad}.misalignment: expected exactly the keys {list(MIS_KEYS)}"
                )
            M = np.diag(scale)
            for key in MIS_KEYS:
                val = mis[key]
                if isinstance(val, bool) or not isinstance(val, (int, float)):
                    raise ValueError(f"{where}.{triad}.misalignment.{key}: expected a number")
                if not np.isfinite(val):
                    raise ValueError(f"{where}.{triad}.misalignment.{key}: must be finite")
                M[AXES.index(key[0]), AXES.index(key[1])] = float(val)
            parts[triad] = (
                M,
                _vec3(t["bias"], f"{where}.{triad}.bias"),
                _vec3(t[last], f"{where}.{triad}.{last}"),
            )
        for triad in ("gyro", "accel"):
            if np.any(np.abs(np.diag(parts[triad][0]) - 1.0) > 0.5):
                raise ValueError(
                    f"{where}.{triad}.scale: scale factors are dimensionless and near 1 "
                    f"(got {np.diag(parts[triad][0]).tolist()})"
                )
        return cls.from_parts(*parts["gyro"], *parts["accel"])

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for triad, last, M, b, x in (
            ("gyro", "quadratic", self.gyro_matrix, self.gyro_bias, self.gyro_quadratic),
            ("accel", "lever_arm", self.accel_matrix, self.accel_bias, self.lever_arm),
        ):
            out[triad] = {
                "scale": np.diag(M).tolist(),
                "misalignment": {k: float(M[AXES.index(k[0]), AXES.index(k[1])]) for k in MIS_KEYS},
                "bias": b.tolist(),
                last: x.tolist(),
            }
        return out

    # --- views --------------------------------------------------------------------------
    def _matrix(self, off: int) -> np.ndarray:
        v = self.vector
        return np.array([v[off + 5 * i : off + 5 * i + 3] for i in range(3)])

    @property
    def gyro_matrix(self) -> np.ndarray:
        return self._matrix(0)

    @property
    def accel_matrix(self) -> np.ndarray:
        return self._matrix(15)

    @property
    def gyro_bias(self) -> np.ndarray:
        return self.vector[[3, 8, 13]].copy()

    @property
    def gyro_quadratic(self) -> np.ndarray:
        return self.vector[[4, 9, 14]].copy()

    @property
    def accel_bias(self) -> np.ndarray:
        return self.vector[[18, 23, 28]].copy()

    @property
    def lever_arm(self) -> np.ndarray:
        return self.vector[[19, 24, 29]].copy()

    def __add__(self, dk: np.ndarray) -> Calibration:
        return Calibration(self.vector + np.asarray(dk, dtype=float))

    def human(self) -> np.ndarray:
        """Values in human units; scale factors as (S - 1) in ppm."""
        v = self.vector.copy()
        v[list(SCALE_INDEX)] -= 1.0
        return v / HUMAN_UNIT

    # --- applying the model (vectorized over samples) -----------------------------------
    def gyro_rates(self, w_raw: np.ndarray) -> np.ndarray:
        """Calibrated rates from raw rates, shape (N, 3)."""
        return w_raw @ self.gyro_matrix.T + self.gyro_bias + self.gyro_quadratic * w_raw**2

    def accel_forces(self, f_raw: np.ndarray, w_cal: np.ndarray) -> np.ndarray:
        """Calibrated specific force from raw force and *calibrated* rates, shape (N, 3)."""
        return f_raw @ self.accel_matrix.T + self.accel_bias + self.lever_arm * centripetal(w_cal)

    def apply(self, gyro: np.ndarray, accel: np.ndarray, sample_kind: str, dt: float):
        """Calibrate raw samples of either kind; returns (gyro, accel) of the same kind."""
        scale = dt if sample_kind == "increment" else 1.0
        w_r = np.asarray(gyro, dtype=float) / scale
        f_r = np.asarray(accel, dtype=float) / scale
        w_c = self.gyro_rates(w_r)
        return w_c * scale, self.accel_forces(f_r, w_c) * scale

    def invert(self, gyro: np.ndarray, accel: np.ndarray, sample_kind: str, dt: float):
        """Raw samples that this calibration maps to the given true samples (simulator)."""
        scale = dt if sample_kind == "increment" else 1.0
        w_t = np.asarray(gyro, dtype=float) / scale
        f_t = np.asarray(accel, dtype=float) / scale
        Mi = np.linalg.inv(self.gyro_matrix).T
        w_r = (w_t - self.gyro_bias) @ Mi
        for _ in range(4):  # e * w^2 is ~1e-6 relative: fixed point converges at once
            w_r = (w_t - self.gyro_bias - self.gyro_quadratic * w_r**2) @ Mi
        Ai = np.linalg.inv(self.accel_matrix).T
        f_r = (f_t - self.accel_bias - self.lever_arm * centripetal(w_t)) @ Ai
        return w_r * scale, f_r * scale


def centripetal(w: np.ndarray) -> np.ndarray:
    """[wy^2 + wz^2, wx^2 + wz^2, wx^2 + wy^2] of Eq 1/3, shape (N, 3)."""
    s = w * w
    tot = s.sum(axis=-1, keepdims=True)
    return tot - s


def gyro_jacobian(w_raw: np.ndarray) -> np.ndarray:
    """d w_c / d k_gyro at raw rates ``w_raw`` (N, 3) -> (N, 3, 15)."""
    n = w_raw.shape[0]
    J = np.zeros((n, 3, 15))
    for i in range(3):
        J[:, i, 5 * i : 5 * i + 3] = w_raw
        J[:, i, 5 * i + 3] = 1.0
        J[:, i, 5 * i + 4] = w_raw[:, i] ** 2
    return J


def accel_jacobian(
    f_raw: np.ndarray, w_cal: np.ndarray, lever_arm: np.ndarray, J_gyro: np.ndarray
) -> np.ndarray:
    """d f_c / d k at (N, 3) raw forces -> (N, 3, 30): accel params and, through the lever
    arm's dependence on calibrated rates, the gyro params."""
    n = f_raw.shape[0]
    J = np.zeros((n, 3, 30))
    H = centripetal(w_cal)
    for i in range(3):
        J[:, i, 15 + 5 * i : 15 + 5 * i + 3] = f_raw
        J[:, i, 15 + 5 * i + 3] = 1.0
        J[:, i, 15 + 5 * i + 4] = H[:, i]
    # d H_i / d w = 2 w with the i-th component zeroed.
    dH = 2.0 * (w_cal[:, None, :] * (1.0 - np.eye(3))[None, :, :])  # (N, 3, 3)
    J[:, :, :15] = lever_arm[None, :, None] * np.einsum("nij,njk->nik", dH, J_gyro)
    return J
