"""People's API tokens: added, listed, revoked and checked; only argon2 hashes at rest.

A token reads ``bdt_<id>_<secret>``: the id finds its row, so one argon2 verification (tens
of milliseconds by design) checks it, not one per person.  The secret is 32 random bytes
(``secrets.token_urlsafe``); the row keeps ``argon2id`` of the whole token (argon2-cffi's
RFC 9106 low-memory profile).  Every add and revoke is in the audit trail, naming who did it.
Rows live in table ``tokens`` of :mod:`benchd.schema` (migration 0100_people_tokens).
"""

from __future__ import annotations

import builtins
import hashlib
import re
import secrets
import threading
import time
from dataclasses import dataclass
from typing import Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import func, insert, select, update

from benchd import schema as S
from benchd.roles import parse_roles
from benchd.storage import InvalidInput, NotFound, StateConflict, Storage
from benchd.stores.db import new_id

TOKEN_RE = re.compile(r"^bdt_([1-9][0-9]{0,18})_([A-Za-z0-9_-]{20,100})$")
NAME_RE = re.compile(r"^[^\x00-\x1f\x7f]{1,100}$")
_HASHER = PasswordHasher()
# A verified token is remembered (by its sha256, in memory only) for this long, so that a
# page's burst of requests costs one argon2 verification; revocation is still checked on
# every request (it reads the row).
VERIFIED_TTL_S = 300.0


@dataclass(frozen=True)
class Person:
    """Who a request is from: the token's person and roles (``token_id`` None for the
    single shared token of a one-bench setup)."""

    name: str
    roles: tuple[str, ...]
    token_id: int | None


def _row(r: Any) -> dict[str, Any]:
    out = dict(r._mapping)
    out.pop("hash", None)
    out["active"] = out["revoked_at"] is None
    return out


class TokenStore:
    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self.engine = storage.engine
        self._verified: dict[str, tuple[int, float]] = {}
        self._lock = threading.Lock()

    # --- reading -----------------------------------------------------------------------
    def list(self) -> list[dict[str, Any]]:
        with self.engine.connect() as conn:
            return [_row(r) for r in conn.execute(select(S.tokens).order_by(S.tokens.c.id))]

    def get(self, token_id: int) -> dict[str, Any]:
        with self.engine.connect() as conn:
            r = conn.execute(select(S.tokens).where(S.tokens.c.id == token_id)).first()
        if r is None:
            raise NotFound("token", token_id)
        return _row(r)

    def any_active(self) -> bool:
        """True once a person's token exists: the shared token no longer opens the bench."""
        with self.engine.connect() as conn:
            n = conn.execute(select(func.count()).select_from(S.tokens)
                             .where(S.tokens.c.revoked_at.is_(None))).scalar_one()
        return int(n) > 0

    # --- lifecycle ---------------------------------------------------------------------
    def add(self, name: str, roles: builtins.list[str] | str, actor: str,
            now: float | None = None) -> tuple[dict[str, Any], str]:
        """A new token for ``name``; returns (row, the token) - the only time it is seen."""
        name = (name or "").strip()
        if not NAME_RE.match(name):
            raise InvalidInput("name: 1 to 100 printable characters (the person, as the "
                               "audit trail will name them)")
        try:
            rl = parse_roles(roles, "roles")
        except ValueError as err:
            raise InvalidInput(str(err)) from None
        t = time.time() if now is None else now
        secret = secrets.token_urlsafe(32)
        with self.storage._tx() as conn:
            # the hash covers the id, so the row is written first with a placeholder
            tid = new_id(conn.execute(insert(S.tokens).values(
                name=name, roles=rl, hash="", created_at=t, created_by=actor)))
            token = f"bdt_{tid}_{secret}"
            conn.execute(update(S.tokens).where(S.tokens.c.id == tid)
                         .values(hash=_HASHER.hash(token)))
            self.storage._audit(conn, actor, "add_token", f"token:{tid}",
                                {"name": name, "roles": rl}, t)
        return self.get(tid), token

    def revoke(self, token_id: int, actor: str, now: float | None = None) -> dict[str, Any]:
        t = time.time() if now is None else now
        row = self.get(token_id)
        if row["revoked_at"] is not None:
            raise StateConflict(f"token {token_id} of {row['name']} is already revoked")
        with self.storage._tx() as conn:
            conn.execute(update(S.tokens).where(S.tokens.c.id == token_id)
                         .values(revoked_at=t, revoked_by=actor))
            self.storage._audit(conn, actor, "revoke_token", f"token:{token_id}",
                                {"name": row["name"]}, t)
        with self._lock:
            self._verified = {k: v for k, v in self._verified.items() if v[0] != token_id}
        return self.get(token_id)

    # --- checking ----------------------------------------------------------------------
    def verify(self, token: str) -> Person | None:
        """The person of an active token, else None (constant work per id: one argon2)."""
        m = TOKEN_RE.match(token or "")
        if m is None:
            return None
        tid = int(m.group(1))
        with self.engine.connect() as conn:
            r = conn.execute(select(S.tokens).where(S.tokens.c.id == tid)).first()
        if r is None or r.revoked_at is not None:
            return None
        key = hashlib.sha256(token.encode()).hexdigest()
        now = time.monotonic()
        with self._lock:
            hit = self._verified.get(key)
        if hit is None or hit[0] != tid or now - hit[1] > VERIFIED_TTL_S:
            try:
                _HASHER.verify(r.hash, token)
            except (VerificationError, InvalidHashError):
                return None
            with self._lock:
                if len(self._verified) > 1000:
                    self._verified.clear()
                self._verified[key] = (tid, now)
        return Person(r.name, tuple(r.roles), tid)
