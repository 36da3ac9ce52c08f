"""Decode throughput of the frame codecs on one core (frames/s, median of 5 runs).

    .venv/bin/python bench/decode_bench.py [--frames N]

``decode_throughput(format)`` is importable (bench/driver_bench.py uses it).  Goal for
kvh1750: >= 1,000,000 frames/s.  "On one core" is measured with the decoding thread's CPU
time (``time.thread_time``), which other processes on a shared machine do not inflate;
``clock="wall"`` gives elapsed time instead (both are printed).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

if __package__ in (None, ""):  # run as a script from the repo root or bench/
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.codecs import FORMATS, make_codec  # noqa: E402

GOAL_KVH = 1_000_000.0


def make_stream(format: str, n_frames: int, corrupt_fraction: float = 0.0, seed: int = 0) -> bytes:
    """``n_frames`` encoded frames of plausible data; a fraction with one flipped bit."""
    codec = make_codec(format)
    rng = np.random.default_rng(seed)
    scale = (1e-3, 1e-3) if codec.sample_kind == "increment" else (0.5, 9.81)
    gyro = rng.normal(size=(n_frames, 3)) * scale[0]
    accel = rng.normal(size=(n_frames, 3)) * scale[1]
    data = bytearray(codec.encode(np.arange(n_frames), gyro, accel, 30.0))
    if corrupt_fraction > 0:
        F = codec.frame_size
        bad = rng.choice(n_frames, int(n_frames * corrupt_fraction), replace=False)
        for i in bad.tolist():
            data[i * F + int(rng.integers(4, F))] ^= 0x01  # keep the sync word intact
    return bytes(data)


def decode_throughput(
    format: str,
    n_frames: int = 200_000,
    repeats: int = 5,
    chunk_bytes: int | None = 1 << 20,
    corrupt_fraction: float = 0.0,
    clock: str = "cpu",
) -> float:
    """Median frames/s decoding ``n_frames`` frames fed in ``chunk_bytes`` pieces (None:
    one buffer), including CRC checks and conversion to SAMPLE_DTYPE rows.  ``clock``:
    "cpu" (this thread's CPU time) or "wall"."""
    if clock not in ("cpu", "wall"):
        raise ValueError(f"clock must be 'cpu' or 'wall', got {clock!r}")
    timer = time.thread_time if clock == "cpu" else time.perf_counter
    data = make_stream(format, n_frames, corrupt_fraction)
    step = len(data) if chunk_bytes is None else int(chunk_bytes)
    rates = []
    for _ in range(repeats):
        codec = make_codec(format)
        t0 = timer()
        n = 0
        for i in range(0, len(data), step):
            n += codec.feed(data[i : i + step]).size
        codec.flush()
        dt = timer() - t0
        expected = n_frames - int(n_frames * corrupt_fraction)
        if n != expected:
            raise RuntimeError(f"{format}: decoded {n} frames, expected {expected}")
        rates.append(n / dt)
    return statistics.median(rates)


def live_decode_share(
    format: str, rate_hz: float = 1000.0, frames_per_read: int = 10, seconds: float = 20.0
) -> float:
    """Share of one core the codec alone needs for live acquisition: ``rate_hz`` frames/s
    arriving in reads of ``frames_per_read`` frames (10 = a read every 10 ms at 1 kHz).
    Decodes ``seconds`` of device time as fast as possible and divides CPU time by it."""
    n = int(rate_hz * seconds)
    data = make_stream(format, n)
    step = make_codec(format).frame_size * frames_per_read
    codec = make_codec(format)
    t0 = time.thread_time()
    for i in range(0, len(data), step):
        codec.feed(data[i : i + step])
    return (time.thread_time() - t0) / seconds


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=200_000)
    args = p.parse_args(argv)
    ok = True
    for fmt in sorted(FORMATS):
        for label, kw in (
            ("1 MiB chunks", {"chunk_bytes": 1 << 20}),
            ("4 KiB chunks", {"chunk_bytes": 4096}),
            ("1 MiB, 1% corrupted", {"chunk_bytes": 1 << 20, "corrupt_fraction": 0.01}),
        ):
            r = decode_throughput(fmt, args.frames, **kw)
            w = decode_throughput(fmt, args.frames, clock="wall", **kw)
            print(f"{fmt:8s} {label:22s} {r:12,.0f} frames/s CPU   ({w:12,.0f} wall)")
            if fmt == "kvh1750" and label == "1 MiB chunks":
                ok = r >= GOAL_KVH
    print(f"kvh1750 goal >= {GOAL_KVH:,.0f} frames/s: {'met' if ok else 'NOT met'}")
    for fmt, rate in (("kvh1750", 1000.0), ("fogq", 2000.0)):
        for per_read in (1, 10):
            share = live_decode_share(fmt, rate, per_read)
            print(f"{fmt:8s} live {rate:.0f} Hz, {per_read:2d} frames/read: "
                  f"{100 * share:.2f} % of one core (codec only)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
