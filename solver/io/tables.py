"""Readable reports of a solve: the parameter table, residuals, truth comparison.

They accept a :class:`solver.estimator.SolveResult` or a :class:`solver.io.result.StoredResult`
read back from a file: both have the same attribute names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from solver.estimator import Residual
from solver.io.result import human
from solver.model import HUMAN_LABEL, HUMAN_UNIT, N_PARAMS, PARAM_NAMES, Calibration
from solver.units import MM


# --- readable reports -----------------------------------------------------------------------
def _decimals(sigma: float) -> int:
    """Enough decimals to show two significant digits of the 1 sigma."""
    if not math.isfinite(sigma) or sigma <= 0.0:
        return 4
    return int(min(max(1 - math.floor(math.log10(sigma)), 1), 6))


def _fmt(x: float, d: int, width: int) -> str:
    return f"{x:>{width}.{d}f}" if math.isfinite(x) else f"{'n/a':>{width}}"


def format_table(result: Any) -> str:
    """Parameter table in human units, then warnings, residuals, chi2/dof and convergence."""
    k1 = human(result.calibration.vector)
    initial = getattr(result, "initial", None)
    k0 = human(initial.vector) if initial is not None else np.full(N_PARAMS, math.nan)
    hs = np.asarray(result.sigma, dtype=float) / HUMAN_UNIT
    head = (f"{'parameter':<24} {'unit':<14} {'initial':>12} {'estimate':>12} "
            f"{'correction':>12} {'1 sigma':>10}")
    lines = [head, "-" * len(head)]
    for i in range(N_PARAMS):
        d = _decimals(hs[i])
        lines.append(f"{PARAM_NAMES[i]:<24} {HUMAN_LABEL[i]:<14} {_fmt(k0[i], d, 12)} "
                     f"{_fmt(k1[i], d, 12)} {_fmt(k1[i] - k0[i], d, 12)} {_fmt(hs[i], d, 10)}")
    lines.append("")
    if result.unobservable:
        lines.append("observability warnings:")
        lines += [f"  - {s}" for s in result.unobservable]
    else:
        lines.append("observability: every parameter observable")
    lines += format_residuals(result)
    dof = getattr(result, "dof", 0)
    lines.append(f"chi2/dof: {result.chi2_dof:.3f}" + (f" (dof {dof})" if dof else ""))
    mode = f"{result.mode}{', velocity only' if result.velocity_only else ''}"
    lines.append(f"iterations: {result.iterations} ({mode})")
    lines.append(f"converged: {'yes' if result.converged else 'NO'}"
                 + (f" - {result.message}" if getattr(result, "message", "") else ""))
    return "\n".join(lines) + "\n"


def _rms(rs: Sequence[Residual]) -> tuple[float, float]:
    if not rs:
        return math.nan, math.nan
    att = np.array([r.attitude_arcsec for r in rs], dtype=float)
    vel = np.array([r.velocity_m_s for r in rs], dtype=float)
    return float(np.sqrt(np.mean(att**2))), float(np.sqrt(np.mean(vel**2)) / MM)


def format_residuals(result: Any) -> list[str]:
    """End residual RMS (per axis over all datasets) before and after calibration."""
    a0, v0 = _rms(result.residuals_before)
    a1, v1 = _rms(result.residuals_after)
    return [f"end residuals rms: attitude {a0:.4g} -> {a1:.4g} arcsec, "
            f"velocity {v0:.4g} -> {v1:.4g} mm/s ({len(result.residuals_after)} datasets)"]


def truth_z(result: Any, truth: Calibration) -> np.ndarray:
    """(estimate - truth) / sigma per parameter."""
    sigma = np.asarray(result.sigma, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (result.calibration.vector - truth.vector) / sigma


def format_truth_comparison(result: Any, truth: Calibration) -> str:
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
