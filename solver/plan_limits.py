"""The protocol limits a calibration plan is designed and checked against: their one home.

The daemon's protocol (``benchd.protocol.ProtocolConfig``) takes its defaults of
``min_rest_s`` and ``max_motion_s`` from here, and ``benchd plan check`` checks plans
against the same values, so the two cannot drift apart.  A leaf: no imports of the solver.
"""

from __future__ import annotations

from dataclasses import dataclass

MIN_REST_S = 5.0  # device-time stillness on the plate before and after the motion [s]
MAX_MOTION_S = 60.0  # "unlocked" to "locked" [s]: the paper's small-error assumption
LOCK_MARGIN_S = 5.0  # time the technician needs to unlock and re-lock [s]


@dataclass(frozen=True)
class PlanLimits:
    """The protocol limits a plan must respect (defaults: the protocol's defaults)."""

    min_rest_s: float = MIN_REST_S
    max_motion_s: float = MAX_MOTION_S
    lock_margin_s: float = LOCK_MARGIN_S
