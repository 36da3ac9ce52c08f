"""The verdict of a solve: "ok", "suspect" or "not determined", with reasons in words.

- "not determined": some parameter lies (beyond the configured threshold) in a direction
  the data do not determine; it is kept at its initial value and has no sigma.
- "suspect": the global chi-square fails at ``chi2_alpha``, a dataset failed the outlier
  test and was kept (``--keep-outliers``, or the exclusion limit was reached), the solve did
  not converge, a plate pose's estimated survey offset exceeds 3x its declared sigma, or the
  weights use declared noise that the rest windows contradict.
Excluded outliers are listed among the reasons but do not by themselves make the result
suspect: the calibration is then the re-adjustment without them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from solver import chi2
from solver.campaign import Campaign, NoiseModel
from solver.model import PARAM_NAMES
from solver.observability import Observability
from solver.rests import MeasuredNoise
from solver.result import Outlier, PlateEstimate, Quality
from solver.result_sections import (
    MeasuredNoiseFigures,
    NoiseFigures,
    NoiseReportSource,
    NoiseSection,
)
from solver.temperature import TEMPERATURE_SPAN_NOTE
from solver.thermal import THERMAL_NOTE
from solver.units import ARCSEC, DEG_PER_SQRT_H, M_PER_S_PER_SQRT_H

PLATE_WARN_FACTOR = 3.0
NOISE_RATIO_SUSPECT = 1.25  # declared vs measured beyond this (and the interval): suspect
MIN_MEASURED = 1e-3  # measured/declared below this: noise-free data, declared noise used


def noise_report(declared: NoiseModel, measured: MeasuredNoise | None, source: str,
                 report: Mapping[str, Any] | None = None) -> tuple[NoiseSection, NoiseModel]:
    """The result's ``noise`` section and the model the weights use; ``report``: the
    campaign's noise report the declared model came from, if any."""
    warnings: list[str] = []
    used = "declared"
    model = declared
    if measured is not None:
        d_arw, d_vrw = declared.arw, declared.vrw
        for name, vals, iv, dec, unit, u in (
            ("ARW", measured.arw, measured.arw_interval, d_arw, "deg/sqrt(h)", DEG_PER_SQRT_H),
            ("VRW", measured.vrw, measured.vrw_interval, d_vrw, "m/s/sqrt(h)",
             M_PER_S_PER_SQRT_H),
        ):
            for a in range(3):
                if not iv[a, 0] <= dec <= iv[a, 1]:
                    warnings.append(
                        f"{name} {'xyz'[a]}: measured {vals[a] / u:.4g} {unit} (95 % "
                        f"{iv[a, 0] / u:.4g} to {iv[a, 1] / u:.4g}) from the rest windows, "
                        f"declared {dec / u:.4g}")
        small = min(measured.arw.min() / d_arw, measured.vrw.min() / d_vrw) < MIN_MEASURED
        if small:
            warnings.append("the rest windows show almost no noise (noise-free data?): the "
                            "declared noise model weights the solve")
        elif source == "measured":
            used, model = "measured", measured.model(declared)
    else:
        warnings.append("no rest windows found in the datasets: the declared noise model "
                        "weights the solve")
    sec = NoiseSection(
        NoiseFigures.from_dict(declared.to_human()),
        None if measured is None else MeasuredNoiseFigures.from_dict(measured.to_human()),
        used, tuple(warnings), None if report is None else NoiseReportSource.from_dict(report))
    return sec, model


def plate_estimates(campaign: Campaign, names: Sequence[str], nu: np.ndarray,
                    nu_cov: np.ndarray) -> dict[str, PlateEstimate]:
    out = {}
    for i, n in enumerate(names):
        off = nu[3 * i:3 * i + 3] / ARCSEC
        sig = np.sqrt(np.diag(nu_cov)[3 * i:3 * i + 3]) / ARCSEC
        dec = np.asarray(campaign.plates[n].sigma_arcsec, float)
        warn = None
        big = np.abs(off) > PLATE_WARN_FACTOR * dec
        if np.any(big):
            which = ", ".join(f"{ax} {off[k]:+.1f}\u2033" for k, ax in
                              enumerate(("roll", "pitch", "yaw")) if big[k])
            warn = (f"plate {n}: estimated survey offset {which} exceeds "
                    f"{PLATE_WARN_FACTOR:g}x its declared sigma - re-survey this pose")
        out[n] = PlateEstimate(off, sig, dec, warn)
    return out


def assess(campaign: Campaign, determined: np.ndarray, chi2_total: float, dof: int,
           options: Any, converged: bool, outliers: Sequence[Outlier],
           plates: Mapping[str, PlateEstimate], noise: NoiseSection,
           obs: Observability, plate_reasons: Sequence[str] = (),
           notes: Sequence[str] = ()) -> Quality:
    reasons: list[str] = []
    verdict = "ok"
    p = chi2.sf(chi2_total, dof)
    undetermined = [PARAM_NAMES[i] for i in np.flatnonzero(~determined)]
    if undetermined:
        verdict = "not determined"
        reasons.append(
            f"{len(undetermined)} parameter(s) not determined by these datasets (kept at the "
            f"initial value): {', '.join(undetermined)}"
            + (f" - {obs.messages[0]}" if obs.messages else ""))

    def suspect(text: str) -> None:
        nonlocal verdict
        if verdict == "ok":
            verdict = "suspect"
        reasons.append(text)

    for o in outliers:
        if o.excluded:
            reasons.append(f"dataset {o.file} (plate {o.plate}) excluded as an outlier "
                           f"(p = {o.p_value:.2g}): {o.cause}")
        else:
            suspect(f"dataset {o.file} (plate {o.plate}) fails the outlier test "
                    f"(p = {o.p_value:.2g}) and was kept: {o.cause}")
    if p < options.chi2_alpha:
        suspect(f"chi2/dof {chi2_total / dof:.3g} (p = {p:.2g}): the residuals exceed the noise "
                "model - check the declared noise, the plate poses and the site gravity")
    if not converged:
        suspect("the solve did not converge")
    for pe in plates.values():
        if pe.warning:
            suspect(pe.warning)
    for text in plate_reasons:
        suspect(text)
    if noise.used == "declared" and noise.measured is not None:
        meas, dec = noise.measured, noise.declared
        for key, vals, ivs, d in (
            ("arw_deg_per_sqrt_h", meas.arw_deg_per_sqrt_h, meas.arw_interval,
             dec.arw_deg_per_sqrt_h),
            ("vrw_m_per_s_per_sqrt_h", meas.vrw_m_per_s_per_sqrt_h, meas.vrw_interval,
             dec.vrw_m_per_s_per_sqrt_h),
        ):
            for a, (v, (lo, hi)) in enumerate(zip(vals, ivs, strict=True)):
                r = v / d
                if not lo <= d <= hi and not 1 / NOISE_RATIO_SUSPECT <= r <= (
                        NOISE_RATIO_SUSPECT) and r > MIN_MEASURED:
                    suspect(f"declared {key} {d:.4g} disagrees with the rest windows "
                            f"({v:.4g} on axis {'xyz'[a]}): the weights use the declared noise")
    # Informational: stated with the verdict, not changing it.
    reasons += [n for n in notes
                if n.startswith(("normal gravity, not surveyed", TEMPERATURE_SPAN_NOTE,
                                 THERMAL_NOTE))]
    return Quality(verdict, tuple(reasons), p)
