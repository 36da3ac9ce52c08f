"""Stillness detector on simulated plate-to-plate data (Table-1 noise, uncalibrated truth) and on
a synthetic hand-held IMU."""

from __future__ import annotations

import numpy as np
import pytest

from benchd.protocol import Stillness
from benchd.stillness import StillnessConfig, StillnessDetector
from drivers.frames import empty_samples
from solver.campaign import TABLE1_NOISE
from solver.io.plan import get_plan
from solver.simulator import DEFAULT_SITE, default_truth, simulate_dataset


def simulated(sample_kind: str, rate: float, seed: int = 2):
    dp = get_plan("standard")[0]  # level/turns-x: rest 8, turn 18, rest 4, turn 18, rest 8
    truth = default_truth(np.random.default_rng(1))
    ds, _ = simulate_dataset("x", dp.plate, dp.motion, DEFAULT_SITE, truth, sample_kind, rate,
                             TABLE1_NOISE, np.random.default_rng(seed))
    return ds


def run_chunks(det: StillnessDetector, t, g, a, chunk: int):
    out = []
    for i in range(0, t.size, chunk):
        out += det.feed_arrays(t[i:i + chunk], g[i:i + chunk], a[i:i + chunk])
    return out


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
@pytest.mark.parametrize("rate", [100.0, 2000.0])
def test_plate_dataset_rests_and_moves(sample_kind, rate):
    ds = simulated(sample_kind, rate)
    det = StillnessDetector.for_site(DEFAULT_SITE, rate, sample_kind)
    v = run_chunks(det, ds.times(), ds.gyro, ds.accel, 137)
    t = np.array([x.t for x in v])
    s = np.array([x.still for x in v])
    assert len(v) == pytest.approx(ds.duration / 0.1 - 9, abs=1.5)  # one verdict per block
    assert s[t < 7.95].all()  # start rest (windows ending before the turn)
    assert not s[(t > 9.0) & (t < 25.5)].any()  # first turn
    assert s[(t > 27.3) & (t < 30.0)].all()  # the 4 s hold between turns
    assert not s[(t > 31.0) & (t < 47.5)].any()  # second turn
    assert s[t > 49.3].all()  # end rest
    # The countdown: still_for grows with device time during the start rest.
    first = [x for x in v if x.t < 7.95]
    assert first[-1].still_for == pytest.approx(first[-1].t, abs=0.11)
    assert v[-1].still_for == pytest.approx(ds.duration - 48.0, abs=0.25)
    # Margins: the Table-1 rest is well inside every limit.
    c = det.config
    rest = [x for x in v if x.t < 7.9]
    assert max(x.gyro_spread for x in rest) < c.gyro_spread_max / 3
    assert max(x.accel_spread for x in rest) < c.accel_spread_max / 3
    assert max(abs(x.accel_norm - DEFAULT_SITE.gravity) for x in rest) < c.accel_tol / 3


def test_chunking_does_not_change_verdicts():
    ds = simulated("rate", 400.0)
    t = ds.times()
    ref = run_chunks(StillnessDetector.for_site(DEFAULT_SITE, 400.0, "rate"), t, ds.gyro,
                     ds.accel, ds.n)
    rng = np.random.default_rng(5)
    det = StillnessDetector.for_site(DEFAULT_SITE, 400.0, "rate")
    got, i = [], 0
    while i < ds.n:
        k = int(rng.integers(1, 300))
        got += det.feed_arrays(t[i:i + k], ds.gyro[i:i + k], ds.accel[i:i + k])
        i += k
    assert [(x.t, x.still, x.still_for) for x in got] == [(x.t, x.still, x.still_for)
                                                          for x in ref]


def test_hand_held_imu_is_moving():
    # A technician holding the IMU "still" by hand: tremor of a few mrad/s and ~0.1 m/s^2.
    rate = 200.0
    t = np.arange(0, 10.0, 1 / rate)
    rng = np.random.default_rng(3)
    g_n = np.array([0.0, 0.0, -DEFAULT_SITE.gravity])
    gyro = 3e-3 * np.sin(2 * np.pi * 6.0 * t)[:, None] * np.array([1.0, 0.6, 0.3])
    accel = g_n + 0.1 * np.sin(2 * np.pi * 2.5 * t + 1.0)[:, None] * np.array([0.4, 1.0, 0.2])
    gyro += rng.standard_normal(gyro.shape) * 1e-4
    det = StillnessDetector.for_site(DEFAULT_SITE, rate, "rate")
    v = det.feed_arrays(t, gyro, accel)
    assert v and not any(x.still for x in v)
    # The same IMU put down on the bench is still.
    det.reset()
    quiet = det.feed_arrays(t, rng.standard_normal(gyro.shape) * 1e-5,
                            g_n + rng.standard_normal(accel.shape) * 1e-3)
    assert quiet and all(x.still for x in quiet)


def test_wrong_gravity_or_rotation_is_not_still():
    rate = 100.0
    t = np.arange(0, 3.0, 1 / rate)
    det = StillnessDetector(rate, "rate", gravity=9.8)
    # Constant slow rotation (no variance) is still caught by |w| vs Earth rate.
    v = det.feed_arrays(t, np.tile([0.0, 0.0, 2e-3], (t.size, 1)),
                        np.tile([0.0, 0.0, -9.8], (t.size, 1)))
    assert not any(x.still for x in v)
    det.reset()
    # Free fall / wrong scale: |f| far from gravity.
    v = det.feed_arrays(t, np.zeros((t.size, 3)), np.tile([0.0, 0.0, -9.0], (t.size, 1)))
    assert not any(x.still for x in v)


def test_sample_dtype_batches_and_protocol_event():
    rate = 100.0
    rec = empty_samples(300)
    rec["t_device"] = np.arange(300) / rate
    rec["accel"] = [0.0, 0.0, -DEFAULT_SITE.gravity]
    det = StillnessDetector.for_site(DEFAULT_SITE, rate, "rate")
    v = det.feed(rec[:150]) + det.feed(rec[150:])
    assert det.last is v[-1]
    ev = v[-1].as_event()
    assert isinstance(ev, Stillness) and ev.still and ev.t == pytest.approx(2.99)
    assert ev.still_for == pytest.approx(2.99, abs=1e-9)  # rate kind: first sample at t = 0


def test_time_going_back_resets():
    rate = 100.0
    t = np.arange(0, 2.0, 1 / rate)
    g = np.zeros((t.size, 3))
    a = np.tile([0.0, 0.0, -9.8], (t.size, 1))
    det = StillnessDetector(rate, "rate", gravity=9.8)
    assert det.feed_arrays(t, g, a)[-1].still_for > 1.5
    v = det.feed_arrays(t[:120], g[:120], a[:120])  # device restarted at t = 0
    assert v[-1].still_for == pytest.approx(1.2, abs=0.011)


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="stillness.gyro_tol"):
        StillnessConfig(gyro_tol=0)
    with pytest.raises(ValueError, match="window_s"):
        StillnessConfig(window_s=0.1, block_s=0.1)
    with pytest.raises(ValueError, match="sample kind"):
        StillnessDetector(100.0, "rates", 9.8)
