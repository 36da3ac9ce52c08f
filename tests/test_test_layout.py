"""The layout of tests/: no module imports a test module, nor does a benchmark script.
What several test modules share lives in tests/helpers/ (plain helpers) or tests/conftest.py
(fixtures); a test module that imported another one ran that module's fixtures and
module-level skips in its own, and bound the two together for xdist's ``--dist loadfile``."""

from __future__ import annotations

import ast
import fnmatch
from pathlib import Path

TESTS = Path(__file__).resolve().parent
TEST_FILES = ("test_*.py", "*_test.py")  # pytest's default python_files (pyproject sets none)


def _is_test_module(name: str) -> bool:
    return any(fnmatch.fnmatch(f"{name}.py", pat) for pat in TEST_FILES)


def imports_of_test_modules(root: Path) -> list[str]:
    """Every import of a test module (at any depth: in a function too) in the Python files
    under ``root``, as ``file:line: module``."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                parts = name.split(".")
                if parts[0] == "tests" or any(_is_test_module(p) for p in parts):
                    found.append(f"{path.relative_to(root)}:{node.lineno}: {name}")
    return found


def test_no_module_of_tests_imports_a_test_module() -> None:
    found = imports_of_test_modules(TESTS)
    assert found == [], (
        "test modules imported (move what they share to tests/helpers/ or a conftest.py "
        "fixture):\n" + "\n".join(found))


def test_no_benchmark_script_imports_a_test_module() -> None:
    found = imports_of_test_modules(TESTS.parent / "bench")
    assert found == [], "bench/ imports test modules (use tests/helpers/):\n" + "\n".join(found)


def test_the_checker_sees_an_import_of_a_test_module(tmp_path: Path) -> None:
    (tmp_path / "test_a.py").write_text("import os\nfrom helpers.waits import wait_for\n")
    (tmp_path / "test_b.py").write_text(
        "from test_a import x\n\ndef f():\n    import test_c\n    from tests.test_d import y\n")
    assert imports_of_test_modules(tmp_path) == [
        "test_b.py:1: test_a", "test_b.py:4: test_c", "test_b.py:5: tests.test_d"]


def test_helpers_are_not_collected_as_tests() -> None:
    helpers = sorted(p.name for p in (TESTS / "helpers").glob("*.py")
                     if _is_test_module(p.stem))
    assert helpers == [], f"tests/helpers/ modules named like test modules: {helpers}"
