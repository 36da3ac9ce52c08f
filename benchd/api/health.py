"""GET /api/health: is the daemon up, is the device there, which database."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter, Request

from benchd.certificate import software_version
from benchd.deps import BenchDep, SettingsDep

router = APIRouter(tags=["health"])


@router.get("/api/health")
def health(request: Request, settings: SettingsDep, bench: BenchDep) -> dict[str, Any]:
    url = settings.resolved_database_url
    return {
        "status": "ok",
        "software": software_version(),
        "uptime_s": time.time() - request.app.state.started_at,
        "device_connected": bench.connected,
        "simulated": settings.simulated,
        "database": url.split(":", 1)[0].split("+", 1)[0],
        "active_dataset": bench.active_dataset_id,
    }
