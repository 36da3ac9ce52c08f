"""The solve options of the API are those of `benchd solve` (issue 26: the API passed 2 of the
CLI's 6), carried by one SolveSpec to the job, and stored as before when left at their
defaults."""

from __future__ import annotations

import argparse
import time

from conftest import AUTH

from benchd.api.solves import SolveIn
from benchd.solve_spec import SolveChoices, SolveInput, SolveSpec
from solver.cli.solve import add_arguments

# CLI options that are not solve options: where the files are, how to run the command.
NOT_SOLVE_OPTIONS = {"directory", "out", "jobs", "quiet"}
CLI_TO_API = {"max_temperature_span": "max_temperature_span_c"}


def test_the_api_has_every_solve_option_of_the_cli_with_its_default() -> None:
    p = argparse.ArgumentParser()
    add_arguments(p)
    cli = {a.dest: a.default for a in p._actions if a.dest not in NOT_SOLVE_OPTIONS | {"help"}}
    api = SolveIn.model_fields
    assert {CLI_TO_API.get(k, k) for k in cli} == set(api)
    for k, default in cli.items():
        assert api[CLI_TO_API.get(k, k)].default == default, k
    assert set(SolveChoices.__dataclass_fields__) == set(api)


def test_choices_map_to_the_solver_and_store_as_before() -> None:
    assert SolveChoices().to_dict() == {"mode": "gauss-newton", "velocity_only": False}
    c = SolveChoices(mode="paper", velocity_only=True, noise="declared", keep_outliers=True,
                     gravity_sigma_mgal=0.5, max_temperature_span_c=7.0)
    assert SolveChoices.from_dict(c.to_dict()) == c
    o = c.solver_options()
    assert (o.mode, o.velocity_only, o.noise, o.keep_outliers, o.assumed_gravity_sigma_mgal,
            o.max_temperature_span_c) == ("paper", True, "declared", True, 0.5, 7.0)
    assert SolveChoices().solver_options().max_temperature_span_c == 2.0  # the solver's
    spec = SolveSpec({"name": "x"}, (SolveInput(3, "ds0003.csv", "level", "/p", "ab" * 32),),
                     c, {"version": "t"})
    assert SolveSpec.from_json(spec.to_json()) == spec
    assert spec.inputs == [{"id": 3, "file": "ds0003.csv", "plate": "level",
                            "sha256": "ab" * 32}]


def test_a_solve_over_rest_runs_with_every_option(client) -> None:
    from helpers.files import small_campaign_zip

    r = client.post("/api/campaigns/import", headers=AUTH,
                    files={"file": ("c.zip", small_campaign_zip(), "application/zip")})
    assert r.status_code == 201, r.text
    cid = r.json()["id"]
    options = {"mode": "gauss-newton", "velocity_only": False, "noise": "declared",
               "keep_outliers": True, "gravity_sigma_mgal": 1.5,
               "max_temperature_span_c": 9.0}
    r = client.post(f"/api/campaigns/{cid}/solves", json=options, headers=AUTH)
    assert r.status_code == 202, r.text
    assert r.json()["options"] == options
    sid = r.json()["id"]
    deadline = time.monotonic() + 300
    while (s := client.get(f"/api/solves/{sid}").json())["status"] not in (
            "done", "failed") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert s["status"] == "done", s["error"]
    assert s["options"] == options and s["result"]["options"] == options
    assert s["result"]["noise"]["used"] == "declared"  # the option reached the solver
    # Left at their defaults, the options are stored as they always were.
    r = client.post(f"/api/campaigns/{cid}/solves", json={}, headers=AUTH)
    assert r.json()["options"] == {"mode": "gauss-newton", "velocity_only": False}
    r = client.post(f"/api/campaigns/{cid}/solves", json={"noise": "loud"}, headers=AUTH)
    assert r.status_code == 422
