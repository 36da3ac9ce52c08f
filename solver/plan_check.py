"""A plan against the protocol limits (:mod:`solver.plan_limits`): findings in words.

``benchd plan check`` prints them; a plan with an error is not one the bench would accept.
"""

from __future__ import annotations

from dataclasses import dataclass

from solver.plan_limits import PlanLimits
from solver.plan_steps import HoldStep, closure_error_deg, num
from solver.plans import Plan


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
                out.append(Finding("error", f"{where}.{key}", f"rest {num(r)} s is shorter than "
                                   f"the protocol's min_rest_s {num(lim.min_rest_s)} s"))
        if d.rest_end_s > lim.min_rest_s + 3.0:
            out.append(Finding("warning", f"{where}.rest_end_s", f"the bench seals a dataset "
                               f"after min_rest_s {num(lim.min_rest_s)} s of end rest, so the "
                               f"planned {num(d.rest_end_s)} s end rest is cut short there"))
        if not d.steps or all(isinstance(s, HoldStep) for s in d.steps):
            out.append(Finding("error", f"{where}.steps", "no motion: the protocol rejects a "
                               "dataset without motion between 'unlocked' and 'locked'"))
            continue
        m = d.motion_s
        if m > lim.max_motion_s:
            out.append(Finding("error", f"{where}.steps", f"motion lasts {num(m)} s, longer than "
                               f"the protocol's max_motion_s {num(lim.max_motion_s)} s"))
        elif m > lim.max_motion_s - lim.lock_margin_s:
            out.append(Finding("warning", f"{where}.steps", f"motion lasts {num(m)} s: less than "
                               f"{num(lim.lock_margin_s)} s margin to max_motion_s "
                               f"{num(lim.max_motion_s)} s for unlocking and re-locking"))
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
