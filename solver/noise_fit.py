"""IEEE Std 952 noise terms fitted to an overlapping Allan variance, with intervals.

Model of the Allan variance of one axis (IEEE Std 952-1997 Annex C; y = rate or specific
force, tau in s)::

    avar(tau) = 3 Q^2 / tau^2      quantization  Q   [rad] or [m/s]        (white PM)
              + N^2 / tau          random walk   N   [rad/sqrt(s)] ARW, [m/s/sqrt(s)] VRW
              + (2 ln2 / pi) B^2   bias instability B [rad/s] or [m/s^2]   (flicker FM)
              + K^2 tau / 3        rate random walk K [rad/s/sqrt(s)] or [m/s^2/sqrt(s)]

Fit: non-negative weighted least squares on avar, weights from each tau's equivalent degrees
of freedom (Greenhall's algorithm, allantools.edf_greenhall) for the noise type that
dominates the fitted curve at that tau; twice re-weighted.

Interval of a term (95 % by default): the tau where the term is best determined (smallest
relative uncertainty sqrt(2/edf) / fraction of the curve it makes up) is taken as its
measurement; the chi-square interval of avar there, less the other fitted terms, divided by
the term's shape.  One tau's information is a conservative stand-in for the correlated
octaves of the same record (tests check the coverage on 20 simulated records).

A term that never makes up ``min_fraction`` of the curve at a tau with at least
``min_edf`` degrees of freedom, or whose interval reaches zero, is not resolved by the
record: its value is None, a warning says why, and ``upper`` still bounds it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import allantools
import numpy as np
import scipy.optimize
import scipy.stats

from solver.allan import AllanCurve

TERMS = ("quantization", "random_walk", "bias_instability", "rate_random_walk")
# allantools noise exponent alpha of S_y(f) ~ f^alpha for each term
_ALPHA = {"quantization": 2, "random_walk": 0, "bias_instability": -1, "rate_random_walk": -2}
_BI = 2.0 * math.log(2.0) / math.pi
CONFIDENCE = 0.95
MIN_M_INTERVAL = 4


def shapes(tau: np.ndarray) -> np.ndarray:
    """(K, 4) avar of each term per unit coefficient (coefficients are Q^2, N^2, B^2, K^2)."""
    tau = np.asarray(tau, dtype=float)
    return np.column_stack([3.0 / tau**2, 1.0 / tau, np.full_like(tau, _BI), tau / 3.0])


def edf(alpha: int, m: int, n_samples: int) -> float:
    """Equivalent degrees of freedom of the overlapping Allan variance (Greenhall 2004), at
    least 1; falls back to the simple approximation where Greenhall's has no case."""
    n_phase = n_samples + 1
    if 2 * m > n_samples:
        return 1.0
    try:
        v = float(allantools.edf_greenhall(alpha, 2, int(m), n_phase, overlapping=True))
    except (NotImplementedError, AssertionError, ValueError, ZeroDivisionError):
        v = float(allantools.edf_simple(n_phase, int(m), alpha))
    if not math.isfinite(v) or v < 1.0:
        v = 1.0
    return v


def avar_interval(avar: np.ndarray, dof: np.ndarray, confidence: float = CONFIDENCE
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Chi-square interval of an Allan variance estimate with ``dof`` degrees of freedom
    (NIST SP 1065 eq. 45)."""
    a = (1.0 - confidence) / 2.0
    lo = avar * dof / scipy.stats.chi2.ppf(1.0 - a, dof)
    hi = avar * dof / scipy.stats.chi2.ppf(a, dof)
    return lo, hi


@dataclass(frozen=True)
class TermFit:
    """One term of one axis; coefficients as in the model (Q, N, B, K in SI)."""

    value: float | None  # None: not resolved by the record
    interval: tuple[float, float] | None
    upper: float  # upper bound (also when not resolved)
    tau_s: float  # tau at which the interval was taken
    fraction: float  # share of the fitted curve at that tau


@dataclass(frozen=True)
class AxisFit:
    terms: dict[str, TermFit]
    model_avar: np.ndarray  # (K,) fitted curve
    edf: np.ndarray  # (K,) degrees of freedom used
    avar_lo: np.ndarray  # (K,) interval of each measured avar
    avar_hi: np.ndarray
    warnings: tuple[str, ...]


def _dominant_alpha(contrib: np.ndarray) -> np.ndarray:
    alphas = np.array([_ALPHA[t] for t in TERMS])
    return alphas[np.argmax(contrib, axis=1)]


def fit_axis(curve: AllanCurve, axis: int, label: str = "", min_fraction: float = 0.5,
             min_edf: float = 3.0, confidence: float = CONFIDENCE) -> AxisFit:
    """Fit the four terms to one axis of ``curve``; ``label`` names the axis in warnings."""
    avar = curve.avar[:, axis]
    tau = curve.tau_s
    A = shapes(tau)
    ok = avar > 0
    if ok.sum() < 2:
        raise ValueError(f"{label}: Allan variance has fewer than 2 usable taus "
                         f"(record of {curve.n_samples} samples is too short)")
    dof = np.array([edf(0, int(m), curve.n_samples) for m in curve.m])
    model = avar.copy()
    coef = np.zeros(4)
    for _ in range(3):
        sd = np.maximum(model, 1e-300) * np.sqrt(2.0 / dof)
        w = ok / sd
        coef, _ = scipy.optimize.nnls(A * w[:, None], avar * w)
        contrib = A * coef
        model = contrib.sum(axis=1)
        if not np.all(model > 0):
            model = np.where(model > 0, model, avar)
        alpha = _dominant_alpha(contrib)
        dof = np.array([edf(int(a), int(m), curve.n_samples)
                        for a, m in zip(alpha, curve.m, strict=True)])
    # Misfit beyond what the degrees of freedom allow (discrete-time effects at the shortest
    # taus, unmodelled terms) widens every interval by the reduced chi-square of the fit.
    resid = (avar - model) / (np.maximum(model, 1e-300) * np.sqrt(2.0 / dof))
    n_fit = int(ok.sum())
    chi2_red = float(np.sum(resid[ok] ** 2) / max(n_fit - int(np.sum(coef > 0)), 1))
    dof = dof / max(chi2_red, 1.0)
    lo_av, hi_av = avar_interval(avar, dof, confidence)
    contrib = A * coef
    frac = contrib / np.maximum(model, 1e-300)[:, None]
    warnings: list[str] = []
    terms: dict[str, TermFit] = {}
    rel = np.sqrt(2.0 / dof)
    for i, name in enumerate(TERMS):
        usable = ok & (dof >= min_edf)
        # upper bound: the tightest of avar_hi / shape over the usable taus
        ub = float(np.min(hi_av[usable] / A[usable, i])) if usable.any() else float("inf")
        # the interval's tau: where the term dominates (>= min_fraction) and is best
        # determined; the shortest taus (m < MIN_M_INTERVAL) are left out: discrete-time
        # effects (anti-alias filters, flicker at one sample) bend the curve there
        cand = usable & (curve.m >= MIN_M_INTERVAL) & (frac[:, i] >= min_fraction)
        if coef[i] > 0 and cand.any():
            best = int(np.argmin(np.where(cand, rel / np.maximum(frac[:, i], 1e-12), np.inf)))
        else:
            best = int(np.argmax(np.where(usable, frac[:, i], -1.0))) if usable.any() else 0
        f = float(frac[best, i])
        others = model[best] - contrib[best, i]
        lo_c = (lo_av[best] - others) / A[best, i]
        hi_c = (hi_av[best] - others) / A[best, i]
        c = float(coef[i])
        lo_c, hi_c = min(lo_c, c), max(hi_c, c)
        upper = math.sqrt(max(min(ub, hi_c) if coef[i] > 0 else ub, 0.0))
        resolved = bool(coef[i] > 0 and cand.any() and lo_c > 0)
        if resolved:
            terms[name] = TermFit(math.sqrt(c), (math.sqrt(lo_c), math.sqrt(hi_c)), upper,
                                  float(tau[best]), f)
        else:
            terms[name] = TermFit(None, None, upper, float(tau[best]), max(f, 0.0))
            warnings.append(_why(name, label, curve, f, upper))
    return AxisFit(terms, model, dof, lo_av, hi_av, tuple(warnings))


def _why(name: str, label: str, curve: AllanCurve, f: float, upper: float) -> str:
    what = name.replace("_", " ")
    dur = curve.duration_s
    if name in ("bias_instability", "rate_random_walk"):
        need = ("the flat floor of the curve" if name == "bias_instability"
                else "the rising +1/2 slope at long taus")
        return (f"{label}: {what} not resolved: a record of {dur:.6g} s does not reach "
                f"{need} (the term is at most {f:.0%} of the curve at any tau with enough "
                f"degrees of freedom); upper bound {upper:.3g} SI; record longer to resolve it")
    return (f"{label}: {what} not resolved (at most {f:.0%} of the curve at any usable tau; "
            f"upper bound {upper:.3g} SI)")
