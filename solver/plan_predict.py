"""Predicted precision of a plan (no data needed): the 1 sigma the estimator will report.

The estimator's 1 sigma is fixed before any data exist: each dataset's end errors are linear
in the 30 corrections (sensitivity J, 6x30) with a noise covariance S (6x6) that depends
only on the dataset's trajectory and the campaign's noise model (:mod:`solver.sensitivity`).
So the information of a plan is the sum over its datasets of J^T S^-1 J, and its inverse is
the covariance the estimator will report.  Both come from the public
:func:`solver.sensitivity.linearize` on the noise-free trajectory (simulated at
``rate_hz``: for white noise the result does not depend on the rate to ~1e-6), and the
observability rule is the estimator's (:func:`solver.observability.analyse`).  A
specification (:class:`Spec`) is 1-sigma limits per parameter or group.

Everything is a pure function of plans, poses, noise and spec; :mod:`solver.cli.plan` does
the files and the printing; :mod:`solver.plan_design` designs plans with it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from solver.campaign import NoiseModel
from solver.earth import Site
from solver.model import HUMAN_LABEL, HUMAN_UNIT, N_PARAMS, PARAM_NAMES, Calibration
from solver.observability import analyse
from solver.plans import DatasetPlan, Plan
from solver.plates import Plate
from solver.sensitivity import linearize
from solver.simulator import DEFAULT_SITE, simulate_dataset
from solver.strapdown import navigate, prepare

Progress = Callable[[float, str], None]
LIBRARY_RATE_HZ = 10.0
UNDETERMINED = 1e-6  # null-space weight above which a parameter is not determined

# Groups a spec key may name besides a parameter name or a dotted prefix of one.
_GROUP_KEYS = {"scale", "misalignment", "bias", "quadratic", "lever_arm"}

# --- specification -------------------------------------------------------------------------
@dataclass(frozen=True)
class Spec:
    """Per-parameter 1-sigma limits in human units (NaN: not specified)."""

    limits: np.ndarray  # (30,)
    source: Mapping[str, float] = field(default_factory=dict)

    @property
    def specified(self) -> np.ndarray:
        return np.isfinite(self.limits)


def _key_matches(key: str, name: str) -> bool:
    """``gyro.bias.x`` (a name), ``gyro.bias`` / ``gyro`` (prefixes), ``misalignment`` or
    ``bias.x`` (the name without its triad)."""
    parts, kp = name.split("."), key.split(".")
    return parts[: len(kp)] == kp or parts[1 : 1 + len(kp)] == kp


def parse_spec(doc: object, where: str = "spec") -> Spec:
    """A spec object: keys are parameter names (``gyro.bias.x``) or groups (``gyro.bias``,
    ``accel.scale``, ``misalignment``, ``gyro``...), values 1-sigma limits in the parameter
    table's human units.  A more specific key overrides a more general one."""
    if not isinstance(doc, Mapping) or not doc:
        raise ValueError(f"{where}: expected a non-empty object of parameter names or groups "
                         'to 1-sigma limits, e.g. {"gyro.bias": 0.01, "misalignment": 2}')
    limits = np.full(N_PARAMS, np.nan)
    depth = np.full(N_PARAMS, -1)
    src: dict[str, float] = {}
    for key, value in doc.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value > 0):
            raise ValueError(f"{where}.{key}: expected a 1-sigma limit > 0 in human units, "
                             f"got {value!r}")
        hits = [i for i, n in enumerate(PARAM_NAMES) if isinstance(key, str)
                and _key_matches(key, n)]
        if not hits:
            raise ValueError(
                f"{where}.{key}: not a parameter name or group; use a name such as "
                f"'gyro.bias.x', a group such as 'gyro.bias', 'accel.scale', 'gyro', or one of "
                f"{sorted(_GROUP_KEYS)}")
        d = key.count(".") + (0 if key.split(".")[0] in ("gyro", "accel") else 0.5)
        for i in hits:
            if d > depth[i]:
                limits[i], depth[i] = float(value), d
        src[key] = float(value)
    return Spec(limits, src)


# --- the analytic error model of one dataset -----------------------------------------------
@dataclass(frozen=True)
class DatasetModel:
    """One dataset's error model, whitened by its noise covariance (S = L L^T):
    ``rows`` = L^-1 J with columns in human units (its information is ``rows.T @ rows``), and
    ``gravity`` = L^-1 de/dg, the end-error change per m/s^2 of gravity-magnitude error (the
    estimator's consider parameter: the end velocity grows by -dg T along the down axis)."""

    rows: np.ndarray  # (6, 30)
    gravity: np.ndarray  # (6,)

    @property
    def info(self) -> np.ndarray:
        return self.rows.T @ self.rows


def dataset_model(
    dp: DatasetPlan, site: Site, noise: NoiseModel, rate_hz: float = LIBRARY_RATE_HZ,
    cal: Calibration | None = None,
) -> DatasetModel:
    """The error model of one planned dataset along its noise-free trajectory."""
    cal = Calibration.nominal() if cal is None else cal
    ds, _ = simulate_dataset(dp.name, dp.plate, dp.motion, site, cal, "rate", rate_hz, None,
                             np.random.default_rng(0), dp.rest_start_s, rest_end_s=dp.rest_end_s)
    p = prepare(ds, site)
    nav = navigate(ds, cal, dp.plate.C_nb, site, prepared=p)
    lin = linearize(p, cal, nav, noise)
    L = np.linalg.cholesky(lin.covariance)
    de = np.zeros(6)
    de[5] = -p.duration
    return DatasetModel(np.linalg.solve(L, lin.jacobian) * HUMAN_UNIT, np.linalg.solve(L, de))


def default_gravity_sigma(site: Site) -> float:
    """1 sigma [m/s^2] of the site's gravity magnitude as the estimator assumes it: the
    declared or surveyed value's, else the estimator's default for normal gravity."""
    from solver.estimator import SolveOptions

    return float(site.gravity_sigma(SolveOptions().assumed_gravity_sigma_mgal))


@dataclass(frozen=True)
class Prediction:
    """Predicted 1 sigma of a plan (what the estimator will report for its data)."""

    bench_time_s: float
    sigma: np.ndarray  # (30,) SI; inf where the plan does not determine the parameter
    ratio: np.ndarray  # (30,) sigma / spec; NaN where no limit
    meets_spec: bool | None
    worst: tuple[str, float] | None  # (parameter, ratio) of the largest ratio
    warnings: tuple[str, ...]  # observability messages, datasets not predicted, gravity
    n_datasets: int
    gravity_share: np.ndarray = field(default_factory=lambda: np.zeros(N_PARAMS))  # of var

    @property
    def sigma_human(self) -> np.ndarray:
        return self.sigma / HUMAN_UNIT


def _sigma(models: Sequence[DatasetModel], plates: Sequence[Plate], sigma_g: float
           ) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """Per-parameter 1 sigma (human units, inf if not determined), observability words, and
    the share of each variance that the gravity uncertainty carries."""
    if not models:
        return np.full(N_PARAMS, np.inf), ("no predictable datasets",), np.zeros(N_PARAMS)
    A = np.vstack([m.rows for m in models])
    gv = np.concatenate([m.gravity for m in models])
    obs, U, sr, Vr = analyse(A, list(plates))
    _, _, Vt = np.linalg.svd(A, full_matrices=True)
    null = Vt[obs.rank:]
    var = np.array(obs.sigma_human, dtype=float) ** 2
    dx = Vr.T @ ((U.T @ gv) / sr)  # least-squares response to a unit gravity error
    var_g = sigma_g**2 * dx**2
    total = var + var_g
    sig = np.sqrt(total)
    if null.size:
        sig[np.sum(null**2, axis=0) > UNDETERMINED] = np.inf
    share = np.divide(var_g, total, out=np.zeros(N_PARAMS), where=total > 0)
    return sig, obs.messages, share


def _assess(sig_h: np.ndarray, spec: Spec | None) -> tuple[np.ndarray, bool | None,
                                                            tuple[str, float] | None]:
    if spec is None:
        return np.full(N_PARAMS, np.nan), None, None
    ratio = np.where(spec.specified, sig_h / np.where(spec.specified, spec.limits, 1.0), np.nan)
    k = int(np.nanargmax(ratio))
    return ratio, bool(np.nanmax(ratio) <= 1.0), (PARAM_NAMES[k], float(ratio[k]))


def assemble_prediction(models, plates, spec, sigma_g, time_s, n, extra=()) -> Prediction:
    sig_h, msgs, share = _sigma(models, plates, sigma_g)
    ratio, meets, worst = _assess(sig_h, spec)
    notes = list(extra) + list(msgs)
    if spec is not None and worst is not None and not meets:
        k = PARAM_NAMES.index(worst[0])
        if share[k] > 0.5:
            notes.append(
                f"{worst[0]}: {100 * share[k]:.0f} % of its variance is the gravity magnitude's "
                f"1 sigma {sigma_g / 1e-5:.3g} mGal (no plan reduces it): survey gravity at the "
                "bench (site.gravity_m_s2 and gravity_sigma_mgal in campaign.json)")
    return Prediction(float(time_s), sig_h * HUMAN_UNIT, ratio, meets, worst, tuple(notes), n,
                      share)


def predict(
    plan: Plan, site: Site = DEFAULT_SITE, noise: NoiseModel | None = None,
    spec: Spec | None = None, rate_hz: float = LIBRARY_RATE_HZ, progress: Progress | None = None,
    gravity_sigma: float | None = None,
) -> Prediction:
    """The 1 sigma the estimator will report for a campaign recorded to ``plan`` at ``site``
    with ``noise``, the gravity magnitude known to ``gravity_sigma`` m/s^2 (default: as the
    estimator assumes, :func:`default_gravity_sigma`).  Datasets with a motion done by hand
    cannot be predicted: they are left out (said in warnings), so the prediction is
    conservative."""
    from solver.campaign import TABLE1_NOISE

    noise = TABLE1_NOISE if noise is None else noise
    sg = default_gravity_sigma(site) if gravity_sigma is None else float(gravity_sigma)
    models, skipped = [], []
    for i, d in enumerate(plan.datasets):
        if not d.simulatable:
            skipped.append(f"datasets[{i}] ({d.name}): motion done by hand, left out of the "
                           "prediction")
            continue
        dp = DatasetPlan(d.name, plan.plate_of(d), d.motion_segments(), d.rest_start_s,
                         d.rest_end_s)
        models.append(dataset_model(dp, site, noise, rate_hz))
        if progress is not None:
            progress((i + 1) / len(plan.datasets), f"dataset {i + 1}/{len(plan.datasets)}")
    plates = [plan.plate_of(d) for d in plan.datasets]
    return assemble_prediction(models, plates, spec, sg, plan.bench_time_s, len(plan.datasets),
                               skipped)


def spec_table(pred: Prediction, spec: Spec | None) -> list[str]:
    """Lines: parameter, unit, predicted 1 sigma, limit, ratio."""
    head = f"{'parameter':<24} {'unit':<14} {'1 sigma':>10} {'limit':>10} {'ratio':>7}"
    lines = [head, "-" * len(head)]
    sh = pred.sigma_human
    for i, n in enumerate(PARAM_NAMES):
        s = "not det." if not np.isfinite(sh[i]) else f"{sh[i]:10.4g}"
        if spec is not None and spec.specified[i]:
            r = pred.ratio[i]
            flag = "" if r <= 1.0 else "  <- over"
            lines.append(f"{n:<24} {HUMAN_LABEL[i]:<14} {s:>10} {spec.limits[i]:10.4g} "
                         f"{r:7.2f}{flag}")
        else:
            lines.append(f"{n:<24} {HUMAN_LABEL[i]:<14} {s:>10} {'-':>10} {'-':>7}")
    return lines
