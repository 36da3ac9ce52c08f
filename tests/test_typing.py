"""The driver/simulator seams and the bench orchestrator type-check (issue 18): mypy on the
driver interface, every backend, the simulated bench's control interface and the bench's
stages (benchd/bench/); and (issue 26) on the whole daemon, benchd/, and on the solver, solver/."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEAMS = [
    "drivers/base.py", "drivers/link.py", "drivers/url.py", "drivers/registry.py",
    "drivers/serial_driver.py", "drivers/can_driver.py", "drivers/can_errors.py",
    "drivers/can_rx.py", "drivers/sim/socketcan.py",
    "drivers/replay.py",
    "drivers/sim/driver.py", "drivers/sim/control.py", "drivers/sim/device.py",
    "drivers/sim/serial_device.py", "drivers/sim/can_device.py", "drivers/sim/faults.py",
    "drivers/sim/imu.py", "benchd/bench",
]


def test_mypy_is_clean_on_the_driver_and_simulator_seams_and_bench():
    r = subprocess.run([sys.executable, "-m", "mypy", *SEAMS], cwd=ROOT, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success: no issues found in" in r.stdout


def _mypy(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mypy", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_mypy_is_clean_on_the_daemon():
    r = _mypy("benchd")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success: no issues found in" in r.stdout


def test_mypy_is_clean_on_the_solver():
    r = _mypy("solver")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success: no issues found in" in r.stdout


def test_bench_has_no_duck_typing_on_the_driver():
    files = sorted((ROOT / "benchd" / "bench").glob("*.py"))
    assert len(files) >= 7, files
    for f in files:
        src = f.read_text()
        for banned in ("getattr(", "hasattr(", "_place_reconnect", "format=fogq",
                       "reconnects_seen", "_crc_seen"):
            assert banned not in src, (f.name, banned)
