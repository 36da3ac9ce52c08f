"""The daemon's campaign API accepts a plan (a benchd-plan/1 document or a built-in name),
checks it against the campaign's plates, and serves the checklist with what was recorded."""

from __future__ import annotations

from conftest import AUTH
from fastapi.testclient import TestClient

from benchd.plan_progress import assign, checklist
from drivers.sim.imu import SimulatedImu
from solver.io.plan import plan_to_dict, read_builtin
from solver.model import Calibration
from solver.plan_steps import TurnsStep
from solver.plans import Plan, PlanDataset
from solver.plates import PLATES


def _body(**extra: object) -> dict:
    fields = SimulatedImu(rate_hz=100.0).campaign_fields(rate_hz=100.0)
    return {**fields, "initial_calibration": Calibration.nominal().to_dict(), **extra}


def test_campaign_api_accepts_a_plan_and_serves_its_checklist(client: TestClient) -> None:
    r = client.post("/api/campaigns", json=_body(name="by name", plan="standard"), headers=AUTH)
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    assert r.json()["spec"]["plan"] == plan_to_dict(read_builtin("standard"))
    plan = client.get(f"/api/campaigns/{cid}/plan").json()
    assert (plan["n"], plan["done"], plan["next"], plan["active"]) == (30, 0, 0, None)
    first = plan["items"][0]
    assert first["words"].startswith("plate level · 1 turn about x in 18 s, hold 4 s")
    assert [p["kind"] for p in first["phases"]] == ["move", "hold", "move"]
    assert first["phases"][1] == {"kind": "hold", "t0_s": 18.0, "duration_s": 4.0,
                                  "words": "hold 4 s"}
    # Without a plan: stored as before, and the plan route says so.
    r = client.post("/api/campaigns", json=_body(name="no plan"), headers=AUTH)
    assert r.status_code == 201 and "plan" not in r.json()["spec"]
    r = client.get(f"/api/campaigns/{r.json()['id']}/plan")
    assert r.status_code == 404 and "has no plan" in r.json()["detail"]
    # Errors name the field: an unknown name, a malformed step, a plate the campaign lacks.
    r = client.post("/api/campaigns", json=_body(plan="fancy"), headers=AUTH)
    assert r.status_code == 422 and "campaign.plan: unknown plan 'fancy'" in r.text
    bad = plan_to_dict(read_builtin("standard"))
    bad["datasets"][3]["steps"][0]["duration_s"] = 0
    r = client.post("/api/campaigns", json=_body(plan=bad), headers=AUTH)
    assert r.status_code == 422
    assert "campaign.plan.datasets[3] (level/fast-x).steps[0].duration_s" in r.text
    roof = Plan("roof", "", {"roof": PLATES["level"]},
                (PlanDataset("a", "roof", (TurnsStep("z", 1, 10.0),)),))
    r = client.post("/api/campaigns", json=_body(plan=plan_to_dict(roof)), headers=AUTH)
    assert r.status_code == 422 and "campaign.plan.plates.roof" in r.text


def test_assignment_keeps_rejected_steps_open() -> None:
    plan = read_builtin("standard")
    ds = [{"id": 1, "plate": "level", "state": "complete"},
          {"id": 2, "plate": "level", "state": "rejected", "reason": "moved"},
          {"id": 3, "plate": "level", "state": "complete"},
          {"id": 4, "plate": "side", "state": "motion"}]
    assert assign(plan, ds) == {1: 0, 2: 1, 3: 1, 4: 10}
    c = checklist(plan, ds)
    assert [it["status"] for it in c["items"][:3]] == ["done", "done", "open"]
    assert c["items"][1]["attempts"][0] == {"dataset_id": 2, "state": "rejected",
                                            "reason": "moved"}
    assert (c["done"], c["active"], c["next"]) == (2, 10, 10)
