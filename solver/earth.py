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
NORMAL_GRAVITY_FORMULA = (
    "WGS-84 normal gravity (Somigliana closed form, second-order free-air term)")
ASSUMED_GRAVITY_SIGMA_MGAL = 5.0  # uncertainty assumed for normal gravity (not surveyed)
SURVEYED_GRAVITY_SIGMA_MGAL = 0.1  # default 1 sigma of a surveyed value without its own
MGAL = 1e-5  # m/s^2
_ARCSEC = np.pi / (180.0 * 3600.0)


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
    """A stationary bench site.  ``g_n`` points down (NED), ``omega_ie_n`` is Earth rate in n.

    ``gravity_m_s2``: surveyed gravity magnitude at the IMU's reference point (None: normal
    gravity at latitude and height).  ``deflection_arcsec``: (xi, eta), deflection of the
    vertical, positive when the plumb-line *up* direction leans north (xi) / east (eta) of
    the ellipsoidal normal, so g_n = |g| (-xi, -eta, 1) to first order.
    ``gravity_sigma_mgal``: 1 sigma of the gravity magnitude (None: the default for its
    source, see :meth:`gravity_sigma`)."""

    latitude_deg: float
    longitude_deg: float = 0.0
    height_m: float = 0.0
    gravity_m_s2: float | None = None
    gravity_sigma_mgal: float | None = None
    deflection_arcsec: tuple[float, float] | None = None
    g_n: np.ndarray = field(init=False, repr=False, compare=False)
    omega_ie_n: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not -90.0 <= self.latitude_deg <= 90.0:
            raise ValueError(f"site.latitude_deg must be within [-90, 90], got {self.latitude_deg}")
        lat = np.radians(self.latitude_deg)
        if self.gravity_m_s2 is not None and not 9.7 <= self.gravity_m_s2 <= 9.9:
            raise ValueError(f"site.gravity_m_s2 must be within [9.7, 9.9] m/s^2, got "
                             f"{self.gravity_m_s2}")
        if self.gravity_sigma_mgal is not None and not self.gravity_sigma_mgal >= 0.0:
            raise ValueError("site.gravity_sigma_mgal must be >= 0")
        g = normal_gravity(lat, self.height_m) if self.gravity_m_s2 is None else float(
            self.gravity_m_s2)
        xi, eta = (0.0, 0.0) if self.deflection_arcsec is None else (
            float(self.deflection_arcsec[0]) * _ARCSEC, float(self.deflection_arcsec[1]) * _ARCSEC)
        down = np.array([-xi, -eta, 1.0])
        object.__setattr__(self, "g_n", g * down / np.linalg.norm(down))
        object.__setattr__(
            self, "omega_ie_n", np.array([OMEGA_IE * np.cos(lat), 0.0, -OMEGA_IE * np.sin(lat)])
        )

    @property
    def gravity(self) -> float:
        return float(np.linalg.norm(self.g_n))

    @property
    def surveyed(self) -> bool:
        return self.gravity_m_s2 is not None

    def gravity_sigma(self, assumed_mgal: float = ASSUMED_GRAVITY_SIGMA_MGAL) -> float:
        """1 sigma of |g| in m/s^2: the declared one, else the surveyed default, else the
        uncertainty assumed for normal gravity."""
        if self.gravity_sigma_mgal is not None:
            return self.gravity_sigma_mgal * MGAL
        return (SURVEYED_GRAVITY_SIGMA_MGAL if self.surveyed else assumed_mgal) * MGAL
