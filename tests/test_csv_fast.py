"""Dataset CSV fast path (pyarrow's C++ reader): bit-exact with numpy.loadtxt on good files,
declines every file it cannot read plainly, so bad files keep their line/column errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from solver.campaign import Dataset
from solver.io.campaign import (
    HEADER,
    CampaignError,
    dataset_csv_bytes,
    parse_csv_fast,
    read_dataset_csv,
)

RATE = 100.0
N = 1100  # 11 s at 100 Hz: above the 10 s minimum


def dataset(seed: int = 3) -> Dataset:
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(N, 3)) * 10.0 ** rng.integers(-9, 2, size=(N, 3))
    a = rng.normal(size=(N, 3)) * 10.0 ** rng.integers(-6, 3, size=(N, 3))
    g[0] = [0.1, 5e-324, -1.7976931348623157e308]  # non-decimal, subnormal, extreme
    a[0] = [2.2250738585072014e-308, 1e22, 9007199254740993.0]
    return Dataset("ds01", "level", "rate", RATE, g, a)


def loadtxt(path: Path) -> np.ndarray:
    return np.loadtxt(path, delimiter=",", skiprows=1, comments=None, ndmin=2)


def test_fast_path_is_bit_exact_with_loadtxt_and_the_data(tmp_path: Path) -> None:
    ds = dataset()
    p = tmp_path / "ds01.csv"
    p.write_bytes(dataset_csv_bytes(ds))
    fast = parse_csv_fast(p, 7)
    assert fast is not None, "the writer's own output must take the fast path"
    ref = loadtxt(p)
    assert fast.shape == ref.shape == (N, 7)
    assert np.array_equal(fast.view(np.int64), ref.view(np.int64))
    assert np.array_equal(fast[:, 1:4].view(np.int64), ds.gyro.view(np.int64))
    assert np.array_equal(fast[:, 4:7].view(np.int64), ds.accel.view(np.int64))
    out = read_dataset_csv(p, str(p), "rate", RATE)
    assert np.array_equal(out.view(np.int64), ref.view(np.int64))


def test_crlf_and_blank_lines_read_like_loadtxt(tmp_path: Path) -> None:
    text = dataset_csv_bytes(dataset()).decode()
    lines = text.splitlines()
    lines.insert(5, "")
    lines.insert(9, "")
    p = tmp_path / "ds01.csv"
    p.write_bytes(("\r\n".join(lines) + "\r\n").encode())
    fast = parse_csv_fast(p, 7)
    assert fast is not None
    assert np.array_equal(fast.view(np.int64), loadtxt(p).view(np.int64))


# Each cell edit must be declined by the fast path (None) and give the slow path's message.
@pytest.mark.parametrize(
    ("cell", "fragments"),
    [
        ("", ["line 12 column gy", "'' is not a number"]),
        ("NA", ["line 12 column gy", "'NA' is not a number"]),
        ('"0.5"', ["line 12 column gy", "is not a number"]),
        ("0x10", ["line 12 column gy", "'0x10' is not a number"]),
        ("1.0,2.0", ["line 12", "8 values", "extra column"]),
    ],
)
def test_bad_cells_keep_their_line_and_column(tmp_path: Path, cell: str,
                                              fragments: list[str]) -> None:
    lines = dataset_csv_bytes(dataset()).decode().splitlines()
    cells = lines[11].split(",")
    cells[2] = cell
    lines[11] = ",".join(cells)
    p = tmp_path / "ds01.csv"
    p.write_text("\n".join(lines) + "\n")
    assert parse_csv_fast(p, 7) is None
    with pytest.raises(CampaignError) as info:
        read_dataset_csv(p, str(p), "rate", RATE)
    for f in [str(p), *fragments]:
        assert f in str(info.value), (f, str(info.value))


def test_missing_field_and_nan_after_blank_lines(tmp_path: Path) -> None:
    lines = dataset_csv_bytes(dataset()).decode().splitlines()
    lines.insert(3, "")  # file lines shift: the error must name the real line
    c = lines[30].split(",")
    c[5] = "nan"
    lines[30] = ",".join(c)
    p = tmp_path / "ds01.csv"
    p.write_text("\n".join(lines) + "\n")
    assert parse_csv_fast(p, 7) is not None  # nan is a number: the finite check names it
    with pytest.raises(CampaignError, match=r"line 31 column ay: nan is not finite"):
        read_dataset_csv(p, str(p), "rate", RATE)
    lines[40] = lines[40].rsplit(",", 1)[0]
    p.write_text("\n".join(lines) + "\n")
    assert parse_csv_fast(p, 7) is None
    with pytest.raises(CampaignError, match=r"line 41: 6 values, expected 7 .*missing"):
        read_dataset_csv(p, str(p), "rate", RATE)


def test_header_only_file_has_no_samples(tmp_path: Path) -> None:
    p = tmp_path / "ds01.csv"
    p.write_text(HEADER + "\n")
    assert parse_csv_fast(p, 7) is None
    with pytest.raises(CampaignError, match="no samples after the header"):
        read_dataset_csv(p, str(p), "rate", RATE)
