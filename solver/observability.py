"""Observability: singular-value analysis of the whitened, unit-scaled sensitivity.

Columns are scaled to human units (ppm, arcsec, deg/h, ug, mm, ppm per rad/s), so singular
directions compare like with like.  A direction whose singular value is below ``rcond`` times
the largest is rank-deficient: the estimator keeps the initial calibration along it
(constrained) and says so.  Parameters whose 1 sigma exceeds ``factor`` times the median of
their group, and directions whose 1 sigma exceeds ``factor`` times the median over all
directions (a whole group can be weak), are described in words,
with the fix, e.g. the common rotation of both triads about the plate vertical that a
single-plate campaign cannot see.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.model import HUMAN_LABEL, PARAM_GROUPS, PARAM_NAMES
from solver.plates import Plate

_AXIS_INDEX = {(1, 2): 0, (2, 1): 0, (0, 2): 1, (2, 0): 1, (0, 1): 2, (1, 0): 2}


@dataclass(frozen=True)
class WeakDirection:
    """A poorly determined combination of parameters (unit vector in human units)."""

    vector: np.ndarray  # (30,) in scaled (human-unit) space, unit norm
    sigma: float  # 1 sigma along the direction, scaled units (inf if constrained)
    constrained: bool  # rank-deficient: kept at the initial value
    parameters: tuple[str, ...]  # the parameters that load on it, largest first
    description: str


@dataclass(frozen=True)
class Observability:
    singular_values: np.ndarray  # of the scaled whitened sensitivity, descending
    rank: int
    sigma_human: np.ndarray  # (30,) per-parameter 1 sigma, human units
    flagged: tuple[str, ...]  # parameters over the group threshold
    directions: tuple[WeakDirection, ...]

    @property
    def messages(self) -> tuple[str, ...]:
        return tuple(d.description for d in self.directions)


def _rotation_templates(offsets: tuple[int, ...] = (0, 15)) -> np.ndarray:
    """(30, 3): a small rotation (1 arcsec about body x, y, z) of the triads at ``offsets``
    (0 gyro, 15 accel) changes their misalignment entries by the skew matrix of the rotation."""
    T = np.zeros((30, 3))
    for off in offsets:
        for (i, j), axis in _AXIS_INDEX.items():
            # [theta x][i, j] = -eps_ijk theta_k
            sign = 1.0 if (i, j) in ((2, 1), (0, 2), (1, 0)) else -1.0
            T[off + 5 * i + j, axis] = sign
    return T


def _fit(T: np.ndarray, v: np.ndarray) -> tuple[float, np.ndarray]:
    coef, *_ = np.linalg.lstsq(T, v, rcond=None)
    return float(np.linalg.norm(T @ coef) / max(float(np.linalg.norm(v)), 1e-300)), coef


def _describe(v: np.ndarray, sigma: float, constrained: bool, plates: Sequence[Plate]) -> str:
    fit, coef = _fit(_rotation_templates(), v)
    for triad, off in (("accelerometer", 15), ("gyro", 0)):
        fit_one, coef_one = _fit(_rotation_templates((off,)), v)
        if fit_one > 0.9 and fit < 0.9:
            axis = coef_one / np.linalg.norm(coef_one)
            ax_txt = "[" + ", ".join(f"{a:+.2f}" for a in axis) + "]"
            amount = "constrained: the initial value is kept" if constrained else (
                f"1 sigma {sigma * np.linalg.norm(coef_one):.3g} arcsec")
            return (
                f"rotation of the {triad} triad alone about body axis {ax_txt} is weakly "
                f"observable ({amount}): little in the data ties the {triad} triad's orientation "
                "to the plate (typical of velocity-only solves) - use the end-attitude "
                "measurements (not velocity-only), or add plate poses and holds in more "
                "orientations"
            )
    size = "not observable (constrained: the initial value is kept)" if constrained else (
        f"weakly observable (1 sigma {sigma:.3g} along it)"
    )
    if fit > 0.9:
        axis = coef / np.linalg.norm(coef)
        if not constrained:  # the rotation angle per unit step along v is |coef| arcsec
            size = f"weakly observable (1 sigma {sigma * np.linalg.norm(coef):.3g} arcsec)"
        verticals = [p.C_nb[2, :] for p in plates]  # body components of the plate's down axis
        along = [abs(float(axis @ u)) for u in verticals]
        ax_txt = "[" + ", ".join(f"{a:+.2f}" for a in axis) + "]"
        if verticals and min(along) > 0.95:
            names = ", ".join(sorted({p.name for p in plates}))
            return (
                f"common rotation of both triads about the plate vertical (body axis {ax_txt}) "
                f"is {size}: every dataset starts on plate pose(s) {names} with the same "
                "vertical, so only Earth rate sees it - add datasets that start on a different "
                "plate pose (e.g. on its side, roll 90 deg, or on its nose, pitch 90 deg)"
            )
        return (
            f"common rotation of both triads about body axis {ax_txt} is {size} - add datasets "
            "that start on plate poses whose verticals are not parallel to this axis"
        )
    order = np.argsort(-np.abs(v))
    top = [i for i in order[:6] if abs(v[i]) >= 0.2] or [int(order[0])]
    terms = " ".join(f"{v[i]:+.2f} {PARAM_NAMES[i]} [{HUMAN_LABEL[i]}]" for i in top)
    groups = {PARAM_GROUPS[i] for i in top}
    hint = "add motions and plate poses that separate these parameters"
    if groups & {"gyro_quadratic", "accel_lever_arm"}:
        hint = "add fast rotations (> 1.5 rad/s) about each axis in both directions"
    elif groups & {"accel_bias", "accel_scale", "gyro_bias"}:
        hint = "hold the IMU still in more orientations (flip and hold on every axis)"
    if constrained:
        return f"combination {terms} is not observable (constrained: initial value kept) - {hint}"
    return f"combination {terms} is weakly observable (1 sigma {sigma:.3g} along it) - {hint}"


def analyse(
    A_scaled: np.ndarray,
    plates: Sequence[Plate],
    factor: float = 10.0,
    rcond: float = 1e-9,
) -> tuple[Observability, np.ndarray, np.ndarray, np.ndarray]:
    """SVD of the scaled whitened sensitivity.  Returns the report and (U, s, Vt) truncated
    to the observable rank, for the estimator's step and covariance."""
    U, s, Vt = np.linalg.svd(A_scaled, full_matrices=False)
    rank = int(np.sum(s > rcond * s[0])) if s.size and s[0] > 0 else 0
    if Vt.shape[0] < Vt.shape[1]:
        # Fewer rows than parameters: complete the null space (V's missing rows).
        _, _, Vfull = np.linalg.svd(A_scaled, full_matrices=True)
        Vt = np.vstack([Vt, Vfull[Vt.shape[0]:]])
        s = np.concatenate([s, np.zeros(Vt.shape[1] - s.size)])
    Vr, sr = Vt[:rank], s[:rank]
    var = np.sum((Vr / sr[:, None]) ** 2, axis=0)
    sigma = np.sqrt(var)
    flagged: list[int] = []
    for g in sorted(set(PARAM_GROUPS)):
        idx = [i for i, gi in enumerate(PARAM_GROUPS) if gi == g]
        med = np.median(sigma[idx])
        flagged += [i for i in idx if sigma[i] > factor * med]
    directions: list[WeakDirection] = []
    seen: set[int] = set()
    for k in range(rank, Vt.shape[0]):  # rank-deficient directions: always reported
        seen.add(k)
        v = Vt[k]
        directions.append(_direction(v, np.inf, True, plates))
    for i in flagged:
        k = int(np.argmax((Vr[:, i] / sr) ** 2))
        if k not in seen:
            seen.add(k)
            directions.append(_direction(Vr[k], 1.0 / sr[k], False, plates))
    # A whole group can be weak (then its median is too): also report every direction whose
    # 1 sigma exceeds ``factor`` times the median over all directions (human units).
    if rank:
        limit = factor * float(np.median(1.0 / sr))
        for weak in np.flatnonzero(1.0 / sr > limit):
            k = int(weak)
            if k not in seen:
                seen.add(k)
                directions.append(_direction(Vr[k], 1.0 / sr[k], False, plates))
    obs = Observability(
        s, rank, sigma, tuple(PARAM_NAMES[i] for i in flagged), tuple(directions)
    )
    return obs, U[:, :rank], sr, Vr


def _direction(v: np.ndarray, sigma: float, constrained: bool, plates) -> WeakDirection:
    v = v if v[np.argmax(np.abs(v))] > 0 else -v
    order = np.argsort(-np.abs(v))
    params = tuple(PARAM_NAMES[i] for i in order if abs(v[i]) >= 0.1)
    return WeakDirection(v, sigma, constrained, params, _describe(v, sigma, constrained, plates))
