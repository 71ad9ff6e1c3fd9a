"""PNG plots of a finished run, drawn on request in the API process (matplotlib Agg) and cached.

* ``distributions``: per-rover distance and lifetime histograms (from the chunk results in Redis)
* ``coverage``: covered fraction vs time (the coverage metric's ``vs_time`` series)
* ``coverage_map``: where the swarm went, as track-sample density per 1 degree cell with the
  coverage footprint radius noted (read from the run's ``trajectories.nc``)
"""

from __future__ import annotations

import io
import threading
from collections import OrderedDict

import numpy as np

from ..store import RunStore

__all__ = ["PLOTS", "render"]

PLOTS = {"distributions": "Per-rover distance and lifetime", "coverage": "Coverage vs time",
         "coverage_map": "Coverage map (track density)"}

_cache: OrderedDict[tuple[str, str], bytes | None] = OrderedDict()
_lock = threading.Lock()


def _fig():
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure(figsize=(7.5, 3.6), dpi=100, layout="constrained")


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _distributions(st: RunStore, rec: dict, _store) -> bytes | None:
    payloads = st.chunk_results(rec["id"])
    if not payloads:
        return None
    cat = {k: np.concatenate([np.asarray(p["arrays"][k][1], dtype=float) for p in payloads.values()])
           for k in ("distance_m", "lifetime_s")}
    from sim_core.constants import SOL_S

    fig = _fig()
    ax1, ax2 = fig.subplots(1, 2)
    ax1.hist(cat["distance_m"] / 1000, bins=min(30, max(5, cat["distance_m"].size // 2)), color="#c1440e")
    ax1.set_xlabel("distance travelled [km]")
    ax1.set_ylabel("rovers")
    ax2.hist(cat["lifetime_s"] / SOL_S, bins=min(30, max(5, cat["lifetime_s"].size // 2)), color="#5a7d9a")
    ax2.set_xlabel("mobile lifetime [sol]")
    fig.suptitle(f"{cat['distance_m'].size} rovers")
    return _png(fig)


def _coverage(_st: RunStore, rec: dict, _store) -> bytes | None:
    cov = ((rec.get("result") or {}).get("metrics") or {}).get("coverage") or {}
    vt = cov.get("vs_time") or {}
    t = vt.get("time_sols") or []
    if not t:
        return None
    fig = _fig()
    ax = fig.subplots()
    ax.plot(t, vt.get("global_fraction") or [], label="global")
    if vt.get("region_fraction") and (cov.get("region") or {}).get("kind") != "global":
        ax.plot(t, vt["region_fraction"], label="region")
    ax.set_xlabel("time [sol]")
    ax.set_ylabel("covered fraction [-]")
    ax.legend()
    ax.grid(alpha=0.3)
    return _png(fig)


def _coverage_map(_st: RunStore, rec: dict, store) -> bytes | None:
    import netCDF4

    from ..artifacts import run_key

    try:
        nc = store.get(run_key(rec["id"], "trajectories.nc"))
    except FileNotFoundError:
        return None
    with netCDF4.Dataset("trajectories.nc", memory=nc) as ds:  # from the store's bytes: no shared disk
        lat = np.ma.filled(ds["lat"][:].astype(float), np.nan).ravel()
        lon = np.ma.filled(ds["lon"][:].astype(float), np.nan).ravel()
    ok = np.isfinite(lat) & np.isfinite(lon)
    lat, lon = lat[ok], np.mod(lon[ok], 360.0)
    if lat.size == 0:
        return None
    # tracks across the 0/360 meridian: plot in [-180, 180) where that is the narrower span (else the
    # axis covers the whole planet and the tracks shrink to a strip)
    lon180 = np.mod(lon + 180.0, 360.0) - 180.0
    lo_min, lo_max = -180.0, 180.0
    if np.ptp(lon180) < np.ptp(lon) - 10.0:  # clearly narrower (a global run keeps 0..360, as map.png)
        lon = lon180
    else:
        lo_min, lo_max = 0.0, 360.0
    pad = 2.0
    la0, la1 = max(-90, np.floor(lat.min() - pad)), min(90, np.ceil(lat.max() + pad))
    lo0, lo1 = max(lo_min, np.floor(lon.min() - pad)), min(lo_max, np.ceil(lon.max() + pad))
    step = max(0.05, min(1.0, (la1 - la0) / 60, (lo1 - lo0) / 120))
    h, xe, ye = np.histogram2d(lon, lat, bins=[np.arange(lo0, lo1 + step, step), np.arange(la0, la1 + step, step)])
    fig = _fig()
    ax = fig.subplots()
    m = ax.pcolormesh(xe, ye, np.ma.masked_equal(h.T, 0), cmap="inferno", shading="flat")
    fig.colorbar(m, ax=ax, label="track samples per cell")
    cov = ((rec.get("result") or {}).get("metrics") or {}).get("coverage") or {}
    title = f"cells of {step:.2g}°"
    if cov.get("union_area_km2") is not None:
        title += f"; covered area {cov['union_area_km2']:.4g} km² (footprint {cov.get('footprint_radius_km', 0):.3g} km)"
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("east longitude [deg]")
    ax.set_ylabel("latitude [deg]")
    ax.set_aspect("equal", adjustable="box")
    return _png(fig)


_RENDER = {"distributions": _distributions, "coverage": _coverage, "coverage_map": _coverage_map}


def render(st: RunStore, rec: dict, store, name: str) -> bytes | None:
    """The PNG of plot ``name`` for a succeeded run (cached: finished runs never change); None if no data."""
    key = (rec["id"], name)
    with _lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    png = _RENDER[name](st, rec, store)
    with _lock:
        _cache[key] = png
        while len(_cache) > 64:
            _cache.popitem(last=False)
    return png
