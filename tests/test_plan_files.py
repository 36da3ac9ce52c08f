"""Plan files (benchd-plan/1): built-in plans are files, round trips, errors naming the step
and field, protocol checks, `benchd plan list|show|check`, `benchd simulate --plan FILE` and the
campaign's `plan` field."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from benchd.cli import main
from benchd.protocol import ProtocolConfig
from solver.io.campaign import CampaignError, read_campaign
from solver.io.plan import (
    PLAN_NAMES,
    builtin_names,
    get_plan,
    loads_plan,
    plan_bytes,
    plan_to_dict,
    read_builtin,
    read_plan,
    write_plan,
)
from solver.plan_check import check_plan
from solver.plan_limits import PlanLimits
from solver.plan_steps import (
    CompoundStep,
    FlipStep,
    HoldStep,
    ManualStep,
    PlanError,
    RotateStep,
    SeaStep,
    TurnsStep,
)
from solver.plans import Plan, PlanDataset
from solver.plates import PLATES

PLAN_DIR = Path(__file__).resolve().parents[1] / "solver" / "plan_files"


def every_step_plan() -> Plan:
    return Plan("all-steps", "one of each step type", dict(PLATES), (
        PlanDataset("level/rotate", "level", (RotateStep("z", 90.0, 5.0), HoldStep(3.0),
                                              RotateStep("-z", 90.0, 5.0)), 12.0, 6.0),
        PlanDataset("side/turns", "side", (TurnsStep("y", 2, 10.0), TurnsStep("-y", 2, 10.0))),
        PlanDataset("nose/flip", "nose", (FlipStep("y", 6.0, 20.0),), 30.0),
        PlanDataset("level/compound", "level", (CompoundStep(("x", "y"), 5.0, 10.0, 90.0),)),
        PlanDataset("level/sea", "level", (SeaStep(30.0, scale=2.0, ramp_s=5.0),)),
        PlanDataset("side/by-hand", "side", (ManualStep("tilt it 30 deg by hand and back", 20.0),)),
    ))


def test_builtin_plans_are_canonical_files_that_round_trip() -> None:
    files = sorted(p.stem for p in PLAN_DIR.glob("*.json"))
    assert sorted(builtin_names()) == files == sorted(PLAN_NAMES)
    assert {"standard", "single-plate", "validation"} <= set(files)
    for name in files:
        text = (PLAN_DIR / f"{name}.json").read_bytes()
        plan = read_builtin(name)
        assert plan_bytes(plan) == text, f"{name}.json is not in canonical form"
        assert loads_plan(text) == plan
        assert json.loads(text) == plan_to_dict(plan)
    std = read_builtin("standard")
    assert len(std.datasets) == 30 and std.bench_time_s == 30 * 56.0
    assert [d.name for d in get_plan("standard")] == [d.name for d in std.datasets]


def test_every_step_type_round_trips_through_a_file(tmp_path: Path) -> None:
    plan = every_step_plan()
    path = write_plan(tmp_path / "p.json", plan)
    back = read_plan(path)
    assert back == plan
    assert plan_bytes(back) == path.read_bytes()
    # Optional fields may be left out; defaults come back.
    doc = json.loads(path.read_text())
    for d in doc["datasets"]:
        for s in d["steps"]:
            s.pop("angle_deg", None) if s["type"] in ("flip", "compound") else None
            s.pop("ramp_s", None)
    short = loads_plan(json.dumps(doc))
    assert short.datasets[2].steps[0] == FlipStep("y", 6.0, 20.0)
    assert short.datasets[4].steps[0] == SeaStep(30.0, scale=2.0)
    # Words and phases for the technician.
    d = plan.datasets
    assert d[1].words().startswith("2 turns about y in 10 s, 2 turns about -y in 10 s")
    assert "(motion ~20 s)" in d[1].words()
    assert [p.kind for p in d[2].phases()] == ["move", "hold", "move"]
    assert d[0].motion_s == 13.0 and d[0].duration_s == 31.0
    assert "by hand" in d[5].words() and not d[5].simulatable


def _valid_doc() -> dict:
    return plan_to_dict(every_step_plan())


def _mut(path: list, value) -> dict:  # noqa: ANN001
    doc = _valid_doc()
    obj = doc
    for k in path[:-1]:
        obj = obj[k]
    if value is KeyError:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value
    return doc


BAD = [
    (_mut(["format"], "benchd-plan/2"), r"\.format: expected 'benchd-plan/1'"),
    (_mut(["datasets"], []), r"\.datasets: expected a non-empty list"),
    (_mut(["datasets", 2, "steps", 0, "hold_s"], -4), r"datasets\[2\] \(nose/flip\)\.steps\[0\]"
     r"\.hold_s: must be a number > 0"),
    (_mut(["datasets", 0, "steps", 1, "duration_s"], KeyError), r"datasets\[0\] \(level/rotate\)"
     r"\.steps\[1\]\.duration_s: missing"),
    (_mut(["datasets", 1, "steps", 0, "type"], "spin"), r"datasets\[1\] \(side/turns\)\.steps\[0\]"
     r"\.type: expected one of \['rotate', 'turns', 'hold'"),
    (_mut(["datasets", 0, "steps", 0, "angel_deg"], 90), r"steps\[0\]: unknown field\(s\) "
     r"\['angel_deg'\]"),
    (_mut(["datasets", 0, "steps", 0, "axis"], "w"), r"datasets\[0\] \(level/rotate\)\.steps\[0\]"
     r"\.axis: expected 'x', 'y' or 'z'"),
    (_mut(["datasets", 3, "steps", 0, "axes"], ["x"]), r"steps\[0\]\.axes: expected a list of 2"),
    (_mut(["datasets", 1, "steps", 1, "turns"], "two"), r"datasets\[1\] \(side/turns\)\.steps\[1\]"
     r"\.turns: expected a finite number"),
    (_mut(["datasets", 0, "steps", 2, "angle_deg"], 45.0), r"datasets\[0\] \(level/rotate\)\.steps:"
     r" the motion does not return to the plate \(it ends 45"),
    (_mut(["datasets", 1, "plate"], "roof"), r"datasets\[1\] \(side/turns\)\.plate: unknown plate "
     r"'roof'"),
    (_mut(["datasets", 1, "name"], "level/rotate"), r"datasets\[1\] \(level/rotate\)\.name: "
     r"already used by datasets\[0\]"),
    (_mut(["datasets", 4, "rest_start_s"], 0), r"datasets\[4\] \(level/sea\)\.rest_start_s: must "
     r"be > 0"),
    (_mut(["datasets", 4, "steps", 0, "ramp_s"], 20.0), r"datasets\[4\] \(level/sea\)\.steps\[0\]"
     r"\.ramp_s: the two ramps"),
    (_mut(["datasets", 5, "steps", 0, "text"], " "), r"datasets\[5\] \(side/by-hand\)\.steps\[0\]"
     r"\.text: expected a non-empty description"),
    (_mut(["plates", "side", "roll_deg"], KeyError), r"\.plates\.side\.roll_deg: missing"),
    (_mut(["datasets", 0, "motion"], []), r"datasets\[0\] \(level/rotate\): unknown field\(s\) "
     r"\['motion'\]"),
]


@pytest.mark.parametrize(("doc", "msg"), BAD, ids=[m[:40] for _, m in BAD])
def test_malformed_plan_error_names_file_step_and_field(tmp_path: Path, doc: dict,
                                                       msg: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(PlanError, match=msg) as info:
        read_plan(path)
    assert str(path) in str(info.value)


def test_invalid_json_and_missing_file(tmp_path: Path) -> None:
    p = tmp_path / "x.json"
    p.write_text('{"format": "benchd-plan/1",\n "name": }')
    with pytest.raises(PlanError, match=r"x\.json line 2 column 10: invalid JSON"):
        read_plan(p)
    with pytest.raises(PlanError, match="file not found"):
        read_plan(tmp_path / "none.json")


def test_check_against_protocol_limits() -> None:
    assert check_plan(read_builtin("standard")) == ()
    defaults = ProtocolConfig()
    assert (PlanLimits().min_rest_s, PlanLimits().max_motion_s) == (defaults.min_rest_s,
                                                                    defaults.max_motion_s)
    plan = Plan("p", "", dict(PLATES), (
        PlanDataset("long", "level", (TurnsStep("x", 1, 40.0), TurnsStep("-x", 1, 30.0))),
        PlanDataset("short-rest", "side", (TurnsStep("x", 1, 20.0), TurnsStep("-x", 1, 20.0)),
                    rest_start_s=3.0),
        PlanDataset("still", "nose", (HoldStep(20.0),)),
        PlanDataset("tight", "level", (TurnsStep("z", 1, 28.0), TurnsStep("-z", 1, 28.0))),
        PlanDataset("hand", "level", (ManualStep("wiggle", 20.0),)),
    ))
    found = {(f.severity, f.where.split(" ")[0] + f.where.split(")")[-1]): f.message
             for f in check_plan(plan)}
    assert "max_motion_s 60 s" in found[("error", "datasets[0].steps")]
    assert "min_rest_s 5 s" in found[("error", "datasets[1].rest_start_s")]
    assert "no motion" in found[("error", "datasets[2].steps")]
    assert "margin" in found[("warning", "datasets[3].steps")]
    assert "by hand" in found[("warning", "datasets[4].steps[0]")]
    assert not any(f.severity == "error" for f in check_plan(plan, PlanLimits(2.0, 100.0))
                   if f.where.startswith(("datasets[0]", "datasets[1]")))


def test_cli_list_show_check(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plan", "list"]) == 0
    out = capsys.readouterr().out
    assert all(n in out for n in ("standard", "single-plate", "validation"))
    assert "28.0 min" in out
    assert main(["plan", "show", "standard"]) == 0
    out = capsys.readouterr().out
    assert "plan standard: 30 datasets, 28.0 min of bench time" in out
    assert "[ ]  1. plate level - rest 8 s - 1 turn about x in 18 s, hold 4 s" in out
    assert "[ ] 30. plate nose" in out
    assert main(["plan", "show", "standard", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == plan_to_dict(read_builtin("standard"))
    assert main(["plan", "check", "standard"]) == 0
    assert "0 error(s), 0 warning(s) - ok" in capsys.readouterr().out
    # The 600 s validation run is no protocol dataset: check says so and exits 1.
    assert main(["plan", "check", "validation"]) == 1
    assert "longer than the protocol's max_motion_s 60 s" in capsys.readouterr().out
    assert main(["plan", "check", "validation", "--max-motion-s", "700"]) == 0
    capsys.readouterr()
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(BAD[2][0]))
    assert main(["plan", "show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "benchd plan: error:" in err and "steps[0].hold_s" in err
    assert main(["plan", "show", "nonesuch"]) == 2
    assert "built-in plans: standard" in capsys.readouterr().err


def test_simulate_plan_file_carries_the_plan_into_the_campaign(tmp_path: Path) -> None:
    plan = Plan("two", "two datasets", {"level": PLATES["level"], "side": PLATES["side"]}, (
        PlanDataset("a", "level", (RotateStep("x", 90.0, 4.0), HoldStep(2.0),
                                   RotateStep("x", -90.0, 4.0)), rest_start_s=12.0,
                    rest_end_s=6.0),
        PlanDataset("b", "side", (TurnsStep("z", 1, 10.0),)),
    ))
    pfile = write_plan(tmp_path / "two.json", plan)
    out = tmp_path / "camp"
    assert main(["simulate", "--plan", str(pfile), "--rate", "20", "--out", str(out)]) == 0
    camp = read_campaign(out)
    assert camp.plan == plan
    assert [ds.plate for ds in camp.datasets] == ["level", "side"]
    # The rests are the plan's: 12 + 10 + 6 s and 8 + 10 + 8 s.
    assert np.allclose([ds.duration for ds in camp.datasets], [28.0, 26.0], atol=0.051)
    doc = json.loads((out / "campaign.json").read_text())
    assert doc["plan"] == plan_to_dict(plan)
    # A manual step cannot be simulated: the error names it and nothing is written.
    hand = Plan("hand", "", {"level": PLATES["level"]},
                (PlanDataset("h", "level", (ManualStep("wiggle", 10.0),)),))
    hfile = write_plan(tmp_path / "hand.json", hand)
    assert main(["simulate", "--plan", str(hfile), "--out", str(tmp_path / "no")]) == 2
    assert not (tmp_path / "no").exists()


def test_campaign_plan_field_is_checked(tmp_path: Path) -> None:
    plan = Plan("one", "", {"level": PLATES["level"]},
                (PlanDataset("a", "level", (TurnsStep("z", 1, 10.0),)),))
    out = tmp_path / "c"
    assert main(["simulate", "--plan", str(write_plan(tmp_path / "one.json", plan)),
                 "--rate", "10", "--out", str(out)]) == 0
    jpath = out / "campaign.json"
    good = json.loads(jpath.read_text())
    cases = [
        (["plan", "datasets", 0, "steps", 0, "duration_s"], -1.0,
         r"campaign\.json\.plan\.datasets\[0\] \(a\)\.steps\[0\]\.duration_s: must be"),
        (["plan", "plates", "level", "roll_deg"], 1.0,
         r"campaign\.json\.plan\.plates\.level: the plan's pose \(roll 1"),
    ]
    for path, value, msg in cases:
        doc = copy.deepcopy(good)
        obj = doc
        for k in path[:-1]:
            obj = obj[k]
        obj[path[-1]] = value
        jpath.write_text(json.dumps(doc))
        with pytest.raises(CampaignError, match=msg):
            read_campaign(out)
    del good["plan"]  # optional: a campaign without a plan reads as before
    jpath.write_text(json.dumps(good))
    assert read_campaign(out).plan is None
