"""A pose of the alignment plate, and the three standard poses.

A leaf of the solver: the campaign (:mod:`solver.campaign`), the plans (:mod:`solver.plans`)
and the plan files (:mod:`solver.io.plan`) all name plates, and none of them is needed to
say what a plate is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.rotation import plate_dcm


@dataclass(frozen=True)
class Plate:
    """A pose of the alignment plate; ``C_nb = Rz(yaw) Ry(pitch) Rx(roll)``."""

    name: str
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    # 1 sigma of this pose's survey [roll, pitch, yaw] in arcsec, common to all its datasets;
    # None: the pose is taken as exact (no nuisance parameters).
    sigma_arcsec: tuple[float, float, float] | None = None

    @property
    def C_nb(self) -> np.ndarray:
        return plate_dcm(self.roll_deg, self.pitch_deg, self.yaw_deg)

    def euler_to_rotvec(self) -> np.ndarray:
        """(3, 3): nav-frame rotation vector of small [roll, pitch, yaw] increments (rad),
        C_nb = Rz(yaw) Ry(pitch) Rx(roll): d C C^T = [(z dy + Rz y dp + Rz Ry x dr) x]."""
        r, p, y = np.radians([self.roll_deg, self.pitch_deg, self.yaw_deg])
        cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
        x_axis = np.array([cy * cp, sy * cp, -sp])  # Rz Ry e_x
        y_axis = np.array([-sy, cy, 0.0])  # Rz e_y
        return np.column_stack([x_axis, y_axis, [0.0, 0.0, 1.0]])


# The three standard poses: their verticals span the body axes, so every parameter is seen.
PLATES: dict[str, Plate] = {
    "level": Plate("level", 0.0, 0.0, 0.0),
    "side": Plate("side", 90.0, 0.0, 0.0),
    "nose": Plate("nose", 0.0, 90.0, 0.0),
}
