"""`benchd run-demo` (what `make run` starts until the daemon lands).

Simulates a standard campaign into a temporary campaign directory, reads it back through the
same strict reader as real bench data, solves it, and prints the parameter table and the
comparison with the simulator's truth ((estimate - truth) / sigma).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ", help="sample rate")
    p.add_argument("--kind", dest="sample_kind", choices=("rate", "increment"), default="rate")
    p.add_argument("--plan", default="standard", help="dataset plan (default standard)")
    p.add_argument("--noise", choices=("table1", "none"), default="table1")
    p.add_argument("--keep", metavar="DIR", help="keep the campaign (and its result.json) in DIR")


def run(args: argparse.Namespace) -> int:
    from solver.campaign import TABLE1_NOISE
    from solver.estimator import solve
    from solver.io.campaign import CampaignError, read_campaign, write_campaign
    from solver.io.result import write_result
    from solver.io.tables import format_table, format_truth_comparison
    from solver.simulator import simulate_campaign

    def say(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)

    with tempfile.TemporaryDirectory(prefix="benchd-demo-") as tmp:
        root = Path(args.keep) if args.keep else Path(tmp) / "campaign"
        try:
            t0 = time.perf_counter()
            sim = simulate_campaign(plan=args.plan, seed=args.seed, rate_hz=args.rate,
                                    sample_kind=args.sample_kind,
                                    noise=TABLE1_NOISE if args.noise == "table1" else None)
            write_campaign(root, sim.campaign, extra_files={"truth.json": sim.truth.to_dict()},
                           overwrite=bool(args.keep))
            t1 = time.perf_counter()
            say(f"simulated {len(sim.campaign.datasets)} datasets ({args.plan} plan, "
                f"{args.sample_kind} at {args.rate:g} Hz, noise {args.noise}) into {root} "
                f"in {t1 - t0:.1f} s")
            campaign = read_campaign(root)
            t2 = time.perf_counter()
            say(f"read back in {t2 - t1:.1f} s; solving ...")
            result = solve(campaign)
            t3 = time.perf_counter()
            say(f"solved in {t3 - t2:.2f} s")
            write_result(root / "result.json", result)
        except (CampaignError, ValueError, OSError) as err:
            print(f"benchd run-demo: error: {err}", file=sys.stderr)
            return 2
        print(format_table(result))
        print("comparison with the simulator's truth:")
        print(format_truth_comparison(result, sim.truth))
    return 0
