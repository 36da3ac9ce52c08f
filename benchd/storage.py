"""Storage of the bench daemon: one SQLAlchemy Core layer over SQLite (default) or PostgreSQL.

URL: ``BENCHD_DATABASE_URL`` (or the ``url`` argument).  ``postgresql://`` and ``postgres://``
are normalized to the psycopg 3 driver (``postgresql+psycopg://``).  Without a URL the
database is ``<data_dir>/benchd.sqlite`` (WAL journal, synchronous=FULL, foreign keys on).

Every public method is one transaction and returns plain dicts (JSON-ready), so the API and
the daemon's threads can call them concurrently: the engine pools connections, and SQLite
writers in this process are serialized by a lock (SQLite allows one writer at a time).

Errors: :class:`NotFound` (unknown id; the API answers 404), :class:`InvalidInput` (a bad
field, named; 422), :class:`StateConflict` (a change that does not fit the stored state, e.g.
a transition whose ``from`` is not the dataset's state; 409).

Public API (ids are integers)::

    Storage(url=None, data_dir="var", bench_id="bench-1")   .url  .dialect  .bench_id  .close()
    create_campaign(spec, actor) -> campaign    spec = campaign.json fields (no datasets)
    import_campaign(spec, datasets, actor) -> campaign   (sealed datasets, one transaction)
    list_campaigns() / get_campaign(id)
    create_dataset(campaign_id, plate, actor, sample_path=None) -> dataset (state armed)
    set_sample_path(id, path)
    get_dataset(id) -> dataset with "transitions"   list_datasets(campaign_id=None, states=None)
    update_dataset_state(id, state, reason="", counts=None, quality=None, actor="daemon")
    record_transition(id, transition, counts=None, quality=None) -> dataset
    seal_dataset(id, checksum, n_samples, transition=None, counts=None, quality=None)
    create_solve(campaign_id, options, inputs, software_version, actor) -> solve (queued)
    update_solve(id, status=..., progress=..., message=..., result=..., error=...)
    get_solve(id) / list_solves(campaign_id=None)
    audit(actor, action, target="", detail=None) / list_audit(limit=100)
    recover_after_crash() -> {"datasets": [...], "solves": [...]}
    verify_sealed(campaign_id=None) -> [{"id", "ok", "problem"}]

Benches: every dataset, transition and audit row carries this store's ``bench_id`` (a solve
the bench that submitted it).  Several daemons share one PostgreSQL database, each with its
own bench id: campaigns, solves and results are lab-wide (read and written by any), while a
dataset is changed only by the bench that recorded it (:class:`NotYourBench`, 409) and crash
recovery, path normalization and the seal check at start-up look at this bench's datasets
only.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterable, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sqlalchemy import Connection, create_engine, event, func, insert, select, update
from sqlalchemy.engine import Engine, make_url

from benchd import schema as S
from benchd.protocol import ACTIVE_STATES, INTERRUPTED, STATES, TERMINAL_STATES, Transition

if TYPE_CHECKING:
    from solver.io.campaign_header import CampaignHeader

SQLITE_NAME = "benchd.sqlite"  # the one default database file name (settings uses it too)
DEFAULT_BENCH_ID = "bench-1"  # a lone bench's id (settings and migration 0002 use it too)


class StorageError(Exception):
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


def _json_ready_path(p: Path, data_dir: Path) -> str:
    """A sample path as stored: relative to the data directory when inside it, so the
    database stays valid whatever the working directory or mount point of a later run."""
    try:
        return p.resolve().relative_to(data_dir).as_posix()
    except ValueError:
        return str(p)


# Limits of a stored campaign document (campaign.json without datasets): a spec is stored
# once and returned by every GET /api/campaigns, so it must stay small and serializable.
SPEC_KEYS = frozenset({"format", "name", "imu", "site", "sample_kind", "sample_rate_hz",
                       "plates", "noise", "initial_calibration", "datasets"})
MAX_SPEC_DEPTH = 16
MAX_SPEC_BYTES = 256 << 10
MAX_EXTRA_KEYS = 32
MAX_KEY_CHARS = 100


def _depth_and_keys(v: Any, where: str, depth: int = 1) -> int:
    """The nesting depth of a JSON value (iteratively bounded: never recurses past the
    limit); raises InvalidInput naming the path where it is too deep or a key is bad."""
    if depth > MAX_SPEC_DEPTH:
        raise InvalidInput(f"{where}: nested deeper than {MAX_SPEC_DEPTH} levels")
    if isinstance(v, Mapping):
        deepest = depth
        for k, x in v.items():
            if not isinstance(k, str) or len(k) > MAX_KEY_CHARS:
                raise InvalidInput(f"{where}: key {str(k)[:40]!r}... is not a string of at most "
                                   f"{MAX_KEY_CHARS} characters")
            deepest = max(deepest, _depth_and_keys(x, f"{where}.{k}", depth + 1))
        return deepest
    if isinstance(v, (list, tuple)):
        deepest = depth
        for i, x in enumerate(v):
            deepest = max(deepest, _depth_and_keys(x, f"{where}[{i}]", depth + 1))
        return deepest
    return depth


def check_spec_limits(doc: Mapping[str, Any], where: str = "campaign") -> None:
    """Depth, size and unknown keys of a campaign document, checked before it is stored:
    at most MAX_EXTRA_KEYS keys beyond the campaign.json fields, nesting at most
    MAX_SPEC_DEPTH levels, at most MAX_SPEC_BYTES as JSON."""
    import json

    extra = sorted(str(k) for k in doc if k not in SPEC_KEYS)
    if len(extra) > MAX_EXTRA_KEYS:
        raise InvalidInput(f"{where}: {len(extra)} unknown keys (e.g. {extra[:3]}); at most "
                           f"{MAX_EXTRA_KEYS} extra keys are kept beside the campaign.json "
                           f"fields {sorted(SPEC_KEYS - {'datasets'})}")
    _depth_and_keys(doc, where)
    try:
        size = len(json.dumps(doc))  # NaN/inf: named by the solver's parser after this
    except (TypeError, ValueError) as err:
        raise InvalidInput(f"{where}: not storable as JSON: {err}") from None
    if size > MAX_SPEC_BYTES:
        raise InvalidInput(f"{where}: {size} bytes as JSON; at most {MAX_SPEC_BYTES} are "
                           "stored (keep large attachments out of the campaign document)")


def normalize_url(url: str) -> str:
    """Map ``postgres://`` / ``postgresql://`` to the psycopg 3 driver; leave others as they are."""
    for prefix in ("postgres://", "postgresql://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def resolve_url(url: str | None = None, data_dir: str | os.PathLike[str] = "var") -> str:
    url = url or os.environ.get("BENCHD_DATABASE_URL") or None
    if url is None:
        path = Path(data_dir) / SQLITE_NAME
        path.parent.mkdir(parents=True, exist_ok=True)
        return f"sqlite:///{path}"
    return normalize_url(url)


def _sqlite_pragmas(busy_timeout_s: float) -> Any:
    def on_connect(dbapi_conn: Any, _record: Any) -> None:
        cur = dbapi_conn.cursor()
        cur.execute("PRAGMA journal_mode=WAL")
        cur.execute("PRAGMA synchronous=FULL")
        cur.execute("PRAGMA foreign_keys=ON")
        cur.execute(f"PRAGMA busy_timeout={int(busy_timeout_s * 1000)}")
        cur.close()

    return on_connect


def _now(now: float | None) -> float:
    return time.time() if now is None else float(now)


def _row(r: Any) -> dict[str, Any]:
    return dict(r._mapping)


class Storage:
    def __init__(
        self, url: str | None = None, data_dir: str | os.PathLike[str] = "var", echo: bool = False,
        busy_timeout_s: float = 30.0, bench_id: str = DEFAULT_BENCH_ID,
    ) -> None:
        self.bench_id = bench_id
        self.url = resolve_url(url, data_dir)
        # Sample paths are stored relative to it (resolved once, at start-up).
        self.data_dir = Path(data_dir).resolve()
        u = make_url(self.url)
        self.dialect = u.get_backend_name()
        kwargs: dict[str, Any] = {"echo": echo, "future": True}
        if self.dialect == "sqlite":
            # How long a write waits for a lock held by another process (SQLite busy timeout).
            kwargs["connect_args"] = {"check_same_thread": False, "timeout": busy_timeout_s}
        else:
            kwargs["pool_pre_ping"] = True
        self.engine: Engine = create_engine(self.url, **kwargs)
        if self.dialect == "sqlite":
            event.listen(self.engine, "connect", _sqlite_pragmas(busy_timeout_s))
        # SQLite has one writer at a time; serializing in-process avoids "database is locked".
        self._wlock: threading.RLock | None = (
            threading.RLock() if self.dialect == "sqlite" else None
        )
        # An empty database gets the schema; one behind the migrations is refused (naming
        # `benchd db upgrade`), as is one migrated by a newer benchd (benchd.dbmigrate).
        from benchd.dbmigrate import check_schema

        try:
            self.schema_action = check_schema(self.engine)
        except BaseException:
            self.engine.dispose()
            raise
        self._db_file = self._sqlite_file()
        self._db_identity = self._identity()

    def close(self) -> None:
        self.engine.dispose()

    # -- the database file itself ---------------------------------------------------------

    def _sqlite_file(self) -> Path | None:
        if self.dialect != "sqlite":
            return None
        db = make_url(self.url).database
        return Path(db).resolve() if db and db != ":memory:" else None

    def _identity(self) -> tuple[int, int] | None:
        if self._db_file is None:
            return None
        try:
            st = os.stat(self._db_file)
        except FileNotFoundError:
            return None
        return (st.st_dev, st.st_ino)

    def database_problem(self) -> str:
        """Why the database cannot be trusted now ("" when it can): the SQLite file was
        deleted or replaced after start-up (this process's connections would keep writing
        to the deleted inode, and everything would vanish at restart)."""
        if self._db_file is None:
            return ""
        now = self._identity()
        if now is None:
            return (f"the database file {self._db_file} was deleted while the daemon ran; "
                    "writes are refused; restore it or restart the daemon")
        if now != self._db_identity:
            return (f"the database file {self._db_file} was replaced while the daemon ran; "
                    "writes are refused; restart the daemon")
        return ""

    @contextmanager
    def _tx(self) -> Any:
        problem = self.database_problem()
        if problem:
            raise DatabaseGone(problem)
        if self._wlock is None:
            with self.engine.begin() as conn:
                yield conn
        else:
            with self._wlock, self.engine.begin() as conn:
                yield conn

    # -- sample paths ---------------------------------------------------------------------

    def stored_path(self, path: str | os.PathLike[str]) -> str:
        """How a sample path is stored: on SQLite relative to the data directory when inside
        it (the database moves with its directory); on a shared database (PostgreSQL)
        absolute, since every bench has its own data directory and a worker or another
        bench reads the file at that path (the lab share mounted alike: deploy/README.md)."""
        if self.dialect != "sqlite":
            return str(Path(path).resolve())
        return _json_ready_path(Path(path), self.data_dir)

    def resolve_sample_path(self, stored: str | None) -> str | None:
        """The absolute path of a stored sample path.  New rows are relative to the data
        directory; rows written by older versions hold an absolute path or one relative to
        the working directory of that run (e.g. ``var/samples/campaign1/ds0001.bsmp``):
        those are found under this data directory by their part from ``samples/`` on."""
        if not stored:
            return stored
        p = Path(stored)
        cands = [p] if p.is_absolute() else [self.data_dir / p]
        parts = p.parts
        if "samples" in parts:
            i = len(parts) - 1 - parts[::-1].index("samples")
            cands.append(self.data_dir.joinpath(*parts[i:]))
        if not p.is_absolute():
            cands.append(p.resolve())
        for c in cands:
            if c.exists():
                return str(c)
        return str(cands[0])

    def _ds_row(self, r: Any) -> dict[str, Any]:
        out = _row(r)
        if "sample_path" in out:
            out["sample_path"] = self.resolve_sample_path(out["sample_path"])
        return out

    def normalize_sample_paths(self) -> int:
        """Rewrite old rows' sample paths (absolute, or relative to an old working
        directory) as paths relative to the data directory when the file is found there.
        Returns the number of rows rewritten; a file that is not found is left as it is."""
        n = 0
        with self.engine.connect() as conn:
            rows = list(conn.execute(select(S.datasets.c.id, S.datasets.c.sample_path)
                                     .where(S.datasets.c.sample_path.is_not(None),
                                            S.datasets.c.bench_id == self.bench_id)))
        for did, stored in rows:
            found = self.resolve_sample_path(stored)
            if found is None or not Path(found).exists():
                continue
            new = self.stored_path(found)
            if new != stored and not Path(new).is_absolute():
                with self._tx() as conn:
                    conn.execute(update(S.datasets).where(S.datasets.c.id == did)
                                 .values(sample_path=new))
                n += 1
        return n

    # -- audit ----------------------------------------------------------------------------

    def _audit(
        self, conn: Connection, actor: str, action: str, target: str, detail: Any, now: float
    ) -> None:
        if action == "solve_status" and target.startswith("solve:"):
            # A solve's status is changed by the daemon or a worker, on behalf of the
            # person who submitted it: the row names both (actor = machine, for = person).
            owner = conn.execute(select(S.solves.c.created_by).where(
                S.solves.c.id == int(target.split(":", 1)[1]))).scalar()
            detail = {**(detail or {}), "for": owner}
        conn.execute(
            insert(S.audit).values(
                at=now, actor=actor, action=action, target=target, detail=detail or {},
                bench_id=self.bench_id,
            )
        )

    def audit(
        self, actor: str, action: str, target: str = "", detail: Any = None,
        now: float | None = None,
    ) -> None:
        with self._tx() as conn:
            self._audit(conn, actor, action, target, detail, _now(now))

    def list_audit(self, limit: int = 100, target: str | None = None) -> list[dict[str, Any]]:
        q = select(S.audit).order_by(S.audit.c.id.desc()).limit(limit)
        if target is not None:
            q = q.where(S.audit.c.target == target)
        with self.engine.connect() as conn:
            return [_row(r) for r in conn.execute(q)]

    # -- IMUs and campaigns ---------------------------------------------------------------

    def _imu_id(self, conn: Connection, serial: str, model: str, now: float) -> int:
        r = conn.execute(select(S.imus.c.id).where(S.imus.c.serial == serial)).first()
        if r is not None:
            return int(r[0])
        res = conn.execute(insert(S.imus).values(serial=serial, model=model, created_at=now))
        return int(res.inserted_primary_key[0])

    def list_imus(self) -> list[dict[str, Any]]:
        with self.engine.connect() as conn:
            return [_row(r) for r in conn.execute(select(S.imus).order_by(S.imus.c.id))]

    @staticmethod
    def _validate_spec(spec: Mapping[str, Any]) -> tuple[dict[str, Any], CampaignHeader, str]:
        """The campaign.json document without ``datasets``, checked by the solver's header
        parser and against the size limits (before anything is stored)."""
        from solver.io.campaign_header import FORMAT, CampaignHeader
        from solver.io.fields import CampaignError

        if not isinstance(spec, Mapping):
            raise InvalidInput("campaign: expected a JSON object")
        doc = {k: v for k, v in spec.items() if k != "datasets"}
        check_spec_limits(doc)
        doc.setdefault("format", FORMAT)
        try:
            header = CampaignHeader.from_document(doc, where="campaign")
        except CampaignError as err:
            raise InvalidInput(str(err)) from None
        name = doc.get("name", "")
        if not isinstance(name, str):
            raise InvalidInput(f"campaign.name: expected a string, got {name!r}")
        return doc, header, name

    def _insert_campaign(
        self, conn: Connection, doc: dict[str, Any], header: CampaignHeader, name: str,
        actor: str, t: float,
    ) -> int:
        imu_id = self._imu_id(conn, header.imu_serial, header.imu_model, t)
        res = conn.execute(
            insert(S.campaigns).values(
                imu_id=imu_id, name=name, site=doc["site"], plates=doc["plates"],
                initial_calibration=doc["initial_calibration"], noise=doc["noise"],
                sample_kind=header.sample_kind, sample_rate_hz=header.sample_rate_hz,
                spec=doc, created_at=t, created_by=actor,
            )
        )
        return int(res.inserted_primary_key[0])

    def create_campaign(
        self, spec: Mapping[str, Any], actor: str = "api", now: float | None = None
    ) -> dict[str, Any]:
        """Validate ``spec`` (the campaign.json fields without ``datasets``) with the solver's
        own parser and store it.  Unknown extra keys are kept in ``spec``."""
        doc, header, name = self._validate_spec(spec)
        t = _now(now)
        with self._tx() as conn:
            cid = self._insert_campaign(conn, doc, header, name, actor, t)
            self._audit(conn, actor, "create_campaign", f"campaign:{cid}",
                        {"imu_serial": header.imu_serial}, t)
        return self.get_campaign(cid)

    def import_campaign(
        self, spec: Mapping[str, Any], datasets: Iterable[Mapping[str, Any]],
        actor: str = "api", now: float | None = None,
    ) -> dict[str, Any]:
        """A campaign with already sealed datasets, in one transaction (all or nothing).

        ``datasets``: ``[{"plate", "sample_path", "checksum", "n_samples", "reason"}]``; each
        becomes a ``complete`` dataset with one transition ``armed -> complete``.
        """
        doc, header, name = self._validate_spec(spec)
        items = [dict(d) for d in datasets]
        for i, d in enumerate(items):
            if d.get("plate") not in doc["plates"]:
                raise InvalidInput(f"datasets[{i}].plate: unknown plate {d.get('plate')!r}")
            if not (isinstance(d.get("checksum"), str) and len(d["checksum"]) == 64):
                raise InvalidInput(f"datasets[{i}].checksum: expected a sha256 hex digest")
        t = _now(now)
        with self._tx() as conn:
            cid = self._insert_campaign(conn, doc, header, name, actor, t)
            for d in items:
                res = conn.execute(insert(S.datasets).values(
                    campaign_id=cid, plate=d["plate"], state="complete",
                    reason=d.get("reason", "imported"), counts={}, quality={},
                    sample_path=self.stored_path(d["sample_path"]),
                    n_samples=int(d["n_samples"]),
                    checksum=d["checksum"], created_at=t, updated_at=t, sealed_at=t,
                    created_by=actor, bench_id=self.bench_id,
                ))
                did = int(res.inserted_primary_key[0])
                conn.execute(insert(S.transitions).values(
                    dataset_id=did, seq=1, device_t=None, host_t=t, from_state="armed",
                    to_state="complete", reason=d.get("reason", "imported"), actor=actor,
                    bench_id=self.bench_id,
                ))
            self._audit(conn, actor, "import_campaign", f"campaign:{cid}",
                        {"imu_serial": header.imu_serial, "datasets": len(items)}, t)
        return self.get_campaign(cid)

    def _campaign_query(self) -> Any:
        return select(S.campaigns, S.imus.c.serial.label("imu_serial"),
                      S.imus.c.model.label("imu_model")).join(S.imus)

    def get_campaign(self, campaign_id: int) -> dict[str, Any]:
        with self.engine.connect() as conn:
            r = conn.execute(self._campaign_query().where(S.campaigns.c.id == campaign_id)).first()
            if r is None:
                raise NotFound("campaign", campaign_id)
            out = _row(r)
            counts = conn.execute(
                select(S.datasets.c.state, func.count())
                .where(S.datasets.c.campaign_id == campaign_id)
                .group_by(S.datasets.c.state)
            )
            out["dataset_states"] = {s: int(n) for s, n in counts}
        return out

    def list_campaigns(self) -> list[dict[str, Any]]:
        with self.engine.connect() as conn:
            q = self._campaign_query().order_by(S.campaigns.c.id)
            return [_row(r) for r in conn.execute(q)]

    # -- datasets -------------------------------------------------------------------------

    def create_dataset(
        self, campaign_id: int, plate: str, actor: str = "api",
        sample_path: str | None = None, now: float | None = None,
    ) -> dict[str, Any]:
        camp = self.get_campaign(campaign_id)
        if not isinstance(plate, str) or plate not in camp["plates"]:
            raise InvalidInput(
                f"plate: unknown plate {plate!r}; campaign {campaign_id} plates are "
                f"{sorted(camp['plates'])}"
            )
        t = _now(now)
        with self._tx() as conn:
            res = conn.execute(
                insert(S.datasets).values(
                    campaign_id=campaign_id, plate=plate, state="armed", reason="",
                    counts={}, quality={},
                    sample_path=None if sample_path is None else self.stored_path(sample_path),
                    n_samples=0,
                    created_at=t, updated_at=t, created_by=actor, bench_id=self.bench_id,
                )
            )
            did = int(res.inserted_primary_key[0])
            self._audit(conn, actor, "create_dataset", f"dataset:{did}",
                        {"campaign_id": campaign_id, "plate": plate}, t)
        return self.get_dataset(did)

    @staticmethod
    def _datasets_query() -> Any:
        """Dataset rows with ``transition_seq``: the ``seq`` of the last stored transition (0
        while armed), read in the same statement as the state so the two always agree."""
        seq = (select(func.coalesce(func.max(S.transitions.c.seq), 0))
               .where(S.transitions.c.dataset_id == S.datasets.c.id).scalar_subquery())
        return select(S.datasets, seq.label("transition_seq"))

    def _dataset(self, conn: Connection, dataset_id: int) -> dict[str, Any]:
        r = conn.execute(self._datasets_query().where(S.datasets.c.id == dataset_id)).first()
        if r is None:
            raise NotFound("dataset", dataset_id)
        return self._ds_row(r)

    def _own_dataset(self, conn: Connection, dataset_id: int) -> dict[str, Any]:
        """The dataset, for a change: only the bench that recorded it may change it."""
        cur = self._dataset(conn, dataset_id)
        if cur["bench_id"] != self.bench_id:
            raise NotYourBench(
                f"dataset {dataset_id} was recorded by bench {cur['bench_id']!r}; this daemon "
                f"is bench {self.bench_id!r} and changes only its own datasets")
        return cur

    def get_dataset(self, dataset_id: int, with_transitions: bool = True) -> dict[str, Any]:
        with self.engine.connect() as conn:
            out = self._dataset(conn, dataset_id)
            if with_transitions:
                q = (select(S.transitions).where(S.transitions.c.dataset_id == dataset_id)
                     .order_by(S.transitions.c.seq))
                out["transitions"] = [
                    {k: v for k, v in _row(r).items() if k not in ("id", "dataset_id")}
                    for r in conn.execute(q)
                ]
        return out

    def list_datasets(
        self, campaign_id: int | None = None, states: Iterable[str] | None = None,
        bench_id: str | None = None,
    ) -> list[dict[str, Any]]:
        """Datasets of every bench (campaigns are lab-wide), or of ``bench_id`` only."""
        q = self._datasets_query().order_by(S.datasets.c.id)
        if bench_id is not None:
            q = q.where(S.datasets.c.bench_id == bench_id)
        if campaign_id is not None:
            q = q.where(S.datasets.c.campaign_id == campaign_id)
        if states is not None:
            q = q.where(S.datasets.c.state.in_(list(states)))
        with self.engine.connect() as conn:
            return [self._ds_row(r) for r in conn.execute(q)]

    def set_sample_path(self, dataset_id: int, path: str, now: float | None = None) -> None:
        with self._tx() as conn:
            self._own_dataset(conn, dataset_id)
            conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id)
                         .values(sample_path=self.stored_path(path), updated_at=_now(now)))

    @staticmethod
    def _check_state(state: str) -> None:
        if state not in STATES:
            raise InvalidInput(f"state: {state!r} is not one of {list(STATES)}")

    def update_dataset_state(
        self, dataset_id: int, state: str, reason: str = "", counts: Mapping | None = None,
        quality: Mapping | None = None, actor: str = "daemon", now: float | None = None,
    ) -> dict[str, Any]:
        """Set state/reason (and counts, quality) without a protocol transition record."""
        self._check_state(state)
        t = _now(now)
        with self._tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur["state"] in TERMINAL_STATES and state != cur["state"]:
                raise StateConflict(
                    f"dataset {dataset_id} is {cur['state']} (final); cannot become {state}"
                )
            values: dict[str, Any] = dict(state=state, reason=reason, updated_at=t)
            if counts is not None:
                values["counts"] = dict(counts)
            if quality is not None:
                values["quality"] = dict(quality)
            conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id).values(**values))
            self._audit(conn, actor, "update_dataset_state", f"dataset:{dataset_id}",
                        {"state": state, "reason": reason}, t)
        return self.get_dataset(dataset_id)

    def _insert_transition(
        self, conn: Connection, dataset_id: int, cur: dict[str, Any], tr: Transition,
        extra: dict[str, Any], now: float,
    ) -> None:
        if tr.from_state != cur["state"]:
            raise StateConflict(
                f"dataset {dataset_id}: transition from {tr.from_state!r} but the stored state "
                f"is {cur['state']!r}"
            )
        self._check_state(tr.to_state)
        seq = conn.execute(
            select(func.coalesce(func.max(S.transitions.c.seq), 0))
            .where(S.transitions.c.dataset_id == dataset_id)
        ).scalar_one()
        conn.execute(insert(S.transitions).values(
            dataset_id=dataset_id, seq=int(seq) + 1, device_t=tr.device_t, host_t=tr.host_t,
            from_state=tr.from_state, to_state=tr.to_state, reason=tr.reason, actor=tr.actor,
            bench_id=self.bench_id,
        ))
        values: dict[str, Any] = dict(state=tr.to_state, updated_at=now, **extra)
        if tr.from_state == "armed":
            values["start_device_t"] = tr.device_t
        if tr.to_state in TERMINAL_STATES:
            values["reason"] = tr.reason
            values["end_device_t"] = tr.device_t
        conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id).values(**values))
        self._audit(conn, tr.actor, "transition", f"dataset:{dataset_id}",
                    {"from": tr.from_state, "to": tr.to_state, "reason": tr.reason,
                     "device_t": tr.device_t}, now)

    @staticmethod
    def _as_transition(tr: Transition | Mapping[str, Any]) -> Transition:
        if isinstance(tr, Transition):
            return tr
        try:
            return Transition(**{k: tr[k] for k in (
                "device_t", "host_t", "from_state", "to_state", "reason", "actor")})
        except KeyError as err:
            raise InvalidInput(f"transition: missing field {err}") from None

    def record_transition(
        self, dataset_id: int, transition: Transition | Mapping[str, Any],
        counts: Mapping | None = None, quality: Mapping | None = None, now: float | None = None,
    ) -> dict[str, Any]:
        """Store one protocol transition and move the dataset to its ``to_state``."""
        tr = self._as_transition(transition)
        extra: dict[str, Any] = {}
        if counts is not None:
            extra["counts"] = dict(counts)
        if quality is not None:
            extra["quality"] = dict(quality)
        t = _now(now)
        with self._tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            self._insert_transition(conn, dataset_id, cur, tr, extra, t)
        return self.get_dataset(dataset_id)

    def seal_dataset(
        self, dataset_id: int, checksum: str, n_samples: int,
        transition: Transition | Mapping[str, Any] | None = None,
        counts: Mapping | None = None, quality: Mapping | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> dict[str, Any]:
        """Store the sealed file's checksum and sample count, with the final transition (if
        given) in the same transaction, so a crash never leaves ``complete`` unchecksummed."""
        if not (isinstance(checksum, str) and len(checksum) == 64):
            raise InvalidInput(f"checksum: expected a sha256 hex digest, got {checksum!r}")
        t = _now(now)
        extra: dict[str, Any] = {"checksum": checksum, "n_samples": int(n_samples),
                                 "sealed_at": t}
        if counts is not None:
            extra["counts"] = dict(counts)
        if quality is not None:
            extra["quality"] = dict(quality)
        with self._tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur["checksum"] is not None:
                raise StateConflict(f"dataset {dataset_id} is already sealed")
            if transition is not None:
                tr = self._as_transition(transition)
                if tr.to_state not in TERMINAL_STATES:
                    raise StateConflict(
                        f"dataset {dataset_id}: sealing needs a final state, got {tr.to_state!r}"
                    )
                self._insert_transition(conn, dataset_id, cur, tr, extra, t)
            else:
                if cur["state"] not in TERMINAL_STATES:
                    raise StateConflict(
                        f"dataset {dataset_id} is {cur['state']!r}; only a dataset in a final "
                        f"state {sorted(TERMINAL_STATES)} can be sealed"
                    )
                conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id)
                             .values(updated_at=t, **extra))
            self._audit(conn, actor, "seal_dataset", f"dataset:{dataset_id}",
                        {"checksum": checksum, "n_samples": int(n_samples)}, t)
        return self.get_dataset(dataset_id)

    def settle_dataset(
        self, dataset_id: int, to_state: str, reason: str, device_t: float | None,
        checksum: str | None, n_samples: int, counts: Mapping | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> dict[str, Any]:
        """Store a final state the daemon decided while the database could not be written
        (disk full, locked too long): one transition from whatever state is stored to
        ``to_state``, with the seal, in one transaction.  A dataset already final in storage
        is left as it is."""
        if to_state not in TERMINAL_STATES:
            raise InvalidInput(f"to_state: {to_state!r} is not a final state")
        t = _now(now)
        with self._tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur["state"] in TERMINAL_STATES:
                return cur
            extra: dict[str, Any] = {"n_samples": int(n_samples)}
            if checksum is not None:
                extra.update(checksum=checksum, sealed_at=t)
            if counts is not None:
                extra["counts"] = dict(counts)
            tr = Transition(device_t, t, cur["state"], to_state, reason, actor)
            self._insert_transition(conn, dataset_id, cur, tr, extra, t)
        return self.get_dataset(dataset_id)

    # -- solves ---------------------------------------------------------------------------

    def create_solve(
        self, campaign_id: int, options: Mapping[str, Any], inputs: Any,
        software_version: str, actor: str = "api", now: float | None = None,
    ) -> dict[str, Any]:
        self.get_campaign(campaign_id)
        t = _now(now)
        with self._tx() as conn:
            res = conn.execute(insert(S.solves).values(
                campaign_id=campaign_id, status="queued", progress=0.0, message="",
                options=dict(options), inputs=inputs, software_version=software_version,
                created_at=t, created_by=actor, bench_id=self.bench_id,
            ))
            sid = int(res.inserted_primary_key[0])
            self._audit(conn, actor, "create_solve", f"solve:{sid}",
                        {"campaign_id": campaign_id, "options": dict(options)}, t)
        return self.get_solve(sid)

    _SOLVE_FIELDS = ("status", "progress", "message", "result", "error", "started_at",
                     "finished_at")

    def update_solve(
        self, solve_id: int, actor: str = "daemon", now: float | None = None, **fields: Any
    ) -> dict[str, Any]:
        """Update any of status, progress, message, result, error, started_at, finished_at.
        Status changes are audited; progress updates are not (too many)."""
        bad = sorted(set(fields) - set(self._SOLVE_FIELDS))
        if bad:
            raise InvalidInput(f"solve: unknown fields {bad}; allowed {list(self._SOLVE_FIELDS)}")
        status = fields.get("status")
        if status is not None and status not in S.SOLVE_STATUSES:
            raise InvalidInput(f"solve.status: {status!r} is not one of {list(S.SOLVE_STATUSES)}")
        t = _now(now)
        with self._tx() as conn:
            cur = conn.execute(select(S.solves.c.status).where(S.solves.c.id == solve_id)).first()
            if cur is None:
                raise NotFound("solve", solve_id)
            if fields:
                conn.execute(update(S.solves).where(S.solves.c.id == solve_id).values(**fields))
            if status is not None and status != cur[0]:
                self._audit(conn, actor, "solve_status", f"solve:{solve_id}",
                            {"from": cur[0], "to": status, "error": fields.get("error")}, t)
        return self.get_solve(solve_id)

    # The queue's job document (benchd/solve_queue.py) is the worker's input, not a field
    # of the solve as the API shows it.
    _SOLVE_COLUMNS = [c for c in S.solves.c if c.name != "job"]

    def get_solve(self, solve_id: int) -> dict[str, Any]:
        with self.engine.connect() as conn:
            r = conn.execute(select(*self._SOLVE_COLUMNS)
                             .where(S.solves.c.id == solve_id)).first()
        if r is None:
            raise NotFound("solve", solve_id)
        return _row(r)

    def list_solves(self, campaign_id: int | None = None) -> list[dict[str, Any]]:
        q = select(*self._SOLVE_COLUMNS).order_by(S.solves.c.id)
        if campaign_id is not None:
            q = q.where(S.solves.c.campaign_id == campaign_id)
        with self.engine.connect() as conn:
            return [_row(r) for r in conn.execute(q)]

    # -- recovery -------------------------------------------------------------------------

    def recover_after_crash(
        self, now: float | None = None, solve_queue: bool = False,
    ) -> dict[str, list[dict[str, Any]]]:
        """At startup: every dataset of this bench left armed or recording becomes
        ``interrupted`` (its samples kept; a torn last record is cut off and reported; other
        benches' active datasets are theirs: never touched), every queued or running solve
        this bench submitted becomes ``failed`` -- except, with ``solve_queue`` (PostgreSQL,
        benchd/solve_queue.py), those in the queue: a worker runs or re-runs them.  Returns
        what was changed."""
        from benchd.samplefile import SampleFileError, recover

        t = _now(now)
        changed: list[dict[str, Any]] = []
        for ds in self.list_datasets(states=sorted(ACTIVE_STATES), bench_id=self.bench_id):
            extra: dict[str, Any] = {}
            note = "no samples were recorded"
            path = ds["sample_path"]
            if path and Path(path).exists():
                try:
                    info = recover(path)
                except SampleFileError as err:
                    note = f"sample file unreadable: {err}"
                else:
                    extra = {"n_samples": info.n_samples, "checksum": info.sha256,
                             "sealed_at": t}
                    note = f"{info.n_samples} samples kept"
                    if info.torn_bytes:
                        note += f" (a torn last record of {info.torn_bytes} bytes was dropped)"
            reason = f"daemon stopped unexpectedly while {ds['state']}; {note}"
            tr = Transition(ds["end_device_t"], t, ds["state"], INTERRUPTED, reason, "recovery")
            with self._tx() as conn:
                cur = self._own_dataset(conn, ds["id"])
                if cur["state"] != ds["state"]:
                    continue  # changed meanwhile
                self._insert_transition(conn, ds["id"], cur, tr, extra, t)
            changed.append(self.get_dataset(ds["id"], with_transitions=False))
        solves = []
        queued: set[int] = set()
        if solve_queue:
            with self.engine.connect() as conn:
                queued = {int(i) for i, in conn.execute(
                    select(S.solves.c.id).where(S.solves.c.job.is_not(None)))}
        for sv in self.list_solves():
            if (sv["status"] in ("queued", "running") and sv["bench_id"] == self.bench_id
                    and sv["id"] not in queued):
                solves.append(self.update_solve(
                    sv["id"], actor="recovery", now=t, status="failed", finished_at=t,
                    error=f"daemon restarted while the solve was {sv['status']}",
                ))
        return {"datasets": changed, "solves": solves}

    def verify_sealed(self, campaign_id: int | None = None) -> list[dict[str, Any]]:
        """Recompute the sha256 of every checksummed sample file of this bench's datasets
        (another bench's files are on that bench's disk)."""
        from benchd.samplefile import file_sha256

        out = []
        for ds in self.list_datasets(campaign_id, bench_id=self.bench_id):
            if ds["checksum"] is None:
                continue
            path = ds["sample_path"]
            problem = ""
            if not path or not Path(path).exists():
                problem = f"sample file {path!r} is missing"
            elif file_sha256(path) != ds["checksum"]:
                problem = f"sample file {path} does not match its sha256 {ds['checksum']}"
            out.append({"id": ds["id"], "ok": not problem, "problem": problem})
        return out
