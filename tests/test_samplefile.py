"""Append-only sample files: round trip, torn tails, SIGKILL crash, CSV/Dataset export."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from helpers.sample_records import make_records

from benchd.samplefile import (
    SampleFileError,
    SampleWriter,
    file_sha256,
    read_samples,
    records_from_dataset,
    recover,
    to_csv_bytes,
    to_dataset,
)
from drivers.frames import SAMPLE_DTYPE
from solver.campaign import Dataset
from solver.io.campaign import read_dataset_csv

ROOT = Path(__file__).resolve().parents[1]


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Records equal field by field (NaN temperatures compare equal here)."""
    return a.dtype == b.dtype and all(
        np.array_equal(a[f], b[f], equal_nan=a[f].dtype.kind == "f") for f in a.dtype.names
    )


META = {"sample_kind": "rate", "sample_rate_hz": 100.0, "dataset_id": 7, "plate": "level"}


def test_round_trip_and_checksum(tmp_path):
    path = tmp_path / "ds" / "7.samples"
    w = SampleWriter(path, META)
    for k in range(5):
        w.append(make_records(100 * k, 100))
    w.append(make_records(500, 0))  # empty batch is fine
    info = w.seal()
    assert info.n_samples == 500 and w.closed
    assert info.sha256 == file_sha256(path) and info.size == path.stat().st_size
    sf = read_samples(path)
    assert sf.torn_bytes == 0 and sf.meta["dataset_id"] == 7 and sf.meta["plate"] == "level"
    assert sf.sample_kind == "rate" and sf.rate_hz == 100.0
    assert sf.records.dtype == SAMPLE_DTYPE
    assert same(sf.records, make_records(0, 500))
    with pytest.raises(SampleFileError, match="already closed"):
        w.seal()


def test_torn_tail_is_ignored_reported_and_cut(tmp_path):
    path = tmp_path / "t.samples"
    with SampleWriter(path, META) as w:
        w.append(make_records(0, 10))
    whole = path.stat().st_size
    with open(path, "ab") as fh:
        fh.write(make_records(10, 1).tobytes()[:37])  # a record cut short by a crash
    sf = read_samples(path)
    assert sf.torn_bytes == 37 and sf.records.size == 10
    assert same(sf.records, make_records(0, 10))
    info = recover(path)
    assert (info.n_samples, info.torn_bytes) == (10, 37)
    assert path.stat().st_size == whole and info.sha256 == file_sha256(path)
    assert read_samples(path).torn_bytes == 0


def test_errors_name_the_file(tmp_path):
    path = tmp_path / "a.samples"
    SampleWriter(path, META).seal()
    with pytest.raises(SampleFileError, match="already exists"):
        SampleWriter(path, META)
    with pytest.raises(SampleFileError, match="sample_kind"):
        SampleWriter(tmp_path / "b.samples", {"sample_kind": "x", "sample_rate_hz": 1.0})
    w = SampleWriter(tmp_path / "c.samples", META)
    with pytest.raises(SampleFileError, match="dtype"):
        w.append(np.zeros(3, dtype=[("x", "f8")]))
    w.seal()
    bad = tmp_path / "bad.samples"
    bad.write_bytes(b"not a sample file at all")
    with pytest.raises(SampleFileError, match=r"bad\.samples.*bad magic"):
        read_samples(bad)
    with pytest.raises(SampleFileError, match="not found"):
        read_samples(tmp_path / "missing.samples")


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_csv_export_matches_campaign_format(tmp_path, sample_kind):
    rate = 200.0
    path = tmp_path / "x.samples"
    rec = make_records(1000, 2400, rate)  # 12 s, device counter not starting at 0
    with SampleWriter(path, {"sample_kind": sample_kind, "sample_rate_hz": rate}) as w:
        w.append(rec)
    sf = read_samples(path)
    csv = tmp_path / "x.csv"
    csv.write_bytes(to_csv_bytes(sf))
    data = read_dataset_csv(csv, "x.csv", sample_kind, rate)
    h = 1 / rate
    t0 = h if sample_kind == "increment" else 0.0
    np.testing.assert_allclose(data[:, 0], t0 + np.arange(2400) * h, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(data[:, 1:4], rec["gyro"])  # bit-exact through the CSV
    np.testing.assert_array_equal(data[:, 4:7], rec["accel"])
    ds = to_dataset(sf, "x", "level")
    assert isinstance(ds, Dataset) and ds.sample_kind == sample_kind and ds.n == 2400
    back = records_from_dataset(ds)
    np.testing.assert_array_equal(back["gyro"], rec["gyro"])
    np.testing.assert_allclose(back["t_device"], ds.times())


def test_gap_refuses_export(tmp_path):
    path = tmp_path / "g.samples"
    with SampleWriter(path, META) as w:
        w.append(make_records(0, 50))
        w.append(make_records(53, 50))
    with pytest.raises(SampleFileError, match="jumps from 49 to 53"):
        to_dataset(read_samples(path), "g", "level")


WRITER = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {root!r})
    from benchd.samplefile import SampleWriter
    sys.path.insert(0, {tests!r})
    from helpers.sample_records import make_records
    w = SampleWriter({path!r}, {{"sample_kind": "rate", "sample_rate_hz": 100.0}},
                     fsync_interval_s=1e9)  # no fsync: a process kill must not need one
    n = 0
    while True:
        w.append(make_records(n, 7))
        n += 7
        print(n, flush=True)
    """
)


def test_sigkill_keeps_every_written_record(tmp_path):
    path = tmp_path / "crash.samples"
    code = WRITER.format(root=str(ROOT), tests=str(ROOT / "tests"), path=str(path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        last = 0
        assert proc.stdout is not None
        for line in proc.stdout:
            last = int(line)
            if last >= 7 * 2000:
                break
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    sf = read_samples(path)
    # Every record the writer reported as appended is there and intact.
    assert sf.records.size >= last
    assert same(sf.records, make_records(0, sf.records.size))
    info = recover(path)
    assert info.n_samples == sf.records.size
