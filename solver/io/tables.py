"""Readable reports of a solve: the parameter table, residuals, truth comparison.

They take a :class:`solver.result.SolveResult`, from a solve or read back from a file.
Parameters the data do not determine show "not determined" instead of a sigma.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from solver.io.result import human
from solver.model import HUMAN_LABEL, HUMAN_UNIT, N_PARAMS, PARAM_NAMES, Calibration
from solver.result import Residual, SolveResult
from solver.units import MM


# --- readable reports -----------------------------------------------------------------------
def _decimals(sigma: float) -> int:
    """Enough decimals to show two significant digits of the 1 sigma."""
    if not math.isfinite(sigma) or sigma <= 0.0:
        return 4
    return int(min(max(1 - math.floor(math.log10(sigma)), 1), 6))


def _fmt(x: float, d: int, width: int) -> str:
    return f"{x:>{width}.{d}f}" if math.isfinite(x) else f"{'n/a':>{width}}"


def format_quality(result: SolveResult) -> list[str]:
    """The verdict and its reasons (printed above the table)."""
    q = result.quality
    if q is None:
        return []
    lines = [f"verdict: {q.verdict.upper()} (chi2 p-value {q.chi2_p_value:.3g})"]
    lines += [f"  - {r}" for r in q.reasons]
    for o in result.outliers:
        state = "excluded" if o.excluded else "kept"
        lines.append(f"  outlier {o.file} ({state}): statistic {o.statistic:.1f}, "
                     f"p = {o.p_value:.2g}")
    for w in (result.noise.warnings if result.noise is not None else ()):
        lines.append(f"  noise: {w}")
    lines += [f"  note: {n}" for n in result.uncertainty_notes]
    return lines + [""]


def format_table(result: SolveResult) -> str:
    """Verdict and reasons, parameter table in human units, then warnings, residuals,
    chi2/dof and convergence."""
    k1 = human(result.calibration.vector)
    initial = result.initial
    k0 = human(initial.vector) if initial is not None else np.full(N_PARAMS, math.nan)
    hs = np.asarray(result.sigma, dtype=float) / HUMAN_UNIT
    det = np.asarray(result.determined, dtype=bool)
    head = (f"{'parameter':<24} {'unit':<14} {'initial':>12} {'estimate':>12} "
            f"{'correction':>12} {'1 sigma':>10}")
    lines = format_quality(result) + [head, "-" * len(head)]
    for i in range(N_PARAMS):
        d = _decimals(hs[i])
        sig = _fmt(hs[i], d, 10) if det[i] else "not determined (kept at the initial value)"
        lines.append(f"{PARAM_NAMES[i]:<24} {HUMAN_LABEL[i]:<14} {_fmt(k0[i], d, 12)} "
                     f"{_fmt(k1[i], d, 12)} {_fmt(k1[i] - k0[i], d, 12)} {sig}")
    for name, pe in result.plates_estimated.items():
        off = ", ".join(f"{o:+.2f} ± {s:.2f}" for o, s in zip(pe.offset_arcsec,
                                                                pe.sigma_arcsec, strict=True))
        lines.append(f"plate {name} survey offset [roll, pitch, yaw]: [{off}] arcsec"
                     + (f" - {pe.warning}" if pe.warning else ""))
    lines += format_thermal(result)
    lines.append("")
    if result.unobservable:
        lines.append("observability warnings:")
        lines += [f"  - {s}" for s in result.unobservable]
    else:
        lines.append("observability: every parameter observable")
    lines += format_residuals(result)
    dof = result.dof
    lines.append(f"chi2/dof: {result.chi2_dof:.3f}" + (f" (dof {dof})" if dof else ""))
    mode = f"{result.mode}{', velocity only' if result.velocity_only else ''}"
    lines.append(f"iterations: {result.iterations} ({mode})")
    lines.append(f"converged: {'yes' if result.converged else 'NO'}"
                 + (f" - {result.message}" if result.message else ""))
    return "\n".join(lines) + "\n"


def format_thermal(result: SolveResult) -> list[str]:
    """The temperature coefficients (campaign.json thermal), one line per parameter."""
    th = result.thermal
    if th is None:
        return []
    order = int(th.order)
    lines = ["", "temperature coefficients: k(T) = k0 + k1 (T - T0)"
             + (" + k2 (T - T0)^2" if order == 2 else "")
             + f", T0 = {th.reference_temp_c:.2f} degC (the calibration above is k0); "
             + ("" if th.span_c is None else f"dataset temperatures span {th.span_c:.2f} degC")]
    head = f"{'parameter':<24} " + " ".join(f"{'k' + str(p):>16} {'1 sigma':>10} {'unit':<22}"
                                              for p in range(1, order + 1))
    lines += [head, "-" * len(head)]
    for name in PARAM_NAMES:
        cells = []
        for p in range(1, order + 1):
            c = th.coefficient(f"k{p}", name)
            if c.determined and c.value is not None and c.sigma is not None:
                d = _decimals(c.sigma)
                cells.append(f"{_fmt(c.value, d, 16)} {_fmt(c.sigma, d, 10)} {c.unit:<22}")
            else:
                cells.append(f"{'not determined':>27} {c.unit:<22}")
        lines.append(f"{name:<24} " + " ".join(cells))
    return lines


def _rms(rs: Sequence[Residual]) -> tuple[float, float]:
    if not rs:
        return math.nan, math.nan
    att = np.array([r.attitude_arcsec for r in rs], dtype=float)
    vel = np.array([r.velocity_m_s for r in rs], dtype=float)
    return float(np.sqrt(np.mean(att**2))), float(np.sqrt(np.mean(vel**2)) / MM)


def format_residuals(result: SolveResult) -> list[str]:
    """End residual RMS (per axis over all datasets) before and after calibration."""
    a0, v0 = _rms(result.residuals_before)
    a1, v1 = _rms(result.residuals_after)
    return [f"end residuals rms: attitude {a0:.4g} -> {a1:.4g} arcsec, "
            f"velocity {v0:.4g} -> {v1:.4g} mm/s ({len(result.residuals_after)} datasets)"]


def truth_z(result: SolveResult, truth: Calibration) -> np.ndarray:
    """(estimate - truth) / sigma per parameter."""
    sigma = np.asarray(result.sigma, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (result.calibration.vector - truth.vector) / sigma


def format_truth_comparison(result: SolveResult, truth: Calibration) -> str:
    """Estimate against a known truth (simulations): error in human units and in sigma."""
    t, e = human(truth.vector), human(result.calibration.vector)
    hs = np.asarray(result.sigma, dtype=float) / HUMAN_UNIT
    z = truth_z(result, truth)
    head = (f"{'parameter':<24} {'unit':<14} {'truth':>12} {'estimate':>12} {'error':>12} "
            f"{'1 sigma':>10} {'z':>7}")
    lines = [head, "-" * len(head)]
    for i in range(N_PARAMS):
        d = _decimals(hs[i])
        lines.append(f"{PARAM_NAMES[i]:<24} {HUMAN_LABEL[i]:<14} {_fmt(t[i], d, 12)} "
                     f"{_fmt(e[i], d, 12)} {_fmt(e[i] - t[i], d, 12)} {_fmt(hs[i], d, 10)} "
                     f"{z[i]:>7.2f}")
    fin = z[np.isfinite(z)]
    lines.append("")
    if fin.size:
        lines.append(f"z = (estimate - truth) / sigma: mean z^2 {np.mean(fin**2):.3f}, "
                     f"max |z| {np.max(np.abs(fin)):.2f}, |z| > 3: {int(np.sum(np.abs(fin) > 3))}"
                     f" of {fin.size}")
    return "\n".join(lines) + "\n"
