"""A full disk and a database that stays locked (issue 16, defect 1): the dataset ends
``interrupted`` with the reason, nothing waits forever under the bench lock, the API keeps
answering (507/503 where it cannot write), free space is watched and arming is refused when
a dataset would not fit.  The data dir is a real 3 MB tmpfs, filled by the test."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_api_flow import wait_for
from test_faults_daemon import AUTH, Rig, sha256

from benchd.samplefile import read_samples

FINAL = ("complete", "rejected", "interrupted", "aborted")
# Short protocol limits: a dataset needs at most (2*10 + 10 + 20) s * 200 Hz * 96 B ~ 1.2 MB.
SMALL = {"rest_timeout_s": 10.0, "motion_start_timeout_s": 10.0, "max_motion_s": 20.0}


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a 3 MB tmpfs (needs root): {r.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(path: Path) -> Path:
    """Write a file until the filesystem is full (ENOSPC)."""
    filler = path / "filler.bin"
    with open(filler, "wb", buffering=0) as f:
        for size in (1 << 16, 4096, 512, 64):
            try:
                while True:
                    f.write(b"\0" * size)
            except OSError:
                pass
    return filler


def timed_get(rig: Rig, url: str, limit_s: float = 15.0) -> dict:
    # Before the fix these calls hung for as long as the disk stayed full (forever); the
    # limit only has to tell "answers" from "hangs", on a heavily loaded machine.
    t0 = time.monotonic()
    r = rig.c.get(url)
    dt = time.monotonic() - t0
    assert r.status_code == 200 and dt < limit_s, (url, r.status_code, dt)
    return r.json() if r.headers["content-type"].startswith("application/json") else {}


@pytest.mark.slow
def test_full_disk_ends_the_dataset_and_the_api_keeps_answering(small_disk):
    rig = Rig(small_disk, min_free_mb=10.0, **SMALL)
    try:
        # Below the 10 MiB warning, but a dataset fits: warned, not refused.
        st = timed_get(rig, "/api/device")["storage"]
        assert st["free_bytes"] > st["dataset_bytes"] and st["low"], st
        assert st["message"].startswith("disk space low"), st
        did, _ = rig.arm()
        rig.act(did, "locked")
        wait_for(lambda: rig.dataset(did)["n_samples"] > 200 or rig.state(did) in FINAL, 30)
        assert rig.state(did) in ("plate_start", "ready")
        filler = fill(small_disk)
        seen = wait_for(lambda: (lambda j: j if j["state"] in FINAL else None)(
            timed_get(rig, f"/api/datasets/{did}")), 60, 0.2)
        assert seen["state"] == "interrupted", seen
        # Whichever write meets the full disk first, the sample file's or the database's,
        # ends the dataset, and the reason names it.
        assert seen["reason"] in (
            "recording stopped: cannot write the sample file (No space left on device)",
            "recording stopped: cannot store to the database (database or disk is full)",
        ), seen["reason"]
        # Everything answers, fast, while the disk is full.
        for url in ("/api/health", "/api/device", "/metrics", "/api/campaigns",
                    f"/api/datasets/{did}"):
            timed_get(rig, url)
        st = timed_get(rig, "/api/device")["storage"]
        assert st["low"] and st["free_bytes"] < st["dataset_bytes"]
        assert "free disk space before arming" in st["message"], st
        # Arming on a full disk: 507 naming the free space, nothing stored.
        n = len(rig.c.get(f"/api/campaigns/{rig.cid}").json()["datasets"])
        r = rig.c.post(f"/api/campaigns/{rig.cid}/datasets", json={"plate": "level"},
                       headers=AUTH)
        assert r.status_code == 507 and "MiB free" in r.json()["detail"], r.text
        assert len(rig.c.get(f"/api/campaigns/{rig.cid}").json()["datasets"]) == n
        # Space comes back: the final state is (or already was) stored, sealed, whole records.
        filler.unlink()
        d = wait_for(lambda: (lambda j: j if j["state"] == "interrupted" and j["checksum"]
                              else None)(rig.bench.storage.get_dataset(did)), 30, 0.2)
        assert d["checksum"] == sha256(d["sample_path"])
        sf = read_samples(d["sample_path"])
        assert sf.torn_bytes == 0 and sf.records.size == d["n_samples"] > 0
        assert d["reason"] == seen["reason"]
        h = wait_for(lambda: (lambda j: j if j["status"] == "ok" else None)(
            rig.c.get("/api/health").json()), 20, 0.2)
        assert h["problems"] == []
        assert rig.c.get("/api/device").json()["thread_errors"] == 0
    finally:
        rig.close()


HOLD = ("import sqlite3,sys,time; c=sqlite3.connect(sys.argv[1], isolation_level=None);"
        "c.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(float(sys.argv[2]));"
        "c.execute('COMMIT')")


@pytest.mark.slow
def test_database_locked_beyond_the_retry_budget_ends_interrupted(tmp_path):
    """The recorder retries a transition's write for store_retry_s (1 s here; the lock is
    held 15 s), then ends the dataset interrupted in memory at once and stores it when the
    lock is gone; GETs answer from memory meanwhile (no API thread waits on the bench
    lock)."""
    # A first rest of 20 s of device time (2 s of wall time): the lock is taken well before
    # plate_start -> ready, however slowly the holder process starts on a loaded machine.
    rig = Rig(tmp_path, None, db_busy_timeout_s=0.3, store_retry_s=1.0, action_wait_s=1.0,
              min_rest_s=20.0)
    holder = None
    try:
        did, _ = rig.arm()
        rig.act(did, "locked")
        wait_for(lambda: rig.state(did) in ("plate_start", *FINAL), 30)
        assert rig.state(did) == "plate_start"
        holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path / "benchd.sqlite"),
                                   "15"], stdout=subprocess.PIPE, text=True)
        assert holder.stdout.readline().strip() == "locked"
        t_locked = time.monotonic()
        assert rig.state(did) == "plate_start"
        # plate_start -> ready (20 s of rest) cannot be stored: retried, then given up.
        seen = wait_for(lambda: (lambda j: j if j["state"] in FINAL else None)(
            timed_get(rig, f"/api/datasets/{did}")), 30, 0.1)
        # Decided while the lock is still held (before the fix: only after it was gone).
        assert holder.poll() is None, f"the lock went {time.monotonic() - t_locked:.1f} s ago"
        assert seen["state"] == "interrupted" and seen["stored"] is False, seen
        # Decided, not stored: it still ranks above what is stored (plate_start, 1), by the
        # protocol's count (plate_start, ready, interrupted): a page keeps it.
        assert seen["transition_seq"] == 3, seen
        assert rig.bench.storage.get_dataset(did)["transition_seq"] == 1
        assert seen["reason"].startswith(
            "recording stopped: cannot store to the database (database is locked)"), seen
        h = timed_get(rig, "/api/health")
        assert h["status"] == "degraded" and "is not stored yet" in h["problems"][0], h
        st = timed_get(rig, "/api/device")
        assert st["storage_errors"] > 1  # retried, not one failed attempt
        holder.wait(30)
        # The lock is gone: the final state is stored (one transition from plate_start).
        d = wait_for(lambda: (lambda j: j if j["state"] == "interrupted" else None)(
            rig.bench.storage.get_dataset(did)), 20, 0.2)
        assert [(t["from_state"], t["to_state"]) for t in d["transitions"]] == [
            ("armed", "plate_start"), ("plate_start", "interrupted")]
        # Stored as one transition (seq 2); the daemon still answers the number it streamed.
        assert d["transition_seq"] == 2
        assert rig.c.get(f"/api/datasets/{did}").json()["transition_seq"] == 3
        assert d["reason"] == seen["reason"] and d["checksum"] == sha256(d["sample_path"])
        sf = read_samples(d["sample_path"])
        assert sf.torn_bytes == 0 and sf.records.size == d["n_samples"] > 0
        assert rig.c.get("/api/health").json()["status"] == "ok"
        did2 = rig.run()  # the bench records again
        assert rig.dataset(did2)["state"] == "complete"
    finally:
        if holder is not None:
            holder.wait(30)
        rig.close()
