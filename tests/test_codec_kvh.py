"""KVH 1750 Format A codec: golden frames, CRC against crccheck, framing properties.

The oracle for the framing properties is a byte-at-a-time decoder written here with
crccheck's CRC (independent of drivers.crc): at a sync word whose CRC checks, take the
frame; at a sync word whose CRC fails, count a CRC error; otherwise skip one byte.
"""

from __future__ import annotations

import struct

import numpy as np
import pytest
from crccheck.crc import Crc32Mpeg2
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.codec_kvh import G, KvhFormatA
from drivers.codecs import make_codec
from drivers.crc import crc32_mpeg2, crc32_mpeg2_fast, crc32_mpeg2_rows
from drivers.frames import SAMPLE_DTYPE

GOLDEN_1 = bytes.fromhex(
    "FE81FF5537A96A6E38586C1FB75BF862BF803E78BB650D283B0A37AC773D00284BFA34D8"
)
GOLDEN_2 = bytes.fromhex(
    "FE81FF55B606D81EB6C4940F36D95A833C61AD863BE5D0863F7FDCD477720026C0F2D540"
)
SYNC = bytes.fromhex("FE81FF55")
F = 36


def reference_decode(data: bytes) -> tuple[list[bytes], dict[str, int]]:
    frames: list[bytes] = []
    c = {"frames": 0, "crc_errors": 0, "bytes_skipped": 0, "resyncs": 0}
    p, skipped_since = 0, False
    while p < len(data):
        if data[p : p + 4] == SYNC and p + F <= len(data):
            fr = data[p : p + F]
            if Crc32Mpeg2.calc(fr[:32]) == int.from_bytes(fr[32:], "big"):
                frames.append(fr)
                c["frames"] += 1
                c["resyncs"] += skipped_since
                skipped_since = False
                p += F
                continue
            c["crc_errors"] += 1
        c["bytes_skipped"] += 1
        skipped_since = True
        p += 1
    return frames, c


# small_feed_bytes: 0 = always the vectorized path, huge = always the scalar path,
# 100 = both, switching between feeds of one stream.
PATHS = pytest.mark.parametrize("small", [0, 100, 1 << 30], ids=["numpy", "mixed", "scalar"])


def codec(small: int) -> KvhFormatA:
    c = KvhFormatA()
    c.small_feed_bytes = small
    return c


def split(data: bytes, cuts: list[int]) -> list[bytes]:
    bounds = [0, *sorted(min(max(0, x), len(data)) for x in cuts), len(data)]
    return [data[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def same_rows(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-exact equality of sample arrays (NaN temperatures included)."""
    return a.dtype == b.dtype and a.shape == b.shape and all(
        np.ascontiguousarray(a[k]).tobytes() == np.ascontiguousarray(b[k]).tobytes()
        for k in a.dtype.names
    )


def test_golden_frames_decode_exactly():
    c = make_codec("kvh1750")
    rows = c.feed(GOLDEN_1 + GOLDEN_2)
    assert rows.dtype == SAMPLE_DTYPE and rows.size == 2
    r1, r2 = rows
    assert (int(r1["status"]), int(r1["seq"]), float(r1["temperature"])) == (0x77, 61, 40.0)
    assert (int(r2["status"]), int(r2["seq"]), float(r2["temperature"])) == (0x77, 114, 38.0)
    assert r1["accel"][0] / G == pytest.approx(-1.001906, abs=5e-7)
    assert r2["accel"][2] / G == pytest.approx(0.999463, abs=5e-7)
    assert bool(r1["valid"]) and bool(r2["valid"])
    # Every float is the big-endian float32 of the wire, exactly.
    for g, r in ((GOLDEN_1, r1), (GOLDEN_2, r2)):
        vals = struct.unpack(">6f", g[4:28])
        assert r["gyro"].tolist() == list(vals[:3])
        assert r["accel"].tolist() == [v * G for v in vals[3:]]
    assert c.counters.as_dict() == {"frames": 2, "crc_errors": 0, "bytes_skipped": 0, "resyncs": 0}


def test_golden_crc_matches_crccheck_and_encoder_reproduces_golden():
    for g in (GOLDEN_1, GOLDEN_2):
        assert crc32_mpeg2(g[:32]) == Crc32Mpeg2.calc(g[:32]) == int.from_bytes(g[32:], "big")
    c = make_codec("kvh1750")
    r = c.feed(GOLDEN_1 + GOLDEN_2)
    again = c.encode(r["seq"], r["gyro"], r["accel"], r["temperature"], r["status"])
    assert again == GOLDEN_1 + GOLDEN_2


@pytest.mark.parametrize("length", [1, 3, 4, 7, 32, 33, 44])
def test_vectorized_crc_matches_crccheck(length):
    rng = np.random.default_rng(length)
    rows = rng.integers(0, 256, size=(300, length), dtype=np.uint8)
    got = crc32_mpeg2_rows(rows)
    want = [Crc32Mpeg2.calc(bytes(r)) for r in rows]
    assert got.tolist() == want
    assert [crc32_mpeg2(bytes(r)) for r in rows[:20]] == want[:20]
    assert [crc32_mpeg2_fast(bytes(r)) for r in rows] == want
    assert crc32_mpeg2_fast(b"123456789") == 0x0376E6E7  # the catalogue check value


def test_one_corrupted_bit_is_a_crc_error_and_stream_resyncs():
    c = make_codec("kvh1750")
    bad = bytearray(GOLDEN_1)
    bad[10] ^= 0x04
    rows = c.feed(GOLDEN_2 + bytes(bad) + GOLDEN_2)
    assert rows["seq"].tolist() == [114, 114]
    assert c.counters.as_dict() == {"frames": 2, "crc_errors": 1, "bytes_skipped": 36, "resyncs": 1}


def test_gyro_mode_option_and_bad_options():
    assert make_codec("kvh1750").sample_kind == "rate"
    assert make_codec("kvh1750", gyro="delta").sample_kind == "increment"
    with pytest.raises(ValueError, match="rate"):
        make_codec("kvh1750", gyro="degrees")
    with pytest.raises(ValueError, match="fogq, kvh1750"):
        make_codec("kvh1725x")


def test_encode_rejects_bad_input():
    c = KvhFormatA()
    with pytest.raises(ValueError, match="gyro"):
        c.encode([0], np.zeros((1, 2)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="status"):
        c.encode([0], np.zeros((1, 3)), np.zeros((1, 3)), 20.0, 0x100)
    with pytest.raises(ValueError, match="NaN"):
        c.encode([0], np.full((1, 3), np.nan), np.zeros((1, 3)))


floats32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
vec3 = st.tuples(floats32, floats32, floats32)
sample = st.tuples(st.integers(0, 255), vec3, vec3, st.integers(-300, 300), st.integers(0, 255))


def encode_one(s) -> bytes:
    seq, g, a, t, status = s
    # accel given in g on the wire: pass m/s^2 that maps back to this float32 exactly
    acc = np.array(a, np.float32).astype(np.float64) * G
    return KvhFormatA().encode([seq], [g], [acc], t, status)


@settings(max_examples=80, deadline=None)
@given(st.lists(sample, min_size=1, max_size=30))
def test_encode_decode_round_trip(samples):
    c = KvhFormatA()
    rows = c.feed(b"".join(encode_one(s) for s in samples))
    assert rows.size == len(samples)
    for r, (seq, g, a, t, status) in zip(rows, samples, strict=True):
        assert int(r["seq"]) == seq and int(r["status"]) == status
        assert r["gyro"].tolist() == [float(np.float32(x)) for x in g]
        assert np.array_equal(np.float32(r["accel"] / G), np.array(a, np.float32))
        assert float(r["temperature"]) == t
        assert bool(r["valid"]) == ((status & 0x77) == 0x77)


# A stream: garbage, good frames, corrupted frames, torn frames and bare sync words.
piece = st.one_of(
    st.binary(max_size=50),
    sample.map(encode_one),
    st.tuples(sample, st.integers(4, 35), st.integers(1, 255)).map(
        lambda x: (lambda b: b[: x[1]] + bytes([b[x[1]] ^ x[2]]) + b[x[1] + 1 :])(encode_one(x[0]))
    ),
    st.tuples(sample, st.integers(1, 35)).map(lambda x: encode_one(x[0])[: x[1]]),
    st.just(SYNC),
)


@PATHS
@settings(max_examples=150, deadline=None)
@given(st.lists(piece, max_size=25), st.lists(st.integers(0, 600), max_size=12))
def test_matches_byte_at_a_time_reference_for_any_split(small, pieces, cuts):
    data = b"".join(pieces)
    want_frames, want_counters = reference_decode(data)
    c = codec(small)
    frames = [bytes(f) for part in split(data, cuts) for f in c.feed_frames(part)]
    c.flush()
    assert frames == want_frames
    assert c.counters.as_dict() == want_counters
    assert c.counters.frames * F + c.counters.bytes_skipped == len(data)
    # Decoded rows do not depend on the split either.
    d = codec(small)
    rows = np.concatenate([d.feed(part) for part in split(data, cuts)] + [d.flush()])
    assert same_rows(rows, KvhFormatA().feed(data))


@PATHS
@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=3000), st.lists(st.integers(0, 3000), max_size=10))
def test_arbitrary_bytes_never_crash_and_yield_only_crc_valid_frames(small, data, cuts):
    c = codec(small)
    frames = np.concatenate([c.feed_frames(part) for part in split(data, cuts)])
    c.flush()
    for fr in frames:
        assert Crc32Mpeg2.calc(bytes(fr[:32])) == int.from_bytes(bytes(fr[32:]), "big")
    assert c.counters.frames == len(frames)
    assert c.counters.frames * F + c.counters.bytes_skipped == len(data)


@PATHS
@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=80), sample), max_size=20), st.binary(max_size=80))
def test_frames_in_garbage_found_exactly_once_each(small, chunks, trailer):
    data = b"".join(g + encode_one(s) for g, s in chunks) + trailer
    c = codec(small)
    rows = np.concatenate([c.feed(data), c.flush()])
    assert rows["seq"].tolist() == [s[0] for _, s in chunks]
    assert rows["status"].tolist() == [s[4] for _, s in chunks]
    garbage = sum(len(g) for g, _ in chunks) + len(trailer)
    assert c.counters.bytes_skipped == garbage


@PATHS
def test_large_buffer_equals_tiny_feeds(small):
    rng = np.random.default_rng(3)
    n = 400
    data = bytearray(KvhFormatA().encode(np.arange(n), rng.normal(size=(n, 3)),
                                         rng.normal(size=(n, 3)), 25.0, 0x77))
    for pos in rng.integers(0, len(data), 40):  # sprinkle bit flips
        data[pos] ^= 1 << int(rng.integers(8))
    a, b = codec(small), codec(small)
    whole = np.concatenate([a.feed(bytes(data)), a.flush()])
    bytewise = np.concatenate([b.feed(bytes(data[i : i + 1])) for i in range(len(data))])
    b.flush()
    assert same_rows(whole, bytewise)
    assert a.counters == b.counters
    assert a.counters.crc_errors >= 1 and a.counters.frames < n


@PATHS
def test_sync_and_valid_crc_inside_a_frame_are_not_frames_nor_errors(small):
    # An outer frame whose gyro x bytes are the sync word, followed by the CRC of its own
    # bytes 4..35: a second, overlapping candidate with a valid CRC starts at byte 4.
    g = np.frombuffer(SYNC, ">f4").astype(np.float64)[0]
    outer = KvhFormatA().encode([7], [[g, 0.5, -0.25]], [[0.0, 0.0, G]], 21.0, 0x77)
    inner_crc = Crc32Mpeg2.calc(outer[4:36]).to_bytes(4, "big")
    stream = outer + inner_crc
    c = codec(small)
    rows = np.concatenate([c.feed(stream), c.flush()])
    assert rows["seq"].tolist() == [7]
    assert c.counters.as_dict() == {"frames": 1, "crc_errors": 0, "bytes_skipped": 4, "resyncs": 0}
    assert reference_decode(stream)[1] == c.counters.as_dict()
    # Without the outer frame's first bytes the inner candidate is the frame.
    c2 = codec(small)
    assert len(c2.feed_frames(stream[4:])) == 1 and c2.counters.crc_errors == 0
    # A sync word inside a frame whose CRC fails there is not a CRC error either.
    c3 = codec(small)
    c3.feed(outer + b"\x00" * 4)
    c3.flush()
    assert c3.counters.as_dict() == {"frames": 1, "crc_errors": 0, "bytes_skipped": 4, "resyncs": 0}
