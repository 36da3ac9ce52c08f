"""Datasets and their protocol transitions, and where their sample files are.

A dataset is changed only by the bench that recorded it (:class:`NotYourBench`, 409); crash
recovery, path normalization and the seal check look at this bench's datasets only.  Every
change is one transaction with its audit row; a transition whose ``from`` is not the stored
state is refused (:class:`StateConflict`).
"""

from __future__ import annotations

import builtins
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal, overload

from sqlalchemy import Connection, func, insert, select, update

from benchd import schema as S
from benchd.protocol import ACTIVE_STATES, INTERRUPTED, STATES, TERMINAL_STATES, Transition
from benchd.stores.audit import AuditStore
from benchd.stores.db import Database, new_id, now_or, row_dict
from benchd.stores.errors import InvalidInput, NotFound, NotYourBench, StateConflict
from benchd.stores.rows import (
    CampaignRow,
    DatasetDetail,
    DatasetRow,
    SealedFileCheck,
    TransitionRow,
)


def _json_ready_path(p: Path, data_dir: Path) -> str:
    """A sample path as stored: relative to the data directory when inside it, so the
    database stays valid whatever the working directory or mount point of a later run."""
    try:
        return p.resolve().relative_to(data_dir).as_posix()
    except ValueError:
        return str(p)


def _check_state(state: str) -> None:
    if state not in STATES:
        raise InvalidInput(f"state: {state!r} is not one of {list(STATES)}")


def as_transition(tr: Transition | Mapping[str, Any]) -> Transition:
    if isinstance(tr, Transition):
        return tr
    try:
        return Transition(**{k: tr[k] for k in (
            "device_t", "host_t", "from_state", "to_state", "reason", "actor")})
    except KeyError as err:
        raise InvalidInput(f"transition: missing field {err}") from None


def _json_fields(counts: Mapping[str, Any] | None, quality: Mapping[str, Any] | None
                 ) -> dict[str, Any]:
    extra: dict[str, Any] = {}
    if counts is not None:
        extra["counts"] = dict(counts)
    if quality is not None:
        extra["quality"] = dict(quality)
    return extra


class DatasetStore:
    def __init__(self, db: Database, audit: AuditStore) -> None:
        self.db, self.audit = db, audit

    # -- sample paths ---------------------------------------------------------------------

    def stored_path(self, path: str | os.PathLike[str]) -> str:
        """How a sample path is stored: on SQLite relative to the data directory when inside
        it (the database moves with its directory); on a shared database (PostgreSQL)
        absolute, since every bench has its own data directory and a worker or another
        bench reads the file at that path (the lab share mounted alike: deploy/README.md)."""
        if self.db.dialect != "sqlite":
            return str(Path(path).resolve())
        return _json_ready_path(Path(path), self.db.data_dir)

    def resolve_sample_path(self, stored: str | None) -> str | None:
        """The absolute path of a stored sample path.  New rows are relative to the data
        directory; rows written by older versions hold an absolute path or one relative to
        the working directory of that run (e.g. ``var/samples/campaign1/ds0001.bsmp``):
        those are found under this data directory by their part from ``samples/`` on."""
        if not stored:
            return stored
        data_dir = self.db.data_dir
        p = Path(stored)
        cands = [p] if p.is_absolute() else [data_dir / p]
        parts = p.parts
        if "samples" in parts:
            i = len(parts) - 1 - parts[::-1].index("samples")
            cands.append(data_dir.joinpath(*parts[i:]))
        if not p.is_absolute():
            cands.append(p.resolve())
        for c in cands:
            if c.exists():
                return str(c)
        return str(cands[0])

    def _row(self, r: Any) -> DatasetRow:
        out = row_dict(r)
        out["sample_path"] = self.resolve_sample_path(out["sample_path"])
        return DatasetRow.model_validate(out)

    def normalize_sample_paths(self) -> int:
        """Rewrite old rows' sample paths (absolute, or relative to an old working
        directory) as paths relative to the data directory when the file is found there.
        Returns the number of rows rewritten; a file that is not found is left as it is."""
        n = 0
        with self.db.read() as conn:
            rows = list(conn.execute(select(S.datasets.c.id, S.datasets.c.sample_path)
                                     .where(S.datasets.c.sample_path.is_not(None),
                                            S.datasets.c.bench_id == self.db.bench_id)))
        for did, stored in rows:
            found = self.resolve_sample_path(stored)
            if found is None or not Path(found).exists():
                continue
            new = self.stored_path(found)
            if new != stored and not Path(new).is_absolute():
                with self.db.tx() as conn:
                    conn.execute(update(S.datasets).where(S.datasets.c.id == did)
                                 .values(sample_path=new))
                n += 1
        return n

    # -- reading --------------------------------------------------------------------------

    @staticmethod
    def _query() -> Any:
        """Dataset rows with ``transition_seq``: the ``seq`` of the last stored transition (0
        while armed), read in the same statement as the state so the two always agree."""
        seq = (select(func.coalesce(func.max(S.transitions.c.seq), 0))
               .where(S.transitions.c.dataset_id == S.datasets.c.id).scalar_subquery())
        return select(S.datasets, seq.label("transition_seq"))

    def _dataset(self, conn: Connection, dataset_id: int) -> DatasetRow:
        r = conn.execute(self._query().where(S.datasets.c.id == dataset_id)).first()
        if r is None:
            raise NotFound("dataset", dataset_id)
        return self._row(r)

    def _own_dataset(self, conn: Connection, dataset_id: int) -> DatasetRow:
        """The dataset, for a change: only the bench that recorded it may change it."""
        cur = self._dataset(conn, dataset_id)
        if cur.bench_id != self.db.bench_id:
            raise NotYourBench(
                f"dataset {dataset_id} was recorded by bench {cur.bench_id!r}; this daemon "
                f"is bench {self.db.bench_id!r} and changes only its own datasets")
        return cur

    @overload
    def get(self, dataset_id: int, with_transitions: Literal[True] = True) -> DatasetDetail: ...
    @overload
    def get(self, dataset_id: int, with_transitions: Literal[False]) -> DatasetRow: ...
    @overload
    def get(self, dataset_id: int, with_transitions: bool) -> DatasetRow: ...

    def get(self, dataset_id: int, with_transitions: bool = True) -> DatasetRow:
        """The dataset (with its transitions, oldest first, unless ``with_transitions``
        is False)."""
        with self.db.read() as conn:
            row = self._dataset(conn, dataset_id)
            if not with_transitions:
                return row
            q = (select(S.transitions).where(S.transitions.c.dataset_id == dataset_id)
                 .order_by(S.transitions.c.seq))
            trs = [TransitionRow.model_validate(
                       {k: v for k, v in row_dict(r).items() if k not in ("id", "dataset_id")})
                   for r in conn.execute(q)]
        return DatasetDetail(**dict(row), transitions=trs)

    def list(
        self, campaign_id: int | None = None, states: Iterable[str] | None = None,
        bench_id: str | None = None,
    ) -> builtins.list[DatasetRow]:
        """Datasets of every bench (campaigns are lab-wide), or of ``bench_id`` only."""
        q = self._query().order_by(S.datasets.c.id)
        if bench_id is not None:
            q = q.where(S.datasets.c.bench_id == bench_id)
        if campaign_id is not None:
            q = q.where(S.datasets.c.campaign_id == campaign_id)
        if states is not None:
            q = q.where(S.datasets.c.state.in_(list(states)))
        with self.db.read() as conn:
            return [self._row(r) for r in conn.execute(q)]

    # -- changes --------------------------------------------------------------------------

    def create(
        self, campaign: CampaignRow, plate: str, actor: str = "api",
        sample_path: str | None = None, now: float | None = None,
    ) -> DatasetDetail:
        """A new dataset of ``campaign`` on ``plate``, in state ``armed``."""
        if not isinstance(plate, str) or plate not in campaign.plates:
            raise InvalidInput(
                f"plate: unknown plate {plate!r}; campaign {campaign.id} plates are "
                f"{sorted(campaign.plates)}"
            )
        t = now_or(now)
        with self.db.tx() as conn:
            res = conn.execute(
                insert(S.datasets).values(
                    campaign_id=campaign.id, plate=plate, state="armed", reason="",
                    counts={}, quality={},
                    sample_path=None if sample_path is None else self.stored_path(sample_path),
                    n_samples=0,
                    created_at=t, updated_at=t, created_by=actor, bench_id=self.db.bench_id,
                )
            )
            did = new_id(res)
            self.audit.write(conn, actor, "create_dataset", f"dataset:{did}",
                             {"campaign_id": campaign.id, "plate": plate}, t)
        return self.get(did)

    def insert_sealed(self, conn: Connection, campaign_id: int, d: Mapping[str, Any],
                      actor: str, t: float) -> None:
        """An imported sealed dataset (``complete``, one transition ``armed -> complete``),
        in the caller's transaction."""
        res = conn.execute(insert(S.datasets).values(
            campaign_id=campaign_id, plate=d["plate"], state="complete",
            reason=d.get("reason", "imported"), counts={}, quality={},
            sample_path=self.stored_path(d["sample_path"]),
            n_samples=int(d["n_samples"]),
            checksum=d["checksum"], created_at=t, updated_at=t, sealed_at=t,
            created_by=actor, bench_id=self.db.bench_id,
        ))
        did = new_id(res)
        conn.execute(insert(S.transitions).values(
            dataset_id=did, seq=1, device_t=None, host_t=t, from_state="armed",
            to_state="complete", reason=d.get("reason", "imported"), actor=actor,
            bench_id=self.db.bench_id,
        ))

    def set_sample_path(self, dataset_id: int, path: str, now: float | None = None) -> None:
        with self.db.tx() as conn:
            self._own_dataset(conn, dataset_id)
            conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id)
                         .values(sample_path=self.stored_path(path), updated_at=now_or(now)))

    def update_state(
        self, dataset_id: int, state: str, reason: str = "",
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetDetail:
        """Set state/reason (and counts, quality) without a protocol transition record."""
        _check_state(state)
        t = now_or(now)
        with self.db.tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur.state in TERMINAL_STATES and state != cur.state:
                raise StateConflict(
                    f"dataset {dataset_id} is {cur.state} (final); cannot become {state}"
                )
            values: dict[str, Any] = dict(state=state, reason=reason, updated_at=t)
            values.update(_json_fields(counts, quality))
            conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id).values(**values))
            self.audit.write(conn, actor, "update_dataset_state", f"dataset:{dataset_id}",
                             {"state": state, "reason": reason}, t)
        return self.get(dataset_id)

    def _insert_transition(
        self, conn: Connection, dataset_id: int, cur: DatasetRow, tr: Transition,
        extra: dict[str, Any], now: float,
    ) -> None:
        if tr.from_state != cur.state:
            raise StateConflict(
                f"dataset {dataset_id}: transition from {tr.from_state!r} but the stored state "
                f"is {cur.state!r}"
            )
        _check_state(tr.to_state)
        seq = conn.execute(
            select(func.coalesce(func.max(S.transitions.c.seq), 0))
            .where(S.transitions.c.dataset_id == dataset_id)
        ).scalar_one()
        conn.execute(insert(S.transitions).values(
            dataset_id=dataset_id, seq=int(seq) + 1, device_t=tr.device_t, host_t=tr.host_t,
            from_state=tr.from_state, to_state=tr.to_state, reason=tr.reason, actor=tr.actor,
            bench_id=self.db.bench_id,
        ))
        values: dict[str, Any] = dict(state=tr.to_state, updated_at=now, **extra)
        if tr.from_state == "armed":
            values["start_device_t"] = tr.device_t
        if tr.to_state in TERMINAL_STATES:
            values["reason"] = tr.reason
            values["end_device_t"] = tr.device_t
        conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id).values(**values))
        self.audit.write(conn, tr.actor, "transition", f"dataset:{dataset_id}",
                         {"from": tr.from_state, "to": tr.to_state, "reason": tr.reason,
                          "device_t": tr.device_t}, now)

    def record_transition(
        self, dataset_id: int, transition: Transition | Mapping[str, Any],
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        now: float | None = None,
    ) -> DatasetDetail:
        """Store one protocol transition and move the dataset to its ``to_state``."""
        tr = as_transition(transition)
        extra = _json_fields(counts, quality)
        t = now_or(now)
        with self.db.tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            self._insert_transition(conn, dataset_id, cur, tr, extra, t)
        return self.get(dataset_id)

    def seal(
        self, dataset_id: int, checksum: str, n_samples: int,
        transition: Transition | Mapping[str, Any] | None = None,
        counts: Mapping[str, Any] | None = None, quality: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetDetail:
        """Store the sealed file's checksum and sample count, with the final transition (if
        given) in the same transaction, so a crash never leaves ``complete`` unchecksummed."""
        if not (isinstance(checksum, str) and len(checksum) == 64):
            raise InvalidInput(f"checksum: expected a sha256 hex digest, got {checksum!r}")
        t = now_or(now)
        extra: dict[str, Any] = {"checksum": checksum, "n_samples": int(n_samples),
                                 "sealed_at": t}
        extra.update(_json_fields(counts, quality))
        with self.db.tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur.checksum is not None:
                raise StateConflict(f"dataset {dataset_id} is already sealed")
            if transition is not None:
                tr = as_transition(transition)
                if tr.to_state not in TERMINAL_STATES:
                    raise StateConflict(
                        f"dataset {dataset_id}: sealing needs a final state, got {tr.to_state!r}"
                    )
                self._insert_transition(conn, dataset_id, cur, tr, extra, t)
            else:
                if cur.state not in TERMINAL_STATES:
                    raise StateConflict(
                        f"dataset {dataset_id} is {cur.state!r}; only a dataset in a final "
                        f"state {sorted(TERMINAL_STATES)} can be sealed"
                    )
                conn.execute(update(S.datasets).where(S.datasets.c.id == dataset_id)
                             .values(updated_at=t, **extra))
            self.audit.write(conn, actor, "seal_dataset", f"dataset:{dataset_id}",
                             {"checksum": checksum, "n_samples": int(n_samples)}, t)
        return self.get(dataset_id)

    def settle(
        self, dataset_id: int, to_state: str, reason: str, device_t: float | None,
        checksum: str | None, n_samples: int, counts: Mapping[str, Any] | None = None,
        actor: str = "daemon", now: float | None = None,
    ) -> DatasetRow:
        """Store a final state the daemon decided while the database could not be written
        (disk full, locked too long): one transition from whatever state is stored to
        ``to_state``, with the seal, in one transaction.  A dataset already final in storage
        is left as it is (and returned without its transitions)."""
        if to_state not in TERMINAL_STATES:
            raise InvalidInput(f"to_state: {to_state!r} is not a final state")
        t = now_or(now)
        with self.db.tx() as conn:
            cur = self._own_dataset(conn, dataset_id)
            if cur.state in TERMINAL_STATES:
                return cur
            extra: dict[str, Any] = {"n_samples": int(n_samples)}
            if checksum is not None:
                extra.update(checksum=checksum, sealed_at=t)
            if counts is not None:
                extra["counts"] = dict(counts)
            tr = Transition(device_t, t, cur.state, to_state, reason, actor)
            self._insert_transition(conn, dataset_id, cur, tr, extra, t)
        return self.get(dataset_id)

    # -- start-up -------------------------------------------------------------------------

    def interrupt_active(self, now: float | None = None) -> builtins.list[DatasetRow]:
        """Every dataset of this bench left armed or recording becomes ``interrupted`` (its
        samples kept; a torn last record is cut off and reported; other benches' active
        datasets are theirs: never touched).  Returns the changed datasets."""
        from benchd.samplefile import SampleFileError, recover

        t = now_or(now)
        changed: builtins.list[DatasetRow] = []
        for ds in self.list(states=sorted(ACTIVE_STATES), bench_id=self.db.bench_id):
            extra: dict[str, Any] = {}
            note = "no samples were recorded"
            path = ds.sample_path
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
            reason = f"daemon stopped unexpectedly while {ds.state}; {note}"
            tr = Transition(ds.end_device_t, t, ds.state, INTERRUPTED, reason, "recovery")
            with self.db.tx() as conn:
                cur = self._own_dataset(conn, ds.id)
                if cur.state != ds.state:
                    continue  # changed meanwhile
                self._insert_transition(conn, ds.id, cur, tr, extra, t)
            changed.append(self.get(ds.id, with_transitions=False))
        return changed

    def verify_sealed(self, campaign_id: int | None = None) -> builtins.list[SealedFileCheck]:
        """Recompute the sha256 of every checksummed sample file of this bench's datasets
        (another bench's files are on that bench's disk)."""
        from benchd.samplefile import file_sha256

        out = []
        for ds in self.list(campaign_id, bench_id=self.db.bench_id):
            if ds.checksum is None:
                continue
            path = ds.sample_path
            problem = ""
            if not path or not Path(path).exists():
                problem = f"sample file {path!r} is missing"
            elif file_sha256(path) != ds.checksum:
                problem = f"sample file {path} does not match its sha256 {ds.checksum}"
            out.append(SealedFileCheck(id=ds.id, ok=not problem, problem=problem))
        return out
