"""Phases of ``tumbleweed simulate`` (default run unless ``--set``), timed in one process as the CLI runs them.

    python bench/phases.py                       # this tree, 3 repeats of the whole chain
    python bench/phases.py --compare /path/tree  # also another checkout (e.g. a git worktree of an
                                                 # older commit), alternating runs on the same machine
    python bench/phases.py --set mission.n_rovers=1000

Each repeat is a fresh process (start-up is one of the phases): load = terrain and climate
(``build_environment``), warm = the CLI's warm-up of the kernel and the metrics code (loads when
numba's cache holds them), kernel = ``simulate``, tracks = trajectories.nc + tracks.geojson,
metrics = the mission metrics (per-rover partials and the final summaries, network included),
products = maps, stats.json and plots. Peak memory is the process's maximum resident set size.
Wall times and, in brackets, the CPU time of the process (user + system; on a loaded machine it
varies less than the wall time).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

PHASES = ("load", "warm", "kernel", "tracks", "metrics", "products")


def _child(out_dir: str, sets: list[str]) -> dict:
    import resource
    import time

    def clock():
        return time.perf_counter(), time.process_time()

    res: dict = {}
    t0 = clock()

    def done(name, start):
        now = clock()
        res[name] = (now[0] - start[0], now[1] - start[1])
        return now

    from sim_core import cli
    from sim_core.environment.build import build_environment
    from sim_core.montecarlo import simulate
    from sim_core.params import load_params
    from sim_core.products import SUMMARY_PRODUCTS, TRACK_PRODUCTS, save_map_products, save_summary_products, \
        save_track_products

    p = load_params(None, sets)
    t = clock()
    res["imports"] = (t[0] - t0[0], t[1] - t0[1])
    env = build_environment(p.environment, p.rover.radius_m)
    env[1].checksum()  # provenance: part of loading
    t = done("load", t)
    cli._warm_kernel(p, env)
    if hasattr(cli, "_warm_metrics"):  # a tree compared with --compare may predate it
        cli._warm_metrics(p, env)
    t = done("warm", t)
    result = simulate(p, environment=env)
    t = done("kernel", t)
    save_track_products(result, out_dir, env[0])
    t = done("tracks", t)
    from sim_core.metrics.mission import metrics_partial, mission_metrics

    import inspect

    import numba

    # as sim_core.products.save_products (the CLI): the families on the kernel's threads, where the
    # tree has them (an older tree compared with --compare computes them one after the other)
    if "threads" in inspect.signature(metrics_partial).parameters:
        from sim_core.metrics.mission import metrics_with_partial

        metrics, partial = metrics_with_partial(result, env[1], threads=numba.get_num_threads())
    else:
        partial = metrics_partial(result, env[1])
        metrics = mission_metrics(result, env[1], partial=partial)
    t = done("metrics", t)
    save_map_products(result, out_dir, env[0], partial.get("coverage"))
    save_summary_products(result, out_dir, env[1], metrics, terrain=env[0],
                          products=tuple(k for k in SUMMARY_PRODUCTS if k not in TRACK_PRODUCTS))
    done("products", t)
    res["metrics_families_s"] = metrics.get("timing_s", {})
    res["peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    res["rover_steps"] = float(result.rover_steps)
    res["checksum"] = env[1].checksum()
    return res


def _run(tree: str, sets: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "PYTHONPATH": tree}
        code = ("import json, sys; sys.path.insert(0, %r); sys.path.insert(0, %r); import phases; "
                "print('@@' + json.dumps(phases._child(%r, %r)))" % (tree, str(Path(__file__).parent), d, sets))
        out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tree, capture_output=True, text=True)
        if out.returncode:
            raise SystemExit(out.stderr[-3000:])
        return json.loads(next(ln for ln in out.stdout.splitlines() if ln.startswith("@@"))[2:])


def _table(label: str, runs: list[dict]) -> str:
    rows = [f"{label}: {len(runs)} runs, median wall s [CPU s], min-max wall"]
    for k in PHASES:
        w = [r[k][0] for r in runs]
        c = [r[k][1] for r in runs]
        rows.append(f"  {k:<9}{statistics.median(w):7.2f} [{statistics.median(c):5.2f}]   {min(w):.2f}-{max(w):.2f}")
    fam = {f: statistics.median([r["metrics_families_s"].get(f, 0.0) for r in runs]) for f in runs[0]["metrics_families_s"]}
    rows.append("  metrics by family (median s): " + ", ".join(f"{k} {v:.2f}" for k, v in fam.items()))
    rows.append(f"  peak RSS {max(r['peak_rss_mib'] for r in runs):.0f} MiB; imports {statistics.median([r['imports'][0] for r in runs]):.2f} s; "
                f"{runs[0]['rover_steps']:.3g} rover-steps; climate checksum {runs[0]['checksum'][:16]}")
    return "\n".join(rows)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--compare", metavar="TREE", help="another checkout to time alternately with this one")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args(argv)
    here = str(Path(__file__).resolve().parents[1])
    trees = [("this tree", here)] + ([("compare " + args.compare, args.compare)] if args.compare else [])
    for _label, tree in trees:  # one run each first: numba caches, the climate cache, the page cache
        _run(tree, args.set)
    runs: dict[str, list] = {label: [] for label, _ in trees}
    for _ in range(args.repeat):
        for label, tree in trees:
            runs[label].append(_run(tree, args.set))
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}, "
          f"{os.cpu_count()} CPUs")
    for label, _ in trees:
        print(_table(label, runs[label]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
