"""Kernel throughput on the built-in environment.

    .venv/bin/python bench/kernel.py                       # default run (Table 9, default integrator/step)
    .venv/bin/python bench/kernel.py --dt 1 --integrator euler   # the paper's scheme at 1 s
    .venv/bin/python bench/kernel.py --rovers 1000 --sols 10

Prints rover-steps/s, wall time (excluding the one-off JIT compile, which is measured
separately), peak resident memory and the speed-up over the paper's figure (100 rovers x
80 sols at dt = 1 s in ~20 h on one laptop core: 7.1e8 rover-steps / 72000 s ~ 9.9e3 steps/s).
"""

from __future__ import annotations

import argparse
import resource
import time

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
    args = ap.parse_args()
    num = {}
    if args.dt:
        num["dt_s"] = args.dt
    if args.integrator:
        num["integrator"] = args.integrator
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
