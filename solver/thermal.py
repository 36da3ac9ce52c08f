"""Thermal calibration: each parameter's temperature coefficients (issue 14 item 4).

Model, per parameter i of the 30 (SI; scale factors as S, so a coefficient of S is the
coefficient of S - 1)::

    k_i(T) = k0_i + k1_i (T - T0) [+ k2_i (T - T0)^2]

T0 is the campaign's ``thermal.reference_temp_c`` (default: the mean of the datasets' mean
temperatures, which decorrelates k0 from k1).  The solve's calibration is then k0, the
calibration *at T0*; the coefficients are in the result's ``thermal`` section.

Estimation: dataset d sits at its mean temperature T_d (its ``temp_c`` column), so to first
order its end errors are e_d(k0) + J_d (k1 dT_d + k2 dT_d^2), dT_d = T_d - T0, with J_d the
estimator's own sensitivity.  The coefficients are therefore linear columns dT_d^p J_d beside
the calibration's, carried by the estimator as nuisance parameters (like plate survey
offsets: eliminated in each step, re-linearized with J, residuals updated linearly), in
human units per degC^p with a weak zero-mean prior (``PRIOR`` below, >= 100x the
coefficients of real FOG / Q-Flex units) that keeps an unobservable coefficient finite: its
sigma then stays at the prior, and a coefficient whose sigma the data do not shrink to below
``DETERMINED_FRACTION`` of the prior is *not determined* (no value, no sigma; a reason says
so), never a tiny sigma.  The within-dataset temperature change (a ramp) is left to the mean:
not modelled is k1 x the deviation from the mean inside one dataset (half the ramp across it)
weighted by when each parameter is seen, small beside k1 x the spread of the datasets' means
when that spread is large (tested up to 60 degC/h: 0.9 degC across a 56 s dataset).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from solver.model import HUMAN_LABEL, HUMAN_UNIT, N_PARAMS, PARAM_GROUPS, PARAM_NAMES
from solver.result_sections import ThermalCoefficient, ThermalSection

ORDERS = (1, 2)
DEFAULT_MIN_SPAN_C = 5.0
THERMAL_NOTE = "thermal coefficients"  # how the thermal reasons start (quality reasons)
# Prior 1 sigma per group, human units per degC (the same number per degC^2 for k2).
PRIOR = {"gyro_scale": 1e4, "gyro_misalignment": 1e4, "gyro_bias": 1e2, "gyro_quadratic": 1e4,
         "accel_scale": 1e4, "accel_misalignment": 1e4, "accel_bias": 1e5,
         "accel_lever_arm": 1e3}
DETERMINED_FRACTION = 0.1
# Unit labels at the edges: "ppm" -> "ppm/degC" etc.
_LABELS = {"ppm": "ppm", "arcsec": "arcsec", "deg/h": "(deg/h)", "ug": "ug", "mm": "mm",
           "ppm per rad/s": "(ppm per rad/s)"}


@dataclass(frozen=True)
class ThermalOptions:
    """campaign.json ``thermal``: ``{"order": 1 | 2, "reference_temp_c": T0 (optional),
    "min_span_c": (optional, default 5)}``."""

    order: int = 1
    reference_temp_c: float | None = None
    min_span_c: float = DEFAULT_MIN_SPAN_C

    def __post_init__(self) -> None:
        if self.order not in ORDERS:
            raise ValueError(f"thermal.order: expected one of {list(ORDERS)}, got {self.order!r}")
        if self.reference_temp_c is not None and not np.isfinite(self.reference_temp_c):
            raise ValueError("thermal.reference_temp_c: must be finite")
        if not self.min_span_c > 0:
            raise ValueError(f"thermal.min_span_c: must be > 0, got {self.min_span_c!r}")

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"order": self.order, "min_span_c": self.min_span_c}
        if self.reference_temp_c is not None:
            out["reference_temp_c"] = self.reference_temp_c
        return out


def unit_label(i: int, power: int) -> str:
    """Human unit of coefficient k<power> of parameter i, e.g. 'ppm/degC', 'ug/degC^2'."""
    base = _LABELS.get(HUMAN_LABEL[i], f"({HUMAN_LABEL[i]})")
    return f"{base}/degC" + ("" if power == 1 else f"^{power}")


@dataclass(frozen=True)
class ThermalDesign:
    """The coefficient columns of one campaign's solve: nuisance columns ``cols`` after the
    plate offsets', in human units per degC^p, k1 block then k2 block, 30 each."""

    options: ThermalOptions
    reference_c: float
    dT: np.ndarray  # (m,) dataset mean temperature - T0
    span_c: float  # max - min of the dataset mean temperatures
    first: int  # first nuisance column

    @property
    def q(self) -> int:
        return N_PARAMS * self.options.order

    @property
    def cols(self) -> slice:
        return slice(self.first, self.first + self.q)

    @property
    def prior_sigma(self) -> np.ndarray:
        one = np.array([PRIOR[g] for g in PARAM_GROUPS])
        return np.tile(one, self.options.order)

    def design(self, active: Sequence[int], J: np.ndarray) -> np.ndarray:
        """(m, k, q): d e / d coefficient (human units) for the active datasets' (m, k, 30)
        measurement sensitivity ``J``."""
        dT = self.dT[list(active)]
        Ju = J * HUMAN_UNIT  # per human unit
        return np.concatenate([Ju * (dT ** p)[:, None, None]
                               for p in range(1, self.options.order + 1)], axis=2)


def design_for(datasets: Sequence[Any], options: ThermalOptions | None, first: int
               ) -> ThermalDesign | None:
    """The design of a campaign asking for thermal coefficients (None if it does not).
    Every dataset must carry temperatures: a ValueError names the ones that do not."""
    if options is None:
        return None
    missing = [ds.name for ds in datasets if ds.temperature is None]
    if missing:
        raise ValueError(f"campaign.json thermal asks for temperature coefficients, but "
                         f"{len(missing)} dataset(s) have no temp_c column: "
                         f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}")
    means = np.array([float(np.mean(ds.temperature)) for ds in datasets])
    t0 = float(np.mean(means)) if options.reference_temp_c is None else options.reference_temp_c
    return ThermalDesign(options, t0, means - t0, float(means.max() - means.min()), first)


def section(design: ThermalDesign, nu: np.ndarray, nu_cov: np.ndarray
            ) -> tuple[ThermalSection, list[str]]:
    """The result's ``thermal`` section and its quality notes, from the estimator's
    nuisance estimate and covariance (all nuisance columns; the design's are taken)."""
    x = nu[design.cols]
    sig = np.sqrt(np.clip(np.diag(nu_cov)[design.cols], 0.0, None))
    prior = design.prior_sigma
    det = sig < DETERMINED_FRACTION * prior
    o = design.options
    coeffs = []
    undetermined: list[str] = []
    for p in range(1, o.order + 1):
        block = []
        for i, name in enumerate(PARAM_NAMES):
            j = (p - 1) * N_PARAMS + i
            if not det[j]:
                undetermined.append(f"k{p} {name}")
            block.append((name, ThermalCoefficient(float(x[j]) if det[j] else None,
                                                   float(sig[j]) if det[j] else None,
                                                   unit_label(i, p), bool(det[j]))))
        coeffs.append((f"k{p}", tuple(block)))
    notes = []
    if design.span_c < o.min_span_c:
        notes.append(f"{THERMAL_NOTE} asked (order {o.order}) but the datasets' mean "
                     f"temperatures span only {design.span_c:.2f} deg C (at least "
                     f"{o.min_span_c:g} deg C wanted): record at several temperatures or across "
                     "a thermal ramp")
    if undetermined:
        notes.append(f"{THERMAL_NOTE}: {len(undetermined)} of {det.size} not determined by the "
                     f"temperatures of these datasets (no value reported): "
                     f"{', '.join(undetermined[:6])}{' ...' if len(undetermined) > 6 else ''}")
    sec = ThermalSection(
        o.order, design.reference_c, design.span_c, o.min_span_c,
        tuple((design.dT + design.reference_c).tolist()),
        "k(T) = k0 + k1 (T - T0)" + (" + k2 (T - T0)^2" if o.order == 2 else "")
        + "; k0 is the calibration (at T0); scale coefficients are those of S - 1",
        tuple(coeffs), tuple(notes))
    return sec, notes


def coefficient_vectors(sec: ThermalSection | Mapping[str, Any]
                        ) -> tuple[np.ndarray, np.ndarray]:
    """(values (order, 30), sigmas (order, 30)) in human units, NaN where not determined;
    from the section or its result-file object."""
    if not isinstance(sec, ThermalSection):
        sec = ThermalSection.from_dict(sec)
    rows_v, rows_s = [], []
    for p in range(1, int(sec.order) + 1):
        cs = [sec.coefficient(f"k{p}", n) for n in PARAM_NAMES]
        rows_v.append([np.nan if c.value is None else c.value for c in cs])
        rows_s.append([np.nan if c.sigma is None else c.sigma for c in cs])
    return np.array(rows_v, float), np.array(rows_s, float)
