"""`benchd compare`: each parameter's change between two results of one IMU.

    benchd compare A.json B.json [--since LABEL] [--until LABEL] [--json FILE]

A is the earlier result.  Each parameter's change is judged against the joint σ
sqrt(σ_A² + σ_B²); changes beyond 3σ are flagged in words ("gyro x scale moved +12 ppm
(5σ) since 2026-03-02"); parameters either result does not determine say so, with no
number.  The labels default to the results' dates (their file's modification day, UTC).
``--json`` also writes the comparison (atomically).  Exit 0 when compared, 2 with a one-line
error naming the file or field.
"""

from __future__ import annotations

import argparse
import datetime as dt
import sys
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("a", metavar="A.json", help="the earlier result file")
    p.add_argument("b", metavar="B.json", help="the later result file")
    p.add_argument("--since", default=None, metavar="LABEL", help="label of A (its date)")
    p.add_argument("--until", default=None, metavar="LABEL", help="label of B (its date)")
    p.add_argument("--json", default=None, metavar="FILE", help="also write the comparison")


def _day(path: Path) -> str:
    return dt.datetime.fromtimestamp(path.stat().st_mtime, dt.UTC).date().isoformat()


def run(args: argparse.Namespace) -> int:
    from solver.compare import compare_results, format_comparison
    from solver.io.export import ExportError, load_result_doc
    from solver.io.files import json_bytes, write_bytes_atomic

    try:
        a, b = load_result_doc(args.a), load_result_doc(args.b)
        c = compare_results(a, b, args.since or _day(Path(args.a)),
                            args.until or _day(Path(args.b)))
        if args.json:
            out = Path(args.json)
            if not out.parent.is_dir():
                raise ExportError(f"--json {out}: directory {out.parent} does not exist")
            write_bytes_atomic(out, json_bytes(c.to_dict()))
    except (ExportError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        print(f"benchd compare: error: {text}", file=sys.stderr)
        return 2
    sys.stdout.write(format_comparison(c))
    return 0
