"""SequenceTracker and account(): wrap-around, gaps, duplicates, host-time wrap resolution."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.frames import (
    SAMPLE_DTYPE,
    CodecCounters,
    DriverCounters,
    SequenceTracker,
    account,
    empty_samples,
)


def run_batches(tr: SequenceTracker, raw: np.ndarray, cuts: list[int], t_host=None):
    bounds = [0, *sorted(min(c, raw.size) for c in cuts), raw.size]
    seqs, keeps = [], []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        s, k = tr.update(raw[a:b], None if t_host is None else t_host[a:b])
        seqs.append(s)
        keeps.append(k)
    return np.concatenate(seqs), np.concatenate(keeps)


def test_8bit_wraps_without_gaps():
    tr = SequenceTracker(8, 1000.0)
    true = np.arange(250, 250 + 1000)
    seq, keep = tr.update(true % 256)
    assert seq.tolist() == true.tolist()  # anchored at the first raw value
    assert keep.all() and (tr.gaps, tr.lost, tr.duplicates) == (0, 0, 0)
    assert tr.device_time(seq)[[0, -1]].tolist() == [0.0, 0.999]


def test_32bit_wraps():
    tr = SequenceTracker(32, 2000.0)
    true = np.arange(2**32 - 3, 2**32 + 4)
    seq, keep = tr.update(true % 2**32)
    assert seq.tolist() == true.tolist() and keep.all() and tr.gaps == 0


@st.composite
def step_lists(draw, bits):
    big = (1 << bits) - 1 if bits <= 8 else 10**6
    steps = draw(st.lists(st.one_of(st.just(1), st.just(0), st.integers(2, big)), max_size=200))
    first = draw(st.integers(0, (1 << bits) - 1))
    cuts = draw(st.lists(st.integers(0, 200), max_size=6))
    return first, steps, cuts


@pytest.mark.parametrize("bits", [8, 32])
@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_steps_are_recovered_for_any_batching(bits, data):
    first, steps, cuts = data.draw(step_lists(bits))
    true = first + np.concatenate([[0], np.cumsum(steps, dtype=np.int64)]).astype(np.int64)
    tr = SequenceTracker(bits, 100.0)
    seq, keep = run_batches(tr, true % (1 << bits), cuts)
    assert seq.tolist() == true.tolist()
    assert keep.tolist() == [True] + [s > 0 for s in steps]
    assert tr.duplicates == steps.count(0)
    assert tr.gaps == sum(s > 1 for s in steps)
    assert tr.lost == sum(s - 1 for s in steps if s > 1)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.one_of(st.just(1), st.just(0), st.integers(2, 20000)), min_size=1, max_size=60),
    st.lists(st.floats(-0.02, 0.02), min_size=61, max_size=61),
    st.lists(st.integers(0, 60), max_size=5),
)
def test_host_time_resolves_8bit_wraps_across_outages(steps, jitter, cuts):
    rate = 1000.0
    true = np.concatenate([[7], 7 + np.cumsum(steps)]).astype(np.int64)
    # Host times with up to +-20 ms jitter (USB lumps); duplicates arrive right after.
    t_host = true / rate + np.array(jitter[: true.size])
    tr = SequenceTracker(8, rate)
    seq, keep = run_batches(tr, true % 256, cuts, t_host)
    assert seq.tolist() == true.tolist()
    assert tr.lost == sum(s - 1 for s in steps if s > 1)
    assert tr.duplicates == steps.count(0)


def test_without_host_time_a_long_8bit_outage_is_aliased():
    # Documented limitation: 300 missing samples look like 300 - 256 = 44.
    tr = SequenceTracker(8, 1000.0)
    seq, _ = tr.update(np.array([0, 1, 302 % 256]))
    assert tr.lost == 300 - 256 and seq[-1] == 302 - 256


def test_32bit_restart_is_counted_and_time_stays_monotonic():
    tr = SequenceTracker(32, 2000.0)
    seq, keep = tr.update(np.array([5_000_000, 5_000_001, 0, 1, 2]))
    assert tr.restarts == 1 and tr.gaps == 1 and tr.lost == 0
    assert keep.all() and np.all(np.diff(seq) == 1)


def test_bad_arguments_are_rejected_with_reasons():
    with pytest.raises(ValueError, match="counter_bits"):
        SequenceTracker(0, 100.0)
    with pytest.raises(ValueError, match="rate_hz"):
        SequenceTracker(8, 0.0)
    tr = SequenceTracker(8, 100.0)
    with pytest.raises(ValueError, match="0..255"):
        tr.update(np.array([256]))
    with pytest.raises(ValueError, match="t_host"):
        tr.update(np.array([1, 2]), np.array([0.0]))


def test_account_fills_time_drops_duplicates_counts_invalid():
    rows = empty_samples(6)
    rows["seq"] = [254, 255, 255, 2, 3, 4]  # one duplicate, then 0 and 1 missing
    rows["valid"] = [True, True, True, False, True, True]
    rows["gyro"][:, 0] = np.arange(6)
    tr = SequenceTracker(8, 1000.0)
    c = DriverCounters()
    out = account(rows, tr, c)
    assert out.dtype == SAMPLE_DTYPE
    assert out["seq"].tolist() == [254, 255, 258, 259, 260]
    assert out["gyro"][:, 0].tolist() == [0, 1, 3, 4, 5]
    assert out["t_device"].tolist() == [0.0, 0.001, 0.004, 0.005, 0.006]
    assert (c.gaps, c.lost, c.duplicates, c.invalid) == (1, 2, 1, 1)
    # The jump, where the driver places its SampleGap: before input row 3, 2 samples lost.
    assert [a.tolist() for a in tr.jumps] == [[3], [2]]
    assert rows["seq"].tolist()[0] == 254  # input untouched
    c.add_codec(CodecCounters(frames=6, crc_errors=1, bytes_skipped=36, resyncs=1))
    assert c.as_dict() == {"frames": 6, "crc_errors": 1, "bytes_skipped": 36, "resyncs": 1,
                           "gaps": 1, "lost": 2, "duplicates": 1, "invalid": 1, "reconnects": 0}
    with pytest.raises(TypeError, match="SAMPLE_DTYPE"):
        account(np.zeros(3), tr, c)
