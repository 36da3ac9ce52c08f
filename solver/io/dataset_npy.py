"""Binary copies of dataset CSVs (``dsNN.npy``): a 1-D structured array, one little-endian
float64 field per CSV column, values bit-identical to the CSV's.

campaign.json lists a copy as its dataset's ``binary`` {file, sha256, csv_sha256}; it is
read instead of the CSV only while the CSV still has ``csv_sha256``
(:func:`solver.io.campaign_directory.read_dataset`).
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from solver.campaign import Dataset
from solver.io.campaign_header import CAMPAIGN_FILE
from solver.io.dataset_csv import COLUMNS, TEMP_COLUMN
from solver.io.fields import CampaignError

BINARY_SUFFIX = ".npy"


def binary_file_name(csv_name: str) -> str:
    """``ds01.csv`` -> ``ds01.npy`` (dataset file names always end with ``.csv``)."""
    return csv_name[: -len(".csv")] + BINARY_SUFFIX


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
    """The array of a dataset's ``.npy`` file (:func:`parse_dataset_npy`)."""
    try:
        with path.open("rb") as fh:
            arr = np.lib.format.read_array(fh, allow_pickle=False)
    except FileNotFoundError:
        raise CampaignError(f"{label}: file not found (listed in {CAMPAIGN_FILE})") from None
    except (OSError, ValueError) as err:
        raise CampaignError(f"{label}: not a readable .npy file: {err}") from None
    return _columns(arr, label, columns)


def parse_dataset_npy(blob: bytes, label: str, columns: tuple[str, ...] | None = None
                      ) -> np.ndarray:
    """The (N, len(columns)) float64 array of the bytes of a dataset's ``.npy`` (no checks
    of the values: the caller runs the same checks as for the CSV).  ``columns`` None: the
    CSV's columns, with or without ``temp_c``."""
    try:
        arr = np.lib.format.read_array(io.BytesIO(blob), allow_pickle=False)
    except ValueError as err:
        raise CampaignError(f"{label}: not a readable .npy file: {err}") from None
    return _columns(arr, label, columns)


def _columns(arr: np.ndarray, label: str, columns: tuple[str, ...] | None) -> np.ndarray:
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
