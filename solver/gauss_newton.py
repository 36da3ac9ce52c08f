"""The iteration of a solve: Gauss-Newton (or the paper's fractional runs) on the stacked
problem (:mod:`solver.stacked_problem`) until every step is below its tolerance."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from solver.model import HUMAN_UNIT, Calibration
from solver.observability import Observability, analyse
from solver.solve_options import Progress, SolveOptions
from solver.stacked_problem import Linearization, StackedProblem
from solver.wls import Step, determined_basis, reduce, wls_step

__all__ = ["Fit", "iterate"]


@dataclass
class Fit:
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


def iterate(prob: StackedProblem, active: list[int], cal: Calibration, nu: np.ndarray,
             options: SolveOptions, progress: Progress | None, p0: float, p1: float) -> Fit:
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
    lin: Linearization | None = None
    D = D6 = np.zeros((len(active), 6, prob.q))
    basis = determined = obs = None
    E_first = None
    it = 0
    for it in range(1, n_steps + 1):
        new = prob.evaluate(cal, active, relinearize, progress, *window(it), f"iteration {it}")
        if lin is None or new.J is not None:
            # a pass with the Jacobian (always the first)
            assert new.J is not None and new.P is not None
            assert new.JY is not None and new.PY is not None
            lin = new
            D = prob.nuisance_design(active, new.PY, new.JY)
            D6 = prob.nuisance_design(active, new.P, new.J)
        else:
            lin = Linearization(new.E, lin.J, lin.P, new.Y, lin.JY, lin.PY)
        if E_first is None:
            E_first = new.E
        assert lin.JY is not None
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
    assert lin is not None and lin.J is not None and lin.JY is not None and lin.PY is not None
    assert basis is not None and determined is not None and obs is not None
    assert E_first is not None
    if converged:
        E_after = lin.E + lin.J @ step + (np.einsum("mij,j->mi", D6, nu) if prob.q else 0.0)
        b_after = b + A @ step + N @ nu_step
    else:
        fin = prob.evaluate(cal, active, False, progress, p1 - span, p1, "final residuals")
        b_after = prob.stack(active, fin.Y, lin.JY, D, nu)[0]
        E_after = fin.E + (np.einsum("mij,j->mi", D6, nu) if prob.q else 0.0)
    return Fit(active, cal, nu, st, b_after, A, N, basis, determined, obs, E_first, E_after,
                history, it, converged, lin.PY)

