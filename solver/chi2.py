"""Chi-square tail and quantile from scipy.special.

Why not scipy.stats: importing it costs ~50 MB of resident memory per process (its whole
distribution zoo), a sixth of a solve's 300 MB budget (issue 15); the solve needs only
these two functions, which scipy.stats.chi2 computes with the same special functions.
"""

from __future__ import annotations

from scipy.special import chdtrc, chdtri


def sf(x: float, dof: float) -> float:
    """P(X > x) for X ~ chi-square(dof) (scipy.stats.chi2.sf)."""
    return float(chdtrc(dof, x))


def ppf(q: float, dof: float) -> float:
    """The q-quantile of chi-square(dof) (scipy.stats.chi2.ppf)."""
    return float(chdtri(dof, 1.0 - q))
