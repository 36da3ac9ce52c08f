"""Solves: the campaign, the exact inputs (dataset ids and checksums), options and software
version, then status, progress, result or error.  Lab-wide; a solve names the bench that
submitted it.  The queue's columns (job, lease) are written by :mod:`benchd.solve_queue`."""

from __future__ import annotations

import builtins
from collections.abc import Mapping
from typing import Any

from sqlalchemy import insert, select, update

from benchd import schema as S
from benchd.stores.audit import AuditStore
from benchd.stores.campaigns import CampaignStore
from benchd.stores.db import Database, new_id, now_or, row_dict
from benchd.stores.errors import InvalidInput, NotFound
from benchd.stores.rows import SolveRow

SOLVE_FIELDS = ("status", "progress", "message", "result", "error", "started_at",
                "finished_at")
# The queue's job document (benchd/solve_queue.py) is the worker's input, not a field of
# the solve as the API shows it.
_COLUMNS = [c for c in S.solves.c if c.name != "job"]


class SolveStore:
    def __init__(self, db: Database, audit: AuditStore, campaigns: CampaignStore) -> None:
        self.db, self.audit, self.campaigns = db, audit, campaigns

    def create(
        self, campaign_id: int, options: Mapping[str, Any], inputs: Any,
        software_version: str, actor: str = "api", now: float | None = None,
    ) -> SolveRow:
        """A queued solve of the campaign (NotFound for an unknown campaign)."""
        self.campaigns.get(campaign_id)
        t = now_or(now)
        with self.db.tx() as conn:
            res = conn.execute(insert(S.solves).values(
                campaign_id=campaign_id, status="queued", progress=0.0, message="",
                options=dict(options), inputs=inputs, software_version=software_version,
                created_at=t, created_by=actor, bench_id=self.db.bench_id,
            ))
            sid = new_id(res)
            self.audit.write(conn, actor, "create_solve", f"solve:{sid}",
                             {"campaign_id": campaign_id, "options": dict(options)}, t)
        return self.get(sid)

    def update(
        self, solve_id: int, actor: str = "daemon", now: float | None = None, **fields: Any
    ) -> SolveRow:
        """Update any of status, progress, message, result, error, started_at, finished_at.
        Status changes are audited; progress updates are not (too many)."""
        bad = sorted(set(fields) - set(SOLVE_FIELDS))
        if bad:
            raise InvalidInput(f"solve: unknown fields {bad}; allowed {list(SOLVE_FIELDS)}")
        status = fields.get("status")
        if status is not None and status not in S.SOLVE_STATUSES:
            raise InvalidInput(f"solve.status: {status!r} is not one of {list(S.SOLVE_STATUSES)}")
        t = now_or(now)
        with self.db.tx() as conn:
            cur = conn.execute(select(S.solves.c.status).where(S.solves.c.id == solve_id)).first()
            if cur is None:
                raise NotFound("solve", solve_id)
            if fields:
                conn.execute(update(S.solves).where(S.solves.c.id == solve_id).values(**fields))
            if status is not None and status != cur[0]:
                self.audit.write(conn, actor, "solve_status", f"solve:{solve_id}",
                                 {"from": cur[0], "to": status, "error": fields.get("error")}, t)
        return self.get(solve_id)

    def get(self, solve_id: int) -> SolveRow:
        with self.db.read() as conn:
            r = conn.execute(select(*_COLUMNS).where(S.solves.c.id == solve_id)).first()
        if r is None:
            raise NotFound("solve", solve_id)
        return SolveRow.model_validate(row_dict(r))

    def list(self, campaign_id: int | None = None) -> list[SolveRow]:
        q = select(*_COLUMNS).order_by(S.solves.c.id)
        if campaign_id is not None:
            q = q.where(S.solves.c.campaign_id == campaign_id)
        with self.db.read() as conn:
            return [SolveRow.model_validate(row_dict(r)) for r in conn.execute(q)]

    def fail_unfinished(self, solve_queue: bool = False, now: float | None = None
                        ) -> builtins.list[SolveRow]:
        """At start-up: every queued or running solve this bench submitted becomes
        ``failed`` -- except, with ``solve_queue`` (PostgreSQL, benchd/solve_queue.py),
        those in the queue: a worker runs or re-runs them.  Returns the failed solves."""
        t = now_or(now)
        queued: set[int] = set()
        if solve_queue:
            with self.db.read() as conn:
                queued = {int(i) for i, in conn.execute(
                    select(S.solves.c.id).where(S.solves.c.job.is_not(None)))}
        out = []
        for sv in self.list():
            if (sv.status in ("queued", "running") and sv.bench_id == self.db.bench_id
                    and sv.id not in queued):
                out.append(self.update(
                    sv.id, actor="recovery", now=t, status="failed", finished_at=t,
                    error=f"daemon restarted while the solve was {sv.status}",
                ))
        return out
