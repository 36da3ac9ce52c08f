"""A static noise run through the daemon on the simulated device at an accelerated clock
(2 h of device time): protocol kind 'static', stored like any dataset, its noise report and
Kalibr YAML over the API, temperature kept in its samples, never a solve input."""

from __future__ import annotations

import pytest
from conftest import AUTH
from helpers.waits import wait_for

from benchd.protocol import (
    COMPLETE,
    REJECTED,
    STATIC,
    Action,
    DatasetProtocol,
    Faults,
    Stillness,
    Tick,
)
from solver.model import Calibration
from solver.units import DEG_PER_SQRT_H

RATE = 5.0
DURATION = 7200.0  # 2 h of device time


def test_static_protocol_rules():
    p = DatasetProtocol("level", dataset_kind="static", duration_s=100.0)
    p.handle(Stillness(0.0, False), 0)
    p.handle(Action("locked", "ann"), 0)
    assert p.state == STATIC and p.recording and p.allowed_actions() == ("abort", "stop")
    p.handle(Stillness(1.0, False), 0)  # not yet at rest: tolerated
    p.handle(Stillness(2.0, True, 0.5), 0)
    assert p.next_action() == "Hold still - recording, 98 s left"
    p.handle(Tick(99.0), 0)
    assert p.state == STATIC
    p.handle(Tick(100.5), 0)
    assert p.state == COMPLETE and "static run of 100 s complete" in p.reason
    assert p.t_end == 100.0 and p.transitions[-1].device_t == 100.0  # exactly at the end
    # motion once at rest rejects
    q = DatasetProtocol("level", dataset_kind="static")
    q.handle(Action("locked"), 0)
    q.handle(Stillness(1.0, True, 1.0), 0)
    q.handle(Stillness(50.0, False), 0)
    assert q.state == REJECTED and "moved during the static run" in q.reason
    # a gap rejects; "stop" ends a run without a set duration
    g = DatasetProtocol("level", dataset_kind="static")
    g.handle(Action("locked"), 0)
    g.handle(Faults(1.0, gaps=1), 0)
    assert g.state == REJECTED and "sample gaps" in g.reason
    s = DatasetProtocol("level", dataset_kind="static")
    s.handle(Tick(0.0), 0)
    s.handle(Action("locked"), 0)
    s.handle(Stillness(30.0, True, 29.0), 0)
    s.handle(Action("stop", "ann"), 0)
    assert s.state == COMPLETE and "stopped by ann after 30.0 s" in s.reason
    never = DatasetProtocol("level", dataset_kind="static")
    never.handle(Action("locked"), 0)
    never.handle(Tick(0.0), 0)
    never.handle(Stillness(61.0, False), 0)
    assert never.state == REJECTED and "never came to rest" in never.reason
    with pytest.raises(ValueError, match="dataset kind"):
        DatasetProtocol("level", dataset_kind="noise")
    with pytest.raises(ValueError, match="duration_s"):
        DatasetProtocol("level", duration_s=10.0)


@pytest.mark.slow
def test_static_run_through_the_daemon_gives_report_and_yaml(make_client):
    c = make_client(sim_rate_hz=RATE, sim_speed=200.0, max_clock_drift_ppm=1e9)
    wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 30)
    spec = {**c.get("/api/bench/config").json()["campaign_template"],
            "initial_calibration": Calibration.nominal().to_dict()}
    cid = c.post("/api/campaigns", json=spec, headers=AUTH).json()["id"]
    plate = next(iter(spec["plates"]))
    bad = c.post(f"/api/campaigns/{cid}/datasets",
                 json={"plate": plate, "duration_s": 10.0}, headers=AUTH)
    assert bad.status_code == 422 and "only for kind 'static'" in bad.text
    r = c.post(f"/api/campaigns/{cid}/datasets",
               json={"plate": plate, "kind": "static", "duration_s": DURATION}, headers=AUTH)
    assert r.status_code == 201, r.text
    did = r.json()["id"]
    assert r.json()["kind"] == "static"
    early = c.get(f"/api/datasets/{did}/noise")
    assert early.status_code == 409 and "armed" in early.json()["detail"]
    r = c.post(f"/api/datasets/{did}/actions", json={"action": "locked"}, headers=AUTH)
    assert r.status_code == 200 and r.json()["state"] == "static", r.text
    d = wait_for(lambda: (lambda j: j if j["state"] not in ("armed", "static") else None)(
        c.get(f"/api/datasets/{did}").json()), timeout=240, step=0.2)
    assert d["state"] == "complete", d["reason"]
    assert f"static run of {DURATION:g} s complete" in d["reason"]
    # it ends exactly at the set duration; the simulated bench drops the few seconds it had
    # generated ahead before "locked" (still off the plate)
    assert 0.97 * DURATION * RATE <= d["n_samples"] <= DURATION * RATE

    rep = c.get(f"/api/datasets/{did}/noise")
    assert rep.status_code == 200, rep.text
    doc = rep.json()
    assert doc["format"] == "benchd-noise/1" and doc["dataset_id"] == did
    assert doc["duration_s"] == pytest.approx(d["n_samples"] / RATE)
    # the simulator's Table-1 noise: ARW 0.01 deg/sqrt(h), VRW 0.05 m/s/sqrt(h)
    for v, (lo, hi) in zip(doc["gyro"]["arw_deg_per_sqrt_h"],
                           doc["intervals"]["arw_deg_per_sqrt_h"], strict=True):
        assert v == pytest.approx(0.01, rel=0.05) and lo < v < hi
    for v in doc["accel"]["vrw_m_per_s_per_sqrt_h"]:
        assert v == pytest.approx(0.05, rel=0.05)
    # 2 h do not reach a FOG's bias-instability floor: null, with a warning
    assert any("not resolved" in w for w in doc["warnings"])
    yml = c.get(f"/api/datasets/{did}/noise.yaml")
    assert yml.status_code == 200 and "attachment" in yml.headers["content-disposition"]
    nd = float(yml.text.split("gyroscope_noise_density:")[1].split("#")[0])
    assert nd == pytest.approx(max(doc["gyro"]["arw_deg_per_sqrt_h"]) * DEG_PER_SQRT_H)
    assert "update_rate: 5" in yml.text
    assert c.get(f"/api/datasets/{did}/noise").json() == doc  # kept, not recomputed

    # temperature kept with every sample (the simulated IMU's 40 C through the KVH frame)
    csv = c.get(f"/api/datasets/{did}/samples.csv").text
    head, first = csv.splitlines()[:2]
    assert head == "t,gx,gy,gz,ax,ay,az,temp_c" and float(first.split(",")[-1]) == 40.0

    # a static run is no calibration dataset: nothing to solve; a plate dataset has no report
    r = c.post(f"/api/campaigns/{cid}/solves", json={"mode": "gauss-newton"}, headers=AUTH)
    assert r.status_code == 409
    plain = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH)
    pid = plain.json()["id"]
    assert plain.json()["kind"] == "plate"
    nr = c.get(f"/api/datasets/{pid}/noise")
    assert nr.status_code == 409 and "static runs" in nr.json()["detail"]
    stop = c.post(f"/api/datasets/{pid}/actions", json={"action": "stop"}, headers=AUTH)
    assert stop.status_code == 409
    c.post(f"/api/datasets/{pid}/actions", json={"action": "abort"}, headers=AUTH)

    # the static run's report as a campaign's noise model (issue 14 item 3)
    r = c.post("/api/campaigns", json={**spec, "noise_report": {"dataset_id": did}}, headers=AUTH)
    assert r.status_code == 201, r.text
    stored = r.json()["spec"]["noise_report"]
    assert stored["dataset_id"] == did and stored["format"] == "benchd-noise/1"
    assert "allan" not in stored  # kept compact
    assert stored["gyro"] == doc["gyro"]
    r = c.post("/api/campaigns", json={**spec, "noise_report": {"dataset_id": pid}}, headers=AUTH)
    assert r.status_code == 409 and "static runs" in r.json()["detail"]
