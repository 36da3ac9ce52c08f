"""Faults of the surroundings: a device clock 4% fast, the disk full while recording, the
database locked by another process, an unknown plate on the simulated bench."""

from __future__ import annotations

import json
import sqlite3
import subprocess
import sys
import time

import pytest
from fastapi.testclient import TestClient
from helpers.faults_rig import AUTH, TOKEN, Rig
from helpers.files import sha256
from helpers.rest_flow import campaign_spec
from helpers.waits import wait_for

from benchd.app import create_app
from benchd.settings import load_settings
from drivers.sim.serial_device import SimSerialDevice


@pytest.mark.slow
def test_device_clock_4_percent_fast_is_flagged(tmp_path):
    # The reported KVH sync fault, the other way round: 1040 Hz for a configured 1000 Hz.
    dev = SimSerialDevice("kvh1750", rate_hz=1000.0, speed=1.0, seed=4, rate_error_ppm=40000)
    dev.start()
    s = load_settings(None, data_dir=tmp_path, token=TOKEN,
                      device_url=f"serial://{dev.path}?format=kvh1750&rate=1000")
    try:
        with TestClient(create_app(s)) as c:
            st = wait_for(lambda: (lambda j: j if j["drift_ppm"] is not None else None)(
                c.get("/api/device").json()), 30, 0.2)
            assert st["drift_flag"] is True
            # The first estimate spans 4 s of windows: a loaded host's reader latency (a few
            # ms that differ between windows) moves it by up to ~2000 ppm (38460 seen at 8 busy
            # loops, 37922 in a loaded `make test`; docs/reliability.md). It tightens with span.
            assert abs(st["drift_ppm"] - 40000) < 5000, st["drift_ppm"]
            t_first = dev.device_time
            wait_for(lambda: dev.device_time >= t_first + 10.0 or None, 60, 0.2)
            st = c.get("/api/device").json()
            assert abs(st["drift_ppm"] - 40000) < 1000, st["drift_ppm"]
            assert abs(st["measured_rate_hz"] - 1040) < 1
            assert st["counters"]["lost"] == 0  # a fast clock is not a loss
            # A dataset recorded on that clock is rejected, with the reason.
            cid = c.post("/api/campaigns", json=campaign_spec(dev.imu, 1000.0),
                         headers=AUTH).json()["id"]
            did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": "level"},
                         headers=AUTH).json()["id"]
            r = c.post(f"/api/datasets/{did}/actions", json={"action": "locked"}, headers=AUTH)
            assert r.status_code == 200, r.text
            ds = wait_for(lambda: (lambda j: j if j["state"] == "rejected" else None)(
                c.get(f"/api/datasets/{did}").json()), 20, 0.2)
            assert "device clock runs +" in ds["reason"] and "ppm" in ds["reason"], ds["reason"]
    finally:
        dev.close()


def test_unknown_plate_on_the_simulated_bench_is_refused_cleanly(tmp_path):
    r = Rig(tmp_path)
    try:
        spec = campaign_spec(r.dev.imu, 200.0)
        spec["plates"]["tilted"] = {"roll_deg": 10.0, "pitch_deg": 0.0, "yaw_deg": 0.0}
        cid = r.c.post("/api/campaigns", json=spec, headers=AUTH).json()["id"]
        x = r.c.post(f"/api/campaigns/{cid}/datasets", json={"plate": "tilted"}, headers=AUTH)
        assert x.status_code == 422 and "tilted" in x.json()["detail"]
        assert r.c.get(f"/api/campaigns/{cid}").json()["datasets"] == []
        assert r.c.get("/api/health").json()["active_dataset"] is None
        did = r.run()  # the bench still works
        assert r.dataset(did)["state"] == "complete"
    finally:
        r.close()


def test_lock_while_the_simulated_imu_still_moves_is_refused(tmp_path):
    """A dataset aborted during its motion leaves the simulated IMU moving until the motion
    ends.  "locked" on the next dataset is refused then (409, nothing changed: the IMU
    cannot be put on the plate) and accepted once the motion has ended."""
    r = Rig(tmp_path)
    try:
        did, _ = r.arm()
        r.act(did, "locked")
        wait_for(lambda: r.state(did) in ("ready", "rejected"), 60)
        assert r.state(did) == "ready"
        r.act(did, "unlocked")  # the simulated IMU starts the plan's motion
        r.act(did, "abort")
        assert r.state(did) == "aborted" and r.dev.moving  # its motion runs on
        nxt, _ = r.arm()
        x = r.c.post(f"/api/datasets/{nxt}/actions", json={"action": "locked"},
                     headers=AUTH)
        assert r.dev.moving, "the motion ended before the refusal was tried"
        assert x.status_code == 409, x.text
        assert "simulated IMU is still moving" in x.json()["detail"]
        assert x.json()["state"] == "armed" and "locked" in x.json()["allowed_actions"]
        d = r.dataset(nxt)
        assert d["state"] == "armed" and d["transitions"] == []
        assert wait_for(lambda: not r.dev.moving, 60)
        assert r.act(nxt, "locked")["state"] == "plate_start"
        r.act(nxt, "abort")
        assert r.c.get("/api/device").json()["thread_errors"] == 0
    finally:
        r.close()


@pytest.mark.slow
def test_database_locked_by_another_process(tmp_path):
    r = Rig(tmp_path)
    holder = None
    try:
        db = tmp_path / "benchd.sqlite"
        hold = ("import sqlite3,sys,time; c=sqlite3.connect(sys.argv[1], isolation_level=None);"
                "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(4);"
                "c.execute('COMMIT')")

        def lock() -> None:
            nonlocal holder
            holder = subprocess.Popen([sys.executable, "-c", hold, str(db)],
                                      stdout=subprocess.PIPE, text=True)
            assert holder.stdout.readline().strip() == "locked"

        t0 = time.monotonic()
        did = r.run({"plate_start": lock})
        d, k = r.check_sealed(did)
        assert d["state"] == "complete", d["reason"]
        assert (k[1:] - k[:-1] == 1).all()  # nothing lost while storage waited
        assert time.monotonic() - t0 > 4
        assert r.c.get("/api/health").json()["status"] == "ok"
        sqlite3.connect(db).execute("select count(*) from datasets").fetchone()
    finally:
        if holder is not None:
            holder.wait(10)
        r.close()


DISK_FULL = r"""
import resource, sys
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
from benchd.cli import main
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.slow
def test_disk_full_while_recording(tmp_path):
    import httpx

    limit = 3 << 20  # every file of the daemon is limited to 3 MiB (RLIMIT_FSIZE)
    cmd = [sys.executable, "-c", DISK_FULL, str(limit), "serve", "--port", "0",
           "--data-dir", str(tmp_path / "var"), "--token", TOKEN,
           "--device", "sim://?format=kvh1750&rate=1000&speed=10&seed=3"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        base = None
        for _ in range(200):
            line = proc.stdout.readline()
            if "http://127.0.0.1:" in line:
                base = line.strip().split("/?")[0]
                break
        assert base, "daemon did not start"
        c = httpx.Client(base_url=base, headers=AUTH, timeout=30)
        wait_for(lambda: c.get("/api/device").json()["samples"] > 0, 30)
        from drivers.sim.imu import SimulatedImu

        spec = campaign_spec(SimulatedImu(rate_hz=1000.0), 1000.0)
        cid = c.post("/api/campaigns", json=spec).json()["id"]
        did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": "level"}).json()["id"]
        c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        d = wait_for(lambda: (lambda j: j if j["state"] not in ("armed", "plate_start", "ready")
                              else None)(c.get(f"/api/datasets/{did}").json()), 60, 0.2)
        assert d["state"] == "interrupted", json.dumps(d)[:400]
        assert "cannot write the sample file" in d["reason"], d["reason"]
        assert d["checksum"] == sha256(d["sample_path"])
        size = len(open(d["sample_path"], "rb").read())
        assert size <= limit and d["n_samples"] > 0
        assert c.get("/api/health").json()["status"] == "ok"
        c.close()
    finally:
        proc.terminate()
        proc.wait(20)


@pytest.mark.slow
def test_database_locked_beyond_the_busy_timeout(tmp_path):
    """The lock outlasts SQLite's busy timeout (0.5 s here): API writes get 503 and change
    nothing; the recorder retries its writes, so the dataset still ends complete with every
    sample, and memory and storage agree."""
    r = Rig(tmp_path, None, db_busy_timeout_s=0.5)
    holder = None
    seen: dict[str, object] = {}
    try:
        db = tmp_path / "benchd.sqlite"
        hold = ("import sqlite3,sys,time; c=sqlite3.connect(sys.argv[1], isolation_level=None);"
                "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(4);"
                "c.execute('COMMIT')")
        n_campaigns = len(r.c.get("/api/campaigns").json())

        def lock() -> None:
            nonlocal holder
            holder = subprocess.Popen([sys.executable, "-c", hold, str(db)],
                                      stdout=subprocess.PIPE, text=True)
            assert holder.stdout.readline().strip() == "locked"
            x = r.c.post("/api/campaigns", json=campaign_spec(r.dev.imu, 200.0), headers=AUTH)
            seen["status"], seen["body"], seen["retry"] = (
                x.status_code, x.json(), x.headers.get("retry-after"))

        did = r.run({"plate_start": lock})
        assert seen["status"] == 503 and "database unavailable" in seen["body"]["detail"]
        assert seen["retry"]
        d, k = r.check_sealed(did)
        assert d["state"] == "complete", d["reason"]
        assert (k[1:] - k[:-1] == 1).all()
        states = [t["to_state"] for t in d["transitions"]]
        assert states == ["plate_start", "ready", "motion", "plate_stop", "complete"]
        assert len(r.c.get("/api/campaigns").json()) == n_campaigns  # the 503 stored nothing
        st = r.c.get("/api/device").json()
        assert st["storage_errors"] > 0 and st["thread_errors"] == 0
    finally:
        if holder is not None:
            holder.wait(10)
        r.close()
