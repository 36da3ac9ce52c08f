"""What the bench's actions raise, besides the protocol's ``NotAllowed`` and the storage
errors; :mod:`benchd.app` maps each to its HTTP status."""

from __future__ import annotations

from typing import Any

from benchd.errors import BenchdError


class RecordingError(BenchdError):
    """The sample file cannot be created or written (disk full); the API answers 507."""


class StorageUnavailable(BenchdError):
    """A storage write the protocol decided could not be made within its retry budget
    (database full, locked too long, deleted); the API answers 507 (full) or 503."""

    def __init__(self, message: str, error_kind: str) -> None:
        super().__init__(message)
        self.error_kind = error_kind


class BenchLocked(BenchdError):
    """The bench lock is held by a storage write that is being retried; an action waits
    for it a few seconds at most, then gets 503 (nothing changed)."""


class BenchBusy(BenchdError):
    """Another dataset is active on this bench (the API answers 409)."""

    def __init__(self, message: str, **info: Any) -> None:
        super().__init__(message)
        self.info = info
