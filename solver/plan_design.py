"""A plan designed to a specification (no data needed).

The designer draws candidate datasets from a library (:mod:`solver.plan_library`: plate
poses x motions x start-rest lengths; the end rest is the protocol's short seal) and
chooses, greedily by the drop of a soft maximum of log(sigma/spec) per second of bench time,
then prunes and exchanges datasets for shorter ones while the specification holds.  Within a
time budget that cannot reach the specification it minimizes the worst sigma/spec ratio
instead and says what would reach it (more time, another pose, a faster motion).  The
predicted precision it works with is :mod:`solver.plan_predict`'s.

Everything is a pure function of plans, poses, noise and spec; :mod:`solver.cli.plan` does
the files and the printing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from solver.campaign import NoiseModel
from solver.earth import Site
from solver.model import HUMAN_LABEL, N_PARAMS, PARAM_NAMES
from solver.plan_library import START_RESTS_S, Candidate, build_library
from solver.plan_predict import (
    LIBRARY_RATE_HZ,
    Prediction,
    Progress,
    Spec,
    assemble_prediction,
    default_gravity_sigma,
)
from solver.plans import REST_S, Plan, PlanDataset
from solver.plates import Plate
from solver.simulator import DEFAULT_SITE


# --- the designer --------------------------------------------------------------------------
@dataclass(frozen=True)
class Design:
    plan: Plan
    prediction: Prediction
    met: bool  # the spec is met within the budget
    needed_s: float | None  # bench time the spec needs with these poses (None: out of reach)
    advice: tuple[str, ...]  # what would reach an unreached spec, in words


class _Greedy:
    """Information bookkeeping for greedy choice among candidates (human-unit scaling).

    A design is a count per candidate; its covariance is inv(sum n_c M_c + prior) plus the
    gravity consider term sigma_g^2 (P b)(P b)^T, b = sum n_c rows_c^T gravity_c."""

    PRIOR_SIGMA = 1e5  # weak prior (human units): every design has a finite covariance

    def __init__(self, cands: list[Candidate], limits: np.ndarray, q: float = 4.0,
                 sigma_g: float = 0.0) -> None:
        self.c = cands
        self.Q = q  # soft-maximum sharpness over log ratios
        self.R = np.stack([c.model.rows for c in cands])  # (C, 6, 30)
        self.T = np.array([c.time_s for c in cands])
        self.M = np.stack([c.model.info for c in cands])  # (C, 30, 30)
        self.B = np.stack([c.model.rows.T @ c.model.gravity for c in cands])  # (C, 30)
        self.sg2 = float(sigma_g) ** 2
        self.sel = np.flatnonzero(np.isfinite(limits))
        self.lim2 = limits[self.sel] ** 2
        self.prior = np.eye(N_PARAMS) / self.PRIOR_SIGMA**2

    def info(self, counts: np.ndarray) -> np.ndarray:
        return np.tensordot(counts, self.M, axes=1) + self.prior

    def grav(self, counts: np.ndarray) -> np.ndarray:
        return counts @ self.B

    def _r2(self, P: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = np.diagonal(P, axis1=-2, axis2=-1)
        if self.sg2 > 0.0:
            d = d + self.sg2 * np.einsum("...ij,...j->...i", P, b) ** 2
        return d[..., self.sel] / self.lim2

    def ratios2(self, infos: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(sigma/limit)^2 of the specified parameters for one or a batch of designs."""
        return self._r2(np.linalg.inv(infos), b)

    def worst(self, counts: np.ndarray) -> float:
        return float(np.sqrt(self.ratios2(self.info(counts), self.grav(counts)).max()))

    def ratios2_adding(self, P: np.ndarray, b: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """(sigma/limit)^2 after adding each candidate ``idx`` to the design (covariance P,
        gravity vector b): rank-6 (Woodbury) updates, no 30x30 inverse per candidate."""
        R = self.R[idx]
        G = R @ P  # (n, 6, 30)
        S = np.eye(6) + G @ R.transpose(0, 2, 1)
        X = np.linalg.solve(np.linalg.cholesky(S), G)  # (n, 6, 30)
        if self.sg2 == 0.0:
            d = np.diag(P)[None, :] - np.sum(X**2, axis=1)
            return d[:, self.sel] / self.lim2
        Pn = P[None] - X.transpose(0, 2, 1) @ X
        return self._r2(Pn, b[None] + self.B[idx])

    def score(self, r2: np.ndarray) -> np.ndarray:
        """Soft maximum of log(ratio^2) over the specified parameters (last axis)."""
        x = self.Q * np.log(np.maximum(r2, 1.0))
        m = x.max(axis=-1, keepdims=True)
        return (m[..., 0] + np.log(np.exp(x - m).sum(axis=-1))) / self.Q

    def gains(self, counts: np.ndarray, allowed: np.ndarray) -> np.ndarray:
        """Score drop per second for adding each candidate."""
        info, b = self.info(counts), self.grav(counts)
        P = np.linalg.inv(info)
        r2 = self.ratios2_adding(P, b, np.arange(len(self.c)))
        g = (self.score(self._r2(P, b)) - self.score(r2)) / self.T
        return np.where(allowed, g, -np.inf)


def _greedy(g: _Greedy, counts: np.ndarray, budget_s: float, cap: int = 400) -> np.ndarray:
    """Add candidates until the spec holds, the budget is spent or nothing helps."""
    counts = counts.copy()
    for _ in range(cap):
        if g.worst(counts) <= 1.0:
            break
        left = budget_s - float(counts @ g.T)
        gains = g.gains(counts, g.T <= left + 1e-9)
        k = int(np.argmax(gains))
        if not np.isfinite(gains[k]) or gains[k] <= 1e-12:
            break
        counts[k] += 1
    return counts


def _prune_and_exchange(g: _Greedy, counts: np.ndarray, rounds: int = 6) -> np.ndarray:
    """Shorten a design that meets the spec: drop the longest dataset it can spare, or swap
    one for the shortest candidate that keeps every specified sigma within its limit."""
    counts = counts.copy()
    for _ in range(rounds * max(1, int(counts.sum()))):
        info, b = g.info(counts), g.grav(counts)
        chosen = np.flatnonzero(counts)
        # Drop one: all removals at once, the longest that keeps the spec.
        ok = g.ratios2(info[None] - g.M[chosen], b[None] - g.B[chosen]).max(axis=1) <= 1.0
        if ok.any():
            k = chosen[ok][np.argmax(g.T[chosen[ok]])]
            counts[k] -= 1
            continue
        # Swap one for a shorter one: the largest time saving that keeps the spec.
        best = (0.0, -1, -1)
        for k in chosen:
            shorter = np.flatnonzero(g.T < g.T[k] - 1e-9)
            if shorter.size == 0:
                continue
            Pk = np.linalg.inv(info - g.M[k])
            ok = g.ratios2_adding(Pk, b - g.B[k], shorter).max(axis=1) <= 1.0
            if ok.any():
                j = shorter[ok][np.argmin(g.T[shorter[ok]])]
                saving = g.T[k] - g.T[j]
                if saving > best[0]:
                    best = (saving, int(k), int(j))
        if best[1] < 0:
            break
        counts[best[1]] -= 1
        counts[best[2]] += 1
    return counts


def _minimax_exchange(g: _Greedy, counts: np.ndarray, budget_s: float, rounds: int = 40
                      ) -> np.ndarray:
    """Within the budget, swap datasets while the worst sigma/spec ratio drops."""
    counts = counts.copy()
    best = g.worst(counts)
    for _ in range(rounds):
        info, b = g.info(counts), g.grav(counts)
        move = (best, -1, -1)
        for k in np.flatnonzero(counts):
            left = budget_s - float(counts @ g.T) + g.T[k]
            fit = np.flatnonzero(g.T <= left + 1e-9)
            Pk = np.linalg.inv(info - g.M[k])
            w = np.sqrt(g.ratios2_adding(Pk, b - g.B[k], fit).max(axis=1))
            j = int(np.argmin(w))
            if w[j] < move[0] - 1e-9:
                move = (float(w[j]), int(k), int(fit[j]))
        if move[1] < 0:
            break
        best = move[0]
        counts[move[1]] -= 1
        counts[move[2]] += 1
    return counts


def _plan_from_counts(g: _Greedy, counts: np.ndarray, plates: Mapping[str, Plate],
                      name: str, description: str) -> Plan:
    order = list(plates)
    chosen = [(order.index(g.c[k].dataset.plate), k) for k in np.flatnonzero(counts)]
    datasets: list[PlanDataset] = []
    for _, k in sorted(chosen):
        d = g.c[k].dataset
        for rep in range(int(counts[k])):
            nm = d.name if rep == 0 else f"{d.name}#{rep + 1}"
            datasets.append(PlanDataset(nm, d.plate, d.steps, d.rest_start_s, d.rest_end_s))
    used = {d.plate for d in datasets}
    return Plan(name, description, {n: p for n, p in plates.items() if n in used},
                tuple(datasets))


# Poses suggested when the given ones cannot reach a spec: the standard three, and one whose
# vertical lies along the body diagonal (not parallel to any of them).
EXTRA_POSES: dict[str, Plate] = {
    "level": Plate("level", 0.0, 0.0, 0.0),
    "side": Plate("side", 90.0, 0.0, 0.0),
    "nose": Plate("nose", 0.0, 90.0, 0.0),
    "diagonal": Plate("diagonal", 45.0, -35.26438968, 0.0),
}


def _new_poses(plates: Mapping[str, Plate]) -> list[Plate]:
    """Poses to add: standard ones until the verticals span 3 directions, else the diagonal."""
    ups = [p.C_nb[2, :] for p in plates.values()]
    out: list[Plate] = []
    for p in EXTRA_POSES.values():
        if np.linalg.matrix_rank(np.array(ups), tol=0.3) >= 3:
            break
        if p.name not in plates and all(abs(float(p.C_nb[2, :] @ u)) < 0.95 for u in ups):
            out.append(p)
            ups.append(p.C_nb[2, :])
    if not out and "diagonal" not in plates:
        out.append(EXTRA_POSES["diagonal"])
    return out


SHARPNESS = (1.0, 2.0, 4.0, 8.0)  # greedy restarts: the soft maximum's sharpness


def _floor(cands: list[Candidate], limits: np.ndarray, sigma_g: float) -> np.ndarray:
    """Per parameter, the 1 sigma (human units) no amount of these datasets goes below: the
    gravity consider term, which does not shrink with more data (evaluated on a design with
    every candidate once; its response to a gravity error barely depends on the mix)."""
    if sigma_g <= 0.0:
        return np.zeros(N_PARAMS)
    g = _Greedy(cands, limits, sigma_g=sigma_g)
    ones = np.ones(len(cands))
    dx = np.linalg.solve(g.info(ones), g.grav(ones))
    return sigma_g * np.abs(dx)


def _choose(cands: list[Candidate], spec: Spec, budget_s: float | None, max_time_s: float,
            sharpness: Sequence[float], sigma_g: float
            ) -> tuple[np.ndarray, bool, float | None]:
    """(counts, met within the budget, bench time the spec needs or None).  A spec below the
    gravity floor is out of reach at any bench time: without a budget, the design is then the
    shortest that comes within 10 % of the floor."""
    zero = np.zeros(len(cands))
    limits = spec.limits
    floor = _floor(cands, limits, sigma_g)
    reachable = not np.any(spec.specified & (floor >= 0.98 * np.nan_to_num(limits, nan=np.inf)))
    if not reachable and budget_s is None:
        limits = np.where(spec.specified, np.maximum(limits, 1.1 * floor), np.nan)
    full = None
    g = _Greedy(cands, limits, sigma_g=sigma_g)
    for q in sharpness:  # shortest design meeting the spec, over a few greedy restarts
        gq = _Greedy(cands, limits, q, sigma_g)
        c = _prune_and_exchange(gq, _greedy(gq, zero, max_time_s))
        if gq.worst(c) <= 1.0 and (full is None or c @ g.T < full @ g.T):
            full = c
    if not reachable:
        if budget_s is None and full is not None:
            return full, False, None
    else:
        needed = None if full is None else float(full @ g.T)
        if full is not None and needed is not None and (budget_s is None or needed <= budget_s):
            return full, True, needed
    limit = max_time_s if budget_s is None else budget_s
    counts, best = zero, np.inf
    for q in sharpness:
        gq = _Greedy(cands, spec.limits, q, sigma_g)
        c = _minimax_exchange(gq, _greedy(gq, zero, limit), limit)
        if gq.worst(c) < best:
            counts, best = c, gq.worst(c)
    return counts, bool(best <= 1.0), (None if not reachable or full is None
                                       else float(full @ g.T))


def design(
    plates: Mapping[str, Plate], spec: Spec, budget_s: float | None = None,
    site: Site = DEFAULT_SITE, noise: NoiseModel | None = None,
    rate_hz: float = LIBRARY_RATE_HZ, name: str = "designed", max_time_s: float = 8 * 3600.0,
    progress: Progress | None = None, advise: bool = True,
    library: Sequence[Candidate] | None = None, sharpness: Sequence[float] = SHARPNESS,
    rests: Sequence[float] = START_RESTS_S, gravity_sigma: float | None = None,
) -> Design:
    """The shortest plan from ``plates`` whose predicted 1 sigma meets ``spec``; if that takes
    more than ``budget_s``, the plan within the budget with the smallest worst sigma/spec
    ratio, and advice on what would reach the spec.  ``library`` reuses candidates built by
    :func:`build_library` for these plates; ``gravity_sigma`` [m/s^2] as in :func:`predict`."""
    from solver.campaign import TABLE1_NOISE

    noise = TABLE1_NOISE if noise is None else noise
    sg = default_gravity_sigma(site) if gravity_sigma is None else float(gravity_sigma)
    if not spec.specified.any():
        raise ValueError("spec: no parameter has a limit")
    if budget_s is not None and not budget_s > 0:
        raise ValueError(f"budget must be > 0 s, got {budget_s!r}")

    def sub(p0: float, p1: float) -> Progress | None:
        if progress is None:
            return None
        return lambda f, m: progress(p0 + (p1 - p0) * f, m)

    cands = list(library) if library is not None else build_library(
        plates, site, noise, rests, rate_hz=rate_hz, progress=sub(0.0, 0.6))
    if progress is not None:
        progress(0.6, "choosing datasets")
    counts, met, needed = _choose(cands, spec, budget_s, max_time_s, sharpness, sg)
    if progress is not None:
        progress(0.8, "checking the designed plan")
    g = _Greedy(cands, spec.limits, sigma_g=sg)
    desc = _description(spec, budget_s, met, float(counts @ g.T))
    plan = _plan_from_counts(g, counts, plates, name, desc)
    models = [g.c[k].model for k in np.flatnonzero(counts) for _ in range(int(counts[k]))]
    pred = assemble_prediction(models, [plan.plate_of(d) for d in plan.datasets], spec, sg,
                               plan.bench_time_s, len(plan.datasets))
    advice: list[str] = []
    if not met and advise:
        advice = _advice(plates, spec, budget_s, site, noise, rate_hz, needed, pred, cands,
                         counts, max_time_s, rests, sg)
    if progress is not None:
        progress(1.0, "done")
    return Design(plan, pred, met, needed, tuple(advice))


def _description(spec: Spec, budget_s: float | None, met: bool, time_s: float) -> str:
    lim = ", ".join(f"{k} <= {v:g}" for k, v in spec.source.items())
    what = "meets" if met else "does not meet"
    bud = "" if budget_s is None else f" within a budget of {budget_s / 60:.0f} min"
    return (f"Designed by benchd plan design{bud}: {what} the 1-sigma spec ({lim}) in "
            f"{time_s / 60:.1f} min of bench time.")


def _advice(plates, spec, budget_s, site, noise, rate_hz, needed, pred, cands, counts,
            max_time_s, rests, sg) -> list[str]:
    from solver.earth import SURVEYED_GRAVITY_SIGMA_MGAL

    out = []
    w = pred.worst
    limit = max_time_s if budget_s is None else budget_s
    if w is not None:
        where = "" if budget_s is None else f" within {budget_s / 60:g} min"
        out.append(f"the spec is out of reach{where} with these poses, this noise and gravity "
                   f"known to {sg / 1e-5:.3g} mGal: worst {w[0]} at {w[1]:.2f} x its limit")
    floor = _floor(list(cands), spec.limits, sg)
    over = [i for i in np.flatnonzero(spec.specified) if floor[i] >= 0.98 * spec.limits[i]]
    if needed is not None:
        out.append(f"more time: these poses reach the spec in {needed / 60:.0f} min of bench "
                   "time")
    elif over:
        words = ", ".join(f"{PARAM_NAMES[i]} {floor[i]:.3g} {HUMAN_LABEL[i]}" for i in over)
        out.append(f"more time does not help: the gravity magnitude's {sg / 1e-5:.3g} mGal "
                   f"uncertainty alone keeps {words} (1 sigma) at or above the limit; the plan "
                   "written is the shortest within 10 % of that floor")
    else:
        out.append(f"more time: not even {max_time_s / 3600:g} h of these poses and motions "
                   "reach the spec")
    surveyed = SURVEYED_GRAVITY_SIGMA_MGAL * 1e-5
    if sg > surveyed and w is not None and pred.gravity_share[PARAM_NAMES.index(w[0])] > 0.2:
        c, ok, t = _choose(list(cands), spec, budget_s, max_time_s, (4.0,), surveyed)
        t_c = float(c @ np.array([x.time_s for x in cands]))
        verdict = (f"meet it in {t_c / 60:.0f} min" if ok else
                   f"reach it in {t / 60:.0f} min" if t is not None else "still miss it")
        out.append(f"survey gravity: {w[0]} carries the {sg / 1e-5:.3g} mGal uncertainty of "
                   f"{'normal' if not site.surveyed else 'the declared'} gravity; with g surveyed "
                   f"to {SURVEYED_GRAVITY_SIGMA_MGAL:g} mGal these poses {verdict}")
    poses = _new_poses(plates)
    if poses:
        more = dict(plates)
        more.update({p.name: p for p in poses})
        extra = build_library({p.name: p for p in poses}, site, noise, rests, rate_hz=rate_hz)
        c, ok, t = _choose([*cands, *extra], spec, budget_s, max_time_s, (4.0,), sg)
        g4 = _Greedy([*cands, *extra], spec.limits, sigma_g=sg)
        if ok:
            verdict = f"meets it in {float(c @ g4.T) / 60:.0f} min"
        elif t is not None:
            verdict = f"reaches it in {t / 60:.0f} min"
        else:
            verdict = f"still misses it (worst ratio {g4.worst(c):.2f})"
        names = " and ".join(f"{p.name!r} (roll {p.roll_deg:g}, pitch {p.pitch_deg:.4g}, yaw "
                             f"{p.yaw_deg:g} deg)" for p in poses)
        out.append(f"another pose: adding {names} {verdict}")
    fast = [c for c in build_library(plates, site, noise, rests=(REST_S,), rate_hz=rate_hz,
                                     fast_turns=5.0) if "fast5" in c.dataset.name]
    g2 = _Greedy([*cands, *fast], spec.limits, sigma_g=sg)
    c2 = _minimax_exchange(g2, np.concatenate([counts, np.zeros(len(fast))]), limit)
    w2 = g2.worst(c2)
    out.append(f"a faster motion: fast turns of 5 turns in 16 s each way (peak 3.9 rad/s) "
               f"instead of 3 give a worst ratio of {w2:.2f}"
               + (": meets the spec" if w2 <= 1.0 else ""))
    return out
