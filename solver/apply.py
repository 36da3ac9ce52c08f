"""A calibration applied to raw samples, with its temperature coefficients when it has them.

Without coefficients this is :meth:`solver.model.Calibration.apply`.  With the result's
``thermal`` section (:mod:`solver.thermal`: ``k(T) = k0 + k1 (T - T0) [+ k2 (T - T0)^2]``
per parameter, human units per degC^p, a scale coefficient being that of S - 1 and so of S)
each sample j is compensated with k(T_j) at its own temperature, through the same model
equation (the model is linear in the parameters, so the per-sample parameters enter it
exactly as the constant ones do).  Coefficients the data did not determine are not applied
(they have no value); :func:`thermal_vectors` says which.

Pure numerics: arrays in, arrays out.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from solver.model import HUMAN_UNIT, PARAM_NAMES, Calibration, centripetal


def thermal_vectors(thermal: Mapping[str, Any]) -> tuple[float, np.ndarray, list[str]]:
    """(T0, SI coefficients (order, 30) with 0 where not determined, names not applied)."""
    t0 = float(thermal["reference_temp_c"])
    order = int(thermal["order"])
    out = np.zeros((order, len(PARAM_NAMES)))
    skipped = []
    for p in range(1, order + 1):
        block = thermal["coefficients"][f"k{p}"]
        for i, n in enumerate(PARAM_NAMES):
            c = block.get(n) or {}
            v = c.get("value")
            if c.get("determined") is False or v is None:
                skipped.append(f"{n}.k{p}")
                continue
            out[p - 1, i] = float(v) * HUMAN_UNIT[i]
    return t0, out, skipped


def parameters_at(cal: Calibration, coeffs: np.ndarray, t0: float,
                  temp_c: np.ndarray) -> np.ndarray:
    """(N, 30) SI parameter vectors at the temperatures ``temp_c``."""
    dT = np.asarray(temp_c, dtype=float)[:, None] - t0
    k = np.broadcast_to(cal.vector, (dT.shape[0], cal.vector.size)).copy()
    for p in range(coeffs.shape[0]):
        k += coeffs[p][None, :] * dT ** (p + 1)
    return k


def _split(k: np.ndarray, off: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(M (N,3,3), bias (N,3), last term (N,3)) of one triad from (N, 30) vectors."""
    rows = k[:, off:off + 15].reshape(-1, 3, 5)
    return rows[:, :, :3], rows[:, :, 3], rows[:, :, 4]


def apply_per_sample(k: np.ndarray, gyro: np.ndarray, accel: np.ndarray, sample_kind: str,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The model of :mod:`solver.model` with a parameter vector per sample (N, 30)."""
    scale = dt if sample_kind == "increment" else 1.0
    w_r = np.asarray(gyro, dtype=float) / scale
    f_r = np.asarray(accel, dtype=float) / scale
    Mg, bg, e = _split(k, 0)
    Ma, ba, r = _split(k, 15)
    w_c = np.einsum("nij,nj->ni", Mg, w_r) + bg + e * w_r**2
    f_c = np.einsum("nij,nj->ni", Ma, f_r) + ba + r * centripetal(w_c)
    return w_c * scale, f_c * scale


def apply_calibration(cal: Calibration, gyro: np.ndarray, accel: np.ndarray, sample_kind: str,
                      dt: float, thermal: Mapping[str, Any] | None = None,
                      temp_c: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Compensated samples; with ``thermal`` and per-sample temperatures, at k(T_j)."""
    if thermal is None or temp_c is None:
        return cal.apply(gyro, accel, sample_kind, dt)
    t0, coeffs, _ = thermal_vectors(thermal)
    return apply_per_sample(parameters_at(cal, coeffs, t0, temp_c), gyro, accel, sample_kind, dt)
