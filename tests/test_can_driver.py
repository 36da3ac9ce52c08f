"""fogq over CAN: DBC, assembler rules, and the reader on python-can's virtual bus with exact
accounting against the simulated device."""

from __future__ import annotations

import errno
import os
import threading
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
from drivers.can_errors import CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_LOSTARB
from drivers.frames import SAMPLE_DTYPE
from drivers.link import BUS_ERROR_CLASSES, BusErrors, LinkLost, LinkRestored
from drivers.sim.can_device import SimCanDevice
from drivers.sim.faults import CORRUPT, INCOMPLETE, SENT, Faults
from drivers.sim.imu import SimulatedImu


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


def read_all(drv, dev, limit_s: float = 60.0) -> np.ndarray:
    """Rows until the device has emitted its duration and nothing more arrives."""
    out = []
    quiet, end = 0, time.monotonic() + limit_s
    while time.monotonic() < end and quiet < 3:
        r = drv.read(timeout=0.1).rows
        dev.raise_error()
        out.append(r)
        quiet = quiet + 1 if (r.size == 0 and dev.finished.is_set()) else 0
    return np.concatenate(out)


def test_virtual_bus_1khz_dropped_and_duplicated_messages_exact_accounting():
    faults = Faults(drop_message=0.01, dup_message=0.01, duplicate=0.005, lose=0.005,
                    flip=0.005, invalid=0.01)
    seed, speed, dur = 4, 2.0, 10.0
    ch = "test-can-acceptance"
    dev = SimCanDevice(ch, rate_hz=1000.0, speed=speed, duration_s=dur, faults=faults, seed=seed)
    drv = CanDriver("virtual", ch, rate_hz=1000.0, speed=speed)
    try:
        dev.start()
        rows = read_all(drv, dev)
        c, cc = drv.counters, drv.can_counters
    finally:
        drv.close()
        dev.close()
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
    g, a = SimulatedImu(sample_kind="increment", rate_hz=1000.0, seed=seed).generate(10000)
    L = FogqCanLayout()
    assert np.all(np.abs(rows["gyro"] - g[sent]) <= L.gyro_lsb * 1.0000001)
    assert np.all(np.abs(rows["accel"] - a[sent]) <= L.accel_lsb * 1.0000001)
    np.testing.assert_allclose(rows["t_device"], sent / 1000.0)


def test_bus_error_in_receive_thread_is_raised_from_read():
    drv = CanDriver("virtual", "test-can-broken", reconnect=False)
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


# ---- link robustness (issue 17) ----------------------------------------------------------


class Switch:
    """The faults of a CAN link, flipped by the test: the interface is down (``recv`` fails
    with ENETDOWN as python-can's socketcan raises it), or the adapter is gone (``recv``
    fails with ENODEV and opening fails with CanInitializationError)."""

    def __init__(self, channel: str) -> None:
        self.channel = channel
        self.down = threading.Event()
        self.removed = threading.Event()
        self.opened = 0

    def open(self) -> can.BusABC:
        if self.removed.is_set():
            raise can.CanInitializationError(f"cannot bind to {self.channel}: No such device",
                                             errno.ENODEV)
        self.opened += 1
        return SwitchedBus(self)


class SwitchedBus(can.BusABC):
    """python-can's virtual bus behind a :class:`Switch`."""

    def __init__(self, switch: Switch) -> None:
        self.switch = switch
        self.inner = can.Bus(interface="virtual", channel=switch.channel)
        super().__init__(channel=switch.channel)

    def _recv_internal(self, timeout):
        sw = self.switch
        for flag, code, words in ((sw.removed, errno.ENODEV, "No such device"),
                                  (sw.down, errno.ENETDOWN, "Network is down")):
            if flag.is_set():
                while self.inner.recv(timeout=0) is not None:
                    pass  # what arrives on a dead link is never received
                time.sleep(min(timeout or 0.0, 0.01))
                raise can.CanOperationError(f"Failed to receive: {words}", code)
        return self.inner.recv(timeout=timeout), False

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


def error_frame(class_bits: int, ctrl: int = 0) -> can.Message:
    return can.Message(is_error_frame=True, arbitration_id=class_bits,
                       data=bytes([0, ctrl, 0, 0, 0, 0, 0, 0]))


def pump(drv, pieces: list, until, limit_s: float = 20.0) -> None:
    end = time.monotonic() + limit_s
    while not until():
        assert time.monotonic() < end, "condition not met"
        pieces += list(drv.read(timeout=0.05).pieces())


def count(pieces, cls) -> int:
    return sum(isinstance(p, cls) for p in pieces)


def test_outages_reconnect_with_backoff_and_are_accounted_exactly():
    ch = "test-can-outages"
    sw = Switch(ch)
    dev = SimCanDevice(ch, rate_hz=1000.0, speed=1.0, duration_s=6.0, seed=6)
    drv = CanDriver("virtual", ch, rate_hz=1000.0, bus_factory=sw.open, backoff_s=0.005,
                    backoff_max_s=0.05)
    pieces: list = []
    try:
        dev.start()
        rows_seen = lambda n: sum(len(p) for p in pieces if isinstance(p, np.ndarray)) > n  # noqa: E731
        pump(drv, pieces, lambda: rows_seen(500))
        for flag in (sw.down, sw.removed):  # interface down, then the adapter pulled
            k = count(pieces, LinkRestored)
            flag.set()
            pump(drv, pieces, lambda k=k: count(pieces, LinkLost) > k)
            assert not drv.connected
            time.sleep(0.4)  # dead for > 1 wrap of the 8-bit counter; the driver keeps trying
            flag.clear()
            pump(drv, pieces, lambda k=k: count(pieces, LinkRestored) > k and rows_seen(0))
        other = can.Bus(interface="virtual", channel=ch)
        for bits, ctrl in ((CAN_ERR_CRTL, 0x10), (CAN_ERR_CRTL, 0x08), (CAN_ERR_LOSTARB, 0),
                           (0x08, 0), (CAN_ERR_BUSOFF, 0)):
            other.send(error_frame(bits, ctrl))  # passive, warning, arbitration, other, off
        other.shutdown()
        pump(drv, pieces, lambda: count(pieces, LinkRestored) == 3)
        assert dev.finished.wait(30)
        quiet = 0
        while quiet < 3:
            b = drv.read(timeout=0.1)
            pieces += list(b.pieces())
            quiet = 0 if (b.size or b.events) else quiet + 1
        dev.raise_error()
        c, cc = drv.counters, drv.can_counters
    finally:
        drv.close()
        dev.close()
    assert not any(t.is_alive() for t in drv._threads)  # no thread left behind
    link = [p for p in pieces if isinstance(p, LinkLost | LinkRestored)]
    assert [type(p) for p in link] == [LinkLost, LinkRestored] * 3
    assert "interface down" in link[0].reason and "Network is down" in link[0].reason
    assert "adapter removed" in link[2].reason and "bus-off" in link[4].reason
    assert [p.reconnects for p in link[1::2]] == [1, 2, 3] and c.reconnects == 3
    # A bus that opens while the interface is still down is not "back": probing re-opens
    # (with backoff) happened, but only one LinkRestored per outage.
    assert sw.opened > 4
    # Rows between two link events are contiguous; every gap sits at an outage.
    segments, cur = [], []
    for p in pieces:
        if isinstance(p, np.ndarray):
            cur.append(p)
        elif isinstance(p, LinkLost):
            segments.append(np.concatenate(cur))
            cur = []
    segments.append(np.concatenate(cur))
    assert len(segments) == 4
    rows = np.concatenate(segments)
    k = rows["seq"] - rows["seq"][0]  # the driver was listening from sample 0
    assert rows["seq"][0] == 0 and np.all(np.diff(k) > 0)
    for seg in segments:
        assert np.all(np.diff(seg["seq"]) == 1)
    jumps = np.diff(k) - 1
    assert c.gaps == int(np.count_nonzero(jumps)) >= 2  # down and removed lost samples
    assert jumps.max() > 256  # an outage longer than a counter wrap
    assert c.lost == int(jumps.sum())
    assert c.lost + k.size == k[-1] + 1 and c.duplicates == 0
    # The values are the device's samples: find each segment's true first index by its data
    # (random increments: unique), then every row of the segment matches, in order.
    g, _ = SimulatedImu(sample_kind="increment", rate_hz=1000.0, seed=6).generate(dev.record.n)
    lsb = FogqCanLayout().gyro_lsb * 1.0000001
    true_first = []
    for seg in segments:
        hit = np.flatnonzero(np.all(np.abs(g - seg["gyro"][0]) <= lsb, axis=1))
        assert hit.size == 1
        true_first.append(int(hit[0]))
        idx = true_first[-1] + np.arange(seg.size)
        assert np.all(np.abs(seg["gyro"] - g[idx]) <= lsb)
    # Across an outage the 8-bit counter gives the loss modulo 256; the whole wraps come from
    # host time (exact unless the host was late by a quarter wrap, docs/reliability.md).
    true_jumps = np.diff(true_first) - np.array([s.size for s in segments[:-1]])
    seg_starts = np.cumsum([s.size for s in segments[:-1]])
    drv_jumps = jumps[seg_starts - 1]
    assert np.all((drv_jumps - true_jumps) % 256 == 0), (drv_jumps, true_jumps)
    # Error frames by class, exactly; and the same counts came as events in the stream.
    assert (cc.error_frames, cc.bus_off, cc.error_passive, cc.error_warning,
            cc.arbitration_lost, cc.other_errors) == (5, 1, 1, 1, 1, 1)
    ev = {n: sum(p.counts.get(n, 0) for p in pieces if isinstance(p, BusErrors))
          for n in BUS_ERROR_CLASSES}
    assert ev == {n: 1 for n in BUS_ERROR_CLASSES} and cc.unknown == 0


def test_close_while_the_adapter_is_gone_returns_at_once():
    ch = "test-can-gone"
    sw = Switch(ch)
    drv = CanDriver("virtual", ch, bus_factory=sw.open, backoff_s=0.05, backoff_max_s=0.4)
    sw.removed.set()  # recv fails, every re-open fails: the thread backs off
    end = time.monotonic() + 5
    while drv.connected and time.monotonic() < end:
        drv.read(timeout=0.05)
    assert not drv.connected
    time.sleep(0.5)
    t0 = time.monotonic()
    drv.close()
    assert time.monotonic() - t0 < 1.0
    assert not any(t.is_alive() for t in drv._threads)


VCAN = os.environ.get("BENCHD_VCAN", "vcan0")


@pytest.mark.skipif(not os.path.exists(f"/sys/class/net/{VCAN}"),
                    reason=f"no vcan interface {VCAN} on this machine (socketcan path "
                           f"untested here; create one: ip link add dev {VCAN} type vcan && "
                           f"ip link set up {VCAN}, or set BENCHD_VCAN)")
def test_socketcan_on_vcan_exact_accounting():
    faults = Faults(drop_message=0.01, flip=0.005)
    tx = can.Bus(interface="socketcan", channel=VCAN)
    dev = SimCanDevice(VCAN, bus=tx, rate_hz=500.0, speed=1.0, duration_s=3.0, faults=faults,
                       seed=2)
    drv = CanDriver("socketcan", VCAN, rate_hz=500.0)
    try:
        dev.start()
        rows = read_all(drv, dev, 30.0)
        c, cc = drv.counters, drv.can_counters
    finally:
        drv.close()
        dev.close()
        tx.shutdown()
    fate = dev.record.fate
    sent = np.flatnonzero(fate == SENT)
    np.testing.assert_array_equal(rows["seq"] - rows["seq"][0], sent - sent[0])
    assert cc.incomplete == int(np.count_nonzero(fate == INCOMPLETE))
    assert cc.crc_errors == c.crc_errors == int(np.count_nonzero(fate == CORRUPT))
    assert not any(t.is_alive() for t in drv._threads)
