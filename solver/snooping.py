"""Dataset outliers by data snooping (Baarda), on the whitened stacked problem.

After a solve the whitened post-fit residual of dataset i is r_i = [(I - H) w]_i, with H the
hat matrix (orthogonal projection onto the columns of the whitened design, nuisance columns
included) and w ~ N(0, I) under the noise model.  Its covariance is S_i = I - H_ii, i.e.
Sigma_i - H_i P H_i^T in unwhitened terms, so T_i = r_i^T S_i^+ r_i is chi-square with
rank(S_i) degrees of freedom.  The worst dataset beyond the Bonferroni-corrected level
alpha / m is the outlier candidate; the caller removes it, re-solves and tests again.

The estimated gross error of the dataset's end errors is L S_i^+ r_i (L the whitener's
inverse): its shape names the cause (an end-attitude jump is a missed lock, a velocity-only
excess motion during a rest).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver import chi2
from solver.units import ARCSEC, MM


@dataclass(frozen=True)
class BlockTest:
    index: int  # dataset index in the campaign
    statistic: float
    dof: int
    p_value: float
    gross_error: np.ndarray  # (k,) unwhitened end-error excess, SI ([psi; dv] or [dv])
    attitude_share: float  # fraction of the statistic carried by the attitude rows


def block_tests(
    r: np.ndarray, hat_blocks: Sequence[np.ndarray], whiteners: Sequence[np.ndarray],
    indices: Sequence[int], attitude_rows: int,
) -> list[BlockTest]:
    """One test per dataset block: r (m*k,) whitened residuals, hat_blocks (k, k) diagonal
    blocks of H, whiteners R_i (k, k) with |R_i e|^2 = e^T Sigma_i^-1 e."""
    k = hat_blocks[0].shape[0] if hat_blocks else 0
    out = []
    for j, (Hb, R, idx) in enumerate(zip(hat_blocks, whiteners, indices, strict=True)):
        ri = r[j * k:(j + 1) * k]
        S = np.eye(k) - 0.5 * (Hb + Hb.T)
        ev, U = np.linalg.eigh(S)
        keep = ev > 1e-9
        dof = int(np.sum(keep))
        if dof == 0:
            continue  # this dataset alone determines its own fit: it cannot be tested
        proj = U[:, keep].T @ ri
        stat = float(np.sum(proj**2 / ev[keep]))
        g_w = U[:, keep] @ (proj / ev[keep])  # S^+ r
        gross = np.linalg.solve(R, g_w)
        # R is lower triangular for Cholesky whiteners: its first rows see attitude only.
        share = float(np.sum((R[:attitude_rows] @ gross) ** 2)) / max(
            float(np.sum((R @ gross) ** 2)), 1e-300) if attitude_rows else 0.0
        out.append(BlockTest(idx, stat, dof, chi2.sf(stat, dof), gross, share))
    return out


def worst(tests: Sequence[BlockTest], alpha: float, m: int) -> BlockTest | None:
    """The dataset with the smallest p-value if it is below alpha / m (Bonferroni)."""
    if not tests:
        return None
    t = min(tests, key=lambda x: x.p_value)
    return t if t.p_value < alpha / max(m, 1) else None


def describe_cause(t: BlockTest, C_plate: np.ndarray, plate: str, velocity_only: bool) -> str:
    """The likely cause in words from the shape of the gross error."""
    g = t.gross_error
    if not velocity_only and t.attitude_share >= 0.5:
        psi_b = C_plate.T @ g[:3]  # body axes of the plate pose
        ang = float(np.linalg.norm(psi_b)) / ARCSEC
        axis = "xyz"[int(np.argmax(np.abs(psi_b)))]
        vec = ", ".join(f"{x / ARCSEC:+.0f}" for x in psi_b)
        return (f"end attitude {ang:.0f}\u2033 off, mostly about body {axis} ([{vec}]\u2033): "
                f"the re-lock missed the plate - record it again on plate {plate}")
    dv = g[-3:]
    return (f"end velocity {np.linalg.norm(dv) / MM:.1f} mm/s beyond the noise model "
            f"([{', '.join(f'{x / MM:+.1f}' for x in dv)}] mm/s NED): the IMU moved during a "
            f"rest or the lock slipped - record it again on plate {plate}")
