"""deploy/: the systemd unit verifies and carries its policy, the TOML and env examples load
through the real Settings class, the udev rule and the networkd file have the keys a bench
needs, and the files agree with each other (paths, device name, user, bitrate)."""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchd.serve import add_arguments
from benchd.settings import Settings, load_settings
from drivers.registry import parse_url

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
UNIT = DEPLOY / "benchd.service"


def unit_entries(path: Path) -> list[tuple[str, str, str]]:
    """(section, key, value) of a systemd-style file, repeated keys kept in order."""
    out, section = [], ""
    for n, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if m := re.fullmatch(r"\[([A-Za-z]+)\]", line):
            section = m.group(1)
            continue
        m = re.fullmatch(r"([A-Za-z][A-Za-z0-9]*)=(.*)", line)
        assert m and section, f"{path.name}:{n}: not 'Key=value' inside a [Section]: {raw!r}"
        out.append((section, m.group(1), m.group(2).strip()))
    return out


def values(entries: list[tuple[str, str, str]], section: str, key: str) -> list[str]:
    return [v for s, k, v in entries if s == section and k == key]


def one(entries: list[tuple[str, str, str]], section: str, key: str) -> str:
    vs = values(entries, section, key)
    assert len(vs) == 1, f"[{section}] {key}: expected once, found {vs}"
    return vs[0]


# --- systemd unit ---------------------------------------------------------------------------


def test_unit_has_the_required_policy():
    e = unit_entries(UNIT)
    assert one(e, "Service", "EnvironmentFile") == "-/etc/benchd/benchd.env"
    assert one(e, "Service", "Restart") == "on-failure"
    assert re.fullmatch(r"[1-9]\d*s", one(e, "Service", "RestartSec"))
    assert int(one(e, "Unit", "StartLimitBurst")) >= 3
    assert one(e, "Service", "User") == "benchd"
    assert "dialout" in one(e, "Service", "SupplementaryGroups").split()
    for key, want in [("NoNewPrivileges", "yes"), ("ProtectSystem", "strict"),
                      ("PrivateTmp", "yes"), ("ProtectHome", "yes"),
                      ("DevicePolicy", "closed"), ("CapabilityBoundingSet", "")]:
        assert one(e, "Service", key) == want, key
    assert one(e, "Service", "ReadWritePaths") == "/var/lib/benchd"
    allowed = values(e, "Service", "DeviceAllow")
    assert "char-ttyUSB rw" in allowed and "char-ttyACM rw" in allowed
    assert "AF_CAN" in one(e, "Service", "RestrictAddressFamilies").split()
    assert one(e, "Install", "WantedBy") == "multi-user.target"


def test_unit_execstart_is_a_valid_benchd_serve_command():
    import argparse

    e = unit_entries(UNIT)
    argv = one(e, "Service", "ExecStart").split()
    assert argv[0] == "/opt/benchd/.venv/bin/benchd" and argv[1] == "serve"
    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(argv[2:])  # SystemExit on an unknown option
    assert args.config == Path("/etc/benchd/benchd.toml")
    # What the unit starts writes where the unit lets it: data_dir of the shipped config.
    s = load_settings(DEPLOY / "benchd.toml")
    assert str(s.data_dir) == one(e, "Service", "ReadWritePaths")
    assert one(e, "Service", "WorkingDirectory") == str(s.data_dir)


def test_unit_passes_systemd_analyze_verify(tmp_path):
    # scripts/install-system-deps (run by `make test`) installs systemd-analyze: no skip.
    assert shutil.which("systemd-analyze"), "no systemd-analyze: run scripts/install-system-deps"
    # verify checks that ExecStart exists: point it at this checkout's benchd.
    text = UNIT.read_text().replace("/opt/benchd/.venv/bin/benchd",
                                    str(Path(sys.executable).parent / "benchd"))
    unit = tmp_path / "benchd.service"
    unit.write_text(text)
    r = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True,
                       text=True, timeout=60)
    # verify exits 0 on unknown keys too, printing a warning: any output is a finding.
    lines = [ln for ln in (r.stdout + r.stderr).splitlines() if str(unit) in ln or "benchd" in ln]
    assert r.returncode == 0 and lines == [], r.stdout + r.stderr


# --- settings examples ----------------------------------------------------------------------


def test_toml_example_loads_through_settings_and_binds_localhost():
    s = load_settings(DEPLOY / "benchd.toml")
    assert isinstance(s, Settings)
    assert s.host == "127.0.0.1"
    assert s.data_dir == Path("/var/lib/benchd")
    assert s.device_url is not None and parse_url(s.device_url).scheme == "serial"
    assert s.lab_name  # the certificate names the lab


def test_toml_commented_keys_are_valid_when_uncommented(tmp_path):
    text = (DEPLOY / "benchd.toml").read_text()
    keys = re.findall(r"^# ?([a-z_]+) = ", text, flags=re.M)
    assert "database_url" in keys
    assert set(keys) <= set(Settings.model_fields), set(keys) - set(Settings.model_fields)
    on = tmp_path / "all.toml"
    on.write_text(re.sub(r"^# ?([a-z_]+ = )", r"\1", text, flags=re.M))
    s = load_settings(on)
    assert s.database_url is not None and s.database_url.startswith("postgresql://")


def test_toml_rejects_an_unknown_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((DEPLOY / "benchd.toml").read_text() + '\ndevice = "serial:///dev/x"\n')
    with pytest.raises(ValueError, match="device"):
        load_settings(bad)


def test_env_example_names_real_settings_and_each_value_loads(monkeypatch):
    text = (DEPLOY / "benchd.env").read_text()
    pairs = re.findall(r"^#?(BENCHD_[A-Z_]+)=(.*)$", text, flags=re.M)
    names = {k for k, _ in pairs}
    assert {"BENCHD_DEVICE_URL", "BENCHD_DATABASE_URL", "BENCHD_TOKEN", "BENCHD_HOST"} <= names
    for key, value in pairs:
        field = key.removeprefix("BENCHD_").lower()
        assert field in Settings.model_fields, key
        monkeypatch.setenv(key, value)
        s = load_settings(DEPLOY / "benchd.toml")  # env overrides the TOML file
        got = getattr(s, field)
        assert str(got) == value, (key, got)
        if field == "device_url":
            parse_url(value)
        monkeypatch.delenv(key)
    # Shipped as is (everything commented), the service binds localhost.
    assert not re.search(r"^BENCHD_", text, flags=re.M)


# --- udev and networkd ----------------------------------------------------------------------


def udev_rules(path: Path) -> list[list[tuple[str, str, str]]]:
    """Rules as lists of (key, operator, value); every token must be KEY op "value"."""
    rules = []
    tok = re.compile(r'\s*([A-Z_]+(?:\{[^}]+\})?)\s*(==|!=|\+=|-=|:=|=)\s*"([^"]*)"\s*(,|$)')
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        pos, toks = 0, []
        while pos < len(line):
            m = tok.match(line, pos)
            assert m, f"{path.name}:{n}: bad token at column {pos + 1}: {line[pos:]!r}"
            toks.append(m.groups()[:3])
            pos = m.end()
        rules.append(toks)
    return rules


def test_udev_rule_names_the_ftdi_adapter_and_sets_latency():
    rules = udev_rules(DEPLOY / "99-benchd-imu.rules")
    by_key = [{k: (op, v) for k, op, v in r} for r in rules]
    link = [r for r in by_key if r.get("SYMLINK", ("", ""))[1] == "imu0"]
    assert len(link) == 1
    r = link[0]
    assert r["SUBSYSTEM"] == ("==", "tty") and r["SYMLINK"][0] == "+="
    assert r["ATTRS{idVendor}"] == ("==", "0403")  # FTDI
    assert r["ATTRS{idProduct}"][0] == "==" and r["ATTRS{serial}"][0] == "=="
    assert r["GROUP"] == ("=", "dialout")
    lat = [x for x in by_key if "ATTR{latency_timer}" in x]
    assert len(lat) == 1
    assert lat[0]["ATTR{latency_timer}"] == ("=", "1")
    assert lat[0]["SUBSYSTEM"] == ("==", "usb-serial")
    # Same adapter in both rules (a second FTDI cable is left alone).
    for k in ("ATTRS{idVendor}", "ATTRS{idProduct}", "ATTRS{serial}"):
        assert lat[0][k] == r[k], k
    # The shipped config reads that name.
    s = load_settings(DEPLOY / "benchd.toml")
    assert parse_url(s.device_url).path == "/dev/imu0"


def bitrate(v: str) -> int:
    m = re.fullmatch(r"(\d+(?:\.\d+)?)([KMG]?)", v)
    assert m, f"BitRate={v!r}"
    return int(float(m.group(1)) * {"": 1, "K": 10**3, "M": 10**6, "G": 10**9}[m.group(2)])


def test_can_network_file_brings_up_can0_with_a_bitrate():
    e = unit_entries(DEPLOY / "80-can0.network")
    assert one(e, "Match", "Name") == "can0"
    rate = bitrate(one(e, "CAN", "BitRate"))
    assert rate == 1_000_000
    assert re.fullmatch(r"\d+(ms|s)", one(e, "CAN", "RestartSec"))
    # The README's manual bring-up uses the same bitrate.
    readme = (ROOT / "README.md").read_text()
    assert f"ip link set can0 up type can bitrate {rate}" in readme


def test_deploy_readme_covers_every_file_and_the_lab_note():
    text = (DEPLOY / "README.md").read_text()
    for f in DEPLOY.iterdir():
        if f.name != "README.md":
            assert f"`{f.name}`" in text, f"deploy/README.md does not mention {f.name}"
    for needle in ("BENCHD_DATABASE_URL", "PostgreSQL", "pg_dump", "benchNN", "dialout"):
        assert needle in text, needle


def test_worker_unit_execstart_is_a_valid_benchd_worker_command():
    """deploy/benchd-worker@.service runs `benchd worker` with options it accepts."""
    import argparse
    import shlex

    from benchd.worker_cli import add_arguments as worker_arguments

    text = (DEPLOY / "benchd-worker@.service").read_text()
    (line,) = [ln for ln in text.splitlines() if ln.startswith("ExecStart=")]
    argv = shlex.split(line.removeprefix("ExecStart="))
    assert argv[0] == "/opt/benchd/.venv/bin/benchd" and argv[1] == "worker"
    p = argparse.ArgumentParser()
    worker_arguments(p)
    args = p.parse_args(argv[2:])
    assert args.config == Path("/etc/benchd/benchd.toml") and args.name == "%H-%i"
    assert "KillSignal=SIGTERM" in text  # the solve goes back to the queue at once
