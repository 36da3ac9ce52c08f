"""The options of a solve, its progress callback and its cancellation (:mod:`solver.estimator`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from solver.temperature import DEFAULT_MAX_SPAN_C

__all__ = ["MODES", "NOISE_SOURCES", "P_FIRST_FIT", "P_SCAN", "Progress", "SolveCancelled",
           "SolveOptions"]

MODES = ("gauss-newton", "paper")
NOISE_SOURCES = ("measured", "declared")
Progress = Callable[[float, str], None]


@dataclass(frozen=True)
class SolveOptions:
    mode: str = "gauss-newton"
    velocity_only: bool = False
    max_iterations: int = 10
    step_tolerance: float = 1e-3  # in units of each parameter's 1 sigma
    paper_runs: int = 600
    paper_fraction: float = 0.01
    relinearize_sigma: float = 1.0  # recompute the sensitivity after steps above this
    observability_factor: float = 10.0
    rcond: float = 1e-9
    # A direction whose 1 sigma exceeds this times the median is not determined.
    undetermined_factor: float = 1e3
    # Explicit weights: one (6, 6) matrix for every dataset, or one per dataset (m, 6, 6);
    # for velocity_only the (3, 3) velocity block is used.  None = inverse noise covariance.
    weights: np.ndarray | None = field(default=None, compare=False)
    noise: str = "measured"  # weights from the rest-window noise, or campaign.json's
    keep_outliers: bool = False
    outlier_alpha: float = 1e-3  # family-wise, Bonferroni-corrected over the datasets
    max_outliers: int = 3
    chi2_alpha: float = 1e-3  # global chi-square test level for the verdict
    assumed_gravity_sigma_mgal: float = 5.0  # normal gravity (not surveyed)
    max_temperature_span_c: float = DEFAULT_MAX_SPAN_C  # beyond it: a reason (informational)
    # The validation step (solver.validation): the longest dataset navigated once more with
    # the initial and the estimated calibration; False leaves the result without it.
    validation: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.noise not in NOISE_SOURCES:
            raise ValueError(f"noise must be one of {NOISE_SOURCES}, got {self.noise!r}")
        if self.max_iterations < 1 or self.paper_runs < 1:
            raise ValueError("max_iterations and paper_runs must be >= 1")
        if not 0.0 < self.paper_fraction <= 1.0:
            raise ValueError("paper_fraction must be within (0, 1]")
        if not 0.0 < self.outlier_alpha < 1.0 or not 0.0 < self.chi2_alpha < 1.0:
            raise ValueError("outlier_alpha and chi2_alpha must be within (0, 1)")
        if self.max_outliers < 0 or not self.assumed_gravity_sigma_mgal >= 0.0:
            raise ValueError("max_outliers and assumed_gravity_sigma_mgal must be >= 0")
        if not self.max_temperature_span_c > 0.0:
            raise ValueError("max_temperature_span_c must be > 0")


# Share of the progress bar for the scan (reading the datasets) and the first fit; re-fits
# after excluding outliers share the rest.
P_SCAN = 0.1
P_FIRST_FIT = 0.97


class SolveCancelled(Exception):
    """Raised by a progress callback to stop a solve."""

