"""The motion steps of a calibration plan (:mod:`solver.plans`), each a small frozen value.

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

A step becomes simulator segments (:meth:`Step.segments`), words for the technician's
checklist (:meth:`Step.words`), move/hold phases for the page (:meth:`Step.phases`) and its
plan-file fields (:meth:`Step.to_dict`).  A malformed step raises :class:`PlanError`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.motion import Rest, Rotate, Sea, Segment, Turns, net_rotation, parse_axis
from solver.rotation import log_so3


class PlanError(ValueError):
    """A malformed plan; the message names the file, the dataset, the step and the field."""


def positive(value: float, what: str) -> float:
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


def num(x: float) -> str:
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
        object.__setattr__(self, "duration_s", positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Rotate(self.axis, math.radians(self.angle_deg), self.duration_s),)

    def words(self) -> str:
        return f"rotate {num(self.angle_deg)}° about {_axis_words(self.axis)} in " \
               f"{num(self.duration_s)} s"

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
        object.__setattr__(self, "duration_s", positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Turns(self.axis, self.turns, self.duration_s),)

    def words(self) -> str:
        n = num(self.turns)
        return f"{n} turn{'' if self.turns == 1 else 's'} about {_axis_words(self.axis)} in " \
               f"{num(self.duration_s)} s"

    def fields(self) -> dict[str, object]:
        return {"axis": self.axis, "turns": self.turns, "duration_s": self.duration_s}


@dataclass(frozen=True)
class HoldStep(Step):
    duration_s: float
    type: str = field(default="hold", init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "duration_s", positive(self.duration_s, "duration_s"))

    def segments(self) -> tuple[Segment, ...]:
        return (Rest(self.duration_s),)

    def words(self) -> str:
        return f"hold {num(self.duration_s)} s"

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
        object.__setattr__(self, "flip_s", positive(self.flip_s, "flip_s"))
        object.__setattr__(self, "hold_s", positive(self.hold_s, "hold_s"))
        object.__setattr__(self, "angle_deg", _angle(self.angle_deg))

    @property
    def duration_s(self) -> float:  # type: ignore[override]
        return 2.0 * self.flip_s + self.hold_s

    def segments(self) -> tuple[Segment, ...]:
        a = math.radians(self.angle_deg)
        return (Rotate(self.axis, a, self.flip_s), Rest(self.hold_s),
                Rotate(self.axis, -a, self.flip_s))

    def words(self) -> str:
        return (f"flip {num(self.angle_deg)}° about {_axis_words(self.axis)} "
                f"({num(self.flip_s)} s), hold {num(self.hold_s)} s, flip back "
                f"({num(self.flip_s)} s)")

    def phases(self) -> tuple[Phase, ...]:
        ax = _axis_words(self.axis)
        return (Phase("move", self.flip_s, f"flip {num(self.angle_deg)}° about {ax}"),
                Phase("hold", self.hold_s, f"hold {num(self.hold_s)} s"),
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
        object.__setattr__(self, "rotate_s", positive(self.rotate_s, "rotate_s"))
        object.__setattr__(self, "hold_s", positive(self.hold_s, "hold_s"))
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
        ang = num(self.angle_deg)
        return (f"rotate {ang}° about {a1} then {ang}° about {a2} ({num(self.rotate_s)} s "
                f"each), hold {num(self.hold_s)} s, undo: {a2} then {a1}")

    def phases(self) -> tuple[Phase, ...]:
        a1, a2 = (_axis_words(a) for a in self.axes)
        ang, T = num(self.angle_deg), 2.0 * self.rotate_s
        return (Phase("move", T, f"rotate {ang}° about {a1} then {ang}° about {a2}"),
                Phase("hold", self.hold_s, f"hold {num(self.hold_s)} s"),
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
        object.__setattr__(self, "duration_s", positive(self.duration_s, "duration_s"))
        object.__setattr__(self, "scale", positive(self.scale, "scale"))
        object.__setattr__(self, "ramp_s", positive(self.ramp_s, "ramp_s"))
        if 2.0 * self.ramp_s > self.duration_s:
            raise PlanError(f"ramp_s: the two ramps ({num(self.ramp_s)} s each) must fit in "
                            f"duration_s {num(self.duration_s)}")

    def segments(self) -> tuple[Segment, ...]:
        return (Sea(self.duration_s, scale=self.scale, windowed=True, ramp_s=self.ramp_s),)

    def words(self) -> str:
        return f"sea motion x{num(self.scale)} for {num(self.duration_s)} s"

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
        object.__setattr__(self, "duration_s", positive(self.duration_s, "duration_s"))

    @property
    def simulatable(self) -> bool:
        return False

    def segments(self) -> tuple[Segment, ...]:
        raise PlanError("a manual step (motion done by hand) cannot be simulated")

    def words(self) -> str:
        return f"{self.text.strip()} (~{num(self.duration_s)} s, by hand)"

    def fields(self) -> dict[str, object]:
        return {"text": self.text, "duration_s": self.duration_s}


STEP_TYPES: dict[str, type[Step]] = {
    "rotate": RotateStep, "turns": TurnsStep, "hold": HoldStep, "flip": FlipStep,
    "compound": CompoundStep, "sea": SeaStep, "manual": ManualStep,
}




def closure_error_deg(steps: Sequence[Step]) -> float:
    """Angle [deg] by which simulatable steps fail to return to the start attitude."""
    R = net_rotation([seg for s in steps for seg in s.segments()])
    return float(np.degrees(np.linalg.norm(log_so3(R))))

