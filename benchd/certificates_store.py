"""The certificate register: one row per certificate of a solve and its lifecycle.

draft -> reviewed -> issued (-> superseded when a later certificate that names it is issued).
Each step records who (the token's actor name) and when.  Issuing freezes the HTML: the row
keeps the exact bytes and their sha256, and nothing of an issued row changes afterwards except
the register's note that a later certificate superseded it.  A certificate whose result
verdict is not "ok" is NOT VALID: it stays a draft (review and issue are refused, 409).

Rows live in the daemon's database (table ``certificates`` of :mod:`benchd.schema`), written
through the storage's transaction helper so SQLite's single writer is respected.
"""

from __future__ import annotations

import builtins
import hashlib
import time
from collections.abc import Callable
from typing import Any

from sqlalchemy import func, insert, select, update

from benchd import schema as S
from benchd.certificate import certificate_id
from benchd.storage import NotFound, StateConflict, Storage
from benchd.stores.db import new_id
from benchd.stores.rows import SolveRow


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _row(r: Any) -> dict[str, Any]:
    out = dict(r._mapping)
    out["valid"] = bool(out["valid"])
    return out


class CertificateStore:
    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self.engine = storage.engine

    # --- reading -----------------------------------------------------------------------
    def get(self, cert_id: int, with_html: bool = False) -> dict[str, Any]:
        with self.engine.connect() as conn:
            r = conn.execute(select(S.certificates).where(S.certificates.c.id == cert_id)).first()
        if r is None:
            raise NotFound("certificate", cert_id)
        out = _row(r)
        if not with_html:
            out.pop("html", None)
        return out

    def list(self, campaign_id: int | None = None, solve_id: int | None = None
             ) -> list[dict[str, Any]]:
        cols = [c for c in S.certificates.c if c.name != "html"]
        q = select(*cols).order_by(S.certificates.c.id)
        if campaign_id is not None:
            q = q.where(S.certificates.c.campaign_id == campaign_id)
        if solve_id is not None:
            q = q.where(S.certificates.c.solve_id == solve_id)
        with self.engine.connect() as conn:
            return [_row(r) for r in conn.execute(q)]

    def by_sha256(self, sha: str) -> dict[str, Any] | None:
        with self.engine.connect() as conn:
            r = conn.execute(select(S.certificates).where(S.certificates.c.sha256 == sha)).first()
        return None if r is None else _row(r)

    # --- lifecycle ---------------------------------------------------------------------
    def create(self, solve: SolveRow, verdict: str, reasons: builtins.list[str], actor: str,
               supersedes_id: int | None = None, now: float | None = None) -> dict[str, Any]:
        t = time.time() if now is None else now
        if supersedes_id is not None:
            old = self.get(supersedes_id)
            if old["status"] != "issued":
                raise StateConflict(
                    f"certificate {old['number']} is {old['status']}; only an issued "
                    "certificate can be superseded")
        with self.storage._tx() as conn:
            n = conn.execute(select(func.count()).select_from(S.certificates)
                             .where(S.certificates.c.solve_id == solve.id)).scalar_one()
            number = f"{certificate_id(solve.campaign_id, solve.id)}-{int(n) + 1}"
            res = conn.execute(insert(S.certificates).values(
                number=number, solve_id=solve.id, campaign_id=solve.campaign_id,
                status="draft", valid=int(verdict == "ok"), verdict=verdict,
                reasons=list(reasons), supersedes_id=supersedes_id, created_at=t,
                created_by=actor))
            cid = new_id(res)
            self.storage._audit(conn, actor, "create_certificate", f"certificate:{cid}",
                                {"solve_id": solve.id, "number": number,
                                 "verdict": verdict, "supersedes_id": supersedes_id}, t)
        return self.get(cid)

    def _refuse_invalid(self, c: dict[str, Any], step: str) -> None:
        if not c["valid"]:
            raise StateConflict(
                f"certificate {c['number']} is NOT VALID AS A CALIBRATION (verdict "
                f"{c['verdict']!r}: {'; '.join(c['reasons']) or 'no reason given'}); it "
                f"stays a draft and cannot be {step}")

    def review(self, cert_id: int, actor: str, now: float | None = None) -> dict[str, Any]:
        t = time.time() if now is None else now
        c = self.get(cert_id)
        self._refuse_invalid(c, "reviewed")
        self._step(c, "draft", "reviewed", {"reviewed_at": t, "reviewed_by": actor}, actor, t)
        return self.get(cert_id)

    def issue(self, cert_id: int, actor: str, render: Callable[[dict[str, Any]], str],
              now: float | None = None) -> dict[str, Any]:
        """Freeze the certificate: ``render(row)`` builds the HTML with the issue fields set;
        the bytes and their sha256 are stored, and a superseded certificate is marked."""
        t = time.time() if now is None else now
        c = self.get(cert_id)
        self._refuse_invalid(c, "issued")
        if c["status"] != "reviewed":
            raise StateConflict(
                f"certificate {c['number']} is {c['status']}; it is issued after review "
                "(draft -> reviewed -> issued)")
        html = render({**c, "status": "issued", "issued_at": t, "issued_by": actor})
        fields = {"issued_at": t, "issued_by": actor, "html": html, "sha256": sha256_text(html)}
        self._step(c, "reviewed", "issued", fields, actor, t)
        if c["supersedes_id"] is not None:
            with self.storage._tx() as conn:
                conn.execute(update(S.certificates)
                             .where(S.certificates.c.id == c["supersedes_id"])
                             .where(S.certificates.c.status == "issued")
                             .values(status="superseded", superseded_by_id=cert_id))
                self.storage._audit(conn, actor, "supersede_certificate",
                                    f"certificate:{c['supersedes_id']}",
                                    {"superseded_by_id": cert_id}, t)
        return self.get(cert_id)

    def _step(self, c: dict[str, Any], frm: str, to: str, fields: dict[str, Any], actor: str,
              t: float) -> None:
        if c["status"] != frm:
            raise StateConflict(
                f"certificate {c['number']} is {c['status']}; this step needs {frm!r} "
                "(draft -> reviewed -> issued; an issued certificate never changes)")
        with self.storage._tx() as conn:
            n = conn.execute(update(S.certificates)
                             .where(S.certificates.c.id == c["id"])
                             .where(S.certificates.c.status == frm)  # no double step
                             .values(status=to, **fields)).rowcount
            if n != 1:
                raise StateConflict(f"certificate {c['number']} changed meanwhile; reload it")
            self.storage._audit(conn, actor, f"{to}_certificate", f"certificate:{c['id']}",
                                {"number": c["number"]}, t)

    def verify(self, cert_id: int) -> dict[str, Any]:
        """Recompute the checksum of the stored HTML of an issued certificate."""
        c = self.get(cert_id, with_html=True)
        html = c.pop("html")
        if html is None:
            return {**c, "verified": False,
                    "message": f"certificate {c['number']} is {c['status']}, not issued: "
                    "nothing is frozen yet"}
        ok = sha256_text(html) == c["sha256"]
        return {**c, "verified": ok,
                "message": "the stored certificate matches its checksum" if ok
                else "the stored certificate does NOT match its checksum"}
