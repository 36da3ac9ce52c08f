"""The limits of the dataset protocol (:mod:`benchd.protocol`): device-time seconds and counts.

The defaults of the two limits a calibration plan is designed against (``min_rest_s``,
``max_motion_s``) are the solver's plan limits (:mod:`solver.plan_limits`), written once.
"""

from __future__ import annotations

from dataclasses import dataclass

from solver.plan_limits import MAX_MOTION_S, MIN_REST_S


@dataclass(frozen=True)
class ProtocolConfig:
    """Protocol limits, device-time seconds and sample counts.  The defaults of the limits a
    plan is checked against (``min_rest_s``, ``max_motion_s``) are the solver's plan limits
    (:mod:`solver.plan_limits`)."""

    min_rest_s: float = MIN_REST_S
    rest_timeout_s: float = 60.0
    motion_start_timeout_s: float = 30.0
    max_motion_s: float = MAX_MOTION_S
    max_gaps: int = 0
    max_crc_errors: int = 0
    max_invalid: int = 0
    max_bus_errors: int = 0  # CAN error frames except bus-off (an outage)
    # Device clock against host time: a clock off by d ppm scales every rate and increment's
    # time base by d ppm (a KVH unit ran 962 Hz for 1000 Hz: -38000 ppm).
    max_clock_drift_ppm: float = 2000.0

    def __post_init__(self) -> None:
        for name in ("min_rest_s", "rest_timeout_s", "motion_start_timeout_s", "max_motion_s",
                     "max_clock_drift_ppm"):
            v = getattr(self, name)
            if not v > 0:
                raise ValueError(f"protocol.{name} must be > 0 seconds, got {v!r}")
        for name in ("max_gaps", "max_crc_errors", "max_invalid", "max_bus_errors"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 0):
                raise ValueError(f"protocol.{name} must be an integer >= 0, got {v!r}")
        if self.rest_timeout_s < self.min_rest_s:
            raise ValueError(
                f"protocol.rest_timeout_s ({self.rest_timeout_s}) must be >= "
                f"protocol.min_rest_s ({self.min_rest_s})"
            )
