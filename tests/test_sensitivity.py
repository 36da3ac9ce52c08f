"""Linear error model against finite differences of the nonlinear navigation, and the
end-error covariance against its closed form and Monte Carlo."""

import numpy as np
import pytest

from solver.campaign import TABLE1_NOISE, NoiseModel
from solver.earth import Site
from solver.io.plan import get_plan
from solver.model import PARAM_NAMES, Calibration
from solver.rotation import log_so3
from solver.sensitivity import linearize
from solver.simulator import default_truth, simulate_dataset
from solver.strapdown import navigate, prepare

SITE = Site(35.7, 51.4, 1200.0)


def _dataset(sample_kind, index=3, noise=None, seed=0, rate=100.0):
    plan = get_plan("standard")
    dp = plan[index]
    rng = np.random.default_rng(seed)
    truth = default_truth(np.random.default_rng(11))
    ds, info = simulate_dataset("d.csv", dp.plate, dp.motion, SITE, truth, sample_kind, rate, noise,
                                rng)
    return ds, dp.plate.C_nb, truth


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
@pytest.mark.parametrize("index", [3, 8])
def test_sensitivity_matches_finite_differences(sample_kind, index):
    ds, C0, truth = _dataset(sample_kind, index)
    cal0 = Calibration.nominal()
    # Linearize away from the nominal point too: the lever arm couples gyro and accel terms.
    cal0 = cal0 + (truth.vector - cal0.vector) * 0.5
    p = prepare(ds, SITE)
    nav0 = navigate(ds, cal0, C0, SITE, prepared=p)
    J = linearize(p, cal0, nav0, None).jacobian

    def end_error(cal):
        nav = navigate(ds, cal, C0, SITE, prepared=p)
        return np.concatenate([log_so3(nav.C_end @ nav0.C_end.T), nav.v_end - nav0.v_end])

    for i in range(30):
        # A step that moves the end errors by ~1e-6 (rad, m/s): far above rounding, and
        # central differences cancel the second-order term of the nonlinearity.
        step = 1e-6 / max(np.linalg.norm(J[:, i]), 1e-3)
        dk = np.zeros(30)
        dk[i] = step
        fd = (end_error(cal0 + dk) - end_error(cal0 + (-dk))) / (2 * step)
        scale = max(np.linalg.norm(fd), np.linalg.norm(J[:, i]))
        assert scale > 0, PARAM_NAMES[i]
        rel = np.linalg.norm(fd - J[:, i]) / scale
        assert rel < 1e-3, (PARAM_NAMES[i], rel)


def test_covariance_matches_closed_form_for_a_stationary_site():
    ds, C0, truth = _dataset("rate", 5)
    p = prepare(ds, SITE)
    nav = navigate(ds, truth, C0, SITE, prepared=p)
    cov = linearize(p, truth, nav, TABLE1_NOISE).covariance
    T, g = ds.duration, SITE.gravity
    arw, vrw, sp = TABLE1_NOISE.arw, TABLE1_NOISE.vrw, TABLE1_NOISE.plate_sigma
    np.testing.assert_allclose(np.diag(cov)[:3], arw**2 * T, rtol=1e-3)
    horiz = vrw**2 * T + g**2 * (arw**2 * T**3 / 3 + sp**2 * T**2)
    np.testing.assert_allclose(np.diag(cov)[3:5], horiz, rtol=2e-2)
    np.testing.assert_allclose(cov[5, 5], vrw**2 * T, rtol=2e-2)
    # Correlation between tilt and horizontal velocity: ARW^2 T^2 / 2 times g.
    corr = abs(cov[0, 4]) / np.sqrt(cov[0, 0] * cov[4, 4])
    assert 0.5 < corr < 0.8


@pytest.mark.slow
def test_covariance_matches_monte_carlo():
    """Noise-only end errors over many seeds scatter as the propagated covariance says."""
    noise = NoiseModel(TABLE1_NOISE.arw, TABLE1_NOISE.vrw, TABLE1_NOISE.plate_sigma)
    ds0, C0, truth = _dataset("increment", 9, None, rate=50.0)
    p0 = prepare(ds0, SITE)
    nav0 = navigate(ds0, truth, C0, SITE, prepared=p0)
    cov = linearize(p0, truth, nav0, noise).covariance
    errs = []
    for seed in range(300):
        ds, _, _ = _dataset("increment", 9, noise, seed=seed, rate=50.0)
        nav = navigate(ds, truth, C0, SITE)
        errs.append(np.concatenate([log_so3(nav.C_end @ C0.T), nav.v_end]))
    errs = np.array(errs)
    mc = np.cov(errs.T)
    # Normalized: the whitened errors should have identity covariance (300 samples: ~10%).
    L = np.linalg.cholesky(cov)
    z = np.linalg.solve(L, errs.T).T
    np.testing.assert_allclose(np.cov(z.T), np.eye(6), atol=0.25)
    assert np.all(np.abs(np.diag(mc) / np.diag(cov) - 1.0) < 0.3)


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_subsampled_sensitivity_at_1khz_matches_all_nodes(sample_kind, monkeypatch):
    """Above 200 Hz the integrals use the centre interval of every block of m: same answer."""
    import solver.strapdown as sd

    ds, C0, truth = _dataset(sample_kind, 3, rate=1000.0)
    p = prepare(ds, SITE)
    nav = navigate(ds, truth, C0, SITE, prepared=p)
    fast = linearize(p, truth, nav, TABLE1_NOISE)
    monkeypatch.setattr(sd, "LIN_RATE_HZ", 1e9)  # every interval
    full = linearize(prepare(ds, SITE), truth, nav, TABLE1_NOISE)
    assert full.jacobian.shape == fast.jacobian.shape
    for i in range(30):
        scale = np.linalg.norm(full.jacobian[:, i])
        assert np.linalg.norm(fast.jacobian[:, i] - full.jacobian[:, i]) <= 1e-4 * scale
    np.testing.assert_allclose(fast.covariance, full.covariance, rtol=1e-4, atol=1e-18)
