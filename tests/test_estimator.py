"""Estimator acceptance: noise-free recovery, honest sigma under Table-1 noise, truth closure,
velocity-only and paper modes, and explicit weights."""

import numpy as np
import pytest

from solver.campaign import Campaign
from solver.estimator import SolveOptions, solve
from solver.model import HUMAN_UNIT, PARAM_NAMES
from solver.simulator import simulate_campaign
from solver.units import ARCSEC


def _with_initial(c: Campaign, initial) -> Campaign:
    return Campaign(c.imu_serial, c.imu_model, c.site, c.sample_kind, c.sample_rate_hz,
                    c.plates, c.noise, initial, c.datasets)


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_noise_free_recovery_within_a_millionth_of_a_human_unit(sample_kind):
    sc = simulate_campaign(plan="standard", seed=4, rate_hz=100.0, sample_kind=sample_kind,
                           noise=None)
    # Injected errors really are of the issue's size (100-400 ppm, 30", 0.05 deg/h, ...).
    inj = (sc.truth.vector - sc.campaign.initial_calibration.vector) / HUMAN_UNIT
    assert np.max(np.abs(inj[[0, 6, 12]])) >= 100
    r = solve(sc.campaign)
    assert r.converged and 2 <= r.iterations <= 4
    err = (r.calibration.vector - sc.truth.vector) / HUMAN_UNIT
    worst = int(np.argmax(np.abs(err)))
    # docs/solver.md: ~4e-7 human units (ppm, arcsec, deg/h, ug, mm).
    assert np.max(np.abs(err)) < 2e-6, (PARAM_NAMES[worst], err[worst])
    assert r.unobservable == () and r.verdict == "ok" and r.noise.used == "declared"
    after = np.array([np.r_[x.attitude_arcsec, x.velocity_m_s * 1e3] for x in r.residuals_after])
    assert np.max(np.abs(after)) < 1e-3
    before = np.array([np.r_[x.attitude_arcsec, x.velocity_m_s] for x in r.residuals_before])
    assert np.max(np.abs(before[:, :3])) > 10  # the initial calibration really was off


def test_truth_as_initial_calibration_closes_within_the_integrator_bar():
    sc = simulate_campaign(plan="standard", seed=2, rate_hz=100.0, sample_kind="rate", noise=None)
    r = solve(_with_initial(sc.campaign, sc.truth))
    for res in r.residuals_before:
        assert np.max(np.abs(res.attitude_arcsec)) <= 1e-3, res
        assert np.max(np.abs(res.velocity_m_s)) <= 1e-6, res


def test_velocity_only_mode_recovers_noise_free_truth():
    sc = simulate_campaign(plan="standard", seed=5, rate_hz=100.0, sample_kind="increment",
                           noise=None)
    r = solve(sc.campaign, SolveOptions(velocity_only=True))
    assert r.velocity_only and r.converged
    err = (r.calibration.vector - sc.truth.vector) / HUMAN_UNIT
    assert np.max(np.abs(err)) < 1e-2
    # The velocity through the rests stands in for the end attitude: every parameter within
    # 3x the full solve's sigma (the gyro bias, ~2.7x, is the worst).
    full = solve(sc.campaign)
    assert np.all(r.sigma <= 3.0 * full.sigma), np.max(r.sigma / full.sigma)


def test_paper_schedule_reproduces_its_slow_convergence():
    sc = simulate_campaign(plan="standard", seed=6, rate_hz=100.0, sample_kind="rate", noise=None)
    runs = 40
    r = solve(sc.campaign, SolveOptions(mode="paper", paper_runs=runs))
    assert r.mode == "paper" and r.history.shape == (runs + 1, 30)
    assert not r.converged  # 1 % per run cannot converge in 40 runs
    e0 = np.abs(sc.truth.vector - r.history[0])
    ek = np.abs(sc.truth.vector - r.history[-1])
    big = e0 > 100 * r.sigma
    # Each run removes 1 % of the remaining error: 0.99^40 = 0.669.
    np.testing.assert_allclose(ek[big] / e0[big], 0.99**runs, rtol=0.02)


def test_explicit_weights_are_used_and_validated():
    sc = simulate_campaign(plan="standard", seed=7, rate_hz=100.0, sample_kind="rate", noise=None)
    W = np.diag([1 / ARCSEC**2] * 3 + [1e4] * 3)
    r = solve(sc.campaign, SolveOptions(weights=W))
    err = (r.calibration.vector - sc.truth.vector) / HUMAN_UNIT
    assert np.max(np.abs(err)) < 1e-3
    with pytest.raises(ValueError, match="weights must be finite"):
        solve(sc.campaign, SolveOptions(weights=np.eye(5)))
    with pytest.raises(ValueError, match="mode must be one of"):
        SolveOptions(mode="kalman")


def test_progress_reports_and_can_cancel():
    from solver.estimator import SolveCancelled

    sc = simulate_campaign(plan="standard", seed=8, rate_hz=100.0, sample_kind="rate", noise=None)
    seen = []

    def progress(frac, msg):
        seen.append(frac)
        if len(seen) == 5:
            raise SolveCancelled("stop")

    with pytest.raises(SolveCancelled):
        solve(sc.campaign, progress=progress)
    assert seen == sorted(seen) and 0 < seen[-1] < 1


@pytest.mark.slow
def test_sigma_is_honest_under_table1_noise_over_20_seeds():
    zs = []
    for seed in range(20):
        sc = simulate_campaign(plan="standard", seed=100 + seed, rate_hz=100.0, sample_kind="rate")
        r = solve(sc.campaign)
        assert r.converged
        assert 0.6 < r.chi2_dof < 1.5
        # A clean campaign: verdict ok, no outlier (the false-alarm check on real noise).
        assert r.verdict == "ok" and r.outliers == (), r.quality
        zs.append((r.calibration.vector - sc.truth.vector) / r.sigma)
    z = np.array(zs)
    mean_z2 = float(np.mean(z**2))
    print(f"mean z^2 over {z.shape[0]} seeds x 30: {mean_z2:.3f}, max |z| {np.abs(z).max():.2f}")
    assert 0.7 <= mean_z2 <= 1.4
    assert np.max(np.abs(z)) <= 4.0


def test_sigma_is_of_the_attainable_size():
    """Formal 1 sigma in line with FIELD_NOTES (Table 1 noise, 28-30 datasets, 3 poses)."""
    sc = simulate_campaign(plan="standard", seed=9, rate_hz=100.0, sample_kind="rate")
    s = solve(sc.campaign).sigma_human
    idx = {g: [i for i, n in enumerate(PARAM_NAMES) if n.startswith(g)] for g in (
        "gyro.scale", "gyro.bias", "accel.scale", "accel.bias", "accel.lever_arm",
        "gyro.misalignment", "gyro.quadratic", "accel.misalignment")}
    # The figures of docs/solver.md ("What the data deliver"), with ~20 % margin.
    assert np.all(s[idx["gyro.misalignment"]] < 2.6)  # arcsec (docs 2.1)
    assert np.all(s[idx["gyro.quadratic"]] < 0.3)  # ppm per rad/s (docs 0.22)
    assert np.all(s[idx["accel.misalignment"]] < 2.2)  # arcsec (docs 1.7-1.8)
    assert np.all(s[idx["gyro.scale"]] < 2.0)  # ppm (docs 1.5)
    assert np.all(s[idx["gyro.scale"]] < 4)  # ppm
    assert np.all(s[idx["gyro.bias"]] < 0.05)  # deg/h
    assert np.all(s[idx["accel.scale"]] < 15)  # ppm
    assert np.all(s[idx["accel.bias"]] < 12)  # ug
    assert np.all(s[idx["accel.lever_arm"]] < 1.5)  # mm


@pytest.mark.slow
def test_noise_free_recovery_at_1khz():
    """docs/solver.md quotes 1 kHz solves: recovery there too (increments, the bench's kind)."""
    sc = simulate_campaign(plan="standard", seed=21, rate_hz=1000.0, sample_kind="increment",
                           noise=None)
    r = solve(sc.campaign)
    assert r.converged and r.verdict == "ok"
    err = (r.calibration.vector - sc.truth.vector) / HUMAN_UNIT
    worst = int(np.argmax(np.abs(err)))
    assert np.max(np.abs(err)) < 2e-6, (PARAM_NAMES[worst], err[worst])


def test_gauss_newton_progress_moves_evenly_to_done():
    """The job's bar follows the solver's progress: monotonic, and most of the way there
    before "done" (it used to crawl to ~25 % over 3 of 10 allowed iterations, then jump)."""
    from solver.simulator import simulate_campaign

    camp = simulate_campaign(seed=3, rate_hz=20.0).campaign
    seen: list[tuple[float, str]] = []
    res = solve(camp, SolveOptions(), progress=lambda f, msg: seen.append((f, msg)))
    assert res.converged and res.iterations <= 4
    fractions = [f for f, _ in seen]
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    before_done = [f for f, msg in seen if msg != "done"]
    assert max(before_done) >= 0.75, max(before_done)
    # each iteration's share is visible: the first ends near a third, not at 1/11
    first = [f for f, msg in seen if msg.startswith("iteration 1:")]
    assert 0.2 <= max(first) <= 0.35, max(first)
