"""The one result type of a solve, shared by the estimator and the result file reader.

:class:`SolveResult` is what :func:`solver.estimator.solve` returns and what
:func:`solver.io.result.read_result` gives back from a ``benchd-result/1`` file; the reports
(:mod:`solver.io.tables`, :mod:`solver.io.result`) take only this type.  A few members exist
only in memory (``observability``, a result read from an old file may lack ``initial`` or
``covariance``): those are typed ``| None`` and the readers cope.

Parameters the data do not determine (``determined`` false) are kept at their initial value
and have ``sigma`` NaN (``null`` in the file, "not determined" in tables): a number there
would claim a precision the data do not have.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from solver.model import HUMAN_UNIT, N_PARAMS, Calibration
from solver.observability import Observability

VERDICTS = ("ok", "suspect", "not determined")


@dataclass(frozen=True)
class Residual:
    file: str
    attitude_arcsec: np.ndarray  # (3,) nav-frame rotation vector of the end attitude error
    velocity_m_s: np.ndarray  # (3,) end velocity, NED


@dataclass(frozen=True)
class Outlier:
    """One dataset tested by data snooping (see :mod:`solver.snooping`)."""

    file: str
    plate: str
    statistic: float  # r^T S^+ r of its whitened end residual, chi-square with ``dof``
    p_value: float
    excluded: bool
    cause: str
    dof: int = 6

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.file, "plate": self.plate, "statistic": float(self.statistic),
                "p_value": float(self.p_value), "excluded": bool(self.excluded),
                "cause": self.cause}


@dataclass(frozen=True)
class Quality:
    verdict: str  # one of VERDICTS
    reasons: tuple[str, ...]
    chi2_p_value: float

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"quality.verdict must be one of {VERDICTS}, got {self.verdict!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "reasons": list(self.reasons),
                "chi2_p_value": float(self.chi2_p_value)}


@dataclass(frozen=True)
class PlateEstimate:
    """Estimated survey offset of one plate pose (nuisance parameters with a prior)."""

    offset_arcsec: np.ndarray  # (3,) roll, pitch, yaw
    sigma_arcsec: np.ndarray
    declared_sigma_arcsec: np.ndarray
    warning: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"offset_arcsec": [float(x) for x in self.offset_arcsec],
                "sigma_arcsec": [float(x) for x in self.sigma_arcsec],
                "declared_sigma_arcsec": [float(x) for x in self.declared_sigma_arcsec],
                "warning": self.warning}


@dataclass(frozen=True)
class SolveResult:
    calibration: Calibration
    initial: Calibration | None
    sigma: np.ndarray  # (30,) 1 sigma, SI; NaN where not determined
    covariance: np.ndarray | None  # (30, 30), SI; NaN rows/columns where not determined
    chi2_dof: float
    dof: int
    iterations: int
    converged: bool
    message: str
    unobservable: tuple[str, ...]
    history: np.ndarray  # (iterations + 1, 30) parameter vectors, SI
    residuals_before: tuple[Residual, ...]
    residuals_after: tuple[Residual, ...]
    mode: str = "gauss-newton"
    velocity_only: bool = False
    observability: Observability | None = field(default=None, repr=False, compare=False)
    determined: np.ndarray = field(default_factory=lambda: np.ones(N_PARAMS, dtype=bool))
    quality: Quality | None = None
    outliers: tuple[Outlier, ...] = ()
    noise: Mapping[str, Any] | None = None  # the result file's "noise" object
    plates_estimated: Mapping[str, PlateEstimate] = field(default_factory=dict)
    gravity: Mapping[str, Any] | None = None  # the result file's "gravity" object
    uncertainty_notes: tuple[str, ...] = ()
    # the result file's "thermal" object (solver/thermal.py) when the campaign asks for
    # temperature coefficients; the calibration is then the one at its reference temperature
    thermal: Mapping[str, Any] | None = None

    @property
    def sigma_human(self) -> np.ndarray:
        return self.sigma / HUMAN_UNIT

    @property
    def correction(self) -> np.ndarray:
        if self.initial is None:
            raise ValueError("this result has no initial calibration")
        return self.calibration.vector - self.initial.vector

    @property
    def verdict(self) -> str:
        return "ok" if self.quality is None else self.quality.verdict
