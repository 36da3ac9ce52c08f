"""`benchd serve` as a subprocess, the two ways the tests start one.

:class:`Daemon`: the page tests' daemon on the simulated bench (accelerated clock), on a free
port, its output kept for failure messages.  :func:`start_daemon`: the crash tests' daemon
(test_kill9, test_lab_acceptance, test_solve_queue) reading a :class:`SimSerialDevice` over
its pty with the REST flow's token, with a crash point or other settings in its environment.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

from drivers.sim.serial_device import SimSerialDevice
from helpers.cli import BENCHD
from helpers.ports import free_port
from helpers.rest_flow import RATE, TOKEN

SIM_SPEED = "8"  # simulated clock acceleration: a 5 s rest takes ~0.6 s
SIM_RATE = "100"  # Hz
URL_RE = re.compile(r"(http://127\.0\.0\.1:\d+/\?token=[\w\-]+)")


def start_daemon(tmp_path: Path, dev: SimSerialDevice, crash_at: str | None = None,
                 **env_extra: str) -> tuple[subprocess.Popen, str]:
    cmd = [BENCHD, "serve", "--port", "0", "--data-dir", str(tmp_path / "var"),
           "--token", TOKEN, "--device", f"serial://{dev.path}?format=kvh1750&rate={RATE:g}"]
    # The 20x-accelerated device's clock is fast by design: relax the clock-drift rule.  The
    # test moves the device after the "unlocked" answer, by when a loaded host's pipeline
    # can lag the device by more than the 30 s (device time, 1.5 s here) motion-start
    # timeout: relax the motion limits too (this test is about kill -9, not those rules).
    env = dict(os.environ, BENCHD_MAX_CLOCK_DRIFT_PPM="1e9",
               BENCHD_MOTION_START_TIMEOUT_S="600", BENCHD_MAX_MOTION_S="1200")
    env.pop("BENCHD_CRASH_AT", None)
    if crash_at is not None:  # benchd.guards.crashpoint: SIGKILL at that point
        env["BENCHD_CRASH_AT"] = crash_at
    env.update(env_extra)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=env)
    deadline = time.monotonic() + 60
    assert proc.stdout is not None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        m = re.search(r"(http://127\.0\.0\.1:\d+)/\?token=(\S+)", line)
        if m:
            assert m.group(2) == TOKEN
            return proc, m.group(1)
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("benchd serve did not print its URL")


class Daemon:
    """`benchd serve` as a subprocess; its output is kept for failure messages."""

    def __init__(self, data_dir: Path, *extra: str) -> None:
        self.port = free_port()
        benchd = Path(sys.executable).with_name("benchd")
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.pop("BENCHD_DATABASE_URL", None)  # this test uses the embedded SQLite default
        # The simulated IMU runs 8x faster than the wall clock: the 60 s motion limit is 7.5 s
        # of wall time, which a browser (screenshots, a loaded host) can spend between seeing
        # the IMU still and pressing Locked, and the dataset was rejected under load.  These
        # tests are about the page; the protocol's limits are tested in test_protocol*.py.
        env.setdefault("BENCHD_MAX_MOTION_S", "1200")
        env.setdefault("BENCHD_MOTION_START_TIMEOUT_S", "600")
        cmd = [str(benchd), "serve", "--port", str(self.port), "--data-dir", str(data_dir)]
        cmd += list(extra) or ["--sim-speed", SIM_SPEED, "--sim-rate", SIM_RATE]
        self.proc = subprocess.Popen(
            cmd,
            cwd=data_dir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        self.lines: list[str] = []
        self.url: str | None = None
        threading.Thread(target=self._read, daemon=True).start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (self.url is None or not self._healthy()):
            if self.proc.poll() is not None:
                raise RuntimeError(f"benchd serve exited {self.proc.returncode}:\n{self.log()}")
            time.sleep(0.2)
        if self.url is None or not self._healthy():
            self.stop()
            raise RuntimeError(f"benchd serve did not come up in 60 s:\n{self.log()}")
        self.base = f"http://127.0.0.1:{self.port}"
        self.token = self.url.split("token=", 1)[1]

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)
            m = URL_RE.search(line)
            if m and self.url is None:
                self.url = m.group(1)

    def _healthy(self) -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/api/health", timeout=2):
                return True
        except OSError:
            return False

    def log(self) -> str:
        return "".join(self.lines[-60:])

    def get(self, path: str) -> object:
        with urllib.request.urlopen(self.base + path, timeout=10) as r:
            return json.loads(r.read())

    def stop(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
