"""HEALPix footprint coverage: analytic disc areas, overlap limits, brute force incl. the pole and
the antimeridian, region counts, merging of chunks, linear cost."""

import dataclasses
import math

import healpy as hp
import numpy as np
import pytest

from sim_core.metrics.config import CoverageConfig
from sim_core.metrics.coverage import (PATH_STEP_FRACTION, coverage_metrics, coverage_partial, latlon_to_vec,
                                       merge_coverage, region_mask, region_pixel_count, resample_path)
from sim_core.metrics.mission import synthetic_result

R_KM = 3389.5


def _result(lat, lon, dt=600.0, **cov):
    lat = np.atleast_2d(np.asarray(lat, float))
    lon = np.atleast_2d(np.asarray(lon, float))
    r = synthetic_result(np.arange(lat.shape[1]) * dt, lat, lon)
    cfg = dataclasses.replace(CoverageConfig(), **cov)
    return r, cfg


def _arc_distance(p, a, b):
    """Central angle from points p (k, 3) to great-circle arcs a->b (s, 3) -> (k, s)."""
    n = np.cross(a, b)
    nn = np.linalg.norm(n, axis=1)
    ok = nn > 1e-15
    n = np.where(ok[:, None], n / np.where(ok, nn, 1)[:, None], 0)
    dpa = np.arccos(np.clip(p @ a.T, -1, 1))
    dpb = np.arccos(np.clip(p @ b.T, -1, 1))
    sn = p @ n.T  # sin of the distance to the full great circle
    proj = p[:, None, :] - sn[..., None] * n[None]
    inside = (np.einsum("ksc,sc->ks", np.cross(a[None], proj), n) >= 0) & \
             (np.einsum("ksc,sc->ks", np.cross(proj, b[None]), n) >= 0) & ok[None]
    return np.where(inside, np.arcsin(np.clip(np.abs(sn), 0, 1)), np.minimum(dpa, dpb))


def _brute_force(lat, lon, nside, r_km):
    """Pixels whose centre is within r of the great-circle polyline (exact distance)."""
    ok = np.isfinite(lat)
    v = latlon_to_vec(lat[ok], lon[ok])
    rad = r_km / R_KM
    cand = np.unique(np.concatenate([hp.query_disc(nside, x, rad + 0.05, inclusive=True) for x in v]))
    p = np.stack(hp.pix2vec(nside, cand), axis=1)
    if len(v) == 1:
        d = np.arccos(np.clip(p @ v[0], -1, 1))
    else:
        d = _arc_distance(p, v[:-1], v[1:]).min(axis=1)
    return cand[d <= rad]


def test_stationary_rover_covers_the_disc_area():
    exact = 2 * math.pi * (1 - math.cos(100.0 / R_KM)) / (4 * math.pi)  # cap area / sphere
    for lat, lon in ((10.0, 20.0), (-33.0, 180.0), (47.0, 359.9)):
        r, cfg = _result(np.full(50, lat), np.full(50, lon), footprint_radius_km=100.0, nside=1024)
        out = coverage_metrics(r, cfg)
        assert out["global_fraction"] == pytest.approx(exact, rel=0.01)
        assert out["union_area_km2"] == pytest.approx(2 * math.pi * R_KM**2 * (1 - math.cos(100 / R_KM)), rel=0.01)
        assert out["overlap"] == 1.0
    # centred on the pole the disc edge runs along a HEALPix ring: the pixelisation error is at
    # most the boundary ring (4 i pixels in polar ring i)
    r, cfg = _result(np.full(50, 90.0), np.zeros(50), footprint_radius_km=100.0, nside=1024)
    out = coverage_metrics(r, cfg)
    i_ring = math.ceil(1024 * math.sqrt(3 * (1 - math.cos(100 / R_KM))))
    assert abs(out["union_pixels"] - exact * out["npix"]) <= 4 * i_ring


def test_overlap_far_apart_is_one_and_coincident_is_two():
    r, cfg = _result([[0.0] * 5, [0.0] * 5], [[0.0] * 5, [90.0] * 5], footprint_radius_km=50.0, nside=512)
    assert coverage_metrics(r, cfg)["overlap"] == 1.0
    r2, _ = _result([[5.0] * 5, [5.0] * 5], [[40.0] * 5, [40.0] * 5])
    out = coverage_metrics(r2, cfg)
    assert out["overlap"] == 2.0
    single = coverage_metrics(_result([[5.0] * 5], [[40.0] * 5])[0], cfg)
    assert out["union_pixels"] == single["union_pixels"]
    assert out["per_rover"]["unique_area_km2"]["max"] == 0.0  # each pixel seen by both


@pytest.mark.parametrize("name,lat,lon", [
    # across the north pole: up the 10 E meridian, down the 190 E one
    ("pole", np.concatenate([np.linspace(86.0, 89.9, 40), np.linspace(89.9, 86.0, 40)]),
     np.concatenate([np.full(40, 10.0), np.full(40, 190.0)])),
    # across the antimeridian, wrapping 179.5 -> -179.5 as the tracks store it (0..360 and signed mixed)
    ("antimeridian", np.linspace(-2.0, 2.0, 60), np.mod(np.linspace(178.0, 182.0, 60) + 180.0, 360.0) - 180.0),
    # a wiggly low-latitude track with a stationary spell
    ("wiggle", np.concatenate([np.full(10, 20.0), 20.0 + 0.5 * np.sin(np.linspace(0, 6, 70))]),
     np.concatenate([np.full(10, 300.0), np.linspace(300.0, 303.0, 70)])),
])
def test_matches_brute_force_within_one_percent(name, lat, lon):
    nside, r_km = 1024, 12.0
    r, cfg = _result(lat, lon, footprint_radius_km=r_km, nside=nside)
    part = coverage_partial(r, cfg)
    ref = _brute_force(lat, lon, nside, r_km)
    assert abs(part.pix.size - ref.size) / ref.size < 0.01, name
    sym = np.setxor1d(part.pix, ref).size
    assert sym / ref.size < 0.01, name
    assert np.setdiff1d(part.pix, ref).size == 0  # discs on the path never over-cover


def test_region_counts_match_pixel_centres():
    nside = 64
    all_pix = np.arange(12 * nside * nside)
    for cfg in (CoverageConfig(region="band", lat_min_deg=-30, lat_max_deg=45),
                CoverageConfig(region="box", lat_min_deg=-10, lat_max_deg=60, lon_min_deg=100, lon_max_deg=170),
                CoverageConfig(region="box", lat_min_deg=-80, lat_max_deg=80, lon_min_deg=350, lon_max_deg=10),
                CoverageConfig(region="box", lat_min_deg=0, lat_max_deg=90, lon_min_deg=-90, lon_max_deg=270),
                CoverageConfig(region="global")):
        assert region_pixel_count(nside, cfg) == int(region_mask(all_pix, nside, cfg).sum())


def test_region_fraction_and_time_curve():
    lat = np.full(200, 0.0)
    lon = np.linspace(0.0, 20.0, 200)
    r, cfg = _result(lat, lon, footprint_radius_km=20.0, nside=512, region="box", lat_min_deg=-5,
                     lat_max_deg=5, lon_min_deg=-5, lon_max_deg=10)
    out = coverage_metrics(r, cfg)
    # band of width 40 km along 10 deg of the box (592 km) + half a cap; box area from the pixel count
    reg = out["region"]
    expected_area = 40.0 * np.radians(10.0) * R_KM + math.pi * 20.0**2 / 2
    assert reg["covered_pixels"] * out["pixel_area_km2"] == pytest.approx(expected_area, rel=0.02)
    assert reg["fraction"] == pytest.approx(reg["covered_pixels"] / reg["n_pixels"])
    f = np.array(out["vs_time"]["global_fraction"])
    assert np.all(np.diff(f) >= 0) and f[-1] == pytest.approx(out["global_fraction"])
    assert f[0] > 0  # the spawn footprint is covered at t = 0
    mid = np.array(out["vs_time"]["region_fraction"])
    assert mid[-1] == pytest.approx(reg["fraction"])


def test_chunks_merge_to_the_whole_run():
    rng = np.random.default_rng(4)
    lat = np.cumsum(rng.normal(0, 0.05, (6, 300)), axis=1) + rng.uniform(-50, 50, (6, 1))
    lon = np.cumsum(rng.normal(0.02, 0.05, (6, 300)), axis=1) + rng.uniform(0, 360, (6, 1))
    lat[2, 150:] = np.nan  # one rover dies half-way
    r, cfg = _result(lat, lon, footprint_radius_km=15.0, nside=512)
    whole = coverage_partial(r, cfg)
    parts = []
    for sl in (slice(0, 2), slice(2, 5), slice(5, 6)):
        sub = dataclasses.replace(r, rover_index=r.rover_index[sl], track_lat_deg=r.track_lat_deg[sl],
                                  track_lon_deg=r.track_lon_deg[sl])
        parts.append(coverage_partial(sub, cfg))
    merged = merge_coverage(parts[::-1])
    for f in ("pix", "t_first", "mult", "owner", "rover_index", "rover_pixels"):
        assert np.array_equal(getattr(merged, f), getattr(whole, f)), f


def test_resampling_is_linear_in_path_length():
    step = PATH_STEP_FRACTION * 10.0 / R_KM
    for length_deg in (1.0, 2.0, 8.0):
        lon = np.linspace(0, length_deg, 500)
        v = latlon_to_vec(np.zeros(500), lon)
        pts, _ = resample_path(v, np.arange(500.0), step)
        assert pts.shape[0] == math.floor(np.radians(length_deg) / step) + 2
    # a stationary track gives one point, whatever its number of samples
    pts, tt = resample_path(latlon_to_vec(np.zeros(1000), np.zeros(1000)), np.arange(1000.0), step)
    assert pts.shape[0] == 1 and tt[0] == 0.0


def test_compiled_resampling_is_the_numpy_one_bit_for_bit():
    """coverage_partial resamples with a compiled copy of resample_path: same points, same times,
    on random walks of every scale, stationary spells and two-sample paths."""
    from sim_core.metrics.coverage import _resample_prefix, great_circle_distance_rad, resample_path

    rng = np.random.default_rng(3)
    step = PATH_STEP_FRACTION * 10e3 / 3389500.0
    for trial in range(400):
        m = int(rng.integers(2, 300))
        lat = np.clip(np.cumsum(rng.normal(0, rng.choice([1e-4, 0.01, 0.3]), m)) + rng.uniform(-80, 80), -90, 90)
        lon = np.cumsum(rng.normal(0, 0.02, m)) + rng.uniform(0, 360)
        if trial % 5 == 0 and m > 20:
            lat[5:20], lon[5:20] = lat[5], lon[5]
        v, t = latlon_to_vec(lat, lon), np.arange(m) * 600.0
        seg = great_circle_distance_rad(v[:-1], v[1:])
        want, got = resample_path(v, t, step, seg=seg), _resample_prefix(v, t, seg, step)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1]), trial


def test_compiled_unit_vectors_and_steps_are_numpys_bit_for_bit():
    """coverage and telemetry take their unit vectors and step angles from compiled passes:
    the values of latlon_to_vec and great_circle_distance_rad, NaN padding included."""
    from sim_core.metrics.coverage import great_circle_distance_rad, unit_vectors_and_steps

    rng = np.random.default_rng(5)
    lat = np.cumsum(rng.normal(0, 0.01, (20, 700)), axis=1) + rng.uniform(-89, 89, (20, 1))
    lon = np.cumsum(rng.normal(0, 0.05, (20, 700)), axis=1) + rng.uniform(-360, 360, (20, 1))
    lat = np.clip(lat, -90, 90).astype(np.float32).astype(np.float64)  # as the kernel stores tracks
    lat[4, 300:] = np.nan
    lon[5, 1:] = np.nan
    v, seg = unit_vectors_and_steps(lat, lon)
    want = latlon_to_vec(lat, lon)
    assert np.array_equal(v, want, equal_nan=True)
    assert np.array_equal(seg, great_circle_distance_rad(want[:, :-1], want[:, 1:]), equal_nan=True)
    from sim_core.metrics.coverage import step_angles  # telemetry's: the angles without the vectors

    assert np.array_equal(step_angles(lat, lon), seg, equal_nan=True)
    assert step_angles(lat[:, :1], lon[:, :1]).shape == (20, 0)
