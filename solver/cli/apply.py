"""`benchd apply`: a calibration applied to raw samples, with exactly the solver's model.

    benchd apply CAL CAMPAIGN_DIR|CSV --out DIR [--kind rate|increment] [--rate HZ]
                 [--overwrite]

CAL: a result file, a ``benchd export --format json`` file or a bare CAL object.  A campaign
directory gives a campaign directory DIR (compensated datasets, nominal initial calibration,
``applied.json`` saying what was applied); a dataset CSV gives DIR/<its name>.  The kind and
rate of a CSV come from its time column unless given.  Written atomically; exit 2 with a
one-line error naming the file or field (nothing written).
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("calibration", metavar="CAL", help="result, export (json) or CAL file")
    p.add_argument("input", metavar="CAMPAIGN_DIR|CSV", help="raw samples")
    p.add_argument("--out", required=True, metavar="DIR", help="directory to write")
    p.add_argument("--kind", dest="sample_kind", choices=("rate", "increment"), default=None,
                   help="sample kind of a CSV (default: from its first t)")
    p.add_argument("--rate", type=float, default=None, metavar="HZ",
                   help="sample rate of a CSV (default: from its time column)")
    p.add_argument("--overwrite", action="store_true", help="replace what DIR holds")


def run(args: argparse.Namespace) -> int:
    from solver.io.export import ExportError, apply_files

    if args.rate is not None and not args.rate > 0:
        print(f"benchd apply: error: --rate {args.rate}: must be > 0", file=sys.stderr)
        return 2
    try:
        path = apply_files(args.calibration, args.input, args.out, args.sample_kind, args.rate,
                           args.overwrite)
    except (ExportError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"benchd apply: error: {text}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
