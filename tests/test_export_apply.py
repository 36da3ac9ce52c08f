"""`benchd export` (json/csv/yaml/kalibr) and `benchd apply` (issue 13 item 5).

The acceptance test: the calibration estimated from a simulated campaign, applied by
`benchd apply` to raw samples of that IMU, returns the true signals within the σ the
estimate's covariance predicts for each sample; the nominal calibration does not.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from benchd.cli import main
from solver.campaign import Dataset
from solver.io.campaign import dataset_csv_bytes, read_campaign, write_campaign
from solver.io.export import EXPORT_FORMAT, load_calibration
from solver.io.result import read_result
from solver.model import (
    HUMAN_UNIT,
    PARAM_NAMES,
    Calibration,
    accel_jacobian,
    gyro_jacobian,
)
from solver.sim_truth import invert_rows, true_samples
from solver.simulator import simulate_campaign

RATE = 50.0


@pytest.fixture(scope="module", params=["rate", "increment"])
def solved(request, tmp_path_factory) -> dict:
    sample_kind = request.param
    root = tmp_path_factory.mktemp(f"exp-{sample_kind}")
    sim = simulate_campaign("standard", seed=21, rate_hz=RATE, sample_kind=sample_kind)
    camp = root / "camp"
    write_campaign(camp, sim.campaign, extra_files={"truth.json": sim.truth.to_dict()})
    result = root / "result.json"
    assert main(["solve", str(camp), "--out", str(result)]) == 0
    return {"kind": sample_kind, "root": root, "camp": camp, "result": result, "sim": sim}


def _clean_raw(sim, i: int) -> tuple[Dataset, np.ndarray, np.ndarray]:
    """Noise-free raw samples of dataset i's trajectory through the true calibration, and
    the true signals they come from."""
    info, ds = sim.infos[i], sim.campaign.datasets[i]
    g_t, a_t = true_samples(info.trajectory, sim.campaign.site, ds.sample_kind, ds.rate_hz, ds.n)
    g_r, a_r = invert_rows(sim.truth, g_t, a_t, ds.sample_kind, ds.dt)
    return Dataset(ds.name, ds.plate, ds.sample_kind, ds.rate_hz, g_r, a_r), g_t, a_t


def _predicted_sigma(cal: Calibration, cov: np.ndarray, ds: Dataset):
    """1σ per sample and axis of the compensated signals, from the estimate's covariance
    through the model's Jacobians (increment kind: h times the rate's)."""
    h = ds.dt if ds.sample_kind == "increment" else 1.0
    w_r, f_r = ds.gyro / h, ds.accel / h
    Jg = gyro_jacobian(w_r)
    w_c = cal.gyro_rates(w_r)
    Ja = accel_jacobian(f_r, w_c, cal.lever_arm, Jg)
    sg = np.sqrt(np.einsum("nik,kl,nil->ni", Jg, cov[:15, :15], Jg))
    sa = np.sqrt(np.einsum("nik,kl,nil->ni", Ja, cov, Ja))
    return sg * h, sa * h


def _apply_csv(cal_file: Path, ds: Dataset, tmp: Path) -> tuple[np.ndarray, np.ndarray]:
    tmp.mkdir(parents=True, exist_ok=True)
    src = tmp / "raw.csv"
    src.write_bytes(dataset_csv_bytes(ds))
    out = tmp / "out"
    assert main(["apply", str(cal_file), str(src), "--out", str(out)]) == 0
    data = np.loadtxt(out / "raw.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(data[:, 0], ds.times(), rtol=0, atol=1e-12)
    return data[:, 1:4], data[:, 4:7]


def test_apply_estimate_returns_truth_within_sigma(solved, tmp_path: Path) -> None:
    res = read_result(solved["result"])
    assert res.converged and res.covariance is not None
    ds, g_t, a_t = _clean_raw(solved["sim"], 3)  # a dataset with motion on every axis
    g, a = _apply_csv(solved["result"], ds, tmp_path)
    sg, sa = _predicted_sigma(res.calibration, res.covariance, ds)
    zg, za = (g - g_t) / sg, (a - a_t) / sa
    assert np.max(np.abs(zg)) < 5.0 and np.max(np.abs(za)) < 5.0, (
        np.max(np.abs(zg)), np.max(np.abs(za)))
    # the test can fail: the nominal calibration leaves errors of tens to hundreds of sigma
    nom = tmp_path / "nominal.json"
    nom.write_text(json.dumps(Calibration.nominal().to_dict()))
    g0, a0 = _apply_csv(nom, ds, tmp_path / "n")
    assert np.max(np.abs((g0 - g_t) / sg)) > 20 and np.max(np.abs((a0 - a_t) / sa)) > 20


def test_apply_truth_is_exact_and_takes_every_calibration_file(solved, tmp_path) -> None:
    """The true calibration (bare CAL) gives the true signals to rounding: apply is the
    model the simulator inverts; a result and its json export give the same samples."""
    ds, g_t, a_t = _clean_raw(solved["sim"], 7)
    g, a = _apply_csv(solved["camp"] / "truth.json", ds, tmp_path / "t")
    h = ds.dt if ds.sample_kind == "increment" else 1.0
    np.testing.assert_allclose(g, g_t, rtol=0, atol=1e-12 * h)
    np.testing.assert_allclose(a, a_t, rtol=0, atol=1e-10 * h)
    exp = tmp_path / "comp.json"
    assert main(["export", str(solved["result"]), "--format", "json", "--out", str(exp)]) == 0
    g1, a1 = _apply_csv(solved["result"], ds, tmp_path / "r")
    g2, a2 = _apply_csv(exp, ds, tmp_path / "e")
    np.testing.assert_array_equal(g1, g2)
    np.testing.assert_array_equal(a1, a2)


def test_apply_campaign_directory_solves_to_nominal(solved, tmp_path: Path) -> None:
    """A campaign compensated with its own estimate solves to corrections within σ of
    zero (the applied model is the solver's), with applied.json naming what was applied."""
    out = tmp_path / "applied"
    assert main(["apply", str(solved["result"]), str(solved["camp"]), "--out", str(out)]) == 0
    src, dst = read_campaign(solved["camp"]), read_campaign(out)
    cal = read_result(solved["result"]).calibration
    for d0, d1 in zip(src.datasets, dst.datasets, strict=True):
        g, a = cal.apply(d0.gyro, d0.accel, d0.sample_kind, d0.dt)
        np.testing.assert_allclose(d1.gyro, g, rtol=1e-15, atol=1e-18)
        np.testing.assert_allclose(d1.accel, a, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(dst.initial_calibration.vector,
                                  Calibration.nominal().vector)
    applied = json.loads((out / "applied.json").read_text())
    assert applied["calibration"] == cal.to_dict() and len(applied["calibration_sha256"]) == 64
    if solved["kind"] == "increment":
        return  # one kind is enough for the re-solve (the sample check above ran for both)
    again = tmp_path / "again.json"
    assert main(["solve", str(out), "--out", str(again)]) == 0
    r2 = read_result(again)
    # corrections of the compensated data: within a few sigma of zero, every parameter
    z = r2.calibration.human() / (np.asarray(r2.sigma) / HUMAN_UNIT)
    assert np.max(np.abs(z)) < 4.5, dict(zip(PARAM_NAMES, np.round(z, 2), strict=True))


def _export(result: Path, fmt: str, tmp: Path, *extra: str) -> Path:
    out = tmp / f"comp.{fmt}"
    assert main(["export", str(result), "--format", fmt, "--out", str(out), *extra]) == 0
    return out


def test_export_json_states_the_model_exactly(solved, tmp_path: Path) -> None:
    """The exported terms put through the equation as the export words it give what the
    solver's model gives, for both sample kinds (the sign conventions are the model's)."""
    comp = json.loads(_export(solved["result"], "json", tmp_path).read_text())
    assert comp["format"] == EXPORT_FORMAT and comp["sample_kind"] == solved["kind"]
    assert comp["imu"]["serial"] == "SIM-0001"
    assert "M_g @ w_raw + b_g + e * (w_raw * w_raw)" in comp["equation"]["gyro"]
    assert comp["units"]["gyro_bias"] == "rad/s" and comp["accel"]["lever_arm_unit"] == "m"
    assert len(comp["source"]["sha256"]) == 64
    cal = read_result(solved["result"]).calibration
    g, a = comp["gyro"], comp["accel"]
    Mg, bg, e = np.array(g["matrix"]), np.array(g["bias"]), np.array(g["quadratic"])
    Ma, ba, r = np.array(a["matrix"]), np.array(a["bias"]), np.array(a["lever_arm"])
    rng = np.random.default_rng(1)
    w_raw, f_raw = rng.normal(0, 0.8, (50, 3)), rng.normal(0, 9.8, (50, 3))
    w = (Mg @ w_raw.T).T + bg + e * w_raw * w_raw
    cent = np.stack([w[:, 1]**2 + w[:, 2]**2, w[:, 0]**2 + w[:, 2]**2,
                     w[:, 0]**2 + w[:, 1]**2], axis=1)
    f = (Ma @ f_raw.T).T + ba + r * cent
    wm, fm = cal.apply(w_raw, f_raw, "rate", 0.02)
    np.testing.assert_allclose(w, wm, rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(f, fm, rtol=1e-14, atol=1e-14)
    # the bias-first form: w = M (w_raw - b0) + e w_raw^2
    b0 = np.array(g["bias_before_matrix"])
    np.testing.assert_allclose((Mg @ (w_raw - b0).T).T + e * w_raw**2, wm, atol=1e-15)
    # sigma in the matrix slots is the parameter's sigma (SI)
    res = read_result(solved["result"])
    assert g["matrix_sigma"][0][1] == pytest.approx(res.sigma[PARAM_NAMES.index(
        "gyro.misalignment.xy")])
    assert load_calibration(tmp_path / "comp.json").vector.tolist() == cal.vector.tolist()


def test_export_csv_and_yaml_carry_the_same_numbers(solved, tmp_path: Path) -> None:
    comp = json.loads(_export(solved["result"], "json", tmp_path).read_text())
    text = _export(solved["result"], "csv", tmp_path).read_text()
    comments = [ln for ln in text.splitlines() if ln.startswith("#")]
    assert any("M_g @ w_raw" in ln for ln in comments)
    rows = list(csv.DictReader(io.StringIO("\n".join(
        ln for ln in text.splitlines() if not ln.startswith("#")))))
    assert len(rows) == 30
    by = {r["parameter"]: r for r in rows}
    assert float(by["gyro.scale.y"]["value"]) == comp["gyro"]["matrix"][1][1]
    assert float(by["accel.misalignment.zx"]["value"]) == comp["accel"]["matrix"][2][0]
    assert float(by["accel.lever_arm.z"]["value"]) == comp["accel"]["lever_arm"][2]
    assert by["accel.lever_arm.z"]["unit"] == "m" and by["gyro.bias.x"]["unit"] == "rad/s"
    assert float(by["gyro.bias.x"]["sigma"]) == comp["gyro"]["bias_sigma"][0]
    ydoc = yaml.safe_load(_export(solved["result"], "yaml", tmp_path).read_text())
    assert ydoc == comp


def test_export_kalibr_noise(solved, tmp_path: Path) -> None:
    doc = json.loads(solved["result"].read_text())
    k = yaml.safe_load(_export(solved["result"], "kalibr", tmp_path).read_text())
    noise = doc["noise"][doc["noise"]["used"]]
    from solver.units import DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

    arw = np.max(np.atleast_1d(noise["arw_deg_per_sqrt_h"])) * DEG_PER_SQRT_H
    vrw = np.max(np.atleast_1d(noise["vrw_m_per_s_per_sqrt_h"])) * M_PER_S_PER_SQRT_H
    assert k["gyroscope_noise_density"] == pytest.approx(arw, rel=1e-6)
    assert k["accelerometer_noise_density"] == pytest.approx(vrw, rel=1e-6)
    assert k["update_rate"] == RATE
    assert "gyroscope_random_walk" not in k  # a result holds white noise only: said, not faked


def test_export_passes_extra_parameters_through(solved, tmp_path: Path) -> None:
    """Parameters beyond the 30 (e.g. temperature coefficients) reach every format."""
    doc = json.loads(solved["result"].read_text())
    doc["parameters"].append({"name": "gyro.scale_tc.x", "unit": "ppm/K", "estimate": 0.7,
                              "sigma": 0.1, "determined": True})
    src = tmp_path / "with_tc.json"
    src.write_text(json.dumps(doc))
    comp = json.loads(_export(src, "json", tmp_path).read_text())
    assert comp["extra_parameters"] == ["gyro.scale_tc.x"]
    assert comp["parameters"][-1]["estimate"] == 0.7
    text = _export(src, "csv", tmp_path).read_text()
    assert "extra,,,0.7,0.1,ppm/K,gyro.scale_tc.x" in text


def test_export_and_apply_refuse_bad_input(solved, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "benchd-result/1", "calibration": {}}))
    out = tmp_path / "x.json"
    assert main(["export", str(bad), "--format", "json", "--out", str(out)]) == 2
    assert "bad.json" in capsys.readouterr().err and not out.exists()
    assert main(["export", str(solved["result"]), "--format", "json",
                 "--out", str(tmp_path / "nodir" / "x.json")]) == 2
    assert "does not exist" in capsys.readouterr().err
    raw = tmp_path / "raw.csv"
    raw.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n0.02,0,0,nan,0,0,9.8\n")
    dst = tmp_path / "out"
    assert main(["apply", str(solved["result"]), str(raw), "--out", str(dst)]) == 2
    err = capsys.readouterr().err
    assert "raw.csv" in err and "gz" in err and not (dst / "raw.csv").exists()
    assert main(["apply", str(bad), str(solved["camp"]), "--out", str(dst)]) == 2
    assert "bad.json" in capsys.readouterr().err
    assert main(["apply", str(solved["result"]), str(solved["camp"]),
                 "--out", str(solved["camp"])]) == 2
    assert "input campaign" in capsys.readouterr().err


def _with_thermal(result: Path, tmp: Path) -> Path:
    """The result with a thermal section (solver.thermal's layout): gyro x scale 2 ppm/degC,
    accel z bias 10 ug/degC, gyro y bias not determined (null), the rest 0; T0 = 25 degC."""
    doc = json.loads(result.read_text())
    k1 = {n: {"value": 0.0, "sigma": 0.01, "unit": "u/degC", "determined": True}
          for n in PARAM_NAMES}
    k1["gyro.scale.x"]["value"] = 2.0
    k1["accel.bias.z"]["value"] = 10.0
    k1["gyro.bias.y"] = {"value": None, "sigma": None, "unit": "(deg/h)/degC",
                         "determined": False}
    doc["thermal"] = {"order": 1, "reference_temp_c": 25.0, "model": "k(T) = k0 + k1 (T - T0)",
                      "coefficients": {"k1": k1}}
    out = tmp / "thermal_result.json"
    out.write_text(json.dumps(doc))
    return out


def test_apply_with_temperature_coefficients(solved, tmp_path: Path) -> None:
    """Each sample at k(T_j) of its own temperature, checked row by row against
    Calibration.apply of the parameters at that temperature; without temp_c, at T0."""
    from solver.units import PPM, UG

    res = _with_thermal(solved["result"], tmp_path)
    cal = read_result(solved["result"]).calibration
    ds0 = solved["sim"].campaign.datasets[3]
    temp = np.linspace(15.0, 35.0, ds0.n)
    ds = Dataset(ds0.name, ds0.plate, ds0.sample_kind, ds0.rate_hz, ds0.gyro, ds0.accel, temp)
    g, a = _apply_csv(res, ds, tmp_path / "t")
    for j in range(0, ds.n, 97):
        v = cal.vector.copy()
        v[PARAM_NAMES.index("gyro.scale.x")] += 2.0 * PPM * (temp[j] - 25.0)
        v[PARAM_NAMES.index("accel.bias.z")] += 10.0 * UG * (temp[j] - 25.0)
        gj, aj = Calibration(v).apply(ds.gyro[j:j + 1], ds.accel[j:j + 1], ds.sample_kind, ds.dt)
        np.testing.assert_allclose(g[j], gj[0], rtol=1e-13, atol=1e-17)
        np.testing.assert_allclose(a[j], aj[0], rtol=1e-13, atol=1e-15)
    # the coefficients do act (10 ug/degC x 10 degC on accel z at the ends)
    g0, a0 = cal.apply(ds.gyro, ds.accel, ds.sample_kind, ds.dt)
    h = ds.dt if ds.sample_kind == "increment" else 1.0
    assert abs(a[-1, 2] - a0[-1, 2]) == pytest.approx(100.0 * UG * h, rel=1e-6)
    # without temp_c the dataset is compensated at T0 (k0), and applied.json says so
    camp = tmp_path / "camp"
    out = tmp_path / "applied"
    write_campaign(camp, solved["sim"].campaign)
    assert main(["apply", str(res), str(camp), "--out", str(out)]) == 0
    note = json.loads((out / "applied.json").read_text())["thermal"]
    assert note["not_applied"] == ["gyro.bias.y.k1"] and len(note["at_reference_temperature"]) \
        == len(solved["sim"].campaign.datasets)
    d1 = read_campaign(out).datasets[0]
    d0 = solved["sim"].campaign.datasets[0]
    np.testing.assert_allclose(d1.gyro, cal.apply(d0.gyro, d0.accel, d0.sample_kind, d0.dt)[0],
                               rtol=1e-15, atol=1e-18)
    # the export carries the coefficients and says how they apply
    comp = json.loads(_export(res, "json", tmp_path).read_text())
    assert comp["thermal"]["coefficients"]["k1"]["gyro.scale.x"]["value"] == 2.0
    assert "k0 (at T0)" in comp["equation"]["thermal"]
