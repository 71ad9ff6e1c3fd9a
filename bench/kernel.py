"""Kernel throughput on the built-in environment.

    .venv/bin/python bench/kernel.py                       # default run (Table 9, default integrator/step)
    .venv/bin/python bench/kernel.py --dt 1 --integrator euler   # the paper's scheme at 1 s
    .venv/bin/python bench/kernel.py --rovers 1000 --sols 10
    .venv/bin/python bench/kernel.py --compare HEAD~1 --repeat 5     # side by side with another revision
    .venv/bin/python bench/kernel.py --compare HEAD~1 --instructions # + instructions per rover-step

``--compare REV`` checks REV out with ``git worktree`` under /tmp, then runs both trees in fresh
processes, interleaved (order alternating each repeat), for the default run and for
``--dt 1 --integrator euler``; it prints median and spread of rover-steps/s and each tree's peak
RSS. Wall-clock numbers on a shared machine are noisy; ``--instructions`` adds the user-mode
instructions per rover-step (``perf stat -e instructions:u``, one thread, a smaller run: the count of
a process with three timed runs minus that of one with one run, over two runs' rover-steps), which
repeat to about 0.1 % whatever the load. (``--callgrind`` does the same under valgrind, toggling
collection around the kernel call; on this machine it did not finish in 5 min for a 4-rover run.)

Prints rover-steps/s, wall time (excluding the one-off JIT compile, which is measured
separately), peak resident memory and the speed-up over the paper's figure (100 rovers x
80 sols at dt = 1 s in ~20 h on one laptop core: 7.1e8 rover-steps / 72000 s ~ 9.9e3 steps/s).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba

from sim_core import from_dict
from sim_core.environment.build import build_environment
from sim_core.metrics.stats import format_table10, swarm_statistics
from sim_core.montecarlo import simulate

PAPER_STEPS_PER_S = 100 * 80 * 88775.244 / (20 * 3600.0)


def _environment(p, args):
    terrain, climate = build_environment(p.environment, p.rover.radius_m)
    if args.terrain_ppd != 4:
        terrain = _upsampled(terrain, args.terrain_ppd)
    if args.climate == "mcd-synthetic":
        import tempfile

        from sim_core.environment.mcd import read_mcd
        from sim_core.testing.mcd_fixtures import write_synthetic_mcd

        d = tempfile.mkdtemp(prefix="tw-mcd-")
        write_synthetic_mcd(d, full_size=True)
        climate = read_mcd(d, "clim", terrain=terrain, cache_dir=d)
    return terrain, climate


def _upsampled(grid, ppd):
    """The 4 px/deg grid resampled to ``ppd`` px/deg (int16, same geometry convention)."""
    import dataclasses

    import numpy as np

    from sim_core.environment.terrain import height_at

    f = ppd // 4
    lat = 90.0 - (np.arange(180 * ppd) + 0.5) / ppd
    lon = (np.arange(360 * ppd) + 0.5) / ppd
    h = np.empty((lat.size, lon.size), dtype=np.int16)
    for i0 in range(0, lat.size, 512):  # in bands, to bound memory
        la = lat[i0:i0 + 512]
        h[i0:i0 + la.size] = np.rint(height_at(grid, la[:, None], lon[None, :])).astype(np.int16)
    return dataclasses.replace(grid, height_m=h, lat0_deg=float(lat[0]), dlat_deg=-1.0 / ppd, lon0_deg=float(lon[0]),
                               dlon_deg=1.0 / ppd, name=f"{grid.name} upsampled x{f} to {ppd} px/deg", sha256="")


def _toggle_callgrind(on: bool) -> None:
    """Switch callgrind's collection for this process (no-op when not under valgrind)."""
    if os.environ.get("TW_CALLGRIND"):
        subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(os.getpid())],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=300)


def _child(args, num) -> None:
    """One tree, one process: JIT warm-up, then timed runs; a JSON line on stdout."""
    p = from_dict({"mission": {"n_rovers": args.rovers, "lifetime": {"mean_sols": args.sols}}, "numerics": num})
    if args.env_pickle and Path(args.env_pickle).exists():
        env, writeable = pickle.loads(Path(args.env_pickle).read_bytes())
        # pickling drops the read-only flag of the loaded terrain; a writable one is another numba
        # signature, compiled again inside the measured runs (and counted in their peak RSS)
        env[0].height_m.flags.writeable = writeable
    else:
        env = _environment(p, args)
        if args.env_pickle:
            Path(args.env_pickle).write_bytes(pickle.dumps((env, env[0].height_m.flags.writeable)))
    simulate(from_dict({"mission": {"n_rovers": 2, "duration_sols": 0.01}, "numerics": num}), environment=env)
    walls, cpus, r = [], [], None
    for _ in range(args.repeat):
        _toggle_callgrind(True)
        c0 = time.process_time()
        r = simulate(p, environment=env)
        cpus.append(time.process_time() - c0)
        _toggle_callgrind(False)
        walls.append(r.wall_time_s)
    st = swarm_statistics(r)
    print(json.dumps({"rover_steps": r.rover_steps, "walls": walls, "cpus": cpus,
                      "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                      "stats": {k: st[k] for k in ("distance_km", "lifetime_sols", "mean_speed_elapsed_ms",
                                                   "mean_speed_moving_ms", "max_speed_ms")}}))


def _worktree(rev: str) -> Path:
    sha = subprocess.run(["git", "rev-parse", "--short", rev], check=True, capture_output=True, text=True).stdout.strip()
    path = Path(tempfile.gettempdir()) / f"tw-{sha}"
    if not (path / "sim_core").exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(path), sha], check=True, capture_output=True)
    return path


def _perf_instructions(tree: Path, extra: list[str]) -> tuple[float | None, int]:
    """Instructions per rover-step of the kernel: perf stat of 3 runs minus that of 1 run
    (None where the machine exposes no hardware counters: perf prints <not supported>)."""
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_NUM_THREADS="1")
    counts, steps = [], 0
    for rep in ("1", "3"):
        out = Path(tempfile.mkdtemp(prefix="tw-perf-")) / "stat.csv"
        res = subprocess.run(["perf", "stat", "-x,", "-e", "instructions:u", "-o", str(out), sys.executable,
                              str(Path(__file__).resolve()), "--child", *extra, "--repeat", rep],
                             env=env, capture_output=True, text=True, cwd=tree)
        if res.returncode:
            raise SystemExit(f"{tree}: perf stat failed\n{res.stderr[-3000:]}")
        field = next(ln for ln in out.read_text().splitlines() if "instructions" in ln).split(",")[0]
        if not field.isdigit():
            return None, 0
        counts.append(int(field))
        steps = json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1])["rover_steps"]
    return (counts[1] - counts[0]) / (2 * steps), steps


def _run_child(tree: Path, extra: list[str], callgrind: bool = False, threads: int | None = None) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    if threads:
        env["NUMBA_NUM_THREADS"] = str(threads)
    # this script drives both trees (the old one may predate --child); PYTHONPATH picks the sim_core
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", *extra]
    if callgrind:
        out = Path(tempfile.mkdtemp(prefix="tw-cg-")) / "cg.out"
        env.update(TW_CALLGRIND="1", NUMBA_NUM_THREADS="1")
        cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no", "--dump-instr=no",
               f"--callgrind-out-file={out}", *cmd]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=tree)
    if res.returncode:
        raise SystemExit(f"{tree}: child failed\n{res.stderr[-3000:]}")
    d = json.loads([ln for ln in res.stdout.splitlines() if ln.startswith("{")][-1])
    if callgrind:
        totals = [ln for ln in out.read_text().splitlines() if ln.startswith(("totals:", "summary:"))]
        d["instructions"] = int(totals[-1].split()[1])
    return d


def _compare(args) -> None:
    """Both trees side by side: several interleaved repeats per configuration."""
    trees = {"old": _worktree(args.compare), "new": Path(__file__).resolve().parents[1]}
    sizes = f"--rovers {args.rovers} --sols {args.sols:g}".split()
    configs = {"default": [], "dt 1 euler": ["--dt", "1", "--integrator", "euler"]}
    if args.only:
        configs = {k: v for k, v in configs.items() if k == args.only}
    pick = tempfile.mkdtemp(prefix="tw-env-") + "/env.pkl"
    print(f"old = {args.compare} ({trees['old']}), new = working tree ({trees['new']}); "
          f"{args.rovers} rovers x {args.sols:g} sols; load average {os.getloadavg()[0]:.2f} at start")
    for k in trees:  # compile (or load) each tree's numba cache outside the measured runs
        for extra in configs.values():
            _run_child(trees[k], ["--rovers", "2", "--sols", "0.01", *extra, "--repeat", "1", "--env-pickle", pick])
    for name, extra in configs.items():
        rates = {k: [] for k in trees}
        cpus = {k: [] for k in trees}
        rss = {k: 0.0 for k in trees}
        stats = {}
        for rep in range(args.repeat):
            for k in (list(trees) if rep % 2 == 0 else list(trees)[::-1]):
                d = _run_child(trees[k], [*sizes, *extra, "--repeat", "1"])  # real build: honest peak RSS
                rates[k].append(d["rover_steps"] / d["walls"][0])
                cpus[k].append(d["cpus"][0] / d["rover_steps"])
                rss[k] = max(rss[k], d["rss_mb"])
                stats[k] = d["stats"]
        print(f"\n[{name}] {d['rover_steps']:.3e} rover-steps per run, {args.repeat} interleaved repeats, "
              f"{numba.get_num_threads()} threads; load average now {os.getloadavg()[0]:.2f}")
        med = {}
        for k in trees:
            med[k] = statistics.median(rates[k])
            print(f"  {k}: median {med[k] / 1e6:7.2f} M rover-steps/s  (min {min(rates[k]) / 1e6:.2f}, "
                  f"max {max(rates[k]) / 1e6:.2f}); peak RSS {rss[k]:.0f} MB; CPU {statistics.median(cpus[k]) * 1e9:.1f} ns "
                  f"per rover-step (median, all threads)")
        print(f"  speed-up new/old: {med['new'] / med['old']:.2f}x (median); "
              f"range {min(rates['new']) / max(rates['old']):.2f}x .. {max(rates['new']) / min(rates['old']):.2f}x")
        worst = max(abs(stats["new"][q][a] / stats["old"][q][a] - 1.0) if stats["old"][q][a] else 0.0
                    for q in stats["old"] for a in ("avg", "max", "min", "std"))
        print(f"  Table-10 statistics (avg/max/min/std of {len(stats['old'])} quantities): "
              f"largest relative difference new vs old {worst:.2e}")
        if args.instructions:
            cg = f"--rovers {args.cg_rovers} --sols {args.cg_sols:g}".split()
            per, cpu = {}, {}
            for k in trees:
                per[k], steps = _perf_instructions(trees[k], [*cg, *extra, "--env-pickle", pick])
                if per[k] is not None:
                    print(f"  instructions:u {k}: {per[k]:.1f} per rover-step ({steps:.3e} rover-steps a run, 1 thread)")
            if None not in per.values():
                print(f"  instruction ratio old/new: {per['old'] / per['new']:.2f}x")
            else:  # no hardware counters here: CPU time of the kernel runs, one thread, best of 3
                # a longer run than the counted one: without the 3-minus-1 difference the per-call
                # costs (initial conditions, time tables, first climate gathers) stay in the figure
                big = f"--rovers {args.cg_rovers} --sols {max(args.cg_sols, 10.0):g}".split()
                print("  instructions:u: not supported on this machine (no hardware performance counters); "
                      f"CPU time per rover-step instead (1 thread, {' '.join(big)}, best of 3 runs in one process)")
                for k, tree in trees.items():
                    d = _run_child(tree, [*big, *extra, "--repeat", "3", "--env-pickle", pick], threads=1)
                    cpu[k] = min(d.get("cpus") or d["walls"]) / d["rover_steps"]
                    print(f"  cpu {k}: {cpu[k] * 1e9:.1f} ns per rover-step ({d['rover_steps']:.3e} rover-steps a run)")
                print(f"  CPU-time ratio old/new: {cpu['old'] / cpu['new']:.2f}x")
        if args.callgrind:
            cg = f"--rovers {args.cg_rovers} --sols {args.cg_sols:g}".split()
            for k in trees:
                d = _run_child(trees[k], [*cg, *extra, "--repeat", "1", "--env-pickle", pick], callgrind=True)
                print(f"  callgrind {k}: {d['instructions']:.4e} instructions in the kernel call, "
                      f"{d['rover_steps']:.3e} rover-steps: {d['instructions'] / d['rover_steps']:.1f} per rover-step")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rovers", type=int, default=100)
    ap.add_argument("--sols", type=float, default=80.0)
    ap.add_argument("--dt", type=float, default=None, help="time step [s] (default: the tool's default)")
    ap.add_argument("--integrator", default=None)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--terrain-ppd", type=int, default=4, help="terrain resolution [px/deg]: 4 = the shipped MEGDR; "
                    "higher = the shipped grid upsampled bilinearly to that size (a stand-in for 16/32 px/deg MEGDR)")
    ap.add_argument("--climate", default="reference", choices=("reference", "mcd-synthetic"),
                    help="reference climate, or a synthetic full-size MCD v6.1 grid (64 x 49 x 12 x 12)")
    ap.add_argument("--compare", metavar="REV", help="side by side with git revision REV (worktree under /tmp)")
    ap.add_argument("--instructions", action="store_true", help="with --compare: perf-stat instructions per rover-step")
    ap.add_argument("--callgrind", action="store_true", help="with --compare: callgrind instructions per rover-step (slow)")
    ap.add_argument("--cg-rovers", type=int, default=16, help="rovers of the instruction-count run")
    ap.add_argument("--cg-sols", type=float, default=2.0, help="sols of the instruction-count run")
    ap.add_argument("--only", choices=("default", "dt 1 euler"), help="with --compare: one configuration only")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--env-pickle", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.compare:
        return _compare(args)
    num = {}
    if args.dt:
        num["dt_s"] = args.dt
    if args.integrator:
        num["integrator"] = args.integrator
    if args.child:
        return _child(args, num)
    p = from_dict({"mission": {"n_rovers": args.rovers, "lifetime": {"mean_sols": args.sols}}, "numerics": num})
    t = time.perf_counter()
    env = _environment(p, args)
    t_env = time.perf_counter() - t
    t = time.perf_counter()
    simulate(from_dict({"mission": {"n_rovers": 2, "duration_sols": 0.01}, "numerics": num}), environment=env)
    t_jit = time.perf_counter() - t
    best = None
    for _ in range(args.repeat):
        r = simulate(p, environment=env)
        best = r if best is None or r.wall_time_s < best.wall_time_s else best
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    rate = best.rover_steps / best.wall_time_s
    print(f"run: {args.rovers} rovers x {args.sols:g} sols, integrator {p.numerics.integrator}, dt {p.numerics.dt_s:g} s, "
          f"{numba.get_num_threads()} threads")
    print(f"terrain: {env[0].name} {env[0].height_m.shape}; climate: {env[1].name} {env[1].wind_east_ms.shape}")
    print(f"environment build: {t_env:.2f} s; first call (JIT load/compile): {t_jit:.2f} s")
    print(f"rover-steps: {best.rover_steps:.3e}; wall: {best.wall_time_s:.3f} s (best of {args.repeat})")
    print(f"throughput: {rate / 1e6:.2f} M rover-steps/s  ({rate / PAPER_STEPS_PER_S:.0f}x the paper's per-step rate)")
    print(f"peak RSS: {rss_mb:.0f} MB")
    print(format_table10(swarm_statistics(best)))


if __name__ == "__main__":
    main()
