"""A dataset over REST through the real serial driver reading a simulated pty IMU:
armed -> locked -> ready -> unlocked -> motion -> locked -> complete, its samples, the 409s
of the protocol (state and allowed actions named, nothing changed), a rule break, SSE."""

from __future__ import annotations

import json
import time

import pytest

from drivers.sim.serial_device import SimSerialDevice

TOKEN = "flow-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RATE = 200.0
# The whole REST flow on SQLite and on the real PostgreSQL server (conftest.py; docs/lab.md)
BACKENDS = ("sqlite", "postgresql")


def campaign_spec(imu, rate=RATE) -> dict:
    return imu.campaign_fields(rate)


def wait_for(fn, timeout=60.0, step=0.02):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = fn()
        if v:
            return v
        time.sleep(step)
    raise AssertionError(f"condition not met within {timeout} s")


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


def state(c, did):
    return c.get(f"/api/datasets/{did}").json()["state"]


def sit_on_plate(c, dev, did, plate):
    """Put the IMU on the plate, and wait until the bench has processed samples past that
    moment (the device generates ahead of the pipeline), as a technician locks, then clicks."""
    dev.sit(plate)
    t_sit = dev.device_time
    wait_for(lambda: (c.get(f"/api/datasets/{did}").json()["live"]["device_t"] or 0) > t_sit)


def wait_for_still_after_motion(c, dev, did, timeout: float = 180.0) -> None:
    """Wait until the bench has processed samples past the end of the device's motion (the
    daemon's device time never runs ahead of the device's) and its detector says still.
    A condition in device time with a generous wall-time bar for a loaded host; a dataset
    that ends meanwhile fails it at once (a 60 s wait under load had ended in a rejection
    for a motion over the limit, not in a slow pipeline: docs/reliability.md)."""
    t_end = dev.device_time
    last: dict = {}

    def still_after() -> bool:
        d = c.get(f"/api/datasets/{did}").json()
        # A dataset that ended meanwhile never gets there: say why at once.
        assert d["state"] == "motion", (d["state"], d["reason"])
        last.update(d["live"])
        return (last["device_t"] or 0) > t_end and bool(last["still"])

    try:
        wait_for(still_after, timeout, step=0.1)
    except AssertionError as err:
        raise AssertionError(f"{err}: motion ended at device time {t_end:.2f} s, bench at "
                             f"{last.get('device_t')}, still={last.get('still')}") from None


def run_dataset(c, dev, cid, plate):
    """The technician's sequence; the simulated IMU follows as a person would."""
    did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}, headers=AUTH)
    assert did.status_code == 201, did.text
    did = did.json()["id"]
    sit_on_plate(c, dev, did, plate)
    r = c.post(f"/api/datasets/{did}/actions", json={"action": "locked"}, headers=AUTH)
    # "locked" starts the rest; at an accelerated clock the start rest may already be
    # satisfied when the answer is built (the transitions are checked in order at the end).
    assert r.status_code == 200 and r.json()["state"] in ("plate_start", "ready"), r.text
    wait_for(lambda: state(c, did) == "ready")
    r = c.post(f"/api/datasets/{did}/actions", json={"action": "unlocked"}, headers=AUTH)
    assert r.json()["state"] == "motion", r.text
    dev.start_motion()  # the technician unlocks, then moves
    wait_for(lambda: not dev.moving)
    # Lock once the detector has seen the rest (as the page's "Re-lock" prompt says) after the
    # motion: a motion may pause mid-way and the pipeline lags the device, so the "still" of a
    # pause could be read after the device had finished (rejected under load).
    wait_for_still_after_motion(c, dev, did)
    r = c.post(f"/api/datasets/{did}/actions", json={"action": "locked"}, headers=AUTH)
    assert r.json()["state"] in ("plate_stop", "complete"), (
        c.get(f"/api/datasets/{did}").json()["reason"])
    wait_for(lambda: state(c, did) == "complete")
    d = c.get(f"/api/datasets/{did}").json()
    assert [t["to_state"] for t in d["transitions"]] == [
        "plate_start", "ready", "motion", "plate_stop", "complete"]
    return did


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
