"""Calibration plans as data: plate poses and an ordered list of datasets made of steps.

A plan (file format ``benchd-plan/1``, read and written by :mod:`solver.io.plan`) names the
plate poses it uses and lists its datasets in the order the technician records them.  Each
dataset starts locked on its plate, rests ``rest_start_s``, is unlocked and moved through its
motion steps (:mod:`solver.plan_steps`) back onto the plate, is re-locked and rests
``rest_end_s``.

Everything here is pure: a plan is a value; it becomes simulator segments (:meth:`Plan.
dataset_plans`), a technician's checklist (:meth:`PlanDataset.words`) and a list of
findings against the protocol limits (:func:`solver.plan_check.check_plan`).  The built-in
plans are package files (``solver/plan_files/*.json``), listed and read by
:mod:`solver.io.plan` (``PLAN_NAMES``, ``builtin_plan``, ``get_plan``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver.motion import Rest, Segment, Trajectory, net_rotation
from solver.plan_steps import Phase, PlanError, Step, num, positive
from solver.plates import Plate

REST_S = 8.0  # default rest on the plate before and after every motion [s]
PLAN_FORMAT = "benchd-plan/1"


@dataclass(frozen=True)
class DatasetPlan:
    """One dataset ready to simulate: a descriptive ``name``, its plate, the motion segments
    between the rests, and the rests."""

    name: str
    plate: Plate
    motion: tuple[Segment, ...]
    rest_start_s: float = REST_S
    rest_end_s: float = REST_S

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

    def segments(self, rest_s: float | None = None) -> tuple[Segment, ...]:
        """Rest, motion, rest: the full dataset (``rest_s`` overrides both rests)."""
        r0 = self.rest_start_s if rest_s is None else rest_s
        r1 = self.rest_end_s if rest_s is None else rest_s
        return (Rest(r0), *self.motion, Rest(r1))

    def trajectory(self, C_start: np.ndarray | None = None,
                   rest_s: float | None = None) -> Trajectory:
        C = self.plate.C_nb if C_start is None else C_start
        return Trajectory(C, self.segments(rest_s))


@dataclass(frozen=True)
class PlanDataset:
    """One dataset of a plan: plate name, rests and motion steps."""

    name: str
    plate: str
    steps: tuple[Step, ...]
    rest_start_s: float = REST_S
    rest_end_s: float = REST_S

    def __post_init__(self) -> None:
        object.__setattr__(self, "steps", tuple(self.steps))
        object.__setattr__(self, "rest_start_s", positive(self.rest_start_s, "rest_start_s"))
        object.__setattr__(self, "rest_end_s", positive(self.rest_end_s, "rest_end_s"))

    @property
    def motion_s(self) -> float:
        return float(sum(s.duration_s for s in self.steps))

    @property
    def duration_s(self) -> float:
        return self.rest_start_s + self.motion_s + self.rest_end_s

    @property
    def simulatable(self) -> bool:
        return all(s.simulatable for s in self.steps)

    def motion_segments(self) -> tuple[Segment, ...]:
        return tuple(seg for s in self.steps for seg in s.segments())

    def words(self) -> str:
        """The motion in words, e.g. ``3 turns about z in 16 s, hold 8 s, ... (motion ~40 s)``."""
        return ", ".join(s.words() for s in self.steps) + f" (motion ~{num(self.motion_s)} s)"

    def phases(self) -> tuple[Phase, ...]:
        """The motion as move/hold phases (consecutive phases of one kind merged)."""
        out: list[Phase] = []
        for p in (p for s in self.steps for p in s.phases()):
            if out and out[-1].kind == p.kind == "move":
                last = out.pop()
                p = Phase("move", last.duration_s + p.duration_s, f"{last.words}, {p.words}")
            out.append(p)
        return tuple(out)


@dataclass(frozen=True)
class Plan:
    name: str
    description: str
    plates: Mapping[str, Plate]
    datasets: tuple[PlanDataset, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "plates", dict(self.plates))
        object.__setattr__(self, "datasets", tuple(self.datasets))

    @property
    def bench_time_s(self) -> float:
        """Recorded time of the whole plan (rests and motions; plate changes not counted)."""
        return float(sum(d.duration_s for d in self.datasets))

    @property
    def simulatable(self) -> bool:
        return all(d.simulatable for d in self.datasets)

    def plate_of(self, d: PlanDataset) -> Plate:
        return self.plates[d.plate]

    def dataset_plans(self) -> tuple[DatasetPlan, ...]:
        """The datasets as simulator input; PlanError naming a manual (by-hand) step."""
        out = []
        for i, d in enumerate(self.datasets):
            for j, s in enumerate(d.steps):
                if not s.simulatable:
                    raise PlanError(f"plan {self.name!r} datasets[{i}] ({d.name}) steps[{j}]: "
                                    "a manual step (motion done by hand) cannot be simulated "
                                    "or predicted")
            out.append(DatasetPlan(d.name, self.plates[d.plate], d.motion_segments(),
                                   d.rest_start_s, d.rest_end_s))
        return tuple(out)


def plan_plates(plan: Sequence[DatasetPlan]) -> dict[str, Plate]:
    """The plates a plan uses, by name, in first-use order."""
    out: dict[str, Plate] = {}
    for d in plan:
        out.setdefault(d.plate.name, d.plate)
    return out
