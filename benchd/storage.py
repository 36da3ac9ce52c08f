"""Storage of the bench daemon: a thin façade over one store per resource (benchd/stores/),
SQLAlchemy Core over SQLite (default) or PostgreSQL.

The database (URL, engine, SQLite pragmas, writer lock, the file's identity) is
:class:`benchd.stores.db.Database`; campaigns, datasets with their transitions, solves, the
audit trail and IMUs each have a store there, returning the typed rows of
:mod:`benchd.stores.rows` (frozen pydantic models whose JSON is the API's answer).  This
class composes them for callers that want one object (``storage.campaigns`` etc. are the
stores themselves).  Every public method is one transaction, so the API and the daemon's
threads can call them concurrently.

Errors (:mod:`benchd.stores.errors`, all :class:`benchd.errors.BenchdError`): :class:`NotFound`
(unknown id; the API answers 404), :class:`InvalidInput` (a bad field, named; 422),
:class:`StateConflict` (a change that does not fit the stored state, e.g. a transition whose
``from`` is not the dataset's state; 409), :class:`DatabaseGone` (503).

Public API (ids are integers)::

    Storage(url=None, data_dir="var", bench_id="bench-1")   .url  .dialect  .bench_id  .close()
    create_campaign(spec, actor) -> CampaignDetail   spec = campaign.json fields (no datasets)
    import_campaign(spec, datasets, actor) -> CampaignDetail (sealed datasets, one transaction)
    list_campaigns() -> [CampaignRow]   get_campaign(id) -> CampaignDetail
    create_dataset(campaign_id, plate, actor, sample_path=None) -> DatasetDetail (armed)
    set_sample_path(id, path)
    get_dataset(id) -> DatasetDetail (with_transitions=False: DatasetRow)
    list_datasets(campaign_id=None, states=None) -> [DatasetRow]
    update_dataset_state(id, state, reason="", counts=None, quality=None, actor="daemon")
    record_transition(id, transition, counts=None, quality=None) -> DatasetDetail
    seal_dataset(id, checksum, n_samples, transition=None, counts=None, quality=None)
    create_solve(campaign_id, options, inputs, software_version, actor) -> SolveRow (queued)
    update_solve(id, status=..., progress=..., message=..., result=..., error=...) -> SolveRow
    get_solve(id) / list_solves(campaign_id=None)
    audit(actor, action, target="", detail=None) / list_audit(limit=100) -> [AuditRow]
    list_imus() -> [ImuRow]
    recover_after_crash() -> Recovery(datasets=[...], solves=[...])
    verify_sealed(campaign_id=None) -> [SealedFileCheck(id, ok, problem)]

Benches: every dataset, transition and audit row carries this store's ``bench_id`` (a solve
the bench that submitted it).  Several daemons share one PostgreSQL database, each with its
own bench id: campaigns, solves and results are lab-wide (read and written by any), while a
dataset is changed only by the bench that recorded it (:class:`NotYourBench`, 409) and crash
recovery, path normalization and the seal check at start-up look at this bench's datasets
only.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

from sqlalchemy import Connection
from sqlalchemy.engine import Engine

from benchd.protocol import Transition
from benchd.stores.audit import AuditStore
from benchd.stores.campaigns import (
    MAX_EXTRA_KEYS,
    MAX_KEY_CHARS,
    MAX_SPEC_BYTES,
    MAX_SPEC_DEPTH,
    SPEC_KEYS,
    CampaignStore,
    check_spec_limits,
    validate_spec,
)
from benchd.stores.datasets import DatasetStore
from benchd.stores.db import (
    DEFAULT_BENCH_ID,
    SQLITE_NAME,
    Database,
    normalize_url,
    now_or,
    resolve_url,
)
from benchd.stores.errors import (
    DatabaseGone,
    InvalidInput,
    NotFound,
    NotYourBench,
    StateConflict,
    StorageError,
    db_error_kind,
)
from benchd.stores.imus import ImuStore
from benchd.stores.rows import (
    AuditRow,
    CampaignDetail,
    CampaignRow,
    DatasetDetail,
    DatasetRow,
    ImuRow,
    Recovery,
    SealedFileCheck,
    SolveRow,
)
from benchd.stores.solves import SolveStore

if TYPE_CHECKING:
    from solver.io.campaign_header import CampaignHeader

__all__ = [
    "DEFAULT_BENCH_ID", "MAX_EXTRA_KEYS", "MAX_KEY_CHARS", "MAX_SPEC_BYTES", "MAX_SPEC_DEPTH",
    "SPEC_KEYS", "SQLITE_NAME", "DatabaseGone", "InvalidInput", "NotFound", "NotYourBench",
    "StateConflict", "Storage", "StorageError", "check_spec_limits", "db_error_kind",
    "normalize_url", "resolve_url",
]


class Storage:
    def __init__(
        self, url: str | None = None, data_dir: str | os.PathLike[str] = "var", echo: bool = False,
        busy_timeout_s: float = 30.0, bench_id: str = DEFAULT_BENCH_ID,
    ) -> None:
        self.db = Database(url, data_dir, echo, busy_timeout_s, bench_id)
        self.audits = AuditStore(self.db)
        self.imus = ImuStore(self.db)
        self.datasets = DatasetStore(self.db, self.audits)
        self.campaigns = CampaignStore(self.db, self.audits, self.imus, self.datasets)
        self.solves = SolveStore(self.db, self.audits, self.campaigns)

    # -- the database ---------------------------------------------------------------------

    @property
    def bench_id(self) -> str:
        return self.db.bench_id

    @property
    def url(self) -> str:
        return self.db.url

    @property
    def dialect(self) -> str:
        return self.db.dialect

    @property
    def data_dir(self) -> Path:
        return self.db.data_dir

    @property
    def engine(self) -> Engine:
        return self.db.engine

    @property
    def schema_action(self) -> str:
        return self.db.schema_action

    def close(self) -> None:
        self.db.close()

    def database_problem(self) -> str:
        return self.db.database_problem()

    @contextmanager
    def _tx(self) -> Iterator[Connection]:
        """One write transaction (for the stores outside benchd/stores: tokens,
        certificates, the solve queue)."""
        with self.db.tx() as conn:
            yield conn

    def _audit(
        self, conn: Connection, actor: str, action: str, target: str, detail: Any, now: float
    ) -> None:
        self.audits.write(conn, actor, action, target, detail, now)

    # -- sample paths ---------------------------------------------------------------------

    def stored_path(self, path: str | os.PathLike[str]) -> str:
        return self.datasets.stored_path(path)

    def resolve_sample_path(self, stored: str | None) -> str | None:
        return self.datasets.resolve_sample_path(stored)

    def normalize_sample_paths(self) -> int:
        return self.datasets.normalize_sample_paths()

    # -- audit and IMUs -------------------------------------------------------------------

    def audit(
        self, actor: str, action: str, target: str = "", detail: Any = None,
        now: float | None = None,
    ) -> None:
        self.audits.record(actor, action, target, detail, now)

    def list_audit(self, limit: int = 100, target: str | None = None) -> list[AuditRow]:
        return self.audits.list(limit, target)

    def list_imus(self) -> list[ImuRow]:
        return self.imus.list()

    # -- campaigns ------------------------------------------------------------------------

    @staticmethod
    def _validate_spec(spec: Mapping[str, Any]) -> tuple[dict[str, Any], CampaignHeader, str]:
        return validate_spec(spec)

    def create_campaign(
        self, spec: Mapping[str, Any], actor: str = "api", now: float | None = None
    ) -> CampaignDetail:
        return self.campaigns.create(spec, actor, now)

    def import_campaign(
        self, spec: Mapping[str, Any], datasets: Iterable[Mapping[str, Any]],
        actor: str = "api", now: float | None = None,
    ) -> CampaignDetail:
        return self.campaigns.import_(spec, datasets, actor, now)

    def get_campaign(self, campaign_id: int) -> CampaignDetail:
        return self.campaigns.get(campaign_id)

    def list_campaigns(self) -> list[CampaignRow]:
        return self.campaigns.list()

    # -- datasets -------------------------------------------------------------------------

    def create_dataset(
        self, campaign_id: int, plate: str, actor: str = "api",
        sample_path: str | None = None, now: float | None = None,
    ) -> DatasetDetail:
        return self.datasets.create(self.campaigns.get(campaign_id), plate, actor,
                                    sample_path, now)

    @overload
    def get_dataset(self, dataset_id: int, with_transitions: Literal[True] = True
                    ) -> DatasetDetail: ...
    @overload
    def get_dataset(self, dataset_id: int, with_transitions: Literal[False]) -> DatasetRow: ...
    @overload
    def get_dataset(self, dataset_id: int, with_transitions: bool) -> DatasetRow: ...

    def get_dataset(self, dataset_id: int, with_transitions: bool = True) -> DatasetRow:
        return self.datasets.get(dataset_id, with_transitions)

    def list_datasets(
        self, campaign_id: int | None = None, states: Iterable[str] | None = None,
        bench_id: str | None = None,
    ) -> list[DatasetRow]:
        return self.datasets.list(campaign_id, states, bench_id)

    def set_sample_path(self, dataset_id: int, path: str, now: float | None = None) -> None:
        self.datasets.set_sample_path(dataset_id, path, now)

    def update_dataset_state(
        self, dataset_id: int, state: str, reason: str = "",
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetDetail:
        return self.datasets.update_state(dataset_id, state, reason, counts, quality, actor,
                                          now)

    def record_transition(
        self, dataset_id: int, transition: Transition | Mapping[str, Any],
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        now: float | None = None,
    ) -> DatasetDetail:
        return self.datasets.record_transition(dataset_id, transition, counts, quality, now)

    def seal_dataset(
        self, dataset_id: int, checksum: str, n_samples: int,
        transition: Transition | Mapping[str, Any] | None = None,
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetDetail:
        return self.datasets.seal(dataset_id, checksum, n_samples, transition, counts,
                                  quality, actor, now)

    def settle_dataset(
        self, dataset_id: int, to_state: str, reason: str, device_t: float | None,
        checksum: str | None, n_samples: int, counts: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetRow:
        return self.datasets.settle(dataset_id, to_state, reason, device_t, checksum,
                                    n_samples, counts, actor, now)

    # -- solves ---------------------------------------------------------------------------

    def create_solve(
        self, campaign_id: int, options: Mapping[str, Any], inputs: Any,
        software_version: str, actor: str = "api", now: float | None = None,
    ) -> SolveRow:
        return self.solves.create(campaign_id, options, inputs, software_version, actor, now)

    def update_solve(
        self, solve_id: int, actor: str = "daemon", now: float | None = None, **fields: Any
    ) -> SolveRow:
        return self.solves.update(solve_id, actor, now, **fields)

    def get_solve(self, solve_id: int) -> SolveRow:
        return self.solves.get(solve_id)

    def list_solves(self, campaign_id: int | None = None) -> list[SolveRow]:
        return self.solves.list(campaign_id)

    # -- start-up -------------------------------------------------------------------------

    def recover_after_crash(self, now: float | None = None, solve_queue: bool = False
                            ) -> Recovery:
        """At startup: every dataset of this bench left armed or recording becomes
        ``interrupted`` (:meth:`DatasetStore.interrupt_active`), every queued or running
        solve this bench submitted becomes ``failed`` -- except, with ``solve_queue``
        (PostgreSQL, benchd/solve_queue.py), those in the queue: a worker runs or re-runs
        them.  Returns what was changed."""
        t = now_or(now)
        datasets = self.datasets.interrupt_active(t)
        solves = self.solves.fail_unfinished(solve_queue, t)
        return Recovery(datasets=datasets, solves=solves)

    def verify_sealed(self, campaign_id: int | None = None) -> list[SealedFileCheck]:
        return self.datasets.verify_sealed(campaign_id)
