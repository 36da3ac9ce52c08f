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
docs/formats.md), ``thermal`` (temperature coefficients, :mod:`solver.thermal`; also
appended to ``parameters`` as ``NAME.k1`` ...), ``validation`` (:mod:`solver.validation`),
``temperature`` (:mod:`solver.temperature`) and, from the daemon, ``options``.  Non-finite
numbers are written as ``null`` (JSON has no NaN) and read back as NaN.

The writer is serialization only: :func:`solver.estimator.solve` computes every section
(:mod:`solver.result_sections`).  :func:`read_result` gives back a
:class:`solver.result.SolveResult`, the type the estimator returns, with every section: the
reports take only that type, and writing a result read back gives the same bytes.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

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
from solver.result_sections import (
    CampaignSummary,
    GravitySection,
    InputFile,
    NoiseSection,
    RequestedOptions,
    Software,
    TemperatureSection,
    ThermalSection,
    ValidationSection,
)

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


def _residuals(rs: Sequence[Residual]) -> list[dict[str, Any]]:
    return [{"file": r.file, "attitude_arcsec": [float(x) for x in r.attitude_arcsec],
             "velocity_m_s": [float(x) for x in r.velocity_m_s]} for r in rs]


def result_to_dict(result: SolveResult) -> dict[str, Any]:
    """The ``benchd-result/1`` document of a result (see the module docstring): only
    serialization, every section was computed by the solve.  Members a result read from an
    old file lacks (None) are left out, so a result read back writes the same document."""
    sigma = np.asarray(result.sigma, dtype=float)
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
    }
    if result.initial is not None:
        h0, h1, hs = human(result.initial.vector), human(result.calibration.vector), \
            sigma / HUMAN_UNIT
        doc["initial_calibration"] = result.initial.to_dict()
        doc["parameters"] = [_parameter(i, h0, h1, hs, bool(result.determined[i]))
                             for i in range(N_PARAMS)] + thermal_parameters(result.thermal)
    if result.covariance is not None:
        doc["covariance"] = {"names": list(PARAM_NAMES),
                             "values": np.asarray(result.covariance, dtype=float).tolist()}
    doc.update(dof=int(result.dof), mode=str(result.mode),
               velocity_only=bool(result.velocity_only), message=str(result.message))
    optional: list[tuple[str, Any]] = [
        ("software", result.software), ("campaign", result.campaign),
        ("quality", result.quality)]
    doc.update((k, v.to_dict()) for k, v in optional if v is not None)
    doc["outliers"] = [o.to_dict() for o in result.outliers]
    if result.noise is not None:
        doc["noise"] = result.noise.to_dict()
    doc["plates_estimated"] = {k: v.to_dict() for k, v in result.plates_estimated.items()}
    if result.gravity is not None:
        doc["gravity"] = result.gravity.to_dict()
    doc["uncertainty_notes"] = list(result.uncertainty_notes)
    if result.thermal is not None:
        doc["thermal"] = result.thermal.to_dict()
    if result.inputs is not None:
        doc["inputs"] = [x.to_dict() for x in result.inputs]
    optional = [("validation", result.validation), ("temperature", result.temperature),
                ("options", result.options)]
    doc.update((k, v.to_dict()) for k, v in optional if v is not None)
    return _finite_or_none(doc)


def thermal_parameters(thermal: ThermalSection | None) -> list[dict[str, Any]]:
    """The temperature coefficients as extra ``parameters`` entries (``NAME.k1`` ...), human
    units per degC (what the export passes through)."""
    if thermal is None:
        return []
    t0 = thermal.reference_temp_c
    out = []
    for key, block in thermal.coefficients:
        for name, c in block:
            det = bool(c.determined)
            out.append({"name": f"{name}.{key}", "unit": c.unit, "initial": 0.0,
                        "estimate": c.value, "correction": c.value, "sigma": c.sigma,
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


def write_result(path: str | os.PathLike[str], result: SolveResult) -> Path:
    """Write the result file atomically (temp file beside it, fsync, rename)."""
    path = Path(path)
    if not path.parent.is_dir():
        raise CampaignError(f"{path}: directory {path.parent} does not exist")
    if path.is_dir():
        raise CampaignError(f"{path}: is a directory, expected a result file name")
    return write_bytes_atomic(path, json_bytes(result_to_dict(result)))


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
    for key, cls in SECTIONS.items():
        if doc.get(key) is not None:
            try:
                out[key] = cls.from_dict(doc[key])
            except (KeyError, TypeError, ValueError) as err:
                raise CampaignError(f"{where}.{key}: not a {key} section ({err!r})") from None
    inputs = doc.get("inputs")
    if inputs is not None:
        try:
            out["inputs"] = tuple(InputFile.from_dict(x) for x in inputs)
        except (KeyError, TypeError, ValueError):
            raise CampaignError(f"{where}.inputs: expected a list of objects with file, "
                                "sha256") from None
    return out


# The sections read back as records (solver.result_sections), by their key in the file.
SECTIONS: dict[str, Any] = {
    "software": Software, "campaign": CampaignSummary, "noise": NoiseSection,
    "gravity": GravitySection, "thermal": ThermalSection, "validation": ValidationSection,
    "temperature": TemperatureSection, "options": RequestedOptions,
}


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
