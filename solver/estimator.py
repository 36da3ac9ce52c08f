"""Estimator (paper Eq 27-29): stacked weighted least squares over all datasets.

Each dataset gives the end errors e = [psi; v] of navigating it with the current
calibration from its plate pose (the plate attitude and zero velocity are the truth at the
end).  Gauss-Newton relinearizes the analytic sensitivity at every iteration and stops when
every parameter's step is below ``step_tolerance`` of its 1 sigma.  The paper's schedule
(apply 1 % of the WLS correction per run, 600 runs) is available as ``mode="paper"`` and
records the same history, to reproduce its convergence curves (Fig 7-9).

Weights default to the inverse of each dataset's end-error covariance propagated from the
campaign's noise model along its own trajectory (:mod:`solver.sensitivity`), which makes the
formal sigma honest.  ``velocity_only`` drops the attitude rows: the paper's "DCM weight 0"
for benches whose plate cannot be trusted.  Explicit weights may replace the default.

Not converging is reported in the result (``converged``, ``message``); only malformed input
raises.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.campaign import Campaign
from solver.model import HUMAN_UNIT, Calibration
from solver.observability import Observability, analyse
from solver.rotation import log_so3
from solver.sensitivity import linearize
from solver.strapdown import navigate, prepare
from solver.units import ARCSEC

MODES = ("gauss-newton", "paper")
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
    # Explicit weights: one (6, 6) matrix for every dataset, or one per dataset (m, 6, 6);
    # for velocity_only the (3, 3) velocity block is used.  None = inverse noise covariance.
    weights: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.max_iterations < 1 or self.paper_runs < 1:
            raise ValueError("max_iterations and paper_runs must be >= 1")
        if not 0.0 < self.paper_fraction <= 1.0:
            raise ValueError("paper_fraction must be within (0, 1]")


@dataclass(frozen=True)
class Residual:
    file: str
    attitude_arcsec: np.ndarray  # (3,) nav-frame rotation vector of the end attitude error
    velocity_m_s: np.ndarray  # (3,) end velocity, NED


@dataclass(frozen=True)
class SolveResult:
    calibration: Calibration
    initial: Calibration
    sigma: np.ndarray  # (30,) 1 sigma, SI
    covariance: np.ndarray  # (30, 30), SI
    chi2_dof: float
    dof: int
    iterations: int
    converged: bool
    message: str
    unobservable: tuple[str, ...]
    observability: Observability
    history: np.ndarray  # (iterations + 1, 30) parameter vectors, SI
    residuals_before: tuple[Residual, ...]
    residuals_after: tuple[Residual, ...]
    mode: str
    velocity_only: bool

    @property
    def sigma_human(self) -> np.ndarray:
        return self.sigma / HUMAN_UNIT

    @property
    def correction(self) -> np.ndarray:
        return self.calibration.vector - self.initial.vector


class SolveCancelled(Exception):
    """Raised by a progress callback to stop a solve."""


def _weights(campaign: Campaign, options: SolveOptions) -> np.ndarray | None:
    if options.weights is None:
        return None
    W = np.asarray(options.weights, dtype=float)
    m = len(campaign.datasets)
    if W.shape == (6, 6):
        W = np.broadcast_to(W, (m, 6, 6))
    if W.shape != (m, 6, 6) or not np.all(np.isfinite(W)):
        raise ValueError(f"weights must be finite with shape (6, 6) or ({m}, 6, 6), got {W.shape}")
    return W


def _whitener(cov: np.ndarray | None, W: np.ndarray | None, name: str) -> np.ndarray:
    """R with |R e|^2 = e^T W e, W = cov^-1 by default or the explicit weight matrix."""
    if W is None:
        L = np.linalg.cholesky(cov)
        return np.linalg.inv(L)
    evals, evecs = np.linalg.eigh(0.5 * (W + W.T))
    if np.any(evals < -1e-12 * max(float(evals.max()), 1.0)):
        raise ValueError(f"weights for {name} are not positive semi-definite")
    return (evecs * np.sqrt(np.clip(evals, 0.0, None))).T


class _Problem:
    """The stacked least-squares problem of one campaign; raw-data work done once."""

    def __init__(self, campaign: Campaign, options: SolveOptions):
        self.campaign = campaign
        self.sel = slice(3, 6) if options.velocity_only else slice(0, 6)
        self.W = _weights(campaign, options)
        self.plates = [campaign.plate_of(ds).C_nb for ds in campaign.datasets]
        self.prepared = [prepare(ds, campaign.site) for ds in campaign.datasets]
        self.R: list[np.ndarray] | None = None  # whiteners, fixed after the first pass

    def evaluate(
        self, cal: Calibration, jacobian: bool, progress: Progress | None, p0: float, p1: float,
        label: str,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """End errors (m, 6) and, if asked, sensitivities (m, 6, 30) at ``cal``."""
        c = self.campaign
        m = len(c.datasets)
        E = np.empty((m, 6))
        J = np.empty((m, 6, 30)) if jacobian else None
        covs = []
        for d, (ds, prep, C_plate) in enumerate(zip(c.datasets, self.prepared, self.plates,
                                                    strict=True)):
            nav = navigate(ds, cal, C_plate, c.site, prepared=prep)
            E[d, :3] = log_so3(nav.C_end @ C_plate.T)
            E[d, 3:] = nav.v_end
            if jacobian:
                lin = linearize(prep, cal, nav, c.noise, covariance=self.R is None)
                J[d] = lin.jacobian
                covs.append(lin.covariance)
            if progress is not None:
                progress(p0 + (p1 - p0) * (d + 1) / m, f"{label}: dataset {d + 1}/{m}")
        if self.R is None:
            # Weights from the noise covariance along the initial trajectories; the
            # trajectory barely changes with the calibration, so they are kept fixed.
            self.R = [
                _whitener(cov[self.sel, self.sel], None if self.W is None else
                          self.W[d][self.sel, self.sel], c.datasets[d].name)
                for d, cov in enumerate(covs)
            ]
        return E, J

    def whiten(self, E: np.ndarray, J: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        b = np.concatenate([R @ e[self.sel] for R, e in zip(self.R, E, strict=True)])
        A = np.vstack([R @ j[self.sel] for R, j in zip(self.R, J, strict=True)])
        return b, A


def _residuals(campaign: Campaign, E: np.ndarray) -> tuple[Residual, ...]:
    return tuple(
        Residual(ds.name, E[d, :3] / ARCSEC, E[d, 3:].copy())
        for d, ds in enumerate(campaign.datasets)
    )


def solve(
    campaign: Campaign, options: SolveOptions | None = None, progress: Progress | None = None
) -> SolveResult:
    """Estimate the calibration of ``campaign`` (see module docstring).

    The sensitivity is recomputed whenever the previous step exceeded ``relinearize_sigma``
    for some parameter (always at the start); after a smaller step its change is of second
    order in the step.  When converged, the final residuals are the linear prediction at the
    final calibration (the last step is below ``step_tolerance`` sigma, so the prediction
    error is of order step^2); otherwise they are navigated anew."""
    options = options or SolveOptions()
    if not campaign.datasets:
        raise ValueError("campaign has no datasets to solve")
    prob = _Problem(campaign, options)
    unique_plates = list({campaign.plate_of(ds).name: campaign.plate_of(ds)
                          for ds in campaign.datasets}.values())
    cal = campaign.initial_calibration
    history = [cal.vector.copy()]
    n_steps = options.max_iterations if options.mode == "gauss-newton" else options.paper_runs
    span = 1.0 / (n_steps + 1)
    converged = False
    relinearize = True
    J = None
    B: np.ndarray | None = None
    before: tuple[Residual, ...] = ()
    it = 0
    ratio = np.inf
    for it in range(1, n_steps + 1):
        E, J_new = prob.evaluate(cal, relinearize, progress, (it - 1) * span, it * span,
                                 f"iteration {it}")
        if J_new is not None:
            J = J_new
        if it == 1:
            before = _residuals(campaign, E)
        b, A = prob.whiten(E, J)
        A_s = A * HUMAN_UNIT  # columns in human units, so directions compare like with like
        obs, _, _, Vt = analyse(A_s, unique_plates, options.observability_factor, options.rcond)
        if B is None:
            # The observable subspace of the first linearization; unobservable directions stay
            # at the initial calibration for the whole solve (constrained, and reported).
            B = Vt.T
            obs_first = obs
        Ur, sr, Wt = np.linalg.svd(A_s @ B, full_matrices=False)
        G = B @ Wt.T  # (30, rank)
        # Gauss-Newton step in human-unit coordinates, only along observable directions.
        step = (-G @ ((Ur.T @ b) / sr)) * HUMAN_UNIT
        cov = (G / sr**2) @ G.T * np.outer(HUMAN_UNIT, HUMAN_UNIT)
        sigma = np.sqrt(np.diag(cov))
        ratio = float(np.max(np.abs(step) / np.where(sigma > 0, sigma, np.inf)))
        if options.mode == "paper":
            step = options.paper_fraction * step
        cal = cal + step
        history.append(cal.vector.copy())
        relinearize = ratio * (options.paper_fraction if options.mode == "paper" else 1.0) > (
            options.relinearize_sigma
        )
        if ratio < options.step_tolerance:
            converged = True
            break
    if converged:
        E_after = E + J @ step
        b_after = b + A @ step
    else:
        E_after, _ = prob.evaluate(cal, False, progress, 1.0 - span, 1.0, "final residuals")
        b_after = np.concatenate([R @ e[prob.sel] for R, e in zip(prob.R, E_after, strict=True)])
    if progress is not None:
        progress(1.0, "done")
    if obs_first.rank < 30:
        obs = obs_first  # its null directions are the ones the solve kept constrained
    dof = max(b_after.size - obs.rank, 1)
    chi2_dof = float(b_after @ b_after) / dof
    unit = "run" if options.mode == "paper" else "iteration"
    if converged:
        message = f"converged in {it} {unit}(s): every step below {options.step_tolerance} sigma"
    else:
        message = f"not converged after {it} {unit}(s): largest step {ratio:.3g} sigma"
    if obs.rank < 30:
        message += f"; {30 - obs.rank} direction(s) unobservable and constrained"
    return SolveResult(
        calibration=cal,
        initial=campaign.initial_calibration,
        sigma=sigma,
        covariance=cov,
        chi2_dof=chi2_dof,
        dof=dof,
        iterations=it,
        converged=converged,
        message=message,
        unobservable=obs.messages,
        observability=obs,
        history=np.array(history),
        residuals_before=before,
        residuals_after=_residuals(campaign, E_after),
        mode=options.mode,
        velocity_only=options.velocity_only,
    )


def residual_table(residuals: Sequence[Residual]) -> np.ndarray:
    """(m, 6) array [attitude arcsec, velocity m/s] of residuals, for plots and tests."""
    return np.array([np.concatenate([r.attitude_arcsec, r.velocity_m_s]) for r in residuals])
