"""Append-only raw sample files, one per dataset: crash-safe while recording, checksummed when
sealed, exported to the campaign CSV and to :class:`solver.campaign.Dataset`.

File layout (``benchd-samples/1``)::

    8 bytes   magic  b"BENCHSMP"
    4 bytes   uint32 little-endian: length L of the JSON header
    L bytes   JSON header (utf-8): format, dtype (numpy descr), itemsize, sample_kind,
              sample_rate_hz and whatever the daemon adds (dataset id, plate, ...)
    N * itemsize bytes   fixed-size records of the dtype (normally drivers.frames.SAMPLE_DTYPE)

Records go straight to the kernel with ``os.write`` (no user-space buffer), so every record
written before a ``kill -9`` of the daemon is in the file; the file is fsync'd every
``fsync_interval_s`` (power loss) and when sealed.  A record cut short by a crash (or a disk
full) is ignored by the reader and reported as ``torn_bytes``; :func:`recover` cuts it off.
The sha256 of a sealed file covers every byte of it (header and records).

Times in the exported CSV follow :mod:`solver.campaign` (t from the dataset start, uniform:
rate kind t = j h, increment kind t = (j + 1) h), so the daemon and offline ``benchd solve``
read the same numbers.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.format import descr_to_dtype, dtype_to_descr

from benchd.errors import BenchdError
from drivers.frames import SAMPLE_DTYPE
from solver.campaign import SAMPLE_KINDS, Dataset
from solver.io.files import fsync_dir

MAGIC = b"BENCHSMP"
FORMAT = "benchd-samples/1"
_LEN = struct.Struct("<I")
MAX_HEADER = 1 << 20


class SampleFileError(BenchdError, ValueError):
    """A sample file that cannot be read or written; the message names the file."""


def _tuplify(descr: Any) -> Any:
    """JSON turns the descr's tuples into lists; numpy wants tuples back (shapes too)."""
    if isinstance(descr, list) and descr and all(isinstance(x, list) for x in descr):
        out = []
        for entry in descr:
            name, sub, *shape = entry
            sub = _tuplify(sub) if isinstance(sub, list) else sub
            out.append((name, sub, tuple(shape[0])) if shape else (name, sub))
        return out
    return descr


def _header_bytes(meta: Mapping[str, Any], dtype: np.dtype) -> bytes:
    doc = dict(meta)
    doc.update(format=FORMAT, dtype=dtype_to_descr(dtype), itemsize=dtype.itemsize)
    body = json.dumps(doc, allow_nan=False, sort_keys=True).encode("utf-8")
    return MAGIC + _LEN.pack(len(body)) + body


@dataclass(frozen=True)
class SealInfo:
    path: str
    n_samples: int
    sha256: str
    size: int


class SampleWriter:
    """Appends records to a new sample file.  One writer thread per file (not thread-safe).

    ``meta`` must hold ``sample_kind`` and ``sample_rate_hz``; it goes into the header.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        meta: Mapping[str, Any],
        dtype: np.dtype = SAMPLE_DTYPE,
        fsync_interval_s: float = 1.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.path = Path(path)
        sample_kind = meta.get("sample_kind")
        if sample_kind not in SAMPLE_KINDS:
            raise SampleFileError(
                f"{self.path}: meta.sample_kind must be one of {SAMPLE_KINDS}, got {sample_kind!r}"
            )
        rate = meta.get("sample_rate_hz")
        if not isinstance(rate, (int, float)) or not rate > 0:
            raise SampleFileError(f"{self.path}: meta.sample_rate_hz must be > 0, got {rate!r}")
        self.dtype = np.dtype(dtype)
        self.n_samples = 0
        self._clock = clock
        self._interval = float(fsync_interval_s)
        self._hash = hashlib.sha256()
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            # O_EXCL: a dataset's file is never overwritten.
            self._fd: int | None = os.open(
                self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_APPEND, 0o644
            )
        except FileExistsError:
            raise SampleFileError(f"{self.path}: sample file already exists") from None
        self._size = 0
        self._write(_header_bytes(meta, self.dtype))
        os.fsync(self._fd)
        fsync_dir(self.path.parent)
        self._last_sync = clock()

    @property
    def closed(self) -> bool:
        return self._fd is None

    def _write(self, data: bytes | memoryview) -> None:
        """Write all of ``data`` or nothing: on an error (disk full, file size limit) the
        part already written is cut off again, so the file holds whole records only and the
        running checksum covers exactly the file."""
        assert self._fd is not None
        view = memoryview(data)
        start = self._size
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._size += n
        except OSError:
            os.ftruncate(self._fd, start)
            self._size = start
            raise
        self._hash.update(data)

    def append(self, records: np.ndarray) -> None:
        """Append a batch of records (one ``os.write``); fsync if the interval has passed."""
        if self._fd is None:
            raise SampleFileError(f"{self.path}: writer is closed")
        if records.dtype != self.dtype:
            raise SampleFileError(
                f"{self.path}: records have dtype {records.dtype}, the file holds {self.dtype}"
            )
        if records.size == 0:
            return
        self._write(np.ascontiguousarray(records).tobytes())
        self.n_samples += int(records.size)
        now = self._clock()
        if now - self._last_sync >= self._interval:
            self.sync()

    def sync(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            self._last_sync = self._clock()

    def seal(self) -> SealInfo:
        """fsync, close and return the checksum of the whole file."""
        if self._fd is None:
            raise SampleFileError(f"{self.path}: writer is already closed")
        os.fsync(self._fd)
        os.close(self._fd)
        self._fd = None
        return SealInfo(str(self.path), self.n_samples, self._hash.hexdigest(), self._size)

    close = seal

    def __enter__(self) -> SampleWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            self.seal()


@dataclass(frozen=True)
class SampleFile:
    """What a sample file holds; ``torn_bytes`` > 0 means the last record was cut short."""

    path: str
    meta: dict[str, Any]
    records: np.ndarray
    header_size: int
    torn_bytes: int

    @property
    def sample_kind(self) -> str:
        return str(self.meta["sample_kind"])

    @property
    def rate_hz(self) -> float:
        return float(self.meta["sample_rate_hz"])


def _parse_header(path: Path, head: bytes) -> tuple[dict[str, Any], np.dtype, int]:
    if len(head) < 12 or head[:8] != MAGIC:
        raise SampleFileError(f"{path}: not a benchd sample file (bad magic)")
    (n,) = _LEN.unpack(head[8:12])
    if n > MAX_HEADER or len(head) < 12 + n:
        raise SampleFileError(f"{path}: header length {n} is truncated or too large")
    try:
        meta = json.loads(head[12 : 12 + n].decode("utf-8"))
        dtype = descr_to_dtype(_tuplify(meta["dtype"]))
    except (ValueError, KeyError, TypeError) as err:
        raise SampleFileError(f"{path}: unreadable header: {err}") from None
    if meta.get("format") != FORMAT or dtype.itemsize != meta.get("itemsize"):
        raise SampleFileError(f"{path}: header format must be {FORMAT!r} with a matching itemsize")
    return meta, dtype, 12 + n


def read_samples(path: str | os.PathLike[str]) -> SampleFile:
    """Read every complete record; a torn tail is ignored and reported."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise SampleFileError(f"{p}: sample file not found") from None
    meta, dtype, hsize = _parse_header(p, data[: 12 + MAX_HEADER])
    body = len(data) - hsize
    n = body // dtype.itemsize
    # bytearray: a writable copy that keeps every byte (a structured .copy() may not copy
    # the padding between fields).
    records = np.frombuffer(bytearray(data[hsize : hsize + n * dtype.itemsize]), dtype=dtype)
    return SampleFile(str(p), meta, records, hsize, body - n * dtype.itemsize)


def file_sha256(path: str | os.PathLike[str]) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class RecoverInfo:
    n_samples: int
    torn_bytes: int
    sha256: str


def recover(path: str | os.PathLike[str]) -> RecoverInfo:
    """After a crash: cut a torn last record off (so the file is whole records), fsync and
    return what the file holds.  Fully written records are kept untouched."""
    sf = read_samples(path)
    if sf.torn_bytes:
        with open(path, "r+b") as fh:
            fh.truncate(sf.header_size + sf.records.size * sf.records.dtype.itemsize)
            fh.flush()
            os.fsync(fh.fileno())
    return RecoverInfo(int(sf.records.size), sf.torn_bytes, file_sha256(path))


def to_dataset(sf: SampleFile, name: str, plate: str) -> Dataset:
    """A solver dataset of the file's records (device counter must have no gaps)."""
    rec = sf.records
    if rec.size == 0:
        raise SampleFileError(f"{sf.path}: no samples")
    if "seq" in (rec.dtype.names or ()) and rec.size > 1:
        steps = np.diff(rec["seq"])
        if np.any(steps != 1):
            k = int(np.argmax(steps != 1))
            raise SampleFileError(
                f"{sf.path}: device counter jumps from {rec['seq'][k]} to {rec['seq'][k + 1]} "
                "(sample gap); the campaign format needs uniformly spaced samples"
            )
    temp = None
    if "temperature" in (rec.dtype.names or ()):
        tc = np.asarray(rec["temperature"], dtype=float)
        if np.all(np.isfinite(tc)):  # kept (campaign CSV column temp_c) when every sample has it
            temp = tc
    return Dataset(name, plate, sf.sample_kind, sf.rate_hz, rec["gyro"], rec["accel"], temp)


def to_csv_bytes(sf: SampleFile, name: str = "dataset", plate: str = "") -> bytes:
    """The campaign CSV (``t,gx,gy,gz,ax,ay,az[,temp_c]``) of the file, as
    solver.io.campaign writes."""
    from solver.io.campaign import dataset_csv_bytes

    return dataset_csv_bytes(to_dataset(sf, name, plate))


def records_from_dataset(ds: Dataset, t0: float = 0.0) -> np.ndarray:
    """SAMPLE_DTYPE records of an imported dataset (seq from 0, device time per the kind)."""
    rec = np.zeros(ds.n, SAMPLE_DTYPE)
    rec["seq"] = np.arange(ds.n)
    rec["t_device"] = t0 + ds.times()
    rec["t_host"] = np.nan
    rec["gyro"] = ds.gyro
    rec["accel"] = ds.accel
    rec["temperature"] = np.nan if ds.temperature is None else ds.temperature
    rec["temperature_accel"] = np.nan
    rec["valid"] = True
    return rec


# --- bounded-memory reading: verification and streaming (exports, downloads) -------------

CHUNK_RECORDS = 1 << 15  # 32768 records (~3 MiB) per read


@dataclass(frozen=True)
class VerifiedFile:
    """A sealed sample file checked against its stored sha256, read in bounded memory."""

    path: str
    meta: dict[str, Any]
    dtype: np.dtype
    header_size: int
    n_samples: int
    has_temperature: bool = False  # every record has a finite temperature (CSV temp_c)

    @property
    def sample_kind(self) -> str:
        return str(self.meta["sample_kind"])

    @property
    def rate_hz(self) -> float:
        return float(self.meta["sample_rate_hz"])

    def chunks(self, size: int = CHUNK_RECORDS) -> Any:
        """Yield (index of the first record, records) in chunks of ``size`` records."""
        with open(self.path, "rb") as fh:
            fh.seek(self.header_size)
            j = 0
            while j < self.n_samples:
                k = min(size, self.n_samples - j)
                buf = fh.read(k * self.dtype.itemsize)
                if len(buf) != k * self.dtype.itemsize:
                    raise SampleFileError(f"{self.path}: shorter than when it was verified")
                yield j, np.frombuffer(buf, dtype=self.dtype)
                j += k


def verify_sealed_file(
    path: str | os.PathLike[str], checksum: str | None, *, contiguous: bool = True
) -> VerifiedFile:
    """Check a sealed file against its stored sha256 (and, for ``contiguous``, that the
    device counter has no gaps and the samples are finite, as the campaign format needs),
    reading it in chunks: memory stays bounded whatever the file's size.  Raises
    :class:`SampleFileError` naming the file and what is wrong."""
    p = Path(path)
    if checksum is None:
        raise SampleFileError(f"{p}: the dataset is not sealed (no stored sha256)")
    try:
        fh = open(p, "rb")
    except FileNotFoundError:
        raise SampleFileError(f"{p}: sample file not found") from None
    with fh:
        head = fh.read(12 + MAX_HEADER)
        meta, dtype, hsize = _parse_header(p, head)
        h = hashlib.sha256(head[:hsize])
        fh.seek(hsize)
        size = hsize
        prev: int | None = None
        names = dtype.names or ()
        step = CHUNK_RECORDS * dtype.itemsize
        tail = b""
        temp_ok = "temperature" in names
        while True:
            buf = fh.read(step)
            if not buf:
                break
            h.update(buf)
            size += len(buf)
            data = tail + buf
            m = len(data) // dtype.itemsize
            tail = data[m * dtype.itemsize:]
            rec = np.frombuffer(data[: m * dtype.itemsize], dtype=dtype)
            if contiguous and rec.size:
                if "seq" in names:
                    seq = rec["seq"].astype(np.int64)
                    steps = np.diff(seq, prepend=seq[0] - 1 if prev is None else prev)
                    if np.any(steps != 1):
                        i = int(np.argmax(steps != 1))
                        before = prev if i == 0 else int(seq[i - 1])
                        raise SampleFileError(
                            f"{p}: device counter jumps from {before} to {int(seq[i])} "
                            "(sample gap); the campaign format needs uniformly spaced samples")
                    prev = int(seq[-1])
                for col in ("gyro", "accel"):
                    if col in names and not np.all(np.isfinite(rec[col])):
                        raise SampleFileError(f"{p}: non-finite {col} samples")
            if temp_ok and rec.size:
                temp_ok = bool(np.all(np.isfinite(np.asarray(rec["temperature"], float))))
    if h.hexdigest() != checksum:
        raise SampleFileError(
            f"{p}: does not match its stored sha256 {checksum} (the sealed file was changed)")
    body = size - hsize
    n = body // dtype.itemsize
    return VerifiedFile(str(p), meta, dtype, hsize, n, bool(temp_ok and n > 0))


def csv_chunks(vf: VerifiedFile, size: int = 4096) -> Any:
    """The campaign CSV of a verified file, chunk by chunk: the very bytes of
    :func:`to_csv_bytes` (same times, same ``repr`` of every float), in bounded memory:
    small chunks (4096 rows, ~0.5 MB of text) so that no thread holds the GIL for long."""
    from solver.io.campaign import HEADER, TEMP_COLUMN

    yield (HEADER + (f",{TEMP_COLUMN}" if vf.has_temperature else "") + "\n").encode("ascii")
    for j, rec in vf.chunks(size):
        cols = [_times(vf, j, rec.size), rec["gyro"], rec["accel"]]
        if vf.has_temperature:
            cols.append(np.asarray(rec["temperature"], float))
        rows = np.column_stack(cols).tolist()
        yield ("\n".join(",".join(map(repr, r)) for r in rows) + "\n").encode("ascii")


def _times(vf: VerifiedFile, j: int, n: int) -> np.ndarray:
    """The CSV's ``t`` of records j..j+n (as :meth:`solver.campaign.Dataset.times`)."""
    t = np.arange(j, j + n, dtype=float)
    dt = 1.0 / vf.rate_hz
    return (t + 1.0) * dt if vf.sample_kind == "increment" else t * dt


def npy_chunks(vf: VerifiedFile, size: int = CHUNK_RECORDS) -> Any:
    """The ``.npy`` binary copy of the CSV (:func:`solver.io.campaign.dataset_npy_bytes`'s
    bytes: a 1-D structured float64 array, one field per CSV column), chunk by chunk."""
    from numpy.lib import format as npformat

    from solver.io.campaign import COLUMNS, TEMP_COLUMN

    columns = (*COLUMNS, TEMP_COLUMN) if vf.has_temperature else COLUMNS
    dtype = np.dtype([(c, "<f8") for c in columns])
    head = npformat.header_data_from_array_1_0(np.empty(0, dtype))
    head["shape"] = (vf.n_samples,)
    buf = io.BytesIO()
    npformat.write_array_header_1_0(buf, head)
    yield buf.getvalue()
    for j, rec in vf.chunks(size):
        arr = np.empty(rec.size, dtype)
        arr["t"] = _times(vf, j, rec.size)
        for k, c in enumerate(COLUMNS[1:4]):
            arr[c] = rec["gyro"][:, k]
        for k, c in enumerate(COLUMNS[4:7]):
            arr[c] = rec["accel"][:, k]
        if vf.has_temperature:
            arr[TEMP_COLUMN] = rec["temperature"]
        yield arr.tobytes()
