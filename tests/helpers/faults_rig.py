"""The faults rig: a simulated serial IMU, ``benchd`` (in-process ASGI app, real threads)
reading it through the real serial driver, a campaign for its plates, and the technician's
steps; the driver counters a fault-free reader must show, from the device's own record.
Shared by the ``test_faults_*`` modules (test_faults_daemon's docstring says how they use it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from fastapi.testclient import TestClient

from benchd.app import create_app
from benchd.samplefile import read_samples
from benchd.settings import load_settings
from drivers.sim.faults import SENT
from helpers.files import sha256
from helpers.rest_flow import campaign_spec
from helpers.waits import wait_for

TOKEN = "faults-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RATE = 200.0
SPEED = 10.0
LIMITS = {"min_rest_s": 3.0, "max_motion_s": 120.0, "motion_start_timeout_s": 60.0}


def expected_counters(dev: Any) -> dict[str, int]:
    """The driver counters a fault-free reader must show, from the device's own record."""
    rec = dev.record
    fate = rec.fate
    sent = np.flatnonzero(fate == SENT)
    if not sent.size:
        return {}
    seen = fate[sent[0]: sent[-1] + 1]  # the reader anchors at the first sample it gets
    miss = seen != SENT
    starts = miss & ~np.concatenate(([False], miss[:-1]))
    return {
        "frames": int(sent.size + np.count_nonzero(rec.duplicated[fate == SENT])),
        "lost": int(np.count_nonzero(miss)),
        "gaps": int(np.count_nonzero(starts)),
        "duplicates": int(np.count_nonzero(rec.duplicated[fate == SENT])),
        "invalid": int(np.count_nonzero(rec.invalid[sent])),
        "crc_errors": int(np.count_nonzero(fate == 2)),
        "bytes_skipped": int(rec.junk_bytes),
        "reconnects": int(rec.disconnects),
    }


class Rig:
    """A simulated serial IMU, ``benchd`` (in-process ASGI app, real threads) reading it, and
    a campaign for its plates."""

    def __init__(self, tmp_path: Path, url: str | None = None, rate: float = RATE,
                 **settings: Any) -> None:
        opts = {**LIMITS, **settings}
        self.rate = rate
        self.settings = load_settings(
            None, data_dir=tmp_path, token=TOKEN,
            device_url=url or f"sim://?format=kvh1750&rate={rate:g}&speed={SPEED:g}&seed=7",
            **opts)
        self.client = TestClient(create_app(self.settings))
        self.c = self.client.__enter__()
        wait_for(lambda: self.c.get("/api/device").json()["samples"] > 0, 20)
        self.bench = self.c.app.state.bench
        self.dev = self.bench.driver.device  # the simulated IMU inside sim://
        r = self.c.post("/api/campaigns", json=campaign_spec(self.dev.imu, rate), headers=AUTH)
        assert r.status_code == 201, r.text
        self.cid = r.json()["id"]

    def close(self) -> None:
        self.client.__exit__(None, None, None)

    # --- the device -----------------------------------------------------------------------
    def inject(self, **changes: Any) -> None:
        self.dev.inject(**changes)  # atomic: applies from the device's next batch

    def unplug(self, after_s: float, duration_s: float) -> tuple[int, int]:
        """Pull the cable ``after_s`` device seconds after the last sample the device has
        decided (never in its past, however late this runs); returns the sample index
        range [a, b) the device produces while it is out."""
        return self.dev.schedule_disconnect(after_s, duration_s)

    def finish_device(self) -> dict[str, int]:
        """Stop the device after a short tail, wait until the daemon has read everything,
        and return the daemon's driver counters."""
        self.inject(flip=0.0, drop_byte=0.0, lose=0.0, duplicate=0.0, garbage=0.0,
                    invalid=0.0)
        self.dev.finish_after(1.0)
        assert self.dev.finished.wait(30)
        last: dict[str, int] = {}

        def settled() -> bool:
            nonlocal last
            c = self.c.get("/api/device").json()["counters"]
            same, last = c == last, c
            return same

        wait_for(settled, 20, 0.3)
        self.dev.raise_error()
        # Sealed data never changes: every sealed file still matches its stored sha256.
        checks = self.bench.storage.verify_sealed()
        assert checks and all(v.ok for v in checks), checks
        return last

    # --- the technician -------------------------------------------------------------------
    def state(self, did: int) -> str:
        return self.c.get(f"/api/datasets/{did}").json()["state"]

    def act(self, did: int, action: str) -> dict:
        r = self.c.post(f"/api/datasets/{did}/actions", json={"action": action}, headers=AUTH)
        assert r.status_code == 200, r.text
        return r.json()

    def arm(self) -> tuple[int, str]:
        plate = self.dev.imu.expected_next()[0]
        r = self.c.post(f"/api/campaigns/{self.cid}/datasets", json={"plate": plate},
                        headers=AUTH)
        assert r.status_code == 201, r.text
        return r.json()["id"], plate

    def run(self, hooks: dict[str, Any] | None = None) -> int:
        """One dataset; ``hooks[state]()`` runs on entering plate_start, motion, plate_stop.
        Returns the id once the dataset is final (whatever the final state)."""
        hooks = hooks or {}
        did, _ = self.arm()  # the simulated bench sits on the plate at "locked"
        final = ("complete", "rejected", "interrupted", "aborted")

        def step(target: str) -> bool:
            return wait_for(lambda: (lambda s: s if s in (target, *final) else None)(
                self.state(did)), 60) == target

        def act_unless_final(action: str) -> bool:
            """The action, or False when a fault ended the dataset first (a fault may
            land between the state check and the action: no race on who comes first)."""
            r = self.c.post(f"/api/datasets/{did}/actions", json={"action": action},
                            headers=AUTH)
            if r.status_code == 409 and r.json()["state"] in final:
                return False
            assert r.status_code == 200, r.text
            return True

        self.act(did, "locked")
        if "plate_start" in hooks:
            hooks["plate_start"]()
        if not step("ready") or not act_unless_final("unlocked"):  # ... starts the motion
            return did
        if "motion" in hooks:
            hooks["motion"]()
        wait_for(lambda: not self.dev.moving or self.state(did) in final, 60)
        if self.state(did) in final:
            return did
        # Still again once the pipeline has processed past the motion's end (it may lag the
        # simulator on a loaded machine; "still" alone may be the rest before the motion).
        sim = self.bench.sim
        assert sim is not None
        t_stop = sim.generated_until()

        def settled() -> bool:
            live = self.c.get(f"/api/datasets/{did}").json().get("live")
            return live is None or ((live["device_t"] or 0) > t_stop and live["still"])

        wait_for(settled, 60)
        if self.state(did) in final or not act_unless_final("locked"):
            return did
        if "plate_stop" in hooks:
            hooks["plate_stop"]()
        wait_for(lambda: self.state(did) in final, 60)
        return did

    def dataset(self, did: int) -> dict:
        return self.c.get(f"/api/datasets/{did}").json()

    def check_sealed(self, did: int) -> tuple[dict, np.ndarray]:
        """The dataset's file matches its checksum; returns (dataset, device sample index
        of each recorded row)."""
        d = self.dataset(did)
        assert d["checksum"] is not None and sha256(d["sample_path"]) == d["checksum"]
        sf = read_samples(d["sample_path"])
        assert sf.records.size == d["n_samples"] and sf.torn_bytes == 0
        # Device sample index of a row: the first sample the daemon got is the device's first
        # SENT one; device time counts samples from there.
        k0 = int(np.flatnonzero(self.dev.record.fate == SENT)[0])
        k = k0 + np.rint(sf.records["t_device"] * self.rate).astype(np.int64)
        return d, k
