"""CAN frames received in blocks (drivers/can_rx.py): the raw arrays keep every field
python-can gives, the virtual bus is drained in order, the socketcan raw-socket path
(on a socket pair, drivers/sim/socketcan.py) decodes as python-can's own path does, and
the batch decoder's counters stay exact when blocks cut samples anywhere."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from drivers.base import DeviceError
from drivers.can_batch import BatchCanAssembler, feed_frames
from drivers.can_codec import CanAssembler, CanEncoder
from drivers.can_driver import CanDriver
from drivers.can_errors import CAN_ERR_BUSOFF, CAN_ERR_LOSTARB
from drivers.can_rx import (
    ERROR,
    REMOTE,
    FrameSource,
    RawFrames,
    SocketcanSource,
    drain_virtual,
    frame_source,
)
from drivers.link import BusErrors, CrcErrors
from drivers.sim.can_device import SimCanDevice
from drivers.sim.faults import CORRUPT, INCOMPLETE, SENT, Faults
from drivers.sim.socketcan import SocketPairCanBus, socket_pair


def odd_messages() -> list[can.Message]:
    """One of each kind the decoder must tell apart."""
    return [
        can.Message(arbitration_id=0x123, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF, data=bytes(range(10, 18)), is_extended_id=True),
        can.Message(arbitration_id=0x124, data=b"\x01\x02\x03", is_extended_id=False),
        can.Message(arbitration_id=CAN_ERR_LOSTARB, is_error_frame=True,
                    data=bytes([0, 7, 0, 0, 0, 0, 0, 0])),
        can.Message(arbitration_id=0x125, is_remote_frame=True, dlc=8, is_extended_id=False),
    ]


def test_raw_frames_from_messages_keep_every_field() -> None:
    ms = odd_messages() + [can.Message(arbitration_id=0x126, is_fd=True, data=bytes(12),
                                       is_extended_id=False)]
    f = RawFrames.from_messages(ms, 5.0)
    assert f.t == 5.0 and len(f) == 6 and f.messages is ms
    assert f.ids.tolist() == [0x123, 0x1ABCDEF, 0x124, CAN_ERR_LOSTARB, 0x125, 0x126]
    assert f.length is not None and f.length.tolist() == [8, 8, 3, 8, 0, 12]
    assert f.flags is not None and f.flags.tolist() == [0, 0, 0, ERROR, REMOTE, 0]
    assert f.data[1].tobytes() == bytes(range(10, 18))
    assert f.data[2].tobytes() == b"\x01\x02\x03" + bytes(5)  # zero padded
    assert [e.arbitration_id for e in f.error_frames()] == [CAN_ERR_LOSTARB]
    assert f.bus_off_index() is None
    plain = RawFrames.from_messages(ms[:2])
    assert plain.length is None and plain.flags is None  # the fast form
    off = RawFrames.from_messages(ms[:2] + [can.Message(arbitration_id=CAN_ERR_BUSOFF,
                                                        is_error_frame=True)] + ms[:1])
    assert off.bus_off_index() == 2 and len(off.head(3)) == 3


def test_socketcan_raw_frames_equal_python_cans_own_capture() -> None:
    """The same kernel frames read raw and through python-can's capture_message."""
    ms = odd_messages()
    got = {}
    for how in ("raw", "python-can"):
        a, b = socket_pair("unix")
        tx, rx = SocketPairCanBus(a, "dev"), SocketPairCanBus(b)
        try:
            for m in ms:
                tx.send(m)
            if how == "raw":
                src = frame_source(rx, lambda: False)
                assert isinstance(src, SocketcanSource)
                assert src.wait(5.0)
                got[how] = src.drain(100)
            else:
                got[how] = RawFrames.from_messages([rx.recv(5.0) for _ in ms])
        finally:
            tx.shutdown()
            rx.shutdown()
    raw, ref = got["raw"], got["python-can"]
    assert raw.messages is None and len(raw) == len(ms)
    np.testing.assert_array_equal(raw.ids, ref.ids)
    np.testing.assert_array_equal(raw.flags, ref.flags)
    np.testing.assert_array_equal(raw.data, ref.data)
    # python-can reports a remote frame's dlc as its length (0 data bytes on the wire)
    assert raw.length.tolist() == [8, 8, 3, 8, 8] and ref.length.tolist() == [8, 8, 3, 8, 0]


@pytest.mark.parametrize("recvmmsg", [True, False])
def test_socketcan_source_reads_only_what_is_queued(recvmmsg: bool) -> None:
    """recvmmsg(2) or one recv_into a frame: the same frames, at most the buffer's
    capacity a call, datagrams that are not one classic frame left out."""
    a, b = socket_pair("unix")
    tx, rx = SocketPairCanBus(a, "dev"), SocketPairCanBus(b)
    try:
        src = SocketcanSource(rx, lambda: False, capacity=8, rcvbuf=1 << 18)
        assert (src._mmsg is not None) is True  # Linux has recvmmsg
        if not recvmmsg:
            src._mmsg = None
        assert not src.wait(0.0)  # nothing queued: no block
        a.send(b"x" * 10)  # not a struct can_frame: skipped
        for k in range(10):
            tx.send(can.Message(arbitration_id=k, data=bytes([k] * 8), is_extended_id=False))
        blocks = []
        end = time.monotonic() + 60
        while sum(map(len, blocks)) < 10 and time.monotonic() < end:
            if src.wait(0.1):
                blocks.append(src.drain(100))
        assert all(len(x) <= 8 for x in blocks) and len(blocks) >= 2  # 8 slots a call
        ids = np.concatenate([x.ids for x in blocks])
        assert ids.tolist() == list(range(10))  # earlier blocks are copies, not the buffer
        data = np.concatenate([x.data for x in blocks])
        assert data.tolist() == [[k] * 8 for k in range(10)]
    finally:
        tx.shutdown()
        rx.shutdown()


def test_drain_virtual_takes_the_queue_in_order_and_respects_the_limit() -> None:
    tx = can.Bus(interface="virtual", channel="test-can-rx-drain")
    rx = can.Bus(interface="virtual", channel="test-can-rx-drain")
    try:
        for k in range(50):
            tx.send(can.Message(arbitration_id=k, data=bytes(8), is_extended_id=False))
        first = drain_virtual(rx, 20)
        rest = drain_virtual(rx, 1000)
        assert [m.arbitration_id for m in first + rest] == list(range(50))
        assert drain_virtual(rx, 1000) == [] and rx.recv(0.0) is None
    finally:
        tx.shutdown()
        rx.shutdown()
    with pytest.raises(can.CanOperationError):
        drain_virtual(rx, 10)  # as recv on a shut-down bus


def test_virtual_source_with_filters_keeps_python_cans_filtering() -> None:
    tx = can.Bus(interface="virtual", channel="test-can-rx-filter")
    rx = can.Bus(interface="virtual", channel="test-can-rx-filter",
                 can_filters=[{"can_id": 0x10, "can_mask": 0x7F0, "extended": False}])
    try:
        src = frame_source(rx, lambda: False)
        assert type(src) is FrameSource and not src._virtual
        for k in (0x11, 0x20, 0x12, 0x30, 0x13):
            tx.send(can.Message(arbitration_id=k, data=bytes(8), is_extended_id=False))
        got: list[int] = []
        end = time.monotonic() + 60
        while len(got) < 3 and time.monotonic() < end:
            if src.wait(0.1):  # python-can's recv(0) stops at a filtered message
                got += src.drain(100).ids.tolist()
        assert got == [0x11, 0x12, 0x13]
    finally:
        tx.shutdown()
        rx.shutdown()
    plain = can.Bus(interface="virtual", channel="test-can-rx-plain")
    try:
        assert frame_source(plain, lambda: False)._virtual
    finally:
        plain.shutdown()


# ---- blocks cutting samples: the batch decoder against the per-message reference ----------

def samples(seq: np.ndarray) -> list[tuple[int, bytes]]:
    rng = np.random.default_rng(int(seq[0]))
    n = len(seq)
    per = CanEncoder().encode(seq, rng.normal(0, 1e-4, (n, 3)), rng.normal(9.8e-3, 1e-5, (n, 3)))
    return [m for s in per for m in s]


def frames(msgs: list[tuple[int, bytes]], t: float) -> RawFrames:
    return RawFrames.from_messages([can.Message(arbitration_id=a, data=d, is_extended_id=False)
                                    for a, d in msgs], t)


def both(blocks: list[list[tuple[int, bytes]]]) -> tuple[np.ndarray, BatchCanAssembler,
                                                         CanAssembler]:
    """Rows of the batch decoder fed ``blocks`` one call each, checked against the
    per-message assembler fed them all at once (its rules know nothing of blocks)."""
    fast, ref = BatchCanAssembler(), CanAssembler()
    rows = [p for k, b in enumerate(blocks) for p in feed_frames(fast, [frames(b, 1.0 + k)])
            if isinstance(p, np.ndarray)]
    want = ref.feed([(a, d, 0.0) for b in blocks for a, d in b])
    got = np.concatenate(rows) if rows else want[:0]
    np.testing.assert_array_equal(got["seq"], want["seq"])
    np.testing.assert_array_equal(got["gyro"], want["gyro"])
    assert fast.counters.as_dict() == ref.counters.as_dict()
    return got, fast, ref


@pytest.mark.parametrize("cut", range(1, 8))
def test_block_boundary_inside_a_sample_and_counter_wrap(cut: int) -> None:
    """Blocks of 13 messages (never whole samples) starting ``cut`` messages into the
    stream; the 8-bit rolling counter wraps 255 -> 0 inside."""
    msgs = samples(np.arange(240, 280) % 256)
    blocks = [msgs[:cut]] + [msgs[i:i + 13] for i in range(cut, len(msgs), 13)]
    rows, fast, _ = both(blocks)
    assert rows["seq"].tolist() == [k % 256 for k in range(240, 280)]
    assert fast.counters.samples == 40 and fast.counters.incomplete == 0


def test_dropped_message_in_mid_block_drops_only_its_sample() -> None:
    msgs = samples(np.arange(0, 30))
    del msgs[4 * 12 + 1]  # part B of sample 12, inside the block of samples 8..19
    blocks = [msgs[:32], msgs[32:79], msgs[79:]]
    rows, fast, _ = both(blocks)
    assert rows["seq"].tolist() == [k for k in range(30) if k != 12]
    assert fast.counters.incomplete == 1 and fast.counters.samples == 29


def test_sample_resent_at_a_block_start_is_not_delivered_twice() -> None:
    """A whole sample repeated as the first of the next block: the whole-block fast path
    must see that its counter was just completed."""
    msgs = samples(np.arange(0, 20))
    rows, fast, _ = both([msgs[:40], msgs[36:40] + msgs[40:]])
    assert rows["seq"].tolist() == list(range(20))
    assert fast.counters.dup_messages == 4


def test_driver_unwraps_the_counter_across_blocks_with_no_loss() -> None:
    """Blocks pushed into the driver's queue as its receive thread would: 600 samples
    through several counter wraps, blocks cut mid-sample."""
    msgs = samples(np.arange(0, 600) % 256)
    with CanDriver("virtual", "test-can-rx-idle", rate_hz=1000.0) as drv:
        t0 = time.monotonic()
        for k, i in enumerate(range(0, len(msgs), 37)):
            drv._push(frames(msgs[i:i + 37], t0 + k * 0.0093))
        rows = drv.read(timeout=1.0).rows
        c = drv.counters
    assert rows["seq"].tolist() == list(range(600))
    assert c.lost == c.gaps == c.duplicates == 0 and c.frames == 600


# ---- the socketcan path end to end (socket pair, no vcan needed) --------------------------

def sent_messages(dev: SimCanDevice) -> int:
    """Data frames the device put on the bus: 4 a sample, 3 for one with a part dropped,
    none for a lost one, plus every repeat."""
    fate = dev.record.fate
    whole = np.count_nonzero((fate == SENT) | (fate == CORRUPT))
    return int(4 * whole + 3 * np.count_nonzero(fate == INCOMPLETE) + dev.record.dup_messages)


def read_all(drv: CanDriver, dev: SimCanDevice, limit_s: float = 120.0) -> list:
    """Batches until the device has finished and every frame it sent was received (a
    condition, not a quiet period: a loaded host may stall the receive thread a while)."""
    out = []
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        b = drv.read(timeout=0.1)
        dev.raise_error()
        out.append(b)
        c = drv.can_counters
        if (dev.finished.is_set() and c.messages >= sent_messages(dev)
                and c.error_frames >= dev.record.error_frames):
            break
    return out


def test_socketcan_path_exact_accounting_on_a_socket_pair() -> None:
    faults = Faults(drop_message=0.01, dup_message=0.01, flip=0.005, lose=0.005, invalid=0.01,
                    bus_errors=((300, CAN_ERR_LOSTARB, 0), (900, CAN_ERR_LOSTARB, 0)))
    a, b = socket_pair("unix")  # lossless: the device waits when 10 frames are queued
    tx = SocketPairCanBus(a, "device")
    dev = SimCanDevice(bus=tx, rate_hz=1000.0, speed=2.0, duration_s=2.0, faults=faults, seed=7)
    drv = CanDriver(bus=SocketPairCanBus(b), rate_hz=1000.0, speed=2.0, block_s=0.002,
                    reconnect=False)
    try:
        dev.start()
        batches = read_all(drv, dev)
        assert isinstance(drv._source, SocketcanSource)
        c, cc = drv.counters, drv.can_counters
    finally:
        dev.close()
        drv.close()
        tx.shutdown()
    rows = np.concatenate([x.rows for x in batches])
    rec = dev.record
    fate = rec.fate
    sent = np.flatnonzero(fate == SENT)
    assert fate.size == 2000
    np.testing.assert_array_equal(rows["seq"] - rows["seq"][0], sent - sent[0])
    assert cc.incomplete == int(np.count_nonzero(fate == INCOMPLETE)) > 0
    assert cc.crc_errors == c.crc_errors == int(np.count_nonzero(fate == CORRUPT)) > 0
    assert cc.dup_messages == rec.dup_messages > 0
    assert cc.conflicts == 0 and cc.unknown == 0 and cc.messages == sent_messages(dev)
    assert c.lost == int(np.count_nonzero(fate[sent[0]:sent[-1] + 1] != SENT))
    np.testing.assert_array_equal(~rows["valid"], rec.invalid[sent])
    events = [e for x in batches for e in x.events]
    assert sum(e.count for e in events if isinstance(e, CrcErrors)) == cc.crc_errors
    assert cc.error_frames == rec.error_frames == 2
    assert sum(e.counts.get("arbitration_lost", 0) for e in events
               if isinstance(e, BusErrors)) == 2


def test_socketcan_path_bus_off_frame_ends_the_link() -> None:
    a, b = socket_pair("unix")
    tx = SocketPairCanBus(a, "device")
    drv = CanDriver(bus=SocketPairCanBus(b), rate_hz=1000.0, reconnect=False)
    try:
        for m in samples(np.arange(0, 5)):
            tx.send(can.Message(arbitration_id=m[0], data=m[1], is_extended_id=False))
        tx.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8)))
        got = []
        with pytest.raises(DeviceError, match="bus-off"):
            end = time.monotonic() + 60
            while time.monotonic() < end:
                got.append(drv.read(timeout=0.1))
        rows = np.concatenate([x.rows for x in got]) if got else np.zeros(0)
        assert rows["seq"].tolist() == [0, 1, 2, 3, 4]  # the frames before it were decoded
        assert drv.can_counters.bus_off == 1
    finally:
        drv.close()
        tx.shutdown()


def test_message_sink_gets_python_can_messages_on_the_socketcan_path() -> None:
    a, b = socket_pair("unix")
    tx = SocketPairCanBus(a, "device")
    drv = CanDriver(bus=SocketPairCanBus(b), rate_hz=1000.0)
    seen: list[can.Message] = []
    drv.add_message_sink(lambda _t, ms: seen.extend(ms))
    try:
        msgs = samples(np.arange(0, 50))
        for aid, d in msgs:
            tx.send(can.Message(arbitration_id=aid, data=d, is_extended_id=False))
        rows = []
        end = time.monotonic() + 60
        while sum(r.size for r in rows) < 50 and time.monotonic() < end:
            rows.append(drv.read(timeout=0.1).rows)
        assert sum(r.size for r in rows) == 50
        assert [(m.arbitration_id, bytes(m.data)) for m in seen] == msgs
    finally:
        drv.close()
        tx.shutdown()
