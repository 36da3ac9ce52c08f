"""Fault injection through the real serial driver and the real daemon (issue 7).

``benchd`` runs the simulated bench (``sim://``: a simulated KVH behind a pty, read by the
real serial driver, which knows the simulated clock's speed); faults are switched on at
chosen moments of a dataset by replacing the device's :class:`Faults`.  For each fault: the
daemon stays up, the dataset ends in the right state with the right reason, the sealed file
matches its stored checksum and holds exactly the samples the device sent in its window, and
the daemon's counters equal the device's own record of what it did.

The rig and the expected counters (:class:`Rig`, :func:`expected_counters`) are in
tests/helpers/faults_rig.py, shared by the ``test_faults_*`` modules.
"""

from __future__ import annotations

import re
import time
from typing import Any

import numpy as np
import pytest
from helpers.faults_rig import RATE, SPEED, Rig, expected_counters
from helpers.files import sha256
from helpers.waits import wait_for

from drivers.sim.faults import DOWN, SENT

SLOW_RATE = 100.0  # slow_rig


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
    assert k.size, (d["transitions"], a, b, rig.bench.recorder.snapshot())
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
