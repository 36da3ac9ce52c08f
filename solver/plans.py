"""Calibration plans as data: dry-runnable lists of datasets (plate + motion segments).

Every dataset is rest on its plate, a ~40 s motion that ends back on the plate, and rest
again (the rests are added by the simulator / the bench procedure, ``REST_S`` each).  Plans:

``standard``      30 datasets, 10 on each of 3 plate poses (level, side, nose) whose verticals
                  span 3 axes, so all 30 parameters are observable.  Per pose: slow whole
                  turns +/- about each body axis (scale, misalignment); fast turns +/- (peak
                  2.36 rad/s) about each axis (gyro quadratic, lever arm via centripetal
                  force); two flip-and-holds about the two horizontal body axes (accel
                  scale/bias and gyro bias, 6 orientations over the plan); one compound
                  90/90 deg rotation with a hold; one windowed sea motion.
``single-plate``  the same 30 motions, all from ``level``: the observability trap (a common
                  rotation of both triads about the plate vertical is only seen by Earth rate).
``validation``    one 600 s windowed sea motion at 4x amplitude from ``level``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from solver.campaign import Plate
from solver.motion import Rest, Rotate, Sea, Segment, Trajectory, Turns, net_rotation

REST_S = 8.0  # rest on the plate before and after every motion [s]

PLATES: dict[str, Plate] = {
    "level": Plate("level", 0.0, 0.0, 0.0),
    "side": Plate("side", 90.0, 0.0, 0.0),
    "nose": Plate("nose", 0.0, 90.0, 0.0),
}


@dataclass(frozen=True)
class DatasetPlan:
    """One dataset of a plan: a descriptive ``name``, its plate and the motion between rests."""

    name: str
    plate: Plate
    motion: tuple[Segment, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "motion", tuple(self.motion))
        R = net_rotation(self.motion)
        err = float(np.abs(R - np.eye(3)).max())
        if err > 1e-9:
            raise ValueError(
                f"plan dataset {self.name!r}: motion does not return to the plate "
                f"(net rotation differs from I by {err:.3g})"
            )

    @property
    def motion_duration(self) -> float:
        return float(sum(s.duration for s in self.motion))

    def segments(self, rest_s: float = REST_S) -> tuple[Segment, ...]:
        """Rest, motion, rest: the full dataset."""
        return (Rest(rest_s), *self.motion, Rest(rest_s))

    def trajectory(self, C_start: np.ndarray | None = None, rest_s: float = REST_S) -> Trajectory:
        C = self.plate.C_nb if C_start is None else C_start
        return Trajectory(C, self.segments(rest_s))


def _horizontal_axes(plate: Plate) -> list[str]:
    """The two body axes that are horizontal on this plate (flip axes that move gravity)."""
    down_b = plate.C_nb.T @ np.array([0.0, 0.0, 1.0])
    return [a for i, a in enumerate("xyz") if abs(down_b[i]) < 0.5]


def _motions_for(plate: Plate) -> list[tuple[str, tuple[Segment, ...]]]:
    out: list[tuple[str, tuple[Segment, ...]]] = []
    for a in "xyz":
        # One turn each way: peak 0.70 rad/s.
        out.append((f"turns-{a}", (Turns(a, 1, 18.0), Rest(4.0), Turns(f"-{a}", 1, 18.0))))
    for a in "xyz":
        # Three turns each way in 16 s: peak 2.36 rad/s for the quadratic and lever-arm terms.
        out.append((f"fast-{a}", (Turns(a, 3, 16.0), Rest(8.0), Turns(f"-{a}", 3, 16.0))))
    for a in _horizontal_axes(plate):
        out.append((f"flip-{a}", (Rotate(a, np.pi, 8.0), Rest(24.0), Rotate(a, -np.pi, 8.0))))
    a1, a2 = _horizontal_axes(plate)
    q = np.pi / 2
    out.append(
        (
            f"compound-{a1}{a2}",
            (Rotate(a1, q, 6.0), Rotate(a2, q, 6.0), Rest(16.0), Rotate(a2, -q, 6.0),
             Rotate(a1, -q, 6.0)),
        )
    )
    out.append(("sea", (Sea(40.0, scale=3.0, windowed=True),)))
    return out


def _standard() -> tuple[DatasetPlan, ...]:
    return tuple(
        DatasetPlan(f"{p.name}/{m}", p, segs)
        for p in PLATES.values()
        for m, segs in _motions_for(p)
    )


def _single_plate() -> tuple[DatasetPlan, ...]:
    level = PLATES["level"]
    # The same motions as `standard` (each keeps the name of the pose it was designed for).
    return tuple(DatasetPlan(f"level/{d.name}", level, d.motion) for d in _standard())


def _validation() -> tuple[DatasetPlan, ...]:
    return (DatasetPlan("level/sea-600s-x4", PLATES["level"], (Sea(600.0, scale=4.0),)),)


_PLANS = {"standard": _standard, "single-plate": _single_plate, "validation": _validation}
PLAN_NAMES: tuple[str, ...] = tuple(_PLANS)


def get_plan(name: str) -> tuple[DatasetPlan, ...]:
    """The named plan; ValueError naming the allowed plans otherwise."""
    try:
        build = _PLANS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown plan {name!r}; allowed plans: {', '.join(PLAN_NAMES)}") from None
    return build()


def plan_plates(plan: Sequence[DatasetPlan]) -> dict[str, Plate]:
    """The plates a plan uses, by name, in first-use order."""
    out: dict[str, Plate] = {}
    for d in plan:
        out.setdefault(d.plate.name, d.plate)
    return out
