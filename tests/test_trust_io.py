"""Issue 10 at the edges: campaign fields, result trust fields, `benchd solve` verdict and
exit code 3, and the plate-offset sensitivity behind the nuisance parameters."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
from helpers.cli import BENCHD

from solver.campaign import NoiseModel
from solver.io.campaign import CampaignError, read_campaign, write_campaign
from solver.io.plan import get_plan
from solver.io.result import read_result
from solver.io.tables import format_table
from solver.plates import Plate
from solver.rotation import log_so3
from solver.sensitivity import linearize
from solver.simulator import DEFAULT_SITE, default_truth, simulate_campaign, simulate_dataset
from solver.strapdown import navigate, prepare
from solver.units import ARCSEC


def test_plate_offset_sensitivity_matches_the_navigation():
    """A pose surveyed 20" off: the end errors navigated from the declared pose equal the
    linear model's plate sensitivity times the offset (the nuisance columns' basis)."""
    dp = get_plan("standard")[13]  # a side-pose dataset
    truth = default_truth(np.random.default_rng(3))
    off = np.array([20.0, -15.0, 10.0])
    p = dp.plate
    true_plate = Plate(p.name, p.roll_deg + off[0] / 3600, p.pitch_deg + off[1] / 3600,
                       p.yaw_deg + off[2] / 3600)
    ds, _ = simulate_dataset("d.csv", p, dp.motion, DEFAULT_SITE, truth, "rate", 50.0, None,
                             np.random.default_rng(0), true_plate=true_plate)
    prep = prepare(ds, DEFAULT_SITE)
    nav = navigate(ds, truth, p.C_nb, DEFAULT_SITE, prepared=prep)
    e = np.r_[log_so3(nav.C_end @ p.C_nb.T), nav.v_end]
    lin = linearize(prep, truth, nav, None)
    pred = lin.plate @ p.euler_to_rotvec() @ (off * ARCSEC)
    assert np.linalg.norm(e[3:]) > 1e-3  # the offset really tilts gravity: mm/s
    np.testing.assert_allclose(e, pred, atol=2e-3 * np.abs(pred).max())


def test_relock_repeatability_adds_independent_lock_errors_to_the_covariance():
    dp = get_plan("standard")[0]
    truth = default_truth(np.random.default_rng(3))
    ds, _ = simulate_dataset("d.csv", dp.plate, dp.motion, DEFAULT_SITE, truth, "rate", 20.0,
                             None, np.random.default_rng(0))
    prep = prepare(ds, DEFAULT_SITE)
    nav = navigate(ds, truth, dp.plate.C_nb, DEFAULT_SITE, prepared=prep)
    base = NoiseModel(1e-5, 1e-4, 0.0)
    c0 = linearize(prep, truth, nav, base).covariance
    r = 3.0 * ARCSEC
    c1 = linearize(prep, truth, nav, NoiseModel(base.arw, base.vrw, 0.0, r)).covariance
    # Start and end lock each add r^2 per axis to the end attitude (E1(T) ~ I) ...
    np.testing.assert_allclose(np.diag(c1 - c0)[:3], 2 * r * r, rtol=1e-3)
    # ... and the start-lock tilt adds g^2 r^2 T^2 to the horizontal velocity.
    T, g = ds.duration, DEFAULT_SITE.gravity
    np.testing.assert_allclose(np.diag(c1 - c0)[3:5], (g * r * T) ** 2, rtol=0.05)


def test_campaign_trust_fields_round_trip_and_bad_values_are_named(tmp_path: Path):
    sc = simulate_campaign(seed=1, rate_hz=20.0, max_datasets=2,
                           plate_sigma_arcsec={"level": [5.0, 5.0, 30.0]})
    root = write_campaign(tmp_path / "c", sc.campaign)
    doc = json.loads((root / "campaign.json").read_text())
    doc["site"].update(gravity_m_s2=9.7951, gravity_sigma_mgal=0.02,
                       deflection_arcsec=[3.0, -4.0])
    doc["noise"]["relock_repeatability_arcsec"] = 2.0
    (root / "campaign.json").write_text(json.dumps(doc))
    c = read_campaign(root)
    assert c.site.gravity_m_s2 == 9.7951 and c.site.gravity_sigma_mgal == 0.02
    assert c.site.deflection_arcsec == (3.0, -4.0)
    np.testing.assert_allclose(c.site.g_n / 9.7951, [-3 * ARCSEC, 4 * ARCSEC, 1.0], atol=1e-12)
    assert c.plates["level"].sigma_arcsec == (5.0, 5.0, 30.0)
    assert abs(c.noise.relock_sigma - 2.0 * ARCSEC) < 1e-15
    again = write_campaign(tmp_path / "d", c)
    assert json.loads((again / "campaign.json").read_text())["site"] == doc["site"]
    for path, value, match in (
        (("site", "gravity_m_s2"), 98.1, r"site.gravity_m_s2: .*\[9.7, 9.9\]"),
        (("site", "deflection_arcsec"), [1.0], r"site.deflection_arcsec: expected a list of 2"),
        (("plates", "level", "sigma_arcsec"), [1, 0, 1], r"plates.level.sigma_arcsec: each"),
        (("noise", "relock_repeatability_arcsec"), -1, r"relock_repeatability_arcsec: must"),
    ):
        bad = json.loads(json.dumps(doc))
        node = bad
        for key in path[:-1]:
            node = node[key]
        node[path[-1]] = value
        (root / "campaign.json").write_text(json.dumps(bad))
        with pytest.raises(CampaignError, match=match):
            read_campaign(root)


def test_solve_exits_3_with_reasons_above_the_table(tmp_path: Path):
    sc = simulate_campaign(seed=11, rate_hz=20.0, end_lock_errors={5: ("x", 200.0)})
    root = write_campaign(tmp_path / "c", sc.campaign)
    out = tmp_path / "r.json"
    p = subprocess.run([str(BENCHD), "solve", str(root), "--out", str(out), "--quiet",
                        "--keep-outliers"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 3, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("verdict: SUSPECT")
    head = next(i for i, x in enumerate(lines) if x.startswith("parameter"))
    above = "\n".join(lines[:head])
    assert "ds06.csv" in above and "re-lock missed the plate" in above
    doc = json.loads(out.read_text())
    assert doc["quality"]["verdict"] == "suspect"
    assert [(o["file"], o["excluded"]) for o in doc["outliers"]] == [("ds06.csv", False)]
    assert doc["noise"]["used"] == "measured" and doc["gravity"]["source"] == "normal"
    assert all(x["determined"] for x in doc["parameters"])
    # The result file reads back into the same type and prints the same table.
    res = read_result(out)
    assert res.verdict == "suspect" and res.outliers[0].file == "ds06.csv"
    assert format_table(res) == p.stdout
    # Default: the outlier is excluded, the verdict is ok, exit 0.
    q = subprocess.run([str(BENCHD), "solve", str(root), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert q.returncode == 0, q.stdout
    assert json.loads(out.read_text())["outliers"][0]["excluded"] is True
