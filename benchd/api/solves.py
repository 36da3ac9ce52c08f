"""Solves: start (202), status with progress and result, cancel (certificates and lists:
:mod:`benchd.api.certificates`, :mod:`benchd.api.history`).

What a solve is tied to (its exact inputs, options, software) is built by
:mod:`benchd.solve_service`; the options are those of ``benchd solve`` (docs/api.md).
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import HTTPException, status
from pydantic import BaseModel, ConfigDict, Field

from benchd.api.contract import Router
from benchd.api.schemas import SolveCancelled, SolveStarted
from benchd.deps import Actor, Id, JobsDep, StorageDep
from benchd.jobs import FINAL
from benchd.solve_service import start_solve as start
from benchd.solve_spec import SolveChoices
from benchd.storage import Storage
from benchd.stores.rows import SolveRow

router = Router(tags=["solves"])


class SolveIn(BaseModel):
    """The options of ``benchd solve`` (solver/cli/solve.py), with its defaults."""

    model_config = ConfigDict(extra="forbid")
    mode: Literal["gauss-newton", "paper"] = "gauss-newton"
    velocity_only: bool = False
    noise: Literal["measured", "declared"] = Field(
        "measured", description="weights from the noise measured in the rest windows, or "
        "from the campaign's declared noise model")
    keep_outliers: bool = Field(
        False, description="report datasets that fail the outlier test but keep them")
    gravity_sigma_mgal: float = Field(
        5.0, ge=0, le=1e6, description="1 sigma assumed for normal gravity when the site has "
        "no surveyed gravity (mGal)")
    max_temperature_span_c: float | None = Field(
        None, gt=0, le=1000, description="warn when the datasets' temperatures span more "
        "(°C; default: the solver's, 2)")

    def choices(self) -> SolveChoices:
        return SolveChoices(**self.model_dump())


def _solve_or_404(storage: Storage, solve_id: int) -> SolveRow:
    return storage.get_solve(solve_id)  # NotFound -> 404 (app exception handler)


@router.post("/api/campaigns/{campaign_id}/solves", status_code=status.HTTP_202_ACCEPTED,
             name="start", response_model=SolveStarted)
def start_solve(
    campaign_id: Id, body: SolveIn, storage: StorageDep, jobs: JobsDep, actor: Actor
) -> dict[str, Any]:
    # NothingToSolve (no complete dataset) -> 409
    started = start(storage, jobs, campaign_id, body.choices(), actor)
    sid = started.solve_id
    return {"id": sid, "status": "queued", "url": f"/api/solves/{sid}",
            "inputs": started.spec.inputs, "options": started.spec.options.to_dict()}


@router.get("/api/solves/{solve_id}", name="get")
def get_solve(solve_id: Id, storage: StorageDep, jobs: JobsDep) -> SolveRow:
    s = _solve_or_404(storage, solve_id)
    live = jobs.get(str(solve_id))
    if live is not None and live.status not in FINAL:  # fresher than the throttled store
        s = s.model_copy(update={"status": live.status, "progress": live.progress,
                                 "message": live.message})
    if s.status != "done":
        s = s.model_copy(update={"result": None})
    return s


@router.post("/api/solves/{solve_id}/cancel", name="cancel", response_model=SolveCancelled)
def cancel_solve(solve_id: Id, storage: StorageDep, jobs: JobsDep, actor: Actor
                 ) -> dict[str, Any]:
    s = _solve_or_404(storage, solve_id)
    if s.status in FINAL or jobs.get(str(solve_id)) is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"solve {solve_id} is {s.status}; only queued or running solves can be "
            "cancelled",
        )
    try:
        st = jobs.cancel(str(solve_id))
    except ValueError as err:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(err)) from None
    storage.audit(actor, "cancel_solve", f"solve:{solve_id}", {})
    return {"id": solve_id, "status": st.status, "message": st.message}
