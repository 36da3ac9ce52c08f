"""Bias noise in the solve (issue 14 item 3): the bias random walk's and bias instability's
end-error covariance, the noise model from a noise report (campaign.json ``noise_report``),
and the acceptance test: a random-walk bias gives honest sigma only when it is modelled."""

import dataclasses
import json

import numpy as np
import pytest
from helpers.documents import noise_report_doc

from solver.bias_noise import (
    ACCEL_BIAS_COLUMNS,
    GYRO_BIAS_COLUMNS,
    OFFSET_PER_B,
    bias_responses,
    offset_covariance,
    random_walk_covariance,
)
from solver.campaign import TABLE1_NOISE, NoiseModel
from solver.earth import Site
from solver.estimator import SolveOptions, solve
from solver.io.campaign import CampaignError, campaign_digests, read_campaign, write_campaign
from solver.io.plan import get_plan
from solver.io.result import result_to_dict
from solver.model import PARAM_NAMES
from solver.noise import noise_model_from_report
from solver.rotation import log_so3
from solver.sensitivity import linearize
from solver.sensor_errors import BiasInstability, BiasRandomWalk, SensorErrors
from solver.simulator import default_truth, simulate_campaign, simulate_dataset
from solver.strapdown import navigate, prepare
from solver.units import DEG_PER_H, UG

SITE = Site(35.7, 51.4, 1200.0)
# Bias random walks several times the white noise's effect on a 56 s dataset (so that
# leaving them out must show), still small errors: 4 deg/h/sqrt(h), 10 ug/sqrt(s).
KG = 4.0 * DEG_PER_H / 60.0
KA = 10.0 * UG


def _dataset(index=3, noise=None, seed=0, rate=25.0, rw=None):
    dp = get_plan("standard")[index]
    truth = default_truth(np.random.default_rng(11))
    ds, _ = simulate_dataset("d.csv", dp.plate, dp.motion, SITE, truth, "rate", rate, noise,
                             np.random.default_rng(seed), bias_random_walk=rw)
    return ds, dp.plate.C_nb, truth


@pytest.mark.parametrize("index", [3, 8, 20])
def test_bias_response_at_the_start_is_the_estimators_bias_sensitivity(index):
    """Gamma(0), the end errors per unit constant bias, equals the bias columns of the
    estimator's analytic Jacobian."""
    ds, C0, truth = _dataset(index)
    p = prepare(ds, SITE)
    nav = navigate(ds, truth, C0, SITE, prepared=p)
    J = linearize(p, truth, nav, None).jacobian
    _, Gg, Ga = bias_responses(nav.A, ds.duration, SITE)
    for G, cols in ((Gg, GYRO_BIAS_COLUMNS), (Ga, ACCEL_BIAS_COLUMNS)):
        ref = J[:, list(cols)]
        err = np.linalg.norm(G[0] - ref, axis=0) / np.linalg.norm(ref, axis=0)
        assert np.all(err < 1e-4), err
    # and the response decays to zero at the end lock
    assert np.allclose(Gg[-1], 0.0) and np.allclose(Ga[-1], 0.0)


@pytest.mark.slow
def test_random_walk_covariance_matches_monte_carlo():
    """End errors of datasets whose only error is a bias random walk (navigated with the
    true calibration) scatter as the propagated covariance says: e^T C^-1 e averages 6."""
    rw = BiasRandomWalk((KG, 0.7 * KG, 1.3 * KG), (KA, 0.5 * KA, 1.5 * KA))
    ds0, C0, truth = _dataset(9)
    p0 = prepare(ds0, SITE)
    nav0 = navigate(ds0, truth, C0, SITE, prepared=p0)
    cov = random_walk_covariance(nav0.A, ds0.duration, SITE,
                                 np.array(rw.gyro_k), np.array(rw.accel_k))
    L = np.linalg.cholesky(cov)
    W = []
    draws = 300
    for seed in range(draws):
        ds, _, _ = _dataset(9, seed=100 + seed, rw=rw)
        nav = navigate(ds, truth, C0, SITE)
        e = np.concatenate([log_so3(nav.C_end @ nav0.C_end.T), nav.v_end - nav0.v_end])
        W.append(np.linalg.solve(L, e))
    W = np.array(W)
    chi = np.sum(W**2, axis=1)
    # mean of chi-square(6) over 300 draws: 6 +- 0.2 (1 sigma)
    assert abs(chi.mean() - 6.0) < 0.8, chi.mean()
    # each whitened component has unit variance (+- 0.08): a wrong per-axis intensity or a
    # wrong response shows here
    np.testing.assert_allclose(np.mean(W**2, axis=0), 1.0, atol=0.33)
    # and leaving out the walk on one axis would be seen: that axis' share is not small
    cov_x = random_walk_covariance(nav0.A, ds0.duration, SITE, np.array([0.0, *rw.gyro_k[1:]]),
                                   np.array(rw.accel_k))
    assert np.trace(np.linalg.solve(cov, cov - cov_x)) > 0.5


def test_offset_covariance_uses_the_bias_columns():
    J = np.random.default_rng(1).standard_normal((6, 30))
    b = np.array([1.0, 2.0, 3.0])
    cov = offset_covariance(J, b, np.zeros(3))
    Jb = J[:, list(GYRO_BIAS_COLUMNS)]
    np.testing.assert_allclose(cov, Jb @ np.diag((OFFSET_PER_B * b) ** 2) @ Jb.T)
    assert np.all(offset_covariance(J, np.zeros(3), np.zeros(3)) == 0.0)


def test_simulated_random_walk_has_the_stated_intensity_and_is_chunk_independent():
    truth = default_truth(np.random.default_rng(3))
    rate, n = 100.0, 20_000
    rw = BiasRandomWalk(KG, KA)
    g0 = np.zeros((n, 3))
    a0 = np.zeros((n, 3))
    whole = SensorErrors(truth, "rate", rate, None, np.random.default_rng(5), bias_random_walk=rw)
    gw, aw = whole.apply(g0, a0)
    cut = SensorErrors(truth, "rate", rate, None, np.random.default_rng(5), bias_random_walk=rw)
    parts = [cut.apply(g0[i:i + 777], a0[i:i + 777]) for i in range(0, n, 777)]
    np.testing.assert_array_equal(gw, np.vstack([p[0] for p in parts]))
    # True samples of zero through the inverted calibration: apply it back to see the walk.
    gc, ac = truth.apply(gw, aw, "rate", 1.0 / rate)
    assert np.allclose(gc[0], 0.0, atol=1e-15) and np.allclose(ac[0], 0.0, atol=1e-12)
    for x, k in ((gc, KG), (ac, KA)):
        steps = np.diff(x, axis=0)
        np.testing.assert_allclose(steps.std(axis=0) / np.sqrt(1.0 / rate), k, rtol=0.03)


def test_noise_model_from_report_carries_the_bias_terms():
    nm = noise_model_from_report(noise_report_doc(), 1.5, relock_arcsec=0.5)
    assert nm.arw == pytest.approx(TABLE1_NOISE.arw)
    # the unresolved y axis takes the report's upper bound
    np.testing.assert_allclose(nm.gyro_bias_instability, np.array([0.002, 0.02, 0.003])
                               * DEG_PER_H)
    np.testing.assert_allclose(nm.gyro_rate_random_walk, KG)
    np.testing.assert_allclose(nm.accel_bias_instability, np.array([5.0, 6.0, 7.0]) * UG)
    np.testing.assert_allclose(nm.accel_random_walk, 1e-4)
    assert nm.relock_sigma == pytest.approx(0.5 * np.pi / 648000)
    h = nm.to_human()
    assert h["gyro_rate_random_walk_deg_per_h_per_sqrt_h"] == pytest.approx([4.0] * 3)
    bad = noise_report_doc()
    bad["accel"]["bias_instability_ug"] = [1.0, -2.0, 3.0]
    with pytest.raises(ValueError, match=r"accel.bias_instability_ug\[1\]"):
        noise_model_from_report(bad, 1.0)


def _small_campaign(tmp_path, **fields):
    sc = simulate_campaign("standard", seed=2, rate_hz=25.0, max_datasets=3)
    d = write_campaign(tmp_path / "c", sc.campaign)
    doc = json.loads((d / "campaign.json").read_text())
    doc.update(fields)
    (d / "campaign.json").write_text(json.dumps(doc))
    return d, doc


def test_campaign_noise_report_reference_and_inline(tmp_path):
    d, doc = _small_campaign(tmp_path, noise_report="reports/static.json")
    (d / "reports").mkdir()
    (d / "reports" / "static.json").write_text(json.dumps(noise_report_doc()))
    c = read_campaign(d)
    assert c.noise.gyro_rate_random_walk == pytest.approx((KG,) * 3)
    assert c.noise.plate_sigma == pytest.approx(doc["noise"]["plate_repeatability_arcsec"]
                                                * np.pi / 648000)
    assert "reports/static.json" in [x["file"] for x in campaign_digests(d)]
    assert c.noise_report["source"] == "static run"
    # the result says where its declared noise model came from; a written campaign keeps it
    r = solve(c, SolveOptions(noise="declared"))
    doc_r = result_to_dict(r)
    assert doc_r["noise"]["from_report"]["source"] == "static run"
    assert doc_r["noise"]["declared"]["gyro_rate_random_walk_deg_per_h_per_sqrt_h"] == \
        pytest.approx([4.0] * 3)
    again = read_campaign(write_campaign(tmp_path / "again", c))
    assert again.noise == c.noise and again.noise_report == c.noise_report
    # inline document: the same model
    doc["noise_report"] = noise_report_doc()
    (d / "campaign.json").write_text(json.dumps(doc))
    assert read_campaign(d).noise == c.noise
    # a campaign without it reads as before: no bias terms
    del doc["noise_report"]
    (d / "campaign.json").write_text(json.dumps(doc))
    assert not read_campaign(d).noise.has_bias_noise


@pytest.mark.parametrize("ref, match", [
    ("missing.json", r"missing.json: file not found"),
    ("../outside.json", r"noise_report: '../outside.json' must not contain '..'"),
    ({"format": "x"}, r"noise_report: expected a 'benchd-noise/1' document"),
    ({**noise_report_doc(), "gyro": {"arw_deg_per_sqrt_h": [None, 1, 1]}},
     r"noise_report.gyro.arw_deg_per_sqrt_h: not resolved on axis x"),
])
def test_bad_noise_report_is_named(tmp_path, ref, match):
    d, _ = _small_campaign(tmp_path, noise_report=ref)
    with pytest.raises(CampaignError, match=match):
        read_campaign(d)


def test_bias_terms_in_campaign_json_round_trip(tmp_path):
    noise = dataclasses.replace(TABLE1_NOISE, gyro_rate_random_walk=(KG, 0.0, KG),
                                accel_bias_instability=(1e-5, 2e-5, 3e-5))
    sc = simulate_campaign("standard", seed=2, rate_hz=25.0, max_datasets=3,
                           declared_noise=noise)
    d = write_campaign(tmp_path / "c", sc.campaign)
    doc = json.loads((d / "campaign.json").read_text())
    assert doc["noise"]["accel_bias_instability_ug"] == pytest.approx(
        [1e-5 / UG, 2e-5 / UG, 3e-5 / UG])
    back = read_campaign(d).noise
    np.testing.assert_allclose(back.gyro_rate_random_walk, noise.gyro_rate_random_walk)
    np.testing.assert_allclose(back.accel_bias_instability, noise.accel_bias_instability)
    doc["noise"]["gyro_bias_instability_deg_per_h"] = [1, 2]
    (d / "campaign.json").write_text(json.dumps(doc))
    with pytest.raises(CampaignError, match=r"noise.gyro_bias_instability_deg_per_h: expected a "
                                            r"list of 3"):
        read_campaign(d)
    with pytest.raises(ValueError, match="gyro_rate_random_walk"):
        NoiseModel(1e-5, 1e-4, 0.0, gyro_rate_random_walk=(-1.0, 0.0, 0.0))


def _honesty(errors: dict, modelled: NoiseModel) -> tuple[np.ndarray, np.ndarray]:
    """z-scores (estimate - truth) / sigma of 30 campaigns solved with the bias noise
    modelled, and of the first 10 solved with white noise only."""
    z_mod, z_not = [], []
    for seed in range(30):
        sc = simulate_campaign("standard", seed=seed, rate_hz=25.0, declared_noise=modelled,
                               **errors)
        r = solve(sc.campaign)
        assert r.converged and bool(np.all(r.determined))
        z_mod.append((r.calibration.vector - sc.truth.vector) / r.sigma)
        if seed < 10:
            r0 = solve(dataclasses.replace(sc.campaign, noise=TABLE1_NOISE))
            z_not.append((r0.calibration.vector - sc.truth.vector) / r0.sigma)
    return np.array(z_mod), np.array(z_not)


def _assert_honest(Z: np.ndarray, Z0: np.ndarray) -> None:
    mean_z2 = float(np.mean(Z**2))
    # 900 z's (correlated within a campaign): mean z^2 = 1 +- ~0.05..0.1
    assert 0.7 < mean_z2 < 1.35, mean_z2
    worst = np.unravel_index(np.argmax(np.abs(Z)), Z.shape)
    assert np.max(np.abs(Z)) < 5.0, (PARAM_NAMES[worst[1]], Z[worst])
    per_param = np.mean(Z**2, axis=0)  # chi-square(30)/30: 99.99 % below 2.4
    assert np.all(per_param < 2.6), dict(zip(PARAM_NAMES, per_param.round(2), strict=True))
    assert float(np.mean(Z0**2)) > 3.0, float(np.mean(Z0**2))


@pytest.mark.slow
def test_random_walk_bias_gives_honest_sigma_only_when_modelled():
    """Acceptance (issue 14 item 3): 30 campaigns simulated with gyro and accel bias random
    walks.  Modelled (the noise model carries the walk's intensity), the 30 z-scores of each
    parameter (estimate - truth) / sigma are N(0, 1): the mean z^2 over all 900 is within
    its 4-sigma band and no |z| reaches 5 (the largest of 900 N(0,1) draws exceeds 5 with
    probability 5e-4; bench/bias_noise_bench.py prints the figures).  Left out (white noise
    only), the same data give sigma too small: mean z^2 far above 1 on the first 10
    campaigns."""
    modelled = dataclasses.replace(TABLE1_NOISE, gyro_rate_random_walk=(KG,) * 3,
                                   accel_random_walk=(KA,) * 3)
    _assert_honest(*_honesty({"bias_random_walk": BiasRandomWalk(KG, KA)}, modelled))


@pytest.mark.slow
def test_bias_instability_gives_honest_sigma_only_when_modelled():
    """The same for bias instability: a Gauss-Markov bias (0.2 deg/h, 30 ug) with a
    correlation time far beyond a dataset (1e4 s: an offset per dataset) is what the model's
    per-dataset offset of 1 sigma 0.664 B stands for; declared as B = sigma / 0.664."""
    sg, sa = 0.2 * DEG_PER_H, 30.0 * UG
    modelled = dataclasses.replace(TABLE1_NOISE,
                                   gyro_bias_instability=(sg / OFFSET_PER_B,) * 3,
                                   accel_bias_instability=(sa / OFFSET_PER_B,) * 3)
    _assert_honest(*_honesty({"bias_instability": BiasInstability(sg, sa, 1e4)}, modelled))
