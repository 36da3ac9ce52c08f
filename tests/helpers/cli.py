"""The ``benchd`` console script of the venv running the tests, as the tests run it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

BENCHD = Path(sys.executable).with_name("benchd")
if not BENCHD.exists():  # pragma: no cover - a venv without the console script
    BENCHD = Path(shutil.which("benchd") or "benchd")


def benchd(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BENCHD), *args], capture_output=True, text=True, timeout=timeout)
