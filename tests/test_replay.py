"""Replay of raw serial captures and python-can logs equals the live decode; `benchd capture`
writes its file atomically."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from benchd.cli import main as benchd_main
from drivers.can_driver import CanDriver
from drivers.frames import SAMPLE_DTYPE
from drivers.registry import open_driver
from drivers.replay import ReplayDriver
from drivers.serial_driver import SerialDriver
from drivers.sim.can_device import SimCanDevice
from drivers.sim.faults import Faults
from drivers.sim.serial_device import SimSerialDevice

FIELDS = ("seq", "t_device", "gyro", "accel", "temperature", "temperature_accel", "status",
          "valid")
COUNTERS = ("frames", "crc_errors", "bytes_skipped", "resyncs", "gaps", "lost", "duplicates",
            "invalid")


def read_all(drv, dev=None, limit_s=30.0) -> np.ndarray:
    out, quiet = [], 0
    end = time.monotonic() + limit_s
    while time.monotonic() < end and quiet < 3 and not drv.exhausted:
        r = drv.read(timeout=0.1).rows
        out.append(r)
        done = dev is None or dev.finished.is_set()
        quiet = quiet + 1 if (r.size == 0 and done) else 0
    return np.concatenate(out) if out else np.zeros(0, SAMPLE_DTYPE)


def assert_same(live, replay):
    assert live.size == replay.size > 0
    for f in FIELDS:
        np.testing.assert_array_equal(live[f], replay[f], err_msg=f)


@pytest.mark.parametrize("fmt", ["kvh1750", "fogq"])
def test_raw_capture_replays_to_the_live_decode(tmp_path, fmt):
    faults = Faults(flip=0.01, lose=0.01, duplicate=0.01, garbage=0.01, invalid=0.01)
    dev = SimSerialDevice(fmt, speed=5.0, duration_s=4.0, faults=faults, seed=21)
    path = tmp_path / "capture.bin"
    with open(path, "wb") as fh, SerialDriver(dev.path, format=fmt, speed=5.0) as drv:
        drv.add_raw_sink(lambda _t, data: fh.write(data))
        dev.start()
        live = read_all(drv, dev)
        live_c = drv.counters
    dev.close()
    with open_driver(f"replay://{path}?format={fmt}&speed=max") as rp:
        replay = read_all(rp)
        rc = rp.counters
    assert_same(live, replay)
    for name in COUNTERS:
        assert getattr(rc, name) == getattr(live_c, name), name
    assert rc.crc_errors > 0 and rc.lost > 0 and rc.duplicates > 0 and rc.invalid > 0


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_can_log_replays_to_the_live_decode(tmp_path, suffix):
    faults = Faults(drop_message=0.02, dup_message=0.02, flip=0.01, lose=0.01)
    ch = f"test-replay{suffix}"
    dev = SimCanDevice(ch, speed=2.0, duration_s=2.0, faults=faults, seed=8)
    path = tmp_path / f"log{suffix}"
    writer = can.Logger(str(path))
    with CanDriver("virtual", ch, speed=2.0) as drv:
        drv.add_message_sink(lambda _t, msgs: [writer.on_message_received(m) for m in msgs])
        dev.start()
        live = read_all(drv, dev)
        live_c, live_cc = drv.counters, drv.can_counters.as_dict()
    writer.stop()
    dev.close()
    with open_driver(f"replay://{path}") as rp:
        assert isinstance(rp, ReplayDriver) and rp.format == "can"
        replay = read_all(rp)
        assert rp.assembler is not None
        assert rp.assembler.counters.as_dict() == live_cc
        rc = rp.counters
    assert_same(live, replay)
    for name in COUNTERS:
        assert getattr(rc, name) == getattr(live_c, name), name


def test_real_time_replay_is_paced(tmp_path):
    dev = SimSerialDevice("kvh1750", speed=5.0, duration_s=2.0, seed=1)
    path = tmp_path / "c.bin"
    with open(path, "wb") as fh, SerialDriver(dev.path, speed=5.0) as drv:
        drv.add_raw_sink(lambda _t, data: fh.write(data))
        dev.start()
        n_live = read_all(drv, dev).size
    dev.close()
    device_s = n_live / 1000.0
    t0 = time.monotonic()
    with ReplayDriver(path, speed=4.0) as rp:
        n = read_all(rp).size
    wall = time.monotonic() - t0
    assert n == n_live
    assert wall > 0.8 * device_s / 4.0
    t0 = time.monotonic()
    with ReplayDriver(path) as rp:  # speed=max
        assert read_all(rp).size == n_live
    assert time.monotonic() - t0 < wall


def test_benchd_capture_writes_atomically_and_replays(tmp_path, capsys):
    out = tmp_path / "sim.bin"
    rc = benchd_main(["capture", "sim://?speed=4&seed=3", "--out", str(out), "--seconds", "0.8"])
    assert rc == 0 and out.is_file()
    assert [p.name for p in tmp_path.iterdir()] == ["sim.bin"]  # no temp file left
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert '"capture"' in line and '"counters"' in line
    with ReplayDriver(out) as rp:
        rows = read_all(rp)
        c = rp.counters
    assert rows.size > 500 and c.crc_errors == 0 and c.lost == 0
    # CAN capture to .asc
    out2 = tmp_path / "can.asc"
    rc = benchd_main(["capture", "sim://?transport=can&speed=2", "--out", str(out2),
                      "--seconds", "0.5"])
    assert rc == 0
    with ReplayDriver(out2) as rp:
        assert read_all(rp).size > 200


def test_capture_and_replay_errors(tmp_path, capsys):
    rc = benchd_main(["capture", "sim://?speed=4", "--out", str(tmp_path / "x.asc"),
                      "--seconds", "0.2"])
    assert rc == 2 and "CAN log" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())
    rc = benchd_main(["capture", "sim://", "--out", str(tmp_path / "no" / "x.bin"),
                      "--seconds", "0.2"])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
    with pytest.raises(ValueError, match="does not exist"):
        ReplayDriver(tmp_path / "missing.bin")
    (tmp_path / "x.bin").write_bytes(b"")
    with pytest.raises(ValueError, match="needs a .asc/.blf"):
        ReplayDriver(tmp_path / "x.bin", format="can")
