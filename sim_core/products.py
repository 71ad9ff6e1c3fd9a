"""Result products of a run: statistics JSON, CF trajectories netCDF, GeoJSON tracks, track map,
coverage map and metrics plots (PNG)."""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from contextlib import nullcontext
from pathlib import Path

import numpy as np

from .environment.terrain import TerrainGrid, builtin_terrain
from .metrics.stats import DEFINITIONS, per_rover_table, swarm_statistics
from .output import plot_track_map, write_json, write_trajectories_netcdf
from .params import to_dict

__all__ = ["save_products", "save_track_products", "save_map_products", "save_summary_products", "track_samples",
           "run_title", "PRODUCT_FILES", "MAP_PRODUCTS", "SUMMARY_PRODUCTS", "TRACK_PRODUCTS"]

MAP_MAX_TRACKS = 1000

PRODUCT_FILES = {"stats": "stats.json", "trajectories": "trajectories.nc", "tracks": "tracks.geojson",
                 "map": "map.png", "coverage": "coverage.png", "plots": "plots.png"}
#: cell size of the coverage raster [deg] (footprints are ~10 km, 0.17 deg)
COVERAGE_RASTER_DEG = 0.2


#: The maps, which need the tracks and the coverage partial only (:func:`save_map_products`), and
#: the rest (:func:`save_summary_products`): a distributed run writes both halves at once. The
#: split balances their cost on the default run (0.5-0.8 s each).
MAP_PRODUCTS = ("map", "coverage")
SUMMARY_PRODUCTS = ("stats", "trajectories", "tracks", "plots")
#: The products that need the tracks only (:func:`save_track_products`).
TRACK_PRODUCTS = ("trajectories", "tracks")


def save_products(result, out_dir: str | os.PathLike, terrain: TerrainGrid | None = None,
                  climate=None, metrics: dict | None = None, coverage=None, *, phase=None) -> dict[str, str]:
    """Write every product of a run into ``out_dir``: ``stats.json``, ``trajectories.nc``,
    ``tracks.geojson``, ``map.png``, ``coverage.png`` (when coverage is computed) and ``plots.png``.

    Written in the order they become available: the tracks first (no metrics needed, so a
    failure in a later step never loses them), then the mission metrics (computed here unless
    given), then the maps, statistics and plots. Each file is written atomically; returns
    {product: path}. ``phase(label)``: optional context-manager factory wrapped around each of
    those three steps (the CLI prints and times them). See :func:`save_map_products` and
    :func:`save_summary_products` for the other arguments.
    """
    phase = phase or (lambda _label: nullcontext())
    with phase("writing trajectories.nc and tracks.geojson"):
        paths = save_track_products(result, out_dir, terrain)
    if metrics is None and result.params.metrics.enabled:
        import numba

        from .metrics.mission import metrics_with_partial

        with phase("mission metrics"):
            # the families at once, on the kernel's threads (the same numbers with any count)
            metrics, partial = metrics_with_partial(result, climate, threads=numba.get_num_threads())
        coverage = coverage if coverage is not None else partial.get("coverage")
    with phase("writing maps, stats.json and plots"):
        paths.update(save_map_products(result, out_dir, terrain, coverage))
        paths.update(save_summary_products(result, out_dir, climate, metrics, terrain=terrain,
                                           products=tuple(k for k in SUMMARY_PRODUCTS if k not in TRACK_PRODUCTS)))
    return {k: paths[k] for k in PRODUCT_FILES if k in paths}


def save_track_products(result, out_dir: str | os.PathLike, terrain: TerrainGrid | None = None) -> dict[str, str]:
    """``trajectories.nc`` (CF-1.8; per-sample heights from ``terrain``, default the run's own) and
    ``tracks.geojson``: they need the tracks only, no metrics, so they can be written first."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: str(out / PRODUCT_FILES[k]) for k in TRACK_PRODUCTS}
    _write_netcdf(result, paths["trajectories"], terrain)
    _write_geojson(result, paths["tracks"])
    return paths


def save_map_products(result, out_dir: str | os.PathLike, terrain: TerrainGrid | None = None,
                      coverage=None) -> dict[str, str]:
    """``map.png`` (tracks over ``terrain``; the built-in MOLA grid for a uniform environment,
    which has no relief) and, when coverage is computed, ``coverage.png`` (``coverage``: the run's
    :class:`~sim_core.metrics.coverage.CoveragePartial` if already at hand). Needs no metrics."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: str(out / PRODUCT_FILES[k]) for k in MAP_PRODUCTS}
    _draw_maps(result, paths, terrain, coverage)
    return paths


def run_title(result) -> str:
    """Two-line figure title of a run: rovers, lifetime model and run duration; start (Ls, Mars
    year, UTC date), climate, spawn model and seed."""
    from .constants import SOL_S

    p = result.params
    lt = p.mission.lifetime
    life = {"fixed": f"fixed lifetime {lt.mean_sols:g} sol",
            "exponential": f"exponential lifetime, mean {lt.mean_sols:g} sol",
            "weibull": f"Weibull lifetime (k = {lt.weibull_shape:g}), mean {lt.mean_sols:g} sol"}[lt.model]
    if p.mission.duration_sols is not None:
        span = f"run {p.mission.duration_sols:g} sol"
    else:
        longest = float(np.max(result.lifetime_s)) / SOL_S if result.lifetime_s.size else 0.0
        span = f"run {longest:.3g} sol (to the last rover's end)"
    _, utc, my, ls0 = _start(result)
    env = p.environment
    if env.kind == "uniform":
        u = env.uniform
        climate = f"uniform wind {u.wind_east_ms:g} m/s E, {u.wind_north_ms:g} m/s N"
    else:
        climate = f"{env.climate} climate" + (f" ({env.mcd_scenario})" if env.climate == "mcd" else "")
    sp = p.mission.spawn
    spawn = {"uniform": "spawn uniform over Mars",
             "points": f"spawn at {len(sp.points)} point{'s' if len(sp.points) != 1 else ''}",
             "landing_site": f"landing ellipse at {abs(sp.lat_deg):.2f} {'N' if sp.lat_deg >= 0 else 'S'} "
                             f"{sp.lon_deg % 360:.2f} E "
                             f"({sp.semi_major_km:g} x {sp.semi_minor_km:g} km, 1 sigma)"}[sp.model]
    return (f"{p.mission.n_rovers} rovers, {life}, {span}\n"
            f"start Ls {ls0:.1f} deg, Mars year {my} ({utc[:10]}), {climate}, {spawn}, seed {p.seed}")


def _region(result):
    """The map box of a regional run (landing ellipse, point spawns), None for a global one."""
    from .output import map_region

    if result.params.mission.spawn.model == "uniform":
        return None
    return map_region(result.track_lat_deg, result.track_lon_deg)


def _draw_maps(result, paths: dict, terrain, coverage) -> None:
    p = result.params
    relief = terrain if terrain is not None and terrain.height_m.size > 1 else builtin_terrain()
    n = result.track_lat_deg.shape[0]
    # a map of more than ~1000 tracks is unreadable and slow to draw: show an even subset
    shown = np.unique(np.linspace(0, n - 1, min(n, MAP_MAX_TRACKS)).astype(int))
    note = f" ({shown.size} of {n} tracks shown)" if shown.size < n else ""
    region = _region(result)
    title = run_title(result)
    plot_track_map(paths["map"], height_m=relief.height_m, lat0_deg=relief.lat0_deg, dlat_deg=relief.dlat_deg,
                   lon0_deg=relief.lon0_deg, dlon_deg=relief.dlon_deg, lat_deg=result.track_lat_deg[shown],
                   lon_deg=result.track_lon_deg[shown], moved=result.distance_m[shown] > 0,
                   title=f"Rover tracks: {title}{note}", region_deg=region, radius_m=p.planet.radius_m)
    if p.metrics.enabled and p.metrics.coverage.enabled:
        _coverage_png(result, paths["coverage"], coverage, relief=relief, region=region, title=title)
    else:
        paths.pop("coverage")


def save_summary_products(result, out_dir: str | os.PathLike, climate=None, metrics: dict | None = None, *,
                          terrain: TerrainGrid | None = None,
                          products: tuple[str, ...] = SUMMARY_PRODUCTS) -> dict[str, str]:
    """``stats.json`` (Table-10 statistics, parameters, seed, provenance and, when
    ``params.metrics.enabled``, the mission metrics: ``metrics`` if given, else computed here
    with ``climate`` for the power budget's dust opacity), ``trajectories.nc`` and
    ``tracks.geojson`` (see :func:`save_track_products`) and ``plots.png``; ``products``: which of
    :data:`SUMMARY_PRODUCTS` to write."""
    unknown = set(products) - set(SUMMARY_PRODUCTS)
    if unknown:
        raise ValueError(f"products: {sorted(unknown)} are not summary products {SUMMARY_PRODUCTS}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {k: str(out / PRODUCT_FILES[k]) for k in SUMMARY_PRODUCTS if k in products}
    # the netCDF library writes without the GIL: let it run beside the rest
    with ThreadPoolExecutor(max_workers=1) as pool:
        nc_job = pool.submit(_write_netcdf, result, paths["trajectories"], terrain) if "trajectories" in paths else None
        p = result.params
        doc = {"statistics": swarm_statistics(result), "parameters": to_dict(p), "seed": p.seed,
               "wall_time_s": result.wall_time_s, "completed": result.completed,
               "provenance": result.provenance}
        if metrics is None and p.metrics.enabled and ("stats" in paths or "plots" in paths):
            from .metrics.mission import mission_metrics

            metrics = mission_metrics(result, climate)
        if metrics is not None:
            doc["metrics"] = metrics
        if "stats" in paths:
            write_json(paths["stats"], doc)
        if "tracks" in paths:
            _write_geojson(result, paths["tracks"])
        if "plots" in paths:
            _plots_png(result, metrics or {}, paths["plots"])
        if nc_job is not None:
            nc_job.result()
    return paths


def _run_terrain(p) -> TerrainGrid:
    """The terrain of the run (cached per process), without building its climate."""
    if p.environment.kind == "uniform":
        from .environment.build import build_environment

        return build_environment(p.environment, p.rover.radius_m)[0]
    from .environment.build import _terrain

    return _terrain(p.environment.terrain)


def _start(result):
    """(ΔtJ2000 TT [d], UTC ISO string, Mars year, Ls [deg]) of the run's start."""
    from . import marstime

    p = result.params
    t0 = result.provenance.get("start_j2000_tt_days")
    if t0 is None:
        st = p.mission.start
        t0 = marstime.start_instant(utc=st.utc) if st.utc else marstime.start_instant(ls_deg=st.ls_deg,
                                                                                      mars_year=st.mars_year)
    st = p.mission.start
    if st.utc:
        return float(t0), st.utc, int(marstime.mars_year(float(t0))), float(marstime.mars_ls_deg(float(t0)))
    # the instant was solved for (ls_deg, mars_year): report those, not 359.999... of the year before
    return float(t0), marstime.j2000_tt_days_to_utc(float(t0)).isoformat(), int(st.mars_year), float(st.ls_deg)


def track_samples(result, terrain: TerrainGrid | None = None) -> dict[str, np.ndarray]:
    """Per-sample quantities of the stored tracks, each ``(n_rovers, n_obs)``, NaN where the track is:
    ``speed_ms`` (mean ground speed over the output interval ending at the sample [m/s], great
    circle on ``params.planet.radius_m``; NaN at the first sample), ``height_m`` (terrain height
    above the areoid under the rover [m]), ``ls_deg`` (areocentric solar longitude [deg]) and
    ``ltst_h`` (local true solar time at the rover [h])."""
    from . import marstime
    from .environment.terrain import height_at

    p = result.params
    lat, lon, t = result.track_lat_deg, result.track_lon_deg, np.asarray(result.time_s, dtype=float)
    ok = np.isfinite(lat) & np.isfinite(lon)
    phi, lam = np.radians(lat), np.radians(lon)
    dphi, dlam = np.diff(phi, axis=1), np.diff(lam, axis=1)
    hav = np.sin(dphi / 2) ** 2 + np.cos(phi[:, 1:]) * np.cos(phi[:, :-1]) * np.sin(dlam / 2) ** 2
    step_m = 2.0 * p.planet.radius_m * np.arcsin(np.sqrt(np.clip(hav, 0.0, 1.0)))
    speed = np.full(lat.shape, np.nan)
    speed[:, 1:] = step_m / np.diff(t)
    days = _start(result)[0] + t / 86400.0
    ls = np.asarray(marstime.mars_ls_deg(days), dtype=float)
    ls = np.broadcast_to(np.where(ls > 360.0 - 1e-6, ls - 360.0, ls), lat.shape)  # 359.9999999 is Ls 0
    # LTST = LTST at 0 E (a function of time only) + east longitude / 15
    ltst0 = np.asarray(marstime.true_solar_time_prime_meridian_h(days), dtype=float)
    ltst = np.mod(ltst0 + np.where(ok, lon, 0.0) / 15.0, 24.0)
    relief = terrain if terrain is not None else _run_terrain(p)
    # only where the track is (a swarm of exponential lives is mostly NaN padding late in a run)
    height = np.full(lat.shape, np.nan)
    height[ok] = height_at(relief, lat[ok], lon[ok])
    return {"speed_ms": np.where(ok, speed, np.nan), "height_m": height,
            "ls_deg": np.where(ok, ls, np.nan), "ltst_h": np.where(ok, ltst, np.nan)}


def _write_netcdf(result, path, terrain: TerrainGrid | None = None) -> None:
    from .constants import SOL_S

    p = result.params
    table = per_rover_table(result)
    sol = f"{SOL_S:.8f} s"  # udunits has no sol: the CF way is the scaled unit
    units = {"distance_km": "km", "lifetime_sols": sol, "mean_speed_elapsed_ms": "m s-1",
             "mean_speed_moving_ms": "m s-1", "max_speed_ms": "m s-1", "moving_fraction": "1"}
    per_rover = {k: (np.asarray(v, dtype=float), units[k], DEFINITIONS[k]) for k, v in table.items()}
    per_rover["lat0_deg"] = (result.lat0_deg, "degrees_north", "spawn latitude")
    per_rover["lon0_deg"] = (result.lon0_deg, "degrees_east", "spawn east longitude")
    samples = track_samples(result, terrain)
    per_obs = {
        "speed_ms": (samples["speed_ms"].astype(np.float32), "m s-1",
                     "mean ground speed over the output interval ending at the sample"),
        "height_m": (samples["height_m"].astype(np.float32), "m", "terrain height above the areoid under the rover"),
        "ls_deg": (samples["ls_deg"].astype(np.float32), "degree", "areocentric solar longitude Ls"),
        "ltst_h": (samples["ltst_h"].astype(np.float32), "hour", "local true solar time at the rover"),
    }
    _, utc, my, ls0 = _start(result)
    write_trajectories_netcdf(
        path=str(path), time_s=result.time_s, lat_deg=result.track_lat_deg, lon_deg=result.track_lon_deg,
        rover_id=result.rover_index, per_rover=per_rover, per_obs=per_obs,
        standard_names={"speed_ms": "platform_speed_wrt_ground", "height_m": "surface_altitude"},
        global_attrs={"title": "Tumbleweed swarm trajectories", "source": f"sim_core {result.provenance.get('sim_core_version')}",
                      "parameters_json": json.dumps(to_dict(p), sort_keys=True), "seed": int(p.seed),
                      "terrain": str(result.provenance.get("terrain")), "climate": str(result.provenance.get("climate")),
                      "lifetime_model": f"{p.mission.lifetime.model}, mean {p.mission.lifetime.mean_sols:g} sol",
                      "planet_radius_m": float(p.planet.radius_m)},
        start_utc=utc, start_mars_year=my, start_ls_deg=ls0,
    )


def _write_geojson(result, path) -> None:
    from .output import write_tracks_geojson

    table = per_rover_table(result)
    p = result.params
    write_tracks_geojson(path, lat_deg=result.track_lat_deg, lon_deg=result.track_lon_deg,
                         rover_id=result.rover_index, distance_km=table["distance_km"],
                         lifetime_sols=table["lifetime_sols"], properties={"seed": int(p.seed)})


def _plots_png(result, metrics: dict, path: str) -> None:
    from .output import plot_metrics_panels

    vt = (metrics.get("coverage") or {}).get("vs_time") or {}
    by_sol = (metrics.get("power") or {}).get("by_sol") or {}
    sol = mean = worst = None
    if by_sol.get("sol"):
        # sols that only a few rovers finish (partial first/last local sols) would dominate the scale
        n = np.asarray(by_sol["n"], dtype=float)
        keep = n >= 0.5 * n.max()
        sol = np.asarray(by_sol["sol"])[keep]
        mean = np.asarray(by_sol["mean_margin_wh"], dtype=float)[keep]
        worst = np.asarray(by_sol["min_margin_wh"], dtype=float)[keep]
    plot_metrics_panels(path, distance_km=result.distance_m / 1e3,
                        coverage_time_sols=vt.get("time_sols"), coverage_fraction=vt.get("global_fraction"),
                        power_sol=sol, power_mean_margin_wh=mean, power_min_margin_wh=worst,
                        title=run_title(result))


def _coverage_png(result, path: str, part=None, *, relief: TerrainGrid | None = None, region=None,
                  title: str | None = None) -> None:
    """Raster the HEALPix coverage (first-visit sol per covered pixel) onto a lat/lon grid over the
    globe or ``region`` (finer cells for a region); ``part`` is the run's coverage partial if
    already computed."""
    from .constants import SOL_S
    # healpy's ang2pix / nside2resol compiled (the same pixels; healpy costs 1.5 s to import)
    from .metrics._healpix import ang2pix_lonlat, nside2resol
    from .metrics.coverage import coverage_partial
    from .output import plot_coverage_map

    cfg = result.params.metrics.coverage
    part = part if part is not None else coverage_partial(result, cfg)
    if region is None:
        lat_e = np.arange(-90.0, 90.0 + 1e-9, COVERAGE_RASTER_DEG)
        lon_e = np.arange(0.0, 360.0 + 1e-9, COVERAGE_RASTER_DEG)
    else:  # ~1000 cells across, no finer than the HEALPix pixels need
        cell = max((region[1] - region[0]) / 1000.0, 0.5 * float(np.degrees(nside2resol(part.nside))))
        lon_e = np.arange(region[0], region[1] + cell, cell)
        lat_e = np.arange(region[2], region[3] + cell, cell)
    lat_c, lon_c = 0.5 * (lat_e[1:] + lat_e[:-1]), 0.5 * (lon_e[1:] + lon_e[:-1])
    pix = ang2pix_lonlat(part.nside, np.broadcast_to(lon_c, (lat_c.size, lon_c.size)),
                         np.broadcast_to(lat_c[:, None], (lat_c.size, lon_c.size)))
    first = np.full(pix.shape, np.nan)
    if part.pix.size:
        k = np.clip(np.searchsorted(part.pix, pix), 0, part.pix.size - 1)
        ok = part.pix[k] == pix
        first[ok] = part.t_first[k[ok]] / SOL_S
    frac = part.pix.size / part.npix
    head = (f"Coverage: {100 * frac:.3g} % of Mars, footprint radius {cfg.footprint_radius_km:g} km "
            f"(HEALPix nside {part.nside})")
    relief_kw = {} if relief is None else dict(height_m=relief.height_m, lat0_deg=relief.lat0_deg,
                                               dlat_deg=relief.dlat_deg, lon0_deg=relief.lon0_deg,
                                               dlon_deg=relief.dlon_deg)
    plot_coverage_map(path, first_visit_sol=first, lat_edges_deg=lat_e, lon_edges_deg=lon_e,
                      title=f"{head}: {title}" if title else head, region_deg=region,
                      radius_m=result.params.planet.radius_m, **relief_kw)
