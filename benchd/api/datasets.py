"""Datasets: arm one on a plate, technician actions, state, samples as campaign CSV.

POST /api/campaigns/{id}/datasets {"plate": name} -> 201, the new dataset in ``armed``;
with ``"kind": "static"`` (and optionally ``"duration_s"``) a static noise run.
POST /api/datasets/{id}/actions {"action": "locked"|"unlocked"|"abort"|"stop"} -> 200, or 409
naming the current state and the allowed actions (nothing changed); "stop" ends a static run.
GET  /api/datasets/{id}, GET /api/datasets/{id}/samples.csv.
"""

from __future__ import annotations

from typing import Any, Literal

from fastapi import HTTPException, Request, Response, status
from pydantic import BaseModel, ConfigDict, Field

from benchd.api.contract import Router
from benchd.api.schemas import DatasetView
from benchd.deps import Actor, BenchDep, Id
from benchd.downloads import stream

router = Router(tags=["datasets"])


class DatasetIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    plate: str = Field(min_length=1, max_length=200, description="a plate of the campaign")
    kind: Literal["plate", "static"] = Field(
        "plate", description="plate-to-plate dataset, or a static noise run")
    duration_s: float | None = Field(
        None, gt=0, le=30 * 86400,
        description="static run: device seconds to record (default: until 'stop')")


class ActionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    action: Literal["locked", "unlocked", "abort", "stop"]


@router.post("/api/campaigns/{campaign_id}/datasets", status_code=status.HTTP_201_CREATED,
             name="create", response_model=DatasetView)
def create_dataset(
    campaign_id: Id, body: DatasetIn, bench: BenchDep, actor: Actor
) -> dict[str, Any]:
    if body.duration_s is not None and body.kind != "static":
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY,
                            detail="duration_s: only for kind 'static'")
    return bench.arm(campaign_id, body.plate, actor, body.kind, body.duration_s)


@router.post("/api/datasets/{dataset_id}/actions", name="action", response_model=DatasetView)
def dataset_action(
    dataset_id: Id, body: ActionIn, bench: BenchDep, actor: Actor
) -> dict[str, Any]:
    return bench.action(dataset_id, body.action, actor)


@router.get("/api/datasets/{dataset_id}", name="get", response_model=DatasetView)
def get_dataset(dataset_id: Id, bench: BenchDep) -> dict[str, Any]:
    return bench.dataset_view(dataset_id)


@router.get("/api/datasets/{dataset_id}/samples.csv", response_class=Response, name="samples_csv")
def dataset_samples(dataset_id: Id, bench: BenchDep, request: Request) -> Response:
    """The dataset's samples as campaign CSV, streamed (bounded memory).  The sealed file
    is verified against its stored sha256 first: a changed file is refused (409)."""
    from benchd.samplefile import SampleFileError, csv_chunks, verify_sealed_file

    d, path = bench.sample_file(dataset_id)
    if path is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND,
                            detail=f"dataset {dataset_id}: no samples were recorded")
    slots = request.app.state.downloads
    slots.take()
    try:
        vf = verify_sealed_file(path, d.checksum)
        if vf.n_samples == 0:
            raise HTTPException(status.HTTP_404_NOT_FOUND,
                                detail=f"dataset {dataset_id}: no samples were recorded")
    except SampleFileError as err:
        slots.give()
        raise HTTPException(status.HTTP_409_CONFLICT,
                            detail=f"dataset {dataset_id}: {err}") from None
    except BaseException:
        slots.give()
        raise
    return stream(slots, csv_chunks(vf), "text/csv", f"ds{dataset_id:04d}.csv")
