"""Predicted precision of plans and the plan designer: a designed plan, simulated and solved,
reaches the predicted sigma (within 10 %) and the truth (within 4 sigma)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchd.cli import main
from solver.estimator import solve
from solver.io.plan import builtin_plan
from solver.io.result import cal_dict_to_vector
from solver.model import HUMAN_UNIT, PARAM_NAMES
from solver.plan_check import check_plan
from solver.plan_design import design
from solver.plan_predict import parse_spec, predict
from solver.plates import PLATES
from solver.simulator import simulate_campaign

NAV_SPEC = {"gyro.bias": 0.01, "accel.bias": 5, "gyro.scale": 1, "accel.scale": 5,
            "misalignment": 2}


def test_spec_keys_names_groups_and_overrides() -> None:
    s = parse_spec({"misalignment": 2, "gyro.misalignment.xy": 1.5, "gyro.bias": 0.01,
                    "accel": 50})
    lim = dict(zip(PARAM_NAMES, s.limits, strict=True))
    assert lim["gyro.misalignment.xy"] == 1.5 and lim["gyro.misalignment.zx"] == 2
    assert lim["accel.misalignment.yz"] == 2  # "misalignment" is more specific than "accel"
    assert lim["accel.bias.z"] == 50 and lim["gyro.bias.y"] == 0.01
    assert np.isnan(lim["gyro.scale.x"]) and np.isnan(lim["gyro.quadratic.z"])
    with pytest.raises(ValueError, match=r"spec\.gyro\.bais: not a parameter name or group"):
        parse_spec({"gyro.bais": 1})
    with pytest.raises(ValueError, match=r"spec\.gyro\.bias: expected a 1-sigma limit > 0"):
        parse_spec({"gyro.bias": 0})


def test_standard_plan_prediction_and_the_single_plate_trap() -> None:
    std = predict(builtin_plan("standard"), spec=parse_spec(NAV_SPEC))
    bias = std.sigma_human[[3, 8, 13]]
    assert np.all((bias > 0.021) & (bias < 0.024)), bias  # the 0.022 deg/h of the docs
    assert std.bench_time_s == 1680.0 and std.meets_spec is False
    assert std.worst[0].startswith("gyro.bias") and 2.1 < std.worst[1] < 2.4
    # Rate independence (white noise): 10 Hz and 25 Hz agree to 1e-4.
    fine = predict(builtin_plan("standard"), rate_hz=25.0)
    assert np.max(np.abs(fine.sigma / std.sigma - 1.0)) < 1e-4
    trap = predict(builtin_plan("single-plate"))
    assert any("plate vertical" in w for w in trap.warnings)
    assert np.nanmax(trap.sigma_human[[1, 2, 5, 7, 10, 11]]) > 20.0  # misalignments, arcsec


def test_designed_plan_simulated_and_solved_meets_its_prediction() -> None:
    spec = parse_spec({"gyro.bias": 0.05, "accel.bias": 15, "gyro.scale": 4,
                       "accel.scale": 15, "misalignment": 5})
    d = design(PLATES, spec, rests=(8.0, 60.0))
    assert d.met and d.prediction.meets_spec and d.prediction.worst[1] <= 1.0
    assert not [f for f in check_plan(d.plan) if f.severity == "error"]
    assert d.plan.bench_time_s < 1680.0  # a loose spec needs less than the standard plan
    pred = d.prediction.sigma
    assert np.all(np.isfinite(pred))
    sim = simulate_campaign(plan=d.plan, seed=3, rate_hz=10.0)
    res = solve(sim.campaign)
    assert res.converged
    achieved = np.asarray(res.sigma, dtype=float)
    rel = np.abs(achieved / pred - 1.0)
    assert rel.max() < 0.10, dict(zip(PARAM_NAMES, rel.round(3), strict=True))
    z = (res.calibration.vector - sim.truth.vector) / achieved
    assert np.abs(z).max() < 4.0, dict(zip(PARAM_NAMES, z.round(2), strict=True))
    # The spec holds for what was achieved, too (sigma within 10 % of a ratio <= 1).
    ok = spec.specified
    assert np.all(achieved[ok] / HUMAN_UNIT[ok] <= 1.1 * spec.limits[ok])


def test_cli_predict_and_design_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_file = tmp_path / "spec.json"
    spec_file.write_text(json.dumps(NAV_SPEC))
    assert main(["plan", "predict", "standard", "--spec", str(spec_file), "--json"]) == 3
    doc = json.loads(capsys.readouterr().out)
    assert list(doc)[:4] == ["bench_time_s", "sigma", "meets_spec", "worst"]
    assert doc["bench_time_s"] == 1680.0 and doc["meets_spec"] is False
    assert doc["worst"]["parameter"].startswith("gyro.bias") and doc["worst"]["ratio"] > 2
    sig = cal_dict_to_vector(doc["sigma"], "sigma")  # a CAL in SI
    assert 0.021 < sig[3] / HUMAN_UNIT[3] < 0.024
    assert main(["plan", "predict", "standard", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["meets_spec"] is None and doc["worst"] is None
    # Design: poses as campaign.json's plates, a budget too short for the spec.
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({n: {"roll_deg": p.roll_deg, "pitch_deg": p.pitch_deg,
                                     "yaw_deg": p.yaw_deg} for n, p in PLATES.items()}))
    out = tmp_path / "designed.json"
    rc = main(["plan", "design", "--poses", str(poses), "--spec", str(spec_file),
               "--budget-min", "30", "--rate", "5", "--gravity-sigma-mgal", "0.1", "--out",
               str(out), "--json"])
    captured = capsys.readouterr()
    assert rc == 3, captured.err
    doc = json.loads(captured.out)
    assert doc["meets_spec"] is False and doc["bench_time_s"] <= 1800.0
    assert doc["worst"]["ratio"] > 1.0
    assert any(a.startswith("more time: these poses reach the spec in") for a in doc["advice"])
    assert any(a.startswith("a faster motion") for a in doc["advice"])
    assert out.exists()  # the best plan within the budget is still written
    assert main(["plan", "check", str(out)]) == 0
    capsys.readouterr()
    # It predicts as the designer said.
    assert main(["plan", "predict", str(out), "--rate", "5", "--spec", str(spec_file),
                 "--gravity-sigma-mgal", "0.1", "--json"]) == 3
    again = json.loads(capsys.readouterr().out)
    assert again["worst"]["ratio"] == pytest.approx(doc["worst"]["ratio"], rel=1e-6)
    # Bad input: one line naming the file and field, nothing written.
    bad = tmp_path / "bad-spec.json"
    bad.write_text(json.dumps({"gyro.bias": -1}))
    assert main(["plan", "design", "--poses", str(poses), "--spec", str(bad), "--out",
                 str(tmp_path / "x.json")]) == 2
    assert "bad-spec.json.gyro.bias: expected a 1-sigma limit > 0" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


def test_unsurveyed_gravity_puts_a_floor_under_accel_scale() -> None:
    """Normal gravity (5 mGal assumed, as the solver does) is a common accel scale error of
    ~5.1 ppm that no plan reduces: a 4 ppm spec is out of reach, and the designer says why."""
    spec = parse_spec({"accel.scale": 4.0})
    d = design(PLATES, spec, rests=(8.0,))
    assert not d.met and d.needed_s is None
    assert d.prediction.worst[0].startswith("accel.scale") and d.prediction.worst[1] > 1.2
    assert any("more time does not help" in a and "5 mGal" in a for a in d.advice)
    assert any(a.startswith("survey gravity") and "meet it in" in a for a in d.advice)
    assert any("survey gravity at the bench" in w for w in d.prediction.warnings)
    surveyed = design(PLATES, spec, rests=(8.0,), gravity_sigma=1e-6)  # 0.1 mGal
    assert surveyed.met and surveyed.prediction.worst[1] <= 1.0
