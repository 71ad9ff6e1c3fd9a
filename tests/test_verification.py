"""Paper Section 3.1 tests 1-5 against analytic references, convergence orders, stability."""

import math

import numpy as np
import pytest

from sim_core.kernel import integrate_prescribed
from sim_core.params import ParameterError, Planet, RoverDesign
from sim_core.verification import CASES, coast_down, convergence, fitted_order, spin_up

DTS = (1.0, 0.1, 0.01, 0.001)
RHO = 0.0070872


def _c_a(rover=RoverDesign(), rho=RHO, g=3.72):
    return 0.5 * rho * rover.area_m2 * rover.drag_coefficient / rover.mass_kg, g * rover.rolling_friction


@pytest.mark.parametrize("integrator", ["euler", "semi_implicit"])
def test_test1_coast_down_matches_closed_form(integrator):
    res = CASES["test1"].run(0.01, integrator)
    c, a = _c_a()
    ref = coast_down(res.time_s, 10.0, c, a)
    assert np.max(np.abs(res.speed_ms - ref)) < 0.01
    # it comes to rest at the analytic stop time, and stays at rest (static clamp)
    t_stop = math.atan(10.0 / math.sqrt(a / c)) / math.sqrt(a * c)
    moving = res.time_s[res.speed_ms > 0]
    assert moving.max() == pytest.approx(t_stop, abs=0.02)
    assert np.all(res.speed_ms[res.time_s > t_stop + 0.02] == 0.0)
    assert np.all(res.velocity_north_ms == 0.0)


@pytest.mark.parametrize("integrator", ["euler", "semi_implicit"])
def test_test2_steady_state(integrator):
    res = CASES["test2"].run(0.1, integrator)
    rover = RoverDesign()
    v_ana = 10.0 - math.sqrt(2 * rover.mass_kg * 3.72 * rover.rolling_friction / (RHO * rover.area_m2 * rover.drag_coefficient))
    assert v_ana == pytest.approx(3.587, abs=1e-3)
    assert res.speed_ms[-1] == pytest.approx(v_ana, abs=1e-4)
    assert np.all(np.diff(res.speed_ms) >= -1e-12)  # monotone spin-up, no overshoot


def test_test3_slope_pulse_acceleration_and_vmax():
    res = CASES["test3"].run(0.1, "euler")
    g, mu, alpha = 3.72, 0.05, 0.2
    a = g * (math.sin(alpha) - mu * math.cos(alpha))
    assert a == pytest.approx(0.5568, abs=1e-4)
    on = res.time_s < 13.0
    np.testing.assert_allclose(np.diff(res.speed_ms[on]), a * 0.1, rtol=1e-9)
    # after the slope: friction only, deceleration g mu (cos beta = 1 on flat ground)
    off = (res.time_s > 14.0) & (res.speed_ms > 0.5)
    np.testing.assert_allclose(np.diff(res.speed_ms[off]), -g * mu * 0.1, rtol=1e-6)
    assert res.speed_ms.max() == pytest.approx(a * 13.4, rel=1e-9)  # 134 steps with t_i < 40/3 s


def test_test4_rest_between_pulses_and_closed_form():
    res = CASES["test4"].run(0.01, "semi_implicit")
    t, v = res.time_s, res.speed_ms
    assert np.all(v[t <= 10.0] == 0.0)  # stationary before the gust
    assert v[(t > 50) & (t < 60)].max() == 0.0  # came to rest before the second gust
    assert v[(t > 60) & (t < 80)].max() > 2.5  # stationary -> rolling again
    errs = convergence(CASES["test4"], "semi_implicit", (0.1, 0.01))
    assert errs[1]["err_max"] < 0.003


def test_test5_parallel_antiparallel_orthogonal():
    res = CASES["test5"].run(0.01, "semi_implicit")
    t, ve, vn = res.time_s, res.velocity_east_ms, res.velocity_north_ms
    c, a = _c_a()
    g = 3.72
    # parallel pulse: initial acceleration is wind + slope - friction
    i = np.searchsorted(t, 3.02)
    acc = (ve[i + 1] - ve[i]) / 0.01
    assert acc == pytest.approx(c * 100 + g * math.sin(0.1) - a * math.cos(0.1), rel=0.05)
    assert acc > c * 100 - a  # faster than wind alone (cf. test 4)
    # antiparallel: wind force 0.45 m/s^2 against slope 0.37 m/s^2; friction holds the rover
    assert np.all(np.hypot(ve, vn)[(t > 50) & (t < 60)] == 0.0)
    # orthogonal: a northward (sideways) component appears
    assert vn[(t > 70) & (t < 80)].max() > 1.0 and vn[t < 70].max() == 0.0
    rows = convergence(CASES["test5"], "semi_implicit", (0.1, 0.01))
    assert rows[1]["err_max"] < 0.01


@pytest.mark.parametrize("key", list(CASES))
def test_euler_is_first_order(key):
    rows = convergence(CASES[key], "euler", DTS)
    assert fitted_order(rows) == pytest.approx(1.0, abs=0.1)
    # the paper's Table 3 measure (Euclidean norm over all N steps) grows like sqrt(N):
    if key in ("test1", "test2", "test4", "test5"):
        assert fitted_order(rows, "err_paper_l2") == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize("key", ["test1", "test2", "test3"])
def test_default_never_less_accurate_than_euler(key):
    e = convergence(CASES[key], "euler", DTS)
    s = convergence(CASES[key], "semi_implicit", DTS)
    for re, rs in zip(e, s):
        assert rs["err_max"] <= re["err_max"] * (1 + 1e-9)
    assert fitted_order(s) >= 0.95


def test_paper_table3_magnitude():
    # paper Table 3: 0.8177 at dt 0.1 for 30 s (N = 300) with the paper's l2 measure;
    # our Euler gives the same order of magnitude over the same 30 s window
    case = CASES["test1"]
    res = case.run(0.1, "euler")
    c, a = _c_a()
    keep = res.time_s <= 30.0
    l2 = np.sqrt(np.sum((res.speed_ms[keep] - coast_down(res.time_s[keep], 10.0, c, a)) ** 2))
    assert 0.05 < l2 < 2.0


@pytest.mark.parametrize("mass,radius,cd,mu,rho,w", [(35.0, 3.1, 0.47, 0.02, 0.015, 12.0), (8.0, 1.0, 0.9, 0.08, 0.02, 15.0)])
def test_held_out_steady_state_and_coast(mass, radius, cd, mu, rho, w):
    rover = RoverDesign(mass_kg=mass, radius_m=radius, drag_coefficient=cd, rolling_friction=mu)
    c, a = _c_a(rover, rho, 3.71)
    planet = Planet(gravity_ms2=3.71)
    res = integrate_prescribed(dt_s=0.01, n_steps=60000, wind_east_ms=w, density_kgm3=rho, rover=rover, planet=planet)
    assert res.speed_ms[-1] == pytest.approx(w - math.sqrt(a / c), abs=1e-4)
    np.testing.assert_allclose(res.speed_ms[:3000], spin_up(res.time_s[:3000], w, c, a), atol=2e-3)
    res2 = integrate_prescribed(dt_s=0.01, n_steps=5000, v0_east_ms=7.0, density_kgm3=rho, rover=rover, planet=planet,
                                integrator="euler")
    np.testing.assert_allclose(res2.speed_ms, coast_down(res2.time_s, 7.0, c, a), atol=0.01)


def test_semi_implicit_stable_at_large_steps_euler_is_not():
    # drag time scale m / (rho A c_D |dv|) ~ 20 s at Mars densities: dt = 120 s is far beyond it
    kw = dict(wind_east_ms=15.0, density_kgm3=0.02, n_steps=200)
    si = integrate_prescribed(dt_s=120.0, integrator="semi_implicit", **kw)
    c, a = _c_a(rho=0.02)
    v_ss = 15.0 - math.sqrt(a / c)
    assert si.speed_ms[-1] == pytest.approx(v_ss, abs=1e-9)  # exact steady state at any dt
    assert si.speed_ms.max() <= 15.0  # never overshoots the wind
    eu = integrate_prescribed(dt_s=120.0, integrator="euler", **kw)
    tail = eu.speed_ms[-50:]
    assert not np.all(np.isfinite(tail)) or np.max(np.abs(tail - v_ss)) > 1.0  # explicit drag blows up


def test_prescribed_input_errors_name_the_field():
    with pytest.raises(ParameterError, match="dt_s"):
        integrate_prescribed(dt_s=0.0, n_steps=10)
    with pytest.raises(ParameterError, match="wind_east_ms"):
        integrate_prescribed(dt_s=1.0, n_steps=10, wind_east_ms=np.ones(9))
    with pytest.raises(ParameterError, match="density_kgm3"):
        integrate_prescribed(dt_s=1.0, n_steps=3, density_kgm3=np.array([0.01, np.nan, 0.01]))
    with pytest.raises(ParameterError, match="integrator"):
        integrate_prescribed(dt_s=1.0, n_steps=3, integrator="rk4")
