"""`benchd simulate` / `benchd solve` end to end through the installed console script,
plus the result-file round trip and the report table."""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import benchd

from solver.cli.simulate import read_truth
from solver.io.campaign import read_campaign
from solver.io.result import (
    RESULT_FORMAT,
    human,
    read_result,
    result_to_dict,
    write_result,
)
from solver.io.tables import format_table, truth_z
from solver.model import HUMAN_UNIT, PARAM_NAMES, Calibration

CONTRACT_KEYS = {"format", "calibration", "sigma", "chi2_dof", "iterations", "converged",
                 "unobservable", "residuals", "history"}


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sim") / "camp"
    p = benchd("simulate", "--out", str(root), "--seed", "7")
    assert p.returncode == 0, p.stderr
    return root


@pytest.fixture(scope="module")
def solved(simulated: Path) -> tuple[Path, subprocess.CompletedProcess[str]]:
    out = simulated.parent / "result.json"
    p = benchd("solve", str(simulated), "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out, p


def test_simulate_writes_campaign_and_truth(simulated: Path) -> None:
    camp = read_campaign(simulated)
    assert len(camp.datasets) >= 20 and len(camp.plates) == 3
    assert camp.sample_kind == "rate" and camp.sample_rate_hz == 100.0
    truth = read_truth(simulated / "truth.json")
    assert not np.array_equal(truth.vector, camp.initial_calibration.vector)


def test_solve_result_contract_and_truth(simulated: Path, solved) -> None:
    out, proc = solved
    doc = json.loads(out.read_text())
    assert CONTRACT_KEYS <= set(doc)
    assert doc["format"] == RESULT_FORMAT
    assert doc["converged"] is True and doc["iterations"] >= 1
    assert doc["unobservable"] == []
    assert 0.5 < doc["chi2_dof"] < 2.0
    n = len(read_campaign(simulated).datasets)
    for key in ("before", "after"):
        rs = doc["residuals"][key]
        assert len(rs) == n
        assert set(rs[0]) == {"file", "attitude_arcsec", "velocity_m_s"}
        assert len(rs[0]["attitude_arcsec"]) == 3 and len(rs[0]["velocity_m_s"]) == 3
    assert doc["history"]["names"] == list(PARAM_NAMES)
    assert len(doc["history"]["values"]) == doc["iterations"] + 1
    assert [e["file"] for e in doc["inputs"]][0] == "campaign.json"
    assert all(len(e["sha256"]) == 64 for e in doc["inputs"])
    # The truth lies within a few sigma of the estimate for every parameter.
    res = read_result(out)
    truth = read_truth(simulated / "truth.json")
    z = truth_z(res, truth)
    assert np.all(np.isfinite(z))
    assert np.max(np.abs(z)) < 4.5, dict(zip(PARAM_NAMES, np.round(z, 2), strict=True))
    # Calibration improved the end residuals by a large factor.
    v0 = np.array([r["velocity_m_s"] for r in doc["residuals"]["before"]])
    v1 = np.array([r["velocity_m_s"] for r in doc["residuals"]["after"]])
    assert np.sqrt(np.mean(v1**2)) < 0.2 * np.sqrt(np.mean(v0**2))
    # The table went to stdout, progress to stderr.
    assert "gyro.scale.x" in proc.stdout and "chi2/dof" in proc.stdout
    assert "iteration" in proc.stderr


def test_result_file_round_trip(simulated: Path, solved, tmp_path: Path) -> None:
    out, _ = solved
    res = read_result(out)
    doc = json.loads(out.read_text())
    again = tmp_path / "again.json"
    write_result(again, res)
    doc2 = json.loads(again.read_text())
    for key in ("calibration", "sigma", "chi2_dof", "iterations", "converged", "residuals",
                "history", "initial_calibration", "parameters", "covariance"):
        assert doc2[key] == doc[key], key
    # Human-unit parameter rows agree with the SI sigma.
    sig = np.array([p["sigma"] for p in doc["parameters"]])
    assert np.allclose(sig * HUMAN_UNIT, res.sigma, rtol=1e-12)
    assert format_table(res) == format_table(read_result(again))


@pytest.mark.parametrize("sample_kind", ["rate", "increment"])
def test_truth_as_initial_closes_before(tmp_path: Path, sample_kind: str) -> None:
    """A campaign whose initial calibration is the truth: residuals before are within the
    closure bar (1e-3 arcsec, 1e-3 mm/s) on noise-free data."""
    from solver.io.campaign import write_campaign
    from solver.simulator import simulate_campaign

    truth = simulate_campaign(seed=2, noise=None).truth
    sim2 = simulate_campaign(seed=2, noise=None, truth=truth, initial=truth,
                             sample_kind=sample_kind)
    root = write_campaign(tmp_path / "c", sim2.campaign)
    out = tmp_path / "r.json"
    p = benchd("solve", str(root), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    att = np.array([r["attitude_arcsec"] for r in doc["residuals"]["before"]])
    vel = np.array([r["velocity_m_s"] for r in doc["residuals"]["before"]])
    assert np.max(np.abs(att)) <= 1e-3 and np.max(np.abs(vel)) <= 1e-6


def test_simulate_truth_option_round_trips(tmp_path: Path) -> None:
    truth = Calibration.nominal() + np.linspace(-1, 1, 30) * HUMAN_UNIT * 40
    tfile = tmp_path / "t.json"
    tfile.write_text(json.dumps(truth.to_dict()))
    root = tmp_path / "c"
    p = benchd("simulate", "--out", str(root), "--truth", str(tfile), "--kind", "increment",
               "--noise", "none")
    assert p.returncode == 0, p.stderr
    assert np.array_equal(read_truth(root / "truth.json").vector, truth.vector)
    assert read_campaign(root).sample_kind == "increment"
    # Noise-free increments through the files: the truth is recovered to far below 1e-3
    # human units (ppm, arcsec, deg/h, ug, mm), i.e. the files lose nothing.
    out = tmp_path / "r.json"
    p = benchd("solve", str(root), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    err = human(read_result(out).calibration.vector) - human(truth.vector)
    assert np.max(np.abs(err)) < 1e-3, dict(zip(PARAM_NAMES, err, strict=True))


# --- bad input: exit 2, one line naming the file/field, nothing written -------------------
def test_solve_bad_campaign_exit_2_no_output(simulated: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(simulated, bad)
    lines = (bad / "ds03.csv").read_text().splitlines()
    cells = lines[42].split(",")
    cells[2] = "nan"
    lines[42] = ",".join(cells)
    (bad / "ds03.csv").write_text("\n".join(lines) + "\n")
    out = tmp_path / "r.json"
    p = benchd("solve", str(bad), "--out", str(out))
    assert p.returncode == 2
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and "ds03.csv line 43 column gy" in err[0], p.stderr
    assert not out.exists() and list(tmp_path.glob(".r.json*")) == []


def test_solve_bad_format_tag_and_missing_dir(simulated: Path, tmp_path: Path) -> None:
    bad = tmp_path / "bad"
    shutil.copytree(simulated, bad)
    doc = json.loads((bad / "campaign.json").read_text())
    doc["format"] = "something-else/1"
    (bad / "campaign.json").write_text(json.dumps(doc))
    out = tmp_path / "r.json"
    p = benchd("solve", str(bad), "--out", str(out))
    assert p.returncode == 2 and "campaign.json.format" in p.stderr
    p = benchd("solve", str(tmp_path / "none"), "--out", str(out))
    assert p.returncode == 2 and "no such directory" in p.stderr
    p = benchd("solve", str(simulated), "--out", str(tmp_path / "no" / "r.json"))
    assert p.returncode == 2 and "does not exist" in p.stderr
    assert list(tmp_path.iterdir()) == [bad]


def test_simulate_bad_input_exit_2(tmp_path: Path) -> None:
    p = benchd("simulate", "--out", str(tmp_path / "c"), "--plan", "nonsense")
    assert p.returncode == 2 and "nonsense" in p.stderr
    tfile = tmp_path / "t.json"
    tfile.write_text('{"gyro": {}}')
    p = benchd("simulate", "--out", str(tmp_path / "c"), "--truth", str(tfile))
    assert p.returncode == 2 and "t.json" in p.stderr and "gyro" in p.stderr
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("keep")
    p = benchd("simulate", "--out", str(tmp_path / "full"))
    assert p.returncode == 2 and "not an empty directory" in p.stderr
    assert sorted(q.name for q in tmp_path.iterdir()) == ["full", "t.json"]


def test_result_to_dict_writes_null_for_non_finite(simulated: Path, solved) -> None:
    from dataclasses import replace

    out, _ = solved
    res = read_result(out)
    doc = result_to_dict(replace(res, chi2_dof=float("nan")))
    assert doc["chi2_dof"] is None
    json.dumps(doc, allow_nan=False)
    assert np.isnan(read_result_doc(doc).chi2_dof)


def read_result_doc(doc: dict):
    from solver.io.result import result_from_dict

    return result_from_dict(doc)


def test_table_rows_match_result_parameters(solved) -> None:
    out, proc = solved
    doc = json.loads(out.read_text())
    rows = {line.split()[0]: line for line in proc.stdout.splitlines()
            if line.split() and line.split()[0] in PARAM_NAMES}
    assert len(rows) == 30
    for p in doc["parameters"]:
        cells = rows[p["name"]].rsplit(None, 4)[1:]  # initial, estimate, correction, sigma
        shown = [float(c) for c in cells]
        decimals = len(cells[3].split(".")[1]) if "." in cells[3] else 0
        for value, key in zip(shown, ("initial", "estimate", "correction", "sigma"), strict=True):
            assert abs(value - p[key]) <= 0.51 * 10.0**-decimals + 1e-12, (p["name"], key)
        assert p["sigma"] > 0.0


def test_velocity_only_flag_reaches_the_result(simulated: Path, tmp_path: Path) -> None:
    out = tmp_path / "vo.json"
    p = benchd("solve", str(simulated), "--out", str(out), "--velocity-only", "--quiet")
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["velocity_only"] is True and doc["mode"] == "gauss-newton"
    assert "velocity only" in p.stdout
    truth = read_truth(simulated / "truth.json")
    assert np.max(np.abs(truth_z(read_result(out), truth))) < 4.5


def test_run_demo_prints_table_and_truth_comparison() -> None:
    p = benchd("run-demo", "--seed", "1")
    assert p.returncode == 0, p.stderr
    assert "gyro.quadratic.z" in p.stdout and "chi2/dof" in p.stdout
    line = next(x for x in p.stdout.splitlines() if x.startswith("z = (estimate - truth)"))
    mean_z2 = float(line.split("mean z^2 ")[1].split(",")[0])
    max_z = float(line.split("max |z| ")[1].split(",")[0])
    assert 0.2 < mean_z2 < 3.0 and max_z < 4.5


def test_single_plate_warnings_reach_table_and_file(tmp_path: Path) -> None:
    root, out = tmp_path / "c", tmp_path / "r.json"
    assert benchd("simulate", "--out", str(root), "--plan", "single-plate").returncode == 0
    p = benchd("solve", str(root), "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    doc = json.loads(out.read_text())
    assert doc["unobservable"] and any("vertical" in s for s in doc["unobservable"])
    assert "observability warnings:" in p.stdout
    for s in doc["unobservable"]:
        assert s in p.stdout


def test_progress_lines_are_throttled() -> None:
    import io

    from solver.cli.solve import ProgressLine

    buf = io.StringIO()
    prog = ProgressLine(buf, interval=3600.0)
    for it in (1, 2):
        for d in range(1, 31):
            prog(((it - 1) * 30 + d) / 90, f"iteration {it}: dataset {d}/30")
    prog(1.0, "final residuals: dataset 30/30")
    lines = buf.getvalue().splitlines()
    assert [ln.split("] ")[1] for ln in lines] == [
        "iteration 1: dataset 1/30", "iteration 2: dataset 1/30",
        "final residuals: dataset 30/30"]
    assert lines[-1].startswith("[100.0%]")
