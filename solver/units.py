"""Human units, used only at the edges (reports, tables, certificates)."""

from __future__ import annotations

import numpy as np

ARCSEC = np.pi / (180.0 * 3600.0)  # rad per arcsec
DEG_PER_H = np.pi / 180.0 / 3600.0  # rad/s per deg/h
UG = 9.80665e-6  # m/s^2 per micro-g (conventional g)
PPM = 1e-6
MM = 1e-3
DEG_PER_SQRT_H = np.pi / 180.0 / 60.0  # rad/sqrt(s) per deg/sqrt(h)
M_PER_S_PER_SQRT_H = 1.0 / 60.0  # m/s/sqrt(s) per m/s/sqrt(h)

# Per parameter group: (unit label, SI value of one human unit).
GROUP_UNITS: dict[str, tuple[str, float]] = {
    "gyro_scale": ("ppm", PPM),
    "gyro_misalignment": ("arcsec", ARCSEC),
    "gyro_bias": ("deg/h", DEG_PER_H),
    "gyro_quadratic": ("ppm per rad/s", PPM),
    "accel_scale": ("ppm", PPM),
    "accel_misalignment": ("arcsec", ARCSEC),
    "accel_bias": ("ug", UG),
    "accel_lever_arm": ("mm", MM),
}
