"""`benchd noise`: Allan deviation and noise terms of a static record.

    benchd noise FILE.csv|DATASET_DIR [--rate HZ] [--dataset NAME] --out report.json
                 [--yaml imu.yaml] [--quiet]

Writes the ``benchd-noise/1`` report (``--out``) and a Kalibr imu.yaml (``--yaml``, default
the report's name with ``.yaml``), prints a summary table; progress on stderr.  Exit 0 when
written (unresolved terms are warnings in the report and on stderr), 2 with a one-line error
naming the file/line/field on bad input; nothing is written then.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from solver.io.campaign import CampaignError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", metavar="FILE.csv|DATASET_DIR",
                   help="dataset CSV (t,gx,gy,gz,ax,ay,az[,temp_c]) or campaign directory")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="sample rate (default: from the time column or campaign.json)")
    p.add_argument("--dataset", default=None, metavar="NAME",
                   help="dataset file of a campaign directory with several datasets")
    p.add_argument("--out", required=True, metavar="FILE", help="report file to write (JSON)")
    p.add_argument("--yaml", default=None, metavar="FILE",
                   help="Kalibr imu.yaml to write (default: the report name with .yaml)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _fail(msg: str) -> int:
    print(f"benchd noise: error: {msg}", file=sys.stderr)
    return 2


def _fmt(v: float | None) -> str:
    return "   unresolved" if v is None else f"{v:13.5g}"


def summary(doc: dict) -> str:
    rows = [("gyro", k) for k in doc["gyro"]] + [("accel", k) for k in doc["accel"]]
    out = [f"{'term':46s} {'x':>13s} {'y':>13s} {'z':>13s}"]
    for s, k in rows:
        out.append(f"{s + ' ' + k:46s} " + " ".join(_fmt(v) for v in doc[s][k]))
    return "\n".join(out) + "\n"


def run(args: argparse.Namespace) -> int:
    from solver.io.noise_report import NoiseInputError, noise_report, write_noise_report

    out = Path(args.out)
    if not out.parent.is_dir():
        return _fail(f"--out {out}: directory {out.parent} does not exist")
    if out.is_dir():
        return _fail(f"--out {out}: is a directory, expected a report file name")
    if args.rate is not None and not args.rate > 0:
        return _fail(f"--rate {args.rate}: must be > 0")
    last = [0.0]

    def progress(n: int) -> None:
        now = time.monotonic()
        if not args.quiet and now - last[0] >= 1.0:
            print(f"read {n} samples", file=sys.stderr)
            last[0] = now

    try:
        t0 = time.perf_counter()
        doc = noise_report(args.input, args.rate, args.dataset, progress)
        rep, yml = write_noise_report(out, doc, args.yaml)
    except (NoiseInputError, CampaignError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        return _fail(text)
    sys.stdout.write(summary(doc))
    for w in doc["warnings"]:
        print(f"benchd noise: warning: {w}", file=sys.stderr)
    print(f"{doc['n_samples']} samples ({doc['duration_s']:.6g} s) in "
          f"{time.perf_counter() - t0:.2f} s; report {rep}, Kalibr YAML {yml}", file=sys.stderr)
    return 0
