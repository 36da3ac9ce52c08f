"""The device-vs-host clock estimate under a loaded host: latency is one-sided (a sample is
only ever late), so the estimate follows the lower envelope of the per-window minima and a
run of windows that were all late (the reader or the device stalled) does not bend it."""

from __future__ import annotations

import numpy as np
import pytest

from drivers.clock_check import ClockCheck, lower_envelope_slope


def _offsets(seed: int, skew: float, stall: tuple[int, int] | None = None):
    rng = np.random.default_rng(seed)
    t = np.arange(40) * 0.25  # 10 s of 0.25 s windows
    delay = rng.exponential(0.002, t.size)  # the best sample of a window: ~2 ms late
    if stall:
        a, b = stall
        delay[a:b] += rng.uniform(0.03, 0.08, b - a)  # a loaded stretch: every window late
    return t, 0.7 + skew * t + delay


@pytest.mark.parametrize("seed", range(10))
def test_a_stalled_stretch_does_not_bend_the_slope(seed: int) -> None:
    skew = 0.038  # a 962 Hz device configured as 1000 Hz
    t, o = _offsets(seed, skew, stall=(22, 40))  # the second half of the run was loaded
    assert abs(lower_envelope_slope(t, o) - skew) * 1e6 < 1500
    # The median of pairwise slopes (the estimator before) bent by 5000 ppm and more.
    i, j = np.triu_indices(t.size, 1)
    theil_sen = np.median((o[j] - o[i]) / (t[j] - t[i]))
    assert abs(theil_sen - skew) * 1e6 > 2000


def test_exact_on_a_clean_line_and_order_free() -> None:
    t = np.linspace(0.0, 5.0, 21)
    o = 3.0 - 2e-4 * t
    assert lower_envelope_slope(t, o) == pytest.approx(-2e-4, abs=1e-12)
    perm = np.random.default_rng(1).permutation(t.size)
    assert lower_envelope_slope(t[perm], o[perm]) == pytest.approx(-2e-4, abs=1e-12)


def test_clock_check_reports_the_envelope_through_update() -> None:
    rate = 1000.0
    cc = ClockCheck(rate, window_s=0.25, min_span_s=2.0)
    rng = np.random.default_rng(3)
    per_block = 24  # 24 samples per 25 ms block: a 960 Hz device configured as 1000 Hz
    seq0 = 0
    for blk in range(320):  # 8 s
        seq = seq0 + np.arange(per_block)
        seq0 = int(seq[-1]) + 1
        late = rng.exponential(0.003) + (0.05 if blk >= 200 else 0.0)  # loaded from 5 s on
        cc.update(np.full(seq.size, (blk + 1) * 0.025 + late), seq.astype(float))
    s = cc.slope()
    assert s is not None and abs(-s * 1e6 - (-40000.0)) < 1500
