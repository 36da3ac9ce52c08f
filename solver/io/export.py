"""Export a result as navigation software uses it, and apply a calibration to raw samples.

``benchd export RESULT --format json|csv|yaml|kalibr`` writes the compensation
(``benchd-compensation/1``): matrices, bias vectors, quadratic and lever-arm terms in SI
with their units, their 1σ, the equation that applies them and its sign conventions, which
are exactly :mod:`solver.model`'s (the solver estimated the numbers through that equation,
so any other reading of them is wrong).  ``kalibr`` writes a Kalibr-style ``imu.yaml`` of the
noise instead.  ``benchd apply CAL CAMPAIGN_DIR|CSV`` runs the same equation over raw
samples (:meth:`solver.model.Calibration.apply`, both sample kinds).

Parameters are taken from the result's ``parameters`` list generically: the 30 of the model
fill the matrices, any others (e.g. temperature coefficients) pass through in
``parameters`` with their name, unit and σ.  Every file is written atomically.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import os
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from solver.apply import apply_calibration, thermal_vectors
from solver.campaign import Campaign, Dataset
from solver.io.campaign import (
    CAMPAIGN_FILE,
    CampaignError,
    load_json,
    parse_calibration,
    read_campaign,
    read_dataset_csv,
    write_campaign,
)
from solver.io.files import json_bytes, write_bytes_atomic
from solver.io.result import RESULT_FORMAT, cal_dict_to_vector, result_from_dict
from solver.model import PARAM_NAMES, Calibration
from solver.units import DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

EXPORT_FORMAT = "benchd-compensation/1"
FORMATS = ("json", "csv", "yaml", "kalibr")
APPLIED_FILE = "applied.json"

# The equation, worded once; identical to solver.model (Eq 1 and Eq 6 of the paper).
EQUATION = {
    "gyro": "w = M_g @ w_raw + b_g + e * (w_raw * w_raw)",
    "accel": ("f = M_a @ f_raw + b_a + r * [w_y^2 + w_z^2, w_x^2 + w_z^2, w_x^2 + w_y^2]"
              "   (w: the compensated rate of the gyro line)"),
    "increment": ("increment samples (dtheta_raw, dv_raw over h = 1/rate): w_raw = "
                  "dtheta_raw / h, f_raw = dv_raw / h, then dtheta = h * w, dv = h * f"),
}
CONVENTIONS = [
    "raw -> compensated: the terms map what the IMU outputs to the true rate and specific "
    "force; they are not the sensor error model (do not invert them)",
    "body frame b: the IMU's mechanical reference (the alignment plate), axes x y z as the "
    "IMU labels them; NED navigation frame for the solve",
    "'@' is the matrix product, '*' elementwise; vectors are columns [x, y, z]",
    "M[i][j] (row i = compensated axis, column j = raw axis): diagonal = scale factor "
    "(1 + error), off-diagonal = misalignment ij, small angles in rad",
    "biases are ADDED after the matrix (b_g, b_a); the bias in the form "
    "w = M_g @ (w_raw - b0) is given as bias_before_matrix = -inv(M) @ b",
    "e (gyro quadratic) multiplies the square of the RAW rate; r (lever arm) multiplies the "
    "squares of the COMPENSATED rates",
    "SI units: rad/s, m/s^2, m, s; sigma is 1 sigma, null where the data do not determine a "
    "parameter (it is then kept at its initial value)",
]
UNITS = {"matrix": "1", "gyro_bias": "rad/s", "gyro_quadratic": "s/rad",
         "accel_bias": "m/s^2", "lever_arm": "m", "rate": "rad/s", "specific_force": "m/s^2"}


class ExportError(ValueError):
    """Bad export/apply input; the message names the file, field or option."""


# --- reading what to export ------------------------------------------------------------------
def load_result_doc(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A ``benchd-result/1`` document, validated by the result reader (errors name the
    field), as the raw dict so that extra parameters pass through."""
    p = Path(path)
    try:
        doc = load_json(p)
        result_from_dict(doc, where=str(p))
    except CampaignError as err:
        raise ExportError(str(err)) from None
    return doc


def _sigma_vector(doc: Mapping[str, Any]) -> np.ndarray:
    """SI 1σ per model parameter, NaN where not determined."""
    sig = cal_dict_to_vector(doc["sigma"], "result.sigma")
    for p in doc.get("parameters") or []:
        if isinstance(p, Mapping) and p.get("determined") is False and p.get("name") in \
                PARAM_NAMES:
            sig[PARAM_NAMES.index(p["name"])] = math.nan
    return sig


def _mat(v: np.ndarray, off: int) -> list[list[float | None]]:
    return [[_f(v[off + 5 * i + j]) for j in range(3)] for i in range(3)]


def _vec(v: np.ndarray, idx: tuple[int, int, int]) -> list[float | None]:
    return [_f(v[i]) for i in idx]


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def compensation(doc: Mapping[str, Any], source: str = "", source_sha256: str = ""
                 ) -> dict[str, Any]:
    """The ``benchd-compensation/1`` document of a result document."""
    cal = Calibration(cal_dict_to_vector(doc["calibration"], "result.calibration"))
    k, s = cal.vector, _sigma_vector(doc)
    triads: dict[str, Any] = {}
    for name, off, last, bias_unit, last_unit in (
        ("gyro", 0, "quadratic", UNITS["gyro_bias"], UNITS["gyro_quadratic"]),
        ("accel", 15, "lever_arm", UNITS["accel_bias"], UNITS["lever_arm"]),
    ):
        bi = (off + 3, off + 8, off + 13)
        li = (off + 4, off + 9, off + 14)
        M = np.array([[k[off + 5 * i + j] for j in range(3)] for i in range(3)])
        b = k[list(bi)]
        triads[name] = {
            "matrix": _mat(k, off), "matrix_sigma": _mat(s, off), "matrix_unit": UNITS["matrix"],
            "bias": _vec(k, bi), "bias_sigma": _vec(s, bi), "bias_unit": bias_unit,
            last: _vec(k, li), f"{last}_sigma": _vec(s, li), f"{last}_unit": last_unit,
            "bias_before_matrix": [_f(x) for x in -np.linalg.solve(M, b)],
        }
    camp_doc = doc.get("campaign")
    camp: Mapping[str, Any] = camp_doc if isinstance(camp_doc, Mapping) else {}
    imu_doc = camp.get("imu")
    imu: Mapping[str, Any] = imu_doc if isinstance(imu_doc, Mapping) else {}
    params = []
    for p in doc.get("parameters") or []:
        if isinstance(p, Mapping) and "name" in p:
            params.append({key: p.get(key) for key in ("name", "unit", "estimate", "sigma",
                                                        "determined")})
    out: dict[str, Any] = {
        "format": EXPORT_FORMAT,
        "equation": dict(EQUATION),
        "conventions": list(CONVENTIONS),
        "units": dict(UNITS),
        "imu": {"serial": imu.get("serial"), "model": imu.get("model")},
        "sample_kind": camp.get("sample_kind"),
        "sample_rate_hz": camp.get("sample_rate_hz"),
        "gyro": triads["gyro"],
        "accel": triads["accel"],
        # every parameter of the result, human units as the result states them; those beyond
        # the 30 of the equation (e.g. temperature coefficients) are here only
        "parameters": params,
        "extra_parameters": [p["name"] for p in params if p["name"] not in PARAM_NAMES],
        "source": {"file": source, "sha256": source_sha256, "format": RESULT_FORMAT,
                   "software": doc.get("software"),
                   "verdict": (doc.get("quality") or {}).get("verdict")},
    }
    thermal = doc.get("thermal")
    if isinstance(thermal, Mapping):
        # the matrices above are k0, the calibration at T0; each parameter at temperature T
        # is k(T) = k0 + k1 (T - T0) [+ k2 (T - T0)^2], coefficients in human units per degC
        out["equation"]["thermal"] = (
            f"{thermal.get('model', 'k(T) = k0 + k1 (T - T0)')}; T0 = "
            f"{thermal.get('reference_temp_c')} degC; the terms above are k0 (at T0); "
            "coefficients in the parameters' human units per degC^p (a scale "
            "coefficient is that of S - 1, and so of S); not determined: null, not applied")
        out["thermal"] = {k: thermal.get(k) for k in ("order", "reference_temp_c", "model",
                                                      "coefficients") if k in thermal}
    cov = doc.get("covariance")
    if isinstance(cov, Mapping):
        out["covariance"] = {"names": cov.get("names"), "values": cov.get("values"),
                             "unit": "SI, the parameters' own units"}
    return out


def calibration_from_compensation(doc: Mapping[str, Any], where: str) -> Calibration:
    """Back from a ``benchd-compensation/1`` document (so ``apply`` takes an export)."""
    try:
        parts = []
        for triad, last in (("gyro", "quadratic"), ("accel", "lever_arm")):
            t = doc[triad]
            parts += [np.array(t["matrix"], float), np.array(t["bias"], float),
                      np.array(t[last], float)]
            if parts[-3].shape != (3, 3) or parts[-2].shape != (3,) or parts[-1].shape != (3,):
                raise ValueError
        return Calibration.from_parts(*parts)
    except (KeyError, TypeError, ValueError):
        raise ExportError(f"{where}: expected gyro/accel with matrix (3x3), bias and "
                          "quadratic/lever_arm (3 numbers each)") from None


# --- the formats -------------------------------------------------------------------------
def compensation_csv(comp: Mapping[str, Any]) -> str:
    """One row per element: ``quantity,row,col,value,sigma,unit,parameter``; the equation and
    conventions as leading ``#`` lines (``comment='#'`` in pandas, skip them elsewhere)."""
    buf = io.StringIO()
    buf.write(f"# {EXPORT_FORMAT} IMU {comp['imu'].get('serial')} "
              f"({comp['imu'].get('model')})\n")
    for key, line in comp["equation"].items():
        buf.write(f"# {key}: {line}\n")
    for line in comp["conventions"]:
        buf.write(f"# {line}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["quantity", "row", "col", "value", "sigma", "unit", "parameter"])
    names: dict[tuple[str, str, int, int | None], str] = {}
    for off, triad in ((0, "gyro"), (15, "accel")):
        for i in range(3):
            for j in range(3):
                names[(triad, "matrix", i, j)] = PARAM_NAMES[off + 5 * i + j]
            names[(triad, "bias", i, None)] = PARAM_NAMES[off + 5 * i + 3]
            names[(triad, "last", i, None)] = PARAM_NAMES[off + 5 * i + 4]

    def cell(x: Any) -> str:
        return "" if x is None else repr(float(x))

    for triad, last in (("gyro", "quadratic"), ("accel", "lever_arm")):
        t = comp[triad]
        for i in range(3):
            for j in range(3):
                w.writerow([f"{triad}.matrix", i + 1, j + 1, cell(t["matrix"][i][j]),
                            cell(t["matrix_sigma"][i][j]), t["matrix_unit"],
                            names[(triad, "matrix", i, j)]])
        for key, nkey in (("bias", "bias"), (last, "last")):
            for i in range(3):
                w.writerow([f"{triad}.{key}", i + 1, "", cell(t[key][i]),
                            cell(t[f"{key}_sigma"][i]), t[f"{key}_unit"],
                            names[(triad, nkey, i, None)]])
    extra = set(comp["extra_parameters"])
    for p in comp["parameters"]:
        if p["name"] in extra:  # beyond the equation: human units as the result states them
            w.writerow(["extra", "", "", cell(p["estimate"]), cell(p["sigma"]),
                        p.get("unit") or "", p["name"]])
    return buf.getvalue()


def compensation_yaml(comp: Mapping[str, Any]) -> str:
    """The JSON document as block YAML; lists of numbers (vectors, matrix rows) in flow
    style so that a matrix reads as three rows."""
    import yaml

    class Dumper(yaml.SafeDumper):
        pass

    def seq(dumper: yaml.SafeDumper, data: list) -> Any:
        flow = all(x is None or isinstance(x, (int, float)) for x in data)
        return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=flow)

    Dumper.add_representer(list, seq)
    head = f"# {EXPORT_FORMAT}: compensation of IMU {comp['imu'].get('serial')}\n"
    return head + yaml.dump(dict(comp), Dumper=Dumper, sort_keys=False, width=100,
                            allow_unicode=True, default_flow_style=False)


def kalibr_from_result(doc: Mapping[str, Any], noise_report: Mapping[str, Any] | None = None
                       ) -> str:
    """Kalibr imu.yaml.  With a ``benchd-noise/1`` report its own YAML (all four terms);
    from a result alone the white-noise densities the solve used (worst axis when
    measured), the random walks said to be missing (a result has no such terms)."""
    if noise_report is not None:
        from solver.io.noise_report import kalibr_yaml

        return kalibr_yaml(dict(noise_report))
    noise = doc.get("noise")
    if not isinstance(noise, Mapping):
        raise ExportError("result.noise: missing (a result written before noise reporting); "
                          "pass --noise REPORT from `benchd noise`")
    used = noise.get("used")
    src = noise.get("measured") if used == "measured" else noise.get("declared")
    if not isinstance(src, Mapping):
        raise ExportError(f"result.noise.{used}: missing; pass --noise REPORT")

    def worst(key: str) -> float:
        v = src.get(key)
        vals = v if isinstance(v, list) else [v]
        if not vals or any(not isinstance(x, (int, float)) for x in vals):
            raise ExportError(f"result.noise.{used}.{key}: expected numbers")
        return float(max(vals))

    camp = doc.get("campaign") or {}
    rate = camp.get("sample_rate_hz")
    lines = [
        f"# Kalibr IMU noise model from a {RESULT_FORMAT} result (noise '{used}' by the solve;",
        "# continuous-time densities: a discrete filter at rate r uses sigma_d = density *",
        "# sqrt(r)).  The result holds white noise only: the random walks are not in it;",
        "# measure them with `benchd noise` and export with --noise REPORT.",
        f"# IMU: {(camp.get('imu') or {}).get('serial')}",
        f"gyroscope_noise_density: {worst('arw_deg_per_sqrt_h') * DEG_PER_SQRT_H:.6e}"
        "  # rad/s/sqrt(Hz), worst axis",
        f"accelerometer_noise_density: "
        f"{worst('vrw_m_per_s_per_sqrt_h') * M_PER_S_PER_SQRT_H:.6e}"
        "  # m/s^2/sqrt(Hz), worst axis",
        "# gyroscope_random_walk: not in the result",
        "# accelerometer_random_walk: not in the result",
    ]
    if isinstance(rate, (int, float)):
        lines.append(f"update_rate: {float(rate):.6g}  # Hz")
    return "\n".join(lines) + "\n"


def export_text(doc: Mapping[str, Any], fmt: str, source: str = "", source_sha256: str = "",
                noise_report: Mapping[str, Any] | None = None) -> str:
    if fmt not in FORMATS:
        raise ExportError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if fmt == "kalibr":
        return kalibr_from_result(doc, noise_report)
    comp = compensation(doc, source, source_sha256)
    if fmt == "json":
        return json_bytes(comp).decode("utf-8")
    if fmt == "csv":
        return compensation_csv(comp)
    return compensation_yaml(comp)


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def export_file(result: str | os.PathLike[str], fmt: str, out: str | os.PathLike[str],
                noise: str | os.PathLike[str] | None = None) -> Path:
    """Read, format and write atomically; errors name the file or option."""
    rpath, opath = Path(result), Path(out)
    _check_out_file(opath)
    doc = load_result_doc(rpath)
    report = None
    if noise is not None:
        report = load_json(Path(noise))
        if not isinstance(report, Mapping) or report.get("format") != "benchd-noise/1":
            raise ExportError(f"--noise {noise}: expected a benchd-noise/1 report")
    text = export_text(doc, fmt, rpath.name, sha256_file(rpath), report)
    return write_bytes_atomic(opath, text.encode("utf-8"))


def _check_out_file(p: Path) -> None:
    if p.is_dir():
        raise ExportError(f"--out {p}: is a directory, expected a file name")
    if not p.parent.is_dir():
        raise ExportError(f"--out {p}: directory {p.parent} does not exist")


# --- apply -------------------------------------------------------------------------------
def load_calibration(path: str | os.PathLike[str]) -> Calibration:
    """A result file, a ``benchd-compensation/1`` export (JSON) or a bare CAL object."""
    return load_calibration_and_thermal(path)[0]


def load_calibration_and_thermal(path: str | os.PathLike[str]
                                 ) -> tuple[Calibration, dict[str, Any] | None]:
    """The calibration and, when the file has them, its temperature coefficients (the
    ``thermal`` section of a result or an export)."""
    p = Path(path)
    try:
        doc = load_json(p)
    except CampaignError as err:
        raise ExportError(str(err)) from None
    if not isinstance(doc, Mapping):
        raise ExportError(f"{p}: expected a JSON object (result, compensation or CAL)")
    fmt = doc.get("format")
    thermal = doc.get("thermal") if isinstance(doc.get("thermal"), Mapping) else None
    if thermal is not None:
        try:
            thermal_vectors(thermal)
        except (KeyError, TypeError, ValueError):
            raise ExportError(f"{p}: thermal: expected order, reference_temp_c and "
                              "coefficients k1.. per parameter (docs/formats.md)") from None
    try:
        if fmt == EXPORT_FORMAT:
            return calibration_from_compensation(doc, str(p)), thermal
        if fmt == RESULT_FORMAT:
            return result_from_dict(doc, where=str(p)).calibration, thermal
        if fmt is None and "gyro" in doc:
            return parse_calibration(doc, str(p)), None
    except CampaignError as err:
        raise ExportError(str(err)) from None
    raise ExportError(f"{p}: expected a {RESULT_FORMAT} result, a {EXPORT_FORMAT} export or "
                      f"a CAL object (gyro, accel); got format {fmt!r}")


def apply_dataset(cal: Calibration, ds: Dataset,
                  thermal: Mapping[str, Any] | None = None) -> Dataset:
    """The dataset with ``cal`` applied (same kind, times and temperatures); with
    temperature coefficients and a ``temp_c`` column, each sample at its temperature."""
    g, a = apply_calibration(cal, ds.gyro, ds.accel, ds.sample_kind, ds.dt, thermal, ds.temperature)
    return replace(ds, gyro=g, accel=a)


def apply_campaign(cal: Calibration, campaign: Campaign,
                   thermal: Mapping[str, Any] | None = None) -> Campaign:
    """Every dataset compensated; the initial calibration becomes nominal (the samples now
    are compensated ones), so the directory is again a campaign to solve or analyse."""
    return replace(campaign,
                   datasets=tuple(apply_dataset(cal, d, thermal) for d in campaign.datasets),
                   initial_calibration=Calibration.nominal())


def _thermal_note(thermal: Mapping[str, Any] | None, datasets: list[Dataset]) -> Any:
    if thermal is None:
        return None
    t0, _, skipped = thermal_vectors(thermal)
    without = [d.name for d in datasets if d.temperature is None]
    return {"reference_temp_c": t0, "order": int(thermal["order"]),
            "not_applied": skipped,
            "at_reference_temperature": without,
            "note": "each sample compensated at its temp_c with k(T); datasets without "
                    "temp_c at T0 (k0 only); coefficients not determined are not applied"}


def _applied_doc(cal: Calibration, cal_path: Path, source: Path,
                 thermal_note: Any = None) -> dict[str, Any]:
    out = {"format": "benchd-applied/1", "calibration": cal.to_dict(),
           "calibration_file": str(cal_path), "calibration_sha256": sha256_file(cal_path),
           "source": str(source), "equation": dict(EQUATION)}
    if thermal_note is not None:
        out["thermal"] = thermal_note
    return out


def sniff_csv(path: Path) -> tuple[str, float]:
    """(kind, rate) of a dataset CSV from its first two time stamps: the rate kind starts at
    t = 0, the increment kind at t = h."""
    try:
        with path.open(encoding="utf-8") as fh:
            fh.readline()
            rows = [fh.readline() for _ in range(2)]
        t = [float(r.split(",", 1)[0]) for r in rows]
    except (OSError, UnicodeDecodeError, ValueError):
        raise ExportError(f"{path}: cannot read two samples of the t column (give --kind "
                          "and --rate)") from None
    h = t[1] - t[0]
    if not (math.isfinite(h) and h > 0):
        raise ExportError(f"{path} lines 2-3 column t: time does not increase")
    rate = 1.0 / h
    if abs(rate - round(rate)) < 1e-6 * rate:
        rate = float(round(rate))
    sample_kind = "rate" if abs(t[0]) < 0.5 * h else "increment"
    return sample_kind, rate


def apply_files(cal_path: str | os.PathLike[str], source: str | os.PathLike[str],
                out: str | os.PathLike[str], sample_kind: str | None = None,
                rate_hz: float | None = None, overwrite: bool = False) -> Path:
    """Apply a calibration to a campaign directory (-> a campaign directory ``out``) or to
    one dataset CSV (-> ``out/<name>``); atomic, nothing half-written on error."""
    cal_p, src, dst = Path(cal_path), Path(source), Path(out)
    cal, thermal = load_calibration_and_thermal(cal_p)
    try:
        if src.is_dir():
            if not (src / CAMPAIGN_FILE).is_file():
                raise ExportError(f"{src}: directory has no {CAMPAIGN_FILE}")
            if dst.resolve() == src.resolve():
                raise ExportError(f"--out {dst}: is the input campaign (write elsewhere)")
            camp = read_campaign(src)
            note = _thermal_note(thermal, list(camp.datasets))
            return write_campaign(dst, apply_campaign(cal, camp, thermal),
                                  extra_files={APPLIED_FILE: _applied_doc(cal, cal_p, src,
                                                                          note)},
                                  overwrite=overwrite)
        if not src.is_file():
            raise ExportError(f"{src}: no such file or directory")
        k, r = sniff_csv(src)
        sample_kind, rate_hz = sample_kind or k, rate_hz or r
        data = read_dataset_csv(src, str(src), sample_kind, rate_hz)
    except CampaignError as err:
        raise ExportError(str(err)) from None
    if dst.exists() and not dst.is_dir():
        raise ExportError(f"--out {dst}: exists and is not a directory")
    if not dst.parent.is_dir():
        raise ExportError(f"--out {dst}: directory {dst.parent} does not exist")
    target = dst / src.name
    if target.resolve() == src.resolve():
        raise ExportError(f"--out {dst}: would overwrite the input {src}")
    if target.exists() and not overwrite:
        raise ExportError(f"{target}: exists (use --overwrite to replace it)")
    ds = Dataset(src.name, "", sample_kind, rate_hz, data[:, 1:4], data[:, 4:7],
                 data[:, 7] if data.shape[1] > 7 else None)
    from solver.io.campaign import dataset_csv_bytes

    dst.mkdir(exist_ok=True)
    write_bytes_atomic(target, dataset_csv_bytes(apply_dataset(cal, ds, thermal)))
    return target
