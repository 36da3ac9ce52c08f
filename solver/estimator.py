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

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from solver.campaign import Campaign
from solver.dataset_terms import DatasetPool, DatasetScan, SerialPool
from solver.gauss_newton import iterate
from solver.quality import noise_report
from solver.rests import pool_rest_blocks
from solver.result import Outlier, Residual, SolveResult
from solver.result_assembly import assemble, block_tests_of, outlier, residual_table
from solver.result_sections import ValidationSection
from solver.snooping import worst
from solver.solve_options import (
    MODES,
    NOISE_SOURCES,
    P_FIRST_FIT,
    P_SCAN,
    Progress,
    SolveCancelled,
    SolveOptions,
)
from solver.stacked_problem import (
    LinearProblem,
    StackedProblem,
    linear_false_alarms,
    linearized,
    rest_covariance,
    scan_campaign,
)
from solver.validation import ValidationStep

# The solve's modules: solver.solve_options (options, progress), solver.stacked_problem (the
# linearized problem), solver.gauss_newton (the iteration), solver.result_assembly (the
# result); their names are re-exported here for the callers of ``solver.estimator``.
_rest_covariance = rest_covariance

__all__ = ["MODES", "NOISE_SOURCES", "LinearProblem", "Residual", "SolveCancelled",
           "SolveOptions", "SolveResult", "linear_false_alarms", "linearized", "residual_table",
           "solve"]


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
    scans = scan_campaign(campaign, pool, progress)
    measured = pool_rest_blocks([sc.rest for sc in scans])
    noise, used = noise_report(campaign.noise, measured, options.noise, campaign.noise_report)
    prob = StackedProblem(campaign, options, used, scans, pool)
    m = len(campaign.datasets)
    active = list(range(m))
    fit = first = iterate(prob, active, campaign.initial_calibration, np.zeros(prob.q),
                           options, progress, P_SCAN, P_FIRST_FIT)
    E_before = fit.E_first
    outliers: list[Outlier] = []
    iterations = fit.iterations
    history = list(fit.history)
    p0 = P_FIRST_FIT
    # Outliers are tested on a converged fit only: before convergence the residuals hold the
    # remaining correction, not the noise.
    while fit.converged:
        tests = block_tests_of(prob, fit)
        bad = worst(tests, options.outlier_alpha, len(fit.active))
        if bad is None:
            break
        if len(outliers) >= options.max_outliers or len(fit.active) <= 2:
            outliers.append(outlier(prob, bad, False, options.velocity_only))
            break
        outliers.append(outlier(prob, bad, True, options.velocity_only))
        p1 = p0 + 0.5 * (1.0 - p0)
        fit = iterate(prob, [d for d in fit.active if d != bad.index], fit.cal, fit.nu,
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
    result = assemble(campaign, options, prob, fit, E_before, E_after, outliers, iterations,
                      history, noise)
    if options.validation:
        result = replace(result, validation=_validation(result, scans, pool))
    if progress is not None:
        progress(1.0, "done")
    return result


def _validation(result: SolveResult, scans: Sequence[DatasetScan], pool: DatasetPool
                ) -> ValidationSection:
    """The validation step (:class:`solver.validation.ValidationStep`) on the longest
    dataset (the first of them): the one more dataset read of a solve."""
    longest = max(range(len(scans)), key=lambda d: scans[d].n)
    assert result.initial is not None
    step = ValidationStep(result.initial, result.calibration)
    return next(iter(pool.map(step, [longest])))

