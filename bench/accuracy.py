"""The paper's sample run at dt = 1 s (the paper's scheme) against the default integrator and step.

    .venv/bin/python bench/accuracy.py [--rovers 100] [--sols 80]

Runs the Table-9 swarm twice on the built-in environment — `euler` at dt = 1 s, then the
default (`semi_implicit`, dt = 20 s) — and prints wall time, throughput, peak RSS and the
relative differences of the Table-10 statistics and of the swarm coverage.
"""

from __future__ import annotations

import argparse
import resource

from sim_core import from_dict
from sim_core.environment.build import build_environment
from sim_core.metrics.coverage import coverage_metrics
from sim_core.metrics.stats import swarm_statistics
from sim_core.montecarlo import simulate

KEYS = ("distance_km", "lifetime_sols", "mean_speed_elapsed_ms", "mean_speed_moving_ms", "max_speed_ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rovers", type=int, default=100)
    ap.add_argument("--sols", type=float, default=80.0)
    args = ap.parse_args()
    mission = {"n_rovers": args.rovers, "lifetime": {"mean_sols": args.sols}}
    env = build_environment(from_dict({}).environment)
    simulate(from_dict({"mission": {"n_rovers": 2, "duration_sols": 0.01}}), environment=env)  # JIT
    runs = {}
    for label, num in (("euler dt=1 s", {"integrator": "euler", "dt_s": 1.0}), ("default", {})):
        p = from_dict({"mission": mission, "numerics": num})
        r = simulate(p, environment=env)
        cov = coverage_metrics(r, p.metrics.coverage)
        runs[label] = (r, swarm_statistics(r), cov)
        print(f"{label:14s} integrator {p.numerics.integrator:13s} dt {p.numerics.dt_s:5g} s: "
              f"{r.rover_steps:.3e} rover-steps, wall {r.wall_time_s:6.2f} s, "
              f"{r.rover_steps / r.wall_time_s / 1e6:6.2f} M rover-steps/s")
    (_, a, ca), (_, b, cb) = runs["euler dt=1 s"], runs["default"]
    print(f"\n{'statistic':28s} {'dt=1 s':>12} {'default':>12} {'rel. diff':>10}")
    for k in KEYS:
        for agg in ("avg", "max"):
            x, y = a[k][agg], b[k][agg]
            print(f"{k + ' ' + agg:28s} {x:12.4f} {y:12.4f} {(y - x) / x if x else 0.0:10.2%}")
    x, y = ca["global_fraction"], cb["global_fraction"]
    print(f"{'coverage global_fraction':28s} {x:12.6f} {y:12.6f} {(y - x) / x:10.2%}")
    print(f"peak RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")


if __name__ == "__main__":
    main()
