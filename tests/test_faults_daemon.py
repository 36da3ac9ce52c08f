"""Fault injection through the real serial driver and the real daemon (issue 7).

``benchd`` runs the simulated bench (``sim://``: a simulated KVH behind a pty, read by the
real serial driver, which knows the simulated clock's speed); faults are switched on at
chosen moments of a dataset by replacing the device's :class:`Faults`.  For each fault: the
daemon stays up, the dataset ends in the right state with the right reason, the sealed file
matches its stored checksum and holds exactly the samples the device sent in its window, and
the daemon's counters equal the device's own record of what it did.

The helpers here (:class:`Rig`, :func:`expected_counters`) are shared by the other
``test_faults_*`` modules.
"""

from __future__ import annotations

import hashlib
import re
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient
from helpers.rest_flow import campaign_spec
from helpers.waits import wait_for

from benchd.app import create_app
from benchd.samplefile import read_samples
from benchd.settings import load_settings
from drivers.sim_device import DOWN, SENT

TOKEN = "faults-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
RATE = 200.0
SPEED = 10.0
SLOW_RATE = 100.0  # slow_rig
LIMITS = {"min_rest_s": 3.0, "max_motion_s": 120.0, "motion_start_timeout_s": 60.0}


def sha256(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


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
        assert checks and all(v["ok"] for v in checks), checks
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


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path)
    yield r
    r.close()


def _slow_rig(tmp_path, **settings: Any) -> Rig:
    return Rig(tmp_path, f"sim://?format=kvh1750&rate={SLOW_RATE:g}&speed=2&seed=7",
               SLOW_RATE, min_rest_s=4.0, **settings)


@pytest.fixture
def slow_rig(tmp_path):
    """The device at 100 Hz and 2x (not 200 Hz and 10x) and rests of 4 s of device time (2 s
    of wall time): a cut scheduled 0.8 s after the device's frontier still lands in the rest
    when the pipeline lags the device by up to 1.6 s of wall time. Across the outage the
    driver resolves the wraps of the KVH's 8-bit counter from host time, and a first block
    stamped late by more than 3/4 of a wrap is counted a wrap long. A wrap is 256 samples =
    1.28 s of wall time here: at 10x, a late reconnect was miscounted by 10 x 256 samples;
    at 200 Hz and 2x (0.64 s a wrap), once by 256 under three suites at once (load average
    median 9.1). The driver cannot do better from one late stamp (docs/reliability.md)."""
    r = _slow_rig(tmp_path)
    yield r
    r.close()


@pytest.mark.parametrize("when", ["plate_start", "motion", "plate_stop"])
def test_unplug_replug_interrupts_with_the_reason(slow_rig, when):
    _unplug_case(slow_rig, when)


def test_unplug_replug_during_motion_on_postgresql(tmp_path, pg_url):
    """The same fault with the daemon on the real PostgreSQL server (conftest_pg): the
    interrupted dataset's transitions, counts and seal are stored there (docs/lab.md)."""
    r = _slow_rig(tmp_path, database_url=pg_url)
    try:
        assert r.c.app.state.storage.dialect == "postgresql"
        _unplug_case(r, "motion")
    finally:
        r.close()


def _unplug_case(rig: Rig, when: str) -> None:
    out: dict[str, tuple[int, int]] = {}
    after = 1.5 if when == "motion" else 0.8
    did = rig.run({when: lambda: out.setdefault("cut", rig.unplug(after, 0.5))})
    a, b = out["cut"]
    d, k = rig.check_sealed(did)
    assert d["state"] == "interrupted", d["reason"]
    assert d["reason"].startswith("device lost"), d["reason"]
    assert [t["from_state"] for t in d["transitions"]][-1] == when
    # Every sample up to the cable pull is in the file, contiguous, and nothing after it.
    assert k.size, (d["transitions"], a, b, rig.bench._active.t_min)
    assert np.all(np.diff(k) == 1)
    # (The simulated cable is pulled only once the reader has taken every byte written.)
    assert rig.dev.record.undrained_bytes == 0, "the reader was starved for 10 s"
    assert k[-1] == a - 1, (int(k[-1]), a)
    # The daemon is up, reconnected, and counted exactly what happened.  (The dataset ends
    # as soon as the link is lost, possibly before the device is back: wait until it sends
    # again, and read its record once it has finished.)
    wait_for(lambda: np.any(rig.dev.record.fate[b:] == SENT), 30)
    c = rig.finish_device()
    fate = rig.dev.record.fate
    assert np.all(fate[a:b] == DOWN) and rig.dev.record.disconnects == 1
    assert c == {**c, **expected_counters(rig.dev)}
    # Lost: the outage plus what the device sent before the driver had re-opened the port.
    back = a + int(np.flatnonzero(fate[a:] == SENT)[0])
    assert c["reconnects"] == 1 and c["lost"] == back - a >= b - a and c["gaps"] == 1
    h = rig.c.get("/api/health").json()
    assert h["status"] == "ok" and h["device_connected"] and h["active_dataset"] is None
    assert rig.c.get("/api/device").json()["thread_errors"] == 0


@pytest.mark.slow
def test_crc_storm_for_5_s_rejects_the_dataset_with_the_count(rig):
    """10% corrupted frames for 5 s of wall time while recording."""

    def storm() -> None:
        rig.inject(flip=0.05, drop_byte=0.05)
        time.sleep(5.0)
        rig.inject(flip=0.0, drop_byte=0.0)

    did = rig.run({"plate_start": storm})
    d, k = rig.check_sealed(did)
    assert d["state"] == "rejected"
    # The corrupted frames are missing samples too. Which rule fires first depends on where a
    # read block ends: a block that ends on a bad frame counts its CRC error before the next
    # good frame shows the gap (seen once in a loaded `make test`; docs/reliability.md).
    m = re.search(r"(\d+) (sample gaps|CRC errors) inside the dataset exceed the limit of 0",
                  d["reason"])
    assert m and int(m.group(1)) >= 1, d["reason"]
    assert d["counts"]["gaps"] >= 1 and d["counts"]["crc_errors"] >= 1
    assert np.all(rig.dev.record.fate[k] == SENT)  # only good samples were recorded
    c = rig.finish_device()
    exp = expected_counters(rig.dev)
    assert c == {**c, **exp}
    n_storm = exp["crc_errors"]
    assert 0.07 < n_storm / (5.0 * RATE * SPEED) < 0.13  # ~10% of the storm's frames


@pytest.mark.slow
def test_crc_storm_counted_exactly_when_the_limits_allow_it(tmp_path):
    r = Rig(tmp_path, None, max_gaps=10**6, max_crc_errors=10**6)
    try:
        did = r.run({"plate_start": lambda: r.inject(flip=0.05, drop_byte=0.05),
                     "plate_stop": lambda: r.inject(flip=0.0, drop_byte=0.0)})
        d, k = r.check_sealed(did)
        assert d["state"] == "complete", d["reason"]
        fate = r.dev.record.fate
        window = fate[k[0]: k[-1] + 1]
        # The file holds exactly the good samples of its window, none twice.
        assert k.size == np.count_nonzero(window == SENT) and np.all(np.diff(k) > 0)
        missing = window != SENT
        runs = int(np.count_nonzero(missing & ~np.concatenate(([False], missing[:-1]))))
        assert runs > 10 and d["counts"]["gaps"] >= runs
        c = r.finish_device()
        assert c == {**c, **expected_counters(r.dev)}
    finally:
        r.close()


def test_garbage_bursts_lose_nothing(rig):
    did = rig.run({"plate_start": lambda: rig.inject(garbage=0.2, garbage_max=40)})
    d, k = rig.check_sealed(did)
    assert d["state"] == "complete", d["reason"]
    fate = rig.dev.record.fate
    assert np.all(np.diff(k) == 1) and np.all(fate[k[0]: k[-1] + 1] == SENT)
    c = rig.finish_device()
    exp = expected_counters(rig.dev)
    assert c == {**c, **exp}
    assert exp["bytes_skipped"] > 1000 and c["lost"] == 0 and c["crc_errors"] == 0


def test_sequence_gaps_reject_and_are_counted(rig):
    did = rig.run({"motion": lambda: rig.inject(lose=0.01)})
    d, k = rig.check_sealed(did)
    assert d["state"] == "rejected"
    assert d["reason"].endswith("sample gaps inside the dataset exceed the limit of 0")
    c = rig.finish_device()
    exp = expected_counters(rig.dev)
    assert c == {**c, **exp} and exp["lost"] > 0 and exp["gaps"] > 0


def test_duplicated_frames_are_dropped_and_counted(rig):
    did = rig.run({"plate_start": lambda: rig.inject(duplicate=0.05)})
    d, k = rig.check_sealed(did)
    assert d["state"] == "complete", d["reason"]
    assert np.all(np.diff(k) == 1)  # no row twice, none missing
    c = rig.finish_device()
    exp = expected_counters(rig.dev)
    assert c == {**c, **exp} and exp["duplicates"] > 10


def test_status_invalid_samples_reject_with_the_count(rig):
    did = rig.run({"plate_start": lambda: rig.inject(invalid=0.01)})
    d, _ = rig.check_sealed(did)
    assert d["state"] == "rejected"
    assert "status-invalid samples inside the dataset exceed the limit of 0" in d["reason"]
    c = rig.finish_device()
    assert c == {**c, **expected_counters(rig.dev)}


@pytest.mark.slow
def test_sealed_datasets_survive_later_faults(rig):
    good = rig.run()
    before = rig.dataset(good)
    assert before["state"] == "complete"
    bad = rig.run({"motion": lambda: (rig.unplug(1.0, 0.3), rig.inject(flip=0.05))})
    assert rig.dataset(bad)["state"] in ("interrupted", "rejected")
    rig.finish_device()
    after = rig.dataset(good)
    assert after["checksum"] == before["checksum"] == sha256(after["sample_path"])
    assert after["n_samples"] == before["n_samples"] and after["state"] == "complete"
