"""`benchd noise`: the benchd-noise/1 contract, the Kalibr YAML and bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from benchd.cli import main
from solver.units import DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

RATE = 100.0
ARW = 2e-4  # rad/sqrt(s)
VRW = 1e-3  # m/s/sqrt(s)

GYRO_KEYS = {"arw_deg_per_sqrt_h", "bias_instability_deg_per_h",
             "rate_random_walk_deg_per_h_per_sqrt_h"}
ACCEL_KEYS = {"vrw_m_per_s_per_sqrt_h", "bias_instability_ug",
              "random_walk_m_per_s2_per_sqrt_s"}


def _write_csv(path, n=40_000, sample_kind="rate", temp=False, seed=0):
    rng = np.random.default_rng(seed)
    h = 1.0 / RATE
    g = ARW / np.sqrt(h) * rng.standard_normal((n, 3)) + [1e-5, -2e-5, 6e-5]
    a = VRW / np.sqrt(h) * rng.standard_normal((n, 3)) + [0.01, -0.02, -9.80]
    j = np.arange(n)
    t = (j + 1) * h if sample_kind == "increment" else j * h
    if sample_kind == "increment":
        g, a = g * h, a * h
    cols = [t, g, a] + ([np.full(n, 21.5)] if temp else [])
    header = "t,gx,gy,gz,ax,ay,az" + (",temp_c" if temp else "")
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="",
               fmt="%.12g")
    return path


def _run(*argv):
    return main(["noise", *map(str, argv), "--quiet"])


@pytest.mark.parametrize("sample_kind,temp", [("rate", False), ("increment", True)])
def test_report_follows_the_contract(tmp_path, capsys, sample_kind, temp):
    csv = _write_csv(tmp_path / "static.csv", sample_kind=sample_kind, temp=temp)
    out = tmp_path / "report.json"
    assert _run(csv, "--out", out) == 0
    doc = json.loads(out.read_text())
    assert doc["format"] == "benchd-noise/1"
    assert doc["sample_kind"] == sample_kind and doc["sample_rate_hz"] == pytest.approx(RATE)
    assert GYRO_KEYS <= set(doc["gyro"]) and ACCEL_KEYS <= set(doc["accel"])
    assert (GYRO_KEYS | ACCEL_KEYS) <= set(doc["intervals"])
    for key in GYRO_KEYS | ACCEL_KEYS:
        sensor = "gyro" if key in GYRO_KEYS else "accel"
        assert len(doc[sensor][key]) == 3 and len(doc["intervals"][key]) == 3
        for v, iv in zip(doc[sensor][key], doc["intervals"][key], strict=True):
            assert (v is None) == (iv is None)
            if v is not None:
                assert iv[0] <= v <= iv[1]
    arw = np.array(doc["gyro"]["arw_deg_per_sqrt_h"]) * DEG_PER_SQRT_H
    vrw = np.array(doc["accel"]["vrw_m_per_s_per_sqrt_h"]) * M_PER_S_PER_SQRT_H
    np.testing.assert_allclose(arw, ARW, rtol=0.02)
    np.testing.assert_allclose(vrw, VRW, rtol=0.02)
    for k in ("arw_deg_per_sqrt_h",):
        for (lo, hi) in doc["intervals"][k]:
            assert lo <= ARW / DEG_PER_SQRT_H <= hi or abs(lo / (ARW / DEG_PER_SQRT_H) - 1) < 0.02
    tau = doc["allan"]["tau_s"]
    assert tau[0] == pytest.approx(1.0 / RATE) and all(b == 2 * a for a, b in
                                                       zip(tau, tau[1:], strict=False))
    for s in ("gyro", "accel"):
        assert len(doc["allan"][s]) == 3 and all(len(c) == len(tau) for c in doc["allan"][s])
    # white noise only, 400 s: the long terms are null, each with a warning
    assert doc["gyro"]["rate_random_walk_deg_per_h_per_sqrt_h"] == [None, None, None]
    assert doc["gyro"]["bias_instability_deg_per_h"] == [None, None, None]
    for ax in "xyz":
        assert any(w.startswith(f"gyro {ax}: rate random walk not resolved")
                   for w in doc["warnings"])
    # the removed mean is the static bias plus gravity
    assert doc["removed_mean"]["accel_m_per_s2"][2] == pytest.approx(-9.80, abs=1e-3)
    # Kalibr YAML beside the report
    yml = (tmp_path / "report.yaml").read_text()
    values = {}
    for line in yml.splitlines():
        if line and not line.startswith("#"):
            k, v = line.split("#")[0].split(":")
            values[k.strip()] = float(v)
    assert set(values) == {"gyroscope_noise_density", "gyroscope_random_walk",
                           "accelerometer_noise_density", "accelerometer_random_walk",
                           "update_rate"}
    assert values["gyroscope_noise_density"] == pytest.approx(max(arw), rel=1e-6)
    assert values["accelerometer_noise_density"] == pytest.approx(max(vrw), rel=1e-6)
    assert values["update_rate"] == RATE
    assert 0 < values["gyroscope_random_walk"] < math.inf
    assert "upper bound" in yml
    assert "arw_deg_per_sqrt_h" in capsys.readouterr().out


def test_campaign_directory_and_dataset_choice(tmp_path):
    from solver.model import Calibration

    csv = _write_csv(tmp_path / "one.csv", n=3_000)
    d = tmp_path / "camp"
    d.mkdir()
    (d / "static.csv").write_bytes(csv.read_bytes())
    (d / "other.csv").write_bytes(csv.read_bytes())
    doc = {
        "format": "benchd-campaign/1", "imu": {"serial": "S1", "model": "sim"},
        "site": {"latitude_deg": 45.0, "longitude_deg": 5.0, "height_m": 200.0},
        "sample_kind": "rate", "sample_rate_hz": RATE,
        "plates": {"level": {"roll_deg": 0.0, "pitch_deg": 0.0, "yaw_deg": 0.0}},
        "noise": {"arw_deg_per_sqrt_h": 0.01, "vrw_m_per_s_per_sqrt_h": 0.05,
                  "plate_repeatability_arcsec": 1.0},
        "initial_calibration": Calibration.nominal().to_dict(),
        "datasets": [{"file": "static.csv", "plate": "level"},
                     {"file": "other.csv", "plate": "level"}],
    }
    (d / "campaign.json").write_text(json.dumps(doc))
    out = tmp_path / "r.json"
    assert _run(d, "--out", out) == 2  # two datasets: must name one
    assert not out.exists()
    assert _run(d, "--dataset", "static.csv", "--out", out) == 0
    rep = json.loads(out.read_text())
    assert rep["source"].endswith("static.csv")
    assert not any("local gravity" in w for w in rep["warnings"])  # |mean| = 9.80 ~ g
    # the site's gravity checks the accel mean: a record 2 % off g is not static
    (d / "static.csv").write_text((d / "static.csv").read_text().replace(",-9.8", ",-9.6"))
    assert _run(d, "--dataset", "static.csv", "--out", out) == 0
    assert any("local gravity" in w for w in json.loads(out.read_text())["warnings"])


@pytest.mark.parametrize("mutate,match", [
    (lambda L: [L[0].replace("gz", "gq")] + L[1:], "line 1: header"),
    (lambda L: L[:500] + L[520:], "off the uniform grid"),
    (lambda L: L[:10] + ["0.1,1,2,3,4,5,nan\n"] + L[11:], "not finite"),
    (lambda L: L[:10] + ["0.1,1,2,3\n"] + L[11:], "values"),
])
def test_bad_input_names_the_line_and_writes_nothing(tmp_path, capsys, mutate, match):
    csv = _write_csv(tmp_path / "s.csv", n=2_000)
    lines = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join(mutate(lines)))
    out = tmp_path / "r.json"
    assert _run(csv, "--out", out) == 2
    err = capsys.readouterr().err
    assert match in err and "s.csv" in err
    assert not out.exists() and not (tmp_path / "r.yaml").exists()


def test_rate_option_must_agree_with_time(tmp_path, capsys):
    csv = _write_csv(tmp_path / "s.csv", n=2_000)
    assert _run(csv, "--rate", "200", "--out", tmp_path / "r.json") == 2
    assert "uniform grid" in capsys.readouterr().err


def test_noise_model_from_a_report(tmp_path):
    from solver.noise import noise_model_from_report

    csv = _write_csv(tmp_path / "s.csv", n=20_000)
    out = tmp_path / "r.json"
    assert _run(csv, "--out", out) == 0
    doc = json.loads(out.read_text())
    nm = noise_model_from_report(doc, 1.0)
    assert nm.arw == pytest.approx(max(doc["gyro"]["arw_deg_per_sqrt_h"]) * DEG_PER_SQRT_H)
    assert nm.vrw == pytest.approx(max(doc["accel"]["vrw_m_per_s_per_sqrt_h"])
                                   * M_PER_S_PER_SQRT_H)
    np.testing.assert_allclose([nm.arw, nm.vrw], [ARW, VRW], rtol=0.03)
    doc["gyro"]["arw_deg_per_sqrt_h"][1] = None
    with pytest.raises(ValueError, match=r"gyro.arw_deg_per_sqrt_h: not resolved on axis y"):
        noise_model_from_report(doc, 1.0)
    with pytest.raises(ValueError, match="benchd-noise/1"):
        noise_model_from_report({"format": "x"}, 1.0)
