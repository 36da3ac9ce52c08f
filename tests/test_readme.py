"""The README's commands work as shown.

Shell blocks are extracted from README.md and run for real: the offline block in a temporary
directory, the capture/decode block, the curl block against a live `benchd serve` subprocess
(its first line's URL replaced by the one that daemon printed), and scripts/rig_example.py
against the same daemon.  Commands that need hardware are checked as far as they can be:
every `benchd` subcommand and option named exists, every driver URL parses.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from benchd.cli import COMMANDS
from drivers.registry import parse_url

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
VENV_BIN = Path(sys.executable).parent
BENCHD = VENV_BIN / "benchd"


def sh_blocks(text: str) -> list[str]:
    return re.findall(r"^```sh\n(.*?)^```", text, flags=re.S | re.M)


def block_with(needle: str) -> str:
    found = [b for b in sh_blocks(README.read_text()) if needle in b]
    assert len(found) == 1, f"README: expected one sh block containing {needle!r}"
    return found[0]


def commands(block: str) -> list[str]:
    """Command lines of a block: comments stripped, blank lines dropped."""
    out = []
    for line in block.splitlines():
        line = re.sub(r"\s+#.*$", "", line).strip()
        if line and not line.startswith("#"):
            out.append(line)
    return out


def env_with_venv() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    for k in [k for k in env if k.startswith("BENCHD_")]:
        del env[k]  # the README's commands run with default settings
    return env


def run_block(block: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess[str]:
    """Run a README block as a bash script, stopping at the first failing command."""
    return subprocess.run(["bash", "-e", "-c", block], cwd=cwd, env=env_with_venv(),
                          capture_output=True, text=True, timeout=timeout)


# --- the quick start ------------------------------------------------------------------------


def test_first_commands_are_make_run_and_make_test():
    text = README.read_text()
    first = sh_blocks(text)[0]
    assert text.index("```sh") < text.index("## Offline"), "quick start must come first"
    assert commands(first) == ["make run", "make test"]
    targets = re.findall(r"^([a-z]+):", (ROOT / "Makefile").read_text(), flags=re.M)
    assert "run" in targets and "test" in targets
    # CI runs `make test` exactly as the README says.
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()]
    assert "make test" in ci


def test_every_benchd_subcommand_and_option_shown_exists():
    text = README.read_text()
    lines = [ln for b in sh_blocks(text) for ln in commands(b)]
    code = "\n".join(lines + re.findall(r"`([^`\n]+)`", text))
    uses = re.findall(r"benchd ([a-z][a-z-]+)((?: +[^\s`|&;]+)*)", code)
    named = {sub for sub, _ in uses}
    assert {"simulate", "solve", "serve", "capture", "decode"} <= named
    out = subprocess.run([str(BENCHD), "--help"], capture_output=True, text=True, check=True)
    for sub, args in uses:
        assert sub in COMMANDS and re.search(rf"^\s+{sub}\s", out.stdout, re.M), sub
        opts = set(re.findall(r"(--[a-z][a-z-]*)", args))
        if opts:
            h = subprocess.run([str(BENCHD), sub, "--help"], capture_output=True, text=True,
                               check=True).stdout
            for o in opts - {"--help"}:
                assert o in h, f"README uses `benchd {sub} {o}`: not in `benchd {sub} --help`"


def test_every_driver_url_in_readme_parses():
    urls = re.findall(r"((?:serial|can|sim|replay)://[^\s'`|)]+)", README.read_text())
    assert any(u.startswith("serial://") for u in urls)
    assert any(u.startswith("can://socketcan/") for u in urls)
    for u in urls:
        parse_url(u)  # ValueError names the bad part


def test_relative_links_and_image_exist():
    text = README.read_text()
    links = re.findall(r"\]\(([^)#\s]+)\)", text)
    assert "docs/img/bench.png" in links
    for target in links:
        if "://" not in target:
            assert (ROOT / target).exists(), f"README links to missing {target}"
    for p in re.findall(r"`((?:bench|scripts|deploy)/[\w./-]+)`", text):
        assert (ROOT / p).exists(), f"README names missing {p}"


# --- blocks that run ------------------------------------------------------------------------


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    """The directory the reader runs the README in: .venv beside it, as in a clone."""
    d = tmp_path_factory.mktemp("readme")
    (d / ".venv").symlink_to(VENV_BIN.parent)
    return d


@pytest.fixture(scope="module")
def offline(workdir):
    r = run_block(block_with("benchd simulate --out camp"), workdir, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return workdir, r


def test_offline_block_simulates_and_solves(offline):
    d, r = offline
    camp = json.loads((d / "camp" / "campaign.json").read_text())
    assert camp["format"] == "benchd-campaign/1" and len(camp["datasets"]) == 30
    res = json.loads((d / "result.json").read_text())
    assert res["format"] == "benchd-result/1" and res["converged"] is True
    assert 0.5 < res["chi2_dof"] < 2.0
    assert "chi2/dof" in r.stdout + r.stderr


def test_export_apply_compare_block(offline):
    """The README's export/apply/compare block runs after the offline block, and writes
    what it says (docs/formats.md; the numbers are tested in test_export_apply.py)."""
    import yaml

    d, _ = offline
    r = run_block(block_with("benchd export result.json"), d, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    comp = yaml.safe_load((d / "imu_cal.yaml").read_text())
    assert comp["format"] == "benchd-compensation/1" and len(comp["gyro"]["matrix"]) == 3
    assert "gyroscope_noise_density" in yaml.safe_load((d / "imu.yaml").read_text())
    applied = json.loads((d / "camp_compensated" / "applied.json").read_text())
    assert applied["format"] == "benchd-applied/1"
    assert "since" in r.stdout and "gyro.scale.x" in r.stdout


def test_capture_and_decode_block(workdir):
    r = run_block(block_with("benchd capture"), workdir, timeout=60)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith('{"seq"')]
    assert len(rows) == 3
    assert all(len(x["gyro"]) == 3 and len(x["accel"]) == 3 for x in rows)
    # The simulated IMU sits still on a plate: |f| is gravity.
    for x in rows:
        assert 9.7 < sum(a * a for a in x["accel"]) ** 0.5 < 9.9


class Daemon:
    """`benchd serve` as the README starts it, on a free port, with an accelerated clock."""

    def __init__(self, data_dir: Path, sim_speed: float = 30.0) -> None:
        self.proc = subprocess.Popen(
            [str(BENCHD), "serve", "--port", "0", "--sim-speed", f"{sim_speed:g}",
             "--data-dir", str(data_dir)],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env_with_venv())
        self.lines: list[str] = []
        deadline = time.monotonic() + 60
        self.url = ""
        assert self.proc.stdout is not None
        while time.monotonic() < deadline and not self.url:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            m = re.search(r"(http://127\.0\.0\.1:\d+/\?token=\S+)", line)
            if m:
                self.url = m.group(1)
        if not self.url:
            self.stop()
            raise AssertionError("benchd serve printed no page URL:\n" + "".join(self.lines))
        self.base = self.url.split("/?", 1)[0]
        self.token = self.url.split("token=", 1)[1]
        deadline = time.monotonic() + 30
        while not httpx.get(f"{self.base}/api/device").json()["connected"]:
            assert time.monotonic() < deadline, "simulated IMU never connected"
            time.sleep(0.1)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


@pytest.fixture(scope="module")
def daemon(tmp_path_factory):
    d = Daemon(tmp_path_factory.mktemp("serve") / "var")
    yield d
    d.stop()


def test_curl_block_against_a_live_daemon(offline, daemon):
    # scripts/install-system-deps (run by `make test`) installs curl: no skip.
    assert shutil.which("curl"), "curl missing: run scripts/install-system-deps"
    d, _ = offline
    block = block_with("$BENCHD/api/health")
    first, rest = block.split("\n", 1)
    assert first.startswith("URL='http://127.0.0.1:8765/?token=")  # the placeholder shown
    live = f"URL={shlex.quote(daemon.url)}\n" + rest
    r = run_block(live, d, timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    out = r.stdout.splitlines()
    health = json.loads(out[0])
    assert health["status"] == "ok" and health["simulated"] is True
    assert json.loads(out[1])["connected"] is True
    assert out[2] == "401"
    status, chi2 = out[3].split()
    assert status == "done" and 0.5 < float(chi2) < 2.0
    assert out[4] == "cert.html"
    assert "Calibration certificate" in (d / "cert.html").read_text()
    assert any(ln.startswith(("event:", "data:", "id:")) for ln in out[5:]), out[5:]
    # What the daemon now holds agrees: the imported campaign with its 30 datasets, solved.
    full = [httpx.get(f"{daemon.base}/api/campaigns/{c['id']}").json()
            for c in httpx.get(f"{daemon.base}/api/campaigns").json()]
    imported = [c for c in full if c["dataset_states"] == {"complete": 30}]
    assert len(imported) == 1
    assert [s["status"] for s in imported[0]["solves"]] == ["done"]


def test_rig_example_runs_one_dataset_and_a_solve(daemon):
    r = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "rig_example.py"), daemon.url,
         "--timeout", "90"],
        capture_output=True, text=True, timeout=300, env=env_with_venv())
    assert r.returncode == 0, r.stdout + r.stderr
    m = re.search(r"^dataset (\d+) on level: complete, (\d+) samples", r.stdout, re.M)
    assert m, r.stdout
    ds = httpx.get(f"{daemon.base}/api/datasets/{m.group(1)}").json()
    assert ds["state"] == "complete" and ds["n_samples"] == int(m.group(2)) > 0
    states = [t["to_state"] for t in ds["transitions"]]
    assert states == ["plate_start", "ready", "motion", "plate_stop", "complete"]
    s = re.search(r"^solve (\d+): done, converged (True|False)", r.stdout, re.M)
    assert s, r.stdout
    sv = httpx.get(f"{daemon.base}/api/solves/{s.group(1)}").json()
    assert sv["status"] == "done" and [i["id"] for i in sv["inputs"]] == [int(m.group(1))]
    # One dataset cannot see 30 parameters: the result says so instead of hiding it.
    assert len(sv["result"]["unobservable"]) > 0


def test_rig_example_refuses_a_url_without_token_and_a_wrong_token(daemon):
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "rig_example.py"),
                        daemon.base + "/"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "no ?token=" in r.stderr
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "rig_example.py"),
                        daemon.base + "/?token=wrong-token-123"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "401" in r.stderr


def test_daemon_stops_cleanly_on_sigterm(tmp_path):
    d = Daemon(tmp_path / "var")
    db = tmp_path / "var" / "benchd.sqlite"
    assert Path(f"{db}-wal").exists()  # open while serving
    rc = d.stop()
    # uvicorn shuts down (lifespan closes storage), then re-raises the signal.
    assert rc in (0, -signal.SIGTERM), rc
    assert db.exists() and not Path(f"{db}-wal").exists()
    out = d.proc.stdout.read() if d.proc.stdout else ""
    assert "Traceback" not in out, out


def test_every_api_path_in_readme_is_in_the_openapi_schema(daemon):
    schema = httpx.get(f"{daemon.base}/openapi.json").json()
    # Template paths: /api/solves/{solve_id} matches /api/solves/{id} and /api/solves/$SID.
    known = [re.sub(r"\{[^}]+\}", "[^/]+", p) for p in schema["paths"]]
    used = set(re.findall(r"(/api/[\w{}$/.-]*\w)", README.read_text()))
    assert "/api/campaigns/import" in used and len(used) >= 8
    for path in used:
        assert any(re.fullmatch(k, path) for k in known), f"README names {path}: not an API path"


def test_fresh_clone_check_parses_and_names_its_options():
    script = ROOT / "scripts" / "fresh-clone-check"
    assert os.access(script, os.X_OK)
    assert subprocess.run(["bash", "-n", str(script)]).returncode == 0
    r = subprocess.run([str(script), "--bogus"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "--skip-test" in r.stderr
