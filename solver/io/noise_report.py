"""Static records in, noise reports out: the files of ``benchd noise``.

Input: a dataset CSV (header ``t,gx,gy,gz,ax,ay,az``, optionally ``,temp_c``; rate or
increment kind, told apart by the first t: 0 for rate, h for increment) or a campaign
directory (campaign.json gives kind, rate and site; one dataset, or the one named).  The CSV
is read in chunks and fed to the streaming Allan accumulators, so a record of hours needs no
more memory than a chunk.  Time must be uniform (the static-run rule "no gaps"): a gap or a
rate that disagrees with ``--rate`` is an error naming the file and line.

Output: the ``benchd-noise/1`` JSON report and a Kalibr ``imu.yaml``, each written
atomically (never half-written).
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from solver.allan import AllanAccumulator, AllanCurve
from solver.io.campaign_directory import load_json, parse_document
from solver.io.campaign_header import CAMPAIGN_FILE
from solver.io.dataset_csv import TIME_TOLERANCE
from solver.io.fields import CampaignError
from solver.io.files import json_bytes, write_bytes_atomic
from solver.noise import analyse, kalibr

COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
CHUNK_ROWS = 1 << 18


class NoiseInputError(ValueError):
    """A record that cannot be analysed; the message names the file, line or field."""


@dataclass(frozen=True)
class Record:
    path: Path
    sample_kind: str | None  # None: from the first t
    rate_hz: float | None  # None: from t
    gravity: float | None
    label: str


def locate(path: str | os.PathLike[str], dataset: str | None = None) -> Record:
    """The CSV to analyse, with what a campaign directory says about it."""
    p = Path(path)
    if p.is_dir():
        jpath = p / CAMPAIGN_FILE
        if not jpath.is_file():
            raise NoiseInputError(f"{p}: directory has no {CAMPAIGN_FILE} (expected a "
                                  "campaign/dataset directory or a dataset CSV)")
        try:
            header, entries = parse_document(load_json(jpath), str(jpath))
        except CampaignError as err:
            raise NoiseInputError(str(err)) from None
        files = [e.file for e in entries]
        if dataset is None:
            if len(files) != 1:
                raise NoiseInputError(f"{jpath}: lists {len(files)} datasets {files}; name one "
                                      "with --dataset")
            dataset = files[0]
        if dataset not in files:
            raise NoiseInputError(f"--dataset {dataset!r}: not in {jpath}; datasets are {files}")
        return Record(p / dataset, header.sample_kind, header.sample_rate_hz,
                      float(header.site.gravity), str(p / dataset))
    if not p.is_file():
        raise NoiseInputError(f"{p}: no such file or directory")
    return Record(p, None, None, None, str(p))


def _chunks(rec: Record, rate_hz: float | None) -> Iterator[tuple[str, float, np.ndarray]]:
    """Yield (kind, rate, (n, 6) SI rates) chunk by chunk, checking the time column."""
    label = rec.label
    try:
        fh = rec.path.open(encoding="utf-8")
    except OSError as err:
        raise NoiseInputError(f"{label}: cannot read: {err}") from None
    with fh:
        first = fh.readline()
        names = [c.strip() for c in first.strip().lstrip("\ufeff").split(",")]
        if names[:7] != list(COLUMNS) or len(names) > 8 or (len(names) == 8
                                                           and names[7] != "temp_c"):
            raise NoiseInputError(f"{label} line 1: header must be {','.join(COLUMNS)!r} "
                                  f"(optionally ',temp_c'), got {first.strip()!r}")
        ncol = len(names)
        sample_kind, rate = rec.sample_kind, rate_hz if rate_hz is not None else rec.rate_hz
        if rec.rate_hz is not None and rate_hz is not None and abs(rate_hz - rec.rate_hz) > 0:
            raise NoiseInputError(f"--rate {rate_hz}: {CAMPAIGN_FILE} says sample_rate_hz "
                                  f"{rec.rate_hz}")
        row0 = 0  # data rows before this chunk
        t0 = 0.0
        while True:
            lines = list(itertools.islice(fh, CHUNK_ROWS))
            if not lines:
                break
            if any(not ln.strip() for ln in lines):
                raise NoiseInputError(f"{label}: blank line near line {row0 + 2} (a static "
                                      "record has one sample per line)")
            try:
                data = np.loadtxt(lines, delimiter=",", ndmin=2, dtype=np.float64)
            except ValueError:
                raise _diagnose(lines, row0, names, label) from None
            if data.shape[1] != ncol:
                raise _diagnose(lines, row0, names, label)
            bad = ~np.isfinite(data)
            if bad.any():
                r, c = np.argwhere(bad)[0]
                raise NoiseInputError(f"{label} line {row0 + r + 2} column {names[c]}: not "
                                      "finite (NaN and inf are not allowed)")
            t = data[:, 0]
            if row0 == 0:
                if rate is None:
                    if t.size < 2:
                        raise NoiseInputError(f"{label}: fewer than 2 samples")
                    rate = (t.size - 1) / (t[-1] - t[0]) if t[-1] > t[0] else float("nan")
                    if not (math.isfinite(rate) and rate > 0):
                        raise NoiseInputError(f"{label} column t: time does not increase")
                h = 1.0 / rate
                if sample_kind is None:
                    sample_kind = "increment" if abs(t[0] - h) < abs(t[0]) else "rate"
                t0 = h if sample_kind == "increment" else 0.0
                if abs(t[0] - t0) > TIME_TOLERANCE * h:
                    raise NoiseInputError(f"{label} line 2 column t: first t must be {t0!r} "
                                          f"({sample_kind} kind at {rate:g} Hz), got {t[0]!r}")
            assert rate is not None  # set (or refused) by the first chunk, row0 == 0
            h = 1.0 / rate
            grid = t0 + (row0 + np.arange(t.size)) * h
            dev = np.abs(t - grid)
            if np.any(dev > TIME_TOLERANCE * h + 1e-9 * abs(grid)):
                r = int(np.argmax(dev > TIME_TOLERANCE * h + 1e-9 * abs(grid)))
                raise NoiseInputError(
                    f"{label} line {row0 + r + 2} column t: t = {t[r]!r} is off the uniform "
                    f"grid t = {grid[r]!r} of {rate:g} Hz (a gap or a different rate; a "
                    "static record must be uniform: use --rate if the rate is known)")
            y = data[:, 1:7]
            if sample_kind == "increment":
                y = y / h
            row0 += t.size
            yield str(sample_kind), float(rate), y
        if row0 == 0:
            raise NoiseInputError(f"{label}: no samples after the header")


def _diagnose(lines: list[str], row0: int, names: list[str], label: str) -> NoiseInputError:
    """Slow scan of a chunk the fast parser refused: name the first bad line and column."""
    for i, line in enumerate(lines):
        cells = line.rstrip("\r\n").split(",")
        lineno = row0 + i + 2
        if len(cells) != len(names):
            return NoiseInputError(f"{label} line {lineno}: {len(cells)} values, expected "
                                   f"{len(names)} ({','.join(names)})")
        for col, cell in zip(names, cells, strict=True):
            try:
                float(cell)
            except ValueError:
                return NoiseInputError(f"{label} line {lineno} column {col}: "
                                       f"{cell.strip()!r} is not a number")
    return NoiseInputError(f"{label} near line {row0 + 2}: cannot parse the samples")


def accumulate(rec: Record, rate_hz: float | None = None,
               progress: Callable[[int], None] | None = None
               ) -> tuple[str, AllanCurve, AllanCurve]:
    """Stream the record through one accumulator per sensor; (kind, gyro, accel)."""
    gyro = accel = None
    sample_kind = "rate"
    for chunk_kind, rate, y in _chunks(rec, rate_hz):
        sample_kind = chunk_kind
        if gyro is None:
            gyro = AllanAccumulator(rate, 3)
            accel = AllanAccumulator(rate, 3)
        assert accel is not None
        gyro.update_axes_first(np.ascontiguousarray(y[:, :3].T))
        accel.update_axes_first(np.ascontiguousarray(y[:, 3:].T))
        if progress is not None:
            progress(gyro.n)
    assert gyro is not None and accel is not None
    if gyro.n < 64:
        raise NoiseInputError(f"{rec.label}: {gyro.n} samples; an Allan analysis needs at "
                              "least 64")
    return sample_kind, gyro.result(), accel.result()


def noise_report(path: str | os.PathLike[str], rate_hz: float | None = None,
                 dataset: str | None = None,
                 progress: Callable[[int], None] | None = None) -> dict[str, Any]:
    rec = locate(path, dataset)
    sample_kind, g, a = accumulate(rec, rate_hz, progress)
    return analyse(g, a, sample_kind, source=rec.label, gravity=rec.gravity)


def kalibr_yaml(doc: dict[str, Any]) -> str:
    """Kalibr imu.yaml text (the numbers filters and VIO tools read)."""
    lines = [
        "# Kalibr IMU noise model from a benchd-noise/1 report (continuous-time densities;",
        "# a discrete filter at rate r uses sigma_d = density * sqrt(r) for white noise",
        "# and density / sqrt(r) for random walks)",
        f"# source: {doc.get('source', '')}",
    ]
    for key, (value, note) in kalibr(doc).items():
        lines.append(f"{key}: {value:.6e}  # {note}")
    lines.append(f"update_rate: {float(doc['sample_rate_hz']):.6g}  # Hz")
    return "\n".join(lines) + "\n"


def yaml_path_for(out: Path) -> Path:
    return out.with_suffix(".yaml")


def write_noise_report(out: str | os.PathLike[str], doc: dict[str, Any],
                       yaml_out: str | os.PathLike[str] | None = None) -> tuple[Path, Path]:
    """Write the JSON report and the Kalibr YAML, each atomically."""
    out = Path(out)
    y = Path(yaml_out) if yaml_out is not None else yaml_path_for(out)
    write_bytes_atomic(out, json_bytes(doc))
    write_bytes_atomic(y, kalibr_yaml(doc).encode("utf-8"))
    return out, y
