"""The assembly of a solve's result from its final fit: the block tests of data snooping,
the plate survey-offset tests, gravity's share in the covariance, undetermined parameters
back at their initial value, the messages and the verdict (:mod:`solver.quality`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from solver import chi2, thermal
from solver.campaign import Campaign
from solver.earth import NORMAL_GRAVITY_FORMULA
from solver.gauss_newton import Fit
from solver.model import HUMAN_UNIT, N_PARAMS, PARAM_NAMES, Calibration
from solver.quality import assess, plate_estimates
from solver.result import Outlier, Residual, SolveResult, software_stamp
from solver.result_sections import CampaignSummary, GravitySection, NoiseSection
from solver.snooping import BlockTest, block_tests, describe_cause
from solver.solve_options import SolveOptions
from solver.stacked_problem import StackedProblem
from solver.temperature import TEMPERATURE_SPAN_NOTE, section_from_conditions
from solver.units import ARCSEC
from solver.wls import linear_solution_map

__all__ = ["assemble", "block_tests_of", "outlier", "residual_table"]


def _residuals(names: Sequence[str], E: np.ndarray) -> tuple[Residual, ...]:
    return tuple(Residual(n, E[d, :3] / ARCSEC, E[d, 3:].copy()) for d, n in enumerate(names))


def block_tests_of(prob: StackedProblem, fit: Fit) -> list[BlockTest]:
    k = prob.k
    rows = [fit.step.hat_block(slice(j * k, (j + 1) * k)) for j in range(len(fit.active))]
    return block_tests(fit.b_after, rows, [prob.R[d] for d in fit.active], fit.active,
                       3 if prob.mode == "full" else 0)


def outlier(prob: StackedProblem, t: BlockTest, excluded: bool, velocity_only: bool) -> Outlier:
    name, plate = prob.names[t.index], prob.plate_objs[t.index].name
    cause = describe_cause(t, prob.plates[t.index], plate, velocity_only)
    return Outlier(name, plate, t.statistic, t.p_value, excluded, cause, t.dof)


def _plate_tests(prob: StackedProblem, fit: Fit, options: SolveOptions) -> list[str]:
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


def _gravity_covariance(prob: StackedProblem, fit: Fit, sigma_g: float) -> np.ndarray:
    """Covariance of the calibration from the gravity magnitude's uncertainty (a consider
    parameter): a gravity error dg makes the end velocity grow by -dg T along the down axis
    (to first order) in every dataset."""
    if sigma_g <= 0.0:
        return np.zeros((N_PARAMS, N_PARAMS))
    de = [prob.R[d] @ prob.gravity_rows(d) for d in fit.active]
    dvec = np.concatenate(de + [np.zeros(prob.q)])
    dx = linear_solution_map(fit.A, fit.N, fit.basis, HUMAN_UNIT, dvec)
    return sigma_g**2 * np.outer(dx, dx)



def assemble(campaign: Campaign, options: SolveOptions, prob: StackedProblem, fit: Fit,
              E_before: np.ndarray, E_after: np.ndarray, outliers: list[Outlier],
              iterations: int, history: list[np.ndarray], noise: NoiseSection) -> SolveResult:
    """The result: undetermined parameters back at the initial value with NaN sigma,
    gravity's share in the covariance, plate estimates, the temperature and thermal
    sections, messages and the verdict (everything but the validation step's section)."""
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
    gravity = GravitySection(
        site.gravity, "surveyed" if site.surveyed else "normal",
        None if site.surveyed else NORMAL_GRAVITY_FORMULA, sigma_g / 1e-5,
        None if site.deflection_arcsec is None else
        tuple(float(x) for x in site.deflection_arcsec), g_ppm)
    notes = []
    if site.surveyed:
        notes.append(f"surveyed gravity {site.gravity:.6f} m/s^2 (1 sigma {sigma_g / 1e-5:.3g} "
                     f"mGal): accel scale carries {g_ppm:.2g} ppm from it")
    else:
        notes.append(f"normal gravity, not surveyed ({gravity.formula}): accel scale carries "
                     f"{g_ppm:.2g} ppm from an assumed {sigma_g / 1e-5:.3g} mGal")
    # The IMU's temperature over the campaign (when recorded): a span beyond the limit means
    # the estimate averages temperature-dependent errors; said with the verdict.
    temp = section_from_conditions([sc.conditions for sc in prob.scans],
                                   options.max_temperature_span_c)
    thermal_sec = None
    if prob.thermal is not None:  # modelled: the coefficients and their own reasons instead
        thermal_sec, th_notes = thermal.section(prob.thermal, fit.nu,
                                                fit.step.nuisance_covariance)
        notes += th_notes
    elif temp is not None:
        notes += [w for w in temp.warnings if w.startswith(TEMPERATURE_SPAN_NOTE)]
    quality = assess(
        campaign, det, chi2_total, dof, options, fit.converged, outliers, plates, noise,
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
        noise=noise,
        plates_estimated=plates,
        gravity=gravity,
        uncertainty_notes=tuple(notes),
        thermal=thermal_sec,
        campaign=CampaignSummary(campaign.imu_serial, campaign.imu_model, campaign.sample_kind,
                                 float(campaign.sample_rate_hz), len(campaign.datasets)),
        software=software_stamp(),
        temperature=temp,
    )



def residual_table(residuals: Sequence[Residual]) -> np.ndarray:
    """(m, 6) array [attitude arcsec, velocity m/s] of residuals, for plots and tests."""
    return np.array([np.concatenate([r.attitude_arcsec, r.velocity_m_s]) for r in residuals])
