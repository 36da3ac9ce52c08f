"""Solver benchmark (issue 15): converged solves of the standard plan, in-process on one core
(medians of CPU and wall time) at 100 Hz, 1 kHz and 2 kHz against the goals 0.5 / 4 / 8 s;
the paper's 600-run schedule on the same code; datasets in worker processes (--jobs 1 and
2); the cost per sample per iteration over rate and dataset count; and the whole
`benchd solve` command at 2 kHz (CSV and .npy) with its peak memory.

    .venv/bin/python bench/solver_bench.py [--repeats 5] [--paper-runs 20] [--full-paper]
        [--sections standard,jobs,scaling,cli] [--rates 100,1000,2000]
        [--scaling-rates 100,500,1000,2000] [--scaling-datasets 10,30,100] [--cli-dir DIR]

``standard``: each rate in its own child process with one BLAS thread (the goals are for
one core): the campaign is simulated in memory, then solved ``--repeats`` times; CPU time is
the process's (all threads), wall is perf_counter.  The paper schedule costs the same per
run throughout, so it is timed over ``--paper-runs`` runs and scaled to 600 (marked *).

``jobs``: the 1 kHz standard campaign solved with its datasets in 1 and 2 worker processes
(solver.io.workers), wall time (median of ``--repeats``) and the speedup.

``scaling``: one converged solve per case (its own process; CPU time of that process, so
the figure is less sensitive to a loaded machine than wall time), printed as the cost per
sample per Gauss-Newton iteration, over the rate (30 datasets) and over the number of
datasets (100 Hz; 10 = every third standard dataset, 100 = four seeds of the standard plan).

``cli``: the whole ``benchd solve`` command on the 2 kHz increment campaign of issue 15
(``benchd simulate --rate 2000 --kind increment --binary``; ``--cli-dir`` reuses one), from
the CSVs and from the ``.npy`` copies: wall time, the solver's own time (printed by the
command), the rest (reading, hashing, writing the result), the peak RSS of the command and
its workers (wait4); and the CSV parse rate of numpy.loadtxt and of the fast path (pyarrow)
on one dataset file.

The machine is shared (2 cores, several engineers): wall times are noisy, CPU times less
so; the load average is printed at the start and the end.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
GOALS_S = {100.0: 0.5, 1000.0: 4.0, 2000.0: 8.0}  # issue 15: in-process, one core


def one(rate: float, repeats: int, paper_runs: int) -> dict:
    """Child: simulate the standard campaign at ``rate`` in memory, time its solves."""
    import numpy as np

    from solver.estimator import SolveOptions, solve
    from solver.model import HUMAN_UNIT
    from solver.simulator import simulate_campaign

    sc = simulate_campaign(plan="standard", seed=1, rate_hz=rate, sample_kind="rate")
    samples = sum(ds.n for ds in sc.campaign.datasets)
    cpu, wall = [], []
    result = None
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        result = solve(sc.campaign)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    t0 = time.process_time()
    solve(sc.campaign, SolveOptions(mode="paper", paper_runs=paper_runs))
    paper = time.process_time() - t0
    z = (result.calibration.vector - sc.truth.vector) / result.sigma
    nf = simulate_campaign(plan="standard", seed=1, rate_hz=rate, sample_kind="rate", noise=None)
    r_nf = solve(nf.campaign)
    err = np.abs(r_nf.calibration.vector - nf.truth.vector) / HUMAN_UNIT
    return {
        "rate_hz": rate, "datasets": len(sc.campaign.datasets), "samples": samples,
        "cpu_s": cpu, "wall_s": wall, "iterations": result.iterations,
        "converged": result.converged, "chi2_dof": result.chi2_dof,
        "max_abs_z": float(np.max(np.abs(z))), "paper_runs": paper_runs, "paper_cpu_s": paper,
        "noise_free_max_err_human": float(err.max()), "noise_free_converged": r_nf.converged,
    }


def jobs_one(rate: float, repeats: int) -> dict:
    """Child: the standard campaign at ``rate`` solved serially and with 2 worker processes."""
    import numpy as np

    from solver.estimator import solve
    from solver.io.workers import ProcessPool
    from solver.simulator import simulate_campaign

    camp = simulate_campaign(plan="standard", seed=1, rate_hz=rate, sample_kind="rate").campaign
    out: dict = {"rate_hz": rate}
    ref = None
    for jobs in (1, 2):
        walls = []
        for _ in range(repeats):
            w0 = time.perf_counter()
            if jobs == 1:
                r = solve(camp)
            else:
                with ProcessPool(camp, jobs) as pool:
                    r = solve(camp, pool=pool)
            walls.append(time.perf_counter() - w0)
        if ref is None:
            ref = r
        out[str(jobs)] = walls
        out[f"same_{jobs}"] = bool(np.array_equal(r.calibration.vector, ref.calibration.vector))
    return out


def scale_campaign(rate: float, n_datasets: int):
    """The standard plan at ``rate`` with ``n_datasets`` datasets (rate kind, Table 1 noise)."""
    import dataclasses

    from solver.simulator import simulate_campaign

    if n_datasets <= 30:
        camp = simulate_campaign(plan="standard", seed=1, rate_hz=rate, sample_kind="rate").campaign
        ds = camp.datasets if n_datasets == 30 else camp.datasets[::3][:n_datasets]
        return dataclasses.replace(camp, datasets=tuple(ds))
    parts, seed = [], 1
    truth = simulate_campaign(plan="standard", seed=1, rate_hz=10.0, sample_kind="rate").truth
    while sum(len(p) for p in parts) < n_datasets:
        # One IMU: every seed's datasets with seed 1's truth (else the outlier tests rightly
        # exclude the other IMUs' datasets and the solve re-fits).
        c = simulate_campaign(plan="standard", seed=seed, rate_hz=rate, sample_kind="rate",
                              truth=truth).campaign
        parts.append([dataclasses.replace(d, name=f"s{seed}-{d.name}") for d in c.datasets])
        seed += 1
    ds = [d for p in parts for d in p][:n_datasets]
    return dataclasses.replace(c, datasets=tuple(ds))


def scale_one(rate: float, n_datasets: int) -> dict:
    """Child: simulate, then time one converged solve (CPU and wall)."""
    from solver.estimator import solve

    camp = scale_campaign(rate, n_datasets)
    samples = sum(ds.n for ds in camp.datasets)
    c0, w0 = time.process_time(), time.perf_counter()
    result = solve(camp)
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return {"rate_hz": rate, "datasets": len(camp.datasets), "samples": samples,
            "iterations": result.iterations, "converged": result.converged,
            "cpu_s": cpu, "wall_s": wall}


def scaling(rates: list[float], counts: list[int]) -> None:
    cases = [(r, 30) for r in rates] + [(100.0, n) for n in counts if n != 30 or 100.0 not in
                                        rates]
    print("\nscaling: one converged solve per case, its own process (one BLAS thread); rate "
          "kind, Table 1 noise")
    print(f"{'rate':>6} {'datasets':>8} {'samples':>9} {'iters':>5} {'CPU s':>8} {'wall s':>8} "
          f"{'us/sample/iter':>15} {'vs 100 Hz x 30':>15}")
    base = None
    for rate, n in cases:
        d = _child(["--scale-one", str(rate), str(n)])
        per = 1e6 * d["cpu_s"] / (d["samples"] * d["iterations"])
        if base is None and rate == 100.0 and n == 30:
            base = per
        ratio = f"{per / base:15.2f}" if base else f"{'':>15}"
        print(f"{rate:6.0f} {d['datasets']:8d} {d['samples']:9d} {d['iterations']:5d} "
              f"{d['cpu_s']:8.2f} {d['wall_s']:8.2f} {per:15.3f} {ratio}"
              f"{'' if d['converged'] else '  (not converged)'}", flush=True)
    print("  cost per sample per iteration = solve CPU time / (samples x iterations); a "
          "constant column means the solve scales linearly in samples and datasets")


def _run_measured(cmd: list[str]) -> tuple[float, float, float, str]:
    """(wall s, CPU s, peak RSS MB, stderr) of a child process, CPU and RSS from wait4."""
    w0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    err = proc.stderr.read()
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - w0
    if proc.returncode != 0:
        raise RuntimeError(f"{cmd} failed: {err}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024.0, err


def parse_rates(csv: Path, repeats: int = 3) -> tuple[float, float, float]:
    """MB/s (CPU time of this process, all threads) of numpy.loadtxt, the fast path and
    reading the .npy copy, on one dataset file."""
    import numpy as np

    from solver.io.campaign import parse_csv_fast, read_dataset_npy

    mb = csv.stat().st_size / 1e6
    npy = csv.with_suffix(".npy")

    def rate(fn) -> float:
        ts = []
        for _ in range(repeats):
            c0 = time.process_time()
            fn()
            ts.append(time.process_time() - c0)
        return mb / statistics.median(ts)

    slow = rate(lambda: np.loadtxt(csv, delimiter=",", skiprows=1, comments=None, ndmin=2))
    ncols = len(csv.open().readline().split(","))
    fast = rate(lambda: parse_csv_fast(csv, ncols))
    binary = rate(lambda: read_dataset_npy(npy, str(npy))) if npy.exists() else float("nan")
    return slow, fast, binary


def cli(directory: str | None, repeats: int) -> None:
    import shutil

    tmp = tempfile.mkdtemp(prefix="benchd-solver-bench-")
    try:
        camp = Path(directory) if directory else Path(tmp, "camp")
        bench_bin = Path(sys.executable).with_name("benchd")
        if directory is None:
            subprocess.run([str(bench_bin), "simulate", "--out", str(camp), "--rate", "2000",
                            "--kind", "increment", "--binary", "--seed", "1"], check=True,
                           capture_output=True)
        doc = json.loads((camp / "campaign.json").read_text())
        if not all("binary" in e for e in doc["datasets"]):
            raise SystemExit(f"{camp}: needs .npy copies (benchd simulate --binary)")
        # The same campaign without its binary entries (hard links: the same CSV files).
        plain = Path(tmp, "plain")
        plain.mkdir()
        for e in doc["datasets"]:
            os.link(camp / e["file"], plain / e["file"])
        (plain / "campaign.json").write_text(json.dumps(
            {**doc, "datasets": [{k: v for k, v in e.items() if k != "binary"}
                                 for e in doc["datasets"]]}))
        size = sum((camp / e["file"]).stat().st_size for e in doc["datasets"]) / 1e6
        n_ds = len(doc["datasets"])
        print(f"\nbenchd solve CLI: {n_ds} datasets, "
              f"{doc['sample_kind']} kind at {doc['sample_rate_hz']:g} Hz, {size:.0f} MB of CSV; "
              f"median of {repeats}")
        print(f"{'input':>7} {'wall s':>8} {'CPU s':>8} {'solve s':>8} {'rest s':>8} "
              f"{'peak MB':>8}")
        for label, d in (("CSV", plain), (".npy", camp)):
            runs = []
            for _ in range(repeats):
                wall, cpu, rss, err = _run_measured(
                    [str(bench_bin), "solve", str(d), "--out", str(Path(tmp, "result.json")),
                     "--quiet"])
                solve_s = float(err.rsplit(" datasets in ", 1)[1].split(" s;")[0])
                runs.append((wall, cpu, solve_s, rss))
            wall = statistics.median(r[0] for r in runs)
            cpu = statistics.median(r[1] for r in runs)
            solve_s = statistics.median(r[2] for r in runs)
            rss = max(r[3] for r in runs)
            print(f"{label:>7} {wall:8.1f} {cpu:8.1f} {solve_s:8.1f} {wall - solve_s:8.1f} "
                  f"{rss:8.0f}", flush=True)
        print("  wall and CPU (all threads) of the whole command; solve = the solver's own wall "
              "time (printed by benchd solve); rest = wall - solve: process start, reading and "
              "hashing the files, writing the result")
        slow, fast, binary = parse_rates(camp / doc["datasets"][0]["file"])
        print(f"CSV parse, one {(camp / doc['datasets'][0]['file']).stat().st_size / 1e6:.0f} MB "
              f"dataset (CPU time, median of 3): numpy.loadtxt {slow:.0f} MB/s, fast path "
              f"(pyarrow) {fast:.0f} MB/s (goal >= 150: {'met' if fast >= 150 else 'NOT met'}); "
              f".npy copy {binary:.0f} MB of CSV-equivalent/s")
        print("goals (issue 15): whole CLI at 2 kHz <= 15 s (wall); peak RSS <= 300 MB (the "
              "command and its reader/worker processes, wait4)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--paper-runs", type=int, default=20)
    ap.add_argument("--full-paper", action="store_true", help="run all 600 paper runs")
    ap.add_argument("--rates", default="100,1000,2000")
    ap.add_argument("--one", help=argparse.SUPPRESS)
    ap.add_argument("--jobs-one", help=argparse.SUPPRESS)
    ap.add_argument("--sections", default="standard,jobs,scaling,cli",
                    help="which parts to run (comma-separated): standard, jobs, scaling, cli")
    ap.add_argument("--scaling-rates", default="100,500,1000,2000")
    ap.add_argument("--scaling-datasets", default="10,30,100")
    ap.add_argument("--cli-dir", help="existing 2 kHz campaign with .npy copies to reuse")
    ap.add_argument("--cli-repeats", type=int, default=3)
    ap.add_argument("--scale-one", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    runs = 600 if args.full_paper else args.paper_runs
    if args.one:
        print(json.dumps(one(float(args.one), args.repeats, runs)))
        return 0
    if args.jobs_one:
        print(json.dumps(jobs_one(float(args.jobs_one), args.repeats)))
        return 0
    if args.scale_one:
        print(json.dumps(scale_one(float(args.scale_one[0]), int(args.scale_one[1]))))
        return 0
    sections = set(args.sections.split(","))
    print(f"machine: {os.cpu_count()} cores, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} at start")
    if "standard" in sections:
        standard(args, runs)
    if "jobs" in sections:
        jobs(args)
    if "scaling" in sections:
        scaling([float(r) for r in args.scaling_rates.split(",")],
                [int(n) for n in args.scaling_datasets.split(",")])
    if "cli" in sections:
        cli(args.cli_dir, args.cli_repeats)
    print(f"load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    return 0


def _child(args: list[str]) -> dict:
    env = {**os.environ, **ONE_THREAD}
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True,
                         check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def standard(args: argparse.Namespace, runs: int) -> None:
    print("\nin-process solve, one core (one BLAS thread): standard plan (30 datasets x 56 s), "
          f"Table 1 noise, rate kind; median of {args.repeats}")
    print(f"{'rate':>6} {'samples':>9} {'CPU s':>7} {'wall s':>7} {'goal s':>6} {'met':>4} "
          f"{'iters':>5} {'paper 600 CPU s':>15} {'chi2/dof':>8} {'max|z|':>6} "
          f"{'noise-free err':>14}")
    for rate in [float(r) for r in args.rates.split(",")]:
        d = _child(["--one", str(rate), "--repeats", str(args.repeats), "--paper-runs",
                    str(runs)])
        cpu, wall = statistics.median(d["cpu_s"]), statistics.median(d["wall_s"])
        goal = GOALS_S.get(rate)
        met = "" if goal is None else ("yes" if cpu <= goal else "NO")
        paper600 = d["paper_cpu_s"] * 600.0 / d["paper_runs"]
        tag = "" if d["paper_runs"] == 600 else "*"
        print(f"{rate:6.0f} {d['samples']:9d} {cpu:7.2f} {wall:7.2f} "
              f"{'' if goal is None else f'{goal:g}':>6} {met:>4} {d['iterations']:5d} "
              f"{paper600:14.1f}{tag} {d['chi2_dof']:8.3f} {d['max_abs_z']:6.2f} "
              f"{d['noise_free_max_err_human']:14.2e}"
              f"{'' if d['converged'] and d['noise_free_converged'] else '  (not converged)'}",
              flush=True)
        print(f"       CPU s: {', '.join(f'{t:.2f}' for t in d['cpu_s'])}; wall s: "
              f"{', '.join(f'{t:.2f}' for t in d['wall_s'])}")
    if runs != 600:
        print(f"* paper schedule timed over {runs} runs and scaled to 600 (constant cost per run)")
    print("goals (issue 15): <= 0.5 s at 100 Hz, <= 4 s at 1 kHz, <= 8 s at 2 kHz (CPU, one "
          "core); 'met' compares the CPU median")


def jobs(args: argparse.Namespace) -> None:
    rate = 1000.0
    d = _child(["--jobs-one", str(rate), "--repeats", str(args.repeats)])
    w1, w2 = statistics.median(d["1"]), statistics.median(d["2"])
    print(f"\ndatasets in worker processes (solver.io.workers): standard plan at {rate:g} Hz, "
          f"wall time, median of {args.repeats}")
    print(f"{'jobs':>4} {'wall s':>7} {'speedup':>7} {'same result':>11}")
    for n, w in ((1, w1), (2, w2)):
        print(f"{n:4d} {w:7.2f} {w1 / w:7.2f} {'yes' if d[f'same_{n}'] else 'NO':>11}")
    print(f"  {os.cpu_count()} cores shared with other work: the speedup is bounded by the "
          "idle core (load average above)")


if __name__ == "__main__":
    sys.exit(main())
