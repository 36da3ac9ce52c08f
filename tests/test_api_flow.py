"""A dataset over REST through the real serial driver reading a simulated pty IMU:
armed -> locked -> ready -> unlocked -> motion -> locked -> complete, its samples, the 409s
of the protocol (state and allowed actions named, nothing changed), a rule break, SSE."""

from __future__ import annotations

import json
import time

import pytest
from helpers.rest_flow import (
    AUTH,
    RATE,
    TOKEN,
    campaign_spec,
    run_dataset,
    sit_on_plate,
    state,
)
from helpers.waits import wait_for

from drivers.sim.serial_device import SimSerialDevice

# The whole REST flow on SQLite and on the real PostgreSQL server (conftest.py; docs/lab.md)
BACKENDS = ("sqlite", "postgresql")


@pytest.fixture
def bench(make_client):
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=10.0, seed=5)
    dev.start()
    try:
        # A 10x-accelerated device on a plain serial:// port has a clock 10x fast by design:
        # the clock-drift rule would (rightly) reject its datasets, so it is relaxed here.
        # Every wall second of latency on a loaded machine is 10 device seconds: the
        # motion-start and motion-length rules are widened so that they never fire on timing
        # alone here (a 60 s motion is 6 s of wall time: waiting for the detector's rest
        # after it took longer than that under three suites at once, and was rejected).
        c = make_client(token=TOKEN, max_clock_drift_ppm=1e9, motion_start_timeout_s=300.0,
                        max_motion_s=3000.0,
                        device_url=f"serial://{dev.path}?format=kvh1750&rate={RATE:g}")
        wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 20)
        cid = c.post("/api/campaigns", json=campaign_spec(dev.imu), headers=AUTH).json()["id"]
        yield c, dev, cid
    finally:
        dev.close()


def test_one_dataset_end_to_end_and_protocol_conflicts(bench):
    c, dev, cid = bench
    plate = dev.imu.expected_next()[0]
    # 409 from the protocol: unlocked while armed; nothing changes.
    did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH).json()
    assert did["state"] == "armed" and did["allowed_actions"] == ["locked", "abort"]
    r = c.post(f"/api/datasets/{did['id']}/actions", json={"action": "unlocked"}, headers=AUTH)
    assert r.status_code == 409
    body = r.json()
    assert body["state"] == "armed" and body["allowed_actions"] == ["locked", "abort"]
    assert "unlocked" in body["detail"]
    assert state(c, did["id"]) == "armed"
    # A second dataset while one is active: 409 naming the active one.
    r = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH)
    assert r.status_code == 409 and r.json()["active_dataset"] == did["id"]
    r = c.post(f"/api/datasets/{did['id']}/actions", json={"action": "abort"}, headers=AUTH)
    assert r.json()["state"] == "aborted"
    r = c.post(f"/api/datasets/{did['id']}/actions", json={"action": "abort"}, headers=AUTH)
    assert r.status_code == 409 and r.json()["allowed_actions"] == []

    did = run_dataset(c, dev, cid, plate)
    d = c.get(f"/api/datasets/{did}").json()
    states = [t["to_state"] for t in d["transitions"]]
    assert states == ["plate_start", "ready", "motion", "plate_stop", "complete"]
    assert all(t["device_t"] is not None and t["host_t"] > 0 for t in d["transitions"])
    assert len(d["checksum"]) == 64 and d["n_samples"] > 0
    t_first = d["transitions"][0]["device_t"]
    t_last = d["transitions"][-1]["device_t"]
    # Every sample of the window is in the file, uniformly spaced (no gap).
    assert abs(d["n_samples"] - (t_last - t_first) * RATE) <= 1
    csv = c.get(f"/api/datasets/{did}/samples.csv")
    assert csv.status_code == 200 and csv.text.startswith("t,gx,gy,gz,ax,ay,az")
    assert len(csv.text.strip().splitlines()) == d["n_samples"] + 1
    # Forbidden after completion, nothing changes.
    r = c.post(f"/api/datasets/{did}/actions", json={"action": "unlocked"}, headers=AUTH)
    assert r.status_code == 409 and state(c, did) == "complete"
    m = c.get("/metrics").text
    assert 'benchd_datasets{state="complete"} 1.0' in m


def test_moving_before_unlocked_is_rejected_with_the_reason(bench):
    c, dev, cid = bench
    plate = dev.imu.expected_next()[0]
    did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH).json()
    sit_on_plate(c, dev, did["id"], plate)
    c.post(f"/api/datasets/{did['id']}/actions", json={"action": "locked"}, headers=AUTH)
    wait_for(lambda: state(c, did["id"]) == "ready")
    dev.move_now()  # an unrequested bump on the plate
    wait_for(lambda: state(c, did["id"]) == "rejected")
    d = c.get(f"/api/datasets/{did['id']}").json()
    assert "moved after the start rest was satisfied but before 'unlocked'" in d["reason"]
    assert d["checksum"] is not None  # its samples are kept and sealed


def test_event_stream_carries_samples_transitions_and_countdown(bench):
    c, dev, cid = bench
    plate = dev.imu.expected_next()[0]
    did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH).json()
    sit_on_plate(c, dev, did["id"], plate)
    seen: dict[str, list] = {}
    with c.stream("GET", "/api/events") as r:
        assert r.headers["content-type"].startswith("text/event-stream")
        t0 = time.monotonic()
        for line in r.iter_lines():
            if line.startswith("data:"):
                ev = json.loads(line[5:])
                seen.setdefault(ev["class"], []).append(ev)
                # Locked once subscribed: on a loaded host the start rest could otherwise be
                # over (and its transition gone by) before the stream was open.
                if ev["class"] == "hello":
                    c.post(f"/api/datasets/{did['id']}/actions", json={"action": "locked"},
                           headers=AUTH)
            done = "transition" in seen and any(
                e["to_state"] == "ready" for e in seen["transition"])
            if (done and len(seen.get("sample", [])) >= 5) or time.monotonic() - t0 > 120:
                break
    assert seen["hello"][0]["bench"]["active"]["id"] == did["id"]
    assert len(seen["sample"]) >= 5 and len(seen["sample"][0]["gyro"]) == 3
    assert any(e["rest_remaining_s"] is not None for e in seen["stillness"])
    assert any(e["to_state"] == "ready" for e in seen["transition"])
