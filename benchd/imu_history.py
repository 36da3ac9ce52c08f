"""Each IMU's calibration history, derived from the rows the bench already keeps.

An issued calibration is a certificate that was issued (status ``issued``, or ``superseded``
by a later one: it was issued all the same), of a done solve, of a campaign of an IMU
(``imus`` serial and model).  No table of its own: the certificate register, the solves and
the campaigns are the record, so the history can never disagree with them.

The parameters are the result's ``parameters`` list, carried generically (extra parameters
such as temperature coefficients come along).  :func:`compare_solves` is
:func:`solver.compare.compare_results` on two stored solves, labelled by the day each
calibration was issued (or, for a solve without an issued certificate, the day it finished).
"""

from __future__ import annotations

import datetime as dt
from typing import Any

from sqlalchemy import func, select

from benchd import schema as S
from benchd.storage import NotFound, StateConflict, Storage
from benchd.stores.rows import SolveRow
from solver.compare import Comparison, compare_results

ISSUED = ("issued", "superseded")
PARAM_KEYS = ("name", "unit", "estimate", "sigma", "determined")


def day(t: float | None) -> str:
    return "?" if t is None else dt.datetime.fromtimestamp(t, dt.UTC).date().isoformat()


def list_imus(storage: Storage) -> list[dict[str, Any]]:
    """Every IMU with its campaign count and issued calibrations (count, last)."""
    c, k, i = S.certificates, S.campaigns, S.imus
    issued = (select(k.c.imu_id.label("imu_id"), func.count(c.c.id).label("n"),
                     func.max(c.c.issued_at).label("last"))
              .select_from(c.join(k, c.c.campaign_id == k.c.id))
              .where(c.c.status.in_(ISSUED)).group_by(k.c.imu_id).subquery())
    camps = (select(k.c.imu_id.label("imu_id"), func.count(k.c.id).label("n"))
             .group_by(k.c.imu_id).subquery())
    q = (select(i.c.serial, i.c.model, i.c.created_at, camps.c.n.label("campaigns"),
                issued.c.n.label("calibrations"), issued.c.last.label("last_issued_at"))
         .select_from(i.outerjoin(camps, camps.c.imu_id == i.c.id)
                      .outerjoin(issued, issued.c.imu_id == i.c.id))
         .order_by(i.c.serial))
    with storage.engine.connect() as conn:
        rows = [dict(r._mapping) for r in conn.execute(q)]
    for r in rows:
        r["campaigns"] = int(r["campaigns"] or 0)
        r["calibrations"] = int(r["calibrations"] or 0)
    return rows


def calibrations(storage: Storage, serial: str) -> dict[str, Any]:
    """The IMU and its issued calibrations, oldest first, each with its parameters."""
    c, k, i, s = S.certificates, S.campaigns, S.imus, S.solves
    with storage.engine.connect() as conn:
        imu = conn.execute(select(i.c.serial, i.c.model).where(i.c.serial == serial)).first()
        if imu is None:
            raise NotFound("imu", serial)
        q = (select(c.c.id, c.c.number, c.c.status, c.c.valid, c.c.verdict, c.c.issued_at,
                    c.c.issued_by, c.c.reviewed_by, c.c.superseded_by_id, c.c.solve_id,
                    c.c.campaign_id, k.c.name.label("campaign_name"), s.c.finished_at,
                    s.c.result)
             .select_from(c.join(k, c.c.campaign_id == k.c.id)
                          .join(i, k.c.imu_id == i.c.id).join(s, c.c.solve_id == s.c.id))
             .where(i.c.serial == serial, c.c.status.in_(ISSUED))
             .order_by(c.c.issued_at, c.c.id))
        rows = conn.execute(q).all()
    out = []
    for r in rows:
        m = dict(r._mapping)
        result = m.pop("result") or {}
        m["valid"] = bool(m["valid"])
        m["day"] = day(m["issued_at"])
        m["parameters"] = [{key: p.get(key) for key in PARAM_KEYS}
                           for p in result.get("parameters") or [] if isinstance(p, dict)]
        out.append(m)
    return {"serial": imu.serial, "model": imu.model, "calibrations": out}


def _label(storage: Storage, solve: SolveRow) -> str:
    with storage.engine.connect() as conn:
        t = conn.execute(select(func.min(S.certificates.c.issued_at))
                         .where(S.certificates.c.solve_id == solve.id,
                                S.certificates.c.status.in_(ISSUED))).scalar()
    return day(t if t is not None else solve.finished_at)


def compare_solves(storage: Storage, a: int, b: int) -> tuple[Comparison, dict[str, Any]]:
    """(comparison, about A and B).  NotFound for an unknown solve, StateConflict for one
    not done; ValueError for two IMUs or a result without parameters."""
    solves = []
    for sid in (a, b):
        sv = storage.get_solve(sid)
        if sv.status != "done" or not sv.result:
            raise StateConflict(f"solve {sid} is {sv.status}: only a done solve's result "
                                "can be compared")
        solves.append(sv)
    serials = [storage.get_campaign(sv.campaign_id).imu_serial for sv in solves]
    if serials[0] != serials[1]:
        raise ValueError(f"solve {a} calibrated IMU {serials[0]!r} and solve {b} IMU "
                         f"{serials[1]!r}: compare calibrations of one IMU")
    la, lb = _label(storage, solves[0]), _label(storage, solves[1])
    cmp = compare_results(solves[0].result or {}, solves[1].result or {}, since=la, until=lb)
    about = {key: {"solve_id": sv.id, "campaign_id": sv.campaign_id, "label": lbl}
             for key, sv, lbl in (("a", solves[0], la), ("b", solves[1], lb))}
    return cmp, about
