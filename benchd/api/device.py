"""GET /api/device: URL, connected, rate, counters, stillness."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from benchd.deps import BenchDep

router = APIRouter(tags=["device"])


@router.get("/api/device")
def device(bench: BenchDep) -> dict[str, Any]:
    return bench.device_status()
