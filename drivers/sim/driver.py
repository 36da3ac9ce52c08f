"""``sim://``: a simulated device plus the real driver reading it.

The serial transport opens :class:`drivers.sim.serial_device.SimSerialDevice` (a pty) and
reads it with :class:`drivers.serial_driver.SerialDriver`; the CAN transport puts a
:class:`drivers.sim.can_device.SimCanDevice` on a private python-can virtual channel read by
:class:`drivers.can_driver.CanDriver`.  Both drivers implement
:class:`drivers.sim.control.SimControl`, the daemon's way to move the simulated IMU (``sit``,
``start_motion``); the device itself is ``driver.device`` (tests inject faults there).
Closing the driver stops the device too.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from drivers.can_driver import CanDriver
from drivers.serial_driver import SerialDriver
from drivers.sim.can_device import SimCanDevice
from drivers.sim.control import SimControl
from drivers.sim.device import _PacedDevice
from drivers.sim.faults import SENT, Faults
from drivers.sim.serial_device import SimSerialDevice
from drivers.url import FORMATS, GYRO_OUTPUTS, Option, ParsedUrl, choice, integer, number, text

_channels = itertools.count()


class _SimDriverControl(SimControl):
    """SimControl of a driver reading its own simulated device."""

    device: _PacedDevice
    _sim_t0: float | None = None

    @property
    def plates(self) -> frozenset[str]:
        return frozenset(self.device.imu.plates)

    @property
    def moving(self) -> bool:
        return self.device.moving

    def sit(self, plate: str) -> None:
        self.device.sit(plate)

    def start_motion(self, motion: Any = None) -> str:
        return self.device.start_motion(motion)

    def campaign_fields(self, rate_hz: float | None = None) -> dict[str, Any]:
        return dict(self.device.imu.campaign_fields(rate_hz=rate_hz))

    def generated_until(self) -> float:
        return self.device.device_time - self._first_sample_time()

    def _first_sample_time(self) -> float:
        """Simulator time of the driver's first sample: the driver counts device time from
        the first sample it received, the simulator from its own start (samples sent before
        the port was opened never reached the driver)."""
        if self._sim_t0 is None:
            sent = np.flatnonzero(self.device.record.fate == SENT)
            if not sent.size:
                return 0.0
            self._sim_t0 = float(sent[0]) / self.device.rate_hz
        return self._sim_t0


class SimSerialDriver(_SimDriverControl, SerialDriver):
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


class SimCanDriver(_SimDriverControl, CanDriver):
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


# URL options -> open_sim keywords (the defaults are open_sim's).
OPTIONS: dict[str, Option] = {
    "transport": Option("transport", choice("transport", ("serial", "can"))),
    "format": Option("format", choice("format", FORMATS)),
    "rate": Option("rate_hz", number("rate")),
    "speed": Option("speed", number("speed")),
    "plan": Option("plan", text),
    "seed": Option("seed", integer("seed")),
    "baud": Option("baud", integer("baud")),
    "gyro": Option("gyro", choice("gyro", GYRO_OUTPUTS)),
    "drift_limit_ppm": Option("driver_drift_limit_ppm", number("drift_limit_ppm")),
}


def from_url(url: str, p: ParsedUrl, **kw: Any) -> SimSerialDriver | SimCanDriver:
    """``sim://?format=kvh1750&rate=1000&plan=standard&speed=1&seed=N[&transport=can]``"""
    if p.host or p.path.strip("/"):
        raise ValueError(f"driver URL {url!r}: sim:// takes options only, e.g. sim://?rate=1000")
    opts = dict(p.keywords)
    if opts.get("transport") == "can":
        if opts.setdefault("format", "fogq") != "fogq":
            raise ValueError(f"driver URL {url!r}: transport=can carries format=fogq only")
    return open_sim(url=url, **{**opts, **kw})
