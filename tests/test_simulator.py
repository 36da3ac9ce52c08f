"""Simulator: exact truth, increments, inverted calibration, noise statistics, streaming IMU."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.integrate import quad_vec

from drivers.sim.imu import SimulatedImu
from solver.campaign import TABLE1_NOISE, NoiseModel
from solver.earth import OMEGA_IE
from solver.io.plan import get_plan
from solver.model import Calibration
from solver.motion import Rest, Rotate, Sea, Trajectory, Turns
from solver.plates import PLATES
from solver.rotation import exp_so3
from solver.sensor_errors import BiasInstability, Quantization, SensorErrors
from solver.sim_truth import invert_rows, true_imu, true_increments, true_samples
from solver.simulator import (
    DEFAULT_SITE,
    default_truth,
    n_samples,
    simulate_campaign,
    simulate_dataset,
)

SITE = DEFAULT_SITE


def test_true_imu_at_rest_senses_gravity_and_earth_rate() -> None:
    C = PLATES["nose"].C_nb
    om, f = true_imu(Trajectory(C, []), SITE, np.array([0.0, 3.0]))
    assert np.allclose(C @ f[0], [0.0, 0.0, -SITE.gravity], atol=1e-12)
    assert np.allclose(C @ om[1], SITE.omega_ie_n, atol=1e-19)
    assert np.linalg.norm(om[0]) == pytest.approx(OMEGA_IE, rel=1e-14)
    assert 9.79 < SITE.gravity < 9.80  # 35.7 deg, 1200 m


def test_true_imu_adds_body_rate_to_earth_rate() -> None:
    traj = Trajectory(np.eye(3), [Rotate("z", np.pi, 2.0)])
    om, f = true_imu(traj, SITE, np.array([1.0]))
    C = traj.attitude(1.0)[0]
    assert np.allclose(om[0] - C.T @ SITE.omega_ie_n, [0.0, 0.0, np.pi], atol=1e-14)
    assert np.allclose(f[0], [0.0, 0.0, -SITE.gravity], atol=1e-13)  # yaw keeps gravity on z


def test_increments_equal_adaptive_quadrature_of_rates() -> None:
    # 37 Hz and a 0.1234 s rest put segment joins inside sample intervals.
    traj = Trajectory(
        PLATES["side"].C_nb,
        [Rest(0.1234), Rotate([1.0, 2.0, -1.0], 2.0, 1.5), Sea(3.0, 3.0, ramp_s=1.0),
         Turns("z", 1, 3.0)],
    )
    rate = 37.0
    n = n_samples(traj.duration, "increment", rate)
    dth, dv = true_increments(traj, SITE, rate, n)

    def integrand(t: float) -> np.ndarray:
        om, f = true_imu(traj, SITE, np.array([t]))
        return np.concatenate([om[0], f[0]])

    h = 1.0 / rate
    # Every interval holding a join or ramp end, plus every 4th one.
    cut = {int(p * rate) for p in traj.breakpoints if p * rate % 1.0 > 1e-9}
    rows = sorted(cut | set(range(0, n, 4)))
    assert len(cut) >= 5
    ref = np.empty((len(rows), 6))
    for i, j in enumerate(rows):
        a, b = j * h, (j + 1) * h
        pts = [p for p in traj.breakpoints if a < p < b]
        ref[i] = quad_vec(integrand, a, b, points=pts or None, epsabs=1e-18, epsrel=1e-15)[0]
    err_th = np.abs(dth[rows] - ref[:, :3]).max() / np.abs(ref[:, :3]).max()
    err_v = np.abs(dv[rows] - ref[:, 3:]).max() / np.abs(ref[:, 3:]).max()
    assert err_th < 1e-13 and err_v < 1e-13, (err_th, err_v)


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_apply_recovers_true_samples(sample_kind: str) -> None:
    truth = default_truth(np.random.default_rng(5))
    dp = get_plan("standard")[4]  # fast turns: quadratic and lever-arm terms are large
    ds, info = simulate_dataset("ds05.csv", dp.plate, dp.motion, SITE, truth, sample_kind, 100.0,
                                None, np.random.default_rng(0))
    g_true, a_true = true_samples(info.trajectory, SITE, sample_kind, 100.0, ds.n)
    if sample_kind == "increment":
        # The raw increments integrate the sensor's instantaneous output (issue 15) ...
        g_raw, a_raw = true_increments(info.trajectory, SITE, 100.0, ds.n, raw=truth)
        assert np.array_equal(g_raw, ds.gyro) and np.array_equal(a_raw, ds.accel)
        # ... so the model applied to the mean rates recovers the linear terms only: the
        # size effect on the mean rate misses the rate's variation inside each interval.
        g, a = truth.apply(ds.gyro, ds.accel, sample_kind, ds.dt)
        assert np.abs(g - g_true).max() < 1e-11 * np.abs(g_true).max()
        assert 1e-10 < np.abs(a - a_true).max() / np.abs(a_true).max() < 1e-7
    else:
        g, a = truth.apply(ds.gyro, ds.accel, sample_kind, ds.dt)
        assert np.abs(g - g_true).max() < 1e-12 * np.abs(g_true).max()
        assert np.abs(a - a_true).max() < 1e-12 * np.abs(a_true).max()
    # ... and the raw data really differ from the truth (errors were injected).
    assert np.abs(ds.accel - a_true).max() > 1e-4 * np.abs(a_true).max()
    assert ds.duration == pytest.approx(56.0) and ds.name == "ds05.csv"
    assert np.array_equal(info.C_start, dp.plate.C_nb)  # noise-free: no plate error


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_row_inversion_equals_calibration_invert(sample_kind: str) -> None:
    truth = default_truth(np.random.default_rng(6))
    rng = np.random.default_rng(7)
    g, a = rng.normal(0, 3.0, (500, 3)) * 0.01, rng.normal(0, 9.8, (500, 3)) * 0.01
    mine, ref = invert_rows(truth, g, a, sample_kind, 0.01), truth.invert(g, a, sample_kind, 0.01)
    for x, y in zip(mine, ref, strict=True):
        assert np.abs(x - y).max() < 1e-15 * np.abs(y).max()
    assert np.abs(mine[0] - g).max() > 1e-5 * np.abs(g).max()


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_white_noise_std_matches_model(sample_kind: str) -> None:
    rate = 200.0
    nominal = Calibration.nominal()
    ds, info = simulate_dataset("n", PLATES["level"], (Rest(100.0),), SITE, nominal, sample_kind,
                                rate, TABLE1_NOISE, np.random.default_rng(1), rest_s=1.0)
    g_true, a_true = true_samples(info.trajectory, SITE, sample_kind, rate, ds.n)
    per = np.sqrt(1.0 / rate) if sample_kind == "increment" else np.sqrt(rate)
    ng, na = ds.gyro - g_true, ds.accel - a_true
    assert np.allclose(ng.std(axis=0) / (TABLE1_NOISE.arw * per), 1.0, atol=0.03)
    assert np.allclose(na.std(axis=0) / (TABLE1_NOISE.vrw * per), 1.0, atol=0.03)
    corr = np.corrcoef(np.hstack([ng, na]).T) - np.eye(6)
    assert np.abs(corr).max() < 0.03  # independent axes
    assert np.abs(ng.mean(axis=0)).max() < 4 * TABLE1_NOISE.arw * per / np.sqrt(ds.n)


def test_plate_error_statistics_and_geometry() -> None:
    noise = NoiseModel.from_human(0.0, 0.0, 5.0)
    plate = PLATES["side"]
    rng = np.random.default_rng(2)
    eps, tilt = [], []
    for i in range(300):
        ds, info = simulate_dataset(f"p{i}", plate, (Rest(0.5),), SITE, Calibration.nominal(),
                                    "rate", 10.0, noise, rng, rest_s=0.25)
        assert np.allclose(info.C_start, exp_so3(info.plate_error) @ plate.C_nb, atol=1e-15)
        assert np.abs(info.C_end - info.C_start).max() < 1e-15
        eps.append(info.plate_error)
        tilt.append(ds.accel[0])
    eps = np.array(eps)
    assert np.allclose(eps.std(axis=0) / noise.plate_sigma, 1.0, atol=0.12)
    assert np.abs(eps.mean(axis=0)).max() < 4 * noise.plate_sigma / np.sqrt(300)
    # The plate error tilts gravity in the body for the whole dataset.
    f_plate = plate.C_nb.T @ -SITE.g_n
    assert np.std(np.array(tilt) - f_plate) > 0.5 * noise.plate_sigma * SITE.gravity


def test_gauss_markov_bias_statistics() -> None:
    bi = BiasInstability(gyro_sigma=1e-6, accel_sigma=1e-4, tau_s=0.5)
    rate = 100.0
    errs = SensorErrors(Calibration.nominal(), "rate", rate, None, np.random.default_rng(3), bi)
    zeros = np.zeros((100_000, 3))
    g, a = errs.apply(zeros, zeros)
    assert np.allclose(g.std(axis=0) / 1e-6, 1.0, atol=0.15)
    assert np.allclose(a.std(axis=0) / 1e-4, 1.0, atol=0.15)
    lag1 = np.mean(g[1:] * g[:-1], axis=0) / np.mean(g * g, axis=0)
    assert np.allclose(lag1, np.exp(-1.0 / (rate * bi.tau_s)), atol=0.01)


def test_quantization_residual_never_accumulates() -> None:
    q = Quantization(gyro_rad=2e-6, accel_m_s=5e-5)
    args = (Calibration.nominal(), "increment", 100.0, TABLE1_NOISE)
    dp = get_plan("standard")[0]
    traj = dp.trajectory()
    n = n_samples(traj.duration, "increment", 100.0)
    g_t, a_t = true_samples(traj, SITE, "increment", 100.0, n)
    gq, aq = SensorErrors(*args, np.random.default_rng(4), quantization=q).apply(g_t, a_t)
    g0, a0 = SensorErrors(*args, np.random.default_rng(4)).apply(g_t, a_t)
    assert np.allclose(gq / q.gyro_rad, np.round(gq / q.gyro_rad), atol=1e-6)
    assert np.allclose(aq / q.accel_m_s, np.round(aq / q.accel_m_s), atol=1e-6)
    drift_g = np.abs(np.cumsum(gq, axis=0) - np.cumsum(g0, axis=0)).max()
    drift_a = np.abs(np.cumsum(aq, axis=0) - np.cumsum(a0, axis=0)).max()
    assert drift_g <= 0.5 * q.gyro_rad * (1 + 1e-6) and drift_a <= 0.5 * q.accel_m_s * (1 + 1e-6)
    assert np.abs(gq - g0).max() > 0.1 * q.gyro_rad  # quantization did something
    with pytest.raises(ValueError, match="increment"):
        SensorErrors(Calibration.nominal(), "rate", 100.0, None, np.random.default_rng(), None, q)


def test_campaign_is_deterministic_and_laid_out() -> None:
    a = simulate_campaign(seed=7, rate_hz=100.0)
    b = simulate_campaign(seed=7, rate_hz=100.0)
    c = simulate_campaign(seed=8, rate_hz=100.0)
    camp = a.campaign
    assert len(camp.datasets) == len(get_plan("standard")) == len(a.infos)
    assert [d.name for d in camp.datasets][:2] == ["ds01.csv", "ds02.csv"]
    assert set(camp.plates) == {"level", "side", "nose"}
    assert all(d.plate in camp.plates and d.n == 5601 for d in camp.datasets)
    assert np.array_equal(a.truth.vector, b.truth.vector)
    assert not np.array_equal(a.truth.vector, c.truth.vector)
    for da, db, dc in zip(camp.datasets, b.campaign.datasets, c.campaign.datasets, strict=True):
        assert np.array_equal(da.gyro, db.gyro) and np.array_equal(da.accel, db.accel)
        assert not np.array_equal(da.gyro, dc.gyro)
    assert np.array_equal(camp.initial_calibration.vector, Calibration.nominal().vector)
    assert camp.noise == TABLE1_NOISE and camp.site == SITE
    quiet = simulate_campaign(seed=7, noise=None, sample_kind="increment")
    assert quiet.campaign.sample_kind == "increment" and quiet.campaign.datasets[0].n == 5600
    assert all(not info.plate_error.any() for info in quiet.infos)
    # The streaming IMU of the same seed is the same unit (same truth calibration).
    assert np.array_equal(SimulatedImu(seed=7).truth.vector, a.truth.vector)


def test_default_truth_magnitudes() -> None:
    for seed in range(5):
        v = default_truth(np.random.default_rng(seed)).human()
        scale = np.abs(v[[0, 6, 12, 15, 21, 27]])
        mis = np.abs(v[[1, 2, 5, 7, 10, 11, 16, 17, 20, 22, 25, 26]])
        assert np.all((scale >= 100) & (scale <= 400))
        assert np.all((mis >= 20) & (mis <= 40))
        assert np.allclose(np.abs(v[[3, 8, 13]]), 0.05)  # deg/h
        assert np.allclose(np.abs(v[[4, 9, 14]]), 1.0)  # ppm per rad/s
        assert np.allclose(np.abs(v[[18, 23, 28]]), 500.0)  # ug
        assert np.allclose(np.abs(v[[19, 24, 29]]), 30.0)  # mm


def test_standard_campaign_at_1khz_is_fast() -> None:
    t0 = time.perf_counter()
    sim = simulate_campaign(rate_hz=1000.0)
    elapsed = time.perf_counter() - t0
    assert sum(d.n for d in sim.campaign.datasets) > 1_600_000
    # ~1.4 s on an idle 2-core machine; the bound leaves room for a loaded CI host and still
    # catches a per-sample Python loop (minutes).
    assert elapsed < 30.0, f"{elapsed:.1f} s"


@pytest.mark.parametrize("bad, msg", [({"sample_kind": "delta"}, "allowed"),
                                      ({"rate_hz": 0.0}, "allowed"),
                                      ({"plan": "nope"}, "allowed plans")])
def test_bad_campaign_arguments(bad: dict, msg: str) -> None:
    with pytest.raises(ValueError, match=msg):
        simulate_campaign(**bad)


# --- streaming IMU ---------------------------------------------------------------------------
def _run(imu: SimulatedImu, chunks: list[int]) -> tuple[np.ndarray, np.ndarray]:
    out = [imu.generate(n) for n in chunks]
    return np.vstack([g for g, _ in out]), np.vstack([a for _, a in out])


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_streaming_is_chunk_invariant(sample_kind: str) -> None:
    kw = dict(sample_kind=sample_kind, rate_hz=250.0, seed=11,
              bias_instability=BiasInstability(1e-7, 1e-5, 20.0),
              quantization=Quantization(1e-7, 1e-6) if sample_kind == "increment" else None)
    plans = {"one": ([500], [12000, 250]), "many": ([1, 499], [7, 3000, 4993, 4000, 1, 249])}
    results = []
    for before, after in plans.values():
        imu = SimulatedImu(**kw)
        g1, a1 = _run(imu, before)
        imu.start_motion()  # 40 s of motion at 250 Hz: 10000 samples, then rest
        g2, a2 = _run(imu, after)
        results.append((np.vstack([g1, g2]), np.vstack([a1, a2])))
    (ga, aa), (gb, ab) = results
    assert ga.shape == gb.shape
    assert np.array_equal(ga, gb) and np.array_equal(aa, ab)


def test_streaming_imu_matches_dataset_simulation() -> None:
    truth = default_truth(np.random.default_rng(9))
    imu = SimulatedImu(truth=truth, sample_kind="increment", rate_hz=100.0, noise=None)
    g_rest, a_rest = imu.generate(800)
    name = imu.start_motion()
    dp = get_plan("standard")[0]
    assert name == dp.name and imu.moving
    g_mov, a_mov = imu.generate(4800)
    assert not imu.moving and imu.device_time == pytest.approx(56.0)
    ds, _ = simulate_dataset("d", dp.plate, dp.motion, SITE, truth, "increment", 100.0, None,
                             np.random.default_rng(0))
    g = np.vstack([g_rest, g_mov])
    assert np.abs(g - ds.gyro).max() < 1e-13 * np.abs(ds.gyro).max()
    assert np.abs(np.vstack([a_rest, a_mov]) - ds.accel).max() < 1e-13


def test_streaming_imu_state_rules() -> None:
    imu = SimulatedImu(rate_hz=100.0, noise=None)
    assert imu.plate == "level" and not imu.moving and imu.device_time == 0.0
    assert imu.expected_next() == ("level", "level/turns-x")
    g0, _ = imu.generate(10)
    imu.start_motion()
    assert imu.expected_next() == ("level", "level/turns-y")
    with pytest.raises(RuntimeError, match="while moving"):
        imu.sit("side")
    with pytest.raises(RuntimeError, match="while moving"):
        imu.start_motion()
    imu.generate(int(40 * 100) + 1)
    assert not imu.moving
    g1, _ = imu.generate(10)  # back on the plate: the same Earth rate as before the motion
    assert np.abs(g1 - g0).max() < 1e-13
    with pytest.raises(ValueError, match="allowed plates"):
        imu.sit("ceiling")
    imu.sit("nose")
    _, a = imu.generate(1)
    down_b = PLATES["nose"].C_nb.T @ [0.0, 0.0, 1.0]
    assert np.dot(a[0] / np.linalg.norm(a[0]), -down_b) > 0.999
    assert imu.start_motion() == "nose/turns-x"
    imu.generate(5600)
    name = imu.move_now()
    assert name.startswith("bump") and imu.moving
    g, _ = imu.generate(50)
    assert np.abs(g).max() > 1e-3  # it really moved
    imu.generate(100)
    assert not imu.moving
    with pytest.raises(ValueError, match="non-negative integer"):
        imu.generate(-1)


def test_streaming_imu_refuses_plate_without_pending_motion() -> None:
    imu = SimulatedImu(rate_hz=10.0, noise=None, plan="validation")
    imu.sit("side")  # a known pose, but the validation plan has nothing for it
    with pytest.raises(RuntimeError, match="no pending motion for plate 'side'"):
        imu.start_motion()
