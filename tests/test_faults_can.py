"""CAN faults through the real CAN driver and the daemon (``sim://?transport=can``: a
simulated FOG/Q-Flex IMU sending the four fogq messages per sample on python-can's virtual
bus): missing parts of samples, repeated parts, corrupted data (CRC-8), bus error frames by
class (a fault rule of the protocol) and a bus-off (an outage: the dataset ends
``interrupted`` as when a serial cable is pulled, and the driver reconnects).  The daemon's
counters equal the device's own record exactly."""

from __future__ import annotations

import re

import numpy as np
import pytest
from helpers.faults_rig import Rig
from helpers.waits import wait_for

from drivers.can_errors import CAN_ERR_BUSOFF, CAN_ERR_CRTL
from drivers.sim.faults import CORRUPT, INCOMPLETE, SENT

URL = "sim://?transport=can&format=fogq&rate=200&speed=10&seed=9"


@pytest.fixture
def rig(tmp_path):
    r = Rig(tmp_path, URL)
    yield r
    r.close()


def can_expected(dev) -> dict[str, int]:
    fate = dev.record.fate
    sent = np.flatnonzero(fate == SENT)
    seen = fate[sent[0]: sent[-1] + 1]
    return {"lost": int(np.count_nonzero(seen != SENT)),
            "incomplete": int(np.count_nonzero(fate == INCOMPLETE)),
            "crc_errors": int(np.count_nonzero(fate == CORRUPT)),
            "dup_messages": int(dev.record.dup_messages)}


def test_missing_message_parts_reject_and_are_counted(rig):
    did = rig.run({"plate_start": lambda: rig.inject(drop_message=0.02)})
    d, k = rig.check_sealed(did)
    assert d["state"] == "rejected"
    assert "sample gaps inside the dataset exceed the limit of 0" in d["reason"]
    assert np.all(rig.dev.record.fate[k] == SENT)
    rig.finish_device()
    st = rig.c.get("/api/device").json()
    exp = can_expected(rig.dev)
    assert exp["incomplete"] > 0
    assert st["can"]["incomplete"] == exp["incomplete"]
    assert st["counters"]["lost"] == exp["lost"] == exp["incomplete"]


def test_repeated_parts_lose_nothing(rig):
    did = rig.run({"plate_start": lambda: rig.inject(dup_message=0.05)})
    d, k = rig.check_sealed(did)
    assert d["state"] == "complete", d["reason"]
    assert np.all(np.diff(k) == 1)
    rig.finish_device()
    st = rig.c.get("/api/device").json()
    exp = can_expected(rig.dev)
    assert exp["dup_messages"] > 10
    assert st["can"]["dup_messages"] == exp["dup_messages"]
    assert st["counters"]["lost"] == 0 and st["counters"]["gaps"] == 0


def locked_until_final(rig, fault) -> int:
    """Arm, lock, inject ``fault()`` and wait until the dataset ends (whatever the state it
    reached meanwhile: the fault arrives at a device time, the technician is not needed)."""
    did, _ = rig.arm()
    rig.act(did, "locked")
    fault()
    wait_for(lambda: rig.state(did) in ("complete", "rejected", "interrupted", "aborted"), 60)
    return did


def test_bus_error_frames_are_counted_by_class_and_reject(rig):
    n = 25  # error-passive (controller status 0x10), then "other" (protocol violation)
    frames = [(CAN_ERR_CRTL, 0x10)] * n + [(0x08, 0)] * n
    did = locked_until_final(rig, lambda: rig.dev.schedule_bus_errors(0.2, frames))
    d, k = rig.check_sealed(did)
    assert d["state"] == "rejected", d["reason"]
    # The frames may span two blocks: the first report already breaks the limit of 0.
    assert re.fullmatch(r"\d+ CAN bus errors inside the dataset exceed the limit of 0",
                        d["reason"]), d["reason"]
    assert 1 <= d["counts"]["bus_errors"] <= 2 * n and np.all(np.diff(k) == 1)
    rig.finish_device()
    st = rig.c.get("/api/device").json()
    can_st = st["can"]
    assert rig.dev.record.error_frames == 2 * n
    assert (can_st["error_frames"], can_st["error_passive"], can_st["other_errors"]) == (
        2 * n, n, n)
    assert can_st["bus_off"] == can_st["error_warning"] == can_st["arbitration_lost"] == 0
    assert can_st["unknown"] == 0  # error frames are not unknown ids
    assert st["counters"]["lost"] == 0 and st["counters"]["reconnects"] == 0


def test_bus_off_interrupts_like_a_pulled_cable_and_reconnects(tmp_path):
    # 2x, not 10x: the few samples missed while the bus re-opens are placed by host time
    # (8-bit counter), which must not be late by 3/4 of a wrap on a loaded test machine.
    rig = Rig(tmp_path, "sim://?transport=can&format=fogq&rate=200&speed=2&seed=9")
    try:
        out: dict[str, int] = {}
        did = locked_until_final(rig, lambda: out.setdefault(
            "k", rig.dev.schedule_bus_errors(0.5, [(CAN_ERR_BUSOFF, 0)])))
        d, k = rig.check_sealed(did)
        assert d["state"] == "interrupted", d["reason"]
        assert d["reason"].startswith("device lost: CAN bus-off on "), d["reason"]
        assert [t["from_state"] for t in d["transitions"]][-1] in ("plate_start", "ready")
        # Every sample up to the bus-off is in the file, contiguous, and nothing after it.
        assert k.size and np.all(np.diff(k) == 1) and k[-1] == out["k"]
        rig.finish_device()
        st = rig.c.get("/api/device").json()
        c = st["counters"]
        assert st["connected"] and c["reconnects"] == 1 and st["can"]["bus_off"] == 1
        # Exact accounting: every sample the device sent after the driver's first is either
        # delivered or counted lost (sent while the bus was re-opening): one gap at most.
        sent = np.flatnonzero(rig.dev.record.fate == SENT)
        assert c["frames"] + c["lost"] == sent[-1] - sent[0] + 1
        assert c["gaps"] == (1 if c["lost"] else 0) and c["duplicates"] == 0
    finally:
        rig.close()
