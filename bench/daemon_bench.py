"""Daemon load benchmark: `benchd serve` (a subprocess) reads a simulated pty KVH IMU at 1 kHz
and 2 kHz (device in this process, so its CPU is not counted), 3 SSE clients measure event
latency (sample host arrival `t_host` -> SSE delivery), one dataset is recorded and a solve
runs meanwhile.  Prints CPU share of the daemon process (solve workers are separate
processes, reported apart), lost samples and latency p50/p99.
Goals: 0 lost, <= 15 % of one core, p99 <= 100 ms.

    .venv/bin/python bench/daemon_bench.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from helpers.rest_flow import campaign_spec  # noqa: E402

from drivers.sim.serial_device import SimSerialDevice  # noqa: E402

TOKEN = "bench-token-0123456789"
HZ = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / HZ  # utime + stime of the process


def sse_client(base: str, lat: list, stop: threading.Event) -> None:
    with httpx.Client(timeout=None) as c, c.stream("GET", f"{base}/api/events") as r:
        for line in r.iter_lines():
            if stop.is_set():
                return
            if line.startswith("data:"):
                ev = json.loads(line[5:])
                if ev["class"] == "sample" and ev.get("t_host"):
                    lat.append(time.monotonic() - ev["t_host"])  # driver t_host is CLOCK_MONOTONIC


def run(rate: float, seconds: float) -> dict:
    dev = SimSerialDevice("kvh1750", rate_hz=rate, speed=1.0, seed=1)
    dev.start()
    data = tempfile.mkdtemp(prefix="benchd-bench-")
    cmd = [str(Path(sys.executable).with_name("benchd")), "serve", "--port", "0",
           "--data-dir", data, "--token", TOKEN,
           "--device", f"serial://{dev.path}?format=kvh1750&rate={rate:g}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    base = None
    while base is None:
        m = re.search(r"(http://127\.0\.0\.1:\d+)/", proc.stdout.readline())
        base = m.group(1) if m else None
    h = {"Authorization": f"Bearer {TOKEN}"}
    c = httpx.Client(base_url=base, headers=h, timeout=30)
    while c.get("/api/device").json()["samples"] == 0:
        time.sleep(0.1)
    lats: list[list[float]] = [[], [], []]
    stop = threading.Event()
    clients = [threading.Thread(target=sse_client, args=(base, lat, stop), daemon=True)
               for lat in lats]
    for t in clients:
        t.start()
    cid = c.post("/api/campaigns", json=campaign_spec(dev.imu, rate)).json()["id"]
    plate = dev.imu.expected_next()[0]
    did = c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}).json()["id"]
    dev.sit(plate)
    c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
    cpu0, t0 = cpu_seconds(proc.pid), time.monotonic()
    solve_started = False
    while time.monotonic() - t0 < seconds:
        st = c.get(f"/api/datasets/{did}").json()["state"]
        if st == "ready":
            c.post(f"/api/datasets/{did}/actions", json={"action": "unlocked"})
            dev.start_motion()
        elif st == "motion" and not dev.moving:
            if c.get(f"/api/datasets/{did}").json()["live"]["still"]:
                c.post(f"/api/datasets/{did}/actions", json={"action": "locked"})
        elif st == "complete" and not solve_started:
            c.post(f"/api/campaigns/{cid}/solves", json={"mode": "paper"})
            solve_started = True
        time.sleep(0.2)
    cpu = (cpu_seconds(proc.pid) - cpu0) / (time.monotonic() - t0)
    dev_stat = c.get("/api/device").json()
    stop.set()
    proc.terminate()
    proc.wait(30)
    dev.close()
    all_lat = np.concatenate([np.asarray(x) for x in lats]) * 1e3
    counters = dev_stat["counters"]
    return {
        "rate_hz": rate, "cpu_share": cpu, "lost": counters.get("lost", 0),
        "ring_lost": dev_stat["ring_lost"], "crc_errors": counters.get("crc_errors", 0),
        "events": int(all_lat.size), "p50_ms": float(np.percentile(all_lat, 50)),
        "p99_ms": float(np.percentile(all_lat, 99)), "solve_started": solve_started,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=75.0)
    args = ap.parse_args()
    for rate in (1000.0, 2000.0):
        r = run(rate, args.seconds)
        print(f"{r['rate_hz']:6.0f} Hz: CPU {100 * r['cpu_share']:5.1f} % of one core, "
              f"lost {r['lost']} (ring {r['ring_lost']}), SSE latency p50 {r['p50_ms']:.1f} ms "
              f"p99 {r['p99_ms']:.1f} ms over {r['events']} events (3 clients), "
              f"solve during run: {r['solve_started']}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
