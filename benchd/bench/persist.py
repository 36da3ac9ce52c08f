"""Storage of what the recorder decided: retried writes and final states stored later.

The recorder hands its outcomes here (a transition, a seal, a final state it could not
store); nothing here knows a dataset's protocol or sample file.  A write the protocol has
already decided is retried while the database is locked by another process (up to
``store_retry_s``; a full disk gets a couple of seconds), then :class:`StorageUnavailable`:
the recorder ends the dataset and hands its final state over as :class:`Deferred`, stored
as soon as the database accepts writes again (:meth:`Persistence.sync_due`, called by the
recorder's thread when idle, without the bench lock).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from benchd.bench.errors import StorageUnavailable
from benchd.bench.handoff import Deferred, Publisher
from benchd.protocol import Transition
from benchd.settings import Settings
from benchd.storage import DatabaseGone, StateConflict, Storage, db_error_kind


class Persistence:
    def __init__(self, settings: Settings, storage: Storage, publisher: Publisher,
                 stop: threading.Event) -> None:
        self.settings = settings
        self.storage = storage
        self.errors = 0  # failed storage writes (each retry counts)
        self.failure = ""  # a decided outcome that is not stored yet, in words
        self._publisher = publisher
        self._stop = stop
        # Final states decided while the database could not be written, by dataset id.
        self._unsynced: dict[int, Deferred] = {}
        self._next_sync = 0.0

    # --- outcomes -------------------------------------------------------------------------
    def transition(self, dataset_id: int, tr: Transition, counts: dict[str, int]) -> None:
        self.store(self.storage.record_transition, dataset_id, tr, counts=counts)

    def seal(self, dataset_id: int, sha256: str, n_samples: int, tr: Transition,
             counts: dict[str, int]) -> None:
        self.store(self.storage.seal_dataset, dataset_id, sha256, n_samples,
                   transition=tr, counts=counts)

    def defer(self, dataset_id: int, outcome: Deferred) -> None:
        """A final state to store once the database accepts writes again."""
        self.failure = f"dataset {dataset_id} ended but is not stored yet: {outcome.error}"
        self._unsynced[dataset_id] = outcome
        self._publisher.device(self.failure)

    def pending(self, dataset_id: int) -> Deferred | None:
        """The final state decided for ``dataset_id`` and not stored yet, if any."""
        return self._unsynced.get(dataset_id)

    # --- retrying -------------------------------------------------------------------------
    def store(self, fn: Callable[..., Any], *args: Any, **kw: Any) -> Any:
        """A storage write the protocol has already decided.  Retried while the database is
        locked by another process (up to ``store_retry_s``) so memory and storage agree;
        a full disk gets a couple of seconds; then StorageUnavailable.  Never waits forever
        under the bench lock; the acquisition thread is not involved and keeps filling the
        ring meanwhile."""
        from sqlalchemy.exc import OperationalError

        deadline: float | None = None
        while True:
            try:
                return fn(*args, **kw)
            except DatabaseGone as err:
                self.errors += 1
                raise StorageUnavailable(str(err), "gone") from None
            except StateConflict as err:
                # The stored state is not the one memory holds (a transition was lost):
                # never kill the recorder over it; the outcome is settled from what is stored.
                self.errors += 1
                raise StorageUnavailable(f"storage out of step: {err}", "conflict") from None
            except OperationalError as err:
                self.errors += 1
                error_kind = db_error_kind(err)
                detail = str(err.orig or err)[:200]
                now = time.monotonic()
                if deadline is None:
                    budget = self.settings.store_retry_s
                    deadline = now + (budget if error_kind == "locked" else min(budget, 2.0))
                self._publisher.device(f"database write failed, retrying: {detail}")
                if now >= deadline or self._stop.wait(0.5):
                    raise StorageUnavailable(
                        f"cannot store to the database ({detail})", error_kind) from None

    def sync_due(self) -> None:
        """Try the deferred final states again, every 2 s at most."""
        if self._unsynced and time.monotonic() >= self._next_sync:
            self._next_sync = time.monotonic() + 2.0
            self.sync()

    def sync(self) -> None:
        """Store the final states decided while the database could not be written."""
        from sqlalchemy.exc import OperationalError

        for did, pending in list(self._unsynced.items()):
            try:
                self.storage.settle_dataset(did, **pending.settle_args())
            except (OperationalError, DatabaseGone):
                return  # still full or locked: try again later
            del self._unsynced[did]
        if not self._unsynced:
            self.failure = ""
