"""The control side of a simulated bench: what the daemon may ask of a ``sim://`` device.

A real bench has a technician who moves the IMU; the simulated bench has a simulated IMU that
follows the protocol's transitions instead.  Drivers that carry one implement
:class:`SimControl` (checked with ``isinstance``, like OpenHTF's plug placeholders that require
a subclass), so the daemon never probes attributes to find it.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any


class SimControl(ABC):
    """Operator actions and the time base of a simulated IMU behind a driver."""

    @property
    @abstractmethod
    def plates(self) -> frozenset[str]:
        """Names of the plates the simulated IMU can sit on."""

    @property
    @abstractmethod
    def moving(self) -> bool:
        """True while the simulated IMU still runs a motion (one started for a dataset that
        has since ended keeps running to its end): it cannot sit on a plate until then."""

    @abstractmethod
    def sit(self, plate: str) -> None:
        """Put the IMU on ``plate``, at rest, from the next sample it generates."""

    @abstractmethod
    def start_motion(self, motion: Any = None) -> str:
        """Start ``motion`` (a :class:`solver.plans.DatasetPlan`: the campaign plan's step
        being recorded), else the next motion of its own plan; returns the motion's name."""

    @abstractmethod
    def campaign_fields(self, rate_hz: float | None = None) -> dict[str, Any]:
        """campaign.json fields (no datasets) describing the simulated IMU: site, plates,
        sample kind and rate, noise, a nominal initial calibration."""

    @abstractmethod
    def generated_until(self) -> float:
        """Device time, in the driver's time base (seconds since its first sample), up to
        which the simulated IMU has already generated samples: a command takes effect after
        it (the simulator runs ahead of what the daemon has processed)."""
