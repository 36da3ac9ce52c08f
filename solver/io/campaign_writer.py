"""Writing a campaign directory: canonical campaign.json, dataset CSVs (and ``.npy``
copies), extension files, atomically.

Writing goes to a temporary directory beside the target which is fsynced and renamed into
place, so a failed write leaves nothing behind; what :func:`solver.io.campaign.read_campaign`
would reject is refused before anything is written.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from solver.campaign import SAMPLE_KINDS, Campaign
from solver.io.campaign_header import CAMPAIGN_FILE, FORMAT, site_to_dict
from solver.io.dataset_csv import MIN_DURATION_S, dataset_csv_bytes
from solver.io.dataset_npy import binary_file_name, dataset_npy_bytes
from solver.io.fields import CampaignError, relative_file_name
from solver.io.files import fsync_dir, fsync_write, json_bytes
from solver.plates import Plate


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


def dataset_file_names(campaign: Campaign) -> list[str]:
    """File name of each dataset: its name if that is a safe relative ``.csv`` path, its name
    plus ``.csv`` if that is safe, else ``dsNN.csv``; unique and never campaign.json."""
    out: list[str] = []
    for i, ds in enumerate(campaign.datasets):
        cand = ds.name if str(ds.name).endswith(".csv") else f"{ds.name}.csv"
        try:
            cand = relative_file_name(cand, "name")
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
        if ds.sample_kind != campaign.sample_kind or float(ds.rate_hz) != rate:
            raise CampaignError(f"{f}: dataset is {ds.sample_kind} at {ds.rate_hz} Hz but the "
                                f"campaign is {campaign.sample_kind} at {rate} Hz")
        if not (np.all(np.isfinite(ds.gyro)) and np.all(np.isfinite(ds.accel))):
            raise CampaignError(f"{f}: samples must be finite")
        if ds.temperature is not None and not np.all(np.isfinite(ds.temperature)):
            raise CampaignError(f"{f}: temperatures must be finite")
        if ds.duration < MIN_DURATION_S:
            raise CampaignError(f"{f}: dataset lasts {ds.duration:.6g} s, at least "
                                f"{MIN_DURATION_S:g} s is required")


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
        safe = relative_file_name(name, f"extra_files[{name!r}]")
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
