"""Each IMU's calibration history over REST (issue 13 item 4), read-only.

GET /api/imus                           IMUs: serial, model, campaigns, issued calibrations
GET /api/imus/{serial}/calibrations     its issued calibrations, oldest first, with parameters
GET /api/compare?a=SOLVE&b=SOLVE        each parameter's change A -> B against the joint σ
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import HTTPException, Path, Query, status

from benchd.api.contract import Router
from benchd.api.schemas import ImuCalibrations, ImuSummary
from benchd.api.schemas_status import Comparison
from benchd.deps import StorageDep
from benchd.imu_history import calibrations, compare_solves, list_imus

router = Router(tags=["imus"])
SolveId = Annotated[int, Query(ge=1, le=2**63 - 1, description="solve id")]


@router.get("/api/imus", name="list", response_model=list[ImuSummary])
def imus(storage: StorageDep) -> list[dict[str, Any]]:
    return list_imus(storage)


@router.get("/api/imus/{serial}/calibrations", name="calibrations",
            response_model=ImuCalibrations)
def imu_calibrations(storage: StorageDep,
                     serial: Annotated[str, Path(min_length=1, max_length=200)]
                     ) -> dict[str, Any]:
    return calibrations(storage, serial)


@router.get("/api/compare", name="compare", response_model=Comparison)
def compare(storage: StorageDep, a: SolveId, b: SolveId) -> dict[str, Any]:
    try:
        cmp, about = compare_solves(storage, a, b)
    except ValueError as err:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=str(err)) from None
    return {**cmp.to_dict(), **about}
