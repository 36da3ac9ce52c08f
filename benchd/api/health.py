"""GET /api/health: is the daemon up, is the device there, which database."""

from __future__ import annotations

import time
from typing import Any

from fastapi import Request

from benchd.api.contract import Router
from benchd.api.schemas_status import Health
from benchd.certificate import software_version
from benchd.deps import BenchDep, SettingsDep

router = Router(tags=["health"])


@router.get("/api/health", name="get", response_model=Health)
async def health(request: Request, settings: SettingsDep, bench: BenchDep) -> dict[str, Any]:
    # async: answered on the event loop, never queued behind busy worker threads (heavy
    # downloads, storage retries).
    url = settings.resolved_database_url
    problems = []
    db_problem = request.app.state.storage.database_problem()
    if db_problem:
        problems.append(db_problem)
    if bench.storage_failure:
        problems.append(bench.storage_failure)
    seals = request.app.state.seals.status()
    if seals["n_bad"]:
        problems.append(f"{seals['n_bad']} sealed sample files do not match their sha256: "
                        + "; ".join(b["problem"] for b in seals["bad"][:3]))
    if seals["state"] == "failed":
        problems.append(f"the seal check failed: {seals['error']}")
    return {
        "status": "ok" if not problems else "degraded",
        "problems": problems,
        "seals": seals,
        "software": software_version(),
        "uptime_s": time.time() - request.app.state.started_at,
        "device_connected": bench.connected,
        "simulated": settings.simulated,
        "database": url.split(":", 1)[0].split("+", 1)[0],
        "active_dataset": bench.active_dataset_id,
    }
