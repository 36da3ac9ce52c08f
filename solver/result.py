"""The one result type of a solve, shared by the estimator and the result file reader.

:class:`SolveResult` is what :func:`solver.estimator.solve` returns, finished: every section
of the result file is computed in the solve (validation and temperature included) and held
as a small frozen record (:mod:`solver.result_sections`), so writing it is serialization
only (:func:`solver.io.result.result_to_dict`) and :func:`solver.io.result.read_result`
gives the same object back from a ``benchd-result/1`` file, like scipy's
``OptimizeResult``: computed once, then only data.  What the caller knows and the solve does
not (the input files' sha256, the options a daemon solve was asked for, the software that
ran it) is stamped with :func:`dataclasses.replace` before writing.

A few members exist only in memory (``observability``, ``Outlier.dof``); a result read from
an old file may lack ``initial``, ``covariance`` or a section: those are typed ``| None``
and the readers and the writer cope.

Parameters the data do not determine (``determined`` false) are kept at their initial value
and have ``sigma`` NaN (``null`` in the file, "not determined" in tables): a number there
would claim a precision the data do not have.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np

from solver.model import HUMAN_UNIT, N_PARAMS, Calibration
from solver.observability import Observability
from solver.result_sections import (
    CampaignSummary,
    GravitySection,
    InputFile,
    NoiseSection,
    RequestedOptions,
    Software,
    TemperatureSection,
    ThermalSection,
    ValidationSection,
)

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
    dof: int = field(default=6, compare=False)  # in memory only (not in the result file)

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
    noise: NoiseSection | None = None
    plates_estimated: Mapping[str, PlateEstimate] = field(default_factory=dict)
    gravity: GravitySection | None = None
    uncertainty_notes: tuple[str, ...] = ()
    # when the campaign asks for temperature coefficients; the calibration is then the one
    # at its reference temperature
    thermal: ThermalSection | None = None
    campaign: CampaignSummary | None = None
    software: Software | None = None  # what computed it (the daemon: what was asked for)
    validation: ValidationSection | None = None  # None: SolveOptions(validation=False)
    temperature: TemperatureSection | None = None  # None: no dataset has temperatures
    inputs: tuple[InputFile, ...] | None = None  # stamped by the caller (with_inputs)
    options: RequestedOptions | None = None  # a daemon solve's requested options

    def with_inputs(self, inputs: Iterable[Mapping[str, Any] | InputFile]) -> SolveResult:
        """This result stamped with the files it was computed from (and their sha256)."""
        return replace(self, inputs=tuple(x if isinstance(x, InputFile) else
                                          InputFile.from_dict(x) for x in inputs))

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


@lru_cache(maxsize=1)
def software_stamp() -> Software:
    """The installed benchd's name and version (package metadata, read once)."""
    from importlib import metadata

    try:
        version = metadata.version("benchd")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        version = "unknown"
    return Software("benchd", version)
