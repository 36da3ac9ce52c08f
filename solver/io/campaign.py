"""Campaign directories (the ``benchd-campaign/1`` contract): strict reading, atomic writing.

Layout of a campaign directory::

    campaign.json      format tag, IMU, site, sample kind and rate, plates, noise model,
                       initial calibration, datasets [{"file": "ds01.csv", "plate": "<name>"}]
    ds01.csv ...       header ``t,gx,gy,gz,ax,ay,az``; t in s from the dataset start

Extension files (e.g. the simulator's ``truth.json``) may sit beside campaign.json; unknown
JSON keys are accepted so that the contract can be extended without breaking readers.

Every problem with the input raises :class:`CampaignError` naming the file and the line or
field and what is allowed.  Writing goes to a temporary directory beside the target which is
fsynced and renamed into place, so a failed write leaves nothing behind.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import tempfile
import warnings
from collections.abc import Mapping
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from solver.campaign import SAMPLE_KINDS, Campaign, Dataset, NoiseModel, Plate
from solver.earth import Site
from solver.io.files import fsync_dir, fsync_write, json_bytes
from solver.model import Calibration

FORMAT = "benchd-campaign/1"
CAMPAIGN_FILE = "campaign.json"
COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
HEADER = ",".join(COLUMNS)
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
        imu_serial=_string(imu, "serial", f"{where}.imu"),
        imu_model=_string(imu, "model", f"{where}.imu"),
        site=site, sample_kind=kind, sample_rate_hz=rate, plates=plates, noise=noise,
        initial_calibration=initial,
    )
    return header, datasets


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


def _diagnose_rows(path: Path, label: str) -> CampaignError:
    """Slow scan, used only after the fast parser failed, to name the first bad line."""
    with path.open(encoding="utf-8", errors="replace") as fh:
        next(fh, None)
        for lineno, line in enumerate(fh, start=2):
            if not line.strip():
                continue
            cells = line.rstrip("\r\n").split(",")
            if len(cells) != len(COLUMNS):
                what = "missing" if len(cells) < len(COLUMNS) else "extra"
                return CampaignError(f"{label} line {lineno}: {len(cells)} values, expected "
                                     f"{len(COLUMNS)} ({HEADER}); {what} column(s)")
            for col, cell in zip(COLUMNS, cells, strict=True):
                try:
                    float(cell)
                except ValueError:
                    return CampaignError(f"{label} line {lineno} column {col}: {cell.strip()!r} "
                                         "is not a number")
    return CampaignError(f"{label}: cannot parse the samples")


def read_dataset_csv(path: Path, label: str, kind: str, rate_hz: float) -> np.ndarray:
    """Parse and check one dataset file; returns the (N, 7) array including t."""
    try:
        with path.open(encoding="utf-8") as fh:
            first = fh.readline()
    except FileNotFoundError:
        raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise CampaignError(f"{label}: cannot read: {err}") from None
    names = [c.strip() for c in first.strip().lstrip("\ufeff").split(",")]
    if names != list(COLUMNS):
        missing = [c for c in COLUMNS if c not in names]
        extra = [c for c in names if c not in COLUMNS]
        detail = "; ".join(
            s for s in (f"missing {missing}" if missing else "",
                        f"extra {extra}" if extra else "") if s
        ) or "wrong order"
        raise CampaignError(f"{label} line 1: header must be {HEADER!r}, got "
                            f"{first.strip()!r} ({detail})")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "input contained no data": below
            data = np.loadtxt(path, delimiter=",", skiprows=1, comments=None, ndmin=2,
                              dtype=np.float64, encoding="utf-8")
    except ValueError:
        raise _diagnose_rows(path, label) from None
    if data.shape[0] == 0:
        raise CampaignError(f"{label}: no samples after the header")
    if data.shape[1] != len(COLUMNS):
        raise _diagnose_rows(path, label)
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise CampaignError(f"{label} line {_line_of_row(path, int(r))} column {COLUMNS[c]}: "
                            f"{data[r, c]!r} is not finite (NaN and inf are not allowed)")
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


def read_campaign(directory: str | os.PathLike[str]) -> Campaign:
    """Read and validate a campaign directory.  Dataset names are the file names of
    campaign.json (e.g. ``"ds01.csv"``)."""
    root = Path(directory)
    if not root.is_dir():
        raise CampaignError(f"{root}: not a campaign directory (no such directory)")
    jpath = root / CAMPAIGN_FILE
    header, entries = parse_campaign_json(load_json(jpath), where=str(jpath))
    real_root = root.resolve()
    datasets = []
    for file, plate in entries:
        path = root / file
        if real_root not in path.resolve().parents:
            raise CampaignError(f"{jpath}: dataset file {file!r} resolves outside the campaign "
                                "directory (symbolic link?)")
        label = str(path)
        data = read_dataset_csv(path, label, header["sample_kind"], header["sample_rate_hz"])
        datasets.append(Dataset(file, plate, header["sample_kind"], header["sample_rate_hz"],
                                data[:, 1:4], data[:, 4:7]))
    return Campaign(datasets=tuple(datasets), **header)


def campaign_digests(directory: str | os.PathLike[str]) -> list[dict[str, str]]:
    """sha256 of campaign.json and of every dataset file it lists, in that order."""
    root = Path(directory)
    _, entries = parse_campaign_json(load_json(root / CAMPAIGN_FILE), str(root / CAMPAIGN_FILE))
    out = []
    for name in [CAMPAIGN_FILE] + [f for f, _ in entries]:
        h = hashlib.sha256()
        with (root / name).open("rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        out.append({"file": name, "sha256": h.hexdigest()})
    return out


# --- writing --------------------------------------------------------------------------------
def campaign_to_dict(campaign: Campaign, files: list[str]) -> dict[str, Any]:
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
        "datasets": [{"file": f, "plate": ds.plate}
                     for f, ds in zip(files, campaign.datasets, strict=True)],
    }


def _plate_dict(p: Plate) -> dict[str, Any]:
    out: dict[str, Any] = {"roll_deg": float(p.roll_deg), "pitch_deg": float(p.pitch_deg),
                           "yaw_deg": float(p.yaw_deg)}
    if p.sigma_arcsec is not None:
        out["sigma_arcsec"] = [float(x) for x in p.sigma_arcsec]
    return out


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
        if ds.duration < MIN_DURATION_S:
            raise CampaignError(f"{f}: dataset lasts {ds.duration:.6g} s, at least "
                                f"{MIN_DURATION_S:g} s is required")


def dataset_csv_bytes(ds: Dataset) -> bytes:
    """CSV text of a dataset; repr() is the shortest string that round-trips a float64."""
    rows = np.column_stack([ds.times(), ds.gyro, ds.accel]).tolist()
    body = "\n".join(",".join(map(repr, r)) for r in rows)
    return (HEADER + "\n" + body + "\n").encode("ascii")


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
) -> Path:
    """Write ``campaign`` as a campaign directory, atomically.

    ``extra_files`` maps relative file names to bytes, text, or a JSON-serializable object
    (e.g. ``{"truth.json": truth.to_dict()}``).  A non-empty target directory is refused
    unless ``overwrite``; on any error nothing is left behind.
    """
    target = Path(directory)
    files = dataset_file_names(campaign)
    _validate_for_writing(campaign, files)
    extras: dict[str, bytes] = {}
    for name, content in (extra_files or {}).items():
        safe = safe_relative(name, f"extra_files[{name!r}]")
        if safe == CAMPAIGN_FILE or safe in files:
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
        for f, ds in zip(files, campaign.datasets, strict=True):
            fsync_write(tmp / f, dataset_csv_bytes(ds))
        for name, data in extras.items():
            fsync_write(tmp / name, data)
        fsync_write(tmp / CAMPAIGN_FILE, json_bytes(campaign_to_dict(campaign, files)))
        for d in {(tmp / f).parent for f in [*files, *extras]} | {tmp}:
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
