"""Estimator (paper Eq 27-29): stacked weighted least squares over all datasets.

Each dataset gives the end errors e = [psi; v] of navigating it with the current
calibration from its plate pose (the plate attitude and zero velocity are the truth at the
end).  Gauss-Newton relinearizes the analytic sensitivity at every iteration and stops when
every parameter's step is below ``step_tolerance`` of its 1 sigma.  The paper's schedule
(apply 1 % of the WLS correction per run, 600 runs) is available as ``mode="paper"`` and
records the same history, to reproduce its convergence curves (Fig 7-9).

Weights default to the inverse of each dataset's end-error covariance propagated from the
noise model along its own trajectory (:mod:`solver.sensitivity`), which makes the formal
sigma honest; the noise model is the one measured from the rest windows
(:mod:`solver.rests`) unless ``noise="declared"``.  ``velocity_only`` drops the attitude
rows (the paper's "DCM weight 0" for benches whose plate cannot be trusted) and measures the
velocity at the end of the start rest and the start of the end rest as well as at the end:
their slopes show the tilts the attitude rows would have given, with a closed-form joint
covariance (:func:`_rest_covariance`).  Explicit weights may replace the default (then
velocity-only uses the end velocities only).

A bench departs from the ideal; each departure is modelled or detected here:
plate poses with a declared survey sigma get nuisance offsets with that prior
(:mod:`solver.wls`), the gravity magnitude's uncertainty is carried into the covariance as
a consider parameter, datasets that fail the data-snooping test are excluded one at a time
and the problem re-solved (:mod:`solver.snooping`), and parameters the data do not
determine are kept at their initial value with no sigma.  :mod:`solver.quality` turns it
all into a verdict.

Not converging is reported in the result (``converged``, ``message``); only malformed input
raises.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver import chi2, thermal
from solver.campaign import Campaign, NoiseModel, Plate
from solver.dataset_terms import (
    DatasetPool,
    DatasetScan,
    SerialPool,
    TermsRequest,
    labels,
    scan_dataset,
)
from solver.earth import NORMAL_GRAVITY_FORMULA
from solver.model import HUMAN_UNIT, N_PARAMS, PARAM_NAMES, Calibration
from solver.observability import Observability, analyse
from solver.quality import assess, noise_report, plate_estimates
from solver.rests import pool_rest_blocks
from solver.result import Outlier, Residual, SolveResult
from solver.snooping import BlockTest, block_tests, describe_cause, worst
from solver.temperature import DEFAULT_MAX_SPAN_C, TEMPERATURE_SPAN_NOTE, section_from_conditions
from solver.units import ARCSEC
from solver.wls import Step, determined_basis, linear_solution_map, reduce, wls_step

__all__ = ["MODES", "NOISE_SOURCES", "LinearProblem", "Residual", "SolveCancelled",
           "SolveOptions", "SolveResult", "linear_false_alarms", "linearized", "residual_table",
           "solve"]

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


@dataclass
class _Lin:
    """End errors and measurements of the active datasets at one calibration."""

    E: np.ndarray  # (m, 6) end errors [psi; v], reported in the residuals
    J: np.ndarray | None  # (m, 6, 30)
    P: np.ndarray | None  # (m, 6, 3) plate-offset sensitivity (same offset at both locks)
    Y: np.ndarray  # (m, k) the measurements the solve uses
    JY: np.ndarray | None  # (m, k, 30)
    PY: np.ndarray | None  # (m, k, 3)


def _rest_covariance(times: Sequence[float], noise: NoiseModel, g: float) -> np.ndarray:
    """Joint covariance of the velocity errors at ``times`` (ascending, s from the start).

    At a stationary site the nav-frame specific force is -g_n whatever the rotation, so to
    first order (Earth rate over a minute changes it by < 1e-3) the error state [psi; v]
    moves as psi' = n_g, v' = [g_n x] psi + n_a, with white isotropic n_g, n_a (rotations
    keep them so): the covariance does not depend on the motion.  At t = 0 psi = -eps, the
    start-lock offset (plate repeatability and re-lock seating), v = 0."""
    G = np.array([[0.0, -g, 0.0], [g, 0.0, 0.0], [0.0, 0.0, 0.0]])  # [g_n x], g_n = (0, 0, g)
    a2, v2 = noise.arw**2, noise.vrw**2
    C = np.zeros((6, 6))
    C[:3, :3] = (noise.plate_sigma**2 + noise.relock_sigma**2) * np.eye(3)
    t_prev = 0.0
    states = []
    for t in times:
        tau = t - t_prev
        Phi = np.eye(6)
        Phi[3:, :3] = tau * G
        Q = np.zeros((6, 6))
        Q[:3, :3] = a2 * tau * np.eye(3)
        Q[3:, 3:] = a2 * tau**3 / 3.0 * G @ G.T + v2 * tau * np.eye(3)
        Q[3:, :3] = a2 * tau**2 / 2.0 * G
        Q[:3, 3:] = Q[3:, :3].T
        states.append(Phi)
        C = Phi @ C @ Phi.T + Q
        states[-1] = (Phi, C.copy())
        t_prev = t
    n = len(times)
    out = np.zeros((3 * n, 3 * n))
    # Cross-covariances: Cov(x_j, x_i) = Phi_{j<-i} C_i for j > i.
    for i in range(n):
        Ci = states[i][1]
        out[3 * i:3 * i + 3, 3 * i:3 * i + 3] = Ci[3:, 3:]
        M = Ci
        for j in range(i + 1, n):
            M = states[j][0] @ M
            out[3 * j:3 * j + 3, 3 * i:3 * i + 3] = M[3:, 3:]
            out[3 * i:3 * i + 3, 3 * j:3 * j + 3] = M[3:, 3:].T
    return 0.5 * (out + out.T)


class _Problem:
    """The stacked least-squares problem of one campaign.  Datasets are visited one at a time
    through ``pool`` (:mod:`solver.dataset_terms`): only their small per-pass terms and the
    scan (noise blocks, rest cuts, temperatures) stay between passes."""

    def __init__(self, campaign: Campaign, options: SolveOptions, noise: NoiseModel,
                 scans: Sequence[DatasetScan], pool: DatasetPool):
        self.campaign = campaign
        self.pool = pool
        self.scans = list(scans)
        self.noise = noise
        self.sel = slice(3, 6) if options.velocity_only else slice(0, 6)
        self.W = _weights(campaign, options)
        self.names, plate_names = labels(campaign.datasets)
        self.plate_objs = [_plate(campaign, n, p) for n, p in zip(self.names, plate_names,
                                                                 strict=True)]
        self.plates = [p.C_nb for p in self.plate_objs]
        # Velocity-only: the velocity at the end of the start rest and at the start of the
        # end rest join the end velocity (the rest slopes show the tilts the plate attitude
        # would give), when every dataset has both rests and no explicit weights are given.
        self.rest_cuts: list[tuple[int, int]] | None = None
        self.vo_note = ""
        if options.velocity_only:
            cuts = [sc.rest_cuts for sc in self.scans]
            if self.W is None and all(c is not None for c in cuts):
                self.rest_cuts = cuts  # type: ignore[assignment]
            else:
                self.vo_note = ("velocity only: end velocities only (explicit weights, or a "
                                "dataset without start and end rests)")
        self.mode = "full" if not options.velocity_only else (
            "rests" if self.rest_cuts is not None else "end")
        self.k = {"full": 6, "end": 3, "rests": 9}[self.mode]
        self.R: dict[int, np.ndarray] = {}  # whiteners, fixed after the first pass
        # Nuisance parameters: [roll, pitch, yaw] survey offsets of plates with a sigma.
        names = [p.name for p in {p.name: p for p in self.plate_objs}.values()
                 if p.sigma_arcsec is not None]
        self.nu_plates = names
        self.nu_col = {n: 3 * i for i, n in enumerate(names)}
        self.q = 3 * len(names)
        self.nu_sigma = np.concatenate(
            [np.asarray(campaign.plates[n].sigma_arcsec, float) * ARCSEC for n in names]
        ) if names else np.zeros(0)
        self.nu_T = {n: campaign.plates[n].euler_to_rotvec() for n in names}
        # Thermal coefficients (campaign.json thermal): more linear nuisance columns, after
        # the plate offsets' (solver/thermal.py).
        self.thermal = thermal.design_for(campaign.datasets, campaign.thermal, self.q)
        if self.thermal is not None:
            self.q += self.thermal.q
            self.nu_sigma = np.concatenate([self.nu_sigma, self.thermal.prior_sigma])

    def evaluate(
        self, cal: Calibration, active: Sequence[int], jacobian: bool,
        progress: Progress | None, p0: float, p1: float, label: str,
    ) -> _Lin:
        m = len(active)
        E = np.empty((m, 6))
        J = np.empty((m, 6, 30)) if jacobian else None
        P = np.empty((m, 6, 3)) if jacobian else None
        Y = np.empty((m, self.k))
        JY = np.empty((m, self.k, 30)) if jacobian else None
        PY = np.empty((m, self.k, 3)) if jacobian else None
        # Weights from the noise covariance along the initial trajectories (the trajectory
        # barely changes with the calibration): computed in the first pass, then kept.
        want = frozenset(d for d in active if d not in self.R) if jacobian else frozenset()
        req = TermsRequest(cal.vector, jacobian, want, self.mode, self.noise,
                           tuple(self.rest_cuts) if self.rest_cuts is not None else ())
        for j, (d, t) in enumerate(zip(active, self.pool.map(req, active), strict=True)):
            E[j], Y[j] = t.E, t.Y
            if jacobian:
                J[j], P[j], JY[j], PY[j] = t.J, t.P, t.JY, t.PY
            if d in want:
                if self.mode != "rests":
                    Wd = None if self.W is None else self.W[d][self.sel, self.sel]
                    self.R[d] = _whitener(t.covariance[self.sel, self.sel], Wd, self.names[d])
                else:
                    cov = _rest_covariance(self.rest_times(d), self.noise,
                                           self.campaign.site.gravity)
                    self.R[d] = _whitener(cov, None, self.names[d])
            if progress is not None:
                progress(p0 + (p1 - p0) * (j + 1) / m, f"{label}: dataset {j + 1}/{m}")
        return _Lin(E, J, P, Y, JY, PY)

    def rest_times(self, d: int) -> list[float]:
        """Times of the measured velocities of dataset d (rests mode), s."""
        sc = self.scans[d]
        assert sc.rest_times is not None
        return [*sc.rest_times, sc.duration]

    def gravity_rows(self, d: int) -> np.ndarray:
        """Sensitivity of the measurements of dataset d to a gravity error dg (per m/s^2):
        the down velocity grows by -dg t."""
        if self.mode == "rests":
            return np.concatenate([[0.0, 0.0, -t] for t in self.rest_times(d)])
        e = np.zeros(6)
        e[5] = -self.scans[d].duration
        return e[self.sel]

    def nuisance_design(self, active: Sequence[int], P: np.ndarray, J: np.ndarray
                        ) -> np.ndarray:
        """(m, k, q): minus the measurement sensitivity to the plate survey offsets (roll,
        pitch, yaw): the modelled residual is E - P T nu, nu the pose's true offset; then
        the thermal coefficients' columns (from the calibration sensitivity J)."""
        D = np.zeros((len(active), P.shape[1], self.q))
        for j, d in enumerate(active):
            name = self.plate_objs[d].name
            if name in self.nu_col:
                c0 = self.nu_col[name]
                D[j, :, c0:c0 + 3] = -P[j] @ self.nu_T[name]
        if self.thermal is not None:
            D[:, :, self.thermal.cols] = self.thermal.design(active, J)
        return D

    def stack(self, active: Sequence[int], Y: np.ndarray, JY: np.ndarray, D: np.ndarray,
              nu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Whitened (b, A, N); the plate offsets enter linearly (tens of arcsec at most), with
        their prior rows nu / sigma at the end."""
        Rs = [self.R[d] for d in active]
        Yc = Y + np.einsum("mij,j->mi", D, nu) if self.q else Y
        b = np.concatenate([R @ e for R, e in zip(Rs, Yc, strict=True)] + [nu / self.nu_sigma])
        A = np.vstack([R @ x for R, x in zip(Rs, JY, strict=True)]
                      + [np.zeros((self.q, N_PARAMS))])
        N = np.vstack([R @ x for R, x in zip(Rs, D, strict=True)]
                      + [np.diag(1.0 / self.nu_sigma) if self.q else np.zeros((0, 0))])
        return b, A, N.reshape(b.size, self.q)


@dataclass
class _Fit:
    """State of one solve over a set of active datasets."""

    active: list[int]
    cal: Calibration
    nu: np.ndarray
    step: Step
    b_after: np.ndarray
    A: np.ndarray
    N: np.ndarray
    basis: np.ndarray
    determined: np.ndarray
    obs: Observability
    E_first: np.ndarray
    E_after: np.ndarray
    history: list[np.ndarray]
    iterations: int
    converged: bool
    P: np.ndarray  # (m, 6, 3) plate-offset sensitivity of the active datasets


def _iterate(prob: _Problem, active: list[int], cal: Calibration, nu: np.ndarray,
             options: SolveOptions, progress: Progress | None, p0: float, p1: float) -> _Fit:
    """The schedule: Gauss-Newton (or the paper's fractional runs) until the step is below
    ``step_tolerance`` sigma.  The sensitivity is recomputed whenever the previous step
    exceeded ``relinearize_sigma`` for some parameter (always at the start); after a
    smaller step its change is of second order in the step.  When converged, the final
    residuals are the linear prediction at the final calibration (the last step is below
    ``step_tolerance`` sigma, so the prediction error is of order step^2); otherwise they
    are navigated anew."""
    paper = options.mode == "paper"
    n_steps = options.paper_runs if paper else options.max_iterations
    span = (p1 - p0) / (n_steps + 1)

    def window(it: int) -> tuple[float, float]:
        # The paper's schedule runs most of its n_steps: linear.  Gauss-Newton converges in
        # ~3 iterations of max_iterations: even thirds of 90 % of the share, then halving,
        # so the bar moves evenly instead of crawling to ~25 % and jumping to done.
        if paper:
            return p0 + (it - 1) * span, p0 + it * span

        def f(k: int) -> float:
            return 0.3 * k if k <= 3 else 1.0 - 0.1 * 0.5 ** (k - 3)

        return p0 + (p1 - span - p0) * f(it - 1), p0 + (p1 - span - p0) * f(it)
    plates = list({prob.plate_objs[d].name: prob.plate_objs[d] for d in active}.values())
    history = [cal.vector.copy()]
    relinearize, converged = True, False
    lin: _Lin | None = None
    D = D6 = np.zeros((len(active), 6, prob.q))
    basis = determined = obs = None
    E_first = None
    it = 0
    for it in range(1, n_steps + 1):
        new = prob.evaluate(cal, active, relinearize, progress, *window(it), f"iteration {it}")
        if lin is None or new.J is not None:
            lin = new
            D = prob.nuisance_design(active, new.PY, new.JY)
            D6 = prob.nuisance_design(active, new.P, new.J)
        else:
            lin = _Lin(new.E, lin.J, lin.P, new.Y, lin.JY, lin.PY)
        if E_first is None:
            E_first = new.E
        b, A, N = prob.stack(active, lin.Y, lin.JY, D, nu)
        if basis is None:
            # The determined subspace of the first linearization; the other directions stay
            # at the initial calibration for the whole solve (and are reported).
            A_s = reduce(A, N).A * HUMAN_UNIT  # human units: directions compare like with like
            obs = analyse(A_s, plates, options.observability_factor, options.rcond)[0]
            basis, _, determined = determined_basis(A_s, options.rcond,
                                                    options.undetermined_factor)
        st = wls_step(A, b, N, basis, HUMAN_UNIT)
        frac = options.paper_fraction if paper else 1.0
        step, nu_step = frac * st.step, frac * st.nuisance_step
        cal = cal + step
        nu = nu + nu_step
        history.append(cal.vector.copy())
        relinearize = st.ratio * frac > options.relinearize_sigma
        if st.ratio < options.step_tolerance:
            converged = True
            break
    if converged:
        E_after = lin.E + lin.J @ step + (np.einsum("mij,j->mi", D6, nu) if prob.q else 0.0)
        b_after = b + A @ step + N @ nu_step
    else:
        fin = prob.evaluate(cal, active, False, progress, p1 - span, p1, "final residuals")
        b_after = prob.stack(active, fin.Y, lin.JY, D, nu)[0]
        E_after = fin.E + (np.einsum("mij,j->mi", D6, nu) if prob.q else 0.0)
    return _Fit(active, cal, nu, st, b_after, A, N, basis, determined, obs, E_first, E_after,
                history, it, converged, lin.PY)


def _plate(campaign: Campaign, name: str, plate: str) -> Plate:
    try:
        return campaign.plates[plate]
    except KeyError:
        raise ValueError(f"{name}: unknown plate {plate!r}; campaign plates are "
                         f"{sorted(campaign.plates)}") from None


def _residuals(names: Sequence[str], E: np.ndarray) -> tuple[Residual, ...]:
    return tuple(Residual(n, E[d, :3] / ARCSEC, E[d, 3:].copy()) for d, n in enumerate(names))


def _tests(prob: _Problem, fit: _Fit) -> list[BlockTest]:
    k = prob.k
    rows = [fit.step.hat_block(slice(j * k, (j + 1) * k)) for j in range(len(fit.active))]
    return block_tests(fit.b_after, rows, [prob.R[d] for d in fit.active], fit.active,
                       3 if prob.mode == "full" else 0)


def _outlier(prob: _Problem, t: BlockTest, excluded: bool, velocity_only: bool) -> Outlier:
    name, plate = prob.names[t.index], prob.plate_objs[t.index].name
    cause = describe_cause(t, prob.plates[t.index], plate, velocity_only)
    return Outlier(name, plate, t.statistic, t.p_value, excluded, cause, t.dof)


def _plate_tests(prob: _Problem, fit: _Fit, options: SolveOptions) -> list[str]:
    """Survey-offset test of every plate pose without a declared sigma: does a common offset
    of its datasets explain the residuals?  r^T N' (N'^T N')^+ N'^T r, N' the offset columns
    orthogonal to the fitted ones, is chi-square(3) without an offset (Bonferroni over the
    poses).  Returns the reasons for the poses that fail, with the offset that fits."""
    if not fit.converged:
        return []
    names = sorted({prob.plate_objs[d].name for d in fit.active} - set(prob.nu_plates))
    if not names:
        return []
    Qb = fit.step.hat_basis
    out = []
    for name in names:
        Np = np.zeros((fit.b_after.size, 3))
        T = prob.campaign.plates[name].euler_to_rotvec()
        for j, d in enumerate(fit.active):
            if prob.plate_objs[d].name == name:
                Np[j * prob.k:(j + 1) * prob.k] = -prob.R[d] @ (fit.P[j] @ T)
        Nq = Np - Qb @ (Qb.T @ Np)
        U, s, Vt = np.linalg.svd(Nq, full_matrices=False)
        keep = s > 1e-9 * max(float(s[0]), 1e-300)
        proj = U[:, keep].T @ fit.b_after
        stat = float(proj @ proj)
        p = chi2.sf(stat, int(keep.sum()))
        if p < options.outlier_alpha / len(names):
            # The offset that fits, along the well-seen directions only (yaw on a level pose
            # is seen through Earth rate alone, roll and yaw coincide on the nose pose).
            good = s > 0.05 * s[0]
            off = -(Vt[good].T @ ((U[:, good].T @ fit.b_after) / s[good])) / ARCSEC
            out.append(
                f"plate {name}: the residuals fit a survey offset of the pose [roll, pitch, yaw] "
                f"[{', '.join(f'{x:+.1f}' for x in off)}]\u2033 (test p = {p:.2g}) - re-survey the "
                f"pose, or declare plates.{name}.sigma_arcsec to estimate it")
    return out


def _gravity_covariance(prob: _Problem, fit: _Fit, sigma_g: float) -> np.ndarray:
    """Covariance of the calibration from the gravity magnitude's uncertainty (a consider
    parameter): a gravity error dg makes the end velocity grow by -dg T along the down axis
    (to first order) in every dataset."""
    if sigma_g <= 0.0:
        return np.zeros((N_PARAMS, N_PARAMS))
    de = [prob.R[d] @ prob.gravity_rows(d) for d in fit.active]
    dvec = np.concatenate(de + [np.zeros(prob.q)])
    dx = linear_solution_map(fit.A, fit.N, fit.basis, HUMAN_UNIT, dvec)
    return sigma_g**2 * np.outer(dx, dx)


def _scan(campaign: Campaign, pool: DatasetPool, progress: Progress | None
          ) -> list[DatasetScan]:
    # Progress once the scan is through: bad input fails in it with nothing said before.
    out = list(pool.map(scan_dataset, range(len(campaign.datasets))))
    if progress is not None:
        progress(P_SCAN, f"read {len(out)} datasets")
    return out


def solve(
    campaign: Campaign, options: SolveOptions | None = None, progress: Progress | None = None,
    pool: DatasetPool | None = None,
) -> SolveResult:
    """Estimate the calibration of ``campaign`` (see module docstring).

    The datasets are visited one at a time per pass (a first scan, then one pass per
    Gauss-Newton iteration), through ``pool``: by default in this process
    (:class:`~solver.dataset_terms.SerialPool`); :mod:`solver.io.workers` runs them in
    parallel processes.  ``campaign.datasets`` may load each dataset when indexed (the
    streaming reader of :mod:`solver.io.campaign`): memory is then O(one dataset)."""
    options = options or SolveOptions()
    if not len(campaign.datasets):
        raise ValueError("campaign has no datasets to solve")
    pool = SerialPool(campaign) if pool is None else pool
    scans = _scan(campaign, pool, progress)
    measured = pool_rest_blocks([sc.rest for sc in scans])
    noise_doc, used = noise_report(campaign.noise, measured, options.noise)
    prob = _Problem(campaign, options, used, scans, pool)
    m = len(campaign.datasets)
    active = list(range(m))
    fit = first = _iterate(prob, active, campaign.initial_calibration, np.zeros(prob.q),
                           options, progress, P_SCAN, P_FIRST_FIT)
    E_before = fit.E_first
    outliers: list[Outlier] = []
    iterations = fit.iterations
    history = list(fit.history)
    p0 = P_FIRST_FIT
    # Outliers are tested on a converged fit only: before convergence the residuals hold the
    # remaining correction, not the noise.
    while fit.converged:
        tests = _tests(prob, fit)
        bad = worst(tests, options.outlier_alpha, len(fit.active))
        if bad is None:
            break
        if len(outliers) >= options.max_outliers or len(fit.active) <= 2:
            outliers.append(_outlier(prob, bad, False, options.velocity_only))
            break
        outliers.append(_outlier(prob, bad, True, options.velocity_only))
        p1 = p0 + 0.5 * (1.0 - p0)
        fit = _iterate(prob, [d for d in fit.active if d != bad.index], fit.cal, fit.nu,
                       options, progress, p0, p1)
        p0 = p1
        iterations += fit.iterations
        history += fit.history[1:]
    if options.keep_outliers and len(fit.active) < m:
        # Identified one at a time as above, but the calibration is the solve with them all.
        outliers = [Outlier(o.file, o.plate, o.statistic, o.p_value, False, o.cause, o.dof)
                    for o in outliers]
        fit, iterations, history = first, first.iterations, list(first.history)
    excluded = [d for d in range(m) if d not in fit.active]
    E_after = np.empty((m, 6))
    E_after[fit.active] = fit.E_after
    if excluded:
        E_after[excluded] = prob.evaluate(fit.cal, excluded, False, None, 0, 0, "").E
    if progress is not None:
        progress(1.0, "done")
    return _assemble(campaign, options, prob, fit, E_before, E_after, outliers, iterations,
                     history, noise_doc)


def _assemble(campaign: Campaign, options: SolveOptions, prob: _Problem, fit: _Fit,
              E_before: np.ndarray, E_after: np.ndarray, outliers: list[Outlier],
              iterations: int, history: list[np.ndarray], noise_doc: dict) -> SolveResult:
    """The result: undetermined parameters back at the initial value with NaN sigma,
    gravity's share in the covariance, plate estimates, messages and the verdict."""
    site = campaign.site
    sigma_g = site.gravity_sigma(options.assumed_gravity_sigma_mgal)
    cov_g = _gravity_covariance(prob, fit, sigma_g)
    cov = fit.step.covariance + cov_g
    det = fit.determined
    k0 = campaign.initial_calibration.vector
    vec = np.where(det, fit.cal.vector, k0)
    cov = cov.copy()
    cov[~det, :] = np.nan
    cov[:, ~det] = np.nan
    sigma = np.sqrt(np.diag(cov))
    rank = fit.basis.shape[1]
    n_data = fit.b_after.size - prob.q
    dof = max(n_data - rank, 1)
    chi2_total = float(fit.b_after @ fit.b_after)
    obs = fit.obs
    unit = "run" if options.mode == "paper" else "iteration"
    if fit.converged:
        message = (f"converged in {iterations} {unit}(s): every step below "
                   f"{options.step_tolerance} sigma")
    else:
        message = f"not converged after {iterations} {unit}(s)"
    if obs.rank < N_PARAMS:
        message += f"; {N_PARAMS - obs.rank} direction(s) unobservable and constrained"
    if prob.vo_note:
        message += f"; {prob.vo_note}"
    plates = plate_estimates(campaign, prob.nu_plates, fit.nu, fit.step.nuisance_covariance)
    i_scale = [PARAM_NAMES.index(f"accel.scale.{a}") for a in "xyz"]
    g_ppm = float(np.sqrt(np.max(np.diag(cov_g)[i_scale]))) / 1e-6 if sigma_g > 0 else 0.0
    gravity = {
        "value_m_s2": site.gravity,
        "source": "surveyed" if site.surveyed else "normal",
        "formula": None if site.surveyed else NORMAL_GRAVITY_FORMULA,
        "sigma_mgal": sigma_g / 1e-5,
        "deflection_arcsec": None if site.deflection_arcsec is None else
        [float(x) for x in site.deflection_arcsec],
        "accel_scale_sigma_ppm": g_ppm,
    }
    notes = []
    if site.surveyed:
        notes.append(f"surveyed gravity {site.gravity:.6f} m/s^2 (1 sigma {sigma_g / 1e-5:.3g} "
                     f"mGal): accel scale carries {g_ppm:.2g} ppm from it")
    else:
        notes.append(f"normal gravity, not surveyed ({gravity['formula']}): accel scale carries "
                     f"{g_ppm:.2g} ppm from an assumed {sigma_g / 1e-5:.3g} mGal")
    # The IMU's temperature over the campaign (when recorded): a span beyond the limit means
    # the estimate averages temperature-dependent errors; said with the verdict.
    temp = section_from_conditions([sc.conditions for sc in prob.scans],
                                   options.max_temperature_span_c)
    thermal_doc = None
    if prob.thermal is not None:  # modelled: the coefficients and their own reasons instead
        thermal_doc, th_notes = thermal.section(prob.thermal, fit.nu,
                                                fit.step.nuisance_covariance)
        notes += th_notes
    elif temp is not None:
        notes += [w for w in temp["warnings"] if w.startswith(TEMPERATURE_SPAN_NOTE)]
    quality = assess(
        campaign, det, chi2_total, dof, options, fit.converged, outliers, plates, noise_doc,
        obs, _plate_tests(prob, fit, options), notes)
    names = prob.names
    return SolveResult(
        calibration=Calibration(vec),
        initial=campaign.initial_calibration,
        sigma=sigma,
        covariance=cov,
        chi2_dof=chi2_total / dof,
        dof=dof,
        iterations=iterations,
        converged=fit.converged,
        message=message,
        unobservable=obs.messages,
        history=np.array(history),
        residuals_before=_residuals(names, E_before),
        residuals_after=_residuals(names, E_after),
        mode=options.mode,
        velocity_only=options.velocity_only,
        observability=obs,
        determined=det,
        quality=quality,
        outliers=tuple(outliers),
        noise=noise_doc,
        plates_estimated=plates,
        gravity=gravity,
        uncertainty_notes=tuple(notes),
        thermal=thermal_doc,
    )


@dataclass(frozen=True)
class LinearProblem:
    """The whitened stacked problem at the initial calibration (for statistics of the
    tests on the linear model, e.g. the outlier test's false-alarm rate)."""

    A: np.ndarray
    N: np.ndarray
    basis: np.ndarray
    whiteners: tuple[np.ndarray, ...]
    k: int  # rows per dataset


def linearized(campaign: Campaign, options: SolveOptions | None = None) -> LinearProblem:
    options = options or SolveOptions()
    pool = SerialPool(campaign)
    scans = _scan(campaign, pool, None)
    _, used = noise_report(campaign.noise, pool_rest_blocks([sc.rest for sc in scans]),
                           options.noise)
    prob = _Problem(campaign, options, used, scans, pool)
    active = list(range(len(campaign.datasets)))
    lin = prob.evaluate(campaign.initial_calibration, active, True, None, 0, 0, "")
    D = prob.nuisance_design(active, lin.PY, lin.JY)
    _, A, N = prob.stack(active, lin.Y, lin.JY, D, np.zeros(prob.q))
    basis = determined_basis(reduce(A, N).A * HUMAN_UNIT, options.rcond,
                             options.undetermined_factor)[0]
    return LinearProblem(A, N, basis, tuple(prob.R[d] for d in active), prob.k)


def linear_false_alarms(lp: LinearProblem, alpha: float, draws: int,
                        rng: np.random.Generator) -> int:
    """Campaigns (of ``draws``) in which the first snooping test flags a dataset, with end
    errors drawn from the noise model the weights assume (whitened: w ~ N(0, I))."""
    m = len(lp.whiteners)
    alarms = 0
    for _ in range(draws):
        b = rng.standard_normal(lp.A.shape[0])
        b[m * lp.k:] = rng.standard_normal(lp.A.shape[0] - m * lp.k)  # prior rows
        st = wls_step(lp.A, b, lp.N, lp.basis, HUMAN_UNIT)
        r = b + lp.A @ st.step + lp.N @ st.nuisance_step
        blocks = [st.hat_block(slice(j * lp.k, (j + 1) * lp.k)) for j in range(m)]
        tests = block_tests(r, blocks, lp.whiteners, list(range(m)), 0 if lp.k == 3 else 3)
        alarms += worst(tests, alpha, m) is not None
    return alarms


def residual_table(residuals: Sequence[Residual]) -> np.ndarray:
    """(m, 6) array [attitude arcsec, velocity m/s] of residuals, for plots and tests."""
    return np.array([np.concatenate([r.attitude_arcsec, r.velocity_m_s]) for r in residuals])
