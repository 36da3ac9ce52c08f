"""Streaming overlapping Allan variance against allantools (the reference implementation)."""

from __future__ import annotations

import allantools
import numpy as np
import pytest

from solver.allan import AllanAccumulator, overlapping_avar
from solver.noise_fit import edf


def _record(seed: int, n: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((n, 3))
    y[:, 1] += np.cumsum(rng.standard_normal(n)) * 0.01  # rate random walk on y
    y[:, 2] += 9.8  # a large constant (gravity) must not matter
    return y


def test_full_overlap_matches_allantools_oadev_exactly():
    y = _record(1, 50_000)
    curve = overlapping_avar(y, 100.0, chunk=7_777, full_overlap_log2=30)  # stride 1 everywhere
    for ax in range(3):
        tau, adev, _, n = allantools.oadev(y[:, ax], rate=100.0, data_type="freq",
                                           taus=curve.tau_s)
        np.testing.assert_allclose(tau, curve.tau_s)
        np.testing.assert_allclose(curve.adev[:, ax], adev, rtol=1e-9)
        np.testing.assert_array_equal(curve.n_terms, n)


def test_allantools_readme_example_white_noise():
    # allantools' own example: white frequency noise, rate 12.3 Hz, octave taus, oadev
    np.random.seed(0)
    y = allantools.noise.white(10_000)
    ds = allantools.Dataset(data=y, rate=12.3, data_type="freq", taus="octave")
    res = ds.compute("oadev")
    curve = overlapping_avar(y, 12.3, full_overlap_log2=30)
    np.testing.assert_allclose(curve.tau_s[: len(res["taus"])], res["taus"])
    np.testing.assert_allclose(curve.adev[: len(res["taus"]), 0], res["stat"], rtol=1e-9)


@pytest.mark.parametrize("chunk", [1, 333, 4096, 1 << 20])
def test_chunking_does_not_change_the_result(chunk):
    y = _record(2, 20_000)
    ref = overlapping_avar(y, 50.0, chunk=1 << 20)
    acc = AllanAccumulator(50.0, 3, ref.y_ref)
    for i in range(0, y.shape[0], chunk if chunk > 1 else 997):
        acc.update(y[i:i + (chunk if chunk > 1 else 997)])
    got = acc.result()
    np.testing.assert_array_equal(got.n_terms, ref.n_terms)
    np.testing.assert_allclose(got.avar, ref.avar, rtol=1e-9)


def test_strided_long_taus_differ_from_full_overlap_far_less_than_their_own_sigma():
    y = _record(3, 200_000)
    full = overlapping_avar(y, 100.0, full_overlap_log2=30)
    fast = overlapping_avar(y, 100.0)
    assert fast.stride.max() > 1
    np.testing.assert_array_equal(fast.tau_s, full.tau_s)
    np.testing.assert_array_equal(fast.adev[fast.stride == 1], full.adev[fast.stride == 1])
    # relative 1-sigma of an Allan deviation with edf degrees of freedom: sqrt(1 / (2 edf))
    sd = np.array([np.sqrt(1.0 / (2.0 * edf(0, int(m), y.shape[0]))) for m in full.m])
    rel = np.abs(fast.adev / full.adev - 1.0) / sd[:, None]
    assert rel.max() < 0.25, rel.max()
    assert fast.stride[0] == 1 and fast.stride[-1] == fast.m[-1] // 16


def test_bad_chunks_are_refused():
    acc = AllanAccumulator(10.0, 3)
    with pytest.raises(ValueError, match="shape"):
        acc.update(np.zeros((10, 2)))
    with pytest.raises(ValueError, match="finite"):
        acc.update(np.full((10, 3), np.nan))
    with pytest.raises(ValueError, match="rate_hz"):
        AllanAccumulator(0.0, 3)
