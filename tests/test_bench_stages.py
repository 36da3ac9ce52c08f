"""The bench's stages (benchd/bench/) talk one way: each file imports only the stages it
hands nothing back to, and no stage reaches into another's private state."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "benchd" / "bench"

# Which files of the package each file may import (the hand-offs of the package docstring).
ALLOWED = {
    "errors": set(),
    "handoff": set(),
    "acquire": {"handoff"},
    "persist": {"errors", "handoff"},
    "live": {"handoff"},
    "recorder": {"errors", "handoff", "persist"},
    "views": {"acquire", "errors", "persist", "recorder"},
    "facade": {"acquire", "errors", "handoff", "live", "persist", "recorder", "views"},
    "__init__": {"errors", "facade"},
}


def _trees() -> dict[str, ast.Module]:
    return {f.stem: ast.parse(f.read_text(), str(f)) for f in sorted(PKG.glob("*.py"))}


def test_every_file_of_the_package_is_a_known_stage():
    assert set(_trees()) == set(ALLOWED)


def test_stages_import_one_way():
    for name, tree in _trees().items():
        used = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.module:
                mods = [node.module]
            elif isinstance(node, ast.Import):
                mods = [a.name for a in node.names]
            else:
                continue
            for m in mods:
                assert m != "benchd.bench" or name == "__init__", (name, m)
                if m.startswith("benchd.bench."):
                    used.add(m.split(".")[2])
        assert used <= ALLOWED[name], (name, sorted(used - ALLOWED[name]))


def test_no_stage_touches_another_objects_private_names():
    """``x._name`` only on ``self`` (a stage's own state); never ``other._name``."""
    for name, tree in _trees().items():
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                owner = node.value
                assert isinstance(owner, ast.Name) and owner.id == "self", (
                    f"{name}.py:{node.lineno}: .{node.attr} on {ast.unparse(owner)}")


def test_the_facade_is_thin():
    assert len((PKG / "facade.py").read_text().splitlines()) < 200
