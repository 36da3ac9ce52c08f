"""CAN faults through the real CAN driver and the daemon (``sim://?transport=can``: a
simulated FOG/Q-Flex IMU sending the four fogq messages per sample on python-can's virtual
bus): missing parts of samples, repeated parts, corrupted data (CRC-8), and bus error frames.
The daemon's counters equal the device's own record exactly."""

from __future__ import annotations

import can
import numpy as np
import pytest
from test_faults_daemon import Rig

from drivers.sim_device import CORRUPT, INCOMPLETE, SENT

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


def test_repeated_parts_and_error_frames_lose_nothing(rig):
    n_err = 25

    def faults() -> None:
        rig.inject(dup_message=0.05)
        bus = can.Bus(interface="virtual", channel=rig.dev.channel)
        try:
            for _ in range(n_err):  # bus error frames between the data frames
                bus.send(can.Message(is_error_frame=True, arbitration_id=0, data=b""))
        finally:
            bus.shutdown()

    did = rig.run({"plate_start": faults})
    d, k = rig.check_sealed(did)
    assert d["state"] == "complete", d["reason"]
    assert np.all(np.diff(k) == 1)
    rig.finish_device()
    st = rig.c.get("/api/device").json()
    exp = can_expected(rig.dev)
    assert exp["dup_messages"] > 10
    assert st["can"]["dup_messages"] == exp["dup_messages"]
    assert st["can"]["unknown"] == n_err  # error frames are counted, not decoded
    assert st["counters"]["lost"] == 0 and st["counters"]["gaps"] == 0


def test_corrupted_can_data_is_a_crc_error(rig):
    did = rig.run({"motion": lambda: rig.inject(flip=0.01)})
    d, _ = rig.check_sealed(did)
    assert d["state"] == "rejected"
    rig.finish_device()
    st = rig.c.get("/api/device").json()
    exp = can_expected(rig.dev)
    assert exp["crc_errors"] > 0
    assert st["can"]["crc_errors"] == st["counters"]["crc_errors"] == exp["crc_errors"]
    assert st["counters"]["lost"] == exp["lost"]
