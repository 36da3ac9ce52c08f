"""A campaign directory: campaign.json read once, its datasets as typed entries, digests.

:func:`open_directory` reads campaign.json (and a ``noise_report`` file it names) once,
hashing the bytes it parses, and checks that every listed file stays inside the directory;
it reads no dataset.  :func:`read_dataset` reads one dataset file once, checked, and gives
the sha256 of the bytes it parsed, so a solve records the digests of what it read
(``inputs`` of the result file) without a second pass over the files.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver.campaign import Dataset
from solver.io.campaign_header import CAMPAIGN_FILE, CampaignHeader, parse_header
from solver.io.dataset_csv import check_time, read_dataset_csv_bytes, read_file_bytes
from solver.io.dataset_npy import BINARY_SUFFIX, parse_dataset_npy
from solver.io.fields import CampaignError, is_hex64, relative_file_name, string
from solver.plates import Plate


@dataclass(frozen=True)
class BinaryCopy:
    """A dataset's ``.npy`` copy as listed: its file, its sha256 and the CSV's sha256."""

    file: str
    sha256: str
    csv_sha256: str


@dataclass(frozen=True)
class DatasetEntry:
    """One ``datasets`` entry of campaign.json (file names relative to the directory)."""

    file: str
    plate: str
    binary: BinaryCopy | None = None


@dataclass(frozen=True)
class FileDigest:
    file: str  # relative to the campaign directory, as campaign.json names it
    sha256: str

    def to_dict(self) -> dict[str, str]:
        return {"file": self.file, "sha256": self.sha256}


@dataclass(frozen=True)
class CampaignDirectory:
    """campaign.json of a directory, read and checked; no dataset read yet."""

    root: Path
    header: CampaignHeader
    entries: tuple[DatasetEntry, ...]
    json_digest: FileDigest  # of campaign.json
    report_digest: FileDigest | None  # of the noise_report file, when it is one

    def inputs(self, dataset_sha256: Sequence[str]) -> list[dict[str, str]]:
        """The result file's ``inputs``: campaign.json, each dataset file (the sha256 of
        the bytes read, in entry order), then the noise report file."""
        files = [FileDigest(e.file, s) for e, s in zip(self.entries, dataset_sha256,
                                                         strict=True)]
        report = [] if self.report_digest is None else [self.report_digest]
        return [d.to_dict() for d in (self.json_digest, *files, *report)]


def read_json(path: Path) -> tuple[Any, str]:
    """Parse a JSON file read once; returns the document and the sha256 of its bytes.
    Syntax errors name the file, line and column."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CampaignError(f"{path}: file not found") from None
    except OSError as err:
        raise CampaignError(f"{path}: cannot read: {err}") from None
    try:
        # as Path.read_text gives it: universal newlines, so line numbers count \r too
        text = raw.decode("utf-8").replace("\r\n", "\n").replace("\r", "\n")
    except UnicodeDecodeError as err:
        raise CampaignError(f"{path}: cannot read: {err}") from None
    try:
        return json.loads(text), hashlib.sha256(raw).hexdigest()
    except json.JSONDecodeError as err:
        raise CampaignError(
            f"{path} line {err.lineno} column {err.colno}: invalid JSON: {err.msg}"
        ) from None


def load_json(path: Path) -> Any:
    """Parse a JSON file; syntax errors name the file, line and column."""
    return read_json(path)[0]


def _noise_report_file(doc: Any, root: Path, jpath: Path) -> tuple[Any, FileDigest | None]:
    """campaign.json with a ``noise_report`` file reference (relative to the campaign
    directory) replaced by the document it names, and that file's digest."""
    if not isinstance(doc, Mapping) or not isinstance(doc.get("noise_report"), str):
        return doc, None
    name = relative_file_name(doc["noise_report"], f"{jpath}.noise_report")
    path = root / name
    if root.resolve() not in path.resolve().parents:
        raise CampaignError(f"{jpath}.noise_report: {name!r} resolves outside the campaign "
                            "directory (symbolic link?)")
    report, sha = read_json(path)
    return {**doc, "noise_report": report}, FileDigest(doc["noise_report"], sha)


def resolve_noise_report(doc: Any, root: Path, jpath: Path) -> Any:
    """campaign.json with a ``noise_report`` file reference (relative to the campaign
    directory) replaced by the document it names."""
    return _noise_report_file(doc, root, jpath)[0]


def parse_entries(doc: Mapping[str, Any], where: str, plates: Mapping[str, Plate]
                  ) -> list[tuple[str, str]]:
    """The ``datasets`` list: (file, plate) per entry, files unique, plates known."""
    entries = doc.get("datasets")
    if not isinstance(entries, list) or not entries:
        raise CampaignError(f"{where}.datasets: expected a non-empty list of "
                            '{"file": ..., "plate": ...}')
    seen: dict[str, int] = {}
    out = []
    for i, e in enumerate(entries):
        ew = f"{where}.datasets[{i}]"
        if not isinstance(e, Mapping):
            raise CampaignError(f"{ew}: expected an object with 'file' and 'plate'")
        file = relative_file_name(string(e, "file", ew), f"{ew}.file")
        if file == CAMPAIGN_FILE:
            raise CampaignError(f"{ew}.file: {file!r} is reserved")
        if file in seen:
            raise CampaignError(f"{ew}.file: {file!r} is already used by datasets[{seen[file]}]")
        seen[file] = i
        plate = string(e, "plate", ew)
        if plate not in plates:
            raise CampaignError(f"{ew}.plate: unknown plate {plate!r}; plates are "
                                f"{sorted(plates)}")
        out.append((file, plate))
    return out


def _binary(b: Any, bw: str, used: set[str]) -> BinaryCopy:
    if not isinstance(b, Mapping):
        raise CampaignError(f"{bw}: expected an object {{\"file\": \"dsNN{BINARY_SUFFIX}\", "
                            '"sha256": ..., "csv_sha256": ...}')
    name = relative_file_name(string(b, "file", bw), f"{bw}.file")
    if not name.endswith(BINARY_SUFFIX):
        raise CampaignError(f"{bw}.file: {name!r} must end with {BINARY_SUFFIX!r}")
    if name in used:
        raise CampaignError(f"{bw}.file: {name!r} is already used by another file")
    used.add(name)
    for key in ("sha256", "csv_sha256"):
        if not is_hex64(b.get(key)):
            raise CampaignError(f"{bw}.{key}: expected 64 lowercase hex digits, got "
                                f"{b.get(key)!r}")
    return BinaryCopy(name, b["sha256"], b["csv_sha256"])


def parse_document(doc: Any, where: str = CAMPAIGN_FILE
                   ) -> tuple[CampaignHeader, tuple[DatasetEntry, ...]]:
    """A whole campaign.json document (a ``noise_report`` inline): header and entries."""
    header, pairs = parse_header(doc, where, lambda plates: parse_entries(doc, where, plates))
    used = {CAMPAIGN_FILE, *(f for f, _ in pairs)}
    entries = []
    for i, ((file, plate), e) in enumerate(zip(pairs, doc["datasets"], strict=True)):
        b = e.get("binary")
        binary = None if b is None else _binary(b, f"{where}.datasets[{i}].binary", used)
        entries.append(DatasetEntry(file, plate, binary))
    return header, tuple(entries)


def open_directory(directory: str | os.PathLike[str]) -> CampaignDirectory:
    """campaign.json of ``directory`` read once and validated; the dataset files are
    checked to stay inside the directory, not read."""
    root = Path(directory)
    if not root.is_dir():
        raise CampaignError(f"{root}: not a campaign directory (no such directory)")
    jpath = root / CAMPAIGN_FILE
    raw_doc, json_sha = read_json(jpath)
    doc, report = _noise_report_file(raw_doc, root, jpath)
    header, entries = parse_document(doc, where=str(jpath))
    real_root = root.resolve()
    for e in entries:
        for name in [e.file] + ([e.binary.file] if e.binary else []):
            if real_root not in (root / name).resolve().parents:
                raise CampaignError(f"{jpath}: dataset file {name!r} resolves outside the "
                                    "campaign directory (symbolic link?)")
    return CampaignDirectory(root, header, entries, FileDigest(CAMPAIGN_FILE, json_sha), report)


def read_dataset(root: Path, entry: DatasetEntry, sample_kind: str, rate_hz: float
                 ) -> tuple[Dataset, str]:
    """One dataset of a campaign directory, read once and checked, and the sha256 of its
    CSV's bytes.  From the binary copy when the CSV still has the copy's ``csv_sha256``,
    else from the CSV: the CSV stays the authority, so a CSV edited by a tool that knows
    nothing of binaries is read as edited.  Bad values in a binary copy are reported with
    the CSV's line and column."""
    path = root / entry.file
    label = str(path)
    raw = read_file_bytes(path, label)
    sha = hashlib.sha256(raw).hexdigest()
    data = None
    b = entry.binary
    if b is not None and sha == b.csv_sha256:
        bpath = root / b.file
        try:
            blob = bpath.read_bytes()
        except FileNotFoundError:
            raise CampaignError(f"{bpath}: file not found (the binary copy of {label} "
                                f"listed in {CAMPAIGN_FILE})") from None
        except OSError as err:
            raise CampaignError(f"{bpath}: cannot read: {err}") from None
        b_now = hashlib.sha256(blob).hexdigest()
        if b_now != b.sha256:
            raise CampaignError(f"{bpath}: sha256 {b_now} does not match {CAMPAIGN_FILE} "
                                f"({b.sha256}): the binary copy was changed or damaged; "
                                "remove its 'binary' entry to read the CSV")
        data = parse_dataset_npy(blob, str(bpath))
        del blob
        if data.shape[0] and np.all(np.isfinite(data)):
            try:
                check_time(data[:, 0], raw, label, sample_kind, rate_hz)
            except CampaignError:
                data = None  # the CSV holds the same values: parsing it names the bad line
        else:
            data = None
    if data is None:
        data = read_dataset_csv_bytes(raw, label, sample_kind, rate_hz)
    del raw
    ds = Dataset(entry.file, entry.plate, sample_kind, rate_hz, data[:, 1:4], data[:, 4:7],
                 data[:, 7] if data.shape[1] > 7 else None)
    return ds, sha
