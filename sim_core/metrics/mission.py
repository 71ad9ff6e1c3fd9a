"""All configured mission metrics of a run as one JSON-able dict (for the CLI, products, service).

``mission_metrics(result, climate)`` runs each family enabled in ``result.params.metrics``:
coverage (HEALPix), reachability (when targets are given), network, power (Appelbaum & Flood;
``climate`` supplies the dust opacity, else ``power.tau_fixed``) and telemetry. NaN and
infinities become ``None`` so the output is strict JSON.

``synthetic_result`` builds a :class:`~sim_core.montecarlo.SwarmResult` from given tracks, for
held-out test tracks and for metrics on trajectories produced elsewhere.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from .config import check_metrics_config

__all__ = ["mission_metrics", "synthetic_result", "to_jsonable"]


def to_jsonable(x: Any) -> Any:
    """Plain-Python copy of nested dicts/lists/numpy values; NaN/inf -> None."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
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


def mission_metrics(result, climate=None) -> dict:
    """Compute every metric configured in ``result.params.metrics``; returns a JSON-able dict
    with one key per family plus ``timing_s`` (wall time per family)."""
    from .coverage import coverage_metrics
    from .network import network_metrics
    from .power import power_metrics
    from .reachability import reachability_metrics
    from .telemetry import telemetry_metrics

    cfg = check_metrics_config(result.params.metrics)
    out: dict[str, Any] = {"enabled": cfg.enabled}
    if not cfg.enabled:
        return out
    out["n_rovers"] = int(np.asarray(result.track_lat_deg).shape[0])
    out["n_track_samples"] = int(len(result.time_s))
    timing = {}
    jobs = [("coverage", cfg.coverage.enabled, lambda: coverage_metrics(result, cfg.coverage)),
            ("reachability", bool(cfg.reachability.targets), lambda: reachability_metrics(result, cfg.reachability)),
            ("network", cfg.network.enabled, lambda: network_metrics(result, cfg.network)),
            ("power", cfg.power.enabled, lambda: power_metrics(result, cfg.power, climate)),
            ("telemetry", cfg.telemetry.enabled, lambda: telemetry_metrics(result, cfg.telemetry, cfg.network))]
    for name, on, fn in jobs:
        if not on:
            continue
        w = time.perf_counter()
        out[name] = fn()
        timing[name] = time.perf_counter() - w
    out["timing_s"] = timing
    if not cfg.per_rover_values:
        out = _drop_per_rover(out)
    return to_jsonable(out)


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
