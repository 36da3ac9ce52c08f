"""Result files (``benchd-result/1``) and readable reports of a solve.

Result file (contract, extend only)::

    {"format": "benchd-result/1", "calibration": CAL, "sigma": CAL (1 sigma, SI, the sigma of
     a scale factor in its scale slot), "chi2_dof": float, "iterations": int,
     "converged": bool, "unobservable": [str, ...],
     "residuals": {"before": [R, ...], "after": [R, ...]},
     "history": {"names": [30 names], "values": [[30 SI values] per iteration]}}
    R = {"file": str, "attitude_arcsec": [x, y, z], "velocity_m_s": [x, y, z]}

Extensions written here: ``initial_calibration``, ``parameters`` (per parameter name, unit,
initial, estimate, correction, sigma in human units, ``determined`` and, when not
determined, ``note``), ``covariance`` ({names, values}, SI), ``dof``, ``mode``,
``velocity_only``, ``message``, ``software`` {name, version}, ``campaign`` (IMU, sample kind
and rate, dataset count), ``inputs`` (files with sha256), and the trust fields ``quality``,
``outliers``, ``noise``, ``plates_estimated``, ``gravity``, ``uncertainty_notes`` (see
docs/formats.md), and ``thermal`` (temperature coefficients, :mod:`solver.thermal`; also
appended to ``parameters`` as ``NAME.k1`` ...).  Non-finite numbers are written as
``null`` (JSON has no NaN) and read back as NaN.

:func:`read_result` gives back a :class:`solver.result.SolveResult`, the type the estimator
returns: the reports take only that type.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from solver.campaign import Campaign
from solver.io.campaign_directory import load_json
from solver.io.fields import CampaignError
from solver.io.fields import number_or_nan as _num  # null: written for a non-finite value
from solver.io.files import json_bytes, write_bytes_atomic
from solver.model import (
    AXES,
    HUMAN_LABEL,
    HUMAN_UNIT,
    MIS_KEYS,
    N_PARAMS,
    PARAM_NAMES,
    SCALE_INDEX,
    Calibration,
)
from solver.result import Outlier, PlateEstimate, Quality, Residual, SolveResult

RESULT_FORMAT = "benchd-result/1"


# --- CAL <-> vector without value checks (a sigma CAL has scale slots near 0) -------------
def vector_to_cal_dict(v: np.ndarray) -> dict[str, Any]:
    """CAL layout of any 30-vector (same as ``Calibration.to_dict``)."""
    v = np.asarray(v, dtype=float)
    out: dict[str, Any] = {}
    for off, triad, last in ((0, "gyro", "quadratic"), (15, "accel", "lever_arm")):
        out[triad] = {
            "scale": [float(v[off + 6 * i]) for i in range(3)],
            "misalignment": {k: float(v[off + 5 * AXES.index(k[0]) + AXES.index(k[1])])
                             for k in MIS_KEYS},
            "bias": [float(v[off + 5 * i + 3]) for i in range(3)],
            last: [float(v[off + 5 * i + 4]) for i in range(3)],
        }
    return out


def cal_dict_to_vector(d: Any, where: str) -> np.ndarray:
    """Inverse of :func:`vector_to_cal_dict`, naming the bad field."""
    v = np.zeros(N_PARAMS)
    for off, triad, last in ((0, "gyro", "quadratic"), (15, "accel", "lever_arm")):
        t = d.get(triad) if isinstance(d, Mapping) else None
        if not isinstance(t, Mapping):
            raise CampaignError(f"{where}.{triad}: missing or not an object")
        for key in ("scale", "bias", last):
            arr = t.get(key)
            if not isinstance(arr, list) or len(arr) != 3:
                raise CampaignError(f"{where}.{triad}.{key}: expected a list of 3 numbers")
            for i in range(3):
                slot = {"scale": 6 * i, "bias": 5 * i + 3}.get(key, 5 * i + 4)
                v[off + slot] = _num(arr[i], f"{where}.{triad}.{key}[{i}]")
        mis = t.get("misalignment")
        if not isinstance(mis, Mapping) or set(mis) != set(MIS_KEYS):
            raise CampaignError(f"{where}.{triad}.misalignment: expected the keys "
                                f"{list(MIS_KEYS)}")
        for k in MIS_KEYS:
            v[off + 5 * AXES.index(k[0]) + AXES.index(k[1])] = _num(
                mis[k], f"{where}.{triad}.misalignment.{k}")
    return v


def human(v: np.ndarray) -> np.ndarray:
    """Calibration vector in human units, scale factors as (S - 1) in ppm."""
    h = np.array(v, dtype=float)
    h[list(SCALE_INDEX)] -= 1.0
    return h / HUMAN_UNIT


def _finite_or_none(x: Any) -> Any:
    """JSON has no NaN/inf: replace them by null, recursively."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, Mapping):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite_or_none(v) for v in x]
    return x


def software() -> dict[str, str]:
    try:
        version = metadata.version("benchd")
    except metadata.PackageNotFoundError:
        version = "unknown"
    return {"name": "benchd", "version": version}


def _residuals(rs: Sequence[Residual]) -> list[dict[str, Any]]:
    return [{"file": r.file, "attitude_arcsec": [float(x) for x in r.attitude_arcsec],
             "velocity_m_s": [float(x) for x in r.velocity_m_s]} for r in rs]


def result_to_dict(result: SolveResult, campaign: Campaign,
                   inputs: Sequence[Mapping[str, str]] | None = None,
                   validation: bool = True,
                   max_temperature_span_c: float | None = None) -> dict[str, Any]:
    """The ``benchd-result/1`` document of a solve (see the module docstring)."""
    k0 = np.asarray(result.initial.vector)
    k1 = np.asarray(result.calibration.vector)
    sigma = np.asarray(result.sigma, dtype=float)
    h0, h1, hs = human(k0), human(k1), sigma / HUMAN_UNIT
    doc: dict[str, Any] = {
        "format": RESULT_FORMAT,
        "calibration": result.calibration.to_dict(),
        "sigma": vector_to_cal_dict(sigma),
        "chi2_dof": float(result.chi2_dof),
        "iterations": int(result.iterations),
        "converged": bool(result.converged),
        "unobservable": [str(s) for s in result.unobservable],
        "residuals": {"before": _residuals(result.residuals_before),
                      "after": _residuals(result.residuals_after)},
        "history": {"names": list(PARAM_NAMES),
                    "values": np.asarray(result.history, dtype=float).tolist()},
        "initial_calibration": result.initial.to_dict(),
        "parameters": [_parameter(i, h0, h1, hs, bool(result.determined[i]))
                       for i in range(N_PARAMS)] + thermal_parameters(result.thermal),
        "covariance": {"names": list(PARAM_NAMES),
                       "values": np.asarray(result.covariance, dtype=float).tolist()},
        "dof": int(result.dof),
        "mode": str(result.mode),
        "velocity_only": bool(result.velocity_only),
        "message": str(result.message),
        "software": software(),
        "campaign": {"imu": {"serial": campaign.imu_serial, "model": campaign.imu_model},
                     "sample_kind": campaign.sample_kind,
                     "sample_rate_hz": float(campaign.sample_rate_hz),
                     "datasets": len(campaign.datasets)},
    }
    if result.quality is not None:
        doc["quality"] = result.quality.to_dict()
    doc["outliers"] = [o.to_dict() for o in result.outliers]
    if result.noise is not None:
        doc["noise"] = dict(result.noise)
        if campaign.noise_report is not None:  # where the declared model came from
            rep = campaign.noise_report
            doc["noise"]["from_report"] = {k: rep.get(k) for k in (
                "source", "dataset_id", "sha256", "duration_s", "warnings")}
    doc["plates_estimated"] = {k: v.to_dict() for k, v in result.plates_estimated.items()}
    if result.gravity is not None:
        doc["gravity"] = dict(result.gravity)
    doc["uncertainty_notes"] = list(result.uncertainty_notes)
    if result.thermal is not None:
        doc["thermal"] = dict(result.thermal)
    if inputs is not None:
        doc["inputs"] = [dict(x) for x in inputs]
    if validation and campaign.datasets:
        doc["validation"] = validation_section(result, campaign)
    # conditions: the IMU temperature per dataset (solver.temperature), when recorded
    from solver.temperature import DEFAULT_MAX_SPAN_C, temperature_section

    temp = temperature_section(campaign.datasets, max_temperature_span_c or DEFAULT_MAX_SPAN_C)
    if temp is not None:
        doc["temperature"] = temp
    return _finite_or_none(doc)


def thermal_parameters(thermal: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """The temperature coefficients as extra ``parameters`` entries (``NAME.k1`` ...), human
    units per degC (what the export passes through)."""
    if thermal is None:
        return []
    t0 = thermal.get("reference_temp_c")
    out = []
    for key, block in thermal["coefficients"].items():
        for name, c in block.items():
            det = bool(c["determined"])
            out.append({"name": f"{name}.{key}", "unit": c["unit"], "initial": 0.0,
                        "estimate": c["value"], "correction": c["value"], "sigma": c["sigma"],
                        "determined": det,
                        "note": (f"temperature coefficient of (T - T0)^{key[1:]}, T0 = "
                                 f"{t0:.2f} degC" if det else
                                 "temperature coefficient not determined by these datasets")})
    return out


def _parameter(i: int, h0: np.ndarray, h1: np.ndarray, hs: np.ndarray,
               determined: bool) -> dict[str, Any]:
    out = {"name": PARAM_NAMES[i], "unit": HUMAN_LABEL[i], "initial": float(h0[i]),
           "estimate": float(h1[i]), "correction": float(h1[i] - h0[i]),
           "sigma": float(hs[i]) if determined else None, "determined": determined}
    if not determined:
        out["note"] = "kept at the initial value"
    return out


def validation_section(result: SolveResult, campaign: Campaign,
                       max_points: int = 500) -> dict[str, Any]:
    """Paper Fig 10-11 on the campaign's longest dataset: its velocity-error curve navigated
    with the initial and with the estimated calibration, and the static checks of its rests
    (mean |f| - g in ug, mean |w| - Earth rate in deg/h)."""
    from solver.validation import static_checks, velocity_curve

    ds = max(campaign.datasets, key=lambda d: d.n)
    C0 = campaign.plate_of(ds).C_nb
    curves = {name: velocity_curve(ds, cal, C0, campaign.site, max_points)
              for name, cal in (("initial", result.initial), ("estimated", result.calibration))}
    checks = {}
    for name, cal in (("initial", result.initial), ("estimated", result.calibration)):
        start, end = static_checks(ds, cal, campaign.site)
        checks[name] = [{"window_s": list(c.window_s), "f_error_ug": c.f_error_ug,
                         "w_error_deg_h": c.w_error_deg_h} for c in (start, end)]
    return {
        "dataset": ds.name,
        "t": curves["estimated"].t.tolist(),
        "series": {name: c.speed.tolist() for name, c in curves.items()},
        "max_speed_m_s": {name: c.max_speed for name, c in curves.items()},
        "static_checks": checks,
    }


def write_result(path: str | os.PathLike[str], result: SolveResult, campaign: Campaign,
                 inputs: Sequence[Mapping[str, str]] | None = None,
                 max_temperature_span_c: float | None = None) -> Path:
    """Write the result file atomically (temp file beside it, fsync, rename)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise CampaignError(f"{path}: directory {path.parent} does not exist")
    if path.is_dir():
        raise CampaignError(f"{path}: is a directory, expected a result file name")
    doc = result_to_dict(result, campaign, inputs,
                         max_temperature_span_c=max_temperature_span_c)
    return write_bytes_atomic(path, json_bytes(doc))


# --- reading back ---------------------------------------------------------------------------
def _read_residuals(x: Any, where: str) -> tuple[Residual, ...]:
    if not isinstance(x, list):
        raise CampaignError(f"{where}: expected a list of residuals")
    out = []
    for i, r in enumerate(x):
        w = f"{where}[{i}]"
        if not isinstance(r, Mapping) or not isinstance(r.get("file"), str):
            raise CampaignError(f"{w}: expected an object with 'file', 'attitude_arcsec', "
                                "'velocity_m_s'")
        vecs = []
        for key in ("attitude_arcsec", "velocity_m_s"):
            arr = r.get(key)
            if not isinstance(arr, list) or len(arr) != 3:
                raise CampaignError(f"{w}.{key}: expected a list of 3 numbers")
            vecs.append(np.array([_num(a, f"{w}.{key}") for a in arr]))
        out.append(Residual(r["file"], vecs[0], vecs[1]))
    return tuple(out)


def _matrix(x: Any, where: str, shape1: int) -> np.ndarray:
    vals = x.get("values") if isinstance(x, Mapping) else None
    if not isinstance(vals, list):
        raise CampaignError(f"{where}.values: expected a list of lists of {shape1} numbers")
    try:
        arr = np.array([[math.nan if a is None else a for a in row] for row in vals], dtype=float)
    except (TypeError, ValueError):
        raise CampaignError(f"{where}.values: expected numbers") from None
    if arr.ndim != 2 or arr.shape[1] != shape1:
        raise CampaignError(f"{where}.values: expected rows of {shape1} numbers")
    return arr


def _read_trust(doc: Mapping[str, Any], where: str) -> dict[str, Any]:
    """The optional trust fields (old files lack them)."""
    out: dict[str, Any] = {}
    params = doc.get("parameters")
    det = np.ones(N_PARAMS, dtype=bool)
    if isinstance(params, list) and len(params) >= N_PARAMS:  # the 30, then any extra
        for i, p in enumerate(params[:N_PARAMS]):
            if isinstance(p, Mapping) and p.get("determined") is False:
                det[i] = False
    if isinstance(doc.get("thermal"), Mapping):
        out["thermal"] = doc["thermal"]
    out["determined"] = det
    q = doc.get("quality")
    if q is not None:
        if not isinstance(q, Mapping) or not isinstance(q.get("reasons", []), list):
            raise CampaignError(f"{where}.quality: expected an object with verdict, reasons")
        try:
            out["quality"] = Quality(str(q.get("verdict")), tuple(str(r) for r in q["reasons"]),
                                     _num(q.get("chi2_p_value"), f"{where}.quality.chi2_p_value"))
        except (KeyError, ValueError) as err:
            raise CampaignError(f"{where}.quality: {err}") from None
    outs = doc.get("outliers", [])
    if not isinstance(outs, list):
        raise CampaignError(f"{where}.outliers: expected a list")
    try:
        out["outliers"] = tuple(
            Outlier(str(o["file"]), str(o["plate"]), _num(o["statistic"], f"{where}.outliers"),
                    _num(o["p_value"], f"{where}.outliers"), bool(o["excluded"]),
                    str(o["cause"])) for o in outs)
    except (KeyError, TypeError):
        raise CampaignError(f"{where}.outliers: expected objects with file, plate, statistic, "
                            "p_value, excluded, cause") from None
    if isinstance(doc.get("noise"), Mapping):
        out["noise"] = doc["noise"]
    if isinstance(doc.get("gravity"), Mapping):
        out["gravity"] = doc["gravity"]
    plates = doc.get("plates_estimated", {})
    if isinstance(plates, Mapping):
        try:
            out["plates_estimated"] = {
                k: PlateEstimate(np.array(v["offset_arcsec"], float),
                                 np.array(v["sigma_arcsec"], float),
                                 np.array(v["declared_sigma_arcsec"], float), v.get("warning"))
                for k, v in plates.items()}
        except (KeyError, TypeError, ValueError):
            raise CampaignError(f"{where}.plates_estimated: expected offset_arcsec, "
                                "sigma_arcsec, declared_sigma_arcsec per plate") from None
    notes = doc.get("uncertainty_notes", [])
    out["uncertainty_notes"] = tuple(str(n) for n in notes) if isinstance(notes, list) else ()
    return out


def result_from_dict(doc: Any, where: str = "result") -> SolveResult:
    if not isinstance(doc, Mapping):
        raise CampaignError(f"{where}: expected a JSON object")
    if doc.get("format") != RESULT_FORMAT:
        raise CampaignError(f"{where}.format: expected {RESULT_FORMAT!r}, got "
                            f"{doc.get('format')!r}")
    for key in ("calibration", "sigma", "chi2_dof", "iterations", "converged", "unobservable",
                "residuals", "history"):
        if key not in doc:
            raise CampaignError(f"{where}.{key}: missing")
    cal = Calibration(cal_dict_to_vector(doc["calibration"], f"{where}.calibration"))
    init = (Calibration(cal_dict_to_vector(doc["initial_calibration"],
                                           f"{where}.initial_calibration"))
            if "initial_calibration" in doc else None)
    iterations = doc["iterations"]
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise CampaignError(f"{where}.iterations: expected a non-negative integer")
    if not isinstance(doc["converged"], bool):
        raise CampaignError(f"{where}.converged: expected true or false")
    unobs = doc["unobservable"]
    if not isinstance(unobs, list) or not all(isinstance(s, str) for s in unobs):
        raise CampaignError(f"{where}.unobservable: expected a list of strings")
    res = doc["residuals"]
    if not isinstance(res, Mapping):
        raise CampaignError(f"{where}.residuals: expected an object with 'before' and 'after'")
    cov = (_matrix(doc["covariance"], f"{where}.covariance", N_PARAMS)
           if "covariance" in doc else None)
    return SolveResult(
        calibration=cal,
        initial=init,
        sigma=cal_dict_to_vector(doc["sigma"], f"{where}.sigma"),
        covariance=cov,
        chi2_dof=_num(doc["chi2_dof"], f"{where}.chi2_dof"),
        iterations=iterations,
        converged=doc["converged"],
        unobservable=tuple(unobs),
        history=_matrix(doc["history"], f"{where}.history", N_PARAMS),
        residuals_before=_read_residuals(res.get("before"), f"{where}.residuals.before"),
        residuals_after=_read_residuals(res.get("after"), f"{where}.residuals.after"),
        mode=str(doc.get("mode", "gauss-newton")),
        velocity_only=bool(doc.get("velocity_only", False)),
        message=str(doc.get("message", "")),
        dof=int(doc.get("dof", 0) or 0),
        **_read_trust(doc, where),
    )


def read_result(path: str | os.PathLike[str]) -> SolveResult:
    path = Path(path)
    return result_from_dict(load_json(path), where=str(path))
