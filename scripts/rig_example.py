#!/usr/bin/env python3
"""A test-rig script for a running `benchd serve`: create a campaign for the connected
device, record datasets plate to plate over REST, solve, print the result summary.

    python scripts/rig_example.py 'http://127.0.0.1:8765/?token=...' [--datasets 1]

The URL is the one `benchd serve` prints (the token travels in its query; every POST
sends it as ``Authorization: Bearer``).  On the simulated bench the simulated IMU follows
the actions (it sits on the plate at "locked" and runs its next motion at "unlocked"); on
a real bench the rig (or a person) does the moving, and this script only waits for it.

Needs only httpx.  Exit status 0 when every dataset completed and the solve is done.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any
from urllib.parse import parse_qs, urlsplit

import httpx

# The simulated bench's site and plate poses (solver/simulator.py, solver/plates.py): edit
# these for a real bench.
SITE = {"latitude_deg": 35.7, "longitude_deg": 51.4, "height_m": 1200.0}
PLATES = {
    "level": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0},
    "side": {"roll_deg": 90.0, "pitch_deg": 0.0, "yaw_deg": 0.0},
    "nose": {"roll_deg": 0.0, "pitch_deg": 90.0, "yaw_deg": 0.0},
}
NOISE = {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
         "plate_repeatability_arcsec": 1.0}
NOMINAL = {  # unit scale, everything else zero (the CAL object of docs/formats.md)
    "gyro": {"scale": [1.0, 1.0, 1.0],
             "misalignment": dict.fromkeys(("xy", "xz", "yx", "yz", "zx", "zy"), 0.0),
             "bias": [0.0, 0.0, 0.0], "quadratic": [0.0, 0.0, 0.0]},
    "accel": {"scale": [1.0, 1.0, 1.0],
              "misalignment": dict.fromkeys(("xy", "xz", "yx", "yz", "zx", "zy"), 0.0),
              "bias": [0.0, 0.0, 0.0], "lever_arm": [0.0, 0.0, 0.0]},
}


class RigError(RuntimeError):
    """The bench did not do what the script needed; the message says what and why."""


def split_page_url(url: str) -> tuple[str, str]:
    """``http://host:port/?token=T`` -> (``http://host:port``, ``T``)."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise RigError(f"URL {url!r}: expected the page URL `benchd serve` prints, "
                       "http://HOST:PORT/?token=...")
    token = parse_qs(parts.query).get("token", [""])[0]
    return f"{parts.scheme}://{parts.netloc}", token


def check(r: httpx.Response, *ok: int) -> Any:
    if r.status_code not in ok:
        raise RigError(f"{r.request.method} {r.request.url.path}: {r.status_code} {r.text}")
    return r.json()


def wait(c: httpx.Client, path: str, done: Any, what: str, timeout: float) -> dict:
    """Poll GET ``path`` until ``done(json)``; a dataset that ends early is an error."""
    deadline = time.monotonic() + timeout
    while True:
        j = check(c.get(path), 200)
        if done(j):
            return j
        if j.get("state") in ("aborted", "rejected", "interrupted"):
            raise RigError(f"{path} ended {j['state']}: {j.get('reason')}")
        if time.monotonic() > deadline:
            raise RigError(f"{path}: not {what} within {timeout:g} s (now {j.get('state')})")
        time.sleep(0.05)


def run_dataset(c: httpx.Client, cid: int, plate: str, motion_s: float, timeout: float) -> dict:
    """One dataset, the technician's sequence (docs/protocol.md)."""
    d = check(c.post(f"/api/campaigns/{cid}/datasets", json={"plate": plate}), 201)
    path = f"/api/datasets/{d['id']}"
    # The IMU is locked on the plate: say so, then the bench checks the start rest.
    check(c.post(f"{path}/actions", json={"action": "locked"}), 200)
    wait(c, path, lambda j: j["state"] == "ready", "ready", timeout)
    check(c.post(f"{path}/actions", json={"action": "unlocked"}), 200)
    # Whoever moves the IMU knows when the move is over: its duration in device time has
    # passed since "unlocked" and the IMU is at rest again (a motion may pause mid-way).
    wait(c, path, lambda j: j.get("live") is not None and j["live"]["still"]
         and j["live"]["device_t"] - j["live"]["t_unlocked"] > motion_s,
         "back at rest", timeout)
    check(c.post(f"{path}/actions", json={"action": "locked"}), 200)
    return wait(c, path, lambda j: j["state"] == "complete", "complete", timeout)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("url", help="the page URL `benchd serve` printed (with ?token=...)")
    p.add_argument("--datasets", type=int, default=1, help="datasets to record (default 1)")
    p.add_argument("--motion-s", type=float, default=40.0,
                   help="duration of the rig's move [s, device time] (default 40)")
    p.add_argument("--timeout", type=float, default=120.0,
                   help="wall-clock limit per wait [s] (default 120)")
    a = p.parse_args(argv)
    if a.datasets < 1:
        p.error("--datasets must be >= 1")
    try:
        base, token = split_page_url(a.url)
        if not token:
            raise RigError(f"URL {a.url!r} has no ?token=...: use the URL `benchd serve` printed")
        with httpx.Client(base_url=base, timeout=30.0,
                          headers={"Authorization": f"Bearer {token}"}) as c:
            dev = check(c.get("/api/device"), 200)
            if not dev["connected"]:
                raise RigError(f"device {dev['url']} is not connected: {dev['error']}")
            camp = check(c.post("/api/campaigns", json={
                "name": "rig example", "imu": {"serial": "RIG-1", "model": "rig example"},
                "site": SITE, "sample_kind": dev["sample_kind"],
                "sample_rate_hz": dev["rate_hz"], "plates": PLATES, "noise": NOISE,
                "initial_calibration": NOMINAL}), 201)
            print(f"campaign {camp['id']} for {dev['url']}")
            names = list(PLATES)
            for i in range(a.datasets):
                d = run_dataset(c, camp["id"], names[i % len(names)], a.motion_s, a.timeout)
                print(f"dataset {d['id']} on {d['plate']}: {d['state']}, "
                      f"{d['n_samples']} samples, sha256 {d['checksum'][:12]}")
            s = check(c.post(f"/api/campaigns/{camp['id']}/solves",
                             json={"mode": "gauss-newton"}), 202)
            sv = wait(c, f"/api/solves/{s['id']}",
                      lambda j: j["status"] in ("done", "failed", "cancelled"), "finished",
                      a.timeout)
            if sv["status"] != "done":
                raise RigError(f"solve {s['id']} {sv['status']}: {sv.get('error')}")
            res = sv["result"]
            print(f"solve {s['id']}: done, converged {res['converged']}, "
                  f"iterations {res['iterations']}, chi2/dof {res['chi2_dof']:.3g}, "
                  f"{len(res['unobservable'])} unobservable direction(s)")
            print(f"certificate: {base}/api/solves/{s['id']}/certificate.html")
    except (RigError, httpx.HTTPError) as err:
        print(f"rig_example: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
