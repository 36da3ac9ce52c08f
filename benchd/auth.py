"""Who sent a request, and whether their role allows the route (issue 13 item 3).

Two modes, chosen by the database:

* **one bench, one token** (no person's token exists): the shared token of the settings
  (printed by `benchd serve`) opens every route, as before; the audit trail says
  ``technician``.
* **people** (once `benchd token add` has added one): each person's own token
  (:mod:`benchd.tokens_store`), checked against its argon2 hash; the route's role
  (:mod:`benchd.roles`) must be among the token's roles, else 403 naming the role needed.
  The shared token is refused then (401 saying why), so nothing is done unnamed.

The actor returned is the person's name: every state change the route makes is recorded
under it (transitions, audit, certificates' reviewed/issued by).
"""

from __future__ import annotations

import secrets
from typing import Any

from fastapi import HTTPException, Request, status

from benchd.roles import ROLES, role_needed
from benchd.tokens_store import Person, TokenStore

SHARED_ACTOR = "technician"  # the single-token mode's actor, as before people existed


def token_store(request: Request) -> TokenStore:
    """The app's token store (made on first use, for the storage the lifespan opened)."""
    state = request.app.state
    storage = state.storage
    ts = getattr(state, "tokens", None)
    if ts is None or ts.storage is not storage:
        ts = TokenStore(storage)
        state.tokens = ts
    return ts


def _unauthorized(detail: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, detail=detail,
                         headers={"WWW-Authenticate": "Bearer"})


def authenticate(request: Request, presented: str, shared: str | None) -> Person:
    ts = token_store(request)
    if presented.startswith("bdt_"):
        person = ts.verify(presented)
        if person is None:
            raise _unauthorized("invalid or revoked token")
        return person
    if shared and secrets.compare_digest(presented.encode(), shared.encode()):
        if ts.any_active():
            raise _unauthorized(
                "this bench has per-person tokens: the shared token of `benchd serve` is off; "
                "use your own token (an admin adds one with `benchd token add NAME --role R`)")
        return Person(SHARED_ACTOR, ROLES, None)
    raise _unauthorized("invalid bearer token")


def authorize(request: Request, person: Person) -> None:
    """403 unless the person holds the role the matched route needs."""
    route: Any = request.scope.get("route")
    path = getattr(route, "path", request.url.path)
    needed = role_needed(request.method, path)
    if needed not in person.roles:
        raise HTTPException(
            status.HTTP_403_FORBIDDEN,
            detail=f"{request.method} {path} needs the role '{needed}'; the token of "
                   f"{person.name} has {', '.join(person.roles)}")
