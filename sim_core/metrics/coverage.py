"""Footprint coverage of the swarm on an equal-area HEALPix grid.

Definition. A HEALPix pixel (RING scheme, N_side from :class:`~.config.CoverageConfig`,
Gorski et al. 2005, ApJ 622, 759: 12 N_side^2 pixels of exactly equal area) is *covered* by a
rover when the pixel centre lies within the footprint radius r of the rover's path. The path
is the decimated track joined by great circles (samples are at most a few km apart; a rover's
samples end at its first NaN). Everything is done with 3-D unit vectors, so the poles and the
antimeridian need no special cases.

Algorithm (cost linear in path length). Each path is resampled at arc-length spacing
delta = r / 4 (:data:`PATH_STEP_FRACTION`), plus both end points; the union of the discs of
radius r at those points (``healpy.query_disc``, pixel centres inside) is the covered set. The
union of discs misses thin lens-shaped slivers between neighbouring discs: their area relative
to the exact swept band of half-width r is about (delta / 2r)^2 / 6 = 0.26 %, well inside the
1 % target (tested against a brute-force point-to-path distance on every pixel). Stationary
periods add no points. The first time each pixel is covered is kept (the time of the earliest
resampled point whose disc contains it), so coverage versus time comes for free.

The per-chunk result is a :class:`CoveragePartial` (sorted pixel set, first-visit time,
number of rovers covering each pixel, the single owner where exactly one rover does, per-rover
pixel counts); :func:`merge_coverage` combines partials of disjoint rover sets exactly, so a run
split into chunks gives the same coverage as the unsplit run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from ._healpix import path_pixels
from .config import CoverageConfig

__all__ = ["PATH_STEP_FRACTION", "CoveragePartial", "latlon_to_vec", "vec_to_latlon", "resample_path",
           "great_circle_distance_rad", "coverage_partial", "merge_coverage", "region_pixel_count",
           "region_mask", "coverage_summary", "coverage_metrics", "track_arrays", "unit_vectors_and_steps", "step_angles"]

#: Resampling step along the path as a fraction of the footprint radius [-].
PATH_STEP_FRACTION = 0.25
#: Rovers whose unit vectors are computed at once in coverage_partial (9 MB at 12 000 samples:
#: small blocks reuse the same memory; fresh pages are costly here, ~50 ms per 10 MB).
_BLOCK = 32


# ---------------------------------------------------------------- spherical geometry

def latlon_to_vec(lat_deg, lon_deg) -> np.ndarray:
    """Unit vectors (..., 3) of latitude/east longitude [deg] (NaN in, NaN out)."""
    la = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lo = np.radians(np.asarray(lon_deg, dtype=np.float64))
    c = np.cos(la)
    return np.stack([c * np.cos(lo), c * np.sin(lo), np.sin(la)], axis=-1)


def vec_to_latlon(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Latitude [deg N] and east longitude in [0, 360) [deg] of vectors (..., 3)."""
    v = np.asarray(v, dtype=np.float64)
    lat = np.degrees(np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1])))
    lon = np.mod(np.degrees(np.arctan2(v[..., 1], v[..., 0])), 360.0)
    return lat, lon


def great_circle_distance_rad(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Central angle between unit vectors a and b (broadcast over leading axes) [rad];
    atan2(|a x b|, a.b) is accurate at all separations."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))


@nb.njit(cache=True, inline="always")
def _unit_vector(lat_deg, lon_deg):
    k = math.pi / 180.0
    la = lat_deg * k
    lo = lon_deg * k
    c = math.cos(la)
    return c * math.cos(lo), c * math.sin(lo), math.sin(la)


@nb.njit(cache=True, inline="always")
def _step_angle(a0, a1, a2, b0, b1, b2):
    # atan2(|a x b|, a.b), the cross product and sums as numpy forms them
    c0 = a1 * b2 - a2 * b1
    c1 = a2 * b0 - a0 * b2
    c2 = a0 * b1 - a1 * b0
    return math.atan2(math.sqrt(c0 * c0 + c1 * c1 + c2 * c2), a0 * b0 + a1 * b1 + a2 * b2)


@nb.njit(cache=True, nogil=True)
def unit_vectors_and_steps(lat_deg, lon_deg):
    """(``latlon_to_vec(lat, lon)``, ``great_circle_distance_rad(v[:, :-1], v[:, 1:])``) of tracks
    (n, m) [deg] in one compiled pass: the same operations in the same order (libm's sin, cos and
    atan2; the cross product and sums as numpy forms them), so the same values bit for bit
    (tests/test_metrics_coverage.py), without the (n, m, 3) temporaries of each numpy step."""
    n, m = lat_deg.shape
    v = np.empty((n, m, 3))
    seg = np.empty((n, max(m - 1, 0)))
    for i in range(n):
        for j in range(m):
            v[i, j, 0], v[i, j, 1], v[i, j, 2] = _unit_vector(lat_deg[i, j], lon_deg[i, j])
        for j in range(m - 1):
            seg[i, j] = _step_angle(v[i, j, 0], v[i, j, 1], v[i, j, 2], v[i, j + 1, 0], v[i, j + 1, 1], v[i, j + 1, 2])
    return v, seg


@nb.njit(cache=True, nogil=True)
def step_angles(lat_deg, lon_deg):
    """The step angles of :func:`unit_vectors_and_steps` alone (n, m - 1) [rad], the same values,
    without storing the vectors (the telemetry budget needs only the distances)."""
    n, m = lat_deg.shape
    seg = np.empty((n, max(m - 1, 0)))
    for i in range(n):
        if m == 0:
            continue
        a0, a1, a2 = _unit_vector(lat_deg[i, 0], lon_deg[i, 0])
        for j in range(m - 1):
            b0, b1, b2 = _unit_vector(lat_deg[i, j + 1], lon_deg[i, j + 1])
            seg[i, j] = _step_angle(a0, a1, a2, b0, b1, b2)
            a0, a1, a2 = b0, b1, b2
    return seg


def track_arrays(result) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(time_s, lat_deg, lon_deg, alive) as float64 arrays of a SwarmResult; alive = finite sample."""
    lat = np.asarray(result.track_lat_deg, dtype=np.float64)
    lon = np.asarray(result.track_lon_deg, dtype=np.float64)
    alive = np.isfinite(lat) & np.isfinite(lon)
    return np.asarray(result.time_s, dtype=np.float64), lat, lon, alive


def resample_path(v: np.ndarray, t: np.ndarray, step_rad: float, seg: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Points at arc-length spacing ``step_rad`` along the great-circle polyline through the unit
    vectors ``v`` (m, 3) at times ``t`` (m,), always including both ends.

    Returns (points (k, 3), times (k,)); a point's time is the *earliest* time the path is there
    (a stationary spell maps to its first sample). ``seg``: the segment angles, when already
    computed (``great_circle_distance_rad(v[:-1], v[1:])``)."""
    v = np.asarray(v, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    if v.shape[0] <= 1:
        return v.copy(), t.copy()
    a, b = v[:-1], v[1:]
    seg = great_circle_distance_rad(a, b) if seg is None else seg
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    n = int(math.floor(total / step_rad))
    targets = np.arange(n + 1) * step_rad
    if total - targets[-1] > 1e-12 * max(1.0, total):
        targets = np.append(targets, total)
    k = np.clip(np.searchsorted(s, targets, side="left") - 1, 0, len(seg) - 1)
    th = seg[k]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.where(th > 0, (targets - s[k]) / th, 0.0)
    u = np.clip(u, 0.0, 1.0)
    sin_th = np.sin(th)
    small = sin_th < 1e-9
    with np.errstate(invalid="ignore", divide="ignore"):
        wa = np.where(small, 1.0 - u, np.sin((1.0 - u) * th) / np.where(small, 1.0, sin_th))
        wb = np.where(small, u, np.sin(u * th) / np.where(small, 1.0, sin_th))
    p = wa[:, None] * a[k] + wb[:, None] * b[k]
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    times = t[k] + u * (t[k + 1] - t[k])
    return p, times


@nb.njit(cache=True, nogil=True)
def _resample_prefix(v, t, seg, step_rad):
    """:func:`resample_path` compiled, for a path whose segment angles ``seg`` are given: the same
    floating-point operations in the same order (libm's sin, sequential sums), so the same points
    and times bit for bit, without ~20 numpy calls per rover (tests/test_metrics_coverage.py)."""
    m = v.shape[0]
    nseg = m - 1
    s = np.empty(m)
    s[0] = 0.0
    acc = 0.0
    for i in range(nseg):
        acc += seg[i]
        s[i + 1] = acc
    total = s[m - 1]
    n = int(math.floor(total / step_rad))
    last = n * step_rad
    extra = total - last > 1e-12 * max(1.0, total)
    kk = n + 1 + (1 if extra else 0)
    pts = np.empty((kk, 3))
    times = np.empty(kk)
    j = 0  # searchsorted(s, target, "left"): targets increase, so the search only moves forward
    for q in range(kk):
        target = q * step_rad if q <= n else total
        while j < m and s[j] < target:
            j += 1
        k = min(max(j - 1, 0), nseg - 1)
        th = seg[k]
        u = (target - s[k]) / th if th > 0 else 0.0
        u = min(max(u, 0.0), 1.0)
        sin_th = math.sin(th)
        if sin_th < 1e-9:
            wa = 1.0 - u
            wb = u
        else:
            wa = math.sin((1.0 - u) * th) / sin_th
            wb = math.sin(u * th) / sin_th
        x = wa * v[k, 0] + wb * v[k + 1, 0]
        y = wa * v[k, 1] + wb * v[k + 1, 1]
        z = wa * v[k, 2] + wb * v[k + 1, 2]
        nrm = math.sqrt(x * x + y * y + z * z)
        pts[q, 0] = x / nrm
        pts[q, 1] = y / nrm
        pts[q, 2] = z / nrm
        times[q] = t[k] + u * (t[k + 1] - t[k])
    return pts, times


# ---------------------------------------------------------------- partial (mergeable) coverage

@dataclass
class CoveragePartial:
    """Coverage of a set of rovers (one chunk or the whole run).

    pix : sorted unique covered pixels (RING); t_first : first time each is covered [s];
    mult : number of rovers covering each; owner : the rover index where mult == 1, else -1;
    rover_index, rover_pixels : per-rover count of covered pixels; nside, radius_rad, npix.
    """

    nside: int
    radius_rad: float
    pix: np.ndarray
    t_first: np.ndarray
    mult: np.ndarray
    owner: np.ndarray
    rover_index: np.ndarray
    rover_pixels: np.ndarray

    @property
    def npix(self) -> int:
        return 12 * self.nside * self.nside


def _rover_pixels(points: np.ndarray, times: np.ndarray, nside: int, radius_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """Unique pixels within ``radius_rad`` of any point and the earliest time of each."""
    import healpy as hp  # imported on use: 1.5 s, and the coverage itself no longer needs it

    if points.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    lists = [hp.query_disc(nside, p, radius_rad, inclusive=False) for p in points]
    counts = np.fromiter((x.size for x in lists), dtype=np.int64, count=len(lists))
    if counts.sum() == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    pix = np.concatenate(lists).astype(np.int64)
    tt = np.repeat(times, counts)
    order = np.lexsort((tt, pix))
    pix, tt = pix[order], tt[order]
    first = np.concatenate([[True], pix[1:] != pix[:-1]])
    return pix[first], tt[first]


def coverage_partial(result, cfg: CoverageConfig | None = None, planet_radius_m: float | None = None) -> CoveragePartial:
    """Coverage of the rovers of ``result`` (a SwarmResult or a chunk of one)."""
    cfg = cfg if cfg is not None else result.params.metrics.coverage
    radius_m = planet_radius_m if planet_radius_m is not None else result.params.planet.radius_m
    radius_rad = cfg.footprint_radius_km * 1e3 / radius_m
    step = PATH_STEP_FRACTION * radius_rad
    t, lat, lon, alive = track_arrays(result)
    pix_l, t_l, own_l = [], [], []
    counts = np.zeros(lat.shape[0], dtype=np.int64)
    # Elementwise work for all rovers at once (the same values as rover by rover): unit vectors
    # and, where every rover's alive samples are a prefix of its track (a rover ends at its first
    # NaN), the segment angles; per-rover numpy calls on short arrays cost more than the maths.
    n_ok = alive.sum(axis=1)
    prefix = bool(np.all(alive == (np.arange(lat.shape[1])[None, :] < n_ok[:, None])))
    for i in range(lat.shape[0]):
        if i % _BLOCK == 0:  # blocks of rovers bound the memory of a large run
            blk = slice(i, i + _BLOCK)
            v_all, seg_all = unit_vectors_and_steps(lat[blk], lon[blk])
            if not (prefix and lat.shape[1] > 1):
                seg_all = None
        ok = alive[i]
        if not n_ok[i]:
            continue
        j = i % _BLOCK
        if seg_all is not None:
            k = int(n_ok[i])
            pts, tp = (_resample_prefix(v_all[j, :k], t[:k], seg_all[j, :k - 1], step) if k > 1
                       else (v_all[j, :k].copy(), t[:k].copy()))
        else:
            pts, tp = resample_path(v_all[j, ok], t[ok], step)
        # compiled, healpy's pixels exactly (sim_core.metrics._healpix); _rover_pixels is the reference
        p, tf = path_pixels(pts, tp, cfg.nside, radius_rad)
        counts[i] = p.size
        pix_l.append(p)
        t_l.append(tf)
        own_l.append(np.full(p.size, int(result.rover_index[i]), dtype=np.int64))
    part = CoveragePartial(cfg.nside, radius_rad, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64),
                           np.zeros(0, np.int64), np.asarray(result.rover_index, dtype=np.int64), counts)
    if pix_l:
        ones = [np.ones(p.size, dtype=np.int64) for p in pix_l]
        part = _combine(part, np.concatenate(pix_l), np.concatenate(t_l), np.concatenate(ones), np.concatenate(own_l))
    return part


def _combine(base: CoveragePartial, pix, tt, mult, owner) -> CoveragePartial:
    # one sort key: the earliest time per pixel is a min-reduction (it was the first of a
    # lexsort by (pixel, time): the same value, at a third of the cost)
    order = np.argsort(pix, kind="stable")
    pix, tt, mult, owner = pix[order], tt[order], mult[order], owner[order]
    start = np.flatnonzero(np.concatenate([[True], pix[1:] != pix[:-1]])) if pix.size else np.zeros(0, np.intp)
    if not pix.size:
        return CoveragePartial(base.nside, base.radius_rad, pix, tt, mult, owner, base.rover_index, base.rover_pixels)
    m = np.add.reduceat(mult, start)
    own = np.where(m == 1, np.maximum.reduceat(owner, start), -1)
    return CoveragePartial(base.nside, base.radius_rad, pix[start], np.minimum.reduceat(tt, start), m, own,
                           base.rover_index, base.rover_pixels)


def merge_coverage(parts: list[CoveragePartial]) -> CoveragePartial:
    """Exact union of partials over disjoint rover sets (same N_side and footprint)."""
    if not parts:
        raise ValueError("merge_coverage needs at least one partial")
    if len({(p.nside, p.radius_rad) for p in parts}) != 1:
        raise ValueError("coverage partials differ in nside or footprint radius")
    idx = np.concatenate([p.rover_index for p in parts])
    order = np.argsort(idx, kind="stable")
    if np.unique(idx).size != idx.size:
        raise ValueError("coverage partials share rovers")
    base = CoveragePartial(parts[0].nside, parts[0].radius_rad, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64),
                           np.zeros(0, np.int64), idx[order], np.concatenate([p.rover_pixels for p in parts])[order])
    return _combine(base, np.concatenate([p.pix for p in parts]), np.concatenate([p.t_first for p in parts]),
                    np.concatenate([p.mult for p in parts]), np.concatenate([p.owner for p in parts]))


# ---------------------------------------------------------------- regions

def _lon_interval(cfg: CoverageConfig) -> tuple[float, float]:
    """(start in [0, 360), width in (0, 360]) of the box's longitude interval [deg]."""
    span = cfg.lon_max_deg - cfg.lon_min_deg
    if span >= 360.0:
        return 0.0, 360.0
    return cfg.lon_min_deg % 360.0, span % 360.0 or 360.0


def region_mask(pix: np.ndarray, nside: int, cfg: CoverageConfig) -> np.ndarray:
    """True for the pixels (RING) whose centres lie in the configured region."""
    pix = np.asarray(pix, dtype=np.int64)
    if cfg.region == "global":
        return np.ones(pix.shape, dtype=bool)
    import healpy as hp

    theta, phi = hp.pix2ang(nside, pix)
    lat = 90.0 - np.degrees(theta)
    m = (lat >= cfg.lat_min_deg) & (lat <= cfg.lat_max_deg)
    if cfg.region == "box":
        a, w = _lon_interval(cfg)
        m &= np.mod(np.degrees(phi) - a, 360.0) <= w
    return m


def region_pixel_count(nside: int, cfg: CoverageConfig) -> int:
    """Number of pixels whose centres lie in the region, counted ring by ring (exact, no pixel list)."""
    npix = 12 * nside * nside
    if cfg.region == "global":
        return npix
    import healpy as hp

    rings = np.arange(1, 4 * nside)
    _start, ringpix, costheta, _sin, shifted = hp.ringinfo(nside, rings)
    lat = np.degrees(np.arcsin(np.clip(costheta, -1.0, 1.0)))
    sel = (lat >= cfg.lat_min_deg) & (lat <= cfg.lat_max_deg)
    n = ringpix[sel].astype(np.int64)
    if cfg.region == "band":
        return int(n.sum())
    a, w = _lon_interval(cfg)
    if w >= 360.0:
        return int(n.sum())
    off = np.where(shifted[sel], 0.5, 0.0)
    d = 360.0 / n  # pixel centres at phi_j = (j + off) d
    lo = np.ceil(a / d - off - 1e-9)
    hi = np.floor((a + w) / d - off + 1e-9)
    return int(np.minimum(np.maximum(hi - lo + 1, 0), n).sum())


# ---------------------------------------------------------------- summaries

def _summary(x: np.ndarray) -> dict:
    x = np.asarray(x, dtype=float)
    n = x.size
    if n == 0:
        return {"n": 0, "avg": float("nan"), "std": float("nan"), "min": float("nan"), "max": float("nan"),
                "ci95_low": float("nan"), "ci95_high": float("nan")}
    mean = float(x.mean())
    sd = float(x.std(ddof=1)) if n > 1 else 0.0
    half = 1.959963984540054 * sd / math.sqrt(n) if n > 1 else float("nan")
    return {"n": n, "avg": mean, "std": sd, "min": float(x.min()), "max": float(x.max()),
            "ci95_low": mean - half, "ci95_high": mean + half}


def coverage_summary(part: CoveragePartial, cfg: CoverageConfig, t_end_s: float, planet_radius_m: float) -> dict:
    """Coverage numbers from a (merged) partial: union fraction global and in the region,
    coverage versus time, per-rover area and unique contribution, overlap."""
    from ..constants import SOL_S

    r_km = planet_radius_m / 1e3
    pix_area = 4.0 * math.pi * r_km**2 / part.npix
    n_union = int(part.pix.size)
    in_region = region_mask(part.pix, part.nside, cfg)
    n_region = region_pixel_count(part.nside, cfg)
    n_reg_cov = int(in_region.sum())
    t_grid = np.linspace(0.0, max(t_end_s, 0.0), cfg.n_time_points)
    tg_sorted = np.sort(part.t_first)
    tr_sorted = np.sort(part.t_first[in_region])
    per_rover = part.rover_pixels.astype(float)
    # unique contribution per rover (pixels no other rover covers), aligned with rover_index
    uniq = np.zeros(part.rover_index.size)
    if (part.owner >= 0).any():
        owners, cnt = np.unique(part.owner[part.owner >= 0], return_counts=True)
        pos = np.searchsorted(part.rover_index, owners)
        uniq[pos] = cnt
    total = float(per_rover.sum())
    return {
        "definition": "pixel covered when its centre is within footprint_radius_km of the path; "
                      "fractions are of the HEALPix pixels (equal area) globally / in the region",
        "nside": part.nside, "npix": part.npix, "pixel_area_km2": pix_area,
        "pixel_size_km": math.sqrt(pix_area), "footprint_radius_km": part.radius_rad * r_km,
        "path_step_km": PATH_STEP_FRACTION * part.radius_rad * r_km,
        "union_pixels": n_union, "union_area_km2": n_union * pix_area,
        "global_fraction": n_union / part.npix,
        "region": {"kind": cfg.region, "lat_min_deg": cfg.lat_min_deg, "lat_max_deg": cfg.lat_max_deg,
                   "lon_min_deg": cfg.lon_min_deg, "lon_max_deg": cfg.lon_max_deg,
                   "n_pixels": n_region, "area_km2": n_region * pix_area, "covered_pixels": n_reg_cov,
                   "fraction": n_reg_cov / n_region if n_region else float("nan")},
        "overlap": total / n_union if n_union else float("nan"),
        "per_rover": {"area_km2": _summary(per_rover * pix_area),
                      "unique_area_km2": _summary(uniq * pix_area),
                      "area_km2_values": (per_rover * pix_area).tolist(),
                      "unique_area_km2_values": (uniq * pix_area).tolist()},
        "vs_time": {"time_sols": (t_grid / SOL_S).tolist(),
                    "global_fraction": (np.searchsorted(tg_sorted, t_grid, side="right") / part.npix).tolist(),
                    "region_fraction": (np.searchsorted(tr_sorted, t_grid, side="right") / n_region).tolist()
                    if n_region else []},
    }


def coverage_metrics(result, cfg: CoverageConfig | None = None) -> dict:
    """Coverage summary of a SwarmResult (see :func:`coverage_summary`)."""
    cfg = cfg if cfg is not None else result.params.metrics.coverage
    part = coverage_partial(result, cfg)
    t_end = float(result.time_s[-1]) if len(result.time_s) else 0.0
    return coverage_summary(part, cfg, t_end, result.params.planet.radius_m)
