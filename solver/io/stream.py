"""A campaign directory whose datasets are read when a solve visits them (issue 15).

:func:`open_campaign` validates campaign.json (and that every listed file stays inside the
directory) but reads no dataset; its ``datasets`` is a :class:`StreamedDatasets`, a
sequence that reads dataset ``i`` from its file (CSV, or the ``.npy`` copy while the CSV's
sha256 still matches) each time it is indexed, with the same checks and error messages as
:func:`solver.io.campaign.read_campaign`.  A solve visits each dataset once per pass, so it
holds one dataset at a time (per worker process, :mod:`solver.io.workers`).

``spill_dir``: after a dataset's first (checked) read, its samples are kept there as a
plain ``.npy`` so later passes read 7 float64 columns instead of parsing CSV text or
hashing the binary copy again.  The directory is the caller's (e.g. a temporary directory
removed after the solve); each spill file is written beside its final name and renamed, so
a reader never sees half of one.  :meth:`StreamedDatasets.first_read` is that first read:
it gives the sha256 of the bytes it parsed, so the files are never read a second time for
their digests.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from solver.campaign import Campaign, Dataset, LazyDatasets
from solver.io.campaign_directory import DatasetEntry, open_directory, read_dataset


class StreamedDatasets(LazyDatasets):
    """The datasets of a campaign directory, each read when indexed (never kept)."""

    def __init__(self, root: Path, entries: Sequence[DatasetEntry], sample_kind: str,
                 rate_hz: float, spill_dir: str | os.PathLike[str] | None = None):
        self.root = Path(root)
        self.entries: tuple[DatasetEntry, ...] = tuple(entries)
        self.sample_kind, self.rate_hz = sample_kind, float(rate_hz)
        self.spill_dir = None if spill_dir is None else Path(spill_dir)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(e.file for e in self.entries)

    @property
    def plates(self) -> tuple[str, ...]:
        return tuple(e.plate for e in self.entries)

    def _spill_path(self, i: int) -> Path | None:
        return None if self.spill_dir is None else self.spill_dir / f"{i:05d}.npy"

    def first_read(self, i: int) -> str:
        """Read dataset ``i`` from its file (checked) and spill it; the sha256 of the
        dataset file's bytes."""
        return self._read(i)[1]

    def _read(self, i: int) -> tuple[Dataset, str]:
        ds, sha = read_dataset(self.root, self.entries[i], self.sample_kind, self.rate_hz)
        spill = self._spill_path(i)
        if spill is not None:
            cols = [ds.gyro, ds.accel] + ([] if ds.temperature is None else
                                          [ds.temperature[:, None]])
            tmp = spill.with_name(f".{spill.name}.{os.getpid()}.tmp")
            with tmp.open("wb") as fh:
                np.save(fh, np.hstack(cols), allow_pickle=False)
            os.replace(tmp, spill)
        return ds, sha

    def _load(self, i: int) -> Dataset:
        spill = self._spill_path(i)
        if spill is not None and spill.exists():
            e = self.entries[i]
            data = np.load(spill, allow_pickle=False)
            return Dataset(e.file, e.plate, self.sample_kind, self.rate_hz, data[:, 0:3],
                           data[:, 3:6], data[:, 6] if data.shape[1] > 6 else None)
        return self._read(i)[0]


def first_read(datasets: StreamedDatasets, index: int) -> str:
    """:meth:`StreamedDatasets.first_read` as a function a worker process can be given."""
    return datasets.first_read(index)


def open_campaign(directory: str | os.PathLike[str],
                  spill_dir: str | os.PathLike[str] | None = None) -> Campaign:
    """The campaign of ``directory`` with :class:`StreamedDatasets` (see the module doc)."""
    d = open_directory(directory)
    return d.header.campaign(StreamedDatasets(d.root, d.entries, d.header.sample_kind,
                                              d.header.sample_rate_hz, spill_dir))
