"""Certificates: preview, register (draft -> reviewed -> issued), HTML, PDF, verification.

GET  /api/solves/{id}/certificate.html    preview of a done solve's certificate (not issued)
POST /api/solves/{id}/certificates        {"supersedes_id": int?} -> 201 draft in the register
GET  /api/certificates?campaign_id=&solve_id=
GET  /api/certificates/verify?sha256=HEX  which certificate a copy is, and its status
GET  /api/certificates/{id}               register row (no HTML)
POST /api/certificates/{id}/review        draft -> reviewed (409 for a NOT VALID draft)
POST /api/certificates/{id}/issue         reviewed -> issued: the HTML is frozen with its sha256
GET  /api/certificates/{id}/certificate.html   frozen bytes once issued, else rendered now
GET  /api/certificates/{id}/certificate.pdf    the same page printed by headless Chromium
                                               (503 with the reason when Chromium is absent)
GET  /api/certificates/{id}/verify        recomputes the frozen HTML's sha256
"""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import HTTPException, Query, Response, status
from fastapi.responses import HTMLResponse
from pydantic import BaseModel, ConfigDict, Field

from benchd.api.contract import Router
from benchd.api.schemas import CertificateRow, CertificateVerification
from benchd.certificate import render_certificate
from benchd.certificates_store import CertificateStore
from benchd.deps import Actor, Id, SettingsDep, StorageDep
from benchd.names import dataset_name, verdict_of
from benchd.samplefile import SampleFileError, read_samples
from benchd.storage import Storage
from benchd.stores.rows import DatasetDetail, SolveRow

router = Router(tags=["certificates"])

PDF_TIMEOUT_S = 60.0
RECORDING_STATES = ("plate_start", "ready", "motion", "plate_stop")


class CertificateIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    supersedes_id: int | None = Field(None, ge=1, le=2**63 - 1,
                                      description="an issued certificate this one replaces")


def _done_solve(storage: Storage, solve_id: int) -> SolveRow:
    s = storage.get_solve(solve_id)
    if s.status != "done" or not s.result:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"solve {solve_id} is {s.status}; a certificate exists only for a done "
            "solve")
    return s


def _temperature(path: str | None) -> dict[str, float] | None:
    """IMU temperature over a dataset from its sample file; None when not recorded."""
    if not path or not Path(path).exists():
        return None
    try:
        rec = read_samples(path).records
    except SampleFileError:
        return None
    if "temperature" not in (rec.dtype.names or ()):
        return None
    t = rec["temperature"][np.isfinite(rec["temperature"])]
    if not t.size:
        return None
    return {"mean_c": float(t.mean()), "min_c": float(t.min()), "max_c": float(t.max())}


def certificate_datasets(storage: Storage, solve: SolveRow) -> list[dict[str, Any]]:
    out = []
    for inp in solve.inputs:
        d: DatasetDetail | None
        try:
            d = storage.get_dataset(inp["id"])
        except LookupError:
            d = None
        # Measured on this bench: the protocol went through its rests.  An imported dataset has
        # one armed -> complete transition at the import instant, which is no measurement date.
        trs = d.transitions if d is not None else []
        recorded = any(tr.to_state in RECORDING_STATES for tr in trs)
        hosts = [tr.host_t for tr in trs] if recorded else []
        out.append({
            "name": dataset_name(inp["id"]), "plate": inp["plate"],
            "state": d.state if d is not None else "?",
            "n_samples": d.n_samples if d is not None else "",
            "sha256": inp["sha256"],
            "measured_from": min(hosts) if hosts else None,
            "measured_to": max(hosts) if hosts else None,
            "temperature": _temperature(d.sample_path if d is not None else None),
        })
    return out


def render_for(storage: Storage, settings: Any, solve: SolveRow,
               cert: dict[str, Any] | None) -> str:
    camp = storage.get_campaign(solve.campaign_id)
    result = solve.result or {}
    if cert is not None and cert.get("supersedes_id"):
        old = CertificateStore(storage).get(cert["supersedes_id"])
        cert = {**cert, "supersedes": {"number": old["number"],
                                       "issued_at": old["issued_at"]}}
    return render_certificate(
        solve={"id": solve.id, "options": solve.options, "inputs": solve.inputs,
               "software": result.get("software"),
               "created": solve.created_at, "finished": solve.finished_at},
        campaign={**camp.spec, "id": camp.id},
        datasets=certificate_datasets(storage, solve),
        result=result,
        lab=settings.lab_identity(),
        cert=cert,
    )


def _html_of(storage: Storage, settings: Any, cert_id: int) -> tuple[dict[str, Any], str]:
    store = CertificateStore(storage)
    c = store.get(cert_id, with_html=True)
    frozen = c.pop("html", None)
    if frozen is not None:
        return c, frozen
    return c, render_for(storage, settings, storage.get_solve(c["solve_id"]), c)


@router.get("/api/solves/{solve_id}/certificate.html", response_class=HTMLResponse,
            name="preview")
def certificate_preview(solve_id: Id, storage: StorageDep, settings: SettingsDep) -> Response:
    s = _done_solve(storage, solve_id)
    return HTMLResponse(render_for(storage, settings, s, None))


@router.post("/api/solves/{solve_id}/certificates", status_code=status.HTTP_201_CREATED,
             name="create", response_model=CertificateRow)
def create_certificate(solve_id: Id, storage: StorageDep, actor: Actor,
                       body: CertificateIn | None = None) -> dict[str, Any]:
    s = _done_solve(storage, solve_id)
    verdict, reasons = verdict_of(s.result or {})
    return CertificateStore(storage).create(
        s, verdict, reasons, actor, supersedes_id=body.supersedes_id if body else None)


@router.get("/api/certificates", name="list", response_model=list[CertificateRow])
def list_certificates(
    storage: StorageDep,
    campaign_id: Annotated[int | None, Query(ge=1, le=2**63 - 1)] = None,
    solve_id: Annotated[int | None, Query(ge=1, le=2**63 - 1)] = None,
) -> list[dict[str, Any]]:
    return CertificateStore(storage).list(campaign_id=campaign_id, solve_id=solve_id)


@router.get("/api/certificates/verify", name="verify_sha256",
            response_model=CertificateVerification)
def verify_by_checksum(
    storage: StorageDep, sha256: Annotated[str, Query(pattern="^[0-9a-fA-F]{64}$")]
) -> dict[str, Any]:
    c = CertificateStore(storage).by_sha256(sha256.lower())
    if c is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=(
            f"no issued certificate has sha256 {sha256.lower()}; this copy is not one that "
            "benchd issued, or it was altered"))
    c.pop("html", None)
    return {**c, "verified": True,
            "message": f"certificate {c['number']}, {c['status']}"
            + (f" (superseded by certificate id {c['superseded_by_id']})"
               if c["status"] == "superseded" else "")}


@router.get("/api/certificates/{cert_id}", name="get", response_model=CertificateRow)
def get_certificate(cert_id: Id, storage: StorageDep) -> dict[str, Any]:
    return CertificateStore(storage).get(cert_id)


@router.post("/api/certificates/{cert_id}/review", name="review", response_model=CertificateRow)
def review_certificate(cert_id: Id, storage: StorageDep, actor: Actor) -> dict[str, Any]:
    return CertificateStore(storage).review(cert_id, actor)


@router.post("/api/certificates/{cert_id}/issue", name="issue", response_model=CertificateRow)
def issue_certificate(cert_id: Id, storage: StorageDep, settings: SettingsDep,
                      actor: Actor) -> dict[str, Any]:
    store = CertificateStore(storage)
    c = store.get(cert_id)
    solve = storage.get_solve(c["solve_id"])
    return store.issue(cert_id, actor, lambda row: render_for(storage, settings, solve, row))


@router.get("/api/certificates/{cert_id}/verify", name="verify",
            response_model=CertificateVerification)
def verify_certificate(cert_id: Id, storage: StorageDep) -> dict[str, Any]:
    return CertificateStore(storage).verify(cert_id)


@router.get("/api/certificates/{cert_id}/certificate.html", response_class=HTMLResponse,
            name="html")
def certificate_html(cert_id: Id, storage: StorageDep, settings: SettingsDep) -> Response:
    c, html = _html_of(storage, settings, cert_id)
    headers = {"X-Certificate-Status": c["status"]}
    if c.get("sha256"):
        headers["X-Certificate-SHA256"] = c["sha256"]
    return HTMLResponse(html, headers=headers)


def print_pdf(chromium: Path, html: str) -> bytes:
    """The page printed by headless Chromium (--print-to-pdf honours @page margin boxes)."""
    with tempfile.TemporaryDirectory(prefix="benchd-pdf-") as tmp:
        src, out = Path(tmp) / "certificate.html", Path(tmp) / "certificate.pdf"
        src.write_text(html, encoding="utf-8")
        cmd = [str(chromium), "--headless", "--no-sandbox", "--disable-gpu",
               "--no-first-run", "--disable-background-networking", "--disable-sync",
               f"--user-data-dir={tmp}/profile", "--no-pdf-header-footer",
               f"--print-to-pdf={out}", src.as_uri()]
        try:
            res = subprocess.run(cmd, capture_output=True, timeout=PDF_TIMEOUT_S, check=False)
        except subprocess.TimeoutExpired:
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=(
                f"PDF: Chromium did not finish within {PDF_TIMEOUT_S:g} s; try again, or "
                "print the HTML certificate from the browser")) from None
        if res.returncode != 0 or not out.is_file():
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=(
                f"PDF: Chromium exited {res.returncode}: "
                f"{res.stderr.decode(errors='replace')[-300:]}"))
        return out.read_bytes()


@router.get("/api/certificates/{cert_id}/certificate.pdf", response_class=Response,
            name="pdf")
def certificate_pdf(cert_id: Id, storage: StorageDep, settings: SettingsDep) -> Response:
    chromium = Path(settings.chromium_path)
    if not chromium.is_file():
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, detail=(
            f"PDF rendering needs headless Chromium at chromium_path={chromium}, which is "
            "missing (apt-get install chromium, or set BENCHD_CHROMIUM_PATH); open the HTML "
            "certificate and print it from the browser instead"))
    c, html = _html_of(storage, settings, cert_id)
    pdf = print_pdf(chromium, html)
    return Response(pdf, media_type="application/pdf", headers={
        "Content-Disposition": f'attachment; filename="{c["number"]}.pdf"',
        "X-Certificate-Status": c["status"]})
