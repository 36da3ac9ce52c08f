"""Observability: the single-plate trap is named; rank deficiency is constrained and said."""

import numpy as np

from solver.campaign import Campaign
from solver.estimator import solve
from solver.model import HUMAN_UNIT
from solver.simulator import simulate_campaign


def test_single_plate_campaign_names_the_plate_vertical_rotation():
    sc = simulate_campaign(plan="single-plate", seed=3, rate_hz=100.0, sample_kind="rate")
    r = solve(sc.campaign)
    text = " ".join(r.unobservable)
    assert "common rotation of both triads about the plate vertical" in text
    assert "different plate pose" in text
    # The flagged parameters are the misalignments that rotate about the vertical (z).
    flagged = set(r.observability.flagged)
    assert {"gyro.misalignment.xy", "accel.misalignment.yx"} & flagged


def test_standard_campaign_has_no_weak_direction():
    sc = simulate_campaign(plan="standard", seed=3, rate_hz=100.0, sample_kind="rate")
    r = solve(sc.campaign)
    assert r.unobservable == ()
    assert r.observability.rank == 30


def test_rank_deficient_problem_is_constrained_and_reported():
    # Only the first three datasets, rest-only: many parameters cannot be seen at all.
    sc = simulate_campaign(plan="standard", seed=3, rate_hz=100.0, sample_kind="rate", noise=None)
    c = sc.campaign
    few = Campaign(c.imu_serial, c.imu_model, c.site, c.sample_kind, c.sample_rate_hz, c.plates,
                   c.noise, c.initial_calibration, c.datasets[:2])
    r = solve(few)
    assert r.observability.rank < 30
    assert any("constrained" in m for m in r.unobservable)
    assert "unobservable and constrained" in r.message
    assert np.all(np.isfinite(r.calibration.vector))
    # A parameter on a null direction is not determined: no sigma, kept at the initial value
    # (a number there would claim a precision the data do not have); the others keep theirs.
    det = r.determined
    assert 0 < det.sum() < 30 and r.quality.verdict == "not determined"
    assert np.all(np.isnan(r.sigma[~det])) and np.all(np.isfinite(r.sigma[det]))
    assert np.array_equal(r.calibration.vector[~det], r.initial.vector[~det])
    assert "not determined" in r.quality.reasons[0]
    # Along the null directions the estimate did not move from the initial calibration.
    null = [d.vector for d in r.observability.directions if d.constrained]
    dk = (r.calibration.vector - r.initial.vector) / HUMAN_UNIT
    for v in null:
        # (the null space moves slightly as the Jacobian is relinearized: 1e-3 of the step)
        assert abs(v @ dk) < 1e-3 * max(np.linalg.norm(dk), 1.0)


def test_velocity_only_names_the_accelerometer_triad_rotation():
    sc = simulate_campaign(plan="standard", seed=3, rate_hz=50.0, sample_kind="rate")
    from solver.estimator import SolveOptions

    # End velocities only (the fallback when explicit weights are given): nothing ties the
    # accelerometer triad's orientation to the plate, and the report says so in words.
    W = np.diag([1.0] * 3 + [1.0 / (0.006) ** 2] * 3)
    r = solve(sc.campaign, SolveOptions(velocity_only=True, weights=W))
    assert any("rotation of the accelerometer triad alone" in m for m in r.unobservable)
    assert "end velocities only" in r.message
    # The velocity through the rest windows (default) shows the tilts: no weak direction.
    rr = solve(sc.campaign, SolveOptions(velocity_only=True))
    assert rr.unobservable == () and rr.verdict == "ok"
