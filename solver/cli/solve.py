"""`benchd solve`: solve a campaign directory, print the table, write the result file.

    benchd solve DIR --out FILE [--mode gauss-newton|paper] [--velocity-only]
                 [--noise measured|declared] [--keep-outliers] [--gravity-sigma-mgal X]
                 [--jobs N] [--quiet]

The datasets are read one at a time per pass (solver.io.stream; after the first, checked
read a dataset is kept as a plain .npy in a temporary directory removed at the end), so the
command's memory is that of one dataset whatever the campaign's size; ``--jobs N`` visits
them in N worker processes (solver.io.workers), with results identical to ``--jobs 1``.
campaign.json and every dataset file are read once: the result's ``inputs`` digests are
the sha256 of the bytes the first, checked read parsed.

Progress goes to stderr (one updating line on a terminal, throttled lines otherwise), the
verdict, its reasons and the table to stdout.  Exit 0 when the solve completed with the
verdict "ok", 3 when it completed with another verdict ("suspect", "not determined"; the
result file is still written), 2 with a one-line error naming the file/field on bad input;
the result file is written atomically, so it never exists half-written.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from functools import partial
from pathlib import Path
from typing import TextIO

from solver.io.campaign_directory import open_directory
from solver.io.fields import CampaignError
from solver.io.stream import StreamedDatasets, first_read
from solver.io.workers import ProcessPool


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("directory", metavar="DIR", help="campaign directory (campaign.json)")
    p.add_argument("--out", required=True, metavar="FILE", help="result file to write (JSON)")
    p.add_argument("--mode", choices=("gauss-newton", "paper"), default="gauss-newton",
                   help="Gauss-Newton relinearization (default) or the paper's 1%% x 600 runs")
    p.add_argument("--velocity-only", action="store_true",
                   help="velocities only (DCM weight 0: plate attitude not trusted): the end "
                        "velocity and the velocity at both rests")
    p.add_argument("--noise", choices=("measured", "declared"), default="measured",
                   help="weights from the noise measured in the rest windows (default) or "
                        "from campaign.json's declared noise model")
    p.add_argument("--keep-outliers", action="store_true",
                   help="report datasets that fail the outlier test but keep them in the solve")
    p.add_argument("--gravity-sigma-mgal", type=float, default=5.0, metavar="X",
                   help="1 sigma assumed for normal gravity when the site has no surveyed "
                        "gravity (default 5 mGal)")
    p.add_argument("--max-temperature-span", type=float, default=None, metavar="DEG_C",
                   help="warn when the datasets' temperatures span more (default 2)")
    p.add_argument("--jobs", type=_jobs, default=1, metavar="N",
                   help="datasets in N parallel worker processes (default 1)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _jobs(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {n}")
    return n


class ProgressLine:
    """Progress on stderr: a single updating line on a terminal, else a line at most every
    ``interval`` seconds (and whenever the iteration changes)."""

    def __init__(self, stream: TextIO = sys.stderr, interval: float = 1.0) -> None:
        self.stream = stream
        self.tty = stream.isatty()
        self.interval = interval
        self.last_t = -float("inf")
        self.last_head = ""
        self.width = 0

    def __call__(self, fraction: float, message: str) -> None:
        text = f"[{100.0 * fraction:5.1f}%] {message}"
        if self.tty:
            pad = max(self.width - len(text), 0)
            self.stream.write("\r" + text + " " * pad)
            self.width = len(text)
            self.stream.flush()
            return
        head = message.split(":", 1)[0]
        now = time.monotonic()
        if head != self.last_head or now - self.last_t >= self.interval or fraction >= 1.0:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last_t, self.last_head = now, head

    def done(self) -> None:
        if self.tty and self.width:
            self.stream.write("\n")
            self.stream.flush()


def _fail(msg: str) -> int:
    print(f"benchd solve: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from solver.estimator import SolveOptions, solve
    from solver.io.result import write_result
    from solver.io.tables import format_table

    out = Path(args.out)
    if not out.parent.is_dir():
        return _fail(f"--out {out}: directory {out.parent} does not exist")
    if out.is_dir():
        return _fail(f"--out {out}: is a directory, expected a result file name")
    progress = None if args.quiet else ProgressLine()
    try:
        with tempfile.TemporaryDirectory(prefix="benchd-solve-") as spill:
            directory = open_directory(args.directory)  # campaign.json, read once
            header = directory.header
            datasets = StreamedDatasets(directory.root, directory.entries, header.sample_kind,
                                        header.sample_rate_hz, spill_dir=spill)
            campaign = header.campaign(datasets)
            options = SolveOptions(mode=args.mode, velocity_only=args.velocity_only,
                                   noise=args.noise, keep_outliers=args.keep_outliers,
                                   assumed_gravity_sigma_mgal=args.gravity_sigma_mgal,
                                   **({} if args.max_temperature_span is None else
                                      {"max_temperature_span_c": args.max_temperature_span}))
            t0 = time.perf_counter()
            # Every file read, checked and hashed once, in worker processes that end before
            # the solve: its processes then read the plain .npy spills only (solver.io.workers).
            with ProcessPool(campaign, args.jobs) as reader:
                inputs = directory.inputs(list(reader.map_calls(
                    partial(first_read, datasets), range(len(datasets)))))
            pool = ProcessPool(campaign, args.jobs) if args.jobs > 1 else None
            try:
                result = solve(campaign, options, progress=progress, pool=pool)
            finally:
                if pool is not None:
                    pool.close()
                if progress is not None:
                    progress.done()
            elapsed = time.perf_counter() - t0
            write_result(out, result.with_inputs(inputs))
    except (CampaignError, ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        return _fail(text)
    sys.stdout.write(format_table(result))
    sys.stdout.flush()
    print(f"solved {len(campaign.datasets)} datasets in {elapsed:.2f} s; result written to {out}",
          file=sys.stderr)
    if not result.converged:
        print(f"benchd solve: warning: {result.message}", file=sys.stderr)
    if result.verdict != "ok":
        print(f"benchd solve: verdict {result.verdict}: see the reasons above the table",
              file=sys.stderr)
        return 3
    return 0
