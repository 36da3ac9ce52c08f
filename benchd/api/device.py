"""GET /api/device: URL, connected, rate, counters, stillness."""

from __future__ import annotations

from typing import Any

from benchd.api.contract import Router
from benchd.api.schemas_status import DeviceStatus
from benchd.deps import BenchDep

router = Router(tags=["device"])


@router.get("/api/device", name="get", response_model=DeviceStatus)
def device(bench: BenchDep) -> dict[str, Any]:
    return bench.device_status()
