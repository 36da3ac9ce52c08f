"""The audit trail: every mutating action, who did it, on what (written inside the
transaction of the change it records)."""

from __future__ import annotations

from typing import Any

from sqlalchemy import Connection, insert, select

from benchd import schema as S
from benchd.stores.db import Database, now_or, row_dict
from benchd.stores.rows import AuditRow


class AuditStore:
    def __init__(self, db: Database) -> None:
        self.db = db

    def write(
        self, conn: Connection, actor: str, action: str, target: str, detail: Any, now: float
    ) -> None:
        """One audit row, in the caller's transaction ``conn``."""
        if action == "solve_status" and target.startswith("solve:"):
            # A solve's status is changed by the daemon or a worker, on behalf of the
            # person who submitted it: the row names both (actor = machine, for = person).
            owner = conn.execute(select(S.solves.c.created_by).where(
                S.solves.c.id == int(target.split(":", 1)[1]))).scalar()
            detail = {**(detail or {}), "for": owner}
        conn.execute(
            insert(S.audit).values(
                at=now, actor=actor, action=action, target=target, detail=detail or {},
                bench_id=self.db.bench_id,
            )
        )

    def record(
        self, actor: str, action: str, target: str = "", detail: Any = None,
        now: float | None = None,
    ) -> None:
        """One audit row in a transaction of its own."""
        with self.db.tx() as conn:
            self.write(conn, actor, action, target, detail, now_or(now))

    def list(self, limit: int = 100, target: str | None = None) -> list[AuditRow]:
        """The latest rows first."""
        q = select(S.audit).order_by(S.audit.c.id.desc()).limit(limit)
        if target is not None:
            q = q.where(S.audit.c.target == target)
        with self.db.read() as conn:
            return [AuditRow.model_validate(row_dict(r)) for r in conn.execute(q)]
