"""Simulated devices: operator actions reach the IMU, faults are validated and recorded,
the pty link really goes away and comes back."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from drivers.serial_driver import SerialDriver
from drivers.sim.can_device import SimCanDevice
from drivers.sim.faults import DOWN, FATES, SENT, Faults
from drivers.sim.serial_device import SimSerialDevice


def test_faults_are_validated():
    with pytest.raises(ValueError, match="Faults.flip"):
        Faults(flip=1.5)
    with pytest.raises(ValueError, match="jitter"):
        Faults(jitter=1.0)
    with pytest.raises(ValueError, match="garbage_max"):
        Faults(garbage_max=0)


def test_operator_actions_are_forwarded_and_seen_through_the_driver():
    dev = SimSerialDevice("kvh1750", speed=4.0, seed=3)
    with SerialDriver(dev.path, speed=4.0) as drv:
        dev.start()
        rest = []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            rest.append(drv.read(0.1).rows)
        plate, motion = dev.expected_next()
        assert dev.plate == plate and not dev.moving
        name = dev.start_motion()
        assert name == motion and dev.moving
        with pytest.raises(RuntimeError, match="while moving"):
            dev.sit(plate)
        moving = []
        end = time.monotonic() + 1.5
        while time.monotonic() < end:
            moving.append(drv.read(0.1).rows)
    dev.close()
    rest_g = np.concatenate(rest)["gyro"]
    mov_g = np.concatenate(moving)["gyro"]
    assert rest_g.size and mov_g.size
    # at rest only Earth rate + bias + noise (< 1e-3 rad/s); the motion turns the table
    assert np.abs(rest_g).max() < 1e-3
    assert np.abs(mov_g).max() > 1e-2
    with SimSerialDevice("kvh1750") as other, pytest.raises(ValueError, match="unknown plate"):
        other.sit("no-such-plate")


def test_disconnect_removes_the_path_and_reconnect_restores_it():
    f = Faults(disconnects=((0.5, 1.0),))
    dev = SimSerialDevice("kvh1750", speed=1.0, faults=f)
    with SerialDriver(dev.path) as drv:
        dev.start()
        seen_gone = False
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            drv.read(0.05)
            seen_gone |= not os.path.lexists(dev.path)
        assert seen_gone
        assert os.path.lexists(dev.path) and drv.connected
        assert drv.counters.reconnects == 1
    dev.close()
    assert not os.path.lexists(dev.path)
    assert dev.record.disconnects == 1


def test_record_summary_adds_up_and_device_time_is_unaffected_by_speed():
    f = Faults(lose=0.05, flip=0.05, duplicate=0.05, invalid=0.05, garbage=0.05)
    dev = SimSerialDevice("fogq", speed=8.0, duration_s=4.0, faults=f, seed=9)
    with SerialDriver(dev.path, format="fogq", speed=8.0) as drv:
        dev.start()
        assert dev.finished.wait(10)
        parts = []
        while (r := drv.read(0.3).rows).size:
            parts.append(r)
        rows = np.concatenate(parts)
    dev.close()
    s = dev.record.summary()
    assert s["samples"] == 4000 == sum(s[name] for name in FATES)
    assert dev.device_time == pytest.approx(4.0)
    assert s["lost"] > 0 and s["corrupt"] > 0 and s["duplicated"] > 0
    assert s["garbage_bytes"] > 0 and s["junk_bytes"] > s["garbage_bytes"]
    # fogq: 32-bit counter; device time = index / rate regardless of speed
    np.testing.assert_allclose(rows["t_device"], (rows["seq"] - rows["seq"][0]) / 1000.0)
    fate = dev.record.fate
    np.testing.assert_array_equal(rows["seq"], np.flatnonzero(fate == SENT))
    # DOWN only before the reader attached (the device waits settle_s after it sees it)
    assert not np.any(fate[rows["seq"][0]:] == DOWN)


def test_can_device_rejects_bad_speed_and_closes_its_bus():
    with pytest.raises(ValueError, match="speed"):
        SimCanDevice("test-sim-bad", speed=0.0)
    dev = SimCanDevice("test-sim-close")
    dev.close()
    assert dev.bus is None
    dev.close()  # idempotent


def test_unread_bytes_are_counted_at_once_also_under_cpu_load():
    """What the device counts as unread before it pulls the cable includes bytes still in
    the pty's flip buffer: without the poll, FIONREAD missed freshly written bytes 2 times
    in 3000 on a loaded host, and a cable pull then lost those frames (test_faults_daemon's
    plate_stop unplug once ended 5 samples early)."""
    import subprocess
    import sys

    dev = SimSerialDevice("kvh1750", seed=3)
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(4)]
    try:
        frame = b"\x5a" * 36
        short = 0
        for _ in range(3000):
            os.write(dev._master, frame)
            short += dev._queued() != len(frame)
            os.read(dev._slave, 4096)
        assert short == 0, f"{short} of 3000 writes not counted at once"
    finally:
        for b in burners:
            b.kill()
            b.wait()
        dev.close()
