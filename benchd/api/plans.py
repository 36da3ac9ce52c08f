"""A campaign's plan: GET /api/campaigns/{id}/plan -> the checklist (steps in words, their
move/hold timeline, done/active/open, attempts) and the plan document; 404 when the campaign
was created without a plan."""

from __future__ import annotations

from typing import Any

from fastapi import HTTPException, status

from benchd.api.contract import Router
from benchd.api.schemas_status import PlanChecklist
from benchd.deps import Id, StorageDep
from benchd.plan_progress import campaign_plan, checklist

router = Router(tags=["campaigns"])


@router.get("/api/campaigns/{campaign_id}/plan", name="plan", response_model=PlanChecklist)
def get_campaign_plan(campaign_id: Id, storage: StorageDep) -> dict[str, Any]:
    c = storage.get_campaign(campaign_id)  # NotFound -> 404
    plan = campaign_plan(c.model_dump())
    if plan is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND,
                            detail=f"campaign {campaign_id} has no plan (create it with a "
                                   "'plan': a benchd-plan/1 document or a built-in plan name)")
    out = checklist(plan, [d.model_dump() for d in storage.list_datasets(campaign_id)])
    out["plan"] = c.spec["plan"]
    return out
