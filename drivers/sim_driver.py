"""``sim://``: a simulated device plus the real driver reading it.

The serial transport opens :class:`drivers.sim_device.SimSerialDevice` (a pty) and reads it
with :class:`drivers.serial_driver.SerialDriver`; the CAN transport puts a
:class:`drivers.sim_device.SimCanDevice` on a private python-can virtual channel read by
:class:`drivers.can_driver.CanDriver`.  The device is reachable as ``driver.device`` so the
daemon's simulated bench can drive it (``sit``, ``start_motion``, ``move_now``); closing the
driver stops the device too.
"""

from __future__ import annotations

import itertools
from typing import Any

from drivers.can_driver import CanDriver
from drivers.serial_driver import SerialDriver
from drivers.sim_device import Faults, SimCanDevice, SimSerialDevice

_channels = itertools.count()


class SimSerialDriver(SerialDriver):
    """SerialDriver on the pty of its own simulated device."""

    def __init__(self, device: SimSerialDevice, **kw: Any) -> None:
        self.device = device
        try:
            super().__init__(device.path, **kw)
        except BaseException:
            device.close()
            raise

    def _close_internal(self) -> None:
        super()._close_internal()
        self.device.close()


class SimCanDriver(CanDriver):
    """CanDriver on the virtual channel of its own simulated device."""

    def __init__(self, device: SimCanDevice, **kw: Any) -> None:
        self.device = device
        try:
            super().__init__("virtual", device.channel, **kw)
        except BaseException:
            device.close()
            raise

    def _close_internal(self) -> None:
        super()._close_internal()
        self.device.close()


def open_sim(
    *,
    transport: str = "serial",
    format: str = "kvh1750",
    rate_hz: float = 1000.0,
    speed: float = 1.0,
    plan: str = "standard",
    seed: int = 0,
    baud: int = 921600,
    gyro: str = "rate",
    faults: Faults | None = None,
    start: bool = True,
    url: str | None = None,
    **kw: Any,
) -> SimSerialDriver | SimCanDriver:
    """A started simulated device and the driver reading it.  Extra keywords go to the
    device (``rate_error_ppm``, ``duration_s``, ``imu``) or, prefixed ``driver_``, to the
    driver (e.g. ``driver_clock_span_s``)."""
    drv_kw = {k[len("driver_"):]: v for k, v in kw.items() if k.startswith("driver_")}
    dev_kw = {k: v for k, v in kw.items() if not k.startswith("driver_")}
    common = {"rate_hz": rate_hz, "speed": speed, "url": url, **drv_kw}
    drv: SimSerialDriver | SimCanDriver
    if transport == "serial":
        dev = SimSerialDevice(format, baud=baud, gyro=gyro, rate_hz=rate_hz, speed=speed,
                              plan=plan, seed=seed, faults=faults, **dev_kw)
        drv = SimSerialDriver(dev, format=format, baud=baud, gyro=gyro, **common)
    elif transport == "can":
        name = f"benchd-sim-{next(_channels)}"
        cdev = SimCanDevice(name, rate_hz=rate_hz, speed=speed, plan=plan, seed=seed,
                            faults=faults, **dev_kw)
        drv = SimCanDriver(cdev, **common)
    else:
        raise ValueError(f"sim transport {transport!r}; allowed: serial, can")
    if start:
        drv.device.start()
    return drv


def from_url(url: str, p: Any, **kw: Any) -> SimSerialDriver | SimCanDriver:
    """``sim://?format=kvh1750&rate=1000&plan=standard&speed=1&seed=N[&transport=can]``"""
    o = p.options
    if p.host or p.path.strip("/"):
        raise ValueError(f"driver URL {url!r}: sim:// takes options only, e.g. sim://?rate=1000")
    transport = o.get("transport", "serial")
    if transport == "can" and o.get("format", "fogq") != "fogq":
        raise ValueError(f"driver URL {url!r}: transport=can carries format=fogq only")
    if "drift_limit_ppm" in o:
        kw.setdefault("driver_drift_limit_ppm", o["drift_limit_ppm"])
    return open_sim(
        transport=transport,
        format=o.get("format", "kvh1750"),
        rate_hz=o.get("rate", 1000.0),
        speed=o.get("speed", 1.0),
        plan=o.get("plan", "standard"),
        seed=o.get("seed", 0),
        baud=o.get("baud", 921600),
        gyro=o.get("gyro", "rate"),
        url=url,
        **kw,
    )
