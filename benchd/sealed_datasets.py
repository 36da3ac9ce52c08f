"""The datasets of a daemon solve, read from their sealed sample files when the solve visits
them (issue 15: a solve holds one dataset at a time, at any rate and any number of datasets).

The solve job checks every file's sha256 first (streamed, nothing kept), then hands the
solver this sequence: indexing it reads that one file again.  Sealed files never change
(the seal check at start-up and every read path verify them), so the later passes read what
was checked.  ``names`` and ``plates`` answer without reading a file (solver.dataset_terms).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from solver.campaign import Dataset, LazyDatasets


class SealedDatasets(LazyDatasets):
    def __init__(self, entries: Sequence[Mapping[str, Any]]) -> None:
        self.entries = tuple(dict(e) for e in entries)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(str(e["file"]) for e in self.entries)

    @property
    def plates(self) -> tuple[str, ...]:
        return tuple(str(e["plate"]) for e in self.entries)

    def _load(self, i: int) -> Dataset:
        from benchd.samplefile import read_samples, to_dataset

        d = self.entries[i]
        return to_dataset(read_samples(d["path"]), d["file"], d["plate"])
