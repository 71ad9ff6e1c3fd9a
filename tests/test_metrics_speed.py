"""The optimised metrics and writers give the same numbers and bytes as the implementations they
replaced: the compiled HEALPix disc union against healpy disc by disc, the coverage partial and
summary against the previous per-rover healpy loop, tracks.geojson and stats.json byte for byte
against the previous writers (kept below, marked REFERENCE, as they were before the change)."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path

import healpy as hp
import numpy as np
import pytest

from sim_core import output
from sim_core.metrics._healpix import path_pixels
from sim_core.metrics.config import CoverageConfig
from sim_core.metrics.coverage import (PATH_STEP_FRACTION, CoveragePartial, coverage_partial, coverage_summary,
                                       latlon_to_vec, merge_coverage, resample_path, track_arrays)
from sim_core.metrics.mission import synthetic_result

R_M = 3389.5e3


# ------------------------------------------------------------------ REFERENCE implementations
# The code as it was before the optimisation (sim_core/metrics/coverage.py, sim_core/output.py),
# kept only here to compare against.

def _ref_rover_pixels(points, times, nside, radius_rad):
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


def _ref_combine(base, pix, tt, mult, owner):
    order = np.lexsort((tt, pix))
    pix, tt, mult, owner = pix[order], tt[order], mult[order], owner[order]
    start = np.flatnonzero(np.concatenate([[True], pix[1:] != pix[:-1]]))
    m = np.add.reduceat(mult, start)
    own = np.where(m == 1, np.maximum.reduceat(owner, start), -1)
    return CoveragePartial(base.nside, base.radius_rad, pix[start], tt[start], m, own, base.rover_index, base.rover_pixels)


def _ref_coverage_partial(result, cfg):
    radius_rad = cfg.footprint_radius_km * 1e3 / result.params.planet.radius_m
    step = PATH_STEP_FRACTION * radius_rad
    t, lat, lon, alive = track_arrays(result)
    pix_l, t_l, own_l = [], [], []
    counts = np.zeros(lat.shape[0], dtype=np.int64)
    for i in range(lat.shape[0]):
        ok = alive[i]
        if not ok.any():
            continue
        v = latlon_to_vec(lat[i, ok], lon[i, ok])
        pts, tp = resample_path(v, t[ok], step)
        p, tf = _ref_rover_pixels(pts, tp, cfg.nside, radius_rad)
        counts[i] = p.size
        pix_l.append(p)
        t_l.append(tf)
        own_l.append(np.full(p.size, int(result.rover_index[i]), dtype=np.int64))
    part = CoveragePartial(cfg.nside, radius_rad, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64),
                           np.zeros(0, np.int64), np.asarray(result.rover_index, dtype=np.int64), counts)
    if pix_l:
        ones = [np.ones(p.size, dtype=np.int64) for p in pix_l]
        part = _ref_combine(part, np.concatenate(pix_l), np.concatenate(t_l), np.concatenate(ones), np.concatenate(own_l))
    return part


def _ref_jsonable(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = dataclasses.asdict(obj)
    if isinstance(obj, Mapping):
        return {str(_ref_jsonable(k)): _ref_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    if isinstance(obj, (list, tuple)):
        return [_ref_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _ref_tracks_geojson_text(*, lat_deg, lon_deg, rover_id, distance_km, lifetime_sols, max_points_per_track=2000,
                             properties=None):
    lats, lons = np.atleast_2d(np.asarray(lat_deg, dtype=np.float64)), np.atleast_2d(np.asarray(lon_deg, dtype=np.float64))
    ids, dist, life = np.asarray(rover_id).ravel(), np.asarray(distance_km, float).ravel(), np.asarray(lifetime_sols, float).ravel()
    step = 1 if max_points_per_track is None else max(1, math.ceil(lats.shape[1] / max_points_per_track))
    features = []
    for r in range(lats.shape[0]):
        ok = np.flatnonzero(np.isfinite(lats[r]) & np.isfinite(lons[r]))
        keep = np.unique(np.r_[ok[::step], ok[-1:]]) if ok.size else ok
        pieces = [piece.tolist() for piece in output._antimeridian_pieces(lats[r, keep], lons[r, keep])]
        pieces = [p if len(p) > 1 else p * 2 for p in pieces]
        if not pieces:
            geom = None
        elif len(pieces) == 1:
            geom = {"type": "LineString", "coordinates": pieces[0]}
        else:
            geom = {"type": "MultiLineString", "coordinates": pieces}
        features.append({"type": "Feature", "id": int(ids[r]), "geometry": geom,
                         "properties": {"rover": int(ids[r]), "distance_km": _ref_jsonable(float(dist[r])),
                                        "lifetime_sols": _ref_jsonable(float(life[r]))}})
    doc = {"type": "FeatureCollection", "planet": "Mars", "crs_wkt": output._MARS_CRS_WKT,
           **_ref_jsonable(dict(properties or {})), "features": features}
    return json.dumps(doc, separators=(",", ":"), allow_nan=False)


# ------------------------------------------------------------------ runs to compare on

def _walks(n, m, seed, step_deg=0.05):
    """Random-walk tracks with NaN padding (rovers dying early), one across the north pole, one
    parked, some across the antimeridian."""
    rng = np.random.default_rng(seed)
    lat = np.clip(np.cumsum(rng.normal(0, step_deg, (n, m)), axis=1) + rng.uniform(-80, 80, (n, 1)), -89.9, 89.9)
    lon = np.cumsum(rng.normal(0, 3 * step_deg, (n, m)), axis=1) + rng.choice([179.9, -179.9, 0.01, 90.0], (n, 1))
    lat[0] = np.linspace(88.5, 89.99, m)  # towards the pole: discs containing it
    lon[0] = 30.0
    lat[1], lon[1] = 10.0, 20.0  # parked
    for i in range(2, n):
        lat[i, rng.integers(2, m):] = np.nan
    lat[3] = np.nan  # never alive
    lon[~np.isfinite(lat)] = np.nan
    return lat, lon


@pytest.mark.parametrize("seed,nside,radius_km", [(1, 1024, 10.0), (2, 256, 25.0), (3, 64, 150.0)])
def test_coverage_partial_and_summary_equal_the_reference(seed, nside, radius_km):
    lat, lon = _walks(12, 300, seed)
    r = synthetic_result(np.arange(300) * 600.0, lat, lon)
    cfg = dataclasses.replace(CoverageConfig(), nside=nside, footprint_radius_km=radius_km)
    new, ref = coverage_partial(r, cfg), _ref_coverage_partial(r, cfg)
    for f in ("pix", "t_first", "mult", "owner", "rover_index", "rover_pixels"):
        a, b = getattr(new, f), getattr(ref, f)
        assert a.dtype == b.dtype and np.array_equal(a, b), f
    assert coverage_summary(new, cfg, 299 * 600.0, R_M) == coverage_summary(ref, cfg, 299 * 600.0, R_M)
    # merged chunks: the (new) one-key merge equals the reference lexsort merge
    parts = [coverage_partial(synthetic_result(np.arange(300) * 600.0, lat[s], lon[s]), cfg) for s in (slice(0, 5), slice(5, 12))]
    parts[1].rover_index = parts[1].rover_index + 5
    parts[1].owner = np.where(parts[1].owner >= 0, parts[1].owner + 5, -1)
    merged = merge_coverage(parts)
    assert np.array_equal(merged.pix, ref.pix) and np.array_equal(merged.t_first, ref.t_first)
    assert np.array_equal(merged.mult, ref.mult) and np.array_equal(merged.owner, ref.owner)


@pytest.mark.parametrize("nside,radius", [(32, 0.3), (1024, 10e3 / R_M), (4096, 1e-4), (64, 0.05)])
def test_compiled_disc_query_is_healpy_disc_by_disc(nside, radius):
    rng = np.random.default_rng(nside)
    v = rng.normal(size=(300, 3))
    v[:20] = np.c_[1e-3 * rng.normal(size=(20, 2)), np.ones(20)]  # around the north pole
    v[20:40, 1] = 0.0  # on the 0 meridian
    v[40:60, 2] = 0.0  # on the equator
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for p in v:
        pix, _ = path_pixels(p[None], np.zeros(1), nside, radius)
        assert np.array_equal(pix, np.sort(hp.query_disc(nside, p, radius, inclusive=False)))
    # a union with the earliest time per pixel, as the reference gives it
    t = np.sort(rng.uniform(0, 100, v.shape[0]))
    a, b = path_pixels(v, t, nside, radius), _ref_rover_pixels(v, t, nside, radius)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # a path of discs a quarter radius apart (most pixels met again by the next disc), with times
    # in order, with ties and out of order
    lat, lon = np.radians(30.0 + np.cumsum(rng.normal(0, 0.1, 400)) * radius), np.cumsum(np.full(400, 0.25 * radius))
    path = np.c_[np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)]
    for times in (np.arange(400.0), np.repeat(np.arange(200.0), 2), rng.permutation(400).astype(float)):
        a, b = path_pixels(path, times, nside, radius), _ref_rover_pixels(path, times, nside, radius)
        assert a[0].size > 0 and np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def _track_kwargs(n, m, seed):
    rng = np.random.default_rng(seed)
    lat = np.cumsum(rng.normal(0, 0.8, (n, m)), axis=1) % 180 - 90
    lon = np.cumsum(rng.normal(0, 3, (n, m)), axis=1) + rng.uniform(-360, 360, (n, 1))  # antimeridian crossings
    lat[:, :5] = rng.choice([0.0, -0.0, 1e-5, -3e-5, 89.99999, 0.00012, -12.3], (n, 5))
    lon[:3, :] = 179.999996  # parked on the antimeridian
    for i in range(n):
        lat[i, rng.integers(1, m):] = np.nan  # NaN padding
    lat[7] = np.nan
    lon[8, 1:] = np.nan
    return dict(lat_deg=lat, lon_deg=lon, rover_id=np.arange(n) + 100, distance_km=rng.uniform(0, 1e3, n),
                lifetime_sols=np.where(np.arange(n) % 5 == 0, np.nan, 80.0),
                properties={"seed": 1, "x": np.float64(2.5), "y": [np.nan, 1]})


@pytest.mark.parametrize("n,m,max_points", [(40, 400, 2000), (25, 3000, 100), (12, 50, None)])
def test_tracks_geojson_bytes_equal_the_reference(tmp_path, n, m, max_points):
    kw = _track_kwargs(n, m, n)
    output.write_tracks_geojson(tmp_path / "t.geojson", max_points_per_track=max_points, **kw)
    text = (tmp_path / "t.geojson").read_text(encoding="utf-8")
    ref = _ref_tracks_geojson_text(max_points_per_track=max_points, **kw)
    assert '"geometry":null' in ref and ('"MultiLineString"' in ref or n < 25)  # crossings, NaN-only rover
    assert text == ref
    # and the public dict is what it was
    doc = output.tracks_geojson(max_points_per_track=max_points, **kw)
    assert json.dumps(doc, separators=(",", ":"), allow_nan=False) == ref


def test_coordinate_formatting_is_repr():
    vals = np.round(np.r_[np.random.default_rng(0).uniform(-180, 180, 20000), 0.0, -0.0, 1e-5, -9e-5, 1e-4,
                          -0.00012, 180.0, -180.0, 89.99999, 0.1, 0.30001], 5)
    if vals.size % 2:
        vals = vals[:-1]
    txt = output._coords_text([vals.reshape(-1, 2)], False)
    assert txt == json.dumps(vals.reshape(-1, 2).tolist(), separators=(",", ":"))


def test_write_json_bytes_equal_the_reference(tmp_path):
    @dataclasses.dataclass
    class D:
        a: float = float("nan")
        b: tuple = (1, 2.5)

    obj = {"a": np.arange(5.0), "b": [1, 2.5, float("nan"), np.float32(3), {"c": np.array([np.inf, 1.0])}],
           "d": (1, None, True, "s", Path("/x")), "e": np.arange(3), "f": np.array([True, False]), "g": D(),
           "h": np.float64(-np.inf), "i": np.array(2.0), "j": np.array([[1.0, np.nan], [2.0, 3.0]]), 7: "int key",
           "k": [[1.0, [float("inf"), np.int64(4)]]], "l": np.array(["x", "y"])}
    output.write_json(tmp_path / "s.json", obj)
    ref = json.dumps(_ref_jsonable(obj), indent=2, sort_keys=True, allow_nan=False) + "\n"
    assert (tmp_path / "s.json").read_text(encoding="utf-8") == ref


@pytest.mark.parametrize("nside", [1, 32, 1024, 4096])
def test_compiled_ang2pix_is_healpy(nside):
    from sim_core.metrics._healpix import ang2pix_lonlat, nside2resol

    assert nside2resol(nside) == hp.nside2resol(nside)
    lat_e, lon_e = np.arange(-90.0, 90.0 + 1e-9, 0.2), np.arange(0.0, 360.0 + 1e-9, 0.2)  # the coverage raster
    lat_c, lon_c = 0.5 * (lat_e[1:] + lat_e[:-1]), 0.5 * (lon_e[1:] + lon_e[:-1])
    lon = np.broadcast_to(lon_c, (lat_c.size, lon_c.size))
    lat = np.broadcast_to(lat_c[:, None], (lat_c.size, lon_c.size))
    assert np.array_equal(ang2pix_lonlat(nside, lon, lat), hp.ang2pix(nside, lon, lat, lonlat=True))
    rng = np.random.default_rng(nside)
    lon, lat = rng.uniform(-400, 400, 50000), rng.uniform(-90, 90, 50000)
    lat[:50], lat[50:100], lat[100:150] = 90.0, -90.0, 89.9999
    assert np.array_equal(ang2pix_lonlat(nside, lon, lat), hp.ang2pix(nside, lon, lat, lonlat=True))
