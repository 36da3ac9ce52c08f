"""``import solver``: the package's Python API (docs/solver.md "The Python API").

The names are lazy (PEP 562): importing the package loads the model only; each name is the
same object as in the module that defines it; the worked example in docs/solver.md runs.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

import solver

DOC = Path(__file__).resolve().parents[1] / "docs" / "solver.md"


def test_import_solver_loads_no_solve_machinery() -> None:
    code = ("import sys, solver; "
            "print(sorted(m for m in sys.modules if m.startswith('solver')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    loaded = eval(out)  # a printed list of module names
    assert loaded == ["solver", "solver.model", "solver.units"], loaded


@pytest.mark.parametrize("name", ["read_campaign", "solve", "SolveOptions", "SolveResult",
                                  "read_result", "write_result", "Calibration", "PARAM_NAMES"])
def test_every_exported_name_is_the_defining_modules_object(name: str) -> None:
    assert name in solver.__all__ and name in dir(solver)
    home = {"read_campaign": "solver.io.campaign", "solve": "solver.estimator",
            "SolveOptions": "solver.estimator", "SolveResult": "solver.result",
            "read_result": "solver.io.result", "write_result": "solver.io.result",
            "Calibration": "solver.model", "PARAM_NAMES": "solver.model"}[name]
    assert getattr(solver, name) is getattr(importlib.import_module(home), name)


def test_an_unknown_name_is_an_attribute_error() -> None:
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        solver.nope  # noqa: B018


def test_the_worked_example_in_docs_solver_md_runs(capsys: pytest.CaptureFixture[str]) -> None:
    text = DOC.read_text(encoding="utf-8")
    m = re.search(r"^## The Python API\n.*?^```python\n(.*?)^```", text, re.S | re.M)
    assert m is not None, "docs/solver.md has no python block under 'The Python API'"
    exec(compile(m.group(1), str(DOC), "exec"), {"__name__": "__docs__"})
    out = capsys.readouterr().out
    assert re.search(r"gyro\.bias\.x = -?\d+\.\d{4} ± \d+\.\d{4} deg/h", out), out
    assert "verdict: ok" in out and "read back: True measured" in out
