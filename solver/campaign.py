"""In-memory campaign: site, plates, noise model, initial calibration and datasets.

These are the solver's inputs.  Reading and writing the campaign *directory* (the
``benchd-campaign/1`` contract) lives in :mod:`solver.io.campaign`; this module has no I/O.

Sample timing (both kinds uniformly spaced by h = 1/rate_hz, t = 0 at the dataset start):
``rate``: row j (0-based) is the sample at t = j*h, so N rows span (N-1)*h seconds.
``increment``: row j integrates over (j*h, (j+1)*h] and carries t = (j+1)*h; N rows span N*h.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, overload

import numpy as np

from solver.earth import Site
from solver.model import Calibration
from solver.plans import Plan
from solver.plates import Plate
from solver.units import ARCSEC, DEG_PER_H, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H, UG

if TYPE_CHECKING:
    from solver.thermal import ThermalOptions

SAMPLE_KINDS = ("rate", "increment")
# campaign.json ``noise`` keys of the optional bias-noise terms: field -> (key, SI per unit).
BIAS_NOISE_KEYS = {
    "gyro_bias_instability": ("gyro_bias_instability_deg_per_h", DEG_PER_H),
    "gyro_rate_random_walk": ("gyro_rate_random_walk_deg_per_h_per_sqrt_h", DEG_PER_H / 60.0),
    "accel_bias_instability": ("accel_bias_instability_ug", UG),
    "accel_random_walk": ("accel_random_walk_m_per_s2_per_sqrt_s", 1.0),
}
BIAS_NOISE_FIELDS = tuple(BIAS_NOISE_KEYS)


@dataclass(frozen=True)
class NoiseModel:
    """White-noise model of the campaign, SI: ARW [rad/sqrt(s)], VRW [m/s/sqrt(s)],
    plate repeatability [rad, 1 sigma per axis, constant over one dataset] and the optional
    re-lock repeatability [rad, independent at the start and at the end lock]."""

    arw: float
    vrw: float
    plate_sigma: float
    relock_sigma: float = 0.0
    # Bias noise per body axis (x, y, z), SI; zero = not modelled (:mod:`solver.bias_noise`):
    # bias instability B (the flicker floor of a noise report) [rad/s, m/s^2] and the random
    # walk of the bias K [rad/s/sqrt(s), m/s^2/sqrt(s)].
    gyro_bias_instability: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_rate_random_walk: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_instability: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_random_walk: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name in BIAS_NOISE_FIELDS:
            v = tuple(float(x) for x in getattr(self, name))
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"noise.{name}: expected 3 finite values >= 0, got {v!r}")
            object.__setattr__(self, name, v)

    @property
    def has_bias_noise(self) -> bool:
        return any(any(getattr(self, n)) for n in BIAS_NOISE_FIELDS)

    @classmethod
    def from_human(
        cls, arw_deg_per_sqrt_h: float, vrw_m_per_s_per_sqrt_h: float, plate_arcsec: float
    ) -> NoiseModel:
        return cls(
            arw_deg_per_sqrt_h * DEG_PER_SQRT_H,
            vrw_m_per_s_per_sqrt_h * M_PER_S_PER_SQRT_H,
            plate_arcsec * ARCSEC,
        )

    def to_human(self) -> dict[str, float | list[float]]:
        out: dict[str, float | list[float]] = {
            "arw_deg_per_sqrt_h": self.arw / DEG_PER_SQRT_H,
            "vrw_m_per_s_per_sqrt_h": self.vrw / M_PER_S_PER_SQRT_H,
            "plate_repeatability_arcsec": self.plate_sigma / ARCSEC,
        }
        if self.relock_sigma > 0.0:
            out["relock_repeatability_arcsec"] = self.relock_sigma / ARCSEC
        for name, (key, unit) in BIAS_NOISE_KEYS.items():
            if any(getattr(self, name)):
                out[key] = [x / unit for x in getattr(self, name)]
        return out


# Paper Table 1 noise with a 1 arcsec plate.
TABLE1_NOISE = NoiseModel.from_human(0.01, 0.05, 1.0)


@dataclass(frozen=True)
class Dataset:
    """One plate-to-plate dataset: raw samples of one kind, starting and ending on ``plate``."""

    name: str
    plate: str
    sample_kind: str
    rate_hz: float
    gyro: np.ndarray  # (N, 3) rad/s or rad
    accel: np.ndarray  # (N, 3) m/s^2 or m/s
    temperature: np.ndarray | None = None  # (N,) deg C per sample (the IMU's), if recorded

    def __post_init__(self) -> None:
        if self.sample_kind not in SAMPLE_KINDS:
            raise ValueError(f"{self.name}: sample kind must be one of {SAMPLE_KINDS}")
        g = np.ascontiguousarray(self.gyro, dtype=float)
        a = np.ascontiguousarray(self.accel, dtype=float)
        if g.ndim != 2 or g.shape[1] != 3 or a.shape != g.shape:
            raise ValueError(f"{self.name}: gyro and accel must both have shape (N, 3)")
        object.__setattr__(self, "gyro", g)
        object.__setattr__(self, "accel", a)
        if self.temperature is not None:
            tc = np.ascontiguousarray(self.temperature, dtype=float)
            if tc.shape != (g.shape[0],):
                raise ValueError(f"{self.name}: temperature must have shape ({g.shape[0]},)")
            object.__setattr__(self, "temperature", tc)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def n(self) -> int:
        return self.gyro.shape[0]

    @property
    def duration(self) -> float:
        return (self.n if self.sample_kind == "increment" else self.n - 1) * self.dt

    def times(self) -> np.ndarray:
        """The ``t`` column of the dataset file."""
        j = np.arange(self.n, dtype=float)
        return (j + 1.0) * self.dt if self.sample_kind == "increment" else j * self.dt


class LazyDatasets(Sequence[Dataset]):
    """A campaign's datasets, each loaded by :meth:`_load` when indexed and never kept, so a
    solve holds one at a time (issue 15).  Subclasses give ``entries`` (one per dataset) and
    ``_load(i)``; ``names`` and ``plates`` (solver.dataset_terms.labels) must not load."""

    entries: tuple[Any, ...]

    def __len__(self) -> int:
        return len(self.entries)

    @overload
    def __getitem__(self, i: int) -> Dataset: ...

    @overload
    def __getitem__(self, i: slice) -> list[Dataset]: ...

    def __getitem__(self, i: int | slice) -> Dataset | list[Dataset]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self.entries)
        if not -n <= i < n:
            raise IndexError(f"dataset index {i} out of range ({n} datasets)")
        return self._load(i % n)

    def __iter__(self) -> Iterator[Dataset]:
        return (self._load(k) for k in range(len(self.entries)))

    def _load(self, i: int) -> Dataset:
        raise NotImplementedError


@dataclass(frozen=True)
class Campaign:
    imu_serial: str
    imu_model: str
    site: Site
    sample_kind: str
    sample_rate_hz: float
    plates: Mapping[str, Plate]
    noise: NoiseModel
    initial_calibration: Calibration
    # in memory (a tuple), or read when visited (a LazyDatasets: issue 15)
    datasets: Sequence[Dataset] = field(default_factory=tuple)
    plan: Plan | None = None  # the plan the campaign follows (optional)
    # temperature coefficients to estimate (campaign.json thermal; optional)
    thermal: ThermalOptions | None = None
    # the benchd-noise/1 report (compact) the noise model came from (optional)
    noise_report: Mapping[str, Any] | None = None

    def plate_of(self, ds: Dataset) -> Plate:
        try:
            return self.plates[ds.plate]
        except KeyError:
            raise ValueError(
                f"{ds.name}: unknown plate {ds.plate!r}; campaign plates are {sorted(self.plates)}"
            ) from None
