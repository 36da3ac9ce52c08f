"""`benchd decode FILE --format kvh1750|fogq [--gyro rate|delta] [--rate HZ]`.

Decodes a raw byte capture to JSON lines, one object per sample
``{"seq", "t", "gyro", "accel", "temperature", "status"}`` (SI units; ``t`` is device time
from the unwrapped counter and ``--rate``; duplicates are dropped), then one line
``{"counters": {...}}`` with the driver counters.  Non-finite floats are written as null so
every line is strict JSON.  Exit 2 when the file cannot be read or the options are bad.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from typing import TextIO

import numpy as np

from drivers.codecs import FORMATS, make_codec
from drivers.frames import DriverCounters, SequenceTracker, account

DEFAULT_RATE_HZ = {"kvh1750": 1000.0, "fogq": 2000.0}
CHUNK = 1 << 20


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", metavar="FILE", help="raw capture (bytes as received from the IMU)")
    p.add_argument("--format", required=True, choices=sorted(FORMATS), help="frame format")
    p.add_argument(
        "--gyro",
        choices=("rate", "delta"),
        default=None,
        help="kvh1750 only: the unit's =ROTFMT setting (default rate)",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="configured sample rate for device time (default 1000 kvh1750, 2000 fogq)",
    )


def _num(x: float) -> str:
    return repr(x) if math.isfinite(x) else "null"


def _write_samples(rows: np.ndarray, out: TextIO) -> None:
    seq = rows["seq"].tolist()
    t = rows["t_device"].tolist()
    g = rows["gyro"].tolist()
    a = rows["accel"].tolist()
    temp = rows["temperature"].tolist()
    st = rows["status"].tolist()
    lines = [
        f'{{"seq": {seq[i]}, "t": {_num(t[i])}, '
        f'"gyro": [{_num(g[i][0])}, {_num(g[i][1])}, {_num(g[i][2])}], '
        f'"accel": [{_num(a[i][0])}, {_num(a[i][1])}, {_num(a[i][2])}], '
        f'"temperature": {_num(temp[i])}, "status": {st[i]}}}\n'
        for i in range(len(seq))
    ]
    out.write("".join(lines))


def _error(msg: str) -> int:
    print(f"benchd decode: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    fmt = args.format
    opts: dict[str, object] = {}
    if args.gyro is not None:
        if fmt != "kvh1750":
            return _error(f"--gyro applies to kvh1750 only (format {fmt} is always increments)")
        opts["gyro"] = args.gyro
    rate = DEFAULT_RATE_HZ[fmt] if args.rate is None else args.rate
    if not (math.isfinite(rate) and rate > 0):
        return _error(f"--rate must be a positive number of Hz, got {args.rate}")
    codec = make_codec(fmt, **opts)
    tracker = SequenceTracker(codec.counter_bits, rate)
    counters = DriverCounters()
    out = sys.stdout
    try:
        f = open(args.file, "rb")  # closed by the `with` below
    except OSError as e:
        return _error(f"cannot read {args.file}: {e.strerror or e}")
    try:
        with f:
            while True:
                try:
                    data = f.read(CHUNK)
                except OSError as e:
                    return _error(f"cannot read {args.file}: {e.strerror or e}")
                rows = codec.feed(data) if data else codec.flush()
                _write_samples(account(rows, tracker, counters), out)
                if not data:
                    break
        counters.add_codec(codec.counters)
        out.write(json.dumps({"counters": counters.as_dict()}) + "\n")
        out.flush()
    except BrokenPipeError:
        # Reader went away (e.g. `| head`): stop quietly, and keep Python from complaining
        # again when it flushes stdout at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, out.fileno())
        return 0
    return 0
