"""``benchd capture URL --out FILE --seconds S``: record what a device sends.

Serial and simulated serial devices: the raw bytes, exactly as received (replay with
``replay://FILE?format=...``).  CAN devices: the CAN frames as a python-can log, .asc or .blf
by the file's extension.  The file is written to a temporary name beside FILE and renamed
when complete, so FILE is either absent or whole.  One JSON line with the driver's status
(counters included) goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import can

from drivers.base import DriverError
from drivers.replay import CAN_LOG_SUFFIXES


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("url", help="device URL, e.g. serial:///dev/ttyUSB0?format=kvh1750 or "
                   "can://socketcan/can0 or sim://?speed=1")
    p.add_argument("--out", required=True, type=Path,
                   help="output file: raw bytes (serial) or .asc/.blf (CAN)")
    p.add_argument("--seconds", required=True, type=float, help="capture duration (wall clock)")


def _tmp_name(out: Path) -> Path:
    # Keep the suffix: python-can picks the log format from it.
    return out.with_name(f".{out.stem}.{os.getpid()}.tmp{out.suffix}")


def capture(url: str, out: Path, seconds: float, **open_kw: Any) -> dict[str, Any]:
    """Record ``seconds`` of a device to ``out`` atomically; returns the driver status."""
    from drivers.can_driver import CanDriver
    from drivers.registry import open_driver
    from drivers.serial_driver import SerialDriver

    if not seconds > 0:
        raise ValueError(f"--seconds must be > 0, got {seconds}")
    if not out.parent.is_dir():
        raise ValueError(f"--out {out}: directory {out.parent} does not exist")
    is_can_log = out.suffix.lower() in CAN_LOG_SUFFIXES
    drv = open_driver(url, **open_kw)
    tmp = _tmp_name(out)
    try:
        if isinstance(drv, CanDriver):
            if not is_can_log:
                raise ValueError(
                    f"--out {out}: a CAN capture is written as {' or '.join(CAN_LOG_SUFFIXES)}"
                )
            writer = can.Logger(str(tmp))
            drv.add_message_sink(lambda _t, msgs: [writer.on_message_received(m) for m in msgs])
            closer = writer.stop
        elif isinstance(drv, SerialDriver):
            if is_can_log:
                raise ValueError(f"--out {out}: {out.suffix} is a CAN log; {url} sends raw bytes")
            fh = open(tmp, "wb")  # noqa: SIM115 - closed by closer below
            drv.add_raw_sink(lambda _t, data: fh.write(data))
            closer = fh.close
        else:
            raise ValueError(f"{url}: capture needs a serial, CAN or sim device, not a replay")
        try:
            end = time.monotonic() + seconds
            while (left := end - time.monotonic()) > 0:
                drv.read(timeout=min(0.1, left))
        finally:
            status = drv.status()
            drv.close()
            closer()
        os.replace(tmp, out)
    except BaseException:
        if tmp.exists():
            tmp.unlink()
        drv.close()
        raise
    return status


def run(args: argparse.Namespace) -> int:
    try:
        status = capture(args.url, args.out, args.seconds)
    except (ValueError, DriverError) as err:
        print(f"benchd capture: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"capture": str(args.out), **status}))
    return 0
