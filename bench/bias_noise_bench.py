"""Honest sigma with a bias random walk (issue 14 item 3): campaigns simulated with gyro and
accel bias random walks, solved with the walk modelled (noise model carries it) and with
white noise only; prints the z-scores (estimate - truth) / sigma over the seeds.

    .venv/bin/python bench/bias_noise_bench.py [--seeds 30] [--rate 25] [--gyro 4] [--accel 10]
        [--gm-gyro DEG_H --gm-accel UG --gm-tau S]

``--gyro`` deg/h/sqrt(h), ``--accel`` ug/sqrt(s).  The same setting is asserted (in bands)
by tests/test_bias_noise.py::test_random_walk_bias_gives_honest_sigma_only_when_modelled.
Also prints the weighted-solve CPU time per campaign (wall time under shared load is noisy).
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from solver.bias_noise import OFFSET_PER_B
from solver.campaign import TABLE1_NOISE
from solver.estimator import solve
from solver.model import PARAM_NAMES
from solver.sensor_errors import BiasInstability, BiasRandomWalk
from solver.simulator import simulate_campaign
from solver.units import DEG_PER_H, UG


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--rate", type=float, default=25.0)
    ap.add_argument("--gyro", type=float, default=4.0, help="deg/h/sqrt(h)")
    ap.add_argument("--accel", type=float, default=10.0, help="ug/sqrt(s)")
    ap.add_argument("--gm-gyro", type=float, default=0.0, metavar="DEG_H",
                    help="Gauss-Markov gyro bias sigma (deg/h), modelled as bias instability "
                    "B = sigma / 0.664 (the per-dataset offset of solver/bias_noise.py)")
    ap.add_argument("--gm-accel", type=float, default=0.0, metavar="UG")
    ap.add_argument("--gm-tau", type=float, default=1e4, metavar="S",
                    help="its correlation time (>> a dataset: an offset per dataset)")
    a = ap.parse_args()
    kg, ka = a.gyro * DEG_PER_H / 60.0, a.accel * UG
    rw = BiasRandomWalk(kg, ka) if kg or ka else None
    gm = (BiasInstability(a.gm_gyro * DEG_PER_H, a.gm_accel * UG, a.gm_tau)
          if a.gm_gyro or a.gm_accel else None)
    modelled = dataclasses.replace(
        TABLE1_NOISE, gyro_rate_random_walk=(kg,) * 3, accel_random_walk=(ka,) * 3,
        gyro_bias_instability=(a.gm_gyro * DEG_PER_H / OFFSET_PER_B,) * 3,
        accel_bias_instability=(a.gm_accel * UG / OFFSET_PER_B,) * 3)
    zs: dict[str, list[np.ndarray]] = {"modelled": [], "white only": []}
    cpu = []
    for seed in range(a.seeds):
        sc = simulate_campaign("standard", seed=seed, rate_hz=a.rate, bias_random_walk=rw,
                               bias_instability=gm, declared_noise=modelled)
        for label, c in (("modelled", sc.campaign),
                         ("white only", dataclasses.replace(sc.campaign, noise=TABLE1_NOISE))):
            t0 = time.process_time()
            r = solve(c)
            cpu.append(time.process_time() - t0)
            zs[label].append((r.calibration.vector - sc.truth.vector) / r.sigma)
    print(f"{a.seeds} campaigns, standard plan at {a.rate:g} Hz, Table-1 white noise, bias "
          f"random walk gyro {a.gyro:g} deg/h/sqrt(h), accel {a.accel:g} ug/sqrt(s), "
          f"Gauss-Markov bias gyro {a.gm_gyro:g} deg/h, accel {a.gm_accel:g} ug, "
          f"tau {a.gm_tau:g} s")
    for label, z in zs.items():
        Z = np.array(z)
        per = np.mean(Z**2, axis=0)
        worst = int(np.argmax(per))
        print(f"  {label:10s}: mean z^2 {np.mean(Z**2):.2f} over {Z.size} z's, max |z| "
              f"{np.max(np.abs(Z)):.2f}, worst parameter {PARAM_NAMES[worst]} mean z^2 "
              f"{per[worst]:.2f}")
    print(f"  solve CPU time per campaign: median {np.median(cpu):.2f} s")


if __name__ == "__main__":
    main()
