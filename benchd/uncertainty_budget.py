"""Uncertainty budget of a calibration result, per parameter, in human units (GUM, first order).

Sources (standard uncertainties, combined by root sum of squares, expanded with k = 2):

- **noise and plate repeatability**: the formal 1σ of the weighted least squares; its weights
  are the noise model (measured or declared, ``result.noise.used``) and the plates'
  repeatability, so both enter here.
- **plate survey**: the plates' own certified attitude uncertainty (from the result's
  estimated plate offsets, else the configured value).  An attitude error θ of a plate reads
  as a misalignment of θ, as an accelerometer bias of g·θ and a gyro bias of Ωₑ·θ.
- **gravity**: σ_g of the local gravity (result ``gravity.sigma_mgal``; normal gravity is
  assumed good to 5 mGal when the result does not say) reads as an accelerometer scale error
  of σ_g / g.
- **model**: a fit worse than the noise model (χ²/dof > 1) means unmodelled error; the formal
  σ is widened by √(χ²/dof − 1) σ (the Birge ratio), zero for a fit within the noise.

A parameter that the datasets do not determine has no uncertainty: every cell is None.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from solver.model import PARAM_GROUPS

ARCSEC = np.pi / (180 * 3600)
G0 = 9.80665
EARTH_RATE_DEG_H = 15.041067  # deg/h
UG = G0 * 1e-6
NORMAL_GRAVITY_SIGMA_MGAL = 5.0
COVERAGE_K = 2.0

SOURCES = (
    ("noise", "Noise and plate repeatability (formal σ of the weighted fit)"),
    ("plate_survey", "Plate survey (plates' certified attitude)"),
    ("gravity", "Local gravity"),
    ("model", "Model (fit beyond the noise model, Birge ratio)"),
)


def _plate_survey_arcsec(result: Mapping[str, Any], default_arcsec: float) -> float:
    plates = result.get("plates_estimated") or {}
    vals = [float(s) for p in plates.values() for s in (p.get("declared_sigma_arcsec") or [])
            if s is not None]
    return max(vals) if vals else float(default_arcsec)


def _gravity_sigma_mgal(result: Mapping[str, Any]) -> tuple[float, str]:
    g = result.get("gravity") or {}
    if g.get("sigma_mgal") is not None:
        return float(g["sigma_mgal"]), str(g.get("source") or "result")
    return NORMAL_GRAVITY_SIGMA_MGAL, "normal gravity, assumed"


def budget(result: Mapping[str, Any], sigma_human: Sequence[float | None],
           plate_survey_arcsec: float = 1.0) -> dict[str, Any]:
    """Per parameter {source: u} and u_c, U (human units) and the inputs used."""
    chi = result.get("chi2_dof")
    chi = float(chi) if chi is not None and np.isfinite(chi) else 1.0
    birge = float(np.sqrt(max(chi - 1.0, 0.0)))
    theta = _plate_survey_arcsec(result, plate_survey_arcsec)
    sg, g_src = _gravity_sigma_mgal(result)
    rows: list[dict[str, float | None]] = []
    for i, group in enumerate(PARAM_GROUPS):
        s = sigma_human[i]
        if s is None or not np.isfinite(s):
            rows.append({"noise": None, "plate_survey": None, "gravity": None, "model": None,
                         "combined": None, "expanded": None})
            continue
        plate = 0.0
        if group.endswith("_misalignment"):
            plate = theta  # arcsec -> arcsec
        elif group == "accel_bias":
            plate = G0 * theta * ARCSEC / UG  # ug
        elif group == "gyro_bias":
            plate = EARTH_RATE_DEG_H * theta * ARCSEC  # deg/h
        grav = sg * 1e-5 / G0 * 1e6 if group == "accel_scale" else 0.0  # ppm
        parts = {"noise": float(s), "plate_survey": plate, "gravity": grav,
                 "model": birge * float(s)}
        uc = float(np.sqrt(sum(v * v for v in parts.values())))
        rows.append({**parts, "combined": uc, "expanded": COVERAGE_K * uc})
    return {
        "rows": rows,
        "inputs": {"chi2_dof": chi, "birge": birge, "plate_survey_arcsec": theta,
                   "gravity_sigma_mgal": sg, "gravity_source": g_src,
                   "noise_used": (result.get("noise") or {}).get("used", "declared")},
        "k": COVERAGE_K,
    }


def group_maxima(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float | None]]:
    """Per group, the largest contribution of each source (the budget table's cells)."""
    out: dict[str, dict[str, float | None]] = {}
    for group, r in zip(PARAM_GROUPS, rows, strict=True):
        empty: dict[str, float | None] = {k: None for k, _ in SOURCES}
        g = out.setdefault(group, empty | {"combined": None})
        for k in [*(s for s, _ in SOURCES), "combined"]:
            v = r.get(k)
            if v is not None and (g[k] is None or v > g[k]):
                g[k] = v
    return out
