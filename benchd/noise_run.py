"""Static noise runs on the bench: which stored datasets are static runs, and their noise
report (``benchd-noise/1`` + Kalibr YAML) computed from the sealed sample file.

The dataset kind is kept in the dataset row's ``quality`` JSON (``{"dataset_kind":
"static", "duration_s": ...}``) and in the sample file's header (``dataset_kind``), so no
schema change is needed; a row without it is a plate-to-plate dataset.  A static run never
enters a calibration solve or a campaign export.

The report is computed once, streaming the sample file through memory-mapped chunks (bounded
memory for records of hours), and kept beside it (``dsNNNN.noise.json`` / ``.noise.yaml``,
written atomically); later requests read the files.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from benchd.samplefile import MAX_HEADER, SampleFileError, _parse_header
from benchd.stores.rows import DatasetRow

# The numerics (solver.allan / solver.noise, allantools, scipy) are imported when a report is
# computed, not when the daemon imports this module.

STATIC = "static"
CHUNK = 1 << 18
_locks: dict[str, threading.Lock] = {}
_locks_guard = threading.Lock()


def static_quality(duration_s: float | None) -> dict[str, Any]:
    return {"dataset_kind": STATIC, "duration_s": duration_s}


def dataset_kind(row: DatasetRow | Mapping[str, Any]) -> str:
    """``plate`` or ``static``, from a dataset row (a typed row, or its dict)."""
    q = row.quality if isinstance(row, DatasetRow) else row.get("quality") or {}
    return str(q.get("dataset_kind", "plate")) if isinstance(q, Mapping) else "plate"


def is_static(row: DatasetRow | Mapping[str, Any]) -> bool:
    return dataset_kind(row) == STATIC


def report_paths(sample_path: str | os.PathLike[str]) -> tuple[Path, Path]:
    p = Path(sample_path)
    return p.with_suffix(".noise.json"), p.with_suffix(".noise.yaml")


def sample_file_report(path: str | os.PathLike[str], source: str,
                       gravity: float | None = None) -> dict[str, Any]:
    """The noise report of a sealed sample file, streamed in chunks (no gaps allowed)."""
    from solver.allan import AllanAccumulator
    from solver.noise import analyse

    p = Path(path)
    with p.open("rb") as fh:
        head = fh.read(12 + MAX_HEADER)
    meta, dtype, hsize = _parse_header(p, head)
    n = (p.stat().st_size - hsize) // dtype.itemsize
    if n < 64:
        raise SampleFileError(f"{p}: {n} samples; an Allan analysis needs at least 64")
    rec = np.memmap(p, dtype=dtype, mode="r", offset=hsize, shape=(n,))
    rate = float(meta["sample_rate_hz"])
    sample_kind = str(meta["sample_kind"])
    scale = rate if sample_kind == "increment" else 1.0  # increments -> mean rate over the interval
    gyro, accel = AllanAccumulator(rate, 3), AllanAccumulator(rate, 3)
    last_seq = None
    for i in range(0, n, CHUNK):
        part = rec[i:i + CHUNK]
        seq = np.asarray(part["seq"])
        steps = np.diff(seq if last_seq is None else np.concatenate([[last_seq], seq]))
        if np.any(steps != 1):
            k = int(np.argmax(steps != 1))
            raise SampleFileError(f"{p}: device counter jumps near sample {i + k} (a gap); a "
                                  "static run must have none")
        last_seq = int(seq[-1])
        gyro.update_axes_first(np.ascontiguousarray(np.asarray(part["gyro"]).T) * scale)
        accel.update_axes_first(np.ascontiguousarray(np.asarray(part["accel"]).T) * scale)
    del rec
    return analyse(gyro.result(), accel.result(), sample_kind, source=source, gravity=gravity)


def _lock_for(path: Path) -> threading.Lock:
    with _locks_guard:
        return _locks.setdefault(str(path), threading.Lock())


def noise_report(row: DatasetRow, gravity: float | None = None
                 ) -> tuple[dict[str, Any], str]:
    """(report, Kalibr YAML text) of a complete static dataset row, computed once."""
    from solver.io.noise_report import kalibr_yaml, write_noise_report

    sample = row.sample_path
    assert sample is not None, "a complete static run has a sample file"
    jpath, ypath = report_paths(sample)
    with _lock_for(jpath):
        if jpath.exists() and ypath.exists():
            return json.loads(jpath.read_text()), ypath.read_text()
        doc = sample_file_report(sample, f"dataset {row.id} ({Path(sample).name})", gravity)
        doc["dataset_id"] = row.id
        doc["sha256"] = row.checksum
        write_noise_report(jpath, doc, ypath)
        return doc, kalibr_yaml(doc)
