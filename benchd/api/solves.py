"""Solves: start (202), status with progress and result, cancel (certificates and lists:
:mod:`benchd.api.certificates`, :mod:`benchd.api.history`).

A solve is tied to its exact inputs: the ids and sha256 checksums of the campaign's complete
datasets at submission time, the options and the software version (stored with the solve;
the worker re-verifies every checksum before it reads a file).
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import HTTPException, status
from pydantic import BaseModel, ConfigDict

from benchd.api.contract import Router
from benchd.api.schemas import SolveCancelled, SolveRow, SolveStarted
from benchd.certificate import software_version
from benchd.deps import Actor, Id, JobsDep, StorageDep
from benchd.jobs import FINAL, solve_campaign_job
from benchd.names import dataset_name
from benchd.noise_run import is_static

router = Router(tags=["solves"])


class SolveIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    mode: Literal["gauss-newton", "paper"] = "gauss-newton"
    velocity_only: bool = False


def _solve_or_404(storage: Any, solve_id: int) -> dict[str, Any]:
    return storage.get_solve(solve_id)  # NotFound -> 404 (app exception handler)


def dataset_file_name(d: dict[str, Any]) -> str:
    return f"{dataset_name(d['id'])}.csv"


@router.post("/api/campaigns/{campaign_id}/solves", status_code=status.HTTP_202_ACCEPTED,
             name="start", response_model=SolveStarted)
def start_solve(
    campaign_id: Id, body: SolveIn, storage: StorageDep, jobs: JobsDep, actor: Actor
) -> dict[str, Any]:
    camp = storage.get_campaign(campaign_id)
    # static noise runs (benchd.noise_run) are not calibration datasets
    complete = [d for d in storage.list_datasets(campaign_id)
                if d["state"] == "complete" and not is_static(d)]
    if not complete:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"campaign {campaign_id} has no complete datasets to solve; record some first",
        )
    options = body.model_dump()
    software = software_version()
    entries = [
        {
            "id": d["id"],
            "file": dataset_file_name(d),
            "plate": d["plate"],
            "path": d["sample_path"],
            "sha256": d["checksum"],
        }
        for d in complete
    ]
    inputs = [{k: e[k] for k in ("id", "file", "plate", "sha256")} for e in entries]
    solve_id = storage.create_solve(
        campaign_id, options=options, inputs=inputs, software_version=software["version"],
        actor=actor,
    )["id"]
    spec = {"campaign": camp["spec"], "datasets": entries, "options": options,
            "software": software}
    jobs.submit(str(solve_id), solve_campaign_job, spec)
    return {"id": solve_id, "status": "queued", "url": f"/api/solves/{solve_id}",
            "inputs": inputs, "options": options}


@router.get("/api/solves/{solve_id}", name="get", response_model=SolveRow)
def get_solve(solve_id: Id, storage: StorageDep, jobs: JobsDep) -> dict[str, Any]:
    s = _solve_or_404(storage, solve_id)
    live = jobs.get(str(solve_id))
    if live is not None and live.status not in FINAL:  # fresher than the throttled store
        s.update(status=live.status, progress=live.progress, message=live.message)
    if s["status"] != "done":
        s["result"] = None
    return s


@router.post("/api/solves/{solve_id}/cancel", name="cancel", response_model=SolveCancelled)
def cancel_solve(solve_id: Id, storage: StorageDep, jobs: JobsDep, actor: Actor) -> dict:
    s = _solve_or_404(storage, solve_id)
    if s["status"] in FINAL or jobs.get(str(solve_id)) is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"solve {solve_id} is {s['status']}; only queued or running solves can be "
            "cancelled",
        )
    try:
        st = jobs.cancel(str(solve_id))
    except ValueError as err:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(err)) from None
    storage.audit(actor, "cancel_solve", f"solve:{solve_id}", {})
    return {"id": solve_id, "status": st.status, "message": st.message}
