"""A dataset over REST as the technician runs it, against a daemon reading a simulated
serial IMU that follows as a person would (the bench of test_api_flow; test_e2e_daemon,
test_kill9, test_lab_acceptance, test_solve_queue drive theirs the same way).

``c`` is any client with ``get``/``post`` (Starlette's TestClient or httpx), ``dev`` the
:class:`~drivers.sim.serial_device.SimSerialDevice`, ``did``/``cid`` dataset and campaign ids.
"""

from __future__ import annotations

from helpers.waits import wait_for

TOKEN = "flow-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RATE = 200.0


def campaign_spec(imu, rate=RATE) -> dict:
    return imu.campaign_fields(rate)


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
