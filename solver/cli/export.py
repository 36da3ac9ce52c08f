"""`benchd export`: a result's compensation as navigation software uses it.

    benchd export RESULT.json --format json|csv|yaml|kalibr --out FILE [--noise REPORT]

json/csv/yaml: the ``benchd-compensation/1`` terms (matrices, biases, quadratic and lever-arm
terms, SI units, 1σ) with the equation that applies them and its sign conventions
(docs/formats.md).  kalibr: a Kalibr-style imu.yaml of the noise (all four terms from a
``benchd noise`` report given with --noise, else the white noise the solve used).
Exit 0 when written, 2 with a one-line error naming the file or field (nothing written).
"""

from __future__ import annotations

import argparse
import sys

from solver.io.export import FORMATS


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("result", metavar="RESULT", help="result file of `benchd solve`")
    p.add_argument("--format", required=True, choices=FORMATS, help="what to write")
    p.add_argument("--out", required=True, metavar="FILE", help="file to write")
    p.add_argument("--noise", default=None, metavar="REPORT",
                   help="benchd-noise/1 report for --format kalibr (random walks too)")


def run(args: argparse.Namespace) -> int:
    from solver.io.export import ExportError, export_file

    try:
        path = export_file(args.result, args.format, args.out, args.noise)
    except (ExportError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"benchd export: error: {text}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({args.format})")
    return 0
