"""IMUs: one row per serial number, made when a campaign first names it."""

from __future__ import annotations

from sqlalchemy import Connection, insert, select

from benchd import schema as S
from benchd.stores.db import Database, new_id, row_dict
from benchd.stores.rows import ImuRow


class ImuStore:
    def __init__(self, db: Database) -> None:
        self.db = db

    def id_for(self, conn: Connection, serial: str, model: str, now: float) -> int:
        """The IMU's id, its row made (in ``conn``'s transaction) if the serial is new."""
        r = conn.execute(select(S.imus.c.id).where(S.imus.c.serial == serial)).first()
        if r is not None:
            return int(r[0])
        res = conn.execute(insert(S.imus).values(serial=serial, model=model, created_at=now))
        return new_id(res)

    def list(self) -> list[ImuRow]:
        with self.db.read() as conn:
            return [ImuRow.model_validate(row_dict(r))
                    for r in conn.execute(select(S.imus).order_by(S.imus.c.id))]
