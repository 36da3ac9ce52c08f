"""`benchd plan`: list, show, check, predict and design calibration plans.

    benchd plan list
    benchd plan show FILE|NAME [--json]
    benchd plan check FILE|NAME [--min-rest-s S] [--max-motion-s S]
    benchd plan predict FILE|NAME [--spec SPEC.json] [--noise FILE] [--rate HZ]
                        [--gravity-sigma-mgal MGAL] [--json]
    benchd plan design --poses P.json --spec SPEC.json [--budget-min MIN] [--rate HZ]
                       --out PLAN.json [--noise FILE] [--gravity-sigma-mgal MGAL]
                       [--name NAME] [--json]

FILE is a ``benchd-plan/1`` file, NAME a built-in plan (``benchd plan list``).  ``--poses``
is a JSON object shaped like campaign.json's ``plates`` (or a campaign.json: its plates, site
and noise); ``--spec`` maps parameter names (``gyro.bias.x``) or groups (``gyro.bias``,
``accel.scale``, ``misalignment``...) to 1-sigma limits in the parameter table's human units;
``--noise`` is an object shaped like campaign.json's ``noise`` or a campaign.json (its noise
and site); default Table-1 noise at the simulated bench's site.  ``--gravity-sigma-mgal``:
the gravity magnitude's 1 sigma, which the solver carries into accel scale (default: the
site's surveyed value, else the 5 mGal the solver assumes for normal gravity).

``--json`` on predict and design prints one object
``{"bench_time_s", "sigma": CAL (SI, as in the result file; null = not determined),
"meets_spec": bool | null, "worst": {"parameter", "ratio"} | null, ...}`` (null without a
spec).  Exit codes: 0 ok; 1 ``check`` found errors; 2 bad input (one line naming the file and
field; nothing written); 3 ``design``/``predict`` with a spec that the plan does not meet
(the designed plan is still written).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeGuard

EXIT_CHECK_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_SPEC_NOT_MET = 3


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="plan_command", metavar="SUBCOMMAND")
    sub.required = True
    sub.add_parser("list", help="the built-in plans")
    s = sub.add_parser("show", help="print a plan as a technician's checklist")
    s.add_argument("plan", metavar="FILE|NAME")
    s.add_argument("--json", action="store_true", help="print the canonical plan file instead")
    c = sub.add_parser("check", help="check a plan against the protocol limits")
    c.add_argument("plan", metavar="FILE|NAME")
    c.add_argument("--min-rest-s", type=float, default=None, metavar="S",
                   help="protocol min_rest_s (default: the protocol's default)")
    c.add_argument("--max-motion-s", type=float, default=None, metavar="S",
                   help="protocol max_motion_s (default: the protocol's default)")
    r = sub.add_parser("predict", help="predicted 1 sigma of every parameter for a plan")
    r.add_argument("plan", metavar="FILE|NAME")
    _model_options(r)
    r.add_argument("--spec", metavar="SPEC.json", help="1-sigma limits to compare with")
    d = sub.add_parser("design", help="design a plan that meets a 1-sigma specification")
    d.add_argument("--poses", required=True, metavar="P.json",
                   help="plate poses (shaped like campaign.json's plates)")
    d.add_argument("--spec", required=True, metavar="SPEC.json", help="1-sigma limits")
    d.add_argument("--budget-min", type=float, default=None, metavar="MIN",
                   help="bench-time budget in minutes (default: none, the shortest plan "
                        "that meets the spec, up to 8 h)")
    d.add_argument("--out", required=True, metavar="PLAN.json", help="plan file to write")
    d.add_argument("--name", default=None, help="plan name (default: the --out file's stem)")
    _model_options(d)


def _model_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--noise", metavar="FILE", help="noise model (campaign.json's noise, or a "
                   "campaign.json); default Table 1 with a 1 arcsec plate")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="sample rate at which the error model is evaluated (default 10 Hz; "
                        "the prediction does not depend on it for white noise)")
    p.add_argument("--gravity-sigma-mgal", type=float, default=None, metavar="MGAL",
                   help="1 sigma of the site's gravity magnitude (default: the campaign "
                        "site's surveyed value, else the 5 mGal the solver assumes for "
                        "normal gravity)")
    p.add_argument("--json", action="store_true", help="print the prediction as JSON")


class BadInput(Exception):
    pass


def _fail(msg: str) -> int:
    print(f"benchd plan: error: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def run(args: argparse.Namespace) -> int:
    from solver.plan_steps import PlanError

    try:
        return {"list": _list, "show": _show, "check": _check, "predict": _predict,
                "design": _design}[args.plan_command](args)
    except (PlanError, BadInput, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        return _fail(text)


# --- list / show / check -------------------------------------------------------------------
def _minutes(s: float) -> str:
    return f"{s / 60:.1f} min"


def _list(args: argparse.Namespace) -> int:
    from solver.io.plan import builtin_names, read_builtin

    for name in builtin_names():
        p = read_builtin(name)
        first = p.description.split(". ")[0].rstrip(".")
        print(f"{name:<14} {len(p.datasets):>3} datasets {_minutes(p.bench_time_s):>10}  {first}")
    return 0


def checklist(plan: Any) -> list[str]:
    """A plan as a technician's checklist, one line per dataset."""
    plates = ", ".join(f"{n} (roll {p.roll_deg:g}, pitch {p.pitch_deg:g}, yaw {p.yaw_deg:g} deg)"
                       for n, p in plan.plates.items())
    lines = [f"plan {plan.name}: {len(plan.datasets)} datasets, "
             f"{_minutes(plan.bench_time_s)} of bench time",
             f"plates: {plates}"]
    if plan.description:
        lines.append(plan.description)
    lines.append("")
    w = len(str(len(plan.datasets)))
    for i, d in enumerate(plan.datasets, start=1):
        lines.append(f"[ ] {i:>{w}}. plate {d.plate} - rest {d.rest_start_s:g} s - "
                     f"{d.words()} - re-lock, rest {d.rest_end_s:g} s   ({d.name})")
    return lines


def _show(args: argparse.Namespace) -> int:
    from solver.io.plan import plan_bytes, resolve_plan

    plan = resolve_plan(args.plan)
    if args.json:
        sys.stdout.write(plan_bytes(plan).decode("utf-8"))
    else:
        print("\n".join(checklist(plan)))
    return 0


def _check(args: argparse.Namespace) -> int:
    from solver.io.plan import resolve_plan
    from solver.plan_check import check_plan
    from solver.plan_limits import PlanLimits  # the protocol's defaults come from here too

    plan = resolve_plan(args.plan)
    d = PlanLimits()
    lim = PlanLimits(
        min_rest_s=d.min_rest_s if args.min_rest_s is None else args.min_rest_s,
        max_motion_s=d.max_motion_s if args.max_motion_s is None else args.max_motion_s,
    )
    findings = check_plan(plan, lim)
    for f in findings:
        print(str(f))
    errors = sum(f.severity == "error" for f in findings)
    warnings = len(findings) - errors
    print(f"plan {plan.name}: {len(plan.datasets)} datasets checked against min_rest_s "
          f"{lim.min_rest_s:g} s, max_motion_s {lim.max_motion_s:g} s: {errors} error(s), "
          f"{warnings} warning(s)" + ("" if errors else " - ok"))
    return EXIT_CHECK_FAILED if errors else 0


# --- predict / design ----------------------------------------------------------------------
def _load(path: str, what: str) -> Any:
    from solver.io.campaign import CampaignError, load_json

    try:
        return load_json(Path(path))
    except CampaignError as err:
        raise BadInput(f"{what} {err}") from None


def _noise_and_site(args: argparse.Namespace, campaign_doc: Any = None):
    """(NoiseModel, Site) from --noise (a noise object or a campaign.json), else from a
    campaign.json given as --poses, else Table 1 at the simulated bench's site."""
    from solver.campaign import TABLE1_NOISE, NoiseModel
    from solver.simulator import DEFAULT_SITE

    doc = _load(args.noise, "--noise") if args.noise else campaign_doc
    if doc is None:
        return TABLE1_NOISE, DEFAULT_SITE
    where = args.noise if args.noise else args.poses
    if not isinstance(doc, Mapping):
        raise BadInput(f"{where}: expected an object shaped like campaign.json's noise")
    site = DEFAULT_SITE
    if "format" in doc:  # a campaign.json: its noise and site (surveyed gravity included)
        from solver.io.campaign import CampaignError, parse_site

        s = doc.get("site")
        if not isinstance(s, Mapping):
            raise BadInput(f"{where}.site: missing or not an object")
        try:
            site = parse_site(s, f"{where}.site")
        except (CampaignError, ValueError) as err:
            raise BadInput(str(err)) from None
        doc, where = doc.get("noise"), f"{where}.noise"
        if not isinstance(doc, Mapping):
            raise BadInput(f"{where}: missing or not an object")
    keys = ("arw_deg_per_sqrt_h", "vrw_m_per_s_per_sqrt_h", "plate_repeatability_arcsec")
    vals = []
    for k in keys:
        v = doc.get(k)
        low_ok = k == keys[2]
        if not _finite(v) or v < 0 or (v == 0 and not low_ok):
            raise BadInput(f"{where}.{k}: expected a number {'>= 0' if low_ok else '> 0'}, "
                           f"got {v!r}")
        vals.append(float(v))
    return NoiseModel.from_human(*vals), site


def _finite(v: Any) -> TypeGuard[float]:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _spec(path: str | None):
    from solver.plan_predict import parse_spec

    if path is None:
        return None
    try:
        return parse_spec(_load(path, "--spec"), where=path)
    except ValueError as err:
        raise BadInput(str(err)) from None


def _gravity_sigma(args: argparse.Namespace, site: Any) -> float:
    from solver.plan_predict import default_gravity_sigma

    g = args.gravity_sigma_mgal
    if g is None:
        return default_gravity_sigma(site)
    if not (math.isfinite(g) and g >= 0):
        raise BadInput(f"--gravity-sigma-mgal {g}: must be >= 0")
    return 1e-5 * g


def _rate(args: argparse.Namespace) -> float:
    from solver.plan_predict import LIBRARY_RATE_HZ

    r = LIBRARY_RATE_HZ if args.rate is None else float(args.rate)
    if not (math.isfinite(r) and 1.0 <= r <= 10000.0):
        raise BadInput(f"--rate {args.rate}: allowed 1 to 10000 Hz")
    return r


def prediction_json(pred: Any, spec: Any, **extra: Any) -> dict[str, Any]:
    """The ``--json`` object of predict and design (contract keys first)."""
    import numpy as np

    from solver.io.result import vector_to_cal_dict
    from solver.model import PARAM_NAMES

    def clean(x: Any) -> Any:
        if isinstance(x, float):
            return x if math.isfinite(x) else None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, list):
            return [clean(v) for v in x]
        return x

    sh = pred.sigma_human
    out = {
        "bench_time_s": float(pred.bench_time_s),
        "sigma": clean(vector_to_cal_dict(np.asarray(pred.sigma, dtype=float))),
        "meets_spec": pred.meets_spec,
        "worst": None if pred.worst is None else {"parameter": pred.worst[0],
                                                   "ratio": float(pred.worst[1])},
        "datasets": pred.n_datasets,
        "sigma_human": {n: clean(float(sh[i])) for i, n in enumerate(PARAM_NAMES)},
        "spec": None if spec is None else dict(spec.source),
        "warnings": list(pred.warnings),
    }
    out.update(extra)
    return out


def _summary(pred: Any, spec: Any) -> list[str]:
    lines = [f"bench time {_minutes(pred.bench_time_s)} ({pred.n_datasets} datasets)"]
    if pred.meets_spec is not None:
        w = pred.worst
        lines.append(("meets the spec" if pred.meets_spec else "DOES NOT MEET the spec")
                     + f": worst {w[0]} at {w[1]:.2f} x its limit")
    for m in pred.warnings:
        lines.append(f"warning: {m}")
    return lines


def _predict(args: argparse.Namespace) -> int:
    from solver.io.plan import resolve_plan
    from solver.plan_predict import predict, spec_table

    plan = resolve_plan(args.plan)
    spec = _spec(args.spec)
    noise, site = _noise_and_site(args)
    t0 = time.perf_counter()
    sg = _gravity_sigma(args, site)
    pred = predict(plan, site, noise, spec, _rate(args), gravity_sigma=sg)
    elapsed = time.perf_counter() - t0
    if args.json:
        print(json.dumps(prediction_json(pred, spec, plan=plan.name,
                                         runtime_s=round(elapsed, 3)), indent=1))
    else:
        print(f"plan {plan.name}: predicted 1 sigma; noise {_noise_words(noise)}, gravity "
              f"1 sigma {sg / 1e-5:.3g} mGal")
        print("\n".join(spec_table(pred, spec)))
        print("\n".join(_summary(pred, spec)))
    return EXIT_SPEC_NOT_MET if pred.meets_spec is False else 0


def _noise_words(noise: Any) -> str:
    h = noise.to_human()
    return (f"ARW {h['arw_deg_per_sqrt_h']:g} deg/sqrt(h), VRW {h['vrw_m_per_s_per_sqrt_h']:g} "
            f"m/s/sqrt(h), plate {h['plate_repeatability_arcsec']:g} arcsec")


def _design(args: argparse.Namespace) -> int:
    from solver.cli.solve import ProgressLine
    from solver.io.plan import parse_plates, write_plan
    from solver.plan_design import design
    from solver.plan_predict import spec_table

    out = Path(args.out)
    if out.is_dir():
        raise BadInput(f"--out {out}: is a directory, expected a plan file name")
    if not out.parent.is_dir():
        raise BadInput(f"--out {out}: directory {out.parent} does not exist")
    poses_doc = _load(args.poses, "--poses")
    campaign_doc = None
    if isinstance(poses_doc, Mapping) and "format" in poses_doc:
        campaign_doc, poses_doc = poses_doc, poses_doc.get("plates")
    plates = parse_plates(poses_doc, args.poses)
    spec = _spec(args.spec)
    noise, site = _noise_and_site(args, campaign_doc)
    budget = None
    if args.budget_min is not None:
        if not (math.isfinite(args.budget_min) and args.budget_min > 0):
            raise BadInput(f"--budget-min {args.budget_min}: must be > 0 minutes")
        budget = 60.0 * args.budget_min
    progress = ProgressLine()
    t0 = time.perf_counter()
    try:
        sg = _gravity_sigma(args, site)
        d = design(plates, spec, budget, site, noise, _rate(args),
                   name=args.name or out.stem, progress=progress, gravity_sigma=sg)
    finally:
        progress.done()
    elapsed = time.perf_counter() - t0
    write_plan(out, d.plan)
    if args.json:
        print(json.dumps(prediction_json(d.prediction, spec, plan=d.plan.name, out=str(out),
                                         needed_s=d.needed_s, advice=list(d.advice),
                                         runtime_s=round(elapsed, 3)), indent=1))
    else:
        print(f"designed plan {d.plan.name}: {len(d.plan.datasets)} datasets over plates "
              f"{', '.join(d.plan.plates)}; noise {_noise_words(noise)}, gravity 1 sigma "
              f"{sg / 1e-5:.3g} mGal")
        print("\n".join(spec_table(d.prediction, spec)))
        print("\n".join(_summary(d.prediction, spec)))
        for a in d.advice:
            print(f"  - {a}")
        print(f"plan written to {out} (designed in {elapsed:.1f} s)")
    return 0 if d.met else EXIT_SPEC_NOT_MET
