"""Noise report of a static record: Allan curves and fitted terms in the ``benchd-noise/1``
shape, and the Kalibr ``imu.yaml`` numbers.  Pure: arrays in, dicts out.

Gyro terms in the report: ARW [deg/sqrt(h)], bias instability [deg/h], rate random walk
[deg/h/sqrt(h)], quantization [arcsec].  Accel: VRW [m/s/sqrt(h)], bias instability [ug],
random walk [m/s^2/sqrt(s)], quantization [m/s].  Allan deviations in SI (rad/s, m/s^2).
Kalibr: noise densities in rad/s/sqrt(Hz) and m/s^2/sqrt(Hz) (= ARW, VRW in SI), random
walks in rad/s^2/sqrt(Hz) and m/s^3/sqrt(Hz) (= rate random walk in SI).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from solver.allan import AllanCurve
from solver.noise_fit import CONFIDENCE, AxisFit, fit_axis
from solver.units import DEG_PER_H, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, UG

FORMAT = "benchd-noise/1"
AXES = ("x", "y", "z")
ARCSEC = math.pi / (180.0 * 3600.0)
DEG_PER_H_PER_SQRT_H = DEG_PER_H / 60.0  # rad/s/sqrt(s) per deg/h/sqrt(h)

# report key -> (model term, SI per human unit)
GYRO_KEYS = {
    "arw_deg_per_sqrt_h": ("random_walk", DEG_PER_SQRT_H),
    "bias_instability_deg_per_h": ("bias_instability", DEG_PER_H),
    "rate_random_walk_deg_per_h_per_sqrt_h": ("rate_random_walk", DEG_PER_H_PER_SQRT_H),
    "quantization_arcsec": ("quantization", ARCSEC),
}
ACCEL_KEYS = {
    "vrw_m_per_s_per_sqrt_h": ("random_walk", M_PER_S_PER_SQRT_H),
    "bias_instability_ug": ("bias_instability", UG),
    "random_walk_m_per_s2_per_sqrt_s": ("rate_random_walk", 1.0),
    "quantization_m_per_s": ("quantization", 1.0),
}
# Terms the record must resolve to be worth a warning (quantization is usually buried under
# white noise on FOG / Q-Flex units: its absence is normal and gets no warning).
WARN_TERMS = ("random_walk", "bias_instability", "rate_random_walk")


def _num(v: float | None, scale: float) -> float | None:
    return None if v is None else float(v) / scale


def _interval(iv: tuple[float, float] | None, scale: float) -> list[float] | None:
    return None if iv is None else [iv[0] / scale, iv[1] / scale]


def _sensor(fits: list[AxisFit], keys: dict[str, tuple[str, float]]
            ) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    values: dict[str, Any] = {}
    intervals: dict[str, Any] = {}
    upper: dict[str, Any] = {}
    for key, (term, scale) in keys.items():
        values[key] = [_num(f.terms[term].value, scale) for f in fits]
        intervals[key] = [_interval(f.terms[term].interval, scale) for f in fits]
        upper[key] = [f.terms[term].upper / scale for f in fits]
    return values, intervals, upper


def analyse(gyro: AllanCurve, accel: AllanCurve, sample_kind: str = "rate",
            source: str = "", gravity: float | None = None) -> dict[str, Any]:
    """The ``benchd-noise/1`` document of a static record's gyro and accel Allan curves.

    ``gravity`` (local g, m/s^2), when known, checks that the removed accel mean is gravity
    (a static record sees |mean| = g within the biases): otherwise the unit moved or the
    record is not static, and a warning says so.
    """
    if not np.array_equal(gyro.tau_s, accel.tau_s):
        raise ValueError("gyro and accel curves must share their taus")
    gfits = [fit_axis(gyro, i, f"gyro {a}") for i, a in enumerate(AXES)]
    afits = [fit_axis(accel, i, f"accel {a}") for i, a in enumerate(AXES)]
    g_val, g_int, g_up = _sensor(gfits, GYRO_KEYS)
    a_val, a_int, a_up = _sensor(afits, ACCEL_KEYS)
    warnings: list[str] = []
    for f in gfits + afits:
        warnings += [w for w in f.warnings if any(t.replace("_", " ") in w for t in WARN_TERMS)]
    no_q = [f"{s} {a}" for s, fits in (("gyro", gfits), ("accel", afits))
            for a, f in zip(AXES, fits, strict=True) if f.terms["quantization"].value is None]
    if no_q:
        warnings.append("quantization not resolved (buried under white noise) on "
                        + ", ".join(no_q) + "; see upper_bounds")
    mean_g = gyro.y_ref
    mean_a = accel.y_ref
    if gravity is not None:
        dev = abs(float(np.linalg.norm(mean_a)) - gravity)
        if dev > 0.01 * gravity:
            warnings.append(f"accel mean |f| = {np.linalg.norm(mean_a):.6g} m/s^2 differs from "
                            f"local gravity {gravity:.6g} m/s^2 by {dev:.3g} m/s^2: not a static "
                            "record, or wrong units")
    return {
        "format": FORMAT,
        "source": source,
        "sample_kind": sample_kind,
        "sample_rate_hz": gyro.rate_hz,
        "n_samples": gyro.n_samples,
        "duration_s": gyro.duration_s,
        "confidence": CONFIDENCE,
        "gyro": g_val,
        "accel": a_val,
        "intervals": {**g_int, **a_int},
        "upper_bounds": {**g_up, **a_up},
        "removed_mean": {"gyro_deg_per_h": [float(v) / DEG_PER_H for v in mean_g],
                         "accel_m_per_s2": [float(v) for v in mean_a]},
        "allan": {
            "tau_s": gyro.tau_s.tolist(),
            "gyro": [gyro.adev[:, i].tolist() for i in range(3)],
            "accel": [accel.adev[:, i].tolist() for i in range(3)],
            "units": {"gyro": "rad/s", "accel": "m/s^2"},
            "edf": {"gyro": [f.edf.tolist() for f in gfits],
                    "accel": [f.edf.tolist() for f in afits]},
            "gyro_interval": [[np.sqrt(f.avar_lo).tolist(), np.sqrt(f.avar_hi).tolist()]
                              for f in gfits],
            "accel_interval": [[np.sqrt(f.avar_lo).tolist(), np.sqrt(f.avar_hi).tolist()]
                               for f in afits],
            "gyro_fit": [np.sqrt(f.model_avar).tolist() for f in gfits],
            "accel_fit": [np.sqrt(f.model_avar).tolist() for f in afits],
        },
        "warnings": warnings,
    }


def _worst(values: list[float | None], upper: list[float]) -> tuple[float, bool]:
    """Largest axis value (what a filter should assume); an unresolved axis contributes its
    upper bound, and the flag says so."""
    out = []
    bound = False
    for v, u in zip(values, upper, strict=True):
        if v is None:
            out.append(u)
            bound = True
        else:
            out.append(v)
    return max(out), bound


def kalibr(doc: dict[str, Any]) -> dict[str, tuple[float, str]]:
    """Kalibr imu.yaml numbers (SI, worst axis) from a report, each with a comment."""
    g, a, up = doc["gyro"], doc["accel"], doc["upper_bounds"]
    out: dict[str, tuple[float, str]] = {}
    for name, values, key, scale, unit in (
        ("gyroscope_noise_density", g["arw_deg_per_sqrt_h"], "arw_deg_per_sqrt_h",
         DEG_PER_SQRT_H, "rad/s/sqrt(Hz)"),
        ("gyroscope_random_walk", g["rate_random_walk_deg_per_h_per_sqrt_h"],
         "rate_random_walk_deg_per_h_per_sqrt_h", DEG_PER_H_PER_SQRT_H, "rad/s^2/sqrt(Hz)"),
        ("accelerometer_noise_density", a["vrw_m_per_s_per_sqrt_h"], "vrw_m_per_s_per_sqrt_h",
         M_PER_S_PER_SQRT_H, "m/s^2/sqrt(Hz)"),
        ("accelerometer_random_walk", a["random_walk_m_per_s2_per_sqrt_s"],
         "random_walk_m_per_s2_per_sqrt_s", 1.0, "m/s^3/sqrt(Hz)"),
    ):
        v, bound = _worst(values, up[key])
        note = f"{unit}, worst axis" + (
            " (upper bound: the record does not resolve the term on every axis)" if bound else "")
        out[name] = (v * scale, note)
    return out


# report key -> NoiseModel bias field (SI per unit from GYRO_KEYS / ACCEL_KEYS)
BIAS_REPORT_KEYS = (
    ("gyro", "bias_instability_deg_per_h", "gyro_bias_instability"),
    ("gyro", "rate_random_walk_deg_per_h_per_sqrt_h", "gyro_rate_random_walk"),
    ("accel", "bias_instability_ug", "accel_bias_instability"),
    ("accel", "random_walk_m_per_s2_per_sqrt_s", "accel_random_walk"),
)


def _bias_term(doc: dict[str, Any], sensor: str, key: str, where: str
               ) -> tuple[float, float, float]:
    """Per-axis SI values of one bias term; an axis the record does not resolve (null)
    takes the report's upper bound (too large a sigma is safer than too small), else 0."""
    scale = (GYRO_KEYS if sensor == "gyro" else ACCEL_KEYS)[key][1]
    vals = (doc.get(sensor) or {}).get(key)
    if vals is None:
        return (0.0, 0.0, 0.0)
    if not isinstance(vals, list) or len(vals) != 3:
        raise ValueError(f"{where}.{sensor}.{key}: expected 3 values (x, y, z) or null")
    upper = (doc.get("upper_bounds") or {}).get(key)
    out: list[float] = []
    for i, v in enumerate(vals):
        if v is None and isinstance(upper, list) and len(upper) == 3:
            v = upper[i]
        if v is None:
            v = 0.0
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                or v < 0:
            raise ValueError(f"{where}.{sensor}.{key}[{i}]: expected a finite number >= 0 or "
                             f"null, got {v!r}")
        out.append(float(v) * scale)
    x, y, z = out
    return (x, y, z)


def noise_model_from_report(doc: Any, plate_repeatability_arcsec: float,
                            where: str = "noise report", relock_arcsec: float = 0.0) -> Any:
    """The solver's noise model (:class:`solver.campaign.NoiseModel`) from a
    ``benchd-noise/1`` report: ARW and VRW of the worst axis (the white-noise model is
    isotropic, and a too-small σ is worse than a too-large one), and per axis the bias
    instability and bias random walk (:mod:`solver.bias_noise`; an axis the record does not
    resolve takes the report's upper bound).  Bad or unresolved ARW/VRW raises ValueError
    naming the field."""
    from dataclasses import replace

    from solver.campaign import NoiseModel

    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{where}: expected a {FORMAT!r} document")
    out = []
    for sensor, key in (("gyro", "arw_deg_per_sqrt_h"), ("accel", "vrw_m_per_s_per_sqrt_h")):
        vals = (doc.get(sensor) or {}).get(key)
        if not isinstance(vals, list) or len(vals) != 3:
            raise ValueError(f"{where}.{sensor}.{key}: expected 3 values (x, y, z)")
        if any(v is None for v in vals):
            axes = [a for a, v in zip(AXES, vals, strict=True) if v is None]
            raise ValueError(f"{where}.{sensor}.{key}: not resolved on axis {', '.join(axes)}"
                             " (record too short); cannot weight a solve with it")
        if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"{where}.{sensor}.{key}: values must be finite and > 0")
        out.append(max(float(v) for v in vals))
    model = NoiseModel.from_human(out[0], out[1], plate_repeatability_arcsec)
    bias = {field: _bias_term(doc, sensor, key, where) for sensor, key, field in BIAS_REPORT_KEYS}
    return replace(model, relock_sigma=relock_arcsec * ARCSEC,
                   gyro_bias_instability=bias["gyro_bias_instability"],
                   gyro_rate_random_walk=bias["gyro_rate_random_walk"],
                   accel_bias_instability=bias["accel_bias_instability"],
                   accel_random_walk=bias["accel_random_walk"])


# The parts of a report a campaign keeps inline (the daemon stores it with the campaign).
COMPACT_KEYS = ("format", "source", "dataset_id", "sha256", "sample_kind", "sample_rate_hz",
                "n_samples", "duration_s", "confidence", "gyro", "accel", "intervals",
                "upper_bounds", "warnings")


def compact_report(doc: dict[str, Any]) -> dict[str, Any]:
    """A report without its Allan curves: what a solve needs and where it came from."""
    return {k: doc[k] for k in COMPACT_KEYS if k in doc}
