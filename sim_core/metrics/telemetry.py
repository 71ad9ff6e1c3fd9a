"""Telemetry and data handling: generation, on-board storage and downlink per rover.

Discrete in the track step dt (interval k runs from sample k-1 to sample k, counted while the
rover is alive at sample k):

* generated  g_k = data_rate_bits_per_hour * dt / 3600 + data_per_km_bits * ds_k / 1000,
  ds_k the great-circle distance between the samples [m];
* contact capacity c_k = bits_per_pass * (number of orbiter passes in the interval) +
  relay_rate_bits_per_s * dt if the nearest relay is within relay_range_km at sample k.
  Passes happen at local true solar times first_pass_ltst_h + j 24/N at the rover (a
  sun-synchronous relay orbiter such as MRO passes at fixed local times); each rover gets its
  own session (no sharing of a pass between rovers);
* storage  B <- B + g_k, the excess over storage_capacity_bits (if > 0) is lost; the high-water
  mark is the largest B at this point (before the downlink); then d_k = min(B, c_k) is
  returned and B <- B - d_k.

Per rover: bits generated, returned, lost, the fraction returned, the storage high-water mark,
the backlog at end of life (B after the last sample) and the distance to the nearest relay
(min / median / mean over the alive samples, fraction of the time within relay range).
"""

from __future__ import annotations

import math
import warnings

import numba as nb
import numpy as np

from .. import marstime
from ._tracks import hold_position, local_time_unwrapped_h
from .config import NetworkConfig, TelemetryConfig
from .coverage import _summary, latlon_to_vec, step_angles, track_arrays

__all__ = ["telemetry_metrics", "telemetry_partial", "merge_telemetry", "telemetry_summary", "nearest_relay_km",
           "pass_counts"]


def nearest_relay_km(lat, lon, relays, planet_radius_m: float, chunk: int = 256) -> np.ndarray:
    """Distance from each sample (n, m) to the nearest relay [km] (NaN where lat is NaN or no relay)."""
    lat = np.asarray(lat, float)
    out = np.full(lat.shape, np.nan)
    rel = np.asarray(relays, float).reshape(-1, 2)
    if rel.shape[0] == 0:
        return out
    rv = latlon_to_vec(rel[:, 0], rel[:, 1])
    for s in range(0, lat.shape[0], chunk):
        v = latlon_to_vec(lat[s:s + chunk], np.asarray(lon, float)[s:s + chunk])
        dots = np.clip(np.einsum("nmc,rc->nmr", v, rv), -1.0, 1.0)
        out[s:s + chunk] = np.arccos(dots.max(axis=-1)) * planet_radius_m / 1e3
    return out


def pass_counts(local_time_unwrapped_h: np.ndarray, passes_per_sol: int, first_pass_h: float) -> np.ndarray:
    """Number of passes in each interval (k-1, k] of an unwrapped local-time series (n, m); column 0 is 0."""
    lt = np.asarray(local_time_unwrapped_h, float)
    out = np.zeros(lt.shape)
    if passes_per_sol <= 0:
        return out
    period = 24.0 / passes_per_sol
    j = np.floor((lt - first_pass_h) / period)
    out[:, 1:] = np.maximum(j[:, 1:] - j[:, :-1], 0.0)
    return out


#: Bin width of the nearest-relay distance histogram used for its quantiles [km].
RELAY_HIST_BIN_KM = 0.05


def _hist_quantile(hist: np.ndarray, q: float, width: float) -> float:
    """Quantile from a histogram of equal bins starting at 0 (linear within the bin)."""
    total = hist.sum()
    if total == 0:
        return float("nan")
    cum = np.cumsum(hist)
    target = q * total
    b = int(np.searchsorted(cum, target, side="left"))
    prev = cum[b - 1] if b > 0 else 0
    return float((b + (target - prev) / hist[b]) * width)


@nb.njit(cache=True, nogil=True)
def _storage(gen, cap, limit):
    """On-board storage recursion (module docstring) per rover: (returned, lost, high-water, backlog)
    [bit]. Compiled: it is sequential in time, and a Python loop over samples costs the same for
    4 rovers as for 4000, which made small chunks slow."""
    n, m = gen.shape
    returned, lost, high, backlog = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    for i in range(n):
        b = 0.0
        for k in range(1, m):
            b += gen[i, k]
            if limit > 0 and b > limit:
                lost[i] += b - limit
                b = limit
            high[i] = max(high[i], b)
            d = min(b, cap[i, k])
            returned[i] += d
            b -= d
        backlog[i] = b
    return returned, lost, high, backlog


def _telemetry_chunk(lat, lon, alive, t, ut_unw, cfg: TelemetryConfig, relays, R: float) -> dict:
    """Storage simulation for a block of rovers; returns per-rover arrays and relay-link sums."""
    n, m = lat.shape
    dt = float(t[1] - t[0]) if m > 1 else 0.0
    ds = np.zeros((n, m))
    if m > 1:
        ds[:, 1:] = np.nan_to_num(step_angles(lat, lon)) * R
    step_alive = alive.copy()
    step_alive[:, 0] = False  # interval k needs samples k-1 and k
    gen = np.where(step_alive, cfg.data_rate_bits_per_hour * dt / 3600.0 + cfg.data_per_km_bits * ds / 1e3, 0.0)
    # local solar time, unwrapped along each track (longitude held after death)
    lt_unw = local_time_unwrapped_h(hold_position(lat, lon, alive)[1], ut_unw)
    cap = pass_counts(lt_unw, cfg.orbiter_passes_per_sol, cfg.first_pass_ltst_h) * cfg.bits_per_pass
    relay_d = nearest_relay_km(lat, lon, relays, R)
    in_range = np.isfinite(relay_d) & (relay_d <= cfg.relay_range_km)
    cap = np.where(step_alive, cap + np.where(in_range, cfg.relay_rate_bits_per_s * dt, 0.0), 0.0)

    returned, lost, high, B = _storage(gen, cap, float(cfg.storage_capacity_bits))
    out = {"generated": gen.sum(axis=1), "returned": returned, "lost": lost, "high": high, "backlog": B,
           "life_h": np.where(alive.any(axis=1), (alive.sum(axis=1) - 1) * dt / 3600.0, 0.0),
           "dist_km": ds.sum(axis=1) / 1e3}
    if len(relays):
        rd = np.where(alive, relay_d, np.nan)
        cnt = alive.sum(axis=1)
        with np.errstate(invalid="ignore", all="ignore"):
            out["rel_min"] = np.where(cnt > 0, np.nanmin(np.where(alive, relay_d, np.inf), axis=1), np.nan)
            with warnings.catch_warnings():  # rovers without alive samples: NaN, silently
                warnings.simplefilter("ignore", RuntimeWarning)
                out["rel_median"] = np.nanmedian(rd, axis=1)
            out["rel_in"] = np.where(cnt > 0, (in_range & alive).sum(axis=1) / np.maximum(cnt, 1), np.nan)
        # per rover, so that totals over rovers do not depend on how rovers were split
        out["rel_sum"] = np.where(alive, relay_d, 0.0).sum(axis=1)
        out["rel_sq"] = np.where(alive, relay_d * relay_d, 0.0).sum(axis=1)
        out["rel_cnt"] = cnt.astype(np.int64)
        out["rel_max"] = np.where(alive, relay_d, -np.inf).max(axis=1)
        out["rel_in_cnt"] = (in_range & alive).sum(axis=1).astype(np.int64)
        vals = relay_d[alive]
        nb = int(math.pi * R / 1e3 / RELAY_HIST_BIN_KM) + 2
        out["rel_hist"] = np.bincount(np.minimum((vals / RELAY_HIST_BIN_KM).astype(np.int64), nb - 1), minlength=nb)
    return out


def telemetry_partial(result, cfg: TelemetryConfig | None = None, network: NetworkConfig | None = None,
                      chunk: int = 32) -> dict:
    """The per-rover part of the telemetry budget of the rovers of ``result`` (a run or one chunk of
    it), keyed by ``rover_index``; relays come from ``network.relays``. Each rover's numbers depend on
    its own track only, so :func:`merge_telemetry` of disjoint rover sets is exact. Rovers are
    processed in blocks of ``chunk``."""
    cfg = cfg if cfg is not None else result.params.metrics.telemetry
    network = network if network is not None else result.params.metrics.network
    R = result.params.planet.radius_m
    t, lat, lon, alive = track_arrays(result)
    n, m = lat.shape
    t0 = float(result.provenance.get("start_j2000_tt_days", 0.0))
    days = t0 + t / 86400.0
    ut_unw = 24.0 * np.asarray(marstime.mars_sol_date(days)) + np.asarray(marstime.equation_of_time_h(days))
    relays = tuple(network.relays)
    parts = [_telemetry_chunk(lat[s:s + chunk], lon[s:s + chunk], alive[s:s + chunk], t, ut_unw, cfg, relays, R)
             for s in range(0, max(n, 1), chunk)]
    out = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "rel_hist"}
    if "rel_hist" in parts[0]:
        out["rel_hist"] = np.sum([p["rel_hist"] for p in parts], axis=0)
    out["rover_index"] = np.asarray(result.rover_index, dtype=np.int64)
    return merge_telemetry([out])


def merge_telemetry(parts: list[dict]) -> dict:
    """Exact union of telemetry partials of disjoint rover sets (any order)."""
    if not parts:
        raise ValueError("merge_telemetry needs at least one partial")
    idx = np.concatenate([p["rover_index"] for p in parts])
    if np.unique(idx).size != idx.size:
        raise ValueError("telemetry partials share rovers")
    order = np.argsort(idx, kind="stable")
    out = {k: np.concatenate([p[k] for p in parts])[order] for k in parts[0] if k != "rel_hist"}
    if "rel_hist" in parts[0]:
        out["rel_hist"] = np.sum([p["rel_hist"] for p in parts], axis=0)
    return out


def telemetry_metrics(result, cfg: TelemetryConfig | None = None, network: NetworkConfig | None = None,
                      chunk: int = 32) -> dict:
    """Telemetry budget of a SwarmResult; relays come from ``network.relays``."""
    cfg = cfg if cfg is not None else result.params.metrics.telemetry
    network = network if network is not None else result.params.metrics.network
    return telemetry_summary(telemetry_partial(result, cfg, network, chunk), cfg, network)


def telemetry_summary(cat: dict, cfg: TelemetryConfig, network: NetworkConfig) -> dict:
    """The telemetry budget (module docstring) from a (merged) :func:`telemetry_partial`."""
    relays = tuple(network.relays)
    generated, returned, lost, high, B = (cat[k] for k in ("generated", "returned", "lost", "high", "backlog"))
    life_h, dist_km = cat["life_h"], cat["dist_km"]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(generated > 0, returned / generated, np.nan)
    link = None
    cntr = int(cat["rel_cnt"].sum()) if "rel_cnt" in cat else 0
    if relays and cntr:
        hist = cat["rel_hist"]
        mean = float(cat["rel_sum"].sum()) / cntr
        var = max(float(cat["rel_sq"].sum()) / cntr - mean * mean, 0.0) * cntr / max(cntr - 1, 1)
        link = {"nearest_relay_km": {"n": cntr, "avg": mean, "std": math.sqrt(var),
                                     "min": float(np.nanmin(cat["rel_min"])),
                                     "max": float(cat["rel_max"].max()),
                                     "median": _hist_quantile(hist, 0.5, RELAY_HIST_BIN_KM),
                                     "p90": _hist_quantile(hist, 0.9, RELAY_HIST_BIN_KM),
                                     "quantiles_note": f"median/p90 from a {RELAY_HIST_BIN_KM * 1e3:g} m histogram"},
                "fraction_of_time_in_range": float(cat["rel_in_cnt"].sum()) / cntr,
                "per_rover_min_km": cat["rel_min"].tolist(),
                "per_rover_median_km": cat["rel_median"].tolist(),
                "per_rover_fraction_in_range": cat["rel_in"].tolist()}
    tot_g = float(generated.sum())
    return {
        "definition": "bits generated per hour alive and per km travelled, stored, returned at orbiter passes "
                      "(fixed local times) and over a direct relay link in range; high-water = peak storage",
        "data_rate_bits_per_hour": cfg.data_rate_bits_per_hour, "data_per_km_bits": cfg.data_per_km_bits,
        "orbiter_passes_per_sol": cfg.orbiter_passes_per_sol, "bits_per_pass": cfg.bits_per_pass,
        "total_generated_bits": tot_g, "total_returned_bits": float(returned.sum()),
        "total_lost_bits": float(lost.sum()),
        "fraction_returned": float(returned.sum()) / tot_g if tot_g > 0 else float("nan"),
        "generated_bits_per_hour": float(tot_g / life_h.sum()) if life_h.sum() > 0 else float("nan"),
        "generated_bits_per_km": float(tot_g / dist_km.sum()) if dist_km.sum() > 0 else float("nan"),
        "per_rover_summary": {"generated_bits": _summary(generated), "returned_bits": _summary(returned),
                              "fraction_returned": _summary(frac[np.isfinite(frac)]),
                              "high_water_bits": _summary(high), "backlog_end_bits": _summary(B),
                              "lost_bits": _summary(lost)},
        "backlog_mb": _summary(B / 8e6),  # per-rover end-of-life backlog [MB = 10^6 bytes]
        "per_rover": {"generated_bits": generated.tolist(), "returned_bits": returned.tolist(),
                      "fraction_returned": frac.tolist(), "high_water_bits": high.tolist(),
                      "backlog_end_bits": B.tolist(), "lost_bits": lost.tolist()},
        "relay_link": link,
    }
