"""fogq over CAN: DBC, assembler rules, and the reader on python-can's virtual bus with exact
accounting against the simulated device."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from drivers.base import DeviceError, ReceiveThreadError
from drivers.can_codec import (
    DBC_PATH,
    CanAssembler,
    CanEncoder,
    FogqCanLayout,
    crc8_j1850,
)
from drivers.can_driver import CanDriver
from drivers.frames import SAMPLE_DTYPE
from drivers.sim_device import CORRUPT, INCOMPLETE, SENT, Faults, SimCanDevice
from solver.simulator import SimulatedImu


def messages(seq, dtheta=None, dv=None, status=0x77):
    n = len(seq)
    enc = CanEncoder()
    dt = np.full((n, 3), 1e-5) if dtheta is None else dtheta
    v = np.full((n, 3), 9.8e-3) if dv is None else dv
    return enc.encode(np.asarray(seq), dt, v, 30.0, 31.0, status)


def flat(per_sample, t=0.0):
    return [(aid, d, t) for s in per_sample for aid, d in s]


def test_crc8_sae_j1850_check_value():
    # The catalogue check value of CRC-8/SAE-J1850 for "123456789".
    assert crc8_j1850(b"123456789") == 0x4B


def test_dbc_is_shipped_and_decoded_by_cantools():
    L = FogqCanLayout()
    assert L.path == DBC_PATH and L.ids == [0x100, 0x101, 0x102, 0x103]
    # LSBs: 2^-33 rad, 2^-27 m/s, 2^-8 degC
    assert L.gyro_lsb.tolist() == [2.0**-33] * 3 and L.accel_lsb.tolist() == [2.0**-27] * 3
    assert L.temp_lsb == 2.0**-8


def test_bad_dbc_is_rejected_with_its_name(tmp_path):
    text = DBC_PATH.read_text().split("BO_ 259")[0]
    bad = tmp_path / "short.dbc"
    bad.write_text(text)
    with pytest.raises(ValueError, match=r"short\.dbc.*FOGQ_S"):
        FogqCanLayout(bad)
    with pytest.raises(ValueError, match="does not exist"):
        FogqCanLayout(tmp_path / "none.dbc")


def test_roundtrip_and_quantization_residue_is_carried():
    rng = np.random.default_rng(1)
    n = 500
    dth = rng.normal(0, 1e-4, (n, 3)) + 3.3e-10  # a bias far below one LSB (1.16e-10 rad)
    dv = rng.normal(9.8e-3, 1e-5, (n, 3))
    asm = CanAssembler()
    rows = asm.feed(flat(messages(np.arange(n), dth, dv)))
    assert rows.size == n and asm.counters.samples == n
    L = asm.layout
    assert np.all(np.abs(rows["gyro"] - dth) <= L.gyro_lsb)
    assert np.all(np.abs(rows["accel"] - dv) <= L.accel_lsb)
    # the running sums never drift by more than half an LSB: quantization does not accumulate
    err = np.abs(np.cumsum(rows["gyro"] - dth, axis=0))
    assert err.max() <= 0.5 * L.gyro_lsb[0] + 1e-22
    np.testing.assert_array_equal(rows["seq"], np.arange(n) % 256)
    assert np.all(rows["temperature"] == 30.0) and np.all(rows["temperature_accel"] == 31.0)
    assert np.all(rows["valid"])


def test_mixed_counters_are_dropped_never_merged():
    ms = messages([7, 8, 9])
    a7, b7, c7, s7 = ms[0]
    a8, b8, c8, s8 = ms[1]
    stream = [a7, b7, c8, s8] + list(ms[2])  # 7 lacks C, S; 8 lacks A, B
    asm = CanAssembler()
    rows = asm.feed([(aid, d, 0.0) for aid, d in stream])
    assert rows["seq"].tolist() == [9]
    assert asm.counters.incomplete == 2 and asm.counters.samples == 1


def test_duplicates_ignored_conflicts_and_crc_errors_dropped():
    ms = messages([1, 2, 3, 4])
    asm = CanAssembler()
    s1 = list(ms[0])
    s1.insert(1, s1[0])  # repeated A, identical
    s2 = list(ms[1])
    aid, d = s2[1]
    s2.insert(2, (aid, bytes([d[0]]) + bytes(7)))  # repeated B, different bytes
    s3 = list(ms[2])
    aid, d = s3[2]
    s3[2] = (aid, d[:3] + bytes([d[3] ^ 0x10]) + d[4:])  # flipped data bit
    stream = s1 + list(ms[0]) + s2 + s3 + list(ms[3]) + [(0x555, bytes(8))]
    rows = asm.feed([(a, x, 0.0) for a, x in stream])
    c = asm.counters
    assert rows["seq"].tolist() == [1, 4]  # 1 once although re-sent; 2 conflict; 3 bad CRC
    assert c.dup_messages == 5 and c.conflicts == 1 and c.crc_errors == 1 and c.unknown == 1


def test_virtual_bus_1khz_dropped_and_duplicated_messages_exact_accounting():
    faults = Faults(drop_message=0.01, dup_message=0.01, duplicate=0.005, lose=0.005,
                    flip=0.005, invalid=0.01)
    seed, speed, dur = 4, 2.0, 10.0
    ch = "test-can-acceptance"
    dev = SimCanDevice(ch, rate_hz=1000.0, speed=speed, duration_s=dur, faults=faults, seed=seed)
    drv = CanDriver("virtual", ch, rate_hz=1000.0, speed=speed)
    out = []
    try:
        dev.start()
        quiet, end = 0, time.monotonic() + 60
        while time.monotonic() < end and quiet < 3:
            r = drv.read(timeout=0.1).rows
            dev.raise_error()
            out.append(r)
            quiet = quiet + 1 if (r.size == 0 and dev.finished.is_set()) else 0
        c, cc = drv.counters, drv.can_counters
    finally:
        drv.close()
        dev.close()
    rows = np.concatenate(out)
    rec = dev.record
    fate = rec.fate
    sent = np.flatnonzero(fate == SENT)
    assert fate.size == 10000 and sent[0] == 0
    np.testing.assert_array_equal(rows["seq"], sent)  # each complete sample once, in order
    assert cc.incomplete == int(np.count_nonzero(fate == INCOMPLETE)) > 0
    assert cc.crc_errors == c.crc_errors == int(np.count_nonzero(fate == CORRUPT)) > 0
    assert cc.dup_messages == rec.dup_messages > 0
    assert cc.conflicts == 0 and cc.unknown == 0
    inner = fate[: sent[-1] + 1] != SENT
    assert c.lost == int(np.count_nonzero(inner))
    assert c.duplicates == 0
    assert c.invalid == int(np.count_nonzero(rec.invalid[sent])) > 0
    np.testing.assert_array_equal(~rows["valid"], rec.invalid[sent])
    # values are the simulated IMU's increments to one LSB
    g, a = SimulatedImu(kind="increment", rate_hz=1000.0, seed=seed).generate(10000)
    L = FogqCanLayout()
    assert np.all(np.abs(rows["gyro"] - g[sent]) <= L.gyro_lsb * 1.0000001)
    assert np.all(np.abs(rows["accel"] - a[sent]) <= L.accel_lsb * 1.0000001)
    np.testing.assert_allclose(rows["t_device"], sent / 1000.0)


def test_bus_error_in_receive_thread_is_raised_from_read():
    drv = CanDriver("virtual", "test-can-broken")
    drv.bus.shutdown()  # the next recv() in the receive thread raises CanOperationError
    with pytest.raises(DeviceError, match="CAN receive failed") as ei:
        end = time.monotonic() + 5
        while time.monotonic() < end:
            drv.read(timeout=0.1)
    assert isinstance(ei.value.__cause__, can.CanError)
    drv.close()
    assert not any(t.is_alive() for t in drv._threads)


def test_timeout_empty_and_unknown_interface_error():
    with CanDriver("virtual", "test-can-idle") as drv:
        r = drv.read(timeout=0.1).rows
        assert r.size == 0 and r.dtype == SAMPLE_DTYPE
    with pytest.raises(DeviceError, match="cannot open CAN bus"):
        CanDriver("no-such-interface", "x")


class _FailingBus(can.BusABC):
    """A bus whose receive path fails with a non-CAN exception (e.g. a vendor bug)."""

    def __init__(self) -> None:
        super().__init__(channel="failing")

    def _recv_internal(self, timeout):
        raise RuntimeError("vendor library crashed")

    def send(self, msg, timeout=None):  # pragma: no cover - never called
        raise NotImplementedError


def test_any_receive_thread_exception_is_surfaced_not_swallowed():
    drv = CanDriver("virtual", "unused", bus=_FailingBus())
    with pytest.raises(ReceiveThreadError, match="vendor library crashed") as ei:
        drv.read(timeout=2.0)
    assert isinstance(ei.value.__cause__, RuntimeError)
    with pytest.raises(ReceiveThreadError):  # stays failed: never silently recovers
        drv.read(timeout=0.1)
    drv.close()
