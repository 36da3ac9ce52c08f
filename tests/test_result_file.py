"""The result is plain data (issue 26 item 2): ``solve`` returns it finished, the writer only
serializes it, and the reader gives every section back.

solve -> write -> read -> write gives the same bytes, and every member of the result read
back equals the solve's (arrays and NaN compared as values), for a campaign that exercises
every section: outliers, plate survey offsets, noise from a noise report, gravity,
temperature, thermal coefficients, validation, and the daemon's inputs/options/software.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from solver.estimator import SolveOptions, solve
from solver.io.result import read_result, result_from_dict, result_to_dict, write_result
from solver.result import SolveResult
from solver.result_sections import InputFile, RequestedOptions, Software
from solver.simulator import simulate_campaign
from solver.thermal import ThermalOptions

REPORT = {"source": "static run", "dataset_id": 7, "sha256": "ab" * 32, "duration_s": 3600.0,
          "warnings": ["short record"]}


def same(a: Any, b: Any, where: str = "result") -> None:
    """Assert a == b member by member (dataclasses, arrays, NaN, mappings, sequences)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if f.compare:
                same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
    elif isinstance(a, Mapping):
        assert isinstance(b, Mapping) and list(a) == list(b), where
        for k in a:
            same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture(scope="module")
def solved() -> SolveResult:
    sc = simulate_campaign(seed=11, rate_hz=20.0, end_lock_errors={5: ("x", 200.0)},
                           plate_sigma_arcsec={"nose": [5.0, 5.0, 5.0]}, temperature_c=20.0,
                           temperature_ramp_c_per_h=30.0, thermal=ThermalOptions(1))
    camp = dataclasses.replace(sc.campaign, noise_report=REPORT)
    r = solve(camp, SolveOptions(keep_outliers=True))
    # what the daemon stamps on a solve (benchd.jobs.solve_campaign_job)
    return dataclasses.replace(
        r, inputs=(InputFile("ds01.csv", "cd" * 32, 1, "level"),),
        options=RequestedOptions("gauss-newton", False), software=Software("benchd", "test"))


def test_the_solve_computes_every_section(solved: SolveResult) -> None:
    r = solved
    for name in ("quality", "noise", "gravity", "thermal", "validation", "temperature",
                 "campaign", "software"):
        assert getattr(r, name) is not None, name
    assert r.outliers and r.plates_estimated and r.uncertainty_notes
    assert r.noise is not None and r.noise.from_report is not None
    assert r.noise.from_report.dataset_id == 7
    assert r.validation is not None and r.validation.dataset.endswith(".csv")
    assert r.temperature is not None and len(r.temperature.per_dataset) == 30
    assert r.campaign is not None and r.campaign.datasets == 30


def test_write_read_write_is_the_same_bytes_and_every_section_equal(
        solved: SolveResult, tmp_path: Path) -> None:
    first = write_result(tmp_path / "first.json", solved)
    back = read_result(first)
    same(solved, back)
    second = write_result(tmp_path / "second.json", back)
    assert first.read_bytes() == second.read_bytes()
    doc = result_to_dict(back)
    assert list(doc)[-4:] == ["inputs", "validation", "temperature", "options"]
    assert doc["software"] == {"name": "benchd", "version": "test"}


def test_reader_names_a_malformed_section(solved: SolveResult) -> None:
    from solver.io.campaign import CampaignError

    doc = result_to_dict(solved)
    doc["gravity"] = {"source": "normal"}  # no value_m_s2
    with pytest.raises(CampaignError, match=r"result\.gravity"):
        result_from_dict(doc)


def test_a_solve_without_validation_has_no_section(solved: SolveResult) -> None:
    sc = simulate_campaign(seed=2, rate_hz=20.0)
    r = solve(sc.campaign, SolveOptions(validation=False))
    assert r.validation is None and "validation" not in result_to_dict(r)
    assert r.temperature is None and "temperature" not in result_to_dict(r)
