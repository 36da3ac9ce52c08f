"""Plan files (the ``benchd-plan/1`` contract): strict reading, canonical atomic writing.

::

    {"format": "benchd-plan/1", "name": str, "description": str,
     "plates": {NAME: {"roll_deg": .., "pitch_deg": .., "yaw_deg": ..}, ...},
     "datasets": [{"name": str, "plate": NAME, "rest_start_s": s, "rest_end_s": s,
                   "steps": [STEP, ...]}, ...]}

``plates`` has the shape of campaign.json's ``plates``.  STEP is one of (durations in s,
angles in degrees, axes ``"x"``, ``"-y"``, ...; fields with a default may be left out)::

    {"type": "rotate", "axis": A, "angle_deg": deg, "duration_s": s}
    {"type": "turns", "axis": A, "turns": n, "duration_s": s}
    {"type": "hold", "duration_s": s}
    {"type": "flip", "axis": A, "flip_s": s, "hold_s": s, "angle_deg": 180}
    {"type": "compound", "axes": [A, A], "rotate_s": s, "hold_s": s, "angle_deg": 90}
    {"type": "sea", "duration_s": s, "scale": 1, "ramp_s": 6}
    {"type": "manual", "text": str, "duration_s": s}

``rest_start_s`` / ``rest_end_s`` default to 8 s.  Unknown keys are refused inside steps and
datasets (a typo there would silently change the motion) and accepted at the top level
(extension).  Every error is a :class:`PlanError` naming the file, ``datasets[i] (name)``,
``steps[j]`` and the field.  The built-in plans are the files in ``solver/plan_files/``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

from solver.io.fields import finite_number
from solver.io.files import json_bytes, write_bytes_atomic
from solver.plan_steps import (
    STEP_TYPES,
    CompoundStep,
    FlipStep,
    HoldStep,
    ManualStep,
    PlanError,
    RotateStep,
    SeaStep,
    Step,
    TurnsStep,
    closure_error_deg,
)
from solver.plans import PLAN_FORMAT, REST_S, DatasetPlan, Plan, PlanDataset
from solver.plates import Plate

BUILTIN_DIR = "plan_files"  # solver/plan_files/*.json, shipped as package data

# Per step type: required fields, optional fields with their defaults (the constructor's).
_STEP_FIELDS: dict[str, tuple[tuple[str, ...], dict[str, Any]]] = {
    "rotate": (("axis", "angle_deg", "duration_s"), {}),
    "turns": (("axis", "turns", "duration_s"), {}),
    "hold": (("duration_s",), {}),
    "flip": (("axis", "flip_s", "hold_s"), {"angle_deg": 180.0}),
    "compound": (("axes", "rotate_s", "hold_s"), {"angle_deg": 90.0}),
    "sea": (("duration_s",), {"scale": 1.0, "ramp_s": 6.0}),
    "manual": (("text", "duration_s"), {}),
}
_STRING_FIELDS = {"axis", "text"}
_DATASET_KEYS = {"name", "plate", "rest_start_s", "rest_end_s", "steps"}


def parse_step(d: Any, where: str) -> Step:
    if not isinstance(d, Mapping):
        raise PlanError(f"{where}: expected an object with a 'type'")
    step_type = d.get("type")
    if step_type not in STEP_TYPES:
        raise PlanError(f"{where}.type: expected one of {list(STEP_TYPES)}, got {step_type!r}")
    required, optional = _STEP_FIELDS[step_type]
    extra = set(d) - {"type", *required, *optional}
    if extra:
        raise PlanError(f"{where}: unknown field(s) {sorted(extra)} for a {step_type!r} step; "
                        f"allowed: {sorted({*required, *optional})}")
    kw: dict[str, Any] = {}
    for key in (*required, *optional):
        if key not in d:
            if key in optional:
                continue
            raise PlanError(f"{where}.{key}: missing (required for a {step_type!r} step)")
        v = d[key]
        if key in _STRING_FIELDS:
            if not isinstance(v, str):
                raise PlanError(f"{where}.{key}: expected a string, got {v!r}")
            kw[key] = v
        elif key == "axes":
            if not isinstance(v, list) or len(v) != 2 or not all(isinstance(a, str) for a in v):
                raise PlanError(f"{where}.axes: expected a list of 2 axes, e.g. [\"x\", \"y\"], "
                                f"got {v!r}")
            kw[key] = tuple(v)
        else:
            kw[key] = finite_number(v, f"{where}.{key}", error=PlanError)
    try:
        return STEP_TYPES[step_type](**kw)
    except PlanError as err:  # the step names the field; add where it is
        raise PlanError(f"{where}.{err}") from None


def parse_plate(d: Any, name: str, where: str) -> Plate:
    if not isinstance(d, Mapping):
        raise PlanError(f"{where}: expected an object with roll_deg, pitch_deg, yaw_deg")
    vals = []
    for key in ("roll_deg", "pitch_deg", "yaw_deg"):
        if key not in d:
            raise PlanError(f"{where}.{key}: missing (expected a number of degrees)")
        vals.append(finite_number(d[key], f"{where}.{key}", error=PlanError))
    roll, pitch, yaw = vals
    return Plate(name, roll, pitch, yaw)


def parse_plates(d: Any, where: str) -> dict[str, Plate]:
    """A ``plates`` object shaped like campaign.json's."""
    if not isinstance(d, Mapping) or not d:
        raise PlanError(f"{where}: expected a non-empty object of plate poses "
                        '{"NAME": {"roll_deg": .., "pitch_deg": .., "yaw_deg": ..}}')
    out = {}
    for name, pose in d.items():
        if not isinstance(name, str) or not name.strip():
            raise PlanError(f"{where}: plate names must be non-empty strings")
        out[name] = parse_plate(pose, name, f"{where}.{name}")
    return out


def parse_plan(doc: Any, where: str = "plan") -> Plan:
    """Validate a ``benchd-plan/1`` document (a parsed JSON object)."""
    if not isinstance(doc, Mapping):
        raise PlanError(f"{where}: expected a JSON object at the top level")
    if doc.get("format") != PLAN_FORMAT:
        raise PlanError(f"{where}.format: expected {PLAN_FORMAT!r}, got {doc.get('format')!r}")
    name = doc.get("name")
    if not isinstance(name, str) or not name.strip():
        raise PlanError(f"{where}.name: expected a non-empty string, got {name!r}")
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise PlanError(f"{where}.description: expected a string, got {desc!r}")
    plates = parse_plates(doc.get("plates"), f"{where}.plates")
    entries = doc.get("datasets")
    if not isinstance(entries, list) or not entries:
        raise PlanError(f"{where}.datasets: expected a non-empty list of datasets")
    datasets = []
    seen: dict[str, int] = {}
    for i, e in enumerate(entries):
        dw = f"{where}.datasets[{i}]"
        if not isinstance(e, Mapping):
            raise PlanError(f"{dw}: expected an object with name, plate, steps")
        label = e.get("name")
        if not isinstance(label, str) or not label.strip():
            raise PlanError(f"{dw}.name: expected a non-empty string, got {label!r}")
        dw = f"{dw} ({label})"
        if label in seen:
            raise PlanError(f"{dw}.name: already used by datasets[{seen[label]}]")
        seen[label] = i
        extra = set(e) - _DATASET_KEYS
        if extra:
            raise PlanError(f"{dw}: unknown field(s) {sorted(extra)}; allowed: "
                            f"{sorted(_DATASET_KEYS)}")
        plate = e.get("plate")
        if plate not in plates:
            raise PlanError(f"{dw}.plate: unknown plate {plate!r}; the plan's plates are "
                            f"{sorted(plates)}")
        rests = {}
        for key in ("rest_start_s", "rest_end_s"):
            v = finite_number(e.get(key, REST_S), f"{dw}.{key}", error=PlanError)
            if v <= 0.0:
                raise PlanError(f"{dw}.{key}: must be > 0 s, got {v!r}")
            rests[key] = v
        steps_d = e.get("steps")
        if not isinstance(steps_d, list) or not steps_d:
            raise PlanError(f"{dw}.steps: expected a non-empty list of motion steps")
        steps = tuple(parse_step(s, f"{dw}.steps[{j}]") for j, s in enumerate(steps_d))
        if all(s.simulatable for s in steps):
            err = closure_error_deg(steps)
            if err > 1e-6:
                raise PlanError(f"{dw}.steps: the motion does not return to the plate (it ends "
                                f"{err:.6g}° away from its start attitude)")
        datasets.append(PlanDataset(label, plate, steps, **rests))
    return Plan(name, desc, plates, tuple(datasets))


def plate_to_dict(p: Plate) -> dict[str, float]:
    return {"roll_deg": p.roll_deg, "pitch_deg": p.pitch_deg, "yaw_deg": p.yaw_deg}


def plan_to_dict(plan: Plan) -> dict[str, Any]:
    """The canonical document (every field written, defaults included)."""
    return {
        "format": PLAN_FORMAT,
        "name": plan.name,
        "description": plan.description,
        "plates": {n: plate_to_dict(p) for n, p in plan.plates.items()},
        "datasets": [
            {"name": d.name, "plate": d.plate, "rest_start_s": d.rest_start_s,
             "rest_end_s": d.rest_end_s, "steps": [s.to_dict() for s in d.steps]}
            for d in plan.datasets
        ],
    }


def plan_bytes(plan: Plan) -> bytes:
    """Canonical text: indented like the other benchd files, one line per dataset header and
    per step, so a plan reads (and diffs) as a checklist."""
    doc = plan_to_dict(plan)
    if doc != json.loads(json_bytes(doc)):  # pragma: no cover - refuses NaN like json_bytes
        raise PlanError("plan: cannot serialize")

    def one(x: Any) -> str:
        return json.dumps(x, allow_nan=False, ensure_ascii=False)

    head = {k: v for k, v in doc.items() if k != "datasets"}
    lines = ["{"]
    lines += [f" {one(k)}: {one(v)}," for k, v in head.items() if k != "plates"]
    lines.append(' "plates": {')
    plates = [f"  {one(n)}: {one(p)}" for n, p in doc["plates"].items()]
    lines.append(",\n".join(plates))
    lines.append(" },")
    lines.append(' "datasets": [')
    ds_txt = []
    for d in doc["datasets"]:
        hd = {k: v for k, v in d.items() if k != "steps"}
        steps = ",\n".join(f"    {one(s)}" for s in d["steps"])
        ds_txt.append(f"  {one(hd)[:-1]},\n   \"steps\": [\n{steps}\n   ]}}")
    lines.append(",\n".join(ds_txt))
    lines.append(" ]")
    lines.append("}")
    return ("\n".join(lines) + "\n").encode("utf-8")


def loads_plan(text: str | bytes, where: str = "plan") -> Plan:
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as err:
        raise PlanError(f"{where} line {err.lineno} column {err.colno}: invalid JSON: "
                        f"{err.msg}") from None
    return parse_plan(doc, where)


def read_plan(path: str | os.PathLike[str]) -> Plan:
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PlanError(f"{path}: file not found") from None
    except OSError as err:
        raise PlanError(f"{path}: cannot read: {err}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise PlanError(f"{path}: not UTF-8 text: {err}") from None
    return loads_plan(text, str(path))


def write_plan(path: str | os.PathLike[str], plan: Plan) -> Path:
    """Write the canonical plan file atomically (never half-written)."""
    path = Path(path)
    if path.is_dir():
        raise PlanError(f"{path}: is a directory, expected a plan file name")
    if not path.parent.is_dir():
        raise PlanError(f"{path}: directory {path.parent} does not exist")
    return write_bytes_atomic(path, plan_bytes(plan))


# --- built-in plans (package data) ---------------------------------------------------------
def _builtin_dir():
    return resources.files("solver") / BUILTIN_DIR


@lru_cache(maxsize=1)
def builtin_names() -> tuple[str, ...]:
    """Names of the shipped plans, ``standard`` first, then alphabetical."""
    names = sorted(p.name[:-5] for p in _builtin_dir().iterdir() if p.name.endswith(".json"))
    return tuple(sorted(names, key=lambda n: (n != "standard", n)))


@lru_cache(maxsize=16)
def read_builtin(name: str) -> Plan:
    if name not in builtin_names():
        raise ValueError(f"unknown plan {name!r}; allowed plans: {', '.join(builtin_names())}")
    res = _builtin_dir() / f"{name}.json"
    return loads_plan(res.read_text(encoding="utf-8"), f"built-in plan {name}.json")


def resolve_plan(ref: str) -> Plan:
    """A plan file path, or the name of a built-in plan."""
    if isinstance(ref, str) and ref in builtin_names() and not Path(ref).exists():
        return read_builtin(ref)
    p = Path(ref)
    if p.suffix.lower() == ".json" or p.exists() or os.sep in ref:
        return read_plan(p)
    raise PlanError(f"{ref!r}: neither a plan file nor a built-in plan; built-in plans: "
                    f"{', '.join(builtin_names())}")



# --- the catalog of built-in plans -----------------------------------------------------------
def builtin_plan(name: str) -> Plan:
    """A built-in plan (a file shipped with the project); ValueError naming the allowed ones."""
    return read_builtin(name)


class _Names(Sequence[str]):
    """``PLAN_NAMES``: the built-in plans, listed from the shipped files when first used."""

    def _all(self) -> tuple[str, ...]:
        return builtin_names()

    def __getitem__(self, i):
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


__all__ = [
    "BUILTIN_DIR", "PLAN_NAMES", "CompoundStep", "FlipStep", "HoldStep", "ManualStep",
    "RotateStep", "SeaStep", "TurnsStep", "builtin_names", "builtin_plan", "get_plan",
    "loads_plan", "parse_plan", "parse_plates", "plan_bytes", "plan_to_dict", "read_builtin",
    "read_plan", "resolve_plan", "write_plan",
]
