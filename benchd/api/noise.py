"""Noise reports of static runs.

GET /api/datasets/{id}/noise       -> the ``benchd-noise/1`` report of a complete static run
GET /api/datasets/{id}/noise.yaml  -> its Kalibr imu.yaml

Computed from the sealed sample file on first request (then kept beside it); 409 when the
dataset is not a static run or not complete (the detail says which), 422 when the record
cannot be analysed (too short, a gap).
"""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException, Response, status
from fastapi.concurrency import run_in_threadpool

from benchd.api.contract import Router
from benchd.api.schemas_status import NoiseReport
from benchd.deps import Id, StorageDep
from benchd.noise_run import dataset_kind, noise_report
from benchd.samplefile import SampleFileError
from benchd.storage import Storage

router = Router(tags=["datasets"])


async def _report(storage: Storage, dataset_id: int) -> tuple[dict[str, Any], str]:
    return await run_in_threadpool(static_run_report, storage, dataset_id)


def static_run_report(storage: Storage, dataset_id: int) -> tuple[dict[str, Any], str]:
    """(report, YAML) of a complete static run; HTTP errors naming what is wrong."""
    row = storage.get_dataset(dataset_id, with_transitions=False)  # 404
    ds_kind = dataset_kind(row)
    if ds_kind != "static":
        raise HTTPException(status.HTTP_409_CONFLICT,
                            detail=f"dataset {dataset_id} is a {ds_kind!r} dataset; noise reports "
                            "are for static runs (kind 'static')")
    if row.state != "complete" or not row.sample_path:
        raise HTTPException(status.HTTP_409_CONFLICT,
                            detail=f"dataset {dataset_id} is {row.state!r}; its noise report "
                            "is available once the static run is complete")
    from solver.earth import Site

    site = storage.get_campaign(row.campaign_id).site
    gravity = float(Site(**site).gravity)
    try:
        return noise_report(row, gravity)
    except (SampleFileError, ValueError) as err:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_ENTITY,
                            detail=f"dataset {dataset_id}: {err}") from None


@router.get("/api/datasets/{dataset_id}/noise", name="noise", response_model=NoiseReport)
async def dataset_noise(dataset_id: Id, storage: StorageDep) -> dict[str, Any]:
    doc, _ = await _report(storage, dataset_id)
    return doc


@router.get("/api/datasets/{dataset_id}/noise.yaml", response_class=Response, name="noise_yaml")
async def dataset_noise_yaml(dataset_id: Id, storage: StorageDep) -> Response:
    _, text = await _report(storage, dataset_id)
    return Response(text, media_type="application/yaml",
                    headers={"Content-Disposition":
                             f'attachment; filename="ds{dataset_id:04d}-imu.yaml"'})
