"""Batch CAN decoding (drivers/can_batch.py): the same rows and the same accounting as the
per-message CanAssembler on random fault streams split into random blocks; the bit layout
follows the DBC (also a Motorola signal) and refuses what it cannot represent."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.can_batch import BatchCanAssembler, SignalLayout, crc8_rows
from drivers.can_codec import DBC_PATH, CanAssembler, CanEncoder, FogqCanLayout, crc8_j1850
from drivers.can_driver import CanDriver


def stream(n: int, seed: int, faults: bool = True) -> list[tuple[int, bytes, float]]:
    """``n`` samples' messages with drops, identical and conflicting repeats, corrupted
    bytes, swapped neighbours, unknown ids and short frames mixed in."""
    rng = np.random.default_rng(seed)
    enc = CanEncoder()
    seq = np.arange(n) + int(rng.integers(0, 256))
    st = np.where(rng.random(n) < 0.05, 0x07, 0x77)
    per = enc.encode(seq, rng.normal(0, 1e-4, (n, 3)), rng.normal(9.8e-3, 1e-5, (n, 3)),
                     25.0 + rng.normal(), 26.0, st)
    out: list[tuple[int, bytes, float]] = []
    t = 100.0
    for sample in per:
        t += 1e-3
        for aid, d in sample:
            if not faults:
                out.append((aid, d, t))
                continue
            r = rng.random()
            if r < 0.03:
                continue  # dropped
            out.append((aid, d, t))
            if r < 0.06:
                out.append((aid, d, t))  # identical repeat
            elif r < 0.08:
                bad = bytearray(d)
                bad[int(rng.integers(1, 8))] ^= 1 << int(rng.integers(0, 8))
                out.append((aid, bytes(bad), t))  # repeat with other bytes: conflict
            elif r < 0.10:
                bad = bytearray(d)
                bad[int(rng.integers(1, 8))] ^= 0x10
                out[-1] = (aid, bytes(bad), t)  # corrupted: CRC error
            elif r < 0.11:
                out.append((0x7FF, d, t))  # unknown id
            elif r < 0.12:
                out.append((aid, d[:5], t))  # short frame
            elif r < 0.14 and len(out) > 2:
                out[-1], out[-2] = out[-2], out[-1]  # reordered
    if faults:  # a whole sample sent twice, later
        k = len(out) // 2
        out[k:k] = out[k - 8:k - 4]
    return out


def blocks(items: list, seed: int) -> list[list]:
    rng = np.random.default_rng(seed)
    out, i = [], 0
    while i < len(items):
        j = i + int(rng.integers(1, 60))
        out.append(items[i:j])
        i = j
    return out


def run(asm: CanAssembler, parts: list[list]) -> np.ndarray:
    rows = [asm.feed(p) for p in parts]
    asm.flush()
    return np.concatenate(rows)


@pytest.mark.parametrize("seed", range(6))
def test_batch_equals_per_message_assembler(seed: int) -> None:
    msgs = stream(1500, seed)
    ref, fast = CanAssembler(), BatchCanAssembler()
    want = run(ref, [msgs])  # one call: the reference's own rules
    got = run(fast, blocks(msgs, seed + 100))  # random block boundaries
    assert ref.counters.as_dict() == fast.counters.as_dict()
    c = fast.counters
    assert c.incomplete > 0 and c.dup_messages > 0 and c.conflicts > 0
    assert c.crc_errors > 0 and c.unknown > 0  # the stream did exercise every rule
    assert got.dtype == want.dtype and got.size == want.size == c.samples
    for name in want.dtype.names:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name)


def test_clean_stream_decodes_every_sample() -> None:
    msgs = stream(600, 9, faults=False)
    fast = BatchCanAssembler()
    rows = run(fast, blocks(msgs, 1))
    ref = run(CanAssembler(), [msgs])
    assert rows.size == 600 and fast.counters.incomplete == 0
    np.testing.assert_array_equal(rows, ref)


def test_crc8_rows_matches_the_scalar_crc() -> None:
    rng = np.random.default_rng(3)
    blob = rng.integers(0, 256, (50, 31), dtype=np.uint8)
    assert crc8_rows(blob).tolist() == [crc8_j1850(bytes(r)) for r in blob]


def test_motorola_signal_layout_follows_the_dbc(tmp_path) -> None:
    """The counter of FOGQ_A as a big-endian (Motorola) signal over the same byte: the
    layout reads it from the DBC and agrees with cantools."""
    text = DBC_PATH.read_text()
    head, rest = text.split("BO_ 257", 1)
    head = head.replace("SG_ counter : 0|8@1+", "SG_ counter : 7|8@0+", 1)
    dbc = tmp_path / "moto.dbc"
    dbc.write_text(head + "BO_ 257" + rest)
    layout = FogqCanLayout(dbc)
    assert layout.messages[0].get_signal_by_name("counter").byte_order == "big_endian"
    bits = SignalLayout(layout)
    assert bits.counters[0][3] is True  # read from the big-endian word
    msgs = stream(300, 4)
    ref, fast = CanAssembler(layout), BatchCanAssembler(layout)
    np.testing.assert_array_equal(run(fast, blocks(msgs, 2)), run(ref, [msgs]))
    assert ref.counters.as_dict() == fast.counters.as_dict()


def test_unsupported_signal_is_refused(tmp_path) -> None:
    text = DBC_PATH.read_text() + '\nSIG_VALTYPE_ 259 crc8 : 1;\n'
    dbc = tmp_path / "float.dbc"
    dbc.write_text(text.replace("SG_ crc8 : 56|8@1+", "SG_ crc8 : 32|32@1+").replace(
        "SG_ temp_accel : 40|16@1-", "SG_ temp_accel : 24|8@1-").replace(
        "SG_ temp_gyro : 24|16@1-", "SG_ temp_gyro : 16|8@1-").replace(
        "SG_ status : 8|16@1+", "SG_ status : 8|8@1+"))
    layout = FogqCanLayout(dbc)
    with pytest.raises(ValueError, match=r"FOGQ_S\.crc8: float or multiplexed"):
        SignalLayout(layout)


def test_driver_uses_the_batch_assembler() -> None:
    import can

    bus = can.Bus(interface="virtual", channel="test-can-batch")
    drv = CanDriver(bus=bus, url="can://virtual/test-can-batch")
    try:
        assert isinstance(drv.assembler, BatchCanAssembler)
    finally:
        drv.close()


def test_feed_blocks_equals_feed_messages_per_block() -> None:
    """The driver's path: blocks of can.Message (error and remote frames among them) in one
    call give the rows and counters of feed_messages block by block."""
    import can

    from drivers.can_batch import feed_blocks
    from drivers.can_driver import feed_messages
    from drivers.link import BusErrors, CrcErrors

    msgs = stream(400, 11)
    items = []
    for k, part in enumerate(blocks(msgs, 5)):
        batch = [can.Message(arbitration_id=aid, data=d, is_extended_id=False)
                 for aid, d, _ in part]
        if k % 7 == 0:
            batch.insert(1, can.Message(is_error_frame=True))
            batch.append(can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=8))
        items.append((100.0 + k * 0.005, batch))
    ref, fast = CanAssembler(), BatchCanAssembler()
    want = [p for t, b in items for p in feed_messages(ref, b, t)]
    got = feed_blocks(fast, items)
    rows = [p for p in got if isinstance(p, np.ndarray)]
    assert ref.counters.as_dict() == fast.counters.as_dict()
    np.testing.assert_array_equal(rows[0], np.concatenate(
        [p for p in want if isinstance(p, np.ndarray)]))
    crc_want = sum(p.count for p in want if isinstance(p, CrcErrors))
    assert crc_want == fast.counters.crc_errors > 0
    assert sum(p.count for p in got if isinstance(p, CrcErrors)) == crc_want
    # Error frames are counted by class, once, in both paths (here: "other" class 0).
    errs = sum(p.total for p in got if isinstance(p, BusErrors))
    assert errs == sum(p.total for p in want if isinstance(p, BusErrors)) > 0
    assert fast.counters.error_frames == fast.counters.other_errors == errs
