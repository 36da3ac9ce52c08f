"""FastAPI dependencies as ``Annotated`` aliases (the FastAPI "bigger applications" layout).

Everything the routers use lives on ``app.state`` (set by the lifespan in :mod:`benchd.app`);
tests replace pieces through ``app.dependency_overrides`` or by building the app with other
settings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, HTTPException, Path, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from benchd.events import EventHub
from benchd.job_protocol import Jobs
from benchd.settings import Settings
from benchd.storage import Storage

if TYPE_CHECKING:
    from benchd.bench import Bench


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_storage(request: Request) -> Storage:
    return request.app.state.storage


def get_hub(request: Request) -> EventHub:
    return request.app.state.hub


def get_jobs(request: Request) -> Jobs:
    return request.app.state.jobs


def get_bench(request: Request) -> Bench:
    return request.app.state.bench


_bearer = HTTPBearer(auto_error=False, description="the token printed by `benchd serve`")


def require_token(
    request: Request,
    settings: Annotated[Settings, Depends(get_settings)],
    creds: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> str:
    """Every POST needs ``Authorization: Bearer <token>``: the shared token of a one-bench
    setup or a person's own (:mod:`benchd.auth`), whose role must allow the route (403
    naming the role).  Never logged.  Returns the actor name recorded in transitions and
    the audit log (the person's name)."""
    from benchd.auth import authenticate, authorize

    if creds is None or creds.scheme.lower() != "bearer":
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing 'Authorization: Bearer <token>' header (the token is printed by "
            "`benchd serve` in the page URL)",
            headers={"WWW-Authenticate": "Bearer"},
        )
    person = authenticate(request, creds.credentials, settings.token)
    authorize(request, person)
    return person.name


SettingsDep = Annotated[Settings, Depends(get_settings)]
StorageDep = Annotated[Storage, Depends(get_storage)]
HubDep = Annotated[EventHub, Depends(get_hub)]
JobsDep = Annotated[Jobs, Depends(get_jobs)]
BenchDep = Annotated["Bench", Depends(get_bench)]
Actor = Annotated[str, Depends(require_token)]

# Row ids are 64-bit in the database: a larger path id is a 422, never a driver overflow (500).
Id = Annotated[int, Path(ge=1, le=2**63 - 1, description="row id")]
