"""Noise terms fitted to simulated records: each recovered within its stated interval."""

from __future__ import annotations

import numpy as np

from solver.allan import overlapping_avar
from solver.noise_fit import CONFIDENCE, fit_axis

RATE = 100.0
N_SAMPLES = 1 << 20  # 2.9 h at 100 Hz
TRUTH = {"random_walk": 1e-4, "bias_instability": 7e-5, "rate_random_walk": 5e-6}


def flicker(rng: np.random.Generator, n: int, qd: float) -> np.ndarray:
    """1/f (flicker) sequence of discrete variance qd, Kasdin & Walter (1992) as in
    allantools.noise_kasdin; its Allan deviation floor is sqrt(2 ln2 / pi) sqrt(qd), i.e.
    IEEE 952 bias instability B = sqrt(qd)."""
    w = np.zeros(2 * n)
    w[:n] = rng.normal(0.0, np.sqrt(qd), n)
    h = np.zeros(2 * n)
    h[0] = 1.0
    k = np.arange(n - 1)
    h[1:n] = (0.5 + k) / (k + 1.0)
    h[:n] = np.multiply.accumulate(h[:n])
    return np.fft.irfft(np.fft.rfft(w) * np.fft.rfft(h))[:n]


def simulate(seed: int) -> np.ndarray:
    """White rate noise (ARW N) + flicker (B) + rate random walk (K), one axis."""
    rng = np.random.default_rng(seed)
    h = 1.0 / RATE
    white = TRUTH["random_walk"] / np.sqrt(h) * rng.standard_normal(N_SAMPLES)
    bias = flicker(rng, N_SAMPLES, TRUTH["bias_instability"] ** 2)
    walk = np.cumsum(TRUTH["rate_random_walk"] * np.sqrt(h) * rng.standard_normal(N_SAMPLES))
    return (white + bias + walk + 3e-3)[:, None]


def test_twenty_seeds_recover_each_term_within_its_interval():
    inside = {k: 0 for k in TRUTH}
    resolved = {k: 0 for k in TRUTH}
    errors = {k: [] for k in TRUTH}
    for seed in range(20):
        fit = fit_axis(overlapping_avar(simulate(seed), RATE), 0, f"seed {seed}")
        for name, true in TRUTH.items():
            term = fit.terms[name]
            if term.value is None:
                # not resolved: a warning says so and the upper bound still holds
                assert any(name.replace("_", " ") in w for w in fit.warnings)
                assert term.upper >= true * 0.9
                continue
            resolved[name] += 1
            lo, hi = term.interval
            assert lo <= term.value <= hi
            errors[name].append(term.value / true - 1.0)
            inside[name] += lo <= true <= hi
    assert CONFIDENCE == 0.95
    # white noise and bias instability are resolved on every seed, rate random walk on most
    assert resolved["random_walk"] == resolved["bias_instability"] == 20
    assert resolved["rate_random_walk"] >= 14
    # 95 % intervals: at most 2 misses in 20 for each term (expected 1)
    for name in TRUTH:
        assert inside[name] >= resolved[name] - 2, (name, inside, resolved)
    # and the estimates are unbiased to well within their spread
    assert abs(np.median(errors["random_walk"])) < 0.002
    assert abs(np.median(errors["bias_instability"])) < 0.03
    assert abs(np.median(errors["rate_random_walk"])) < 0.15


def test_white_noise_only_leaves_long_terms_unresolved_with_a_warning():
    rng = np.random.default_rng(7)
    y = 1e-4 * np.sqrt(RATE) * rng.standard_normal((100_000, 1))
    fit = fit_axis(overlapping_avar(y, RATE), 0, "gyro x")
    assert fit.terms["random_walk"].value is not None
    lo, hi = fit.terms["random_walk"].interval
    assert lo <= 1e-4 <= hi
    for name in ("bias_instability", "rate_random_walk"):
        assert fit.terms[name].value is None
        assert any(w.startswith("gyro x: " + name.replace("_", " ")) for w in fit.warnings)
