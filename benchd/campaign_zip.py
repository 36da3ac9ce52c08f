"""Campaign zips: import a zip of a campaign directory, export a stored campaign as one.

The zip holds a campaign directory of the ``benchd-campaign/1`` contract
(:mod:`solver.io.campaign`): ``campaign.json`` and the dataset CSVs, either at the top level
or inside one top-level folder.  Import extracts into a private temporary directory with
strict checks, validates with :func:`solver.io.campaign.read_campaign`, writes one sample
file per dataset and stores campaign and datasets in one transaction; on any error nothing
is left behind (temporary directory and sample files removed, no rows).

Rejected entries (each with a clear :class:`CampaignZipError`): ``..`` components, absolute
or drive paths, backslashes, duplicates, symbolic links and other special files, encrypted
entries, more than ``max_entries`` entries, an entry above ``max_entry_bytes`` or a total
above ``max_total_bytes`` (declared *and* actually inflated sizes are checked), and a
compression ratio above ``max_ratio`` for entries over 1 MiB (zip bombs).

Export writes the campaign's ``complete`` datasets (checksums verified first) with
:func:`solver.io.campaign.write_campaign`, the same writer the offline tools use (each CSV
with its ``.npy`` binary copy, docs/formats.md), and zips
the directory with fixed timestamps, so the same data always give the same bytes.
:func:`campaign_from_storage` returns the very :class:`solver.campaign.Campaign` the zip
holds: a solve of it in the daemon and ``benchd solve`` of the unzipped directory see
bit-identical samples.

Entry points: :func:`import_campaign_zip` / :func:`import_zip` (returns the id),
:func:`export_campaign_zip` (= :func:`export_zip`), :func:`campaign_from_storage`,
:func:`read_campaign_zip`, :func:`extract_campaign_zip`.
"""

from __future__ import annotations

import io
import os
import shutil
import stat
import tempfile
import uuid
import zipfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import IO, Any

import numpy as np

from benchd.guards import crashpoint
from benchd.noise_run import is_static
from benchd.samplefile import (
    SampleFileError,
    SampleWriter,
    file_sha256,
    read_samples,
    records_from_dataset,
    to_dataset,
)
from benchd.storage import Storage
from solver.campaign import Campaign, Dataset
from solver.io.campaign import (
    CAMPAIGN_FILE,
    CampaignError,
    CampaignHeader,
    campaign_to_dict,
    dataset_file_names,
    load_json,
    read_campaign,
    resolve_noise_report,
)
from solver.io.files import json_bytes

MiB = 1 << 20
ZIP_DATE = (1980, 1, 1, 0, 0, 0)
PROVENANCE_FILE = "benchd-datasets.json"


class CampaignZipError(ValueError):
    """A zip that cannot be imported or a campaign that cannot be exported (message says why)."""


@dataclass(frozen=True)
class ZipLimits:
    max_entries: int = 1000
    max_entry_bytes: int = 512 * MiB
    max_total_bytes: int = 2048 * MiB
    max_ratio: float = 100.0


def _entry_name(info: zipfile.ZipInfo) -> str:
    name = info.filename
    if "\\" in name:
        raise CampaignZipError(f"zip entry {name!r}: backslashes are not allowed in paths")
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        raise CampaignZipError(f"zip entry {name!r}: absolute paths are not allowed")
    parts = PurePosixPath(name).parts
    if any(p == ".." for p in parts):
        raise CampaignZipError(f"zip entry {name!r}: '..' is not allowed (entries stay inside "
                               "the campaign directory)")
    if "\x00" in name or not parts:
        raise CampaignZipError(f"zip entry {name!r}: not a valid file name")
    return "/".join(p for p in parts if p != ".")


def _check_entries(zf: zipfile.ZipFile, limits: ZipLimits) -> list[tuple[zipfile.ZipInfo, str]]:
    infos = zf.infolist()
    if len(infos) > limits.max_entries:
        raise CampaignZipError(f"zip has {len(infos)} entries; at most {limits.max_entries} "
                               "are allowed")
    seen: set[str] = set()
    files: list[tuple[zipfile.ZipInfo, str]] = []
    total = 0
    for info in infos:
        name = _entry_name(info)
        mode = info.external_attr >> 16
        if stat.S_ISLNK(mode):
            raise CampaignZipError(f"zip entry {info.filename!r}: symbolic links are not allowed")
        if mode and not (stat.S_ISREG(mode) or stat.S_ISDIR(mode)) and stat.S_IFMT(mode):
            raise CampaignZipError(f"zip entry {info.filename!r}: only regular files and "
                                   "directories are allowed")
        if info.flag_bits & 0x1:
            raise CampaignZipError(f"zip entry {info.filename!r}: encrypted entries are not "
                                   "supported")
        key = name.rstrip("/")
        if key in seen:
            raise CampaignZipError(f"zip entry {info.filename!r}: duplicate entry")
        seen.add(key)
        if info.is_dir():
            continue
        if info.file_size > limits.max_entry_bytes:
            raise CampaignZipError(f"zip entry {info.filename!r}: {info.file_size} bytes "
                                   f"exceeds the limit of {limits.max_entry_bytes} bytes")
        total += info.file_size
        if total > limits.max_total_bytes:
            raise CampaignZipError(f"zip contents exceed the limit of {limits.max_total_bytes} "
                                   "bytes uncompressed")
        if info.file_size > MiB and info.file_size > limits.max_ratio * max(1, info.compress_size):
            raise CampaignZipError(
                f"zip entry {info.filename!r}: compression ratio "
                f"{info.file_size / max(1, info.compress_size):.0f}:1 exceeds "
                f"{limits.max_ratio:.0f}:1 (zip bomb?)"
            )
        files.append((info, name))
    # A file may not also be a directory prefix of another entry.
    for _, name in files:
        if any(other.startswith(name + "/") for other in seen):
            raise CampaignZipError(f"zip entry {name!r} is both a file and a directory")
    return files


def _find_root(dest: Path, names: Iterable[str]) -> Path:
    names = list(names)
    if CAMPAIGN_FILE in names:
        return dest
    tops = {n.split("/", 1)[0] for n in names}
    if len(tops) == 1:
        top = tops.pop()
        if f"{top}/{CAMPAIGN_FILE}" in names:
            return dest / top
    raise CampaignZipError(f"zip has no {CAMPAIGN_FILE} at the top level or in a single "
                           "top-level folder")


Progress = Callable[[str, int, int], None]  # (stage, done, total)


def _no_progress(stage: str, done: int, total: int) -> None:
    pass


# The largest magnitudes a navigation-grade IMU can deliver (KVH 1750: 490 deg/s, 10 g;
# Q-Flex: 30 g), with a wide margin: beyond them a sample is not a measurement.
MAX_RATE_RAD_S = float(np.deg2rad(2000.0))
MAX_ACCEL_M_S2 = 100.0 * 9.80665


def check_physical_range(campaign: Campaign, files: list[str]) -> None:
    """Refuse samples beyond the sensor's physical range (e.g. 1e308 in a CSV), naming the
    file, the line (line 1 is the header) and the column."""
    dt = 1.0 / float(campaign.sample_rate_hz)
    inc = campaign.sample_kind == "increment"
    scale = dt if inc else 1.0
    for f, ds in zip(files, campaign.datasets, strict=True):
        for arr, cols, lim, unit in (
                (ds.gyro, ("gx", "gy", "gz"), MAX_RATE_RAD_S * scale,
                 "rad per sample" if inc else "rad/s"),
                (ds.accel, ("ax", "ay", "az"), MAX_ACCEL_M_S2 * scale,
                 "m/s per sample" if inc else "m/s²")):
            bad = np.abs(arr) > lim
            if bad.any():
                i, j = (int(v[0]) for v in np.nonzero(bad))
                raise CampaignZipError(
                    f"{f} line {i + 2}: {cols[j]} = {float(arr[i, j])!r} is beyond the "
                    f"sensor's physical range (|{cols[j]}| <= {lim:.6g} {unit})")


def extract_campaign_zip(
    source: bytes | str | os.PathLike[str] | IO[bytes], dest: str | os.PathLike[str],
    limits: ZipLimits | None = None, progress: Progress = _no_progress,
) -> Path:
    """Extract safely into the new directory ``dest`` (must not exist); returns the campaign
    root inside it.  On error ``dest`` is removed."""
    limits = limits or ZipLimits()
    dest = Path(dest)
    src = io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else source
    try:
        zf = zipfile.ZipFile(src)
    except (zipfile.BadZipFile, OSError) as err:
        raise CampaignZipError(f"not a zip file: {err}") from None
    dest.mkdir(parents=True, exist_ok=False)
    try:
        with zf:
            files = _check_entries(zf, limits)
            total = 0
            for n_done, (info, name) in enumerate(files):
                progress("extract", n_done, len(files))
                target = dest / name
                target.parent.mkdir(parents=True, exist_ok=True)
                written = 0
                with zf.open(info) as fin, open(target, "wb") as fout:
                    # Count what really inflates: the declared sizes can lie.
                    for chunk in iter(lambda: fin.read(MiB), b""):  # noqa: B023
                        written += len(chunk)
                        total += len(chunk)
                        if written > max(info.file_size, 0) or total > limits.max_total_bytes:
                            raise CampaignZipError(f"zip entry {info.filename!r} inflates "
                                                   "beyond its declared size (zip bomb?)")
                        fout.write(chunk)
        return _find_root(dest, [n for _, n in files])
    except zipfile.BadZipFile as err:
        shutil.rmtree(dest, ignore_errors=True)
        raise CampaignZipError(f"corrupt zip: {err}") from None
    except BaseException:
        shutil.rmtree(dest, ignore_errors=True)
        raise


def read_campaign_zip(
    source: bytes | str | os.PathLike[str] | IO[bytes], limits: ZipLimits | None = None,
    progress: Progress = _no_progress, tmp_dir: str | os.PathLike[str] | None = None,
) -> tuple[Campaign, dict[str, Any]]:
    """The campaign of a zip and its campaign.json document (extra keys kept), its
    samples checked against the sensor's physical range."""
    if tmp_dir is not None:
        Path(tmp_dir).mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-import-", dir=tmp_dir))
    try:
        root = extract_campaign_zip(source, tmp / "x", limits, progress)
        progress("validate", 0, 1)
        try:
            campaign = read_campaign(root)
            # a noise_report file reference is stored as the (compact) document it names
            doc = resolve_noise_report(load_json(root / CAMPAIGN_FILE), root,
                                       root / CAMPAIGN_FILE)
            if isinstance(doc.get("noise_report"), dict):
                from solver.noise import compact_report

                doc["noise_report"] = compact_report(doc["noise_report"])
        except CampaignError as err:
            # Name files relative to the zip, not the temporary directory.
            raise CampaignZipError(str(err).replace(str(root) + os.sep, "")) from None
        except RecursionError:
            raise CampaignZipError(f"{CAMPAIGN_FILE}: nested too deeply to be a campaign "
                                   "document") from None
        try:
            files = [d["file"] for d in doc["datasets"]]
        except (KeyError, TypeError):
            files = dataset_file_names(campaign)
        check_physical_range(campaign, files)
        return campaign, doc
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def import_campaign_zip(
    storage: Storage, source: bytes | str | os.PathLike[str] | IO[bytes],
    samples_dir: str | os.PathLike[str], actor: str = "api", limits: ZipLimits | None = None,
    now: float | None = None, progress: Progress = _no_progress,
) -> dict[str, Any]:
    """Validate and store a campaign zip; returns the campaign with its ``datasets``.

    Sample files go to ``<samples_dir>/imported/<uuid>/``; the rows are committed after
    them, so a crash in between leaves only a folder no row names, which
    :func:`clean_orphan_imports` removes at the next start-up."""
    imported = Path(samples_dir) / "imported"
    campaign, doc = read_campaign_zip(source, limits, progress, tmp_dir=imported)
    spec = {k: v for k, v in doc.items() if k != "datasets"}
    storage._validate_spec(spec)  # noqa: SLF001 - refuse a bad document before any file
    out_dir = imported / uuid.uuid4().hex
    items = []
    try:
        for i, ds in enumerate(campaign.datasets):
            progress("write", i, len(campaign.datasets))
            path = out_dir / f"{i + 1:03d}.samples"
            meta = {"sample_kind": campaign.sample_kind,
                    "sample_rate_hz": campaign.sample_rate_hz, "plate": ds.plate,
                    "imported_from": ds.name}
            with SampleWriter(path, meta) as w:
                w.append(records_from_dataset(ds))
            items.append({"plate": ds.plate, "sample_path": str(path),
                          "checksum": file_sha256(path), "n_samples": ds.n,
                          "reason": f"imported from {ds.name} by {actor}"})
        progress("store", 0, 1)
        crashpoint("import_commit")  # the sample files are written, the rows not yet
        camp = storage.import_campaign(spec, items, actor=actor, now=now)
    except BaseException:
        shutil.rmtree(out_dir, ignore_errors=True)
        raise
    camp["datasets"] = storage.list_datasets(camp["id"])
    return camp


def campaign_from_storage(
    storage: Storage, campaign_id: int, states: Iterable[str] = ("complete",)
) -> tuple[Campaign, list[dict[str, Any]]]:
    """The solver campaign of the stored ``complete`` datasets (checksums verified), and the
    dataset rows used, in id order.  Dataset names are ``dsNNNN.csv`` (NNNN = dataset id)."""
    row = storage.get_campaign(campaign_id)
    # static noise runs (benchd.noise_run) are not calibration datasets
    rows = [r for r in storage.list_datasets(campaign_id, states=list(states))
            if not is_static(r)]
    if not rows:
        raise CampaignZipError(f"campaign {campaign_id} has no datasets in state "
                               f"{sorted(states)} to export")
    datasets: list[Dataset] = []
    for r in rows:
        path = r["sample_path"]
        if not path or not Path(path).exists():
            raise CampaignZipError(f"dataset {r['id']}: sample file {path!r} is missing")
        if r["checksum"] is None or file_sha256(path) != r["checksum"]:
            raise CampaignZipError(f"dataset {r['id']}: sample file {path} does not match its "
                                   "stored sha256 checksum")
        try:
            ds = to_dataset(read_samples(path), f"ds{r['id']:04d}.csv", r["plate"])
        except SampleFileError as err:
            raise CampaignZipError(f"dataset {r['id']}: {err}") from None
        datasets.append(ds)
    header = _stored_header(row["spec"], campaign_id, rows)
    return header.campaign(tuple(datasets)), rows


def _stored_header(spec: Any, campaign_id: int, rows: list[dict[str, Any]]) -> CampaignHeader:
    """The header of a stored campaign spec, and every dataset's plate one of its plates."""
    where = f"campaign {campaign_id}"
    try:
        header = CampaignHeader.from_document(spec, where=where)
        for i, r in enumerate(rows):
            header.plate(r["plate"], f"{where}.datasets[{i}]")
    except CampaignError as err:
        raise CampaignZipError(str(err)) from None
    return header


def _zip_info(name: str) -> zipfile.ZipInfo:
    info = zipfile.ZipInfo(name, date_time=ZIP_DATE)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (stat.S_IFREG | 0o644) << 16
    return info


def write_campaign_zip(storage: Storage, campaign_id: int, out: IO[bytes]) -> int:
    """Write the zip of a stored campaign's complete datasets to ``out`` (a seekable binary
    file) in bounded memory: each sealed file is verified against its sha256 chunk by chunk,
    then streamed into its CSV entry.  Returns the number of datasets.

    The zip is the campaign directory format: ``campaign.json`` (the stored spec's extra keys
    kept), one ``dsNNNN.csv`` per dataset (the bytes :func:`to_csv_bytes` gives) and
    ``benchd-datasets.json`` mapping each CSV to its dataset id, sample file checksum and
    protocol transitions.  Entries are sorted and dated 1980-01-01: the same data always
    give the same bytes.
    """
    from benchd.samplefile import csv_chunks, npy_chunks, verify_sealed_file

    row = storage.get_campaign(campaign_id)
    rows = storage.list_datasets(campaign_id, states=["complete"])
    if not rows:
        raise CampaignZipError(f"campaign {campaign_id} has no datasets in state "
                               "['complete'] to export")
    verified = []
    for r in rows:
        path = r["sample_path"]
        if not path or not Path(path).exists():
            raise CampaignZipError(f"dataset {r['id']}: sample file {path!r} is missing")
        try:
            vf = verify_sealed_file(path, r["checksum"])
        except SampleFileError as err:
            raise CampaignZipError(f"dataset {r['id']}: {err}") from None
        if vf.n_samples == 0:
            raise CampaignZipError(f"dataset {r['id']}: {path}: no samples")
        verified.append(vf)
    spec = row["spec"]
    header = _stored_header(spec, campaign_id, rows)
    files = [f"ds{r['id']:04d}.csv" for r in rows]
    # The canonical campaign.json of these datasets: a campaign of one-sample stand-ins
    # (campaign_to_dict only reads each dataset's plate), never the samples themselves.
    stand_ins = tuple(Dataset(f, r["plate"], header.sample_kind, header.sample_rate_hz,
                              np.zeros((1, 3)), np.zeros((1, 3)))
                      for f, r in zip(files, rows, strict=True))
    canonical = campaign_to_dict(header.campaign(stand_ins), files)
    extras = {k: v for k, v in spec.items() if k not in canonical}
    provenance = {
        "campaign_id": campaign_id,
        "datasets": [
            {"file": f, "dataset_id": r["id"], "plate": r["plate"],
             "sample_sha256": r["checksum"], "n_samples": r["n_samples"],
             "transitions": storage.get_dataset(r["id"])["transitions"]}
            for f, r in zip(files, rows, strict=True)
        ],
    }
    import hashlib

    from solver.io.campaign import binary_file_name

    # Each dataset as its CSV and its .npy binary copy (the campaign contract's "binary"
    # entry, bound to the CSV by sha256), both streamed; campaign.json, which names their
    # checksums, comes last.  The same data always give the same bytes.
    binaries = []
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for f, vf in zip(files, verified, strict=True):
            for name, chunks in ((f, csv_chunks(vf)), (binary_file_name(f), npy_chunks(vf))):
                h = hashlib.sha256()
                with zf.open(_zip_info(name), "w", force_zip64=True) as dest:
                    for chunk in chunks:
                        h.update(chunk)
                        dest.write(chunk)
                if name == f:
                    csv_sha = h.hexdigest()
                else:
                    binaries.append({"file": name, "sha256": h.hexdigest(),
                                     "csv_sha256": csv_sha})
        zf.writestr(_zip_info(PROVENANCE_FILE), json_bytes(provenance))
        doc = campaign_to_dict(header.campaign(stand_ins), files, binaries)
        zf.writestr(_zip_info(CAMPAIGN_FILE), json_bytes({**doc, **extras}))
    return len(rows)


def export_campaign_zip(storage: Storage, campaign_id: int) -> bytes:
    """The zip of :func:`write_campaign_zip` as bytes (small campaigns, tests); the API
    streams it from a temporary file instead."""
    buf = io.BytesIO()
    write_campaign_zip(storage, campaign_id, buf)
    return buf.getvalue()


def import_zip(
    storage: Storage, source: bytes | str | os.PathLike[str] | IO[bytes], actor: str = "api",
    samples_dir: str | os.PathLike[str] | None = None, progress: Progress = _no_progress,
) -> int:
    """What the REST layer calls: import, sample files under ``<data_dir>/samples``; returns
    the new campaign id."""
    where = Path(samples_dir) if samples_dir is not None else storage.data_dir / "samples"
    return int(import_campaign_zip(storage, source, where, actor=actor,
                                   progress=progress)["id"])


def clean_orphan_imports(storage: Storage, samples_dir: str | os.PathLike[str]) -> list[str]:
    """At start-up: remove folders of ``<samples_dir>/imported`` that no dataset row names
    (an import killed before its commit) and leftover extraction folders.  Returns them."""
    imported = Path(samples_dir) / "imported"
    if not imported.is_dir():
        return []
    used = set()
    for d in storage.list_datasets():
        p = d.get("sample_path")
        if p:
            used.add(Path(p).resolve().parent)
    removed = []
    for sub in sorted(imported.iterdir()):
        if sub.is_dir() and sub.resolve() not in used:
            shutil.rmtree(sub, ignore_errors=True)
            removed.append(sub.name)
    return removed


export_zip = export_campaign_zip
