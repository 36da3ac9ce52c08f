"""Campaigns: create (campaign.json fields without ``datasets``), list, get, zip import/export.

The body is validated twice: its shape by the pydantic models below (422 with field errors),
then its meaning by the solver's own campaign.json parser inside ``Storage.create_campaign``
(422 naming the field), so the daemon accepts exactly what ``benchd solve`` accepts.
"""

from __future__ import annotations

import time
import uuid
from typing import Any, Literal

from fastapi import HTTPException, Request, Response, UploadFile, status
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from benchd.api.contract import Router
from benchd.deps import Actor, Id, StorageDep
from benchd.downloads import spooled, stream
from benchd.storage import Storage
from benchd.stores.rows import (
    CampaignDetail,
    CampaignRow,
    CampaignView,
    CampaignWithDatasets,
    SolveBrief,
)

router = Router(tags=["campaigns"])


class ImuIn(BaseModel):
    serial: str = Field(min_length=1, max_length=200)
    model: str = Field(min_length=1, max_length=200)


class SiteIn(BaseModel):
    latitude_deg: float = Field(ge=-90, le=90)
    longitude_deg: float = Field(ge=-180, le=360)
    height_m: float = Field(ge=-1000, le=20000)


class PlateIn(BaseModel):
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


Axes3 = list[float] | None


class NoiseIn(BaseModel):
    arw_deg_per_sqrt_h: float = Field(ge=0)
    vrw_m_per_s_per_sqrt_h: float = Field(ge=0)
    plate_repeatability_arcsec: float = Field(ge=0)
    relock_repeatability_arcsec: float | None = Field(None, ge=0)
    # optional bias noise per axis [x, y, z] (docs/formats.md); checked by the solver's parser
    gyro_bias_instability_deg_per_h: Axes3 = None
    gyro_rate_random_walk_deg_per_h_per_sqrt_h: Axes3 = None
    accel_bias_instability_ug: Axes3 = None
    accel_random_walk_m_per_s2_per_sqrt_s: Axes3 = None


class CampaignIn(BaseModel):
    """campaign.json without ``datasets`` (the bench records those); extra keys are kept."""

    model_config = ConfigDict(extra="allow")
    format: Literal["benchd-campaign/1"] = "benchd-campaign/1"  # solver.io.campaign.FORMAT
    name: str = Field("", max_length=200)
    imu: ImuIn
    site: SiteIn
    sample_kind: Literal["rate", "increment"]
    sample_rate_hz: float = Field(gt=0, le=100000)
    plates: dict[str, PlateIn] = Field(min_length=1)
    noise: NoiseIn
    initial_calibration: dict[str, Any]
    plan: dict[str, Any] | str | None = Field(
        None, description="the plan the campaign follows: a benchd-plan/1 document, or the "
        "name of a built-in plan (stored as its document); its plates must be campaign plates")
    noise_report: dict[str, Any] | None = Field(
        None, description="the noise model from a noise report: a benchd-noise/1 document "
        "(uploaded), or {\"dataset_id\": N} for the report of a complete static run stored "
        "here; stored with the campaign (without its Allan curves)")


def reject_datasets(spec: dict[str, Any]) -> None:
    if "datasets" in spec:
        raise HTTPException(
            status.HTTP_422_UNPROCESSABLE_CONTENT,
            detail="campaign.datasets: not accepted here; datasets are recorded by the bench "
            "(POST /api/campaigns/{id}/datasets) or imported with the campaign zip",
        )


def _resolve_plan(spec: dict[str, Any]) -> None:
    """No plan: no key (a campaign without a plan is stored as before); a built-in plan's
    name: its document.  The document itself is checked with the campaign by the storage."""
    plan = spec.get("plan")
    if plan is None:
        spec.pop("plan", None)
    elif isinstance(plan, str):
        from solver.io.plan import builtin_names, plan_to_dict, read_builtin

        if plan not in builtin_names():
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                                detail=f"campaign.plan: unknown plan {plan!r}; built-in plans: "
                                       f"{', '.join(builtin_names())} (or give a benchd-plan/1 "
                                       "document)")
        spec["plan"] = plan_to_dict(read_builtin(plan))


def _resolve_noise_report(storage: Storage, spec: dict[str, Any]) -> None:
    """No report: no key (stored as before); ``{"dataset_id": N}``: that static run's
    report; a document: kept.  Either is stored compact and checked by the storage."""
    from solver.noise import compact_report

    rep = spec.get("noise_report")
    if rep is None:
        spec.pop("noise_report", None)
        return
    if set(rep) == {"dataset_id"}:
        did = rep["dataset_id"]
        if isinstance(did, bool) or not isinstance(did, int) or did < 1:
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                                detail=f"campaign.noise_report.dataset_id: expected a dataset "
                                       f"id (integer >= 1), got {did!r}")
        from benchd.api.noise import static_run_report

        rep = static_run_report(storage, did)[0]
    spec["noise_report"] = compact_report(rep)


def _campaign_or_404(storage: Storage, campaign_id: int) -> CampaignDetail:
    return storage.get_campaign(campaign_id)  # NotFound -> 404 (app exception handler)


@router.post("/api/campaigns", status_code=status.HTTP_201_CREATED, name="create")
def create_campaign(body: CampaignIn, storage: StorageDep, actor: Actor) -> CampaignDetail:
    spec = body.model_dump()
    reject_datasets(spec)
    _resolve_plan(spec)
    _resolve_noise_report(storage, spec)
    spec["noise"] = {k: v for k, v in spec["noise"].items() if v is not None}
    # The storage validates the meaning with the solver's own parser (InvalidInput -> 422).
    return storage.create_campaign(spec, actor=actor)


@router.get("/api/campaigns", name="list")
def list_campaigns(storage: StorageDep) -> list[CampaignRow]:
    return storage.list_campaigns()


@router.get("/api/campaigns/{campaign_id}", name="get")
def get_campaign(campaign_id: Id, storage: StorageDep) -> CampaignView:
    c = _campaign_or_404(storage, campaign_id)
    return CampaignView(
        **dict(c), datasets=storage.list_datasets(campaign_id),
        solves=[SolveBrief(id=s.id, status=s.status, progress=s.progress,
                           created_at=s.created_at) for s in storage.list_solves(campaign_id)])


@router.post("/api/campaigns/import", status_code=status.HTTP_201_CREATED, name="import")
async def import_campaign(
    file: UploadFile, request: Request, storage: StorageDep, actor: Actor
) -> CampaignWithDatasets:
    """Import a campaign zip.  The upload is already spooled to a temporary file; the zip
    is extracted, validated and written in a worker thread (the event loop, the live stream
    and /api/health keep running), with ``import`` events on /api/events giving progress
    (``stage`` extract/validate/write/store, ``done`` of ``total``)."""
    from benchd import campaign_zip

    limit = request.app.state.settings.max_import_bytes
    if file.size is not None and file.size > limit:
        raise HTTPException(status.HTTP_413_CONTENT_TOO_LARGE,
                            detail=f"zip of {file.size} bytes; at most {limit} are accepted")
    hub = request.app.state.hub
    ident = uuid.uuid4().hex[:12]
    last = [0.0]

    def progress(stage: str, done: int, total: int) -> None:
        now = time.monotonic()
        if now - last[0] >= 0.2 or done == 0:  # throttled
            last[0] = now
            hub.publish("import", {"id": ident, "file": file.filename, "stage": stage,
                                   "done": done, "total": total})

    def work() -> CampaignWithDatasets:
        try:
            cid = campaign_zip.import_zip(storage, file.file, actor=actor, progress=progress)
        except ValueError as err:
            hub.publish("import", {"id": ident, "file": file.filename, "stage": "failed",
                                   "error": str(err)})
            raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT,
                                detail=str(err)) from None
        c = CampaignWithDatasets(**dict(_campaign_or_404(storage, cid)),
                                 datasets=storage.list_datasets(cid))
        hub.publish("import", {"id": ident, "file": file.filename, "stage": "done",
                               "campaign_id": cid})
        return c

    return await run_in_threadpool(work)


@router.get("/api/campaigns/{campaign_id}/export", response_class=Response, name="export")
def export_campaign(campaign_id: Id, storage: StorageDep, request: Request) -> Response:
    """The campaign zip, written to a temporary file in bounded memory (each sealed file
    verified first: 409 when one was changed), then streamed."""
    _campaign_or_404(storage, campaign_id)
    from benchd import campaign_zip

    slots = request.app.state.downloads
    slots.take()
    try:
        body, size = spooled(lambda fh: campaign_zip.write_campaign_zip(
            storage, campaign_id, fh), None)
    except ValueError as err:
        slots.give()
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(err)) from None
    except BaseException:
        slots.give()
        raise
    return stream(slots, body, "application/zip", f"campaign-{campaign_id}.zip", size)
