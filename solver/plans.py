"""Calibration plans as data: plate poses and an ordered list of datasets made of steps.

A plan (file format ``benchd-plan/1``, read and written by :mod:`solver.io.plan`) names the
plate poses it uses and lists its datasets in the order the technician records them.  Each
dataset starts locked on its plate, rests ``rest_start_s``, is unlocked and moved through its
motion steps back onto the plate, is re-locked and rests ``rest_end_s``.  Motion steps:

``rotate``    rotate by ``angle_deg`` about a body axis in ``duration_s`` (smooth profile)
``turns``     whole turns about a body axis in ``duration_s``
``hold``      a planned hold off the plate inside the motion (the motion continues after it)
``flip``      rotate ``angle_deg`` (default 180) about an axis in ``flip_s``, hold ``hold_s``,
              rotate back in ``flip_s``
``compound``  rotate ``angle_deg`` (default 90) about ``axes[0]`` then ``axes[1]``
              (``rotate_s`` each), hold ``hold_s``, undo both in reverse order
``sea``       paper Eq 30 sea motion times ``scale``, windowed so it starts and ends still
``manual``    a motion done by hand, described in ``text``, expected to take ``duration_s``
              (a plan with one cannot be simulated or predicted)

Everything here is pure: a plan is a value; it becomes simulator segments (:meth:`Plan.
dataset_plans`), a technician's checklist (:meth:`PlanDataset.words`) and a list of
findings against the protocol limits (:func:`check_plan`).  The built-in plans are package
files (``solver/plan_files/*.json``); :func:`get_plan` returns their simulatable datasets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.campaign import Plate
from solver.motion import Rest, Rotate, Sea, Segment, Trajectory, Turns, net_rotation, parse_axis
from solver.plan_limits import PlanLimits
from solver.rotation import log_so3

REST_S = 8.0  # default rest on the plate before and after every motion [s]
PLAN_FORMAT = "benchd-plan/1"

# The three standard poses: their verticals span the body axes, so every parameter is seen.
PLATES: dict[str, Plate] = {
    "level": Plate("level", 0.0, 0.0, 0.0),
    "side": Plate("side", 90.0, 0.0, 0.0),
    "nose": Plate("nose", 0.0, 90.0, 0.0),
}


class PlanError(ValueError):
    """A malformed plan; the message names the file, the dataset, the step and the field."""


# --- steps ---------------------------------------------------------------------------------
def _positive(value: float, what: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0.0:
        raise PlanError(f"{what}: must be a number > 0, got {value!r}")
    return v


def _angle(value: float, what: str = "angle_deg") -> float:
    a = float(value)
    if not math.isfinite(a) or a == 0.0:
        raise PlanError(f"{what}: must be a finite non-zero number, got {value!r}")
    return a


def _axis(axis: str, what: str) -> str:
    if not isinstance(axis, str):
        raise PlanError(f"{what}: expected 'x', 'y' or 'z' (optionally signed), got {axis!r}")
    try:
        parse_axis(axis)
    except ValueError:
        raise PlanError(f"{what}: expected 'x', 'y' or 'z' (optionally signed), got {axis!r}"
                        ) from None
    return axis.strip().lower()


def _axis_words(axis: str) -> str:
    return axis.lstrip("+")


def _num(x: float) -> str:
    return f"{x:g}"


@dataclass(frozen=True)
class Phase:
    """A part of a motion as the technician lives it: moving or a planned hold."""

    kind: str  # "move" or "hold"
    duration_s: float
    words: str


class Step:
    """Base of the motion steps: ``type``, ``duration_s``, segments, words, phases."""

    type: str = ""
    duration_s: float

    def segments(self) -> tuple[Segment, ...]:  # pragma: no cover - every step overrides
        raise NotImplementedError

    @property
    def simulatable(self) -> bool:
        return True

    def words(self) -> str:  # pragma: no cover
        raise NotImplementedError

    def phases(self) -> tuple[Phase, ...]:
        return (Phase("move", self.duration_s, self.words()),)

    def fields(self) -> dict[str, object]:  # pragma: no cover
        raise NotImplementedError

    def to_dict(self) -> dict[str, object]:
        return {"type": self.type, **self.fields()}


@dataclass(frozen=True)
class RotateStep(Step):
    axis: str
    angle_deg: float
    duration_s: float
    type: str = field(default="rotate", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _axis(self.axis, "axis"))
        object.__setattr__(self, "angle_deg", _angle(self.angle_deg))
        object.__setattr__(self, "duration_s", _positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Rotate(self.axis, math.radians(self.angle_deg), self.duration_s),)

    def words(self) -> str:
        return f"rotate {_num(self.angle_deg)}° about {_axis_words(self.axis)} in " \
               f"{_num(self.duration_s)} s"

    def fields(self) -> dict[str, object]:
        return {"axis": self.axis, "angle_deg": self.angle_deg, "duration_s": self.duration_s}


@dataclass(frozen=True)
class TurnsStep(Step):
    axis: str
    turns: float
    duration_s: float
    type: str = field(default="turns", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _axis(self.axis, "axis"))
        n = float(self.turns)
        if not math.isfinite(n) or n <= 0.0:
            raise PlanError(f"turns: must be a number > 0 (use axis '-x' to turn the other way), "
                            f"got {self.turns!r}")
        object.__setattr__(self, "turns", n)
        object.__setattr__(self, "duration_s", _positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Turns(self.axis, self.turns, self.duration_s),)

    def words(self) -> str:
        n = _num(self.turns)
        return f"{n} turn{'' if self.turns == 1 else 's'} about {_axis_words(self.axis)} in " \
               f"{_num(self.duration_s)} s"

    def fields(self) -> dict[str, object]:
        return {"axis": self.axis, "turns": self.turns, "duration_s": self.duration_s}


@dataclass(frozen=True)
class HoldStep(Step):
    duration_s: float
    type: str = field(default="hold", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", _positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Rest(self.duration_s),)

    def words(self) -> str:
        return f"hold {_num(self.duration_s)} s"

    def phases(self) -> tuple[Phase, ...]:
        return (Phase("hold", self.duration_s, self.words()),)

    def fields(self) -> dict[str, object]:
        return {"duration_s": self.duration_s}


@dataclass(frozen=True)
class FlipStep(Step):
    axis: str
    flip_s: float
    hold_s: float
    angle_deg: float = 180.0
    type: str = field(default="flip", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "axis", _axis(self.axis, "axis"))
        object.__setattr__(self, "flip_s", _positive(self.flip_s, "flip_s"))
        object.__setattr__(self, "hold_s", _positive(self.hold_s, "hold_s"))
        object.__setattr__(self, "angle_deg", _angle(self.angle_deg))

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return 2.0 * self.flip_s + self.hold_s

    def segments(self) -> tuple[Segment, ...]:
        a = math.radians(self.angle_deg)
        return (Rotate(self.axis, a, self.flip_s), Rest(self.hold_s),
                Rotate(self.axis, -a, self.flip_s))

    def words(self) -> str:
        return (f"flip {_num(self.angle_deg)}° about {_axis_words(self.axis)} "
                f"({_num(self.flip_s)} s), hold {_num(self.hold_s)} s, flip back "
                f"({_num(self.flip_s)} s)")

    def phases(self) -> tuple[Phase, ...]:
        ax = _axis_words(self.axis)
        return (Phase("move", self.flip_s, f"flip {_num(self.angle_deg)}° about {ax}"),
                Phase("hold", self.hold_s, f"hold {_num(self.hold_s)} s"),
                Phase("move", self.flip_s, f"flip back about {ax}"))

    def fields(self) -> dict[str, object]:
        return {"axis": self.axis, "angle_deg": self.angle_deg, "flip_s": self.flip_s,
                "hold_s": self.hold_s}


@dataclass(frozen=True)
class CompoundStep(Step):
    axes: tuple[str, str]
    rotate_s: float
    hold_s: float
    angle_deg: float = 90.0
    type: str = field(default="compound", init=False)

    def __post_init__(self) -> None:
        axes = self.axes
        if isinstance(axes, str) or not isinstance(axes, Sequence) or len(axes) != 2:
            raise PlanError(f"axes: expected a list of 2 axes, e.g. [\"x\", \"y\"], got {axes!r}")
        object.__setattr__(self, "axes", (_axis(axes[0], "axes[0]"), _axis(axes[1], "axes[1]")))
        object.__setattr__(self, "rotate_s", _positive(self.rotate_s, "rotate_s"))
        object.__setattr__(self, "hold_s", _positive(self.hold_s, "hold_s"))
        object.__setattr__(self, "angle_deg", _angle(self.angle_deg))

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return 4.0 * self.rotate_s + self.hold_s

    def segments(self) -> tuple[Segment, ...]:
        a = math.radians(self.angle_deg)
        a1, a2 = self.axes
        T = self.rotate_s
        return (Rotate(a1, a, T), Rotate(a2, a, T), Rest(self.hold_s), Rotate(a2, -a, T),
                Rotate(a1, -a, T))

    def words(self) -> str:
        a1, a2 = (_axis_words(a) for a in self.axes)
        ang = _num(self.angle_deg)
        return (f"rotate {ang}° about {a1} then {ang}° about {a2} ({_num(self.rotate_s)} s "
                f"each), hold {_num(self.hold_s)} s, undo: {a2} then {a1}")

    def phases(self) -> tuple[Phase, ...]:
        a1, a2 = (_axis_words(a) for a in self.axes)
        ang, T = _num(self.angle_deg), 2.0 * self.rotate_s
        return (Phase("move", T, f"rotate {ang}° about {a1} then {ang}° about {a2}"),
                Phase("hold", self.hold_s, f"hold {_num(self.hold_s)} s"),
                Phase("move", T, f"undo: {a2} then {a1}"))

    def fields(self) -> dict[str, object]:
        return {"axes": list(self.axes), "angle_deg": self.angle_deg,
                "rotate_s": self.rotate_s, "hold_s": self.hold_s}


@dataclass(frozen=True)
class SeaStep(Step):
    duration_s: float
    scale: float = 1.0
    ramp_s: float = 6.0
    type: str = field(default="sea", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", _positive(self.duration_s, "duration_s"))
        object.__setattr__(self, "scale", _positive(self.scale, "scale"))
        object.__setattr__(self, "ramp_s", _positive(self.ramp_s, "ramp_s"))
        if 2.0 * self.ramp_s > self.duration_s:
            raise PlanError(f"ramp_s: the two ramps ({_num(self.ramp_s)} s each) must fit in "
                            f"duration_s {_num(self.duration_s)}")

    def segments(self) -> tuple[Segment, ...]:
        return (Sea(self.duration_s, scale=self.scale, windowed=True, ramp_s=self.ramp_s),)

    def words(self) -> str:
        return f"sea motion x{_num(self.scale)} for {_num(self.duration_s)} s"

    def fields(self) -> dict[str, object]:
        return {"duration_s": self.duration_s, "scale": self.scale, "ramp_s": self.ramp_s}


@dataclass(frozen=True)
class ManualStep(Step):
    text: str
    duration_s: float
    type: str = field(default="manual", init=False)

    def __post_init__(self) -> None:
        if not isinstance(self.text, str) or not self.text.strip():
            raise PlanError(f"text: expected a non-empty description, got {self.text!r}")
        object.__setattr__(self, "duration_s", _positive(self.duration_s, "duration_s"))

    @property
    def simulatable(self) -> bool:
        return False

    def segments(self) -> tuple[Segment, ...]:
        raise PlanError("a manual step (motion done by hand) cannot be simulated")

    def words(self) -> str:
        return f"{self.text.strip()} (~{_num(self.duration_s)} s, by hand)"

    def fields(self) -> dict[str, object]:
        return {"text": self.text, "duration_s": self.duration_s}


STEP_TYPES: dict[str, type[Step]] = {
    "rotate": RotateStep, "turns": TurnsStep, "hold": HoldStep, "flip": FlipStep,
    "compound": CompoundStep, "sea": SeaStep, "manual": ManualStep,
}


# --- datasets and plans --------------------------------------------------------------------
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
        object.__setattr__(self, "rest_start_s", _positive(self.rest_start_s, "rest_start_s"))
        object.__setattr__(self, "rest_end_s", _positive(self.rest_end_s, "rest_end_s"))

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
        return ", ".join(s.words() for s in self.steps) + f" (motion ~{_num(self.motion_s)} s)"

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


def closure_error_deg(steps: Sequence[Step]) -> float:
    """Angle [deg] by which simulatable steps fail to return to the start attitude."""
    R = net_rotation([seg for s in steps for seg in s.segments()])
    return float(np.degrees(np.linalg.norm(log_so3(R))))


# --- checks against the protocol limits ----------------------------------------------------
@dataclass(frozen=True)
class Finding:
    severity: str  # "error" or "warning"
    where: str  # e.g. "datasets[3] (side/flip-x) steps[0]"
    message: str

    def __str__(self) -> str:
        return f"{self.severity}: {self.where}: {self.message}"


def check_plan(plan: Plan, limits: PlanLimits | None = None) -> tuple[Finding, ...]:
    """Every dataset against the protocol limits: rests at least ``min_rest_s``, motion at most
    ``max_motion_s`` (with a margin for unlocking and re-locking), some motion, and a motion
    that returns to the plate."""
    lim = limits or PlanLimits()
    out: list[Finding] = []
    if not plan.datasets:
        out.append(Finding("error", "datasets", "the plan has no datasets"))
    for i, d in enumerate(plan.datasets):
        where = f"datasets[{i}] ({d.name})"
        for key in ("rest_start_s", "rest_end_s"):
            r = getattr(d, key)
            if r < lim.min_rest_s:
                out.append(Finding("error", f"{where}.{key}", f"rest {_num(r)} s is shorter than "
                                   f"the protocol's min_rest_s {_num(lim.min_rest_s)} s"))
        if d.rest_end_s > lim.min_rest_s + 3.0:
            out.append(Finding("warning", f"{where}.rest_end_s", f"the bench seals a dataset "
                               f"after min_rest_s {_num(lim.min_rest_s)} s of end rest, so the "
                               f"planned {_num(d.rest_end_s)} s end rest is cut short there"))
        if not d.steps or all(isinstance(s, HoldStep) for s in d.steps):
            out.append(Finding("error", f"{where}.steps", "no motion: the protocol rejects a "
                               "dataset without motion between 'unlocked' and 'locked'"))
            continue
        m = d.motion_s
        if m > lim.max_motion_s:
            out.append(Finding("error", f"{where}.steps", f"motion lasts {_num(m)} s, longer than "
                               f"the protocol's max_motion_s {_num(lim.max_motion_s)} s"))
        elif m > lim.max_motion_s - lim.lock_margin_s:
            out.append(Finding("warning", f"{where}.steps", f"motion lasts {_num(m)} s: less than "
                               f"{_num(lim.lock_margin_s)} s margin to max_motion_s "
                               f"{_num(lim.max_motion_s)} s for unlocking and re-locking"))
        if isinstance(d.steps[0], HoldStep) or isinstance(d.steps[-1], HoldStep):
            out.append(Finding("warning", f"{where}.steps", "the motion starts or ends with a "
                               "hold: that time is rest on the plate, put it in the rests"))
        if d.simulatable:
            err = closure_error_deg(d.steps)
            if err > 1e-6:
                out.append(Finding("error", f"{where}.steps", f"the motion does not return to "
                                   f"the plate: it ends {err:.6g}° away from the start attitude"))
        else:
            j = next(j for j, s in enumerate(d.steps) if not s.simulatable)
            out.append(Finding("warning", f"{where}.steps[{j}]", "motion done by hand: the plan "
                               "cannot verify that it returns to the plate, nor simulate or "
                               "predict it"))
    return tuple(out)


# --- built-in plans ------------------------------------------------------------------------
def builtin_plan(name: str) -> Plan:
    """A built-in plan (a file shipped with the project); ValueError naming the allowed ones."""
    from solver.io.plan import read_builtin  # package data: read like code, once

    return read_builtin(name)


def _builtin_names() -> tuple[str, ...]:
    from solver.io.plan import builtin_names

    return builtin_names()


class _Names(Sequence[str]):
    """``PLAN_NAMES``: the built-in plans, listed from the shipped files when first used."""

    def _all(self) -> tuple[str, ...]:
        return _builtin_names()

    def __getitem__(self, i):  # type: ignore[override]
        return self._all()[i]

    def __len__(self) -> int:
        return len(self._all())

    def __repr__(self) -> str:
        return repr(self._all())


PLAN_NAMES: Sequence[str] = _Names()


def get_plan(plan: str | Plan) -> tuple[DatasetPlan, ...]:
    """The simulatable datasets of a plan or of the named built-in plan."""
    if isinstance(plan, Plan):
        return plan.dataset_plans()
    return builtin_plan(plan).dataset_plans()


def plan_plates(plan: Sequence[DatasetPlan]) -> dict[str, Plate]:
    """The plates a plan uses, by name, in first-use order."""
    out: dict[str, Plate] = {}
    for d in plan:
        out.setdefault(d.plate.name, d.plate)
    return out
