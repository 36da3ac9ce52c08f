"""Solver benchmark: wall time of one converged solve (median of 5) for the standard plan at
100 Hz and 1 kHz, the paper's 600-run schedule on the same code, and peak memory.

Each campaign is simulated and written by one process and read and solved by another, so the
printed peak RSS is that of a solve process (reading the campaign files included).  The
paper schedule costs the same per run throughout, so it is timed over ``--paper-runs`` runs
and scaled to 600 (printed as such); ``--full-paper`` runs all 600 instead.

    .venv/bin/python bench/solver_bench.py [--repeats 5] [--paper-runs 20] [--full-paper]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time


def make(directory: str, rate: float) -> None:
    """Simulate the campaign (and its truth) into ``directory``: its own process, so the
    solve process's peak memory is the solve's (reading the files included)."""
    from solver.io.campaign import write_campaign
    from solver.simulator import simulate_campaign

    sc = simulate_campaign(plan="standard", seed=1, rate_hz=rate, kind="rate")
    write_campaign(directory, sc.campaign, extra_files={
        "truth.json": json.dumps(sc.truth.to_dict()).encode()}, overwrite=True)


def one(directory: str, rate: float, repeats: int, paper_runs: int) -> dict:
    import pathlib

    import numpy as np

    from solver.estimator import SolveOptions, solve
    from solver.io.campaign import read_campaign
    from solver.model import HUMAN_UNIT, Calibration
    from solver.simulator import simulate_campaign

    campaign = read_campaign(directory)
    truth = Calibration.from_dict(json.loads(pathlib.Path(directory, "truth.json").read_text()))

    class sc:  # noqa: N801 - same shape as a SimulatedCampaign
        pass

    sc.campaign, sc.truth = campaign, truth
    samples = sum(ds.n for ds in sc.campaign.datasets)
    times = []
    result = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = solve(sc.campaign)
        times.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    solve(sc.campaign, SolveOptions(mode="paper", paper_runs=paper_runs))
    paper = time.perf_counter() - t0
    z = (result.calibration.vector - sc.truth.vector) / result.sigma
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    nf = simulate_campaign(plan="standard", seed=1, rate_hz=rate, kind="rate", noise=None)
    r_nf = solve(nf.campaign)
    err = np.abs(r_nf.calibration.vector - nf.truth.vector) / HUMAN_UNIT
    return {
        "rate_hz": rate,
        "datasets": len(sc.campaign.datasets),
        "samples": samples,
        "solve_s": times,
        "iterations": result.iterations,
        "converged": result.converged,
        "chi2_dof": result.chi2_dof,
        "max_abs_z": float(np.max(np.abs(z))),
        "paper_runs": paper_runs,
        "paper_s": paper,
        "noise_free_max_err_human": float(err.max()),
        "peak_rss_mb": peak,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--paper-runs", type=int, default=20)
    ap.add_argument("--full-paper", action="store_true", help="run all 600 paper runs")
    ap.add_argument("--rates", default="100,1000")
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    ap.add_argument("--make", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    runs = 600 if args.full_paper else args.paper_runs
    if args.make:
        make(args.make[0], float(args.make[1]))
        return 0
    if args.one:
        print(json.dumps(one(args.one[0], float(args.one[1]), args.repeats, runs)))
        return 0
    print("benchd solver benchmark: standard plan (30 datasets x 56 s), Table 1 noise, rate kind")
    print(f"{'rate':>6} {'samples':>9} {'GN solve s':>11} {'iters':>5} {'paper 600 s':>12} "
          f"{'ratio':>7} {'peak MB':>8} {'chi2/dof':>8} {'max|z|':>6} {'noise-free err':>14}")
    for rate in [float(r) for r in args.rates.split(",")]:
        with tempfile.TemporaryDirectory() as tmp:
            camp = f"{tmp}/campaign"
            subprocess.run([sys.executable, __file__, "--make", camp, str(rate)], check=True)
            out = subprocess.run(
                [sys.executable, __file__, "--one", camp, str(rate), "--repeats",
                 str(args.repeats), "--paper-runs", str(runs)],
                capture_output=True, text=True, check=True)
        d = json.loads(out.stdout.strip().splitlines()[-1])
        med = statistics.median(d["solve_s"])
        paper600 = d["paper_s"] * 600.0 / d["paper_runs"]
        tag = "" if d["paper_runs"] == 600 else "*"
        print(f"{rate:6.0f} {d['samples']:9d} {med:11.3f} {d['iterations']:5d} "
              f"{paper600:11.1f}{tag} {paper600 / med:7.0f} {d['peak_rss_mb']:8.0f} "
              f"{d['chi2_dof']:8.3f} {d['max_abs_z']:6.2f} {d['noise_free_max_err_human']:14.2e}")
        print(f"       solve times (s): {', '.join(f'{t:.3f}' for t in d['solve_s'])}")
    if runs != 600:
        print(f"* paper schedule timed over {runs} runs and scaled to 600 (constant cost per run)")
    print("goals: <= 1 s at 100 Hz, <= 10 s at 1 kHz, <= 1 GB peak")
    return 0


if __name__ == "__main__":
    sys.exit(main())
