"""`benchd compare` and :mod:`solver.compare` (issue 13 item 4): each parameter's change
against the joint σ, changes beyond 3σ in words, undetermined parameters without a number."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from benchd.cli import main
from solver.compare import compare_parameters, compare_results, spoken
from solver.io.campaign import write_campaign
from solver.model import PARAM_NAMES
from solver.simulator import simulate_campaign
from solver.units import PPM


def _p(name: str, est: float, sigma: float | None, unit: str = "ppm",
       determined: bool = True) -> dict:
    return {"name": name, "unit": unit, "estimate": est, "sigma": sigma,
            "determined": determined}


def test_joint_sigma_and_words() -> None:
    a = [_p("gyro.scale.x", 100.0, 1.6), _p("gyro.bias.z", 0.05, 0.02, "deg/h")]
    b = [_p("gyro.scale.x", 112.0, 1.2), _p("gyro.bias.z", 0.06, 0.02, "deg/h")]
    c = compare_parameters(a, b, since="2026-03-02", until="2027-03-01")
    x, z = c.changes
    assert x.sigma_joint == pytest.approx(2.0) and x.z == pytest.approx(6.0)
    assert x.flagged and x.words == "gyro x scale moved +12 ppm (6.0σ) since 2026-03-02"
    assert z.change == pytest.approx(0.01) and z.z == pytest.approx(0.01 / math.hypot(.02, .02))
    assert not z.flagged and "within 3σ" in z.words
    assert [w.words for w in c.flagged] == [x.words]
    # the threshold is strict: exactly 3σ is not flagged, just above is
    at = compare_parameters([_p("a.b.c", 0.0, 1.0)], [_p("a.b.c", 3.0 * math.sqrt(2), 1.0)])
    assert not at.changes[0].flagged
    above = compare_parameters([_p("a.b.c", 0.0, 1.0)], [_p("a.b.c", 4.3, 1.0)])
    assert above.changes[0].flagged and "moved -" not in above.changes[0].words


def test_undetermined_and_missing_parameters_get_no_number() -> None:
    a = [_p("gyro.misalignment.xy", 10.0, None, "arcsec", determined=False),
         _p("gyro.scale.y", 5.0, 1.0)]
    b = [_p("gyro.misalignment.xy", 50.0, 2.0, "arcsec"), _p("gyro.scale.y", 5.0, 1.0),
         _p("gyro.scale_tc.x", 0.3, 0.1, "ppm/K")]
    c = compare_parameters(a, b, since="A0", until="B0")
    mis, sy, tc = c.changes
    assert mis.change is None and mis.z is None and not mis.flagged
    assert mis.words == ("gyro xy misalignment: not determined in the result of A0; "
                         "no change can be stated")
    assert "40" not in mis.words
    assert sy.change == 0.0 and not sy.flagged
    assert tc.change is None and "not in the result of A0" in tc.words
    assert spoken("accel.lever_arm.z") == "accel z lever arm"
    assert spoken("gyro.scale.x.k1") == "gyro x scale temperature coefficient k1"


def test_other_imu_refused() -> None:
    a = {"campaign": {"imu": {"serial": "A1"}}, "parameters": []}
    b = {"campaign": {"imu": {"serial": "B2"}}, "parameters": []}
    with pytest.raises(ValueError, match="different IMUs"):
        compare_results(a, b)


@pytest.fixture(scope="module")
def two_results(tmp_path_factory) -> tuple[Path, Path]:
    """One IMU calibrated twice; between the two its gyro x scale drifted by +15 ppm."""
    root = tmp_path_factory.mktemp("cmp")
    s1 = simulate_campaign("standard", seed=31, rate_hz=50.0)
    v = s1.truth.vector.copy()
    v[PARAM_NAMES.index("gyro.scale.x")] += 15 * PPM
    s2 = simulate_campaign("standard", seed=32, rate_hz=50.0, truth=type(s1.truth)(v))
    out = []
    for i, s in enumerate((s1, s2)):
        camp = root / f"c{i}"
        write_campaign(camp, s.campaign)
        r = root / f"r{i}.json"
        assert main(["solve", str(camp), "--out", str(r)]) == 0
        out.append(r)
    return out[0], out[1]


def test_compare_cli_flags_the_drift(two_results, tmp_path: Path, capsys) -> None:
    a, b = two_results
    capsys.readouterr()
    js = tmp_path / "cmp.json"
    assert main(["compare", str(a), str(b), "--since", "2026-03-02", "--json", str(js)]) == 0
    text = capsys.readouterr().out
    doc = json.loads(js.read_text())
    ch = {c["name"]: c for c in doc["changes"]}
    gx = ch["gyro.scale.x"]
    assert gx["flagged"] and 10 < gx["change"] < 20 and gx["z"] > 3
    assert gx["words"].startswith("gyro x scale moved +1") and "since 2026-03-02" in gx["words"]
    assert gx["words"] in text
    # the other 29 did not change: at most one false flag at 3σ (p = 0.0027 each)
    assert sum(c["flagged"] for c in doc["changes"]) <= 2
    assert len(doc["changes"]) == 30
    for c in doc["changes"]:
        assert np.isfinite(c["z"]) and c["sigma_joint"] > 0


def test_compare_cli_bad_input(two_results, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "nope.json"
    bad.write_text("{}")
    assert main(["compare", str(two_results[0]), str(bad)]) == 2
    assert "nope.json" in capsys.readouterr().err
