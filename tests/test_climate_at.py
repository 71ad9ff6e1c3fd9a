"""sim_core.climate_at: the kernel's own sampler, heights, draws, and what a rover feels."""

import math

import numpy as np
import pytest

import sim_core
from sim_core import ParameterError, from_dict
from sim_core.environment.build import build_environment
from sim_core.environment.climate import REFERENCE_HEIGHT_M, ROUGHNESS_M, at_height
from sim_core.kernel._physics import climate_sample
from sim_core import marstime
from sim_core.montecarlo import TIME_TABLE_STEP_S, simulate
from sim_core.params import Environment, UniformEnvironment, Variability

R = 3.3895e6


def test_shapes_broadcast_and_draw_axis():
    env = Environment()
    lat = np.array([4.5, 48.0, -30.0])[:, None]
    lt = np.arange(4.0)[None, :]
    w = sim_core.climate_at(env, lat, 135.6, 100.0, lt)
    assert set(w) == {"u_east_ms", "v_north_ms", "density_kgm3"}
    assert all(a.shape == (3, 4) for a in w.values())
    d = sim_core.climate_at(env, lat, 135.6, 100.0, lt, samples=7, seed=3)
    assert all(a.shape == (3, 4, 7) for a in d.values())
    again = sim_core.climate_at(env, lat, 135.6, 100.0, lt, samples=7, seed=3)
    np.testing.assert_array_equal(d["u_east_ms"], again["u_east_ms"])
    other = sim_core.climate_at(env, lat, 135.6, 100.0, lt, samples=7, seed=4)
    assert not np.array_equal(d["u_east_ms"], other["u_east_ms"])
    np.testing.assert_array_equal(d["density_kgm3"][..., 0], w["density_kgm3"])


def test_mean_is_the_kernel_sample_and_density_is_hydrostatic():
    env = Environment()
    terrain, climate = build_environment(env, 2.5)
    fields, cgeom = climate.kernel_arrays()
    lat, lon, ls, lt = 4.5, 135.6, 200.0, 10.0
    w = sim_core.climate_at(env, lat, lon, ls, lt)
    u, v, q, _, _ = climate_sample(ls, (lt - lon / 15.0) % 24.0, lat, lon, fields, cgeom, False)
    assert (float(w["u_east_ms"]), float(w["v_north_ms"])) == (u, v)
    from sim_core.environment.terrain import height_at

    h = float(height_at(terrain, lat, lon))
    assert -3000 < h < -2000  # InSight: about -2.6 km
    assert float(w["density_kgm3"]) == pytest.approx(math.exp(q - h / climate.scale_height_m), rel=1e-12)


def test_height_follows_the_neutral_log_profile():
    env = Environment()
    a = sim_core.climate_at(env, 4.5, 135.6, 100.0, np.arange(24.0), height_m=1.4)
    b = sim_core.climate_at(env, 4.5, 135.6, 100.0, np.arange(24.0))  # rover centre: 2.5 m
    f = math.log(1.4 / ROUGHNESS_M) / math.log(2.5 / ROUGHNESS_M)
    np.testing.assert_allclose(a["u_east_ms"], f * b["u_east_ms"], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(a["density_kgm3"], b["density_kgm3"])
    # at_height moves a built grid the same way (winds and their SDs), by its wind_factor: the
    # arrays and the packed kernel grid are shared, not copied
    _, g = build_environment(env, 2.5)
    g14 = at_height(g, 1.4, from_height_m=2.5)
    assert g14.wind_factor == pytest.approx(f * g.wind_factor, rel=1e-12)
    assert g14.wind_east_ms is g.wind_east_ms and g14.kernel_arrays()[0] is g.kernel_arrays()[0]
    assert g14.checksum() != g.checksum()  # a run's provenance still tells the heights apart
    (f14, c14), (fg, cg) = g14.kernel_arrays(), g.kernel_arrays()
    for ls, ut, lat, lon in ((100.0, 3.0, 4.5, 135.6), (250.0, 13.0, -40.0, 300.0)):
        s14 = climate_sample(ls, ut, lat, lon, f14, c14, True)
        sg = climate_sample(ls, ut, lat, lon, fg, cg, True)
        np.testing.assert_allclose([s14[0], s14[1], s14[3], s14[4]], f * np.array([sg[0], sg[1], sg[3], sg[4]]),
                                   rtol=1e-12)
        assert s14[2] == sg[2]  # density is not moved
    p = from_dict({"rover": {"radius_m": REFERENCE_HEIGHT_M}})  # a SimulationParams: its radius is the centre
    c = sim_core.climate_at(p, 4.5, 135.6, 100.0, np.arange(24.0))
    f = math.log(REFERENCE_HEIGHT_M / ROUGHNESS_M) / math.log(2.5 / ROUGHNESS_M)
    np.testing.assert_allclose(c["u_east_ms"], f * b["u_east_ms"], rtol=1e-5, atol=1e-6)


def test_draws_have_the_climate_mean_and_sd():
    env = Environment(kind="uniform", uniform=UniformEnvironment(wind_east_ms=3.0, wind_north_ms=-1.0))
    w = sim_core.climate_at(env, 0.0, 0.0, 0.0, 12.0, samples=10)
    np.testing.assert_array_equal(w["u_east_ms"], 3.0)  # a uniform climate has no SD
    # reference climate at VL2 in winter: draws scatter with the grid's SD x wind_scale
    env = Environment()
    _, climate = build_environment(env, 2.5)
    fields, cgeom = climate.kernel_arrays()
    lat, lon, ls, lt = 48.0, 134.0, 300.0, 14.0
    u, v, _, su, sv = climate_sample(ls, (lt - lon / 15.0) % 24.0, lat, lon, fields, cgeom, True)
    d = sim_core.climate_at(env, lat, lon, ls, lt, samples=20000, seed=1)
    x = d["u_east_ms"].ravel()
    assert su > 3.0  # storm season
    assert x.mean() == pytest.approx(u, abs=4 * su / math.sqrt(x.size))
    assert x.std() == pytest.approx(su, rel=0.03)
    assert np.corrcoef(x, d["v_north_ms"].ravel())[0, 1] == pytest.approx(0.0, abs=0.03)
    half = Environment(variability=Variability(wind_scale=0.5))
    h = sim_core.climate_at(half, lat, lon, ls, lt, samples=20000, seed=1)
    np.testing.assert_allclose(h["u_east_ms"] - u, 0.5 * (d["u_east_ms"] - u), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("bad", [dict(height_m=0.0), dict(height_m=-1.0), dict(samples=-1), dict(seed=-2)])
def test_bad_arguments_name_the_field(bad):
    with pytest.raises(ParameterError) as e:
        sim_core.climate_at(Environment(), 0.0, 0.0, 0.0, 12.0, **bad)
    assert next(iter(bad)) in str(e.value)


def test_bad_places_and_environment():
    with pytest.raises(ParameterError, match="lat_deg"):
        sim_core.climate_at(Environment(), 95.0, 0.0, 0.0, 12.0)
    with pytest.raises(ParameterError, match="local_time_h"):
        sim_core.climate_at(Environment(), 0.0, 0.0, 0.0, np.nan)
    with pytest.raises(ParameterError, match="environment"):
        sim_core.climate_at({"climate": "reference"}, 0.0, 0.0, 0.0, 12.0)


def test_a_light_frictionless_rover_follows_the_sampled_wind():
    # 0.1 g, no rolling friction, no perturbations: the rover's velocity is the wind it feels
    # (lag sqrt(a / (k rho)) ~ mm/s even against gravity on the grid slopes)
    p = from_dict({
        "rover": {"mass_kg": 1e-4, "rolling_friction": 0.0},
        "mission": {"n_rovers": 3, "duration_sols": 0.3, "start": {"ls_deg": 100.0},
                    "spawn": {"model": "points", "points": [[4.5, 135.6], [48.0, 134.0], [-30.0, 20.0]]}},
        "numerics": {"dt_s": 5.0, "output_interval_s": 300.0, "climate_refresh_s": 5.0},
        "environment": {"variability": {"enabled": False}}})
    r = simulate(p)
    lat = r.track_lat_deg.astype(float)
    lon = np.unwrap(np.radians(r.track_lon_deg.astype(float)), axis=1)
    t = r.time_s
    tm = 0.5 * (t[1:] + t[:-1])
    lat_m = 0.5 * (lat[:, 1:] + lat[:, :-1])
    lon_m = np.degrees(0.5 * (lon[:, 1:] + lon[:, :-1])) % 360.0
    ve = R * np.cos(np.radians(lat_m)) * np.diff(lon, axis=1) / np.diff(t)
    vn = R * np.radians(np.diff(lat, axis=1)) / np.diff(t)
    t0 = marstime.start_instant(ls_deg=100.0, mars_year=37)
    ls_tab, ut_tab = marstime.time_tables(t0, t[-1] + 2 * TIME_TABLE_STEP_S, TIME_TABLE_STEP_S)  # the kernel's tables
    tt = np.arange(ls_tab.size) * TIME_TABLE_STEP_S
    ls = np.interp(tm, tt, ls_tab) % 360.0
    lt = (np.interp(tm, tt, ut_tab)[None, :] + lon_m / 15.0) % 24.0
    w = sim_core.climate_at(p, lat_m, lon_m, ls[None, :], lt)
    speed = np.hypot(w["u_east_ms"], w["v_north_ms"])
    assert speed.mean() > 2.0  # a real test: the wind blows
    # the first interval holds the spin-up from rest (half a step of 5 s at ~7 m/s: 0.06 m/s over 300 s)
    np.testing.assert_allclose(ve[:, 1:], w["u_east_ms"][:, 1:], atol=0.01)
    np.testing.assert_allclose(vn[:, 1:], w["v_north_ms"][:, 1:], atol=0.01)
    assert np.abs(ve[:, 0] - w["u_east_ms"][:, 0]).max() < 0.1


def test_grid_method_is_the_same_sampler():
    env = Environment()
    terrain, climate = build_environment(env, 2.5)
    a = climate.climate_at(10.0, 300.0, 50.0, np.arange(24.0), terrain=terrain, samples=3, seed=2)
    b = sim_core.climate_at(env, 10.0, 300.0, 50.0, np.arange(24.0), samples=3, seed=2)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    flat = climate.climate_at(10.0, 300.0, 50.0, 12.0)  # flat ground at the areoid: no height correction
    fields, cgeom = climate.kernel_arrays()
    q = climate_sample(50.0, (12.0 - 20.0) % 24.0, 10.0, 300.0, fields, cgeom, False)[2]
    assert float(flat["density_kgm3"]) == pytest.approx(math.exp(q), rel=1e-12)


def test_a_run_at_any_radius_sees_the_climate_built_at_that_height():
    """The shared grid moved by a factor gives the run a grid built directly at the rover's
    height gives (the two differ only in float32 rounding of the winds)."""
    from sim_core.environment.climate import reference_climate

    p = from_dict({"rover": {"radius_m": 3.3}, "mission": {"n_rovers": 3, "duration_sols": 1}, "seed": 7})
    terrain, moved = build_environment(p.environment, 3.3)
    direct = reference_climate(terrain, height_m=3.3)
    assert moved.wind_factor != 1.0 and direct.wind_factor == 1.0
    a, b = simulate(p), simulate(p, environment=(terrain, direct))
    assert np.all(a.distance_m > 0)
    np.testing.assert_allclose(a.distance_m, b.distance_m, rtol=1e-3)
