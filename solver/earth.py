"""Site and Earth: WGS-84 normal gravity and Earth rate in the NED frame of a stationary bench."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# WGS-84 constants.
OMEGA_IE = 7.292115e-5  # Earth rotation rate [rad/s]
A_WGS84 = 6378137.0  # semi-major axis [m]
F_WGS84 = 1.0 / 298.257223563
E2_WGS84 = F_WGS84 * (2.0 - F_WGS84)
GAMMA_E = 9.7803253359  # normal gravity at the equator [m/s^2]
K_SOMIGLIANA = 0.00193185265241
GM_WGS84 = 3.986004418e14
STANDARD_G = 9.80665  # conventional g, for devices that report in g


def normal_gravity(latitude_rad: float, height_m: float = 0.0) -> float:
    """WGS-84 normal gravity magnitude (Somigliana, with the second-order free-air term)."""
    s2 = np.sin(latitude_rad) ** 2
    g0 = GAMMA_E * (1.0 + K_SOMIGLIANA * s2) / np.sqrt(1.0 - E2_WGS84 * s2)
    m = OMEGA_IE**2 * A_WGS84**2 * A_WGS84 * (1 - F_WGS84) / GM_WGS84
    return float(
        g0
        * (
            1.0
            - 2.0 / A_WGS84 * (1.0 + F_WGS84 + m - 2.0 * F_WGS84 * s2) * height_m
            + 3.0 / A_WGS84**2 * height_m**2
        )
    )


@dataclass(frozen=True)
class Site:
    """A stationary bench site.  ``g_n`` points down (NED), ``omega_ie_n`` is Earth rate in n."""

    latitude_deg: float
    longitude_deg: float = 0.0
    height_m: float = 0.0
    g_n: np.ndarray = field(init=False, repr=False, compare=False)
    omega_ie_n: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ValueError(f"site.latitude_deg must be within [-90, 90], got {self.latitude_deg}")
        lat = np.radians(self.latitude_deg)
        g = normal_gravity(lat, self.height_m)
        object.__setattr__(self, "g_n", np.array([0.0, 0.0, g]))
        object.__setattr__(
            self, "omega_ie_n", np.array([OMEGA_IE * np.cos(lat), 0.0, -OMEGA_IE * np.sin(lat)])
        )

    @property
    def gravity(self) -> float:
        return float(self.g_n[2])
