"""Kernel scaling: rovers x threads on the built-in environment.

    .venv/bin/python bench/scaling.py [--sols 10] [--rovers 10,100,1000,10000]

Prints, for 1 and 2 threads, rover-steps/s, wall time and peak RSS per swarm size, and the
speed-up of 2 threads over 1. Wall time excludes the environment build and JIT (done first).
"""

from __future__ import annotations

import argparse
import resource

import numba

from sim_core import from_dict
from sim_core.environment.build import build_environment
from sim_core.montecarlo import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sols", type=float, default=10.0, help="fixed lifetime per rover [sol]")
    ap.add_argument("--rovers", default="10,100,1000,10000")
    args = ap.parse_args()
    sizes = [int(x) for x in args.rovers.split(",")]
    env = build_environment(from_dict({}).environment)
    simulate(from_dict({"mission": {"n_rovers": 2, "duration_sols": 0.01}}), environment=env)  # JIT
    threads = sorted({1, numba.config.NUMBA_NUM_THREADS})
    print(f"{'rovers':>8} {'threads':>7} {'rover-steps':>12} {'wall [s]':>9} {'M steps/s':>10} {'speed-up':>8}")
    for n in sizes:
        base = None
        for th in threads:
            numba.set_num_threads(th)
            p = from_dict({"mission": {"n_rovers": n, "lifetime": {"mean_sols": args.sols}}})
            r = simulate(p, environment=env)
            rate = r.rover_steps / r.wall_time_s
            base = base or rate
            print(f"{n:>8} {th:>7} {r.rover_steps:>12.3e} {r.wall_time_s:>9.2f} {rate / 1e6:>10.2f} {rate / base:>8.2f}")
    print(f"peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
