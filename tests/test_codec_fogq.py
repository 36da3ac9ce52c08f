"""fogq increment frame: the spec in docs/frames.md, LSB/range requirements, framing."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from crccheck.crc import Crc32Mpeg2
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codec_fogq import (
    DTHETA_LSB,
    DV_LSB,
    INT48_MAX,
    STATUS_OK,
    FogqCodec,
    status_valid,
)
from drivers.codecs import make_codec
from solver.units import DEG_PER_H, UG

DOC = Path(__file__).resolve().parents[1] / "docs" / "frames.md"
F = 48
SYNC = bytes.fromhex("A55A4651")


def doc_examples() -> list[bytes]:
    text = DOC.read_text()
    section = text[text.index("### Worked example") :]
    blocks = re.findall(r"```\n(.*?)```", section, re.S)
    return [bytes.fromhex("".join(b.split())) for b in blocks]


def test_worked_examples_in_docs_decode_as_documented():
    first, second = doc_examples()
    assert len(first) == len(second) == F
    for fr in (first, second):
        assert fr[:4] == SYNC
        assert Crc32Mpeg2.calc(fr[:44]) == int.from_bytes(fr[44:], "big")
    c = make_codec("fogq")
    r1, r2 = c.feed(first + second)
    assert int(r1["seq"]) == 100000 and int(r1["status"]) == 0x0077 and bool(r1["valid"])
    ints = [1099512, -274878, 40077]
    assert r1["gyro"].tolist() == [i * DTHETA_LSB for i in ints]
    assert r1["accel"].tolist() == [i * DV_LSB for i in (3221, -805, -1316226)]
    assert np.allclose(r1["gyro"], [1.0e-6, -2.5e-7, 3.645e-8], rtol=0, atol=DTHETA_LSB / 2)
    assert np.allclose(r1["accel"], [1.2e-5, -3.0e-6, -0.004903325], rtol=0, atol=DV_LSB / 2)
    assert float(r1["temperature"]) == 35.5 and float(r1["temperature_accel"]) == 33.25
    assert int(r2["seq"]) == 0xFFFFFFFF and int(r2["status"]) == 0x8077
    assert not bool(r2["valid"])
    assert float(r2["gyro"][0]) == pytest.approx(-1e-6, abs=DTHETA_LSB)
    assert float(r2["temperature"]) == -5.0


def test_lsb_and_range_meet_the_requirements():
    rate = 2000.0
    # one LSB per sample, expressed as a rate, resolves 0.001 deg/h and 1 ug
    assert DTHETA_LSB * rate <= 0.001 * DEG_PER_H
    assert DV_LSB * rate <= 1.0 * UG
    # full scale per sample at 2 kHz covers 500 deg/s and 30 g
    assert INT48_MAX * DTHETA_LSB * rate >= np.deg2rad(500.0)
    assert (2**31 - 1) * DV_LSB * rate >= 30 * 9.80665
    # and the codec really carries those extremes
    c = FogqCodec()
    g = np.array([[np.deg2rad(500.0) / rate, -np.deg2rad(500.0) / rate, 0.001 * DEG_PER_H / rate]])
    a = np.array([[30 * 9.80665 / rate, -30 * 9.80665 / rate, UG / rate]])
    r = c.feed(c.encode([1], g, a))
    assert np.all(np.abs(r["gyro"] - g) <= DTHETA_LSB / 2)
    assert np.all(np.abs(r["accel"] - a) <= DV_LSB / 2)
    assert r["gyro"][0, 2] > 0 and r["accel"][0, 2] > 0  # the tiniest rates are not zero


def test_int48_extremes_and_sign_extension():
    c = FogqCodec()
    vals = np.array([[INT48_MAX, -INT48_MAX, -1], [1, 0, -(2**40)]], dtype=np.float64)
    r = c.feed(c.encode([5, 6], vals * DTHETA_LSB, np.zeros((2, 3))))
    assert (r["gyro"] / DTHETA_LSB).tolist() == vals.tolist()
    with pytest.raises(ValueError, match="delta-theta"):
        c.encode([0], [[(INT48_MAX + 2) * DTHETA_LSB, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ValueError, match="delta-v"):
        c.encode([0], [[0, 0, 0]], [[9.0, 0, 0]])
    with pytest.raises(ValueError, match="temperature"):
        c.encode([0], [[0, 0, 0]], [[0, 0, 0]], 130.0)
    with pytest.raises(ValueError, match="status"):
        c.encode([0], [[0, 0, 0]], [[0, 0, 0]], 20.0, 1 << 16)


def test_saturating_encode_clips_and_flags_the_axis():
    c = FogqCodec()
    g = [[200.0, 0.0, -1e-3], [0.0, -300.0, 0.0]]
    a = [[0.0, 0.0, -9.0], [1.0, 0.0, 0.0]]
    r = c.feed(c.encode([1, 2], g, a, saturate=True))
    assert r["status"].tolist() == [0x0077 | 0x0100 | 0x4000, 0x0077 | 0x0200]
    assert not r["valid"].any()
    assert r["gyro"][0, 0] == INT48_MAX * DTHETA_LSB and r["gyro"][1, 1] == -INT48_MAX * DTHETA_LSB
    assert r["accel"][0, 2] == -(2**31 - 1) * DV_LSB and r["accel"][1, 0] == 1.0
    assert r["gyro"][0, 2] == np.rint(-1e-3 / DTHETA_LSB) * DTHETA_LSB


def test_status_validity_bits():
    st_ = np.array([0x0077, 0x0076, 0x0067, 0x0177, 0x1077, 0x8077, 0x0877, 0x00FF])
    assert status_valid(st_).tolist() == [True, False, False, False, False, False, True, True]
    c = FogqCodec()
    r = c.feed(c.encode(np.arange(st_.size), np.zeros((st_.size, 3)), np.zeros((st_.size, 3)),
                        20.0, st_))
    assert r["valid"].tolist() == status_valid(st_).tolist()
    assert r["status"].tolist() == st_.tolist()
    assert STATUS_OK == 0x0077


ints48 = st.integers(-INT48_MAX, INT48_MAX)
ints32 = st.integers(-(2**31 - 1), 2**31 - 1)
sample = st.tuples(
    st.integers(0, 2**32 - 1),
    st.tuples(ints48, ints48, ints48),
    st.tuples(ints32, ints32, ints32),
    st.integers(-32767, 32767),
    st.integers(-32767, 32767),
    st.integers(0, 0xFFFF),
)


def encode_one(s) -> bytes:
    seq, qg, qa, tg, ta, status = s
    return FogqCodec().encode([seq], [np.array(qg) * DTHETA_LSB], [np.array(qa) * DV_LSB],
                              tg / 256, status, temperature_accel=ta / 256)


@settings(max_examples=60, deadline=None)
@given(st.lists(sample, min_size=1, max_size=20))
def test_round_trip_is_exact_in_lsb(samples):
    c = FogqCodec()
    data = b"".join(encode_one(s) for s in samples)
    r = c.feed(data)
    assert r.size == len(samples)
    for row, (seq, qg, qa, tg, ta, status) in zip(r, samples, strict=True):
        assert int(row["seq"]) == seq and int(row["status"]) == status
        assert (row["gyro"] / DTHETA_LSB).tolist() == list(qg)
        assert (row["accel"] / DV_LSB).tolist() == list(qa)
        assert float(row["temperature"]) * 256 == tg
        assert float(row["temperature_accel"]) * 256 == ta
    again = c.encode(r["seq"], r["gyro"], r["accel"], r["temperature"], r["status"],
                     temperature_accel=r["temperature_accel"])
    assert again == data


PATHS = pytest.mark.parametrize("small", [0, 100, 1 << 30], ids=["numpy", "mixed", "scalar"])


def codec(small: int) -> FogqCodec:
    c = FogqCodec()
    c.small_feed_bytes = small
    return c


def reference_counts(data: bytes) -> tuple[list[bytes], dict[str, int]]:
    """Byte-at-a-time oracle with crccheck (see tests/test_codec_kvh.py)."""
    frames, c = [], {"frames": 0, "crc_errors": 0, "bytes_skipped": 0, "resyncs": 0}
    p, skipped = 0, False
    while p < len(data):
        if data[p : p + 4] == SYNC and p + F <= len(data):
            fr = data[p : p + F]
            if Crc32Mpeg2.calc(fr[:44]) == int.from_bytes(fr[44:], "big"):
                frames.append(fr)
                c["frames"] += 1
                c["resyncs"] += skipped
                skipped = False
                p += F
                continue
            c["crc_errors"] += 1
        c["bytes_skipped"] += 1
        skipped = True
        p += 1
    return frames, c


def flip(b: bytes, i: int, m: int) -> bytes:
    return b[:i] + bytes([b[i] ^ m]) + b[i + 1 :]


piece = st.one_of(
    st.binary(max_size=60),
    sample.map(encode_one),
    st.tuples(sample, st.integers(4, F - 1), st.integers(1, 255)).map(
        lambda x: flip(encode_one(x[0]), x[1], x[2])
    ),
    st.tuples(sample, st.integers(1, F - 1)).map(lambda x: encode_one(x[0])[: x[1]]),
    st.just(SYNC),
)


@PATHS
@settings(max_examples=100, deadline=None)
@given(st.lists(piece, max_size=20), st.lists(st.integers(0, 800), max_size=12))
def test_matches_reference_for_any_split(small, pieces, cuts):
    data = b"".join(pieces)
    want_frames, want = reference_counts(data)
    bounds = [0, *sorted(min(c, len(data)) for c in cuts), len(data)]
    codec_ = codec(small)
    got = [bytes(f) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
           for f in codec_.feed_frames(data[a:b])]
    codec_.flush()
    assert got == want_frames
    assert codec_.counters.as_dict() == want
    assert codec_.counters.frames * F + codec_.counters.bytes_skipped == len(data)


@PATHS
@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=4000))
def test_arbitrary_bytes_never_crash_nor_yield_bad_crc(small, data):
    c = codec(small)
    frames = c.feed_frames(data)
    c.flush()
    for fr in frames:
        assert Crc32Mpeg2.calc(bytes(fr[:44])) == int.from_bytes(bytes(fr[44:]), "big")
    assert c.counters.frames * F + c.counters.bytes_skipped == len(data)


@PATHS
@settings(max_examples=50, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=100), sample), max_size=15))
def test_frames_in_garbage_found_exactly_once(small, chunks):
    data = b"".join(g + encode_one(s) for g, s in chunks)
    c = codec(small)
    r = np.concatenate([c.feed(data), c.flush()])
    assert r["seq"].tolist() == [s[0] for _, s in chunks]
    assert c.counters.bytes_skipped == sum(len(g) for g, _ in chunks)
