"""Reachability of target sites and the Wilson score interval.

A rover *reaches* a target (lat, lon, radius) when its path (track samples joined by straight
segments between consecutive samples, evaluated with 3-D chords: for segments of a few km the
chord is within metres of the great circle) comes within the radius of the site. The
*first-arrival time* is the first instant the path enters the disc (solved exactly on the
segment, a quadratic in the segment parameter); it is 0 for a rover that spawns inside.

Per target: the fraction of rovers that reach it with a Wilson 95 % interval, the distribution
of first-arrival times among those that do (mean with a normal interval, median with the
distribution-free binomial interval, quantiles) and the CDF P(T <= t) over all rovers on a time
grid, each point with its Wilson interval; plus each rover's closest approach.
"""

from __future__ import annotations

import math

import numpy as np

from ..constants import SOL_S
from .config import ReachabilityConfig
from .coverage import _summary, latlon_to_vec, track_arrays

__all__ = ["Z95", "wilson_interval", "quantile_ci", "first_arrival", "reachability_metrics", "reachability_partial",
           "merge_reachability", "reachability_summary"]

#: Two-sided 95 % standard normal quantile.
Z95 = 1.959963984540054


def wilson_interval(k, n, z: float = Z95) -> tuple[np.ndarray | float, np.ndarray | float]:
    """Wilson score interval for a binomial proportion k/n (Wilson 1927).

    centre = (p + z^2/2n) / (1 + z^2/n), half = z / (1 + z^2/n) * sqrt(p(1-p)/n + z^2/4n^2).
    Returns (low, high); NaN where n == 0."""
    k = np.asarray(k, dtype=float)
    n = np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        z2 = z * z
        den = 1.0 + z2 / n
        centre = (p + z2 / (2 * n)) / den
        half = z / den * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
        lo, hi = np.clip(centre - half, 0, 1), np.clip(centre + half, 0, 1)
    lo = np.where(n > 0, np.where(k <= 0, 0.0, lo), np.nan)  # exact ends for k = 0 and k = n
    hi = np.where(n > 0, np.where(k >= n, 1.0, hi), np.nan)
    if lo.ndim == 0:
        return float(lo), float(hi)
    return lo, hi


def quantile_ci(x: np.ndarray, q: float = 0.5, conf: float = 0.95) -> tuple[float, float]:
    """Distribution-free interval for the q-quantile from order statistics (binomial ranks);
    NaN bounds where the sample is too small for the requested confidence."""
    x = np.sort(np.asarray(x, dtype=float))
    n = x.size
    if n == 0:
        return float("nan"), float("nan")
    from scipy import stats as _st  # on use: 1.4 s to import, and only targets need it

    a = (1 - conf) / 2
    lo_r = int(_st.binom.ppf(a, n, q))  # rank (1-based) of the lower bound
    hi_r = int(_st.binom.ppf(1 - a, n, q)) + 1
    lo = x[lo_r - 1] if lo_r >= 1 else float("nan")
    hi = x[hi_r - 1] if hi_r <= n else float("nan")
    return float(lo), float(hi)


def first_arrival(result, lat_deg: float, lon_deg: float, radius_km: float,
                  planet_radius_m: float | None = None, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """(first-arrival time [s], NaN if never; closest approach [km]) of each rover to a site."""
    R = planet_radius_m if planet_radius_m is not None else result.params.planet.radius_m
    t, lat, lon, alive = track_arrays(result)
    c = latlon_to_vec(lat_deg, lon_deg)
    ang = radius_km * 1e3 / R
    rho2 = (2.0 * math.sin(min(ang, math.pi) / 2.0)) ** 2  # squared chord of the radius
    n = lat.shape[0]
    t_arr = np.full(n, np.nan)
    dmin = np.full(n, np.nan)
    for s in range(0, n, chunk):
        sl = slice(s, min(n, s + chunk))
        with np.errstate(invalid="ignore", divide="ignore"):
            t_arr[sl], dmin[sl] = _arrival_chunk(t, latlon_to_vec(lat[sl], lon[sl]), alive[sl], c, rho2, R)
    return t_arr, dmin


def _arrival_chunk(t, v, ok, c, rho2, R):
    """First-arrival time and closest approach for a chunk of rovers (v: (r, m, 3), ok: alive)."""
    w = v - c
    d2pt = np.where(ok, np.sum(w * w, axis=-1), np.inf)
    if v.shape[1] >= 2:
        a, b = v[:, :-1], v[:, 1:]
        seg_ok = ok[:, :-1] & ok[:, 1:]
        dvec = b - a
        wa = a - c
        A = np.sum(dvec * dvec, axis=-1)
        B = np.sum(dvec * wa, axis=-1)
        C = np.sum(wa * wa, axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            u_star = np.clip(np.where(A > 0, -B / A, 0.0), 0.0, 1.0)
        d2seg = np.where(seg_ok, A * u_star**2 + 2 * B * u_star + C, np.inf)
        hit = seg_ok & (d2seg <= rho2)
        # entry parameter: smallest root of A u^2 + 2 B u + C - rho2 = 0 (0 when starting inside)
        disc = np.maximum(B * B - A * (C - rho2), 0.0)
        with np.errstate(invalid="ignore", divide="ignore"):
            u_in = np.where(C <= rho2, 0.0, np.where(A > 0, (-B - np.sqrt(disc)) / A, 0.0))
        u_in = np.clip(np.nan_to_num(u_in), 0.0, 1.0)
        any_hit = hit.any(axis=1)
        k = np.argmax(hit, axis=1)
        rows = np.arange(hit.shape[0])
        tk = t[k] + u_in[rows, k] * (t[np.minimum(k + 1, t.size - 1)] - t[k])
        t_arr = np.where(any_hit, tk, np.nan)
        # closest approach: the chord's closest point projected back onto the sphere
        kmin = np.argmin(d2seg, axis=1)
        rows = np.arange(kmin.size)
        q = a[rows, kmin] + u_star[rows, kmin, None] * dvec[rows, kmin]
        q /= np.linalg.norm(q, axis=-1, keepdims=True)
        dq = q - c
        d2 = np.where(np.isfinite(d2seg[rows, kmin]), np.sum(dq * dq, axis=-1), np.inf)
        d2 = np.minimum(d2, d2pt.min(axis=1))
    else:
        d2 = d2pt.min(axis=1)
        t_arr = np.where(d2 <= rho2, t[0], np.nan)
    # single-sample rovers (no valid segment): the point test
    lone = ok.sum(axis=1) == 1
    if lone.any():
        idx0 = np.argmax(ok, axis=1)
        t_arr = np.where(lone, np.where(d2pt.min(axis=1) <= rho2, t[idx0], np.nan), t_arr)
    chord = np.sqrt(np.where(np.isfinite(d2), d2, np.nan))
    return t_arr, 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0)) * R / 1e3


def _target_summary(t_arr: np.ndarray, dmin: np.ndarray, n_rovers: int, t_end: float, step_s: float) -> dict:
    reached = np.isfinite(t_arr)
    k = int(reached.sum())
    lo, hi = wilson_interval(k, n_rovers)
    ts = t_arr[reached] / SOL_S
    grid = np.arange(0.0, t_end + step_s * 0.5, step_s) if t_end > 0 else np.zeros(1)
    cnt = np.searchsorted(np.sort(t_arr[reached]), grid, side="right")
    clo, chi = wilson_interval(cnt, np.full(cnt.shape, n_rovers))
    med_lo, med_hi = quantile_ci(ts, 0.5)
    arrival = _summary(ts)
    arrival.update({"median": float(np.median(ts)) if k else float("nan"), "median_ci95_low": med_lo,
                    "median_ci95_high": med_hi,
                    "p10": float(np.quantile(ts, 0.1)) if k else float("nan"),
                    "p90": float(np.quantile(ts, 0.9)) if k else float("nan")})
    return {
        "n": n_rovers, "n_reached": k, "fraction": k / n_rovers if n_rovers else float("nan"),
        "fraction_ci95_low": lo, "fraction_ci95_high": hi,
        "first_arrival_sols": arrival,
        "first_arrival_sols_values": ts.tolist(),
        "cdf": {"time_sols": (grid / SOL_S).tolist(), "fraction": (cnt / max(n_rovers, 1)).tolist(),
                "ci95_low": np.asarray(clo).tolist(), "ci95_high": np.asarray(chi).tolist()},
        "closest_approach_km": _summary(dmin[np.isfinite(dmin)]),
    }


def reachability_partial(result, cfg: ReachabilityConfig | None = None) -> dict:
    """Per-target first-arrival times [s] and closest approaches [km] of the rovers of ``result``
    (a run or one chunk of it): ``{"rover_index": (n,), "t_arr": (n_targets, n), "dmin": (n_targets, n)}``;
    :func:`merge_reachability` of disjoint rover sets is exact."""
    cfg = cfg if cfg is not None else result.params.metrics.reachability
    n = int(np.asarray(result.track_lat_deg).shape[0])
    t_arr, dmin = np.full((len(cfg.targets), n), np.nan), np.full((len(cfg.targets), n), np.nan)
    for i, (la, lo, rad) in enumerate(cfg.targets):
        t_arr[i], dmin[i] = first_arrival(result, la, lo, rad)
    return merge_reachability([{"rover_index": np.asarray(result.rover_index, dtype=np.int64),
                                "t_arr": t_arr, "dmin": dmin}])


def merge_reachability(parts: list[dict]) -> dict:
    """Exact union of reachability partials of disjoint rover sets (any order)."""
    if not parts:
        raise ValueError("merge_reachability needs at least one partial")
    idx = np.concatenate([p["rover_index"] for p in parts])
    if np.unique(idx).size != idx.size:
        raise ValueError("reachability partials share rovers")
    order = np.argsort(idx, kind="stable")
    return {"rover_index": idx[order], **{k: np.concatenate([p[k] for p in parts], axis=1)[:, order]
                                          for k in ("t_arr", "dmin")}}


def reachability_metrics(result, cfg: ReachabilityConfig | None = None) -> dict:
    """Per-target reachability summary (see the module docstring); ``targets`` is a list."""
    cfg = cfg if cfg is not None else result.params.metrics.reachability
    t_end = float(result.time_s[-1]) if len(result.time_s) else 0.0
    return reachability_summary(reachability_partial(result, cfg), cfg, t_end)


def reachability_summary(part: dict, cfg: ReachabilityConfig, t_end_s: float) -> dict:
    """Per-target reachability summary from a (merged) :func:`reachability_partial`; ``t_end_s`` is
    the end of the run's time axis [s] (the CDF's range)."""
    n = int(part["rover_index"].size)
    out = []
    for i, (la, lo, rad) in enumerate(cfg.targets):
        d = {"name": f"target_{i}", "lat_deg": la, "lon_deg": lo, "radius_km": rad}
        d.update(_target_summary(part["t_arr"][i], part["dmin"][i], n, t_end_s, cfg.cdf_step_sols * SOL_S))
        out.append(d)
    return {"definition": "a rover reaches a target when its path comes within radius_km of the site; "
                          "intervals: Wilson 95 % for fractions, normal for the mean arrival time, "
                          "binomial order statistics for the median",
            "targets": out}
