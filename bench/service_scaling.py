"""Scaling through the service: 10, 100, 1 000, 10 000 rovers on 1 and 2 worker processes.

    .venv/bin/python bench/service_scaling.py [--sols 5] [--rovers 10,100,1000,10000] [--workers 1,2] [--repeat 2]

Starts `tumbleweed serve --workers N` once per worker count (real uvicorn, Celery prefork pool,
Redis; see bench/service.py), posts each swarm size `--repeat` times (new seeds) with mission
metrics off and prints a table of POST -> succeeded wall time (median), rover-steps/s and the
speed-up of 2 workers over 1, beside the in-process kernel on all threads.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from pathlib import Path

# bench/service.py by path: the name "service" is the service package
_spec = importlib.util.spec_from_file_location("bench_service", Path(__file__).with_name("service.py"))
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
run_many = _bench.run_many


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sols", type=float, default=5.0, help="fixed lifetime per rover [sol]")
    ap.add_argument("--rovers", default="10,100,1000,10000")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    sizes = [int(x) for x in args.rovers.split(",")]
    seed = int(time.time())
    plist = [{"mission": {"n_rovers": n, "lifetime": {"mean_sols": args.sols}}, "metrics": {"enabled": False},
              "seed": seed + 1000 * i} for i, n in enumerate(sizes)]

    import numba

    from sim_core import from_dict
    from sim_core.montecarlo import simulate

    simulate(from_dict(plist[0]))  # compile / load the cached kernel
    kernel = [min(simulate(from_dict(p)).wall_time_s for _ in range(args.repeat)) for p in plist]
    workers = [int(x) for x in args.workers.split(",")]
    walls = {w: [statistics.median(x for x, _ in runs) for runs in run_many(w, plist, args.repeat)] for w in workers}
    steps = [simulate(from_dict(dict(p, seed=p["seed"]))).rover_steps for p in plist]
    head = f"{'rovers':>7} {'rover-steps':>12} {'kernel ' + str(numba.get_num_threads()) + ' thr [s]':>16}"
    for w in workers:
        head += f" {f'{w} worker(s) [s]':>15} {'M steps/s':>10}"
    if len(workers) > 1:
        head += f" {'speed-up':>9}"
    print(f"{args.sols:g} sols per rover, metrics off; medians of {args.repeat} runs")
    print(head)
    for i, n in enumerate(sizes):
        line = f"{n:>7} {steps[i]:>12.3e} {kernel[i]:>16.2f}"
        for w in workers:
            line += f" {walls[w][i]:>15.2f} {steps[i] / walls[w][i] / 1e6:>10.2f}"
        if len(workers) > 1:
            line += f" {walls[workers[0]][i] / walls[workers[-1]][i]:>8.2f}x"
        print(line)


if __name__ == "__main__":
    main()
