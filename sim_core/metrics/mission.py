"""All configured mission metrics of a run as one JSON-able dict (for the CLI, products, service).

``mission_metrics(result, climate)`` runs each family enabled in ``result.params.metrics``:
coverage (HEALPix), reachability (when targets are given), network, power (Appelbaum & Flood;
``climate`` supplies the dust opacity, else ``power.tau_fixed``) and telemetry. NaN and
infinities become ``None`` so the output is strict JSON.

The per-rover families (all but the network) split into a *partial* per set of rovers
(:func:`metrics_partial`) that merges exactly (:func:`merge_metrics_partials`) and a summary,
so a run split into chunks can compute them beside the kernel, in parallel, and get the same
numbers as the unsplit run.

``synthetic_result`` builds a :class:`~sim_core.montecarlo.SwarmResult` from given tracks, for
held-out test tracks and for metrics on trajectories produced elsewhere.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .config import check_metrics_config

__all__ = ["mission_metrics", "metrics_with_partial", "metrics_partial", "merge_metrics_partials", "partial_to_arrays", "partial_from_arrays",
           "synthetic_result", "to_jsonable", "PARTIAL_FAMILIES"]


def to_jsonable(x: Any) -> Any:
    """Plain-Python copy of nested dicts/lists/numpy values; NaN/inf -> None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        if all(type(v) is float for v in x):  # the per-rover and per-snapshot lists: no call per value
            return [v if math.isfinite(v) else None for v in x]
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if math.isfinite(v) else None
    return x


#: Families computed rover by rover: each chunk of a run computes their partials, which merge
#: exactly (:func:`merge_metrics_partials`); only the network needs all rovers at once.
PARTIAL_FAMILIES = ("coverage", "reachability", "power", "telemetry")


def _families(cfg) -> list[str]:
    on = {"coverage": cfg.coverage.enabled, "reachability": bool(cfg.reachability.targets),
          "power": cfg.power.enabled, "telemetry": cfg.telemetry.enabled}
    return [f for f in PARTIAL_FAMILIES if on[f]]


def _run_families(jobs: dict[str, Any], threads: int) -> tuple[dict[str, Any], dict[str, float]]:
    """({name: job()}, {name: wall time [s]}) of independent jobs, in ``threads`` threads (1: in
    order, here). Each family is a function of the tracks alone, so the numbers never depend on
    ``threads``; numpy and the compiled parts (nogil) release the GIL, so the threads overlap."""
    def timed(fn):
        w = time.perf_counter()
        return fn(), time.perf_counter() - w

    if threads <= 1 or len(jobs) <= 1:
        done = {name: timed(fn) for name, fn in jobs.items()}
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=min(threads, len(jobs)), thread_name_prefix="tw-metrics") as pool:
            futures = {name: pool.submit(timed, fn) for name, fn in jobs.items()}
            done = {name: f.result() for name, f in futures.items()}
    return {k: v[0] for k, v in done.items()}, {k: v[1] for k, v in done.items()}


def metrics_partial(result, climate=None, *, threads: int = 1) -> dict:
    """Partials of the per-rover metric families enabled in ``result.params.metrics`` for the
    rovers of ``result`` (a whole run or one chunk of it): ``{family: partial, "timing_s": {...}}``.
    ``climate`` supplies the power budget's dust opacity. ``threads``: families computed at once
    (the CLI uses its numba thread count; a service worker, one process per core, uses 1)."""
    return _partial_and_network(result, climate, threads, network=False)[0]


def _partial_and_network(result, climate, threads: int, network: bool) -> tuple[dict, dict | None]:
    """(:func:`metrics_partial`, the network metrics or None): the network needs every rover at
    once but no partial, so it runs in the same threads as the per-rover families."""
    from .coverage import coverage_partial
    from .network import network_metrics
    from .power import power_partial
    from .reachability import reachability_partial
    from .telemetry import telemetry_partial

    cfg = check_metrics_config(result.params.metrics)
    fns = {"coverage": lambda: coverage_partial(result, cfg.coverage),
           "reachability": lambda: reachability_partial(result, cfg.reachability),
           "power": lambda: power_partial(result, cfg.power, climate),
           "telemetry": lambda: telemetry_partial(result, cfg.telemetry, cfg.network),
           "network": lambda: network_metrics(result, cfg.network)}
    names = _families(cfg) if cfg.enabled else []
    if network and cfg.enabled and cfg.network.enabled:
        names = [*names, "network"]
    # the slowest first, so that a short one never waits behind it for a thread
    order = sorted(names, key=("power", "coverage", "network", "telemetry", "reachability").index)
    values, timing = _run_families({name: fns[name] for name in order}, threads)
    net, net_s = values.pop("network", None), timing.pop("network", None)
    partial = {k: values[k] for k in names if k in values}
    partial["timing_s"] = {k: timing[k] for k in names if k in timing}
    return partial, (None if net is None else (net, net_s))


def merge_metrics_partials(parts: list[dict]) -> dict:
    """Exact union of :func:`metrics_partial` results of disjoint rover sets (any order);
    ``timing_s`` adds up (CPU time spent, wherever it was spent)."""
    from .coverage import merge_coverage
    from .power import merge_power
    from .reachability import merge_reachability
    from .telemetry import merge_telemetry

    if not parts:
        raise ValueError("merge_metrics_partials needs at least one partial")
    merge = {"coverage": merge_coverage, "reachability": merge_reachability, "power": merge_power,
             "telemetry": merge_telemetry}
    names = [f for f in PARTIAL_FAMILIES if f in parts[0]]
    if any([f for f in PARTIAL_FAMILIES if f in p] != names for p in parts):
        raise ValueError("metrics partials were computed for different metric families")
    out: dict[str, Any] = {f: merge[f]([p[f] for p in parts]) for f in names}
    out["timing_s"] = {f: float(sum(p.get("timing_s", {}).get(f, 0.0) for p in parts)) for f in names}
    return out


def partial_to_arrays(partial: dict) -> dict[str, np.ndarray]:
    """Flatten a metrics partial into ``{"family.key": array}`` (for an ``.npz`` file: no pickles)."""
    import dataclasses

    flat = {}
    for fam, part in partial.items():
        d = dataclasses.asdict(part) if dataclasses.is_dataclass(part) else part
        for k, v in d.items():
            flat[f"{fam}.{k}"] = np.asarray(v)
    return flat


def partial_from_arrays(arrays) -> dict:
    """Inverse of :func:`partial_to_arrays` (accepts an open ``np.load`` archive or a dict)."""
    from .coverage import CoveragePartial

    out: dict[str, dict] = {}
    for key in arrays:
        fam, _, k = key.partition(".")
        if fam in PARTIAL_FAMILIES or fam == "timing_s":
            out.setdefault(fam, {})[k] = np.asarray(arrays[key])
    if "coverage" in out:
        c = out["coverage"]
        out["coverage"] = CoveragePartial(**{**c, "nside": int(c["nside"]), "radius_rad": float(c["radius_rad"])})
    out["timing_s"] = {k: float(v) for k, v in out.get("timing_s", {}).items()}
    return out


def mission_metrics(result, climate=None, partial: dict | None = None, *, threads: int = 1) -> dict:
    """Compute every metric configured in ``result.params.metrics``; returns a JSON-able dict
    with one key per family plus ``timing_s`` (wall time per family).

    ``partial`` is the merged :func:`metrics_partial` of all rovers of ``result`` when it was
    computed elsewhere (the service computes it chunk by chunk, beside the kernel); without it,
    it is computed here. Either way the numbers are the same. ``threads``: as in
    :func:`metrics_partial` (the network runs beside the per-rover families or their summaries)."""
    return metrics_with_partial(result, climate, partial, threads=threads)[0]


def metrics_with_partial(result, climate=None, partial: dict | None = None, *,
                         threads: int = 1) -> tuple[dict, dict | None]:
    """(:func:`mission_metrics`, the partial they came from: ``partial``, or the one computed
    here; None with metrics off). The CLI draws the coverage map from the partial's pixels."""
    from .coverage import coverage_summary
    from .network import network_metrics
    from .power import _tau_description, power_summary
    from .reachability import reachability_summary
    from .telemetry import telemetry_summary

    cfg = check_metrics_config(result.params.metrics)
    out: dict[str, Any] = {"enabled": cfg.enabled}
    if not cfg.enabled:
        return out, partial
    network = None  # (metrics, wall time [s]) when computed beside the partial
    if partial is None:
        partial, network = _partial_and_network(result, climate, threads, network=True)
    missing = [f for f in _families(cfg) if f not in partial]
    if missing:
        raise ValueError(f"metrics partial lacks the enabled families {missing}")
    out["n_rovers"] = int(np.asarray(result.track_lat_deg).shape[0])
    out["n_track_samples"] = int(len(result.time_s))
    t_end = float(result.time_s[-1]) if len(result.time_s) else 0.0
    R = result.params.planet.radius_m
    summaries = {"coverage": lambda p: coverage_summary(p, cfg.coverage, t_end, R),
                 "reachability": lambda p: reachability_summary(p, cfg.reachability, t_end),
                 "network": lambda p: network_metrics(result, cfg.network),
                 "power": lambda p: power_summary(p, cfg.power, _tau_description(cfg.power, climate)),
                 "telemetry": lambda p: telemetry_summary(p, cfg.telemetry, cfg.network)}
    enabled = set(_families(cfg)) | ({"network"} if cfg.network.enabled else set())
    names = [n for n in ("network", "coverage", "reachability", "power", "telemetry") if n in enabled]
    if network is not None:
        names.remove("network")
    values, wall = _run_families({n: (lambda n=n: summaries[n](partial.get(n))) for n in names}, threads)
    if network is not None:
        values["network"], wall["network"] = network
    for name in ("coverage", "reachability", "network", "power", "telemetry"):  # the documented key order
        if name in values:
            out[name] = values[name]
    out["timing_s"] = {n: wall[n] + partial.get("timing_s", {}).get(n, 0.0) for n in out if n in wall}
    if not cfg.per_rover_values:
        out = _drop_per_rover(out)
    return to_jsonable(out), partial


def _drop_per_rover(x):
    """Remove per-rover value lists (keys ``*_values``, ``per_rover`` dicts of lists, ``per_rover_*`` lists)."""
    if isinstance(x, dict):
        keep = {}
        for k, v in x.items():
            if k.endswith("_values") or (k.startswith("per_rover_") and isinstance(v, list)):
                continue
            if k == "per_rover" and isinstance(v, dict):
                v = {kk: vv for kk, vv in v.items() if not isinstance(vv, list)}
            keep[k] = _drop_per_rover(v)
        return keep
    if isinstance(x, list):
        return [_drop_per_rover(v) for v in x]
    return x


def synthetic_result(time_s, lat_deg, lon_deg, params=None, *, start_j2000_tt_days: float | None = None):
    """A SwarmResult carrying the given tracks (n_rovers, n_obs) [deg] on ``time_s`` [s];
    NaN marks samples after a rover's end of life. ``params`` defaults to all defaults with
    ``n_rovers`` set; the start instant defaults to the one ``params.mission.start`` gives."""
    from .. import marstime
    from ..montecarlo import SwarmResult
    from ..params import from_dict
    import dataclasses

    lat = np.atleast_2d(np.asarray(lat_deg, dtype=np.float32))
    lon = np.atleast_2d(np.asarray(lon_deg, dtype=np.float32))
    t = np.asarray(time_s, dtype=np.float64)
    n = lat.shape[0]
    if params is None:
        params = from_dict({"mission": {"n_rovers": n}})
    elif params.mission.n_rovers != n:
        params = dataclasses.replace(params, mission=dataclasses.replace(params.mission, n_rovers=n))
    if start_j2000_tt_days is None:
        st = params.mission.start
        start_j2000_tt_days = (marstime.start_instant(utc=st.utc) if st.utc is not None
                               else marstime.start_instant(ls_deg=st.ls_deg, mars_year=st.mars_year))
    ok = np.isfinite(lat)
    last = np.where(ok.any(axis=1), ok.shape[1] - 1 - np.argmax(ok[:, ::-1], axis=1), 0)
    life = np.where(ok.any(axis=1), t[last] - t[np.argmax(ok, axis=1)], 0.0)
    lat64, lon64 = lat.astype(float), lon.astype(float)
    rows = np.arange(n)
    from .coverage import great_circle_distance_rad, latlon_to_vec

    v = latlon_to_vec(lat64, lon64)
    dist = np.nansum(great_circle_distance_rad(v[:, :-1], v[:, 1:]), axis=1) * params.planet.radius_m \
        if t.size > 1 else np.zeros(n)
    given = dict(
        params=params, rover_index=np.arange(n, dtype=np.int64), lat0_deg=lat64[:, 0], lon0_deg=lon64[:, 0],
        lifetime_s=life, lat_deg=lat64[rows, last], lon_deg=lon64[rows, last], distance_m=dist,
        moving_time_s=life.copy(), max_speed_ms=np.zeros(n), time_s=t, track_lat_deg=lat, track_lon_deg=lon,
        rover_steps=0, wall_time_s=0.0, completed=True,
        provenance={"start_j2000_tt_days": float(start_j2000_tt_days), "climate": "synthetic", "terrain": "synthetic"},
    )
    # per-rover fields added to SwarmResult later (guidance etc.): zeros, NaN for times
    for f in dataclasses.fields(SwarmResult):
        if f.name not in given and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            given[f.name] = np.full(n, np.nan) if f.name.endswith("arrival_s") else np.zeros(n)
    return SwarmResult(**given)
