"""`benchd simulate`: write a simulated campaign directory plus ``truth.json``.

    benchd simulate --out DIR [--seed N] [--rate HZ] [--kind rate|increment]
                    [--plan NAME|FILE] [--noise table1|none] [--truth FILE] [--overwrite]
                    [--binary] [--temperature C [--temperature-ramp C_PER_H]
                    [--thermal 1|2]]

``--plan`` takes a built-in plan's name (``benchd plan list``) or a ``benchd-plan/1`` file;
the campaign written carries the plan in campaign.json's ``plan`` field.

``--temperature`` gives every dataset a ``temp_c`` column (the ramp runs through the
campaign, datasets back to back); ``--thermal ORDER`` makes the truth follow it with typical
temperature coefficients (``thermal_truth.json``, human units) and asks the solve for them
(campaign.json ``thermal``, T0 = 25 deg C).

``truth.json`` is the simulator's true calibration as a bare CAL object, so it can be fed
back with ``--truth``.  ``--truth`` also accepts a result file (its ``calibration``).
``--binary`` also writes each dataset's ``.npy`` copy (read instead of the CSV, much
faster; docs/formats.md).
Exit 0 on success, 2 with a one-line error on bad input (nothing is written then).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from solver.campaign import TABLE1_NOISE
from solver.io.campaign import CampaignError, load_json, parse_calibration, write_campaign
from solver.model import Calibration

TRUTH_FILE = "truth.json"
THERMAL_TRUTH_FILE = "thermal_truth.json"
NOISE_CHOICES = {"table1": TABLE1_NOISE, "none": None}


def read_truth(path: str | Path) -> Calibration:
    """A CAL JSON file, or any JSON object carrying one under ``calibration``."""
    path = Path(path)
    doc = load_json(path)
    if isinstance(doc, Mapping) and "calibration" in doc and "gyro" not in doc:
        return parse_calibration(doc["calibration"], f"{path}: calibration")
    return parse_calibration(doc, str(path))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="campaign directory to write")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--rate", type=float, default=100.0, metavar="HZ",
                   help="sample rate in Hz (default 100)")
    p.add_argument("--kind", dest="sample_kind", choices=("rate", "increment"), default="rate",
                   help="sample kind (default rate)")
    p.add_argument("--plan", default="standard", metavar="NAME|FILE",
                   help="built-in plan name or benchd-plan/1 file (default standard)")
    p.add_argument("--noise", choices=tuple(NOISE_CHOICES), default="table1",
                   help="sensor noise: paper Table 1 with a 1 arcsec plate, or none")
    p.add_argument("--truth", metavar="FILE", help="true calibration (CAL JSON) to simulate")
    p.add_argument("--temperature", type=float, metavar="C",
                   help="IMU temperature at the start (deg C): datasets get a temp_c column")
    p.add_argument("--temperature-ramp", type=float, default=0.0, metavar="C_PER_H",
                   help="temperature ramp through the campaign (deg C per hour; default 0)")
    p.add_argument("--thermal", type=int, choices=(1, 2), metavar="ORDER",
                   help="temperature-dependent truth with typical coefficients of this order "
                   f"(written to {THERMAL_TRUTH_FILE}), and campaign.json thermal asking for "
                   "them (reference 25 deg C); needs --temperature")
    p.add_argument("--overwrite", action="store_true", help="replace a non-empty DIR")
    p.add_argument("--binary", action="store_true",
                   help="also write each dataset as .npy beside its CSV (faster to read)")


def _fail(msg: str) -> int:
    print(f"benchd simulate: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from solver.io.plan import resolve_plan
    from solver.simulator import simulate_campaign  # heavy import only when running

    out = Path(args.out)
    try:
        plan = resolve_plan(args.plan)
        truth = read_truth(args.truth) if args.truth else None
        if out.exists() and (not out.is_dir() or any(out.iterdir())) and not args.overwrite:
            raise CampaignError(f"{out}: exists and is not an empty directory "
                                "(use --overwrite to replace it)")
        if args.thermal and args.temperature is None:
            raise ValueError("--thermal needs --temperature (the IMU's start temperature)")
        tt = None
        extra: dict = {}
        if args.thermal:
            import numpy as np

            from solver.model import HUMAN_LABEL, HUMAN_UNIT, PARAM_NAMES
            from solver.sim_truth import typical_thermal_truth
            from solver.thermal import ThermalOptions, unit_label

            tt = typical_thermal_truth(np.random.default_rng([args.seed, 14]), args.thermal)
            extra[THERMAL_TRUTH_FILE] = {
                "reference_temp_c": tt.reference_c, "order": args.thermal,
                "coefficients": {f"k{p}": {n: {"value": float(tt.coefficients[p - 1, i]
                                                              / HUMAN_UNIT[i]),
                                               "unit": unit_label(i, p)}
                                           for i, n in enumerate(PARAM_NAMES)}
                                 for p in range(1, args.thermal + 1)},
                "note": f"human units ({', '.join(sorted(set(HUMAN_LABEL)))} per degC^p); "
                        "truth.json is the calibration at reference_temp_c"}
        t0 = time.perf_counter()
        sim = simulate_campaign(plan=plan, seed=args.seed, rate_hz=args.rate,
                                sample_kind=args.sample_kind, noise=NOISE_CHOICES[args.noise],
                                truth=truth,
                                temperature_c=args.temperature,
                                temperature_ramp_c_per_h=args.temperature_ramp,
                                thermal_truth=tt,
                                thermal=ThermalOptions(args.thermal, 25.0) if tt else None)
        t1 = time.perf_counter()
        write_campaign(out, sim.campaign,
                       extra_files={TRUTH_FILE: sim.truth.to_dict(), **extra},
                       overwrite=args.overwrite, binary=args.binary)
    except (ValueError, OSError) as err:  # CampaignError is a ValueError
        return _fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    camp = sim.campaign
    seconds = sum(ds.duration for ds in camp.datasets)
    print(f"wrote {out}: {len(camp.datasets)} datasets ({seconds:.0f} s of {camp.sample_kind} "
          f"samples at {camp.sample_rate_hz:g} Hz) over plates {sorted(camp.plates)}, "
          f"plan {plan.name}, seed {args.seed}, noise {args.noise}; truth in {TRUTH_FILE}"
          f"{'; .npy copies' if args.binary else ''} "
          f"[simulated {t1 - t0:.1f} s, written {time.perf_counter() - t1:.1f} s]",
          file=sys.stderr)
    return 0
