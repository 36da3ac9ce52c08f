"""Departures from the ideal bench (issue 10), each injected with the project's simulator:
modelled (every parameter within 4 sigma, sigma honest) or detected (named in ``outliers`` /
``quality.reasons``), and never a finite sigma with |error| / sigma > 5.

Small low-rate campaigns (20 Hz): none of these statistics depends on the rate."""

import numpy as np
import pytest

from solver.campaign import TABLE1_NOISE, NoiseModel
from solver.earth import Site
from solver.estimator import SolveOptions, linear_false_alarms, linearized, solve
from solver.model import PARAM_NAMES
from solver.simulator import DEFAULT_SITE, simulate_campaign

RATE = 20.0


def _z(r, sc):
    return (r.calibration.vector - sc.truth.vector) / r.sigma


def _never_confidently_wrong(r, sc, bound=5.0):
    z = _z(r, sc)
    fin = np.isfinite(z)
    assert np.all(np.abs(z[fin]) <= bound), [
        (PARAM_NAMES[i], round(float(z[i]), 2)) for i in np.flatnonzero(np.abs(z) > bound)]
    return z


def test_clean_campaign_is_ok_without_outliers():
    sc = simulate_campaign(seed=11, rate_hz=RATE)
    r = solve(sc.campaign)
    assert r.verdict == "ok" and r.outliers == ()
    assert r.quality.chi2_p_value > 1e-3
    assert r.noise.used == "measured" and r.determined.all()
    assert np.max(np.abs(_z(r, sc))) < 4.0
    # The gravity statement: normal gravity, which formula, and its share of accel scale.
    assert r.gravity.source == "normal" and "Somigliana" in r.gravity.formula
    assert any(n.startswith("normal gravity, not surveyed") for n in r.uncertainty_notes)
    assert 4.5 < r.gravity.accel_scale_sigma_ppm < 5.6  # 5 mGal = 5.1 ppm of g


def test_bad_relock_is_named_excluded_and_the_rest_is_honest():
    sc = simulate_campaign(seed=11, rate_hz=RATE, end_lock_errors={5: ("x", 200.0)})
    r = solve(sc.campaign)
    assert [o.file for o in r.outliers] == ["ds06.csv"]
    o = r.outliers[0]
    assert o.excluded and o.p_value < 1e-10 and o.plate == "level"
    assert "re-lock missed the plate" in o.cause and "about body x" in o.cause
    assert "record it again on plate level" in o.cause
    assert any("ds06.csv" in x and "excluded" in x for x in r.quality.reasons)
    assert np.max(np.abs(_z(r, sc))) < 4.0
    assert len(r.residuals_after) == len(sc.campaign.datasets)  # the excluded one shown too
    # --keep-outliers: the same dataset named, kept, and the verdict says so.
    k = solve(sc.campaign, SolveOptions(keep_outliers=True))
    assert [(x.file, x.excluded) for x in k.outliers] == [("ds06.csv", False)]
    assert k.verdict == "suspect"


def test_surveyed_gravity_removes_the_accel_scale_bias():
    g = DEFAULT_SITE.gravity + 30e-5  # 30 mGal above the normal formula
    true = Site(DEFAULT_SITE.latitude_deg, DEFAULT_SITE.longitude_deg, DEFAULT_SITE.height_m,
                gravity_m_s2=g)
    normal = solve(simulate_campaign(seed=12, rate_hz=RATE, true_site=true).campaign)
    sc = simulate_campaign(seed=12, rate_hz=RATE, true_site=true, site=true)
    surveyed = solve(sc.campaign)
    assert np.max(np.abs(_z(surveyed, sc))) < 4.0
    assert surveyed.gravity.source == "surveyed" and surveyed.gravity.formula is None
    assert surveyed.gravity.accel_scale_sigma_ppm < 0.2  # 0.1 mGal default
    # Without the survey the 30 mGal land in the accel scale (30 ppm); the assumed 5 mGal
    # keep it below 5 sigma, and the reasons say the gravity was not surveyed.
    zn = _never_confidently_wrong(normal, sc)
    i = [PARAM_NAMES.index(f"accel.scale.{a}") for a in "xyz"]
    assert np.max(np.abs(zn[i])) > 2.5
    assert any("not surveyed" in x for x in normal.quality.reasons)


def test_plate_survey_offsets_modelled_when_declared_detected_when_not():
    off = {"level": [10.0, -10.0, 5.0], "side": [-10.0, 10.0, 5.0], "nose": [10.0, 10.0, -5.0]}
    bad = solve(simulate_campaign(seed=13, rate_hz=RATE, plate_offsets_arcsec=off).campaign)
    assert bad.verdict == "suspect"
    assert sum("survey offset" in x for x in bad.quality.reasons) >= 2
    sc = simulate_campaign(seed=13, rate_hz=RATE, plate_offsets_arcsec=off,
                           plate_sigma_arcsec={k: [10.0, 10.0, 20.0] for k in off})
    r = solve(sc.campaign)
    assert r.verdict == "ok"
    assert np.max(np.abs(_z(r, sc))) < 4.0
    for name, pe in r.plates_estimated.items():
        # Tilts are estimated (yaw only through Earth rate: its sigma stays at the prior).
        zp = (pe.offset_arcsec - np.array(off[name])) / pe.sigma_arcsec
        assert np.all(np.abs(zp) < 3.5), (name, pe)
        assert pe.warning is None
        assert np.allclose(pe.declared_sigma_arcsec, [10.0, 10.0, 20.0])


def test_noise_measured_from_rests_when_declared_is_wrong():
    dec = NoiseModel(TABLE1_NOISE.arw / 2.5, TABLE1_NOISE.vrw / 2.5, TABLE1_NOISE.plate_sigma)
    sc = simulate_campaign(seed=14, rate_hz=RATE, declared_noise=dec)
    r = solve(sc.campaign)
    meas = r.noise.measured
    assert r.noise.used == "measured" and r.verdict == "ok"
    assert np.allclose(meas.arw_deg_per_sqrt_h, 0.01, rtol=0.04)
    assert np.allclose(meas.vrw_m_per_s_per_sqrt_h, 0.05, rtol=0.04)
    for lo, hi in meas.arw_interval:
        assert lo < 0.01 < hi and hi - lo < 0.001
    assert len(r.noise.warnings) == 6  # every axis named: declared outside the interval
    assert "ARW x" in r.noise.warnings[0]
    assert np.max(np.abs(_z(r, sc))) < 4.0 and 0.6 < r.chi2_dof < 1.5
    d = solve(sc.campaign, SolveOptions(noise="declared"))
    assert d.verdict == "suspect" and d.noise.used == "declared"
    assert any("disagrees with the rest windows" in x for x in d.quality.reasons)


def test_few_datasets_leave_parameters_not_determined_never_tiny_sigma():
    sc = simulate_campaign(seed=15, rate_hz=RATE, max_datasets=5)
    r = solve(sc.campaign)
    assert r.verdict == "not determined"
    und = ~r.determined
    assert und.sum() >= 10
    assert np.all(np.isnan(r.sigma[und]))
    assert np.array_equal(r.calibration.vector[und], r.initial.vector[und])
    assert "not determined" in r.quality.reasons[0]
    _never_confidently_wrong(r, sc)


def test_velocity_only_through_the_rests_is_within_3x_of_the_full_solve():
    """The paper's fallback for an imprecise table: end velocity plus the velocity at the end
    of the start rest and at the start of the end rest (their slopes show the tilts)."""
    sc = simulate_campaign(seed=3, rate_hz=RATE)
    full = solve(sc.campaign)
    vo = solve(sc.campaign, SolveOptions(velocity_only=True))
    ratio = vo.sigma / full.sigma
    print("sigma ratio velocity-only / full:", {PARAM_NAMES[i]: round(float(ratio[i]), 2)
                                                for i in np.argsort(-ratio)[:6]})
    assert np.all(ratio <= 3.0), PARAM_NAMES[int(np.argmax(ratio))]
    assert vo.verdict == "ok" and vo.unobservable == ()
    assert np.max(np.abs(_z(vo, sc))) < 4.0 and 0.7 < vo.chi2_dof < 1.3


def test_rest_velocity_covariance_matches_the_propagated_one():
    """The velocity-only weights (closed form over the rests) against the end-velocity block
    of the covariance propagated along the trajectory (solver.sensitivity)."""
    from solver.estimator import _rest_covariance
    from solver.sensitivity import linearize
    from solver.strapdown import navigate, prepare

    sc = simulate_campaign(seed=3, rate_hz=RATE, max_datasets=8)
    ds = sc.campaign.datasets[7]  # the sea motion
    C = sc.campaign.plate_of(ds).C_nb
    prep = prepare(ds, sc.campaign.site)
    nav = navigate(ds, sc.truth, C, sc.campaign.site, prepared=prep)
    cov = linearize(prep, sc.truth, nav, TABLE1_NOISE).covariance[3:, 3:]
    rc = _rest_covariance([10.0, 40.0, ds.duration], TABLE1_NOISE, sc.campaign.site.gravity)
    # Earth rate and Coriolis, left out of the closed form, couple the axes by ~1.5e-3.
    np.testing.assert_allclose(rc[6:, 6:], cov, rtol=1e-3, atol=3e-3 * cov.max())


@pytest.mark.slow
def test_outlier_test_false_alarms_at_most_1_in_100_clean_campaigns():
    """800 clean campaigns on the linear model of a real 28-dataset campaign: end errors
    drawn from the noise model the weights assume (the agreement of that model with the
    simulator's noise is asserted by the 20-seed z^2 test, which also requires no outlier
    in each of its real campaigns)."""
    sc = simulate_campaign(seed=16, rate_hz=RATE)
    lp = linearized(sc.campaign)
    alarms = linear_false_alarms(lp, 1e-3, 800, np.random.default_rng(0))
    print(f"false alarms: {alarms} of 800")
    assert alarms <= 8  # <= 1 in 100 (expected ~0.8 at alpha = 1e-3)
