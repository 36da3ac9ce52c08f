"""kill -9 of `benchd serve` while recording, then restart: sealed datasets intact (sha256
verified), the one in flight `interrupted` with its samples kept, the API answers."""

from __future__ import annotations

import hashlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from test_api_flow import AUTH, TOKEN, campaign_spec, wait_for

from drivers.sim_device import SimSerialDevice

RATE = 200.0
BENCHD = str(Path(sys.executable).with_name("benchd"))


def start_daemon(tmp_path: Path, dev: SimSerialDevice) -> tuple[subprocess.Popen, str]:
    cmd = [BENCHD, "serve", "--port", "0", "--data-dir", str(tmp_path / "var"),
           "--token", TOKEN, "--device", f"serial://{dev.path}?format=kvh1750&rate={RATE:g}"]
    # The 20x-accelerated device's clock is fast by design: relax the clock-drift rule.
    env = dict(os.environ, BENCHD_MAX_CLOCK_DRIFT_PPM="1e9")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    deadline = time.monotonic() + 60
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+)/\?token=(\S+)", line)
        if m:
            assert m.group(2) == TOKEN
            return proc, m.group(1)
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("benchd serve did not print its URL")


def sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.mark.slow
def test_kill9_during_recording_then_restart(tmp_path):
    dev = SimSerialDevice("kvh1750", rate_hz=RATE, speed=20.0, seed=2)
    dev.start()
    proc = None
    try:
        proc, base = start_daemon(tmp_path, dev)
        c = httpx.Client(base_url=base, headers=AUTH, timeout=30)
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
        wait_for(lambda: c.get(f"/api/datasets/{d1}").json()["live"]["still"])
        c.post(f"/api/datasets/{d1}/actions", json={"action": "locked"})
        wait_for(lambda: st(d1) == "complete")
        sealed = c.get(f"/api/datasets/{d1}").json()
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

        proc, base = start_daemon(tmp_path, dev)
        c = httpx.Client(base_url=base, headers=AUTH, timeout=30)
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
