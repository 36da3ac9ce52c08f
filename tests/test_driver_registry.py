"""open_driver(url): every scheme opens the right backend; bad URLs name what is allowed."""

from __future__ import annotations

import time

import numpy as np
import pytest

from drivers.base import DeviceError, Driver
from drivers.can_driver import CanDriver
from drivers.registry import open_driver, parse_url, schemes
from drivers.replay import ReplayDriver
from drivers.serial_driver import SerialDriver
from drivers.sim.can_device import SimCanDevice
from drivers.sim.driver import SimCanDriver, SimSerialDriver
from drivers.sim.serial_device import SimSerialDevice


def first_samples(drv: Driver, n: int = 50, limit_s: float = 10.0) -> np.ndarray:
    out, got = [], 0
    end = time.monotonic() + limit_s
    while got < n and time.monotonic() < end:
        r = drv.read(timeout=0.1).rows
        out.append(r)
        got += r.size
    return np.concatenate(out)


def test_parse_url_options_and_paths():
    p = parse_url("serial:///dev/ttyUSB0?format=kvh1750&baud=921600&gyro=delta")
    assert (p.scheme, p.path) == ("serial", "/dev/ttyUSB0")
    assert p.options == {"format": "kvh1750", "baud": 921600, "gyro": "delta"}
    p = parse_url("can://socketcan/can0?dbc=/x/y.dbc")
    assert (p.host, p.path, p.options) == ("socketcan", "/can0", {"dbc": "/x/y.dbc"})
    p = parse_url("sim://?format=fogq&rate=2000&plan=standard&speed=10&seed=7")
    assert p.options == {"format": "fogq", "rate": 2000.0, "plan": "standard", "speed": 10.0,
                         "seed": 7}
    assert parse_url("replay://a/b.bin?speed=max").options == {"speed": None}
    assert set(schemes()) == {"serial", "can", "sim", "replay"}


@pytest.mark.parametrize(
    "url, match",
    [
        ("tcp://host:1", r"unknown scheme 'tcp'; allowed: serial://, can://, sim://, replay://"),
        ("serial:///dev/x?parity=N", r"unknown option 'parity' for serial://; allowed: baud,"),
        ("sim://?format=nmea", r"format='nmea'; allowed: kvh1750, fogq"),
        ("sim://?rate=fast", r"rate='fast' is not a number"),
        ("sim://?speed=0", r"speed='0' must be > 0"),
        ("serial:///dev/x?baud=9600.5", r"baud='9600.5' is not an integer"),
        ("sim://?seed=1&seed=2", r"option 'seed' given twice"),
        ("replay://x.bin?speed=-1", r"speed='-1' must be > 0"),
    ],
)
def test_bad_urls_say_what_is_allowed(url, match):
    with pytest.raises(ValueError, match=match):
        open_driver(url)


def test_backend_level_url_errors():
    with pytest.raises(ValueError, match="needs a device path"):
        open_driver("serial://?format=kvh1750")
    with pytest.raises(ValueError, match="can://INTERFACE/CHANNEL"):
        open_driver("can://virtual")
    with pytest.raises(ValueError, match="options only"):
        open_driver("sim://somewhere")
    with pytest.raises(ValueError, match="transport=can carries format=fogq only"):
        open_driver("sim://?transport=can&format=kvh1750")


def test_serial_scheme_opens_a_pty_device():
    dev = SimSerialDevice("fogq", speed=4.0)
    with open_driver(f"serial://{dev.path}?format=fogq&baud=921600&rate=1000") as drv:
        assert isinstance(drv, SerialDriver) and drv.format == "fogq" and drv.baud == 921600
        dev.start()
        rows = first_samples(drv)
        assert rows.size >= 50 and drv.sample_kind == "increment"
        assert drv.status()["url"].startswith("serial://")
    dev.close()


def test_sim_scheme_serial_and_can():
    with open_driver("sim://?format=kvh1750&rate=1000&plan=standard&speed=4&seed=3") as drv:
        assert isinstance(drv, SimSerialDriver)
        rows = first_samples(drv)
        assert rows.size >= 50 and np.all(rows["valid"])
        assert drv.device.plate == drv.device.expected_next()[0]
        dev = drv.device
    assert dev._thread is not None and not dev._thread.is_alive()  # closing stops the device
    with open_driver("sim://?gyro=delta&speed=4&seed=3") as drv:  # KVH =ROTFMT,DELTA
        assert drv.sample_kind == "increment"
        inc = first_samples(drv)
        assert np.abs(inc["accel"][:, 2]).mean() == pytest.approx(9.79e-3, rel=0.01)  # g * 1 ms
    with open_driver("sim://?transport=can&speed=2&seed=1") as drv:
        assert isinstance(drv, SimCanDriver)
        assert first_samples(drv).size >= 50


def test_can_virtual_scheme_reads_a_device_on_that_channel():
    with open_driver("can://virtual/test-registry-bus?rate=1000") as drv:
        assert isinstance(drv, CanDriver) and drv.channel == "test-registry-bus"
        dev = SimCanDevice("test-registry-bus", speed=2.0)
        dev.start()
        rows = first_samples(drv)
        dev.close()
    assert rows.size >= 50 and drv.counters.frames == drv.can_counters.samples


def test_can_socketcan_without_hardware_is_a_device_error():
    try:
        drv = open_driver("can://socketcan/benchd-missing0")
    except DeviceError as err:
        assert "cannot open CAN bus" in str(err) and err.__cause__ is not None
    else:  # pragma: no cover - only on a machine with such an interface
        drv.close()
        pytest.skip("a socketcan interface benchd-missing0 exists here")


def test_replay_scheme(tmp_path):
    dev = SimSerialDevice("kvh1750", speed=5.0, duration_s=3.0)
    path = tmp_path / "c.bin"
    with open(path, "wb") as fh, SerialDriver(dev.path, speed=5.0) as drv:
        drv.add_raw_sink(lambda _t, d: fh.write(d))
        dev.start()
        dev.finished.wait(10)
        n_live = 0
        while (r := drv.read(0.3)).size:
            n_live += r.size
    dev.close()
    with open_driver(f"replay://{path}?format=kvh1750&speed=max") as rp:
        assert isinstance(rp, ReplayDriver)
        n = 0
        while not rp.exhausted:
            n += rp.read(0.1).size
        assert rp.read(0.1).size == 0  # exhausted: returns at once, empty
    assert n == n_live > 0
