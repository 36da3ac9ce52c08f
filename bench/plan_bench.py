"""Plan designer benchmark: the measured goal of the plans issue.

For Table-1 noise (ARW 0.01 deg/sqrt(h), VRW 0.05 m/s/sqrt(h), 1 arcsec plate), the three
standard poses and gravity surveyed to 0.1 mGal (what a lab needing ppm scale factors does),
the designer looks for the shortest plan with every gyro bias 1 sigma <= 0.01 deg/h, accel
bias <= 5 ug, gyro scale <= 1 ppm, accel scale <= 5 ppm and misalignments <= 2 arcsec.
Printed: the standard plan's bench time and predicted sigma, the designed plan's, the
designer's wall time (median of ``--repeats``), what the designer says with normal
(unsurveyed, 5 mGal) gravity, and the designed plan simulated at ``--rate`` Hz at a surveyed
site and solved: achieved sigma against predicted, error against the truth.

    .venv/bin/python bench/plan_bench.py [--repeats 3] [--rate 100] [--seed 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

SPEC = {"gyro.bias": 0.01, "accel.bias": 5, "gyro.scale": 1, "accel.scale": 5,
        "misalignment": 2}


def groups(sig_h: np.ndarray) -> str:
    from solver.model import PARAM_GROUPS

    out = []
    for g in ("gyro_bias", "accel_bias", "gyro_scale", "accel_scale", "gyro_misalignment",
              "accel_misalignment"):
        idx = [i for i, gi in enumerate(PARAM_GROUPS) if gi == g]
        out.append(f"{g} {np.max(sig_h[idx]):.4g}")
    return ", ".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--rate", type=float, default=100.0, help="rate of the simulated check")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()

    from solver.earth import ASSUMED_GRAVITY_SIGMA_MGAL, SURVEYED_GRAVITY_SIGMA_MGAL
    from solver.estimator import solve
    from solver.io.plan import builtin_plan
    from solver.plan_check import check_plan
    from solver.plan_design import design
    from solver.plan_predict import parse_spec, predict
    from solver.plates import PLATES
    from solver.simulator import simulate_campaign

    spec = parse_spec(SPEC)
    sg = SURVEYED_GRAVITY_SIGMA_MGAL * 1e-5
    print(f"spec (1 sigma): {SPEC}; Table-1 noise, poses {list(PLATES)}, gravity surveyed to "
          f"{SURVEYED_GRAVITY_SIGMA_MGAL:g} mGal")
    std = predict(builtin_plan("standard"), spec=spec, gravity_sigma=sg)
    print(f"standard plan: {std.n_datasets} datasets, {std.bench_time_s / 60:.1f} min; worst "
          f"{std.worst[0]} at {std.worst[1]:.2f} x spec; max 1 sigma per group: "
          f"{groups(std.sigma_human)}")
    times, d = [], None
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        d = design(PLATES, spec, gravity_sigma=sg)
        times.append(time.perf_counter() - t0)
    assert d is not None
    errors = [f for f in check_plan(d.plan) if f.severity == "error"]
    print(f"designed plan: {len(d.plan.datasets)} datasets, {d.plan.bench_time_s / 60:.1f} min "
          f"(standard 28 min); meets spec: {d.met}; worst {d.prediction.worst[0]} at "
          f"{d.prediction.worst[1]:.3f} x spec; protocol check errors: {len(errors)}")
    print(f"  max predicted 1 sigma per group: {groups(d.prediction.sigma_human)}")
    print(f"designer wall time: median {statistics.median(times):.1f} s over {args.repeats} "
          f"runs (goal <= 30 s); runs {', '.join(f'{t:.1f}' for t in times)} s")
    t0 = time.perf_counter()
    normal = design(PLATES, spec)
    print(f"with normal gravity instead ({ASSUMED_GRAVITY_SIGMA_MGAL:g} mGal, not surveyed): "
          f"meets spec: {normal.met}; {normal.prediction.worst[0]} at "
          f"{normal.prediction.worst[1]:.2f} x spec after {normal.plan.bench_time_s / 60:.0f} "
          f"min [{time.perf_counter() - t0:.0f} s]")
    for a in normal.advice:
        print(f"  - {a}")
    # The check: simulate at a surveyed site (gravity_m_s2 given, sigma 0.1 mGal by default).
    from dataclasses import replace

    from solver.simulator import DEFAULT_SITE

    site = replace(DEFAULT_SITE, gravity_m_s2=DEFAULT_SITE.gravity)
    t0 = time.perf_counter()
    sim = simulate_campaign(plan=d.plan, seed=args.seed, rate_hz=args.rate, site=site)
    res = solve(sim.campaign)
    achieved = np.asarray(res.sigma, dtype=float)
    rel = achieved / d.prediction.sigma - 1.0
    z = (res.calibration.vector - sim.truth.vector) / achieved
    print(f"simulated at {args.rate:g} Hz (seed {args.seed}) and solved in "
          f"{time.perf_counter() - t0:.0f} s: achieved/predicted sigma - 1 within "
          f"[{rel.min():+.3%}, {rel.max():+.3%}]; |error|/sigma max {np.abs(z).max():.2f}, "
          f"mean z^2 {np.mean(z**2):.2f}; chi2/dof {res.chi2_dof:.2f}")
    print(f"  max achieved 1 sigma per group: {groups(achieved / _unit())}")


def _unit() -> np.ndarray:
    from solver.model import HUMAN_UNIT

    return HUMAN_UNIT


if __name__ == "__main__":
    main()
