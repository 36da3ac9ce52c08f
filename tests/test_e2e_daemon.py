"""End to end: the standard plan over REST through the real serial driver reading a
simulated pty IMU at an accelerated clock, a forced rule break, then a solve over REST whose
estimate agrees with the simulator's truth within 4 sigma; certificate and export."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient
from helpers.rest_flow import AUTH, TOKEN, campaign_spec, run_dataset, sit_on_plate, state
from helpers.waits import wait_for

from benchd.app import create_app
from benchd.certificate import cal_vector
from benchd.settings import load_settings
from drivers.sim.serial_device import SimSerialDevice

RATE = 100.0
BACKENDS = ("sqlite", "postgresql")  # the protocol over REST on both engines (docs/lab.md)


@pytest.mark.slow
def test_standard_plan_solve_matches_truth(tmp_path, db_url):
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=30.0, seed=11)
    dev.start()
    # The plan's motions run ~56 s after "unlocked", and every wall second the test waits on a
    # loaded machine (HTTP polling, a starved thread) is 30 device seconds at this clock: the
    # motion-start and motion-length rules are widened so that they never fire on timing
    # alone (the rules themselves are tested in test_protocol and test_api_flow).
    # The 30x-accelerated device's clock is fast by design on a plain serial:// port, so the
    # clock-drift rule is relaxed for this bench.
    s = load_settings(None, data_dir=tmp_path, token=TOKEN, max_motion_s=900.0,
                      motion_start_timeout_s=900.0,
                      max_clock_drift_ppm=1e9, database_url=db_url,
                      device_url=f"serial://{dev.path}?format=kvh1750&rate={RATE:g}")
    try:
        with TestClient(create_app(s)) as c:
            wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 20)
            spec = campaign_spec(dev.imu, RATE)
            cid = c.post("/api/campaigns", json=spec, headers=AUTH).json()["id"]
            n_plan = len(dev.imu.plan)
            for _ in range(n_plan):
                run_dataset(c, dev, cid, dev.imu.expected_next()[0])
            # A forced rule break after the plan: a bump on the plate before "unlocked".
            plate = dev.imu.expected_next()[0]
            bad = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate},
                         headers=AUTH).json()["id"]
            sit_on_plate(c, dev, bad, plate)
            c.post(f"/api/datasets/{bad}/actions", json={"action": "locked"}, headers=AUTH)
            wait_for(lambda: state(c, bad) == "ready")
            dev.move_now()
            wait_for(lambda: state(c, bad) == "rejected")
            reason = c.get(f"/api/datasets/{bad}").json()["reason"]
            assert "moved after the start rest was satisfied but before 'unlocked'" in reason

            camp = c.get(f"/api/campaigns/{cid}").json()
            assert camp["dataset_states"] == {"complete": n_plan, "rejected": 1}

            r = c.post(f"/api/campaigns/{cid}/solves", json={"mode": "gauss-newton"},
                       headers=AUTH)
            assert r.status_code == 202
            sid = r.json()["id"]
            assert len(r.json()["inputs"]) == n_plan  # the rejected one is not an input
            sv = wait_for(lambda: (lambda j: j if j["status"] in ("done", "failed") else None)(
                c.get(f"/api/solves/{sid}").json()), timeout=600, step=0.5)
            assert sv["status"] == "done", sv["error"]
            est = cal_vector(sv["result"]["calibration"])
            sig = cal_vector(sv["result"]["sigma"])
            z = (est - dev.imu.truth.vector) / sig
            assert np.all(np.abs(z) < 4.0), np.round(z, 2)
            cert = c.get(f"/api/solves/{sid}/certificate.html")
            assert cert.status_code == 200 and "Calibration certificate" in cert.text
    finally:
        dev.close()
