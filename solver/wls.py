"""One weighted-least-squares step of the stacked problem: ``A, b -> step, covariance``.

Rows are whitened (|b|^2 is the chi-square).  Columns: the 30 calibration corrections (A)
and optional nuisance parameters (N, e.g. plate-pose survey offsets, whose prior rows are
part of the stack).  The nuisance columns are eliminated first (projection onto the
orthogonal complement of their span: the calibration's marginal problem), the calibration
step is taken in human-unit coordinates along the ``basis`` directions only (the determined
subspace; the rest stays at its current value), then the nuisance step follows from it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Step:
    step: np.ndarray  # (30,) SI
    covariance: np.ndarray  # (30, 30) SI, on the basis directions only
    nuisance_step: np.ndarray  # (q,)
    nuisance_covariance: np.ndarray  # (q, q)
    ratio: float  # largest |step| / sigma over the calibration parameters
    hat_basis: np.ndarray  # (rows, r) orthonormal basis of the fitted column space

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance))

    def hat_block(self, rows: slice) -> np.ndarray:
        Q = self.hat_basis[rows]
        return Q @ Q.T


@dataclass(frozen=True)
class Reduced:
    """The calibration's marginal problem: A and b with the nuisance span projected out."""

    A: np.ndarray
    Q: np.ndarray  # (rows, q) orthonormal basis of the nuisance columns

    def project(self, x: np.ndarray) -> np.ndarray:
        return x - self.Q @ (self.Q.T @ x) if self.Q.size else x


def reduce(A: np.ndarray, N: np.ndarray) -> Reduced:
    if N.shape[1] == 0:
        return Reduced(A, np.zeros((A.shape[0], 0)))
    Q, _ = np.linalg.qr(N)
    return Reduced(A - Q @ (Q.T @ A), Q)


def determined_basis(
    A_scaled: np.ndarray, rcond: float, undetermined_factor: float, loading_tol: float = 1e-3,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(basis (30, r), undetermined directions (30, 30 - r), determined mask (30,)).

    A direction is undetermined when it is rank-deficient (singular value below ``rcond`` of
    the largest) or its 1 sigma exceeds ``undetermined_factor`` times the median over the
    observable directions; a parameter is not determined when it loads on such a direction
    by more than ``loading_tol`` (unit vectors in human units)."""
    _, s, Vt = np.linalg.svd(A_scaled, full_matrices=True)
    s = np.concatenate([s, np.zeros(Vt.shape[0] - s.size)])
    ok = s > rcond * s[0] if s[0] > 0 else np.zeros(s.size, bool)
    if np.any(ok):
        inv = 1.0 / s[ok]
        ok[np.flatnonzero(ok)[inv > undetermined_factor * float(np.median(inv))]] = False
    null = Vt[~ok].T
    mask = np.sum(null**2, axis=1) <= loading_tol**2
    return Vt[ok].T, null, mask


def wls_step(
    A: np.ndarray, b: np.ndarray, N: np.ndarray, basis: np.ndarray, scale: np.ndarray,
) -> Step:
    """Gauss-Newton step minimising |b + A dk + N dnu|^2 with dk restricted to the basis."""
    red = reduce(A, N)
    b_r = red.project(b)
    Ur, sr, Wt = np.linalg.svd((red.A * scale) @ basis, full_matrices=False)
    G = basis @ Wt.T
    step = (-G @ ((Ur.T @ b_r) / sr)) * scale
    cov = (G / sr**2) @ G.T * np.outer(scale, scale)
    sigma = np.sqrt(np.diag(cov))
    ratio = float(np.max(np.abs(step) / np.where(sigma > 0, sigma, np.inf))) if step.size else 0.0
    q = N.shape[1]
    if q:
        NtN_inv = np.linalg.inv(N.T @ N)
        nu = -NtN_inv @ (N.T @ (b + A @ step))
        M = NtN_inv @ (N.T @ A)
        nu_cov = NtN_inv + M @ cov @ M.T
    else:
        nu, nu_cov = np.zeros(0), np.zeros((0, 0))
    return Step(step, cov, nu, nu_cov, ratio, np.hstack([red.Q, Ur]))


def linear_solution_map(A: np.ndarray, N: np.ndarray, basis: np.ndarray, scale: np.ndarray,
                        d: np.ndarray) -> np.ndarray:
    """The calibration step a whitened residual change ``d`` would cause (for consider
    parameters such as the gravity magnitude)."""
    return wls_step(A, d, N, basis, scale).step
