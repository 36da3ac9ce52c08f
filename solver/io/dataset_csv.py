"""Dataset CSV files of a campaign directory: strict parsing of the bytes read, and writing.

A dataset file has the header ``t,gx,gy,gz,ax,ay,az`` (optionally a last column ``temp_c``,
the IMU temperature in deg C), one sample per line, t in s from the dataset start, uniform
at the campaign's rate (:data:`TIME_TOLERANCE`).  The file is read once, as bytes: the
caller hashes the same bytes that are parsed (:func:`read_dataset_csv_bytes`), and every
error names the file, the line and the column from those bytes.
"""

from __future__ import annotations

import io
import warnings
from pathlib import Path

import numpy as np

from solver.campaign import Dataset
from solver.io.campaign_header import CAMPAIGN_FILE
from solver.io.fields import CampaignError

COLUMNS = ("t", "gx", "gy", "gz", "ax", "ay", "az")
HEADER = ",".join(COLUMNS)
TEMP_COLUMN = "temp_c"  # optional 8th column (extension): IMU temperature in deg C
MIN_DURATION_S = 10.0
# Allowed deviation of a time stamp from the uniform grid, as a fraction of h.  1% admits
# float32 time stamps up to ~1 min at 2 kHz; over N samples it pins the rate to ~0.01/N.
TIME_TOLERANCE = 0.01


def _text(raw: bytes, errors: str = "strict") -> io.TextIOWrapper:
    """The bytes as the text file they were read from (universal newlines, UTF-8)."""
    return io.TextIOWrapper(io.BytesIO(raw), encoding="utf-8", errors=errors)


def read_file_bytes(path: Path, label: str) -> bytes:
    """A listed dataset file's bytes, read once; the errors name the file."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
    except OSError as err:
        raise CampaignError(f"{label}: cannot read: {err}") from None


def _line_of_row(raw: bytes, row: int) -> int:
    """1-based file line of data row ``row`` (0-based, blank lines skipped as loadtxt does)."""
    with _text(raw, "replace") as fh:
        next(fh, None)
        k = -1
        for lineno, line in enumerate(fh, start=2):
            if line.strip():
                k += 1
                if k == row:
                    return lineno
    return row + 2


def _diagnose_rows(raw: bytes, label: str, columns: tuple[str, ...] = COLUMNS
                   ) -> CampaignError:
    """Slow scan, used only after the fast parser failed, to name the first bad line."""
    header = ",".join(columns)
    with _text(raw, "replace") as fh:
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


def parse_csv_fast(source: Path | bytes, ncols: int) -> np.ndarray | None:
    """The data rows of a CSV file or its bytes (header skipped) as an (N, ncols) float64
    array, parsed by pyarrow's C++ reader: multithreaded, correctly rounded (so bit-exact
    with the writer's repr), ~4x numpy.loadtxt per core (bench/solver_bench.py prints both).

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
            pa.BufferReader(source) if isinstance(source, bytes) else source,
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


def read_dataset_csv(path: Path, label: str, sample_kind: str, rate_hz: float) -> np.ndarray:
    """Read, parse and check one dataset file (:func:`read_dataset_csv_bytes`)."""
    return read_dataset_csv_bytes(read_file_bytes(path, label), label, sample_kind, rate_hz)


def read_dataset_csv_bytes(raw: bytes, label: str, sample_kind: str, rate_hz: float) -> np.ndarray:
    """Parse and check the bytes of one dataset file; returns the (N, 7) array including t,
    or (N, 8) when the file has the optional ``temp_c`` column."""
    try:
        with _text(raw) as fh:
            first = fh.readline()
    except UnicodeDecodeError as err:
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
    data = parse_csv_fast(raw, len(columns))
    if data is None:  # not plain good CSV (or no pyarrow): numpy's parser, then the diagnosis
        try:
            with warnings.catch_warnings(), _text(raw) as fh:
                warnings.simplefilter("ignore", UserWarning)  # "input contained no data": below
                data = np.loadtxt(fh, delimiter=",", skiprows=1, comments=None, ndmin=2,
                                  dtype=np.float64)
        except ValueError:
            raise _diagnose_rows(raw, label, columns) from None
    if data.shape[0] == 0:
        raise CampaignError(f"{label}: no samples after the header")
    if data.shape[1] != len(columns):
        raise _diagnose_rows(raw, label, columns)
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise CampaignError(f"{label} line {_line_of_row(raw, int(r))} column {columns[c]}: "
                            f"{float(data[r, c])!r} is not finite (NaN and inf are not allowed)")
    check_time(data[:, 0], raw, label, sample_kind, rate_hz)
    return data


def check_time(t: np.ndarray, raw: bytes, label: str, sample_kind: str, rate_hz: float) -> None:
    """The t column: strictly increasing, on the uniform grid of the campaign's rate from
    its first t (h for the increment kind, 0 for rates), lasting MIN_DURATION_S.  ``raw``:
    the CSV's bytes, for the line of a bad row."""
    h = 1.0 / rate_hz
    tol = TIME_TOLERANCE * h
    n = t.shape[0]
    if n > 1:
        d = np.diff(t)
        if np.any(d <= 0.0):
            r = int(np.argmax(d <= 0.0)) + 1
            raise CampaignError(f"{label} line {_line_of_row(raw, r)} column t: t = {t[r]!r} "
                                f"does not increase (previous t = {t[r - 1]!r}); time must be "
                                "strictly increasing")
    t0 = h if sample_kind == "increment" else 0.0
    if abs(t[0] - t0) > tol:
        why = ("increment kind: row j integrates over (j h, (j+1) h] and carries t = (j+1) h"
               if sample_kind == "increment" else "rate kind: the first sample is at t = 0")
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
            f"{label} line {_line_of_row(raw, r)} column t: t = {t[r]!r} is off the uniform "
            f"grid t = {t0 + r * h!r} by {dev[r]:.3g} s (allowed {tol:.3g} s = "
            f"{TIME_TOLERANCE} h); time must be uniform"
        )
    duration = (n if sample_kind == "increment" else n - 1) * h
    if duration < MIN_DURATION_S:
        raise CampaignError(f"{label}: dataset lasts {duration:.6g} s, at least "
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
