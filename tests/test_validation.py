"""Validation (paper Fig 10-11): 600 s of sea motion navigated with initial, estimated and
true parameters; static-window checks of |f| and |w|."""

import numpy as np
import pytest

from solver.estimator import solve
from solver.sensitivity import linearize
from solver.simulator import simulate_campaign
from solver.strapdown import navigate, prepare
from solver.validation import static_checks, validate


@pytest.mark.slow
def test_600s_sea_motion_validation_is_consistent_with_the_estimate_sigma():
    cal = simulate_campaign(plan="standard", seed=21, rate_hz=100.0, sample_kind="rate")
    r = solve(cal.campaign)
    val = simulate_campaign(plan="validation", seed=22, rate_hz=100.0, sample_kind="rate",
                            truth=cal.truth)
    ds = val.campaign.datasets[0]
    assert ds.duration >= 600
    site = val.campaign.site
    C0 = val.campaign.plate_of(ds).C_nb
    v = validate(ds, C0, site, r.initial, r.calibration, truth=cal.truth)
    print(f"max speed: initial {v.before.max_speed:.3f} m/s, estimated {v.after.max_speed:.3f}"
          f" m/s, true parameters {v.truth.max_speed:.3f} m/s")
    # Paper Fig 10-11: the calibration removes most of the velocity error.
    assert v.after.max_speed < 0.2 * v.before.max_speed
    # What the estimate adds to the true-parameter floor is what its covariance predicts:
    # the end-velocity difference estimated - true, against J_v Sigma J_v^T on this
    # independent 600 s dataset.
    p = prepare(ds, site)
    nav = navigate(ds, r.calibration, C0, site, prepared=p)
    Jv = linearize(p, r.calibration, nav, None).jacobian[3:]
    induced = v.after.velocity[-1] - v.truth.velocity[-1]
    predicted = np.sqrt(np.diag(Jv @ r.covariance @ Jv.T))
    z = induced[:2] / predicted[:2]
    print(f"induced end velocity {induced} m/s, predicted 1 sigma {predicted} m/s")
    assert np.all(np.abs(z) < 4.0), z
    assert v.after.t[-1] == pytest.approx(ds.duration)
    assert v.after.velocity.shape == (v.after.t.size, 3) and v.after.t.size <= 2001


def test_static_checks_see_gravity_and_earth_rate():
    sc = simulate_campaign(plan="standard", seed=23, rate_hz=100.0, sample_kind="increment",
                           noise=None)
    ds = sc.campaign.datasets[0]
    good = static_checks(ds, sc.truth, sc.campaign.site)
    bad = static_checks(ds, sc.campaign.initial_calibration, sc.campaign.site)
    for chk in good:
        assert abs(chk.f_error_ug) < 2.0  # the plate offset tilts nothing in |f|
        assert abs(chk.w_error_deg_h) < 1e-3
    # Uncalibrated: scale and bias errors of hundreds of ppm / ug show up.
    assert max(abs(c.f_error_ug) for c in bad) > 50
    with pytest.raises(ValueError, match="does not fit"):
        static_checks(ds, sc.truth, sc.campaign.site, window_s=40.0)
    assert np.isfinite(good[0].mean_f)


def test_result_file_carries_the_validation_section():
    from solver.io.result import result_to_dict

    sc = simulate_campaign(plan="standard", seed=24, rate_hz=50.0, sample_kind="rate")
    r = solve(sc.campaign)
    doc = result_to_dict(r)
    v = doc["validation"]
    assert set(v["series"]) == {"initial", "estimated"}
    assert len(v["t"]) == len(v["series"]["initial"]) == len(v["series"]["estimated"]) <= 501
    assert v["max_speed_m_s"]["estimated"] < 0.2 * v["max_speed_m_s"]["initial"]
    assert len(v["static_checks"]["estimated"]) == 2
