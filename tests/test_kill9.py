"""kill -9 of `benchd serve` while recording, then restart: sealed datasets intact (sha256
verified), the one in flight `interrupted` with its samples kept, the API answers."""

from __future__ import annotations

import os
import re
import signal
import subprocess

import httpx
import pytest
from helpers.files import sha256, small_campaign_zip
from helpers.rest_flow import AUTH, RATE, campaign_spec, wait_for_still_after_motion
from helpers.serve import start_daemon
from helpers.waits import wait_for

from drivers.sim.serial_device import SimSerialDevice

# The tests that take ``db_url`` run on SQLite and on the real PostgreSQL server (conftest.py):
# a kill while recording, and in the seal's window between the file and the database commit.
# The solve-result window is SQLite's in-daemon pool; on PostgreSQL a solve dies with its
# worker and is retried (test_lab_acceptance).
BACKENDS = ("sqlite", "postgresql")


def _db_env(db_url: str | None) -> dict[str, str]:
    return {} if db_url is None else {"BENCHD_DATABASE_URL": db_url}


@pytest.mark.slow
def test_kill9_during_recording_then_restart(tmp_path, db_url):
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=20.0, seed=2)
    dev.start()
    proc = None
    try:
        proc, base = start_daemon(tmp_path, dev, **_db_env(db_url))
        # Answers wait up to 120 s: under a load average of 18 a first POST took over 30 s
        # (this test is about kill -9 and recovery, not latency: test_api_hardening is).
        c = httpx.Client(base_url=base, headers=AUTH, timeout=120)
        wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 30)
        cid = c.post("/api/campaigns", json=campaign_spec(dev.imu)).json()["id"]
        plate = dev.imu.expected_next()[0]

        def st(d):
            return c.get(f"/api/datasets/{d}").json()["state"]

        # One complete dataset.
        d1 = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}).json()["id"]
        dev.sit(plate)
        c.post(f"/api/datasets/{d1}/actions", json={"action": "locked"})
        wait_for(lambda: st(d1) == "ready")
        c.post(f"/api/datasets/{d1}/actions", json={"action": "unlocked"})
        dev.start_motion()
        wait_for(lambda: not dev.moving)
        wait_for_still_after_motion(c, dev, d1, 180)
        c.post(f"/api/datasets/{d1}/actions", json={"action": "locked"})
        wait_for(lambda: st(d1) in ("complete", "rejected", "interrupted", "aborted"), 180)
        sealed = c.get(f"/api/datasets/{d1}").json()
        assert sealed["state"] == "complete", sealed["reason"]
        # A second dataset, killed while recording its motion.
        plate = dev.imu.expected_next()[0]
        d2 = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}).json()["id"]
        dev.sit(plate)
        c.post(f"/api/datasets/{d2}/actions", json={"action": "locked"})
        wait_for(lambda: st(d2) == "ready")
        c.post(f"/api/datasets/{d2}/actions", json={"action": "unlocked"})
        dev.start_motion()
        wait_for(lambda: c.get(f"/api/datasets/{d2}").json()["n_samples"] > 2 * RATE * 5)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
        c.close()

        proc, base = start_daemon(tmp_path, dev, **_db_env(db_url))
        c = httpx.Client(base_url=base, headers=AUTH, timeout=120)
        assert c.get("/api/health").json()["status"] == "ok"
        a = c.get(f"/api/datasets/{d1}").json()
        assert a["state"] == "complete" and a["checksum"] == sealed["checksum"]
        assert sha256(a["sample_path"]) == a["checksum"]
        b = c.get(f"/api/datasets/{d2}").json()
        assert b["state"] == "interrupted"
        assert "daemon stopped unexpectedly" in b["reason"]
        assert b["n_samples"] > 2 * RATE * 5 and sha256(b["sample_path"]) == b["checksum"]
        csv = c.get(f"/api/datasets/{d2}/samples.csv")
        assert csv.status_code == 200
        assert len(csv.text.strip().splitlines()) == b["n_samples"] + 1
        # The bench works again after the restart.
        d3 = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate})
        assert d3.status_code == 201 and d3.json()["state"] == "armed"
        c.close()
    finally:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
        dev.close()


def seals_all_ok(c: httpx.Client, n_sealed: int) -> dict:
    """After a restart the daemon re-verifies every sealed file (in the background):
    wait for it, all of them must match."""
    h = wait_for(lambda: (lambda j: j if j["seals"]["state"] == "done" else None)(
        c.get("/api/health").json()), 30, 0.1)
    assert h["seals"]["checked"] == n_sealed and h["seals"]["n_bad"] == 0, h["seals"]
    assert h["status"] == "ok", h["problems"]
    return h


def wait_dead(proc: subprocess.Popen) -> None:
    assert proc.wait(30) == -signal.SIGKILL


def _restart_case(tmp_path, crash_at, scenario, check, db_url=None):
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=20.0, seed=2)
    dev.start()
    proc = None
    try:
        # A long first rest (60 s of device time, 3 s of wall time): plate_start lasts
        # long enough to be killed in, whatever the machine's load.
        proc, base = start_daemon(tmp_path, dev, crash_at, BENCHD_MIN_REST_S="60",
                                  BENCHD_REST_TIMEOUT_S="120", **_db_env(db_url))
        c = httpx.Client(base_url=base, headers=AUTH, timeout=120)
        wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 30)
        info = scenario(c, proc, dev)
        c.close()
        proc, base = start_daemon(tmp_path, dev, **_db_env(db_url))
        c = httpx.Client(base_url=base, headers=AUTH, timeout=120)
        check(c, info)
        c.close()
    finally:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
        dev.close()


@pytest.mark.slow
def test_kill9_during_plate_start(tmp_path):
    def scenario(c, proc, dev):
        cid = c.post("/api/campaigns", json=campaign_spec(dev.imu)).json()["id"]
        plate = dev.imu.expected_next()[0]
        did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}).json()["id"]
        dev.sit(plate)
        c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        wait_for(lambda: c.get(f"/api/datasets/{did}").json()["n_samples"] > 50)
        assert c.get(f"/api/datasets/{did}").json()["state"] == "plate_start"
        os.kill(proc.pid, signal.SIGKILL)
        wait_dead(proc)
        return did

    def check(c, did):
        d = c.get(f"/api/datasets/{did}").json()
        assert d["state"] == "interrupted" and "while plate_start" in d["reason"], d["reason"]
        assert d["n_samples"] > 50 and sha256(d["sample_path"]) == d["checksum"]
        seals_all_ok(c, 1)

    _restart_case(tmp_path, None, scenario, check)


@pytest.mark.slow
def test_kill9_between_the_file_fsync_and_the_database_commit_of_a_seal(tmp_path, db_url):
    def scenario(c, proc, dev):
        cid = c.post("/api/campaigns", json=campaign_spec(dev.imu)).json()["id"]
        plate = dev.imu.expected_next()[0]
        did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}).json()["id"]
        dev.sit(plate)
        c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        wait_for(lambda: c.get(f"/api/datasets/{did}").json()["n_samples"] > 50)
        with pytest.raises(httpx.HTTPError):  # the daemon dies sealing the aborted dataset
            c.post(f"/api/datasets/{did}/actions", json={"action": "abort"})
        wait_dead(proc)
        return did

    def check(c, did):
        d = c.get(f"/api/datasets/{did}").json()
        # The stored state was still plate_start (or ready: on a loaded host the start rest
        # can be over before the abort arrives): recovery seals what the file holds.
        assert d["state"] == "interrupted", d
        assert re.search(r"while (plate_start|ready);", d["reason"]), d["reason"]
        assert d["n_samples"] > 50 and sha256(d["sample_path"]) == d["checksum"]
        seals_all_ok(c, 1)

    _restart_case(tmp_path, "seal", scenario, check, db_url)


@pytest.mark.slow
def test_kill9_during_an_import_leaves_nothing(tmp_path):
    blob = small_campaign_zip()

    def scenario(c, proc, dev):
        with pytest.raises(httpx.HTTPError):
            c.post("/api/campaigns/import", files={"file": ("c.zip", blob, "application/zip")})
        wait_dead(proc)
        imported = tmp_path / "var" / "samples" / "imported"
        left = [p for p in imported.iterdir()]
        assert left, "the crash point is after the sample files were written"
        return left

    def check(c, left):
        assert c.get("/api/campaigns").json() == []
        assert not any(p.exists() for p in left)  # the orphans were removed at start-up
        seals_all_ok(c, 0)
        ok = c.post("/api/campaigns/import", files={"file": ("c.zip", blob, "application/zip")})
        assert ok.status_code == 201 and len(ok.json()["datasets"]) == 3
        assert all(sha256(d["sample_path"]) == d["checksum"] for d in ok.json()["datasets"])

    _restart_case(tmp_path, "import_commit", scenario, check)


@pytest.mark.slow
def test_kill9_while_a_solve_result_is_written(tmp_path):
    blob = small_campaign_zip()

    def scenario(c, proc, dev):
        cid = c.post("/api/campaigns/import",
                     files={"file": ("c.zip", blob, "application/zip")}).json()["id"]
        sid = c.post(f"/api/campaigns/{cid}/solves", json={}).json()["id"]
        proc.wait(120)  # the worker finishes, the daemon dies storing its result
        assert proc.returncode == -signal.SIGKILL
        return sid

    def check(c, sid):
        s = c.get(f"/api/solves/{sid}").json()
        assert s["status"] == "failed" and s["result"] is None
        assert "daemon restarted while the solve was" in s["error"], s["error"]
        seals_all_ok(c, 3)

    _restart_case(tmp_path, "solve_result", scenario, check)
