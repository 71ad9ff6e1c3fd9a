"""Swarm kernel on the uniform environment (analytic), pole crossing, wrap, reproducibility."""

import math

import numba
import numpy as np
import pytest

from sim_core import from_dict
from sim_core.constants import SOL_S
from sim_core.kernel._physics import advance_position
from sim_core.montecarlo import initial_conditions, simulate, simulate_chunk
from sim_core.verification import spin_up

R = 3.3895e6


def _uniform(**kw):
    env = {"kind": "uniform", "uniform": kw}
    return env


def test_advance_position_wrap_and_poles():
    # 1 km east at the equator: 360/(2 pi R) * 1000 deg; wraps past 360
    lat, lon, ve, vn = advance_position(0.0, 359.99, 1.0, 0.0, 1000.0, 0.0, R)
    assert lat == 0.0 and lon == pytest.approx((359.99 + 1000 * 360 / (2 * math.pi * R)) % 360.0)
    assert 0.0 <= lon < 1.0
    # R_lon = R cos(lat): at 60 deg the same step is twice the longitude change
    _, lon60, _, _ = advance_position(60.0, 10.0, 1.0, 0.0, 1000.0, 0.0, R)
    assert lon60 - 10.0 == pytest.approx(2 * 1000 * 360 / (2 * math.pi * R), rel=1e-12)
    # over the north pole: latitude reflects, longitude turns by 180, velocity reverses
    step = 0.2 * 2 * math.pi * R / 360.0  # 0.2 deg of arc northward from 89.9
    lat, lon, ve, vn = advance_position(89.9, 30.0, 0.5, 2.0, 0.0, step, R)
    assert lat == pytest.approx(89.9, abs=1e-9) and lon == pytest.approx(210.0) and vn == -2.0 and ve == -0.5
    lat, lon, ve, vn = advance_position(-89.95, 350.0, 0.0, -1.0, 0.0, -step, R)
    assert lat == pytest.approx(-89.85, abs=1e-9) and lon == pytest.approx(170.0) and vn == 1.0


def test_uniform_wind_swarm_matches_analytic_distance():
    p = from_dict({"mission": {"n_rovers": 16, "duration_sols": 0.05}, "numerics": {"dt_s": 1.0},
                   "environment": _uniform(wind_east_ms=10.0, density_kgm3=0.0070872)})
    r = simulate(p)
    T = r.lifetime_s[0]
    assert T == pytest.approx(0.05 * SOL_S, abs=1.0)
    rover = p.rover
    c = 0.5 * 0.0070872 * rover.area_m2 * rover.drag_coefficient / rover.mass_kg
    a = 3.72 * rover.rolling_friction
    q = math.sqrt(a / c)
    phi = math.atanh(q / 10.0)
    dist = 10.0 * T - (1.0 / c) * math.log(math.sinh(c * q * T + phi) / math.sinh(phi))  # integral of spin_up
    np.testing.assert_allclose(r.distance_m, dist, rtol=2e-4)
    # moving east along a latitude circle: latitude unchanged, longitude by distance / (R cos lat)
    np.testing.assert_allclose(r.lat_deg, r.lat0_deg, atol=1e-9)
    dlon = np.degrees(dist / (R * np.cos(np.radians(r.lat0_deg))))
    np.testing.assert_allclose(np.angle(np.exp(1j * np.radians(r.lon_deg - r.lon0_deg - dlon))), 0.0, atol=1e-5)
    assert r.max_speed_ms.max() == pytest.approx(float(spin_up(T, 10.0, c, a)), abs=1e-4)
    np.testing.assert_allclose(r.moving_time_s, T)


def test_uniform_subthreshold_wind_never_moves():
    # c w^2 < g mu: static friction holds every rover for ever
    p = from_dict({"mission": {"n_rovers": 8, "duration_sols": 1}, "environment": _uniform(wind_east_ms=6.0)})
    r = simulate(p)
    assert np.all(r.distance_m == 0.0) and np.all(r.moving_time_s == 0.0)
    np.testing.assert_array_equal(r.lat_deg, r.lat0_deg)


def test_uniform_slope_acceleration_and_friction():
    # constant slope 0.1 rad toward north, no wind: v = g (sin a - mu cos a) t
    p = from_dict({"mission": {"n_rovers": 4, "duration_sols": 0.002, "spawn": {"model": "points", "points": [[0, 0]]}},
                   "numerics": {"dt_s": 1.0},
                   "environment": _uniform(density_kgm3=0.0, slope_north_rad=0.1)})
    r = simulate(p)
    T = r.lifetime_s[0]
    acc = 3.72 * (math.sin(0.1) - 0.05 * math.cos(0.1))
    np.testing.assert_allclose(r.max_speed_ms, acc * T, rtol=1e-9)
    np.testing.assert_allclose(r.distance_m, 0.5 * acc * T**2, rtol=1e-9)  # trapezoid is exact here
    np.testing.assert_allclose(r.lat_deg, np.degrees(0.5 * acc * T**2 / R), rtol=1e-9)


def test_rover_crosses_the_pole_and_continues():
    # a wind that is "northward" in every local frame drives the rover over the pole; on the
    # far side it is again blown back toward the pole, so it crosses to and fro
    p = from_dict({"mission": {"n_rovers": 1, "duration_sols": 0.2, "spawn": {"model": "points", "points": [[89.5, 40.0]]}},
                   "numerics": {"output_interval_s": 20.0},
                   "environment": _uniform(wind_north_ms=10.0)})
    r = simulate(p)
    lat, lon = r.track_lat_deg[0], r.track_lon_deg[0]
    ok = np.isfinite(lat)
    assert np.all(lat[ok] <= 90.0) and np.all(lat[ok] >= 89.5 - 1e-6)
    assert np.any(np.abs(lon[ok] - 220.0) < 1e-3) and np.any(np.abs(lon[ok] - 40.0) < 1e-3)
    assert r.distance_m[0] > 0.5 * 2 * math.pi * R / 360  # travelled more than the way to the pole


@pytest.fixture(scope="module")
def mars_params():
    return from_dict({"mission": {"n_rovers": 24, "duration_sols": 3, "lifetime": {"model": "exponential", "mean_sols": 2}},
                      "seed": 42})


def test_chunking_does_not_change_results(mars_params):
    whole = simulate(mars_params)
    parts = [simulate_chunk(mars_params, a, b) for a, b in ((0, 5), (5, 6), (6, 24))]
    for name in ("lat0_deg", "lifetime_s", "distance_m", "lat_deg", "lon_deg", "max_speed_ms", "track_lat_deg"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]), getattr(whole, name), err_msg=name)
    assert whole.distance_m.max() > 0  # the real environment moved somebody


def test_thread_count_does_not_change_results(mars_params):
    n = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = simulate(mars_params)
    finally:
        numba.set_num_threads(n)
    two = simulate(mars_params)
    np.testing.assert_array_equal(one.distance_m, two.distance_m)
    np.testing.assert_array_equal(one.track_lon_deg, two.track_lon_deg)


def test_seeds_and_spawn_distribution():
    p = from_dict({"mission": {"n_rovers": 20000}, "seed": 7})
    lat, lon, life = initial_conditions(p, np.arange(20000))
    # uniform on the sphere: sin(lat) uniform in (-1, 1); mean 0, variance 1/3
    s = np.sin(np.radians(lat))
    assert abs(s.mean()) < 0.02 and abs(s.var() - 1 / 3) < 0.01
    assert np.all((lon >= 0) & (lon < 360)) and np.all(life == 80 * SOL_S)
    lat2, _, _ = initial_conditions(from_dict({"seed": 8}), np.arange(100))
    assert not np.allclose(lat[:100], lat2)
    pe = from_dict({"mission": {"n_rovers": 20000, "lifetime": {"model": "exponential", "mean_sols": 80}}, "seed": 7})
    _, _, le = initial_conditions(pe, np.arange(20000))
    assert le.mean() / SOL_S == pytest.approx(80, rel=0.03)
    pw = from_dict({"mission": {"lifetime": {"model": "weibull", "mean_sols": 50, "weibull_shape": 2.0}}})
    _, _, lw = initial_conditions(pw, np.arange(20000))
    assert lw.mean() / SOL_S == pytest.approx(50, rel=0.03)


def test_landing_site_dispersion():
    p = from_dict({"mission": {"n_rovers": 5000, "spawn": {"model": "landing_site", "lat_deg": 4.5, "lon_deg": 135.6,
                                                            "semi_major_km": 60, "semi_minor_km": 15, "azimuth_deg": 90}}})
    lat, lon, _ = initial_conditions(p, np.arange(5000))
    north_km = np.radians(lat - 4.5) * R / 1e3
    east_km = np.radians(lon - 135.6) * R * math.cos(math.radians(4.5)) / 1e3
    assert np.std(east_km) == pytest.approx(60, rel=0.05) and np.std(north_km) == pytest.approx(15, rel=0.05)


def test_callback_progress_and_stop(mars_params):
    seen = []

    def cb(pr):
        seen.append(pr.fraction)
        if len(seen) == 2:
            raise StopIteration

    from sim_core.montecarlo import simulate_chunk as sc

    r = sc(mars_params, 0, 24, callback=cb, batch_rovers=4)
    assert len(seen) == 2 and 0 < seen[0] < seen[1] < 1 and not r.completed
    assert np.all(np.isnan(r.track_lat_deg[8:])) and np.all(r.distance_m[8:] == 0.0)


def test_trajectory_decimation(mars_params):
    r = simulate(mars_params)
    out_every = round(mars_params.numerics.output_interval_s / mars_params.numerics.dt_s)
    assert r.time_s[1] == out_every * mars_params.numerics.dt_s
    np.testing.assert_array_equal(r.track_lat_deg[:, 0], r.lat0_deg.astype(np.float32))
    # the last stored point of each rover is its position at the last output time before its end
    for i in range(5):
        k = int(r.lifetime_s[i] // r.time_s[1])
        assert np.isfinite(r.track_lat_deg[i, k]) and (k + 1 >= r.time_s.size or np.isnan(r.track_lat_deg[i, k + 1]))


def test_merge_results_equals_single_process(mars_params):
    from sim_core.metrics import swarm_statistics
    from sim_core.montecarlo import merge_results

    whole = simulate(mars_params)
    parts = [simulate_chunk(mars_params, a, b) for a, b in ((10, 24), (0, 10))]
    merged = merge_results(parts)
    np.testing.assert_array_equal(merged.track_lon_deg, whole.track_lon_deg)
    a, b = swarm_statistics(merged), swarm_statistics(whole)
    assert a["distance_km"] == b["distance_km"] and a["lifetime_sols"] == b["lifetime_sols"]
    with pytest.raises(ValueError, match="gaps"):
        merge_results([parts[0], simulate_chunk(mars_params, 0, 5)])
