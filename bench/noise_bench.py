"""Noise-analysis benchmark: a 24 h static record at 2 kHz (172.8 M samples per axis, 6 axes)
through the streaming overlapping Allan accumulators, in bounded memory.

    .venv/bin/python bench/noise_bench.py [--hours 24] [--rate 2000] [--repeat 1]

Samples are generated chunk by chunk (white noise from a pool of pre-drawn chunks, scaled
and offset per chunk, so generation costs ~nothing and is left out of the timed part); the
gyro and accel accumulators run in two threads (numpy releases the GIL).  Prints the time,
the peak resident memory of the process, and the ARW/VRW recovered.  Goal: <= 60 s.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import threading
import time

import numpy as np

from solver.allan import AllanAccumulator
from solver.noise import analyse

CHUNK = 1 << 18
ARW = 1e-4  # rad/sqrt(s)
VRW = 1e-3  # m/s/sqrt(s)


def run_once(hours: float, rate: float, pool: list[np.ndarray]) -> tuple[float, float, dict]:
    n_total = int(round(hours * 3600.0 * rate))
    h = 1.0 / rate
    accs = [AllanAccumulator(rate, 3, np.zeros(3)), AllanAccumulator(rate, 3, np.zeros(3))]
    scale = [ARW / np.sqrt(h), VRW / np.sqrt(h)]
    offset = [np.array([1e-5, 2e-5, -6e-5])[:, None], np.array([0.0, 0.0, -9.8])[:, None]]
    elapsed = [0.0, 0.0]

    def work(k: int) -> None:
        t0 = time.perf_counter()
        done = 0
        i = 0
        while done < n_total:
            n = min(CHUNK, n_total - done)
            base = pool[(i + 3 * k) % len(pool)][:, :n]
            accs[k].update_axes_first(base * scale[k] + offset[k])
            done += n
            i += 1
        elapsed[k] = time.perf_counter() - t0

    t0 = time.perf_counter()
    c0 = time.process_time()
    threads = [threading.Thread(target=work, args=(k,)) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    doc = analyse(accs[0].result(), accs[1].result())
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return wall, cpu, doc


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, default=24.0)
    ap.add_argument("--rate", type=float, default=2000.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    pool = [rng.standard_normal((3, CHUNK)) for _ in range(7)]
    n = int(round(args.hours * 3600 * args.rate))
    walls, cpus = [], []
    doc: dict = {}
    load0 = os.getloadavg()[0]
    for _ in range(args.repeat):
        wall, cpu, doc = run_once(args.hours, args.rate, pool)
        walls.append(wall)
        cpus.append(cpu)
    load1 = os.getloadavg()[0]
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    data_gib = n * 6 * 8 / 2**30
    print(f"noise_bench: {args.hours:g} h at {args.rate:g} Hz = {n / 1e6:.1f} M samples per "
          f"axis x 6 axes ({data_gib:.1f} GiB as float64, never held)")
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    print(f"  overlapping Allan (octave taus, {len(doc['allan']['tau_s'])} taus) + fit, 2 "
          f"threads: wall median {wall:.1f} s over {len(walls)} run(s) (goal <= 60 s)"
          f"{'' if wall <= 60 else '  GOAL MISSED'}; CPU {cpu:.1f} s (all threads)")
    print(f"  machine load average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores "
          "(wall time on a shared machine; CPU time is what the work costs)")
    print(f"  peak resident memory {peak_mib:.0f} MiB (includes the {len(pool)}-chunk sample "
          f"pool, {len(pool) * 3 * CHUNK * 8 / 2**20:.0f} MiB)")
    print(f"  ARW recovered {doc['gyro']['arw_deg_per_sqrt_h'][0]:.5f} deg/sqrt(h) "
          f"(true {ARW / (np.pi / 180 / 60):.5f}); VRW "
          f"{doc['accel']['vrw_m_per_s_per_sqrt_h'][0]:.5f} m/s/sqrt(h) (true {VRW * 60:.5f})")


if __name__ == "__main__":
    main()
