"""The import contract of the layers (docs/ARCHITECTURE.md): no import runs up, no cycle.

    benchd       may import drivers and solver
    drivers.sim  (the simulated hardware) may import drivers and solver, not benchd
    drivers      (the rest) imports neither solver, benchd nor drivers.sim
    solver       imports neither drivers nor benchd

and no import cycle among the modules of benchd/, drivers/ and solver/.

The graph is read from the source with :mod:`ast`, not by importing: every ``import`` and
``from ... import`` statement counts, wherever it stands (module level, inside a function,
under ``if TYPE_CHECKING:``), because an in-function import is still a dependency (it only
moves the failure to run time) and a type-only import still ties the two modules together.
``from pkg import name`` is an edge to ``pkg.name`` when that is a module, else to ``pkg``;
importing a submodule is not counted as an edge to its parent packages (their
``__init__`` files import nothing that would close a circle here, and counting them would
make every ``pkg/__init__.py`` that imports a submodule a cycle).

The driver registry opens the ``sim://`` backend by name (``importlib``, lazily, as
python-can's interface table does): that string is not an import and is allowed.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("benchd", "drivers", "solver")

Graph = dict[str, set[str]]


def module_files(root: Path, packages: Iterable[str]) -> dict[str, Path]:
    """Dotted module name -> source file, for every ``.py`` under the packages."""
    out: dict[str, Path] = {}
    for pkg in packages:
        for path in sorted((root / pkg).rglob("*.py")):
            rel = path.relative_to(root).with_suffix("")
            parts = list(rel.parts)
            if parts[-1] == "__init__":
                parts.pop()
            out[".".join(parts)] = path
    return out


def _imported(node: ast.AST, module: str, is_package: bool, known: set[str]) -> set[str]:
    """The known modules one import statement imports."""
    def resolve(name: str) -> str | None:
        # the longest known prefix: ``import solver.io.plan`` -> solver.io.plan
        parts = name.split(".")
        while parts:
            cand = ".".join(parts)
            if cand in known:
                return cand
            parts.pop()
        return None

    found: set[str] = set()
    if isinstance(node, ast.Import):
        for alias in node.names:
            m = resolve(alias.name)
            if m:
                found.add(m)
    elif isinstance(node, ast.ImportFrom):
        if node.level:
            base = module.split(".")
            if not is_package:
                base = base[:-1]
            base = base[: len(base) - (node.level - 1)]
            target = ".".join(base + ([node.module] if node.module else []))
        else:
            target = node.module or ""
        for alias in node.names:
            sub = f"{target}.{alias.name}"
            m = sub if sub in known else resolve(target)
            if m:
                found.add(m)
    return found


def import_graph(root: Path, packages: Iterable[str] = PACKAGES) -> Graph:
    """module -> the modules of ``packages`` it imports (every import statement counts)."""
    files = module_files(root, packages)
    known = set(files)
    graph: Graph = {}
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        deps: set[str] = set()
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                deps |= _imported(node, module, path.name == "__init__.py", known)
        deps.discard(module)
        graph[module] = deps
    return graph


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _room(module: str) -> str:
    return "drivers.sim" if _within(module, "drivers.sim") else module.split(".")[0]


# room -> the rooms it may import (besides itself)
ALLOWED: Mapping[str, frozenset[str]] = {
    "benchd": frozenset({"drivers", "drivers.sim", "solver"}),
    "drivers.sim": frozenset({"drivers", "solver"}),
    "drivers": frozenset(),
    "solver": frozenset(),
}


def layer_violations(graph: Mapping[str, set[str]]) -> list[str]:
    """Every import that crosses into a room its room may not import, as 'a -> b'."""
    out = []
    for a, deps in sorted(graph.items()):
        ra = _room(a)
        for b in sorted(deps):
            rb = _room(b)
            if rb != ra and rb not in ALLOWED.get(ra, frozenset()):
                out.append(f"{a} -> {b}")
    return out


def cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """The import cycles: strongly connected components of more than one module (Tarjan),
    each sorted, the list sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    counter = 0

    def strongconnect(v: str) -> None:
        nonlocal counter
        # iterative DFS: the graph is deep enough to matter for recursion only in theory
        work = [(v, iter(sorted(graph.get(v, ()))))]
        index[v] = low[v] = counter
        counter += 1
        stack.append(v)
        on_stack.add(v)
        while work:
            node, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on_stack.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    advanced = True
                    break
                if w in on_stack:
                    low[node] = min(low[node], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    comp.append(w)
                    if w == node:
                        break
                if len(comp) > 1:
                    out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            strongconnect(v)
    return sorted(out)


# --- the project's own graph ---------------------------------------------------------------
def test_no_import_runs_up_the_layers():
    graph = import_graph(ROOT)
    assert len(graph) > 100, "the scan found too few modules: wrong root?"
    assert layer_violations(graph) == []


def test_no_import_cycle_in_benchd_drivers_solver():
    assert cycles(import_graph(ROOT)) == []


def test_the_sim_control_interface_does_not_pull_in_the_solver():
    """The daemon imports drivers.sim.control for its isinstance check: that module and the
    package's __init__ import nothing of the solver (directly or through drivers.sim)."""
    graph = import_graph(ROOT)
    seen, todo = set(), ["drivers.sim", "drivers.sim.control"]
    while todo:
        m = todo.pop()
        if m not in seen:
            seen.add(m)
            todo.extend(graph[m])
    assert not [m for m in seen if _within(m, "solver")]


# --- the check catches a bad graph -----------------------------------------------------------
def _tree(root: Path, files: Mapping[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_check_catches_imports_up_and_cycles(tmp_path):
    """A deliberately bad tree: an upward import at module level, one inside a function, one
    under TYPE_CHECKING, a relative one, and a cycle held by an in-function import."""
    _tree(tmp_path, {
        "benchd/__init__.py": "",
        "benchd/protocol.py": "LIMIT = 5.0\n",
        "drivers/__init__.py": "",
        "drivers/base.py": "import solver.plans\n",  # drivers -> solver: up/sideways
        "drivers/sim/__init__.py": "",
        "drivers/sim/device.py": "from solver import plans\nfrom drivers import base\n",  # ok
        "drivers/sim/driver.py": "def f():\n    from benchd.protocol import LIMIT\n",  # up
        "solver/__init__.py": "",
        "solver/plans.py": (
            "from typing import TYPE_CHECKING\n"
            "if TYPE_CHECKING:\n    from solver.campaign import Campaign\n"
        ),
        "solver/campaign.py": "def g():\n    from . import plans\n",  # cycle via function
        "solver/cli/__init__.py": "",
        "solver/cli/plan.py": "def h():\n    from ...benchd import protocol\n",  # relative, up
    })
    graph = import_graph(tmp_path)
    assert graph["drivers.sim.device"] == {"solver.plans", "drivers.base"}
    assert layer_violations(graph) == [
        "drivers.base -> solver.plans",
        "drivers.sim.driver -> benchd.protocol",
        "solver.cli.plan -> benchd.protocol",
    ]
    assert cycles(graph) == [["solver.campaign", "solver.plans"]]


def test_the_check_accepts_a_good_tree(tmp_path):
    _tree(tmp_path, {
        "benchd/__init__.py": "import drivers.base\nimport drivers.sim.driver\nimport solver\n",
        "drivers/__init__.py": "",
        "drivers/base.py": "",
        "drivers/sim/__init__.py": "",
        "drivers/sim/driver.py": "import drivers.base\nfrom solver.plans import Plan\n",
        "solver/__init__.py": "from solver.plans import Plan\n",
        "solver/plans.py": "from solver.plates import Plate\n",
        "solver/plates.py": "",
    })
    graph = import_graph(tmp_path)
    assert layer_violations(graph) == []
    assert cycles(graph) == []
