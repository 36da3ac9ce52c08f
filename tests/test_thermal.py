"""Thermal calibration (issue 14 item 4): temperature coefficients k(T) = k0 + k1 (T - T0)
[+ k2 (T - T0)^2] of every parameter, estimated with sigma and observability; the simulator's
temperature-dependent truth and ramps; the result file, export, CLI table and certificate
carry them with units; a campaign whose temperatures do not span enough says so."""

import dataclasses
import json

import numpy as np
import pytest
from helpers.documents import certificate_inputs

from benchd.certificate import render_certificate, thermal_html, thermal_unit
from solver.estimator import solve
from solver.io.campaign import CampaignError, read_campaign, write_campaign
from solver.io.export import compensation
from solver.io.result import read_result, write_result
from solver.io.tables import format_table
from solver.model import HUMAN_UNIT, PARAM_GROUPS, PARAM_NAMES
from solver.sim_truth import ThermalTruth
from solver.simulator import default_truth, simulate_campaign
from solver.thermal import ThermalOptions, coefficient_vectors
from solver.units import ARCSEC, DEG_PER_H, MM, PPM, UG

# Typical sizes of FOG / Q-Flex temperature coefficients, per degC.
MAG = {"gyro_scale": 2 * PPM, "gyro_misalignment": 0.5 * ARCSEC, "gyro_bias": 0.005 * DEG_PER_H,
       "gyro_quadratic": 0.5 * PPM, "accel_scale": 10 * PPM,
       "accel_misalignment": 0.5 * ARCSEC, "accel_bias": 20 * UG,
       "accel_lever_arm": 0.1 * MM}
RATE = 25.0


def _coefficients(rng, order):
    mag = np.array([MAG[g] for g in PARAM_GROUPS])
    # k2 a tenth of k1 per degC^2: over +-15 degC the quadratic term is ~1.5x the linear one
    return np.array([rng.choice([-1.0, 1.0], 30) * mag * rng.uniform(0.5, 1.5, 30) / 10.0**p
                     for p in range(order)])


def _campaign(seed, order, starts, ramp_c_per_h, t0=25.0, per_start_ramp=True):
    """The standard plan once per start temperature (soaks, each with its own ramp), or
    ``starts`` one value with the ramp running through repeated plans."""
    rng = np.random.default_rng(seed)
    truth = default_truth(rng)
    tt = ThermalTruth(_coefficients(rng, order), t0)
    dss = []
    temp = starts[0]
    for k, start in enumerate(starts):
        sc = simulate_campaign("standard", seed=100 * seed + k, rate_hz=RATE, truth=truth,
                               temperature_c=start if per_start_ramp else temp,
                               temperature_ramp_c_per_h=ramp_c_per_h, thermal_truth=tt,
                               thermal=ThermalOptions(order, t0))
        dss += [dataclasses.replace(d, name=f"t{k}_{d.name}") for d in sc.campaign.datasets]
        temp = float(sc.campaign.datasets[-1].temperature[-1])
    return dataclasses.replace(sc.campaign, datasets=tuple(dss)), truth, tt


def _z(result, truth, tt):
    v, s = coefficient_vectors(result.thermal)
    return (v - tt.coefficients / HUMAN_UNIT) / s, (result.calibration.vector
                                                     - truth.vector) / result.sigma


@pytest.fixture(scope="module")
def soaked():
    """The standard plan at 10, 25 and 40 degC (84 datasets), 1 degC/h drift in each."""
    camp, truth, tt = _campaign(0, 1, (10.0, 25.0, 40.0), 1.0)
    return camp, truth, tt, solve(camp)


@pytest.mark.slow
def test_linear_coefficients_recovered_within_4_sigma(soaked):
    camp, truth, tt, r = soaked
    assert r.converged and r.thermal is not None
    z1, z0 = _z(r, truth, tt)
    assert np.all(np.isfinite(z1)), "every k1 determined at three soak temperatures"
    assert np.max(np.abs(z1)) < 4.0, dict(zip(PARAM_NAMES, z1[0].round(2), strict=True))
    # k0 is the calibration at T0 = 25 degC, the truth's reference
    assert np.all(r.determined) and np.max(np.abs(z0)) < 4.0
    # the sigmas are those of a real measurement: a scale coefficient to ~0.1 ppm/degC
    _, s = coefficient_vectors(r.thermal)
    i = PARAM_NAMES.index("gyro.scale.x")
    assert 0.01 < s[0, i] < 1.0
    # modelled: neither the span warning nor a failed chi-square
    assert r.verdict == "ok", r.quality.reasons
    assert not any("averages temperature-dependent" in x for x in r.quality.reasons)
    # without the coefficients the same data fail the chi-square test
    r0 = solve(dataclasses.replace(camp, thermal=None))
    assert r0.verdict == "suspect" and any("chi2/dof" in x for x in r0.quality.reasons)


@pytest.mark.slow
def test_coefficients_in_result_file_export_table_and_certificate(soaked, tmp_path):
    camp, truth, tt, r = soaked
    path = write_result(tmp_path / "result.json", r)
    doc = json.loads(path.read_text())
    th = doc["thermal"]
    assert th["order"] == 1 and th["reference_temp_c"] == 25.0
    assert th["span_c"] == pytest.approx(30.0, abs=1.0)
    c = th["coefficients"]["k1"]["gyro.bias.x"]
    assert c["unit"] == "(deg/h)/degC" and c["determined"] is True
    assert c["value"] == pytest.approx(tt.coefficients[0, 3] / DEG_PER_H, abs=4 * c["sigma"])
    extra = {p["name"]: p for p in doc["parameters"][30:]}
    assert len(doc["parameters"]) == 60
    assert extra["accel.bias.y.k1"]["unit"] == "ug/degC"
    back = read_result(path)
    assert back.thermal == r.thermal and back.thermal.to_dict() == th
    assert bool(np.all(back.determined))
    # the export passes them through with units; the CLI table lists them
    comp = compensation(doc)
    assert "gyro.scale.x.k1" in comp["extra_parameters"]
    assert {p["name"]: p for p in comp["parameters"]}["gyro.scale.x.k1"]["unit"] == "ppm/degC"
    table = format_table(back)
    assert "T0 = 25.00 degC (the calibration above is k0)" in table
    line = next(x for x in table.splitlines() if x.startswith("accel.scale.z ") and "ppm/degC"
                in x)
    assert float(line.split()[1]) == pytest.approx(
        th["coefficients"]["k1"]["accel.scale.z"]["value"], abs=1e-3)
    # certificate: units at the edge
    html = thermal_html(doc)
    for unit in ("ppm/°C", "arcsec/°C", "(°/h)/°C", "µg/°C"):
        assert unit in html, unit
    assert thermal_unit(PARAM_NAMES.index("gyro.bias.z"), 2) == "(°/h)/°C²"
    _, _, _, campaign_d, datasets_d = certificate_inputs()
    page = render_certificate(solve={"id": 1, "options": {}}, campaign=campaign_d,
                              datasets=datasets_d, result=doc, lab={"name": "L"})
    assert "<h2>Temperature coefficients</h2>" in page and "T0 = 25.00 °C" in page
    assert thermal_html({"format": "benchd-result/1"}) == ""  # no thermal: no section


@pytest.mark.slow
def test_quadratic_coefficients_across_a_thermal_ramp():
    """A 30 degC/h ramp through the standard plan three times (84 datasets, ~39 degC),
    order 2: k1 and k2 of every parameter within 4 sigma."""
    camp, truth, tt = _campaign(3, 2, (5.0, None, None), 30.0, t0=25.0, per_start_ramp=False)
    r = solve(camp)
    z1, z0 = _z(r, truth, tt)
    assert r.converged and r.thermal.order == 2
    assert np.all(np.isfinite(z1)) and np.max(np.abs(z1)) < 4.0, np.nanmax(np.abs(z1), axis=1)
    assert np.max(np.abs(z0)) < 4.0
    assert r.thermal.span_c > 35.0


@pytest.mark.slow
def test_small_span_is_said_and_gives_no_tiny_sigma():
    # 26 minutes at 1 degC/h: 0.44 degC.  Coefficients determined only coarsely, honestly.
    camp, truth, tt = _campaign(5, 1, (25.0,), 1.0)
    r = solve(camp)
    reason = next(x for x in r.quality.reasons if x.startswith("thermal coefficients asked"))
    assert "span only 0.4" in reason and "at least 5 deg C" in reason
    z1, _ = _z(r, truth, tt)
    _, s = coefficient_vectors(r.thermal)
    ok = np.isfinite(z1)
    assert np.max(np.abs(z1[ok])) < 4.0
    assert s[0, PARAM_NAMES.index("gyro.scale.x")] > 3.0  # ppm/degC: 30x the soaked one
    # one constant temperature: nothing determines a coefficient; said, no value, no sigma
    const = dataclasses.replace(camp, thermal=ThermalOptions(1), datasets=tuple(
        dataclasses.replace(d, temperature=np.full(d.n, 30.0)) for d in camp.datasets))
    rc = solve(const)
    v, s = coefficient_vectors(rc.thermal)
    assert np.all(np.isnan(v)) and np.all(np.isnan(s))
    assert any("30 of 30 not determined" in x for x in rc.quality.reasons)
    # the calibration at T0 = 30 degC (the mean, no reference given) still is determined: it
    # is the truth at the temperature the data were really simulated at (the labels lie)
    assert rc.thermal.reference_temp_c == 30.0 and np.all(rc.determined)
    t_sim = float(np.mean([d.temperature.mean() for d in camp.datasets]))
    assert np.max(np.abs((rc.calibration.vector - tt.at(truth, t_sim).vector) / rc.sigma)) < 5
    # ... but not at 25 degC: extrapolating with unknown slopes gives no small sigma
    r25 = solve(dataclasses.replace(const, thermal=ThermalOptions(1, 25.0)))
    i = PARAM_NAMES.index("gyro.scale.x")
    assert not r25.determined[i] or r25.sigma[i] / PPM > 1e3


def test_thermal_needs_temperatures_and_a_valid_request(tmp_path):
    sc = simulate_campaign("standard", seed=1, rate_hz=RATE, max_datasets=3,
                           temperature_c=20.0, temperature_ramp_c_per_h=5.0,
                           thermal=ThermalOptions(2, 21.5, 3.0))
    d = write_campaign(tmp_path / "c", sc.campaign)
    doc = json.loads((d / "campaign.json").read_text())
    assert doc["thermal"] == {"order": 2, "reference_temp_c": 21.5, "min_span_c": 3.0}
    assert read_campaign(d).thermal == ThermalOptions(2, 21.5, 3.0)
    for bad, match in (({"order": 3}, r"thermal.order: expected one of \[1, 2\]"),
                       ({"order": 1, "t0": 1}, r"thermal: unknown field\(s\) \['t0'\]"),
                       ({"reference_temp_c": "hot"}, r"thermal.reference_temp_c: expected a "
                                                     r"number"),
                       ({"min_span_c": 0}, r"thermal.min_span_c: must be > 0"),
                       ([1], r"thermal: expected an object")):
        (d / "campaign.json").write_text(json.dumps({**doc, "thermal": bad}))
        with pytest.raises(CampaignError, match=match):
            read_campaign(d)
    no_temp = dataclasses.replace(sc.campaign, datasets=tuple(
        dataclasses.replace(x, temperature=None) for x in sc.campaign.datasets))
    with pytest.raises(ValueError, match=r"3 dataset\(s\) have no temp_c column: ds01.csv"):
        solve(no_temp)
    # a campaign without ``thermal`` solves as before: no section
    assert solve(dataclasses.replace(sc.campaign, thermal=None)).thermal is None


def test_simulated_truth_follows_the_temperature():
    rng = np.random.default_rng(2)
    truth = default_truth(rng)
    tt = ThermalTruth(_coefficients(rng, 2), 25.0)
    sc = simulate_campaign("standard", seed=4, rate_hz=RATE, max_datasets=2, truth=truth,
                           noise=None, temperature_c=[20.0, 30.0], temperature_ramp_c_per_h=36.0,
                           thermal_truth=tt)
    a, b = sc.campaign.datasets
    assert a.temperature[0] == 20.0 and b.temperature[0] == 30.0
    assert a.temperature[-1] == pytest.approx(20.0 + 36.0 * a.duration / 3600.0)
    # the raw rates are the truth at each sample's temperature inverted: applying the
    # calibration at that temperature to the first (resting) samples gives Earth rate
    cal = tt.at(truth, float(b.temperature[0]))
    w = cal.apply(b.gyro[:1], b.accel[:1], "rate", b.dt)[0][0]
    w_wrong = truth.apply(b.gyro[:1], b.accel[:1], "rate", b.dt)[0][0]
    earth = np.linalg.norm(sc.campaign.site.omega_ie_n)
    assert abs(np.linalg.norm(w) - earth) < 1e-9
    assert abs(np.linalg.norm(w_wrong) - earth) > 1e-8
    with pytest.raises(ValueError, match="thermal_truth needs a temperature"):
        simulate_campaign("standard", rate_hz=RATE, max_datasets=1, thermal_truth=tt)


def test_cli_simulates_and_solves_a_thermal_ramp(tmp_path):
    """`benchd simulate --temperature 10 --temperature-ramp 60 --thermal 1` then `benchd
    solve`: the table lists the coefficients; against thermal_truth.json within 4 sigma."""
    from helpers.cli import benchd

    out = tmp_path / "c"
    r = benchd("simulate", "--out", str(out), "--rate", "25", "--temperature", "10",
               "--temperature-ramp", "60", "--thermal", "1")
    assert r.returncode == 0, r.stderr
    r = benchd("solve", str(out), "--out", str(out / "result.json"))
    assert r.returncode == 0, r.stdout + r.stderr
    assert "temperature coefficients: k(T) = k0 + k1 (T - T0), T0 = 25.00 degC" in r.stdout
    doc = json.loads((out / "result.json").read_text())
    truth = json.loads((out / "thermal_truth.json").read_text())["coefficients"]["k1"]
    z = [(c["value"] - truth[n]["value"]) / c["sigma"]
         for n, c in doc["thermal"]["coefficients"]["k1"].items() if c["determined"]]
    assert len(z) == 30 and max(abs(x) for x in z) < 4.0, z
    assert doc["thermal"]["span_c"] > 20.0
    bad = benchd("simulate", "--out", str(tmp_path / "d"), "--thermal", "1")
    assert bad.returncode == 2 and "--thermal needs --temperature" in bad.stderr


def test_streaming_device_follows_its_temperature():
    """The simulated serial/CAN devices' IMU: with a thermal truth its raw output at rest is
    the truth at each sample's temperature inverted (chunking does not matter)."""
    from drivers.sim.imu import SimulatedImu
    from solver.sim_truth import typical_thermal_truth

    tt = typical_thermal_truth(np.random.default_rng(7), 2)
    kw = dict(rate_hz=10.0, noise=None, seed=3, temperature_c=20.0,
              temperature_ramp_c_per_h=3600.0, thermal_truth=tt)
    imu = SimulatedImu(**kw)
    g, a = imu.generate(40)
    other = SimulatedImu(**kw)
    parts = [other.generate(k) for k in (7, 13, 20)]
    np.testing.assert_array_equal(g, np.vstack([p[0] for p in parts]))
    temps = imu.temperature_at(np.arange(40))
    assert temps[-1] - temps[0] == pytest.approx(3.9)  # 1 degC/s at 10 Hz
    for k in (0, 39):
        cal = tt.at(imu.truth, float(temps[k]))
        w, f = cal.apply(g[k:k + 1], a[k:k + 1], "rate", 0.1)
        assert abs(np.linalg.norm(f) - imu.site.gravity) < 1e-9
    # the same calibration at the first temperature does not fit the last sample
    w, f = tt.at(imu.truth, float(temps[0])).apply(g[39:], a[39:], "rate", 0.1)
    assert abs(np.linalg.norm(f) - imu.site.gravity) > 1e-6
