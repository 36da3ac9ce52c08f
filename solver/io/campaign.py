"""Campaign directories (the ``benchd-campaign/1`` contract): strict reading, atomic writing.

Layout of a campaign directory::

    campaign.json      format tag, IMU, site, sample kind and rate, plates, noise model,
                       initial calibration, datasets [{"file": "ds01.csv", "plate": "<name>"}]
    ds01.csv ...       header ``t,gx,gy,gz,ax,ay,az``; t in s from the dataset start;
                       optionally a last column ``temp_c`` (IMU temperature, deg C)
    ds01.npy ...       optional binary copy of a CSV (same columns, structured float64),
                       listed as the dataset's ``binary`` {file, sha256, csv_sha256}; read
                       instead of the CSV only while the CSV still has ``csv_sha256``

Optional ``noise_report`` (extension): a ``benchd-noise/1`` report of the IMU's static run,
as a file name relative to the campaign directory or the document inline; it gives the
noise model's ARW, VRW and bias terms (``noise`` keeps the plate repeatability).  ``noise``
may carry the bias terms itself (``gyro_bias_instability_deg_per_h`` ... see docs/formats.md).

Extension files (e.g. the simulator's ``truth.json``) may sit beside campaign.json; unknown
JSON keys are accepted so that the contract can be extended without breaking readers.

Every problem with the input raises :class:`CampaignError` naming the file and the line or
field and what is allowed.  Writing goes to a temporary directory beside the target which is
fsynced and renamed into place, so a failed write leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from solver.campaign import BIAS_NOISE_KEYS, SAMPLE_KINDS, Campaign, Dataset, NoiseModel, Plate
from solver.earth import Site
from solver.io.files import fsync_dir, fsync_write, json_bytes
from solver.model import Calibration

FORMAT = "benchd-campaign/1"
CAMPAIGN_FILE = "campaign.json"
COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
HEADER = ",".join(COLUMNS)
TEMP_COLUMN = "temp_c"  # optional 8th column (extension): IMU temperature in deg C
BINARY_SUFFIX = ".npy"
MIN_DURATION_S = 10.0
# Allowed deviation of a time stamp from the uniform grid, as a fraction of h.  1% admits
# float32 time stamps up to ~1 min at 2 kHz; over N samples it pins the rate to ~0.01/N.
TIME_TOLERANCE = 0.01


class CampaignError(ValueError):
    """Bad campaign or result input; the message names the file and the line or field."""


# --- small JSON validators ----------------------------------------------------------------
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _number(obj: Mapping[str, Any], key: str, where: str, *, positive: bool = False,
            nonnegative: bool = False) -> float:
    if key not in obj:
        raise CampaignError(f"{where}.{key}: missing (expected a number)")
    v = obj[key]
    if not _is_number(v):
        raise CampaignError(f"{where}.{key}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise CampaignError(f"{where}.{key}: must be finite, got {v!r}")
    if positive and v <= 0.0:
        raise CampaignError(f"{where}.{key}: must be > 0, got {v!r}")
    if nonnegative and v < 0.0:
        raise CampaignError(f"{where}.{key}: must be >= 0, got {v!r}")
    return v


def _string(obj: Mapping[str, Any], key: str, where: str) -> str:
    if key not in obj:
        raise CampaignError(f"{where}.{key}: missing (expected a string)")
    v = obj[key]
    if not isinstance(v, str):
        raise CampaignError(f"{where}.{key}: expected a string, got {v!r}")
    return v


def _object(obj: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    if key not in obj:
        raise CampaignError(f"{where}.{key}: missing (expected an object)")
    v = obj[key]
    if not isinstance(v, Mapping):
        raise CampaignError(f"{where}.{key}: expected an object, got {type(v).__name__}")
    return v


def _optional_list(obj: Mapping[str, Any], key: str, where: str, n: int,
                   nonnegative: bool = False) -> tuple[float, ...] | None:
    """An optional list of ``n`` finite numbers; None when absent."""
    if key not in obj or obj[key] is None:
        return None
    v = obj[key]
    if (not isinstance(v, list) or len(v) != n or not all(_is_number(x) for x in v)
            or not all(math.isfinite(x) for x in v)):
        raise CampaignError(f"{where}.{key}: expected a list of {n} finite numbers, got {v!r}")
    if nonnegative and any(x < 0 for x in v):
        raise CampaignError(f"{where}.{key}: values must be >= 0, got {v!r}")
    return tuple(float(x) for x in v)


def _optional_number(obj: Mapping[str, Any], key: str, where: str, **kw: bool) -> float | None:
    return None if obj.get(key) is None else _number(obj, key, where, **kw)


def parse_site(site_d: Mapping[str, Any], where: str) -> Site:
    """site: latitude_deg, longitude_deg, height_m; optional gravity_m_s2 (surveyed),
    gravity_sigma_mgal, deflection_arcsec [xi, eta]."""
    lat = _number(site_d, "latitude_deg", where)
    if not -90.0 <= lat <= 90.0:
        raise CampaignError(f"{where}.latitude_deg: must be within [-90, 90], got {lat}")
    g = _optional_number(site_d, "gravity_m_s2", where, positive=True)
    if g is not None and not 9.7 <= g <= 9.9:
        raise CampaignError(f"{where}.gravity_m_s2: expected a surveyed gravity magnitude "
                            f"within [9.7, 9.9] m/s^2, got {g}")
    defl = _optional_list(site_d, "deflection_arcsec", where, 2)
    return Site(lat, _number(site_d, "longitude_deg", where), _number(site_d, "height_m", where),
                gravity_m_s2=g,
                gravity_sigma_mgal=_optional_number(site_d, "gravity_sigma_mgal", where,
                                                    nonnegative=True),
                deflection_arcsec=None if defl is None else (defl[0], defl[1]))


def site_to_dict(s: Site) -> dict[str, Any]:
    out: dict[str, Any] = {"latitude_deg": float(s.latitude_deg),
                           "longitude_deg": float(s.longitude_deg), "height_m": float(s.height_m)}
    if s.gravity_m_s2 is not None:
        out["gravity_m_s2"] = float(s.gravity_m_s2)
    if s.gravity_sigma_mgal is not None:
        out["gravity_sigma_mgal"] = float(s.gravity_sigma_mgal)
    if s.deflection_arcsec is not None:
        out["deflection_arcsec"] = [float(x) for x in s.deflection_arcsec]
    return out


def load_json(path: Path) -> Any:
    """Parse a JSON file; syntax errors name the file, line and column."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise CampaignError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise CampaignError(f"{path}: cannot read: {err}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise CampaignError(
            f"{path} line {err.lineno} column {err.colno}: invalid JSON: {err.msg}"
        ) from None


def safe_relative(name: Any, where: str) -> str:
    """A dataset/extension file name must be a plain relative path inside the directory."""
    if not isinstance(name, str) or not name.strip():
        raise CampaignError(f"{where}: expected a non-empty relative file name, got {name!r}")
    if "\\" in name or name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise CampaignError(
            f"{where}: {name!r} must be a relative path inside the campaign directory "
            "(forward slashes, no absolute paths)"
        )
    p = PurePosixPath(name)
    if any(part == ".." for part in p.parts):
        raise CampaignError(f"{where}: {name!r} must not contain '..' (files stay inside the "
                            "campaign directory)")
    if p.name in ("", ".") or name.endswith("/"):
        raise CampaignError(f"{where}: {name!r} is not a file name")
    return str(p)


def parse_calibration(d: Any, where: str) -> Calibration:
    try:
        return Calibration.from_dict(d, where=where)
    except ValueError as err:
        raise CampaignError(str(err)) from None


def parse_campaign_json(doc: Any, where: str = CAMPAIGN_FILE) -> tuple[dict[str, Any], list]:
    """Validate the campaign.json document; returns the header fields and the dataset list
    ``[(file, plate), ...]`` (files not yet read)."""
    if not isinstance(doc, Mapping):
        raise CampaignError(f"{where}: expected a JSON object at the top level")
    fmt = doc.get("format")
    if fmt != FORMAT:
        raise CampaignError(f"{where}.format: expected {FORMAT!r}, got {fmt!r}")
    imu = _object(doc, "imu", where)
    site = parse_site(_object(doc, "site", where), f"{where}.site")
    kind = doc.get("sample_kind")
    if kind not in SAMPLE_KINDS:
        raise CampaignError(f"{where}.sample_kind: expected one of {list(SAMPLE_KINDS)}, "
                            f"got {kind!r}")
    rate = _number(doc, "sample_rate_hz", where, positive=True)
    plates_d = _object(doc, "plates", where)
    if not plates_d:
        raise CampaignError(f"{where}.plates: at least one plate pose is required")
    plates: dict[str, Plate] = {}
    for name, pose in plates_d.items():
        pw = f"{where}.plates.{name}"
        if not name:
            raise CampaignError(f"{where}.plates: plate names must be non-empty")
        if not isinstance(pose, Mapping):
            raise CampaignError(f"{pw}: expected an object with roll_deg, pitch_deg, yaw_deg")
        sig = _optional_list(pose, "sigma_arcsec", pw, 3, nonnegative=True)
        if sig is not None and min(sig) <= 0.0:
            raise CampaignError(f"{pw}.sigma_arcsec: each 1 sigma must be > 0 (omit the field "
                                f"for an exact pose), got {list(sig)}")
        plates[name] = Plate(name, _number(pose, "roll_deg", pw), _number(pose, "pitch_deg", pw),
                             _number(pose, "yaw_deg", pw),
                             None if sig is None else (sig[0], sig[1], sig[2]))
    noise_d = _object(doc, "noise", where)
    nw = f"{where}.noise"
    # ARW and VRW must be > 0: the solver weights every dataset by this noise model, and a
    # zero white-noise level would make its end-error covariance singular.
    noise = NoiseModel.from_human(
        _number(noise_d, "arw_deg_per_sqrt_h", nw, positive=True),
        _number(noise_d, "vrw_m_per_s_per_sqrt_h", nw, positive=True),
        _number(noise_d, "plate_repeatability_arcsec", nw, nonnegative=True),
    )
    relock = _optional_number(noise_d, "relock_repeatability_arcsec", nw, nonnegative=True)
    if relock:
        noise = NoiseModel(noise.arw, noise.vrw, noise.plate_sigma, relock * np.pi / 648000.0)
    bias = {}
    for name, (key, unit) in BIAS_NOISE_KEYS.items():
        v = _optional_list(noise_d, key, nw, 3, nonnegative=True)
        if v is not None:
            bias[name] = tuple(x * unit for x in v)
    noise = replace(noise, **bias)
    if doc.get("noise_report") is not None:
        noise = parse_noise_report_field(doc["noise_report"], noise_d, f"{where}.noise_report",
                                         relock or 0.0)
    if "initial_calibration" not in doc:
        raise CampaignError(f"{where}.initial_calibration: missing (expected a CAL object)")
    initial = parse_calibration(doc["initial_calibration"], f"{where}.initial_calibration")
    entries = doc.get("datasets")
    if not isinstance(entries, list) or not entries:
        raise CampaignError(f"{where}.datasets: expected a non-empty list of "
                            '{"file": ..., "plate": ...}')
    seen: dict[str, int] = {}
    datasets = []
    for i, e in enumerate(entries):
        ew = f"{where}.datasets[{i}]"
        if not isinstance(e, Mapping):
            raise CampaignError(f"{ew}: expected an object with 'file' and 'plate'")
        file = safe_relative(_string(e, "file", ew), f"{ew}.file")
        if file == CAMPAIGN_FILE:
            raise CampaignError(f"{ew}.file: {file!r} is reserved")
        if file in seen:
            raise CampaignError(f"{ew}.file: {file!r} is already used by datasets[{seen[file]}]")
        seen[file] = i
        plate = _string(e, "plate", ew)
        if plate not in plates:
            raise CampaignError(f"{ew}.plate: unknown plate {plate!r}; plates are "
                                f"{sorted(plates)}")
        datasets.append((file, plate))
    header = dict(
        plan=parse_campaign_plan(doc["plan"], plates, f"{where}.plan") if "plan" in doc else None,
        thermal=parse_thermal(doc.get("thermal"), f"{where}.thermal"),
        noise_report=_compact(doc.get("noise_report")),
        imu_serial=_string(imu, "serial", f"{where}.imu"),
        imu_model=_string(imu, "model", f"{where}.imu"),
        site=site, sample_kind=kind, sample_rate_hz=rate, plates=plates, noise=noise,
        initial_calibration=initial,
    )
    return header, datasets


def parse_thermal(d: Any, where: str) -> Any:
    """The optional ``thermal`` object: ``{"order": 1 | 2, "reference_temp_c": number
    (optional), "min_span_c": number > 0 (optional)}``; None when absent."""
    from solver.thermal import ORDERS, ThermalOptions

    if d is None:
        return None
    if not isinstance(d, Mapping):
        raise CampaignError(f"{where}: expected an object {{\"order\": 1, "
                            '"reference_temp_c": 25}')
    extra = set(d) - {"order", "reference_temp_c", "min_span_c"}
    if extra:
        raise CampaignError(f"{where}: unknown field(s) {sorted(extra)}; allowed order, "
                            "reference_temp_c, min_span_c")
    order = d.get("order", 1)
    if isinstance(order, bool) or order not in ORDERS:
        raise CampaignError(f"{where}.order: expected one of {list(ORDERS)}, got {order!r}")
    t0 = _optional_number(d, "reference_temp_c", where)
    if t0 is not None and not -100.0 <= t0 <= 200.0:
        raise CampaignError(f"{where}.reference_temp_c: expected deg C within [-100, 200], "
                            f"got {t0}")
    span = _optional_number(d, "min_span_c", where, positive=True)
    return ThermalOptions(int(order), t0, *([] if span is None else [span]))


def _compact(rep: Any) -> dict[str, Any] | None:
    if not isinstance(rep, Mapping):
        return None
    # Imported only when a report is there: solver.noise brings scipy.stats (~50 MB resident),
    # which a solve's 300 MB budget cannot carry for nothing (issue 15).
    from solver.noise import compact_report

    return compact_report(dict(rep))


def parse_noise_report_field(rep: Any, noise_d: Mapping[str, Any], where: str,
                             relock_arcsec: float) -> NoiseModel:
    """The optional ``noise_report``: a ``benchd-noise/1`` document (inline; a file
    reference has been read by :func:`read_campaign`).  It gives ARW, VRW and the bias terms;
    the plate and re-lock repeatability stay those of ``noise``."""
    from solver.noise import noise_model_from_report

    if isinstance(rep, str):
        raise CampaignError(f"{where}: {rep!r} is a file reference, read only from a campaign "
                            "directory; give the benchd-noise/1 document itself here")
    try:
        return noise_model_from_report(rep, float(noise_d["plate_repeatability_arcsec"]),
                                       where, relock_arcsec)
    except ValueError as err:
        raise CampaignError(str(err)) from None


def resolve_noise_report(doc: Any, root: Path, jpath: Path) -> Any:
    """campaign.json with a ``noise_report`` file reference (relative to the campaign
    directory) replaced by the document it names."""
    if not isinstance(doc, Mapping) or not isinstance(doc.get("noise_report"), str):
        return doc
    name = safe_relative(doc["noise_report"], f"{jpath}.noise_report")
    path = root / name
    if root.resolve() not in path.resolve().parents:
        raise CampaignError(f"{jpath}.noise_report: {name!r} resolves outside the campaign "
                            "directory (symbolic link?)")
    return {**doc, "noise_report": load_json(path)}


def parse_campaign_plan(doc: Any, plates: Mapping[str, Plate], where: str):
    """The optional ``plan`` field: a ``benchd-plan/1`` document whose plates are campaign
    plates with the same poses."""
    from solver.io.plan import parse_plan

    try:
        plan = parse_plan(doc, where)
    except ValueError as err:
        raise CampaignError(str(err)) from None
    for name, p in plan.plates.items():
        c = plates.get(name)
        if c is None:
            raise CampaignError(f"{where}.plates.{name}: the plan's plate is not a campaign "
                                f"plate; campaign plates are {sorted(plates)}")
        if (c.roll_deg, c.pitch_deg, c.yaw_deg) != (p.roll_deg, p.pitch_deg, p.yaw_deg):
            raise CampaignError(f"{where}.plates.{name}: the plan's pose (roll {p.roll_deg:g}, "
                                f"pitch {p.pitch_deg:g}, yaw {p.yaw_deg:g} deg) differs from the "
                                f"campaign's (roll {c.roll_deg:g}, pitch {c.pitch_deg:g}, yaw "
                                f"{c.yaw_deg:g} deg)")
    return plan


# --- CSV datasets -------------------------------------------------------------------------
def _line_of_row(path: Path, row: int) -> int:
    """1-based file line of data row ``row`` (0-based, blank lines skipped as loadtxt does)."""
    with path.open(encoding="utf-8", errors="replace") as fh:
        next(fh, None)
        k = -1
        for lineno, line in enumerate(fh, start=2):
            if line.strip():
                k += 1
                if k == row:
                    return lineno
    return row + 2


def _diagnose_rows(path: Path, label: str, columns: tuple[str, ...] = COLUMNS
                   ) -> CampaignError:
    """Slow scan, used only after the fast parser failed, to name the first bad line."""
    header = ",".join(columns)
    with path.open(encoding="utf-8", errors="replace") as fh:
        next(fh, None)
        for lineno, line in enumerate(fh, start=2):
            if not line.strip():
                continue
            cells = line.rstrip("\r\n").split(",")
            if len(cells) != len(columns):
                what = "missing" if len(cells) < len(columns) else "extra"
                return CampaignError(f"{label} line {lineno}: {len(cells)} values, expected "
                                     f"{len(columns)} ({header}); {what} column(s)")
            for col, cell in zip(columns, cells, strict=True):
                try:
                    float(cell)
                except ValueError:
                    return CampaignError(f"{label} line {lineno} column {col}: {cell.strip()!r} "
                                         "is not a number")
    return CampaignError(f"{label}: cannot parse the samples")


def parse_csv_fast(path: Path, ncols: int) -> np.ndarray | None:
    """The data rows of a CSV file (header skipped) as an (N, ncols) float64 array, parsed by
    pyarrow's C++ reader: multithreaded, correctly rounded (so bit-exact with the writer's
    repr), ~4x numpy.loadtxt per core (bench/solver_bench.py prints both).

    Returns None, never raises, when the file is anything but plain good CSV (a wrong number
    of fields, a cell that is not a number, quotes, empty cells, no rows) or pyarrow is not
    installed: the caller then takes the slow path, whose errors name the line and column.
    Blank lines are skipped, as numpy.loadtxt does."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
    except ImportError:  # pragma: no cover - pyarrow is a dependency; stay correct without
        return None
    names = [f"c{i}" for i in range(ncols)]
    try:
        table = pacsv.read_csv(
            path,
            read_options=pacsv.ReadOptions(skip_rows=1, column_names=names,
                                           block_size=4 << 20),
            parse_options=pacsv.ParseOptions(delimiter=",", quote_char=False,
                                             escape_char=False, ignore_empty_lines=True),
            # No null spellings: an empty cell or "NA" is an error (the slow path names it),
            # never a silent NaN.
            convert_options=pacsv.ConvertOptions(
                column_types={n: pa.float64() for n in names}, null_values=[],
                strings_can_be_null=False, quoted_strings_can_be_null=False),
        )
    except (pa.ArrowException, OSError):
        return None
    if table.num_rows == 0 or table.num_columns != ncols:
        return None
    out = np.empty((table.num_rows, ncols), np.float64)
    for i in range(ncols):
        out[:, i] = table.column(i).to_numpy()
    return out


def read_dataset_csv(path: Path, label: str, kind: str, rate_hz: float) -> np.ndarray:
    """Parse and check one dataset file; returns the (N, 7) array including t, or (N, 8)
    when the file has the optional ``temp_c`` column."""
    try:
        with path.open(encoding="utf-8") as fh:
            first = fh.readline()
    except FileNotFoundError:
        raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise CampaignError(f"{label}: cannot read: {err}") from None
    names = [c.strip() for c in first.strip().lstrip("\ufeff").split(",")]
    columns = COLUMNS + (TEMP_COLUMN,) if names == [*COLUMNS, TEMP_COLUMN] else COLUMNS
    if names != list(columns):
        missing = [c for c in COLUMNS if c not in names]
        extra = [c for c in names if c not in (*COLUMNS, TEMP_COLUMN)]
        detail = "; ".join(
            s for s in (f"missing {missing}" if missing else "",
                        f"extra {extra}" if extra else "") if s
        ) or "wrong order"
        raise CampaignError(f"{label} line 1: header must be {HEADER!r} (optionally "
                            f"',{TEMP_COLUMN}'), got {first.strip()!r} ({detail})")
    data = parse_csv_fast(path, len(columns))
    if data is None:  # not plain good CSV (or no pyarrow): numpy's parser, then the diagnosis
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": below
                data = np.loadtxt(path, delimiter=",", skiprows=1, comments=None, ndmin=2,
                                  dtype=np.float64, encoding="utf-8")
        except ValueError:
            raise _diagnose_rows(path, label, columns) from None
    if data.shape[0] == 0:
        raise CampaignError(f"{label}: no samples after the header")
    if data.shape[1] != len(columns):
        raise _diagnose_rows(path, label, columns)
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise CampaignError(f"{label} line {_line_of_row(path, int(r))} column {columns[c]}: "
                            f"{float(data[r, c])!r} is not finite (NaN and inf are not allowed)")
    _check_time(data[:, 0], path, label, kind, rate_hz)
    return data


def _check_time(t: np.ndarray, path: Path, label: str, kind: str, rate_hz: float) -> None:
    h = 1.0 / rate_hz
    tol = TIME_TOLERANCE * h
    n = t.shape[0]
    if n > 1:
        d = np.diff(t)
        if np.any(d <= 0.0):
            r = int(np.argmax(d <= 0.0)) + 1
            raise CampaignError(f"{label} line {_line_of_row(path, r)} column t: t = {t[r]!r} "
                                f"does not increase (previous t = {t[r - 1]!r}); time must be "
                                "strictly increasing")
    t0 = h if kind == "increment" else 0.0
    if abs(t[0] - t0) > tol:
        why = ("increment kind: row j integrates over (j h, (j+1) h] and carries t = (j+1) h"
               if kind == "increment" else "rate kind: the first sample is at t = 0")
        raise CampaignError(f"{label} line 2 column t: first t must be {t0!r} ({why}), "
                            f"got {t[0]!r}")
    j = np.arange(n, dtype=float)
    if n > 1:
        # Rate from the least-squares slope of t over the row index: a wrong rate shows up
        # as a steady drift, uneven time as scattered deviations.
        jc = j - j.mean()
        slope = float(jc @ (t - t.mean()) / (jc @ jc))
        if abs(slope - h) * (n - 1) > 0.5 * tol:
            raise CampaignError(
                f"{label} column t: samples are {1.0 / slope:.9g} Hz apart, but "
                f"{CAMPAIGN_FILE} sample_rate_hz is {rate_hz!r}"
            )
    dev = np.abs(t - (t0 + j * h))
    if np.any(dev > tol):
        r = int(np.argmax(dev > tol))
        raise CampaignError(
            f"{label} line {_line_of_row(path, r)} column t: t = {t[r]!r} is off the uniform "
            f"grid t = {t0 + r * h!r} by {dev[r]:.3g} s (allowed {tol:.3g} s = "
            f"{TIME_TOLERANCE} h); time must be uniform"
        )
    duration = (n if kind == "increment" else n - 1) * h
    if duration < MIN_DURATION_S:
        raise CampaignError(f"{label}: dataset lasts {duration:.6g} s, at least "
                            f"{MIN_DURATION_S:g} s is required")


# --- binary datasets (.npy) ------------------------------------------------------------------
def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _is_hex64(v: Any) -> bool:
    return isinstance(v, str) and len(v) == 64 and all(c in "0123456789abcdef" for c in v)


def binary_entries(doc: Any, where: str, files: list[str]) -> list[dict[str, str] | None]:
    """The validated ``binary`` object of each dataset entry (None where there is none).
    Call after :func:`parse_campaign_json` accepted ``doc``."""
    out: list[dict[str, str] | None] = []
    used = {CAMPAIGN_FILE, *files}
    for i, e in enumerate(doc["datasets"]):
        b = e.get("binary")
        if b is None:
            out.append(None)
            continue
        bw = f"{where}.datasets[{i}].binary"
        if not isinstance(b, Mapping):
            raise CampaignError(f"{bw}: expected an object {{\"file\": \"dsNN{BINARY_SUFFIX}\", "
                                '"sha256": ..., "csv_sha256": ...}')
        name = safe_relative(_string(b, "file", bw), f"{bw}.file")
        if not name.endswith(BINARY_SUFFIX):
            raise CampaignError(f"{bw}.file: {name!r} must end with {BINARY_SUFFIX!r}")
        if name in used:
            raise CampaignError(f"{bw}.file: {name!r} is already used by another file")
        used.add(name)
        for key in ("sha256", "csv_sha256"):
            if not _is_hex64(b.get(key)):
                raise CampaignError(f"{bw}.{key}: expected 64 lowercase hex digits, got "
                                    f"{b.get(key)!r}")
        out.append({"file": name, "sha256": b["sha256"], "csv_sha256": b["csv_sha256"]})
    return out


def dataset_npy_bytes(ds: Dataset) -> bytes:
    """The ``.npy`` of a dataset: a 1-D structured array, one float64 field per CSV column
    (little-endian, C order), values bit-identical to the CSV's."""
    columns = COLUMNS if ds.temperature is None else (*COLUMNS, TEMP_COLUMN)
    arr = np.empty(ds.n, dtype=[(c, "<f8") for c in columns])
    arr["t"] = ds.times()
    for k, c in enumerate(COLUMNS[1:4]):
        arr[c] = ds.gyro[:, k]
    for k, c in enumerate(COLUMNS[4:7]):
        arr[c] = ds.accel[:, k]
    if ds.temperature is not None:
        arr[TEMP_COLUMN] = ds.temperature
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=False)
    return buf.getvalue()


def read_dataset_npy(path: Path, label: str, columns: tuple[str, ...] | None = None
                     ) -> np.ndarray:
    """The (N, len(columns)) float64 array of a dataset's ``.npy`` (no checks of the values:
    the caller runs the same checks as for the CSV).  ``columns`` None: the CSV's columns,
    with or without ``temp_c``."""
    try:
        with path.open("rb") as fh:
            arr = np.lib.format.read_array(fh, allow_pickle=False)
    except FileNotFoundError:
        raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
    except (OSError, ValueError) as err:
        raise CampaignError(f"{label}: not a readable .npy file: {err}") from None
    names = arr.dtype.names
    if columns is None:
        columns = (*COLUMNS, TEMP_COLUMN) if names and TEMP_COLUMN in names else COLUMNS
    if arr.ndim != 1 or names is None or list(names) != list(columns):
        raise CampaignError(f"{label}: expected a 1-D structured array with fields "
                            f"{list(columns)}, got shape {arr.shape} fields {names}")
    bad = [n for n in names if arr.dtype[n] != np.dtype("<f8")]
    if bad:
        raise CampaignError(f"{label}: fields {bad} must be little-endian float64 ('<f8')")
    out = np.empty((arr.shape[0], len(columns)), np.float64)
    for k, n in enumerate(names):
        out[:, k] = arr[n]
    return out


def read_dataset(path: Path, label: str, kind: str, rate_hz: float,
                 binary: tuple[Path, str, str] | None = None) -> np.ndarray:
    """One dataset's (N, 7) array, from its binary copy ``(npy path, its sha256, the CSV's
    sha256)`` when the CSV still has that sha256, else from the CSV: the CSV stays the
    authority, so a CSV edited by a tool that knows nothing of binaries is read as edited.
    Bad values in a binary copy are reported with the CSV's line and column."""
    if binary is not None:
        bpath, b_sha, csv_sha = binary
        try:
            csv_now = _sha256(path)
        except FileNotFoundError:
            raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
        except OSError as err:
            raise CampaignError(f"{label}: cannot read: {err}") from None
        if csv_now == csv_sha:
            try:
                b_now = _sha256(bpath)
            except FileNotFoundError:
                raise CampaignError(f"{bpath}: file not found (the binary copy of {label} "
                                    f"listed in {CAMPAIGN_FILE})") from None
            except OSError as err:
                raise CampaignError(f"{bpath}: cannot read: {err}") from None
            if b_now != b_sha:
                raise CampaignError(f"{bpath}: sha256 {b_now} does not match {CAMPAIGN_FILE} "
                                    f"({b_sha}): the binary copy was changed or damaged; "
                                    "remove its 'binary' entry to read the CSV")
            data = read_dataset_npy(bpath, str(bpath))
            if data.shape[0] and np.all(np.isfinite(data)):
                try:
                    _check_time(data[:, 0], path, label, kind, rate_hz)
                    return data
                except CampaignError:
                    pass  # the CSV holds the same values: reading it names the bad line
    return read_dataset_csv(path, label, kind, rate_hz)


Binary = tuple[Path, str, str]  # a dataset's .npy copy: (path, its sha256, the CSV's sha256)


def campaign_entries(directory: str | os.PathLike[str]
                     ) -> tuple[dict[str, Any], list[tuple[str, str, Binary | None]]]:
    """campaign.json read and validated: the Campaign fields but the datasets, and per
    dataset (file, plate, binary copy (npy path, its sha256, the CSV's sha256) or None);
    the files are checked to stay inside the directory, not read."""
    root = Path(directory)
    if not root.is_dir():
        raise CampaignError(f"{root}: not a campaign directory (no such directory)")
    jpath = root / CAMPAIGN_FILE
    doc = resolve_noise_report(load_json(jpath), root, jpath)
    header, entries = parse_campaign_json(doc, where=str(jpath))
    binaries = binary_entries(doc, str(jpath), [f for f, _ in entries])
    real_root = root.resolve()
    out = []
    for (file, plate), binary in zip(entries, binaries, strict=True):
        for name in [file] + ([binary["file"]] if binary else []):
            if real_root not in (root / name).resolve().parents:
                raise CampaignError(f"{jpath}: dataset file {name!r} resolves outside the "
                                    "campaign directory (symbolic link?)")
        out.append((file, plate, None if binary is None else
                    (root / binary["file"], binary["sha256"], binary["csv_sha256"])))
    return header, out


def load_dataset(root: Path, file: str, plate: str, kind: str, rate_hz: float,
                 binary: Binary | None) -> Dataset:
    """One dataset of a campaign directory, read and checked (:func:`read_dataset`)."""
    data = read_dataset(root / file, str(root / file), kind, rate_hz, binary)
    return Dataset(file, plate, kind, rate_hz, data[:, 1:4], data[:, 4:7],
                   data[:, 7] if data.shape[1] > 7 else None)


def read_campaign(directory: str | os.PathLike[str]) -> Campaign:
    """Read and validate a campaign directory.  Dataset names are the file names of
    campaign.json (e.g. ``"ds01.csv"``).  :func:`solver.io.stream.open_campaign` reads the
    datasets only when a solve visits them."""
    header, entries = campaign_entries(directory)
    root = Path(directory)
    datasets = tuple(load_dataset(root, file, plate, header["sample_kind"],
                                  header["sample_rate_hz"], binary)
                     for file, plate, binary in entries)
    return Campaign(datasets=datasets, **header)


def campaign_digests(directory: str | os.PathLike[str]) -> list[dict[str, str]]:
    """sha256 of campaign.json and of every dataset file it lists, in that order."""
    root = Path(directory)
    raw = load_json(root / CAMPAIGN_FILE)
    doc = resolve_noise_report(raw, root, root / CAMPAIGN_FILE)
    _, entries = parse_campaign_json(doc, str(root / CAMPAIGN_FILE))
    report = [raw["noise_report"]] if isinstance(raw.get("noise_report"), str) else []
    out = []
    for name in [CAMPAIGN_FILE] + [f for f, _ in entries] + report:
        h = hashlib.sha256()
        with (root / name).open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        out.append({"file": name, "sha256": h.hexdigest()})
    return out


# --- writing --------------------------------------------------------------------------------
def campaign_to_dict(campaign: Campaign, files: list[str],
                     binaries: list[dict[str, str]] | None = None) -> dict[str, Any]:
    s = campaign.site
    return {
        "format": FORMAT,
        "imu": {"serial": campaign.imu_serial, "model": campaign.imu_model},
        "site": site_to_dict(s),
        "sample_kind": campaign.sample_kind,
        "sample_rate_hz": float(campaign.sample_rate_hz),
        "plates": {name: _plate_dict(p) for name, p in campaign.plates.items()},
        "noise": campaign.noise.to_human(),
        "initial_calibration": campaign.initial_calibration.to_dict(),
        "datasets": [
            {"file": f, "plate": ds.plate, **({"binary": binaries[i]} if binaries else {})}
            for i, (f, ds) in enumerate(zip(files, campaign.datasets, strict=True))
        ],
        **_plan_field(campaign),
        **({} if campaign.thermal is None else {"thermal": campaign.thermal.to_dict()}),
        **({} if campaign.noise_report is None else
           {"noise_report": dict(campaign.noise_report)}),
    }


def _plan_field(campaign: Campaign) -> dict[str, Any]:
    if campaign.plan is None:
        return {}
    from solver.io.plan import plan_to_dict

    return {"plan": plan_to_dict(campaign.plan)}


def _plate_dict(p: Plate) -> dict[str, Any]:
    out: dict[str, Any] = {"roll_deg": float(p.roll_deg), "pitch_deg": float(p.pitch_deg),
                           "yaw_deg": float(p.yaw_deg)}
    if p.sigma_arcsec is not None:
        out["sigma_arcsec"] = [float(x) for x in p.sigma_arcsec]
    return out


def binary_file_name(csv_name: str) -> str:
    """``ds01.csv`` -> ``ds01.npy`` (dataset file names always end with ``.csv``)."""
    return csv_name[: -len(".csv")] + BINARY_SUFFIX


def dataset_file_names(campaign: Campaign) -> list[str]:
    """File name of each dataset: its name if that is a safe relative ``.csv`` path, its name
    plus ``.csv`` if that is safe, else ``dsNN.csv``; unique and never campaign.json."""
    out: list[str] = []
    for i, ds in enumerate(campaign.datasets):
        cand = ds.name if str(ds.name).endswith(".csv") else f"{ds.name}.csv"
        try:
            cand = safe_relative(cand, "name")
        except CampaignError:
            cand = f"ds{i + 1:02d}.csv"
        if cand in out or cand == CAMPAIGN_FILE:
            cand = f"ds{i + 1:02d}.csv"
        if cand in out:
            raise CampaignError(f"datasets[{i}]: cannot find a unique file name for {ds.name!r}")
        out.append(cand)
    return out


def _validate_for_writing(campaign: Campaign, files: list[str]) -> None:
    """Refuse to write what :func:`read_campaign` would reject."""
    if campaign.sample_kind not in SAMPLE_KINDS:
        raise CampaignError(f"campaign.sample_kind must be one of {SAMPLE_KINDS}")
    if not campaign.datasets:
        raise CampaignError("campaign has no datasets")
    nz = campaign.noise
    if not (nz.arw > 0.0 and nz.vrw > 0.0 and nz.plate_sigma >= 0.0):
        raise CampaignError(f"campaign.noise: ARW and VRW must be > 0 and the plate "
                            f"repeatability >= 0, got {nz.to_human()}")
    rate = float(campaign.sample_rate_hz)
    for f, ds in zip(files, campaign.datasets, strict=True):
        if ds.plate not in campaign.plates:
            raise CampaignError(f"{f}: unknown plate {ds.plate!r}; plates are "
                                f"{sorted(campaign.plates)}")
        if ds.kind != campaign.sample_kind or float(ds.rate_hz) != rate:
            raise CampaignError(f"{f}: dataset is {ds.kind} at {ds.rate_hz} Hz but the "
                                f"campaign is {campaign.sample_kind} at {rate} Hz")
        if not (np.all(np.isfinite(ds.gyro)) and np.all(np.isfinite(ds.accel))):
            raise CampaignError(f"{f}: samples must be finite")
        if ds.temperature is not None and not np.all(np.isfinite(ds.temperature)):
            raise CampaignError(f"{f}: temperatures must be finite")
        if ds.duration < MIN_DURATION_S:
            raise CampaignError(f"{f}: dataset lasts {ds.duration:.6g} s, at least "
                                f"{MIN_DURATION_S:g} s is required")


def dataset_csv_bytes(ds: Dataset) -> bytes:
    """CSV text of a dataset; repr() is the shortest string that round-trips a float64.
    A dataset with temperatures gets the ``temp_c`` column."""
    cols = [ds.times(), ds.gyro, ds.accel]
    header = HEADER
    if ds.temperature is not None:
        cols.append(ds.temperature)
        header = f"{HEADER},{TEMP_COLUMN}"
    rows = np.column_stack(cols).tolist()
    body = "\n".join(",".join(map(repr, r)) for r in rows)
    return (header + "\n" + body + "\n").encode("ascii")


def _extra_bytes(content: Any) -> bytes:
    if isinstance(content, bytes):
        return content
    if isinstance(content, str):
        return content.encode("utf-8")
    return json_bytes(content)


def write_campaign(
    directory: str | os.PathLike[str],
    campaign: Campaign,
    extra_files: Mapping[str, Any] | None = None,
    overwrite: bool = False,
    binary: bool = False,
) -> Path:
    """Write ``campaign`` as a campaign directory, atomically.

    ``extra_files`` maps relative file names to bytes, text, or a JSON-serializable object
    (e.g. ``{"truth.json": truth.to_dict()}``).  ``binary`` also writes each dataset's
    ``.npy`` copy beside its CSV (listed as its ``binary`` entry).  A non-empty target
    directory is refused unless ``overwrite``; on any error nothing is left behind.
    """
    target = Path(directory)
    files = dataset_file_names(campaign)
    _validate_for_writing(campaign, files)
    npys = [binary_file_name(f) for f in files] if binary else []
    extras: dict[str, bytes] = {}
    for name, content in (extra_files or {}).items():
        safe = safe_relative(name, f"extra_files[{name!r}]")
        if safe == CAMPAIGN_FILE or safe in files or safe in npys:
            raise CampaignError(f"extra_files[{name!r}]: clashes with a campaign file")
        try:
            extras[safe] = _extra_bytes(content)
        except (TypeError, ValueError) as err:
            raise CampaignError(f"extra_files[{name!r}]: cannot serialize: {err}") from None
    if target.exists():
        if not target.is_dir():
            raise CampaignError(f"{target}: exists and is not a directory")
        if any(target.iterdir()) and not overwrite:
            raise CampaignError(f"{target}: directory is not empty (use overwrite to replace it)")
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=parent))
    trash: Path | None = None
    try:
        binaries: list[dict[str, str]] = []
        for i, (f, ds) in enumerate(zip(files, campaign.datasets, strict=True)):
            text = dataset_csv_bytes(ds)
            fsync_write(tmp / f, text)
            if binary:
                blob = dataset_npy_bytes(ds)
                fsync_write(tmp / npys[i], blob)
                binaries.append({"file": npys[i], "sha256": hashlib.sha256(blob).hexdigest(),
                                 "csv_sha256": hashlib.sha256(text).hexdigest()})
            del text
        for name, data in extras.items():
            fsync_write(tmp / name, data)
        fsync_write(tmp / CAMPAIGN_FILE,
                    json_bytes(campaign_to_dict(campaign, files, binaries or None)))
        for d in {(tmp / f).parent for f in [*files, *npys, *extras]} | {tmp}:
            fsync_dir(d)
        os.chmod(tmp, 0o755)  # mkdtemp makes it 0700; a campaign is an ordinary directory
        if target.exists():
            if any(target.iterdir()):
                trash = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=parent))
                os.rename(target, trash / "old")
            else:
                target.rmdir()
        os.rename(tmp, target)
        fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if trash is not None and not target.exists() and (trash / "old").exists():
            os.rename(trash / "old", target)  # put the old campaign back
        raise
    finally:
        if trash is not None:
            shutil.rmtree(trash, ignore_errors=True)
    return target
