"""Errors of the stores (the API maps them: NotFound 404, InvalidInput 422, StateConflict
409, DatabaseGone 503) and the kind of a database driver error."""

from __future__ import annotations

from typing import Any

from benchd.errors import BenchdError


class StorageError(BenchdError):
    """Base of storage errors."""


class NotFound(StorageError, LookupError):
    def __init__(self, what: str, ident: Any) -> None:
        self.what, self.ident = what, ident
        super().__init__(f"{what} {ident} not found")


class InvalidInput(StorageError, ValueError):
    """A bad input field; the message names it and what is allowed."""


class StateConflict(StorageError):
    """The change does not fit the stored state."""


class NotYourBench(StateConflict):
    """A change of a dataset recorded by another bench (another daemon owns it)."""


class DatabaseGone(StorageError):
    """The SQLite database file was deleted or replaced under the running daemon; writes
    are refused (they would vanish at restart) until the daemon is restarted (503)."""


def db_error_kind(err: BaseException) -> str:
    """``full`` (disk or database full), ``locked`` (another writer holds the lock), or
    ``other`` (I/O error, connection lost...), from a driver error's message."""
    msg = str(getattr(err, "orig", None) or err).lower()
    if "disk is full" in msg or "no space" in msg or "file too large" in msg:
        return "full"
    if "locked" in msg or "busy" in msg:
        return "locked"
    return "other"
