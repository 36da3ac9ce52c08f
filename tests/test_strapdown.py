"""Strapdown navigation accuracy: a perfect IMU through the paper's sea motion must close."""

import numpy as np
import pytest

from solver.campaign import Dataset
from solver.earth import Site
from solver.model import Calibration
from solver.motion import Sea, Trajectory
from solver.rotation import log_so3, plate_dcm, quat_cumprod, quat_from_rotvec, quat_mul
from solver.sim_truth import true_imu, true_increments
from solver.strapdown import navigate
from solver.units import ARCSEC

SITE = Site(35.7, 51.4, 1200.0)


def sea_dataset(sample_kind: str, rate_hz: float = 100.0, duration: float = 56.0):
    """Paper Eq 30 at 4x amplitude (un-windowed), perfect IMU: raw = truth."""
    traj = Trajectory(plate_dcm(3.0, -2.0, 40.0), [Sea(duration, scale=4.0, windowed=False)])
    h = 1.0 / rate_hz
    n = int(round(duration * rate_hz))
    if sample_kind == "rate":
        t = np.arange(n + 1) * h
        w, f = true_imu(traj, SITE, t)
    else:
        w, f = true_increments(traj, SITE, rate_hz, n)
    C = traj.attitude(np.array([0.0, n * h]))
    return Dataset("sea", "p", sample_kind, rate_hz, w, f), C[0], C[1]


@pytest.mark.parametrize("engine", ["compiled", "numpy"])
@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_perfect_imu_closes_on_sea_motion(sample_kind, engine):
    ds, C0, C_end_true = sea_dataset(sample_kind)
    nav = navigate(ds, Calibration.nominal(), C0, SITE, engine=engine)
    att = log_so3(nav.C_end @ C_end_true.T) / ARCSEC
    vel = nav.v_end * 1e3  # mm/s; the truth is at rest (rotation about the measurement point)
    assert np.max(np.abs(att)) <= 1e-3, att
    assert np.max(np.abs(vel)) <= 1e-3, vel


def test_closure_is_not_trivially_small_with_a_bad_integrator():
    """The bar is meaningful: dropping the Magnus commutator (coning) term breaks it (on the
    numpy reference, which the compiled loop equals: test_compiled_equals_numpy_reference)."""
    import solver.strapdown as sd

    ds, C0, C_end_true = sea_dataset("rate")
    orig = sd.SQ3
    try:
        sd.SQ3 = 0.0  # removes the commutator term and moves the Gauss points to midpoints
        nav = navigate(ds, Calibration.nominal(), C0, SITE, engine="numpy")
    finally:
        sd.SQ3 = orig
    att = log_so3(nav.C_end @ C_end_true.T) / ARCSEC
    assert np.max(np.abs(att)) > 1e-2


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_compiled_equals_numpy_reference(sample_kind):
    """The compiled navigation loop (solver.navkernel) and its array-pass reference agree to
    rounding, with a calibration far from nominal (every model term active)."""
    from solver.simulator import default_truth

    ds, C0, _ = sea_dataset(sample_kind, duration=20.0)
    cal = default_truth(np.random.default_rng(5))
    cal = cal + np.where(np.arange(30) % 5 == 4, 1e-3, 0.0)  # large quadratic / lever arm
    a = navigate(ds, cal, C0, SITE)
    b = navigate(ds, cal, C0, SITE, engine="numpy")
    np.testing.assert_allclose(a.A, b.A, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.v_end, b.v_end, rtol=0, atol=1e-10)
    assert np.linalg.norm(a.v_end) > 1e-3  # the calibration error is seen: not a trivial pass
    with pytest.raises(ValueError, match="engine"):
        navigate(ds, cal, C0, SITE, engine="fortran")


def test_trace_ends_where_end_state_is():
    ds, C0, _ = sea_dataset("increment", duration=20.0)
    nav = navigate(ds, Calibration.nominal(), C0, SITE, keep_trace=True)
    np.testing.assert_allclose(nav.v[-1], nav.v_end, atol=1e-15)
    np.testing.assert_allclose(nav.C[-1], nav.C_end, atol=1e-15)
    np.testing.assert_allclose(nav.C[0], C0, atol=1e-15)
    assert nav.v_t[-1] == pytest.approx(ds.duration)


def test_prefix_product_equals_sequential_chain():
    rng = np.random.default_rng(3)
    dq = quat_from_rotvec(rng.normal(scale=0.05, size=(1000, 3)))
    P = quat_cumprod(dq)
    q = np.array([1.0, 0.0, 0.0, 0.0])
    for k in (0, 1, 2, 500, 999):
        q = np.array([1.0, 0.0, 0.0, 0.0])
        for j in range(k + 1):
            q = quat_mul(q, dq[j])
        np.testing.assert_allclose(P[k], q, atol=1e-13)


def test_increments_integrating_the_instantaneous_model_close():
    """Issue 15: an integrating sensor integrates its instantaneous output, so the gyro
    quadratic and accelerometer size-effect terms act on the instantaneous rate inside each
    interval.  Increments made that way (the simulator's) and navigated with the same
    calibration close within the integrator bars on sea motion x4 at 100 Hz; increments
    made with the mean-rate shortcut (the model on dtheta/h) do not: the bar sees it."""
    from solver.sim_truth import invert_rows
    from solver.simulator import default_truth

    truth = default_truth(np.random.default_rng(7))
    assert np.min(np.abs(truth.gyro_quadratic)) > 0 and np.min(np.abs(truth.lever_arm)) > 0
    traj = Trajectory(plate_dcm(3.0, -2.0, 40.0), [Sea(56.0, scale=4.0, windowed=False)])
    rate, n = 100.0, 5600
    C = traj.attitude(np.array([0.0, n / rate]))
    g, a = true_increments(traj, SITE, rate, n, raw=truth)
    nav = navigate(Dataset("sea", "p", "increment", rate, g, a), truth, C[0], SITE)
    att = log_so3(nav.C_end @ C[1].T) / ARCSEC
    assert np.max(np.abs(att)) <= 1e-3, att
    assert np.max(np.abs(nav.v_end * 1e3)) <= 1e-3, nav.v_end
    # The shortcut: the truth inverted on the interval's mean rate.
    gt, at = true_increments(traj, SITE, rate, n)
    gs, as_ = invert_rows(truth, gt, at, "increment", 1.0 / rate)
    nav_s = navigate(Dataset("sea", "p", "increment", rate, gs, as_), truth, C[0], SITE)
    assert np.max(np.abs(nav_s.v_end * 1e3)) > 2e-3, nav_s.v_end
