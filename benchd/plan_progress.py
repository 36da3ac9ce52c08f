"""A campaign's plan on the bench: which recorded dataset fills which plan step, and the
checklist the page shows.  Pure functions of the plan and the campaign's datasets.

Assignment rule (also what the simulated IMU follows): datasets in creation order; each takes
the first plan dataset on its plate that no complete dataset has filled yet.  A complete
dataset ticks its step; a rejected, aborted or interrupted one leaves it open, to be recorded
again; an active one (armed to plate_stop) makes it the current step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from solver.plans import DatasetPlan, Plan

ACTIVE = frozenset({"armed", "plate_start", "ready", "motion", "plate_stop"})


def campaign_plan(campaign: Mapping[str, Any]) -> Plan | None:
    """The plan stored with a campaign (its campaign.json ``plan``), if any."""
    from solver.io.plan import parse_plan

    doc = (campaign.get("spec") or {}).get("plan")
    return None if doc is None else parse_plan(doc, f"campaign {campaign.get('id')}.plan")


def assign(plan: Plan, datasets: Sequence[Mapping[str, Any]]) -> dict[int, int]:
    """dataset id -> plan index (datasets on a plate the plan has no open step for: absent)."""
    filled: set[int] = set()
    out: dict[int, int] = {}
    for d in sorted(datasets, key=lambda x: int(x["id"])):
        for i, p in enumerate(plan.datasets):
            if i not in filled and p.plate == d.get("plate"):
                out[int(d["id"])] = i
                if d.get("state") == "complete":
                    filled.add(i)
                break
    return out


def planned_motion(plan: Plan, datasets: Sequence[Mapping[str, Any]], dataset_id: int
                   ) -> DatasetPlan | None:
    """The simulatable motion of the plan step a dataset records (None: no step, by hand)."""
    i = assign(plan, datasets).get(int(dataset_id))
    if i is None or not plan.datasets[i].simulatable:
        return None
    p = plan.datasets[i]
    return DatasetPlan(p.name, plan.plate_of(p), p.motion_segments(), p.rest_start_s,
                       p.rest_end_s)


def checklist(plan: Plan, datasets: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The plan as the page shows it: every step with its words, timeline and status."""
    where = assign(plan, datasets)
    by_step: dict[int, list[Mapping[str, Any]]] = {}
    for d in sorted(datasets, key=lambda x: int(x["id"])):
        i = where.get(int(d["id"]))
        if i is not None:
            by_step.setdefault(i, []).append(d)
    items = []
    for i, p in enumerate(plan.datasets):
        tries = by_step.get(i, [])
        states = [t.get("state") for t in tries]
        status = ("done" if "complete" in states else
                  "active" if any(s in ACTIVE for s in states) else "open")
        t0, phases = 0.0, []
        for ph in p.phases():
            phases.append({"kind": ph.kind, "t0_s": t0, "duration_s": ph.duration_s,
                           "words": ph.words})
            t0 += ph.duration_s
        items.append({
            "index": i, "name": p.name, "plate": p.plate, "status": status,
            "words": f"plate {p.plate} · {p.words()}",
            "rest_start_s": p.rest_start_s, "rest_end_s": p.rest_end_s, "motion_s": p.motion_s,
            "phases": phases,
            "attempts": [{"dataset_id": int(t["id"]), "state": t.get("state"),
                          "reason": t.get("reason") or ""} for t in tries],
        })
    active = next((it["index"] for it in items if it["status"] == "active"), None)
    nxt = active if active is not None else next(
        (it["index"] for it in items if it["status"] == "open"), None)
    return {"name": plan.name, "n": len(items), "done": sum(it["status"] == "done"
                                                            for it in items),
            "active": active, "next": nxt, "items": items}
