"""The stacked weighted least-squares problem of one campaign (paper Eq 27-29).

:class:`StackedProblem` holds what a solve keeps between passes (the scans, the whiteners,
the nuisance columns: plate survey offsets and thermal coefficients) and evaluates the
active datasets at one calibration through a :class:`~solver.dataset_terms.DatasetPool`;
:meth:`StackedProblem.stack` whitens them into (b, A, N).  :func:`linearized` gives that
problem at the initial calibration, for statistics of the tests on the linear model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver import thermal
from solver.campaign import Campaign, NoiseModel
from solver.dataset_terms import (
    DatasetPool,
    DatasetScan,
    SerialPool,
    TermsRequest,
    labels,
    scan_dataset,
)
from solver.model import HUMAN_UNIT, N_PARAMS, Calibration
from solver.plates import Plate
from solver.quality import noise_report
from solver.rests import pool_rest_blocks
from solver.snooping import block_tests, worst
from solver.solve_options import P_SCAN, Progress, SolveOptions
from solver.units import ARCSEC
from solver.wls import determined_basis, reduce, wls_step

__all__ = ["LinearProblem", "Linearization", "StackedProblem", "linear_false_alarms",
           "linearized", "rest_covariance", "scan_campaign"]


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
        assert cov is not None
        L = np.linalg.cholesky(cov)
        return np.linalg.inv(L)
    evals, evecs = np.linalg.eigh(0.5 * (W + W.T))
    if np.any(evals < -1e-12 * max(float(evals.max()), 1.0)):
        raise ValueError(f"weights for {name} are not positive semi-definite")
    return (evecs * np.sqrt(np.clip(evals, 0.0, None))).T


@dataclass
class Linearization:
    """End errors and measurements of the active datasets at one calibration."""

    E: np.ndarray  # (m, 6) end errors [psi; v], reported in the residuals
    J: np.ndarray | None  # (m, 6, 30)
    P: np.ndarray | None  # (m, 6, 3) plate-offset sensitivity (same offset at both locks)
    Y: np.ndarray  # (m, k) the measurements the solve uses
    JY: np.ndarray | None  # (m, k, 30)
    PY: np.ndarray | None  # (m, k, 3)


def rest_covariance(times: Sequence[float], noise: NoiseModel, g: float) -> np.ndarray:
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
    states: list[tuple[np.ndarray, np.ndarray]] = []  # (Phi from the previous time, C)
    for t in times:
        tau = t - t_prev
        Phi = np.eye(6)
        Phi[3:, :3] = tau * G
        Q = np.zeros((6, 6))
        Q[:3, :3] = a2 * tau * np.eye(3)
        Q[3:, 3:] = a2 * tau**3 / 3.0 * G @ G.T + v2 * tau * np.eye(3)
        Q[3:, :3] = a2 * tau**2 / 2.0 * G
        Q[:3, 3:] = Q[3:, :3].T
        C = Phi @ C @ Phi.T + Q
        states.append((Phi, C.copy()))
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


class StackedProblem:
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
        self.plate_objs = [plate_of_dataset(campaign, n, p) for n, p in zip(self.names, plate_names,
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
    ) -> Linearization:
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
                assert J is not None and P is not None and JY is not None and PY is not None
                J[j], P[j], JY[j], PY[j] = t.J, t.P, t.JY, t.PY
            if d in want:
                if self.mode != "rests":
                    assert t.covariance is not None  # asked for in this pass
                    Wd = None if self.W is None else self.W[d][self.sel, self.sel]
                    self.R[d] = _whitener(t.covariance[self.sel, self.sel], Wd, self.names[d])
                else:
                    cov = rest_covariance(self.rest_times(d), self.noise,
                                           self.campaign.site.gravity)
                    self.R[d] = _whitener(cov, None, self.names[d])
            if progress is not None:
                progress(p0 + (p1 - p0) * (j + 1) / m, f"{label}: dataset {j + 1}/{m}")
        return Linearization(E, J, P, Y, JY, PY)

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



def plate_of_dataset(campaign: Campaign, name: str, plate: str) -> Plate:
    try:
        return campaign.plates[plate]
    except KeyError:
        raise ValueError(f"{name}: unknown plate {plate!r}; campaign plates are "
                         f"{sorted(campaign.plates)}") from None



def scan_campaign(campaign: Campaign, pool: DatasetPool, progress: Progress | None
          ) -> list[DatasetScan]:
    # Progress once the scan is through: bad input fails in it with nothing said before.
    out = list(pool.map(scan_dataset, range(len(campaign.datasets))))
    if progress is not None:
        progress(P_SCAN, f"read {len(out)} datasets")
    return out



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
    scans = scan_campaign(campaign, pool, None)
    _, used = noise_report(campaign.noise, pool_rest_blocks([sc.rest for sc in scans]),
                           options.noise)
    prob = StackedProblem(campaign, options, used, scans, pool)
    active = list(range(len(campaign.datasets)))
    lin = prob.evaluate(campaign.initial_calibration, active, True, None, 0, 0, "")
    assert lin.JY is not None and lin.PY is not None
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
        b = rng.standard_normal((lp.A.shape[0],))
        b[m * lp.k:] = rng.standard_normal((lp.A.shape[0] - m * lp.k,))  # prior rows
        st = wls_step(lp.A, b, lp.N, lp.basis, HUMAN_UNIT)
        r = b + lp.A @ st.step + lp.N @ st.nuisance_step
        blocks = [st.hat_block(slice(j * lp.k, (j + 1) * lp.k)) for j in range(m)]
        tests = block_tests(r, blocks, lp.whiteners, list(range(m)), 0 if lp.k == 3 else 3)
        alarms += worst(tests, alpha, m) is not None
    return alarms

