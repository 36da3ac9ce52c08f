"""History and setup for the page: lists of datasets and solves, a solve's result file, and
the bench's configuration (protocol limits, the device, a campaign template filled from it).

GET /api/datasets?campaign_id=&state=   datasets with their one name (``ds0037``)
GET /api/solves?campaign_id=             solves without their result body, with the verdict
GET /api/solves/{id}/result.json         the benchd-result/1 file of a done solve (download)
GET /api/bench/config                    limits, device, campaign template for the New form
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import HTTPException, Query, Response, status

from benchd.api.contract import Router
from benchd.api.schemas import DatasetSummary, SolveSummary
from benchd.api.schemas_status import BenchConfig
from benchd.bench import Bench
from benchd.deps import BenchDep, Id, SettingsDep, StorageDep
from benchd.names import dataset_name, verdict_of
from benchd.stores.rows import DatasetRow, SolveRow

router = Router()  # each route is tagged with its resource

OptId = Annotated[int | None, Query(ge=1, le=2**63 - 1)]


def dataset_summary(d: DatasetRow) -> dict[str, Any]:
    out = d.model_dump(exclude={"sample_path"})
    out["name"] = dataset_name(d.id)
    return out


def solve_summary(s: SolveRow, certificates: list[dict[str, Any]] | None = None
                  ) -> dict[str, Any]:
    r = s.result or {}
    out = s.model_dump(include={"id", "campaign_id", "status", "progress", "message",
                                "options", "software_version", "error", "created_at",
                                "started_at", "finished_at", "created_by"})
    out["n_inputs"] = len(s.inputs)
    out["inputs"] = [{**i, "name": dataset_name(i["id"])} for i in s.inputs]
    if s.status == "done" and r:
        verdict, reasons = verdict_of(r)
        out.update(verdict=verdict, reasons=reasons, converged=r.get("converged"),
                   chi2_dof=r.get("chi2_dof"), iterations=r.get("iterations"))
    else:
        out.update(verdict=None, reasons=[])
    if certificates is not None:
        out["certificates"] = [
            {k: c[k] for k in ("id", "number", "status", "valid")}
            for c in certificates if c["solve_id"] == s.id
        ]
    return out


@router.get("/api/datasets", tags=["datasets"], name="list",
            response_model=list[DatasetSummary])
def list_datasets(
    storage: StorageDep, campaign_id: OptId = None,
    state: Annotated[str | None, Query(max_length=20)] = None,
) -> list[dict[str, Any]]:
    if campaign_id is not None:
        storage.get_campaign(campaign_id)  # 404 for an unknown campaign
    rows = storage.list_datasets(campaign_id, [state] if state else None)
    return [dataset_summary(d) for d in rows]


@router.get("/api/solves", tags=["solves"], name="list", response_model=list[SolveSummary])
def list_solves(storage: StorageDep, campaign_id: OptId = None) -> list[dict[str, Any]]:
    from benchd.certificates_store import CertificateStore

    if campaign_id is not None:
        storage.get_campaign(campaign_id)
    certs = CertificateStore(storage).list(campaign_id=campaign_id)
    return [solve_summary(s, certs) for s in storage.list_solves(campaign_id)]


@router.get("/api/solves/{solve_id}/result.json", response_class=Response, tags=["solves"],
            name="result_file")
def solve_result_file(solve_id: Id, storage: StorageDep) -> Response:
    s = storage.get_solve(solve_id)
    if s.status != "done" or not s.result:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"solve {solve_id} is {s.status}; a result file exists only for a done "
            "solve")
    body = json.dumps(s.result, indent=1, allow_nan=False).encode()
    return Response(body, media_type="application/json", headers={
        "Content-Disposition": f'attachment; filename="solve-{solve_id}-result.json"'})


def _sim_template(bench: Bench, rate_hz: float | None) -> dict[str, Any] | None:
    """The simulated IMU describes its own campaign (site, plates, noise, serial)."""
    sim = bench.sim
    return None if sim is None else sim.campaign_fields(rate_hz=rate_hz)


@router.get("/api/bench/config", tags=["bench"], name="config", response_model=BenchConfig)
def bench_config(bench: BenchDep, settings: SettingsDep) -> dict[str, Any]:
    """What the page needs before any dataset: the protocol limits, the device's rate, kind
    and serial, and a campaign template that records on this device without edits."""
    dev = bench.device_status()
    rate = dev.get("rate_hz")
    sample_kind = dev.get("sample_kind")
    template: dict[str, Any] = {"sample_kind": sample_kind, "sample_rate_hz": rate}
    sim = _sim_template(bench, rate) if dev.get("simulated") else None
    if sim is not None:
        template = {k: v for k, v in sim.items() if k != "initial_calibration"}
        template["sample_kind"], template["sample_rate_hz"] = sample_kind, rate
    lab = settings.lab_identity()
    if lab["customer"]:
        template.setdefault("customer", lab["customer"])
    if lab["plate_certificates"]:
        template.setdefault("plate_certificates", lab["plate_certificates"])
    return {
        "limits": settings.protocol_limits(),
        "device": {"url": dev.get("url"), "simulated": dev.get("simulated"),
                   "connected": dev.get("connected"), "rate_hz": rate, "sample_kind": sample_kind,
                   "imu_serial": (template.get("imu") or {}).get("serial")},
        "campaign_template": template,
        "lab": {k: lab[k] for k in ("name", "address", "accreditation")},
    }
