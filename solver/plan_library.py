"""The candidate datasets the plan designer (:mod:`solver.plan_design`) chooses from.

Plate poses x motions (turns and flips about the axes a pose leaves free, compound and sea
motions) x start-rest lengths; the end rest is the protocol's short seal.  Each candidate
carries its analytic error model (:func:`solver.plan_predict.dataset_model`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver.campaign import NoiseModel
from solver.earth import Site
from solver.plan_predict import LIBRARY_RATE_HZ, DatasetModel, Progress, dataset_model
from solver.plan_steps import CompoundStep, FlipStep, HoldStep, SeaStep, Step, TurnsStep
from solver.plans import REST_S, DatasetPlan, PlanDataset
from solver.plates import Plate

START_RESTS_S = (8.0, 30.0, 60.0, 120.0, 300.0)
END_REST_S = REST_S


# --- the candidate library -----------------------------------------------------------------
def _free_axes(plate: Plate, limit: float = 0.9) -> list[str]:
    """Body axes not (nearly) vertical on this plate: flipping about them moves gravity."""
    down_b = plate.C_nb.T @ np.array([0.0, 0.0, 1.0])
    return [a for i, a in enumerate("xyz") if abs(down_b[i]) < limit]


def library_motions(plate: Plate, fast_turns: float = 3.0) -> list[tuple[str, tuple[Step, ...]]]:
    """Candidate motions from one plate: the standard plan's kinds (slow and fast turns each
    way, flip-and-holds with a short and a long hold, compounds, a sea motion); every motion
    stays <= 50 s, within the protocol's 60 s with time to re-lock."""
    out: list[tuple[str, tuple[Step, ...]]] = []
    for a in "xyz":
        out.append((f"turns-{a}", (TurnsStep(a, 1, 18.0), HoldStep(4.0), TurnsStep(f"-{a}", 1,
                                                                                18.0))))
    for a in "xyz":
        n = fast_turns
        tag = "fast" if n == 3.0 else f"fast{n:g}"
        out.append((f"{tag}-{a}", (TurnsStep(a, n, 16.0), HoldStep(8.0),
                                   TurnsStep(f"-{a}", n, 16.0))))
    free = _free_axes(plate)
    for a in free:
        out.append((f"flip-{a}", (FlipStep(a, 8.0, 24.0),)))
        out.append((f"flip-{a}-long", (FlipStep(a, 8.0, 34.0),)))
    for i, a1 in enumerate(free):
        for a2 in free[i + 1:]:
            out.append((f"compound-{a1}{a2}", (CompoundStep((a1, a2), 6.0, 16.0),)))
    out.append(("sea", (SeaStep(40.0, scale=3.0),)))
    return out


@dataclass(frozen=True)
class Candidate:
    dataset: PlanDataset
    model: DatasetModel
    time_s: float


def build_library(
    plates: Mapping[str, Plate], site: Site, noise: NoiseModel,
    rests: Sequence[float] = START_RESTS_S, rate_hz: float = LIBRARY_RATE_HZ,
    fast_turns: float = 3.0, progress: Progress | None = None,
) -> list[Candidate]:
    """Candidate datasets: every plate x motion x start rest.  The sensitivity of a dataset
    with a longer start rest is computed anew (the rest changes every later attitude error's
    coupling to Earth rate and gravity)."""
    specs = [(p, m, steps, r) for p in plates.values() for m, steps in
             library_motions(p, fast_turns) for r in rests]
    out = []
    for k, (p, m, steps, r) in enumerate(specs):
        d = PlanDataset(f"{p.name}/{m}" + ("" if r == REST_S else f"-rest{r:g}"), p.name, steps,
                        rest_start_s=r, rest_end_s=END_REST_S)
        dp = DatasetPlan(d.name, p, d.motion_segments(), r, END_REST_S)
        out.append(Candidate(d, dataset_model(dp, site, noise, rate_hz), d.duration_s))
        if progress is not None:
            progress((k + 1) / len(specs), f"candidate datasets {k + 1}/{len(specs)}")
    return out
