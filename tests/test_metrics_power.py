"""Solar power after Appelbaum & Flood: published check values (TOA flux, Pollack's net-flux
tables, daily insolation of TM-102299 Table IV), orientation factors, climate interpolation and
closed-form budgets along tracks."""

import ctypes
import ctypes.util
import math

import numpy as np
import pytest

from sim_core.constants import SOL_S
from sim_core.environment.climate import ClimateGrid
from sim_core.metrics.config import PowerConfig
from sim_core.metrics.mission import synthetic_result
from sim_core.metrics.power import (cell_irradiance, cos_zenith, daily_insolation_h, declination_deg,
                                    global_horizontal, interpolate_climate, irradiance_components, net_flux,
                                    power_metrics, toa_flux)

# Pollack normalised net flux f(z, tau), albedo 0.1: Appelbaum & Flood, NASA TM-102299 (1989),
# Table III (rows tau, columns z = 0, 10, ..., 80, 85 deg); published values.
Z_T3 = np.array([0, 10, 20, 30, 40, 50, 60, 70, 80, 85.0])
T3_AL01 = {
    0.1: [0.885, 0.883, 0.882, 0.880, 0.876, 0.870, 0.857, 0.830, 0.755, 0.635],
    0.4: [0.828, 0.827, 0.821, 0.815, 0.802, 0.778, 0.740, 0.667, 0.502, 0.373],
    1.0: [0.732, 0.725, 0.717, 0.700, 0.670, 0.628, 0.560, 0.455, 0.317, 0.252],
    2.0: [0.582, 0.573, 0.558, 0.537, 0.500, 0.448, 0.378, 0.293, 0.208, 0.170],
    3.0: [0.460, 0.450, 0.434, 0.414, 0.376, 0.330, 0.273, 0.206, 0.150, 0.128],
    5.0: [0.294, 0.286, 0.275, 0.258, 0.230, 0.203, 0.166, 0.130, 0.094, 0.080],
}
# Same for albedo 0.4, Appelbaum & Flood update tables (TM-103623 / TM-105216), z = 0, 10, ..., 80, 85.
T3_AL04 = {
    0.1: [0.596, 0.594, 0.592, 0.59, 0.588, 0.583, 0.575, 0.558, 0.509, 0.43],
    0.5: [0.56, 0.558, 0.553, 0.546, 0.535, 0.515, 0.483, 0.426, 0.318, 0.242],
    1.0: [0.511, 0.509, 0.501, 0.488, 0.47, 0.438, 0.392, 0.323, 0.228, 0.184],
    2.0: [0.417, 0.413, 0.402, 0.384, 0.36, 0.322, 0.273, 0.217, 0.158, 0.133],
    3.0: [0.336, 0.332, 0.321, 0.303, 0.277, 0.243, 0.202, 0.161, 0.121, 0.102],
    6.0: [0.176, 0.173, 0.166, 0.154, 0.137, 0.119, 0.099, 0.081, 0.063, 0.054],
}


def test_toa_flux_at_aphelion_and_perihelion():
    # 590 (1 + e cos(Ls - 248))^2 / (1 - e^2)^2: 494 W/m^2 at aphelion, 718 at perihelion
    assert toa_flux(248.0 - 180.0) == pytest.approx(494.0, abs=0.5)
    assert toa_flux(248.0) == pytest.approx(718.0, abs=0.5)
    ls = np.arange(0, 360, 1.0)
    assert toa_flux(ls).min() == pytest.approx(493.5, abs=0.1) and toa_flux(ls).max() == pytest.approx(717.8, abs=0.1)


def test_declination_and_zenith():
    assert declination_deg(90.0) == pytest.approx(24.936)
    assert declination_deg(270.0) == pytest.approx(-24.936)
    assert cos_zenith(0.0, 0.0, 12.0) == pytest.approx(1.0)  # equinox noon at the equator
    assert cos_zenith(0.0, 0.0, 6.0) == pytest.approx(0.0, abs=1e-12)  # sunrise
    assert cos_zenith(120.0, 22.3, 12.0) == pytest.approx(math.cos(math.radians(22.3 - declination_deg(120.0))))


def test_net_flux_polynomial_reproduces_pollack_tables():
    # stated accuracy of the polynomial: mean error ~0.7 %, largest (~7 %) at z >= 80 deg, tau > 5
    e4 = np.array([(net_flux(Z_T3, tau, 0.4) - np.array(v)) / np.array(v) for tau, v in T3_AL04.items()])
    assert np.abs(e4).mean() < 0.01
    assert np.abs(e4[:, :8]).max() < 0.02  # z <= 70 deg
    e1 = np.array([(net_flux(Z_T3, tau, 0.1) - np.array(v)) / np.array(v) for tau, v in T3_AL01.items()])
    # the polynomial was fitted to the updated tables; against the original 1989 table (z <= 70)
    assert np.abs(e1[:, :8]).mean() < 0.01 and np.abs(e1[:, :7]).max() < 0.045


def test_daily_insolation_published_table_iv():
    # Appelbaum & Flood, NASA TM-102299, Table IV: daily global insolation on a horizontal surface at
    # VL1 (22.3 N), albedo 0.1 [Wh/m^2 per sol, Mars hours]; published, as checked by marsrad within 25
    for ls, tau, h in ((69, 0.65, 3340), (120, 0.40, 3860), (153, 0.50, 3882), (249, 1.40, 1900)):
        assert daily_insolation_h(ls, 22.3, tau, 0.1) == pytest.approx(h, abs=25)
    assert daily_insolation_h(299, 22.3, 3.25, 0.1) == pytest.approx(1024, rel=0.03)  # dusty: larger error


def test_marsrad_readme_case_noon_global_irradiance():
    # VL1, Ls 120, phi 22.3, noon, tau 0.4, albedo 0.1. No published G_h was found for this case;
    # reference = G_ob cos z f / (1 - al) with f interpolated in the published Table III (tau 0.4).
    cz = cos_zenith(120.0, 22.3, 12.0)
    z = math.degrees(math.acos(cz))
    f_tab = np.interp(z, Z_T3, T3_AL01[0.4])
    ref = toa_flux(120.0) * cz * f_tab / 0.9
    assert ref == pytest.approx(490.6, abs=0.5)
    assert global_horizontal(120.0, 22.3, 12.0, 0.4, 0.1) == pytest.approx(ref, rel=0.007)


def test_components_and_orientation_factors():
    cz = np.array([1.0, 0.5, 0.1, -0.2])
    gh, gb, gdh = irradiance_components(90.0, cz, 0.5, 0.2)
    assert gb == pytest.approx(np.r_[toa_flux(90.0) * np.exp(-0.5 / cz[:3]), 0.0])
    assert gdh == pytest.approx(np.maximum(gh - gb * np.maximum(cz, 0), 0))
    assert gh[-1] == 0 and gb[-1] == 0
    sphere = cell_irradiance(gh, gb, gdh, 0.2, "sphere")
    assert sphere == pytest.approx(gb / 4 + gdh / 2 + 0.2 * gh / 2)
    assert np.array_equal(sphere, cell_irradiance(gh, gb, gdh, 0.2, "tumbling_flat"))
    assert np.array_equal(cell_irradiance(gh, gb, gdh, 0.2, "horizontal"), gh)


def test_tumbling_flat_panel_mean_is_one_quarter():
    # <max(0, cos theta)> over isotropic orientations = 1/4 (the sphere's A/4 projected area)
    rng = np.random.default_rng(0)
    n = rng.normal(size=(400_000, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.maximum(n[:, 2], 0).mean() == pytest.approx(0.25, abs=0.002)


def _climate(tau_lat):
    ls = 15.0 + 30.0 * np.arange(12)
    ut = np.arange(24.0)
    lat = np.array([-45.0, 0.0, 45.0])
    lon = np.arange(0.0, 360.0, 90.0)
    shape = (12, 24, 3, 4)
    tau = np.broadcast_to(np.asarray(tau_lat, float)[None, None, :, None], shape).copy()
    tau = tau + np.array([0.0, 0.1, 0.0, 0.3])[None, None, None, :]
    z = np.zeros(shape, np.float32)
    return ClimateGrid(ls, ut, lat, lon, z, z, z, z + 200, tau.astype(np.float32), name="test")


def test_climate_interpolation_is_multilinear_and_cyclic():
    c = _climate([1.0, 2.0, 4.0])
    f = c.dust_opacity
    assert interpolate_climate(f, c, 100.0, 5.5, 22.5, 0.0) == pytest.approx(3.0)
    assert interpolate_climate(f, c, 100.0, 5.5, -80.0, 0.0) == pytest.approx(1.0)  # clamped
    assert interpolate_climate(f, c, 100.0, 5.5, 0.0, 315.0) == pytest.approx(2.15)  # 270 -> 360 = 0 wraps
    assert interpolate_climate(f, c, 359.0, 23.7, 0.0, 45.0) == pytest.approx(2.05)


def _stationary(lat, lon, sols, dt=600.0):
    m = int(sols * SOL_S / dt) + 1
    return synthetic_result(np.arange(m) * dt, np.full(m, lat), np.full(m, lon))


def test_budget_energy_matches_daily_insolation():
    r = _stationary(0.0, 30.0, 4)
    cfg = PowerConfig(orientation="horizontal", panel_area_m2=1.0, cell_efficiency=0.25, loss_factor=1.0,
                      dust_degradation_per_sol=0.0, tau_source="fixed", tau_fixed=0.5, albedo=0.25,
                      load_day_w=0.0, load_night_w=0.0)
    out = power_metrics(r, cfg)
    from sim_core import marstime

    ls = float(marstime.mars_ls_deg(r.provenance["start_j2000_tt_days"] + 2 * SOL_S / 86400))
    expected = 0.25 * daily_insolation_h(ls, 0.0, 0.5, 0.25) * SOL_S / 86400.0  # Wh (real hours)
    e = out["energy_generated_wh_per_sol"]
    assert out["rover_sols"] >= 3
    assert e["avg"] == pytest.approx(expected, rel=0.01)
    assert out["negative_margin_fraction"] == 0.0 and out["tau_source"] == "fixed"


def test_budget_battery_and_negative_margin_closed_form():
    r = _stationary(10.0, 0.0, 5)
    cfg = PowerConfig(cell_efficiency=1e-9, load_day_w=12.0, load_night_w=12.0, tau_source="fixed")
    out = power_metrics(r, cfg)
    # no generation: every sol is in deficit; each noon-to-noon night drains 12 W for one sol
    assert out["negative_margin_fraction"] == 1.0
    assert out["negative_margin_ci95_high"] == pytest.approx(1.0)
    b = out["battery_needed_wh_per_night"]
    assert b["n"] >= 3
    assert b["avg"] == pytest.approx(12.0 * SOL_S / 3600, abs=12.0 * 600 / 3600 + 1e-6)
    assert out["load_wh_per_sol"]["avg"] == pytest.approx(12.0 * SOL_S / 3600, abs=2.0 * 12 * 600 / 3600)


def test_budget_uses_climate_tau_and_dust_degradation():
    r = _stationary(0.0, 0.0, 3)
    c = _climate([0.4, 0.4, 0.4])
    base = dict(tau_source="climate", dust_degradation_per_sol=0.0, load_day_w=0, load_night_w=0)
    out = power_metrics(r, PowerConfig(**base), climate=c)
    assert out["tau_mean"] == pytest.approx(0.4) and out["tau_source"].startswith("climate")
    fixed = power_metrics(r, PowerConfig(**{**base, "tau_source": "fixed", "tau_fixed": 0.4}))
    assert fixed["energy_generated_wh_per_sol"]["avg"] == pytest.approx(out["energy_generated_wh_per_sol"]["avg"])
    dusty = power_metrics(r, PowerConfig(**{**base, "dust_degradation_per_sol": 0.01}), climate=c)
    ratio = dusty["energy_generated_wh_per_sol"]["avg"] / out["energy_generated_wh_per_sol"]["avg"]
    assert 0.97 < ratio < 0.995  # (1 - 0.01)^n over sols 0..3


# -- the compiled budget against its numpy form, bit for bit ---------------------------------------

def _ffill_ref(a):
    idx = np.where(np.isfinite(a), np.arange(a.shape[1])[None, :], 0)
    np.maximum.accumulate(idx, axis=1, out=idx)
    return np.take_along_axis(a, idx, axis=1)


class _LibmNumpy:
    """numpy, with the two transcendental functions that the compiled pass evaluates per track
    sample (exp, arccos) taken from the C library, as numba's compiled code calls them. numpy's
    own AVX-512 exp and arccos differ from libm in the last bit on a few per cent of arguments, so
    a plain numpy oracle is exact on an AVX2 CPU only. The per-time terms (declination, the
    top-of-atmosphere flux, the dust factor) are numpy's in the module too: they stay numpy's."""

    _LIBM = ctypes.CDLL(ctypes.util.find_library("m"))

    def __init__(self):
        for name, c_name in (("exp", "exp"), ("arccos", "acos")):
            f = getattr(self._LIBM, c_name)
            f.restype, f.argtypes = ctypes.c_double, [ctypes.c_double]
            u = np.frompyfunc(f, 1, 1)
            setattr(self, name, lambda a, _u=u: np.asarray(_u(a), dtype=float)[()])

    def __getattr__(self, name):  # everything else is numpy's
        return getattr(np, name)


def _budget_chunk_ref(lat, lon, alive, prop_j, t, ut_unw, ls, ut, cfg, climate):
    """The budget of a block of rovers in numpy, as sim_core computed it before the compiled pass
    (the module docstring's definitions written out with the module's public functions), with
    libm's transcendental functions (:class:`_LibmNumpy`)."""
    from sim_core.metrics import power

    saved, power.np = power.np, _LibmNumpy()
    try:
        return _budget_chunk_numpy(lat, lon, alive, prop_j, t, ut_unw, ls, ut, cfg, climate)
    finally:
        power.np = saved


def _budget_chunk_numpy(lat, lon, alive, prop_j, t, ut_unw, ls, ut, cfg, climate):
    from sim_core.metrics.power import cell_irradiance, irradiance_components

    n, m = lat.shape
    dt = float(t[1] - t[0])
    latf = np.nan_to_num(_ffill_ref(np.where(alive, lat, np.nan)))
    lonf = np.nan_to_num(_ffill_ref(np.where(alive, lon, np.nan)))
    lon_unw = np.degrees(np.unwrap(np.radians(lonf), axis=1))
    ltst = np.mod(ut[None, :] + lonf / 15.0, 24.0)
    cosz = cos_zenith(ls[None, :], latf, ltst)
    tau = (interpolate_climate(climate.dust_opacity, climate, ls[None, :], ut[None, :], latf, lonf)
           if climate is not None else np.full((n, m), cfg.tau_fixed))
    gh, gb, gdh = irradiance_components(ls[None, :], cosz, tau, cfg.albedo)
    geff = cell_irradiance(gh, gb, gdh, cfg.albedo, cfg.orientation)
    dust = (1.0 - cfg.dust_degradation_per_sol) ** (t / SOL_S)
    p_w = np.where(alive, cfg.cell_efficiency * cfg.loss_factor * cfg.panel_area_m2 * geff * dust[None, :], 0.0)
    life_s = np.maximum(alive.sum(axis=1) * dt, dt)
    prop_w = np.nan_to_num(prop_j / life_s)
    load = np.where(alive, np.where(cosz > 0, cfg.load_day_w, cfg.load_night_w) + prop_w[:, None], 0.0)
    e_gen, e_load = p_w * dt / 3600.0, load * dt / 3600.0
    net = e_gen - e_load
    lt_unw = ut_unw[None, :] + lon_unw / 15.0
    base = np.floor(lt_unw[np.arange(n), np.argmax(alive, axis=1)] / 24.0)
    sol = (np.floor(lt_unw / 24.0) - base[:, None]).astype(np.int64)
    night = (np.floor((lt_unw - 12.0) / 24.0) - base[:, None]).astype(np.int64) + 1
    full = int(math.floor(0.98 * SOL_S / dt))
    nsol = int(sol.max()) + 2
    key = (np.arange(n)[:, None] * nsol + np.clip(sol, 0, nsol - 1))[alive]
    gen = np.bincount(key, weights=e_gen[alive], minlength=n * nsol)
    ld = np.bincount(key, weights=e_load[alive], minlength=n * nsol)
    complete = np.bincount(key, weights=np.ones(key.size), minlength=n * nsol) >= full
    nn = int(night.max()) + 2
    nkey = np.clip(night, 0, nn - 1)
    c = np.cumsum(np.where(alive, net, 0.0), axis=1)
    span = np.abs(c).max(axis=1, keepdims=True) * 4 + 1.0
    start = np.concatenate([np.ones((n, 1), bool), nkey[:, 1:] != nkey[:, :-1]], axis=1)
    before = _ffill_ref(np.where(start, c - net, np.nan))
    runmax = np.maximum(np.maximum.accumulate(c + nkey * span, axis=1) - nkey * span, before)
    drawdown = np.where(alive, runmax - c, 0.0)
    bkey = (np.arange(n)[:, None] * nn + nkey)[alive]
    bmax = np.zeros(n * nn)
    np.maximum.at(bmax, bkey, drawdown[alive])
    bcomplete = np.bincount(bkey, minlength=n * nn) >= full
    return {"rs_gen": gen[complete], "rs_load": ld[complete], "rs_rover": np.nonzero(complete)[0] // nsol,
            "rs_sol": np.nonzero(complete)[0] % nsol, "battery": bmax[bcomplete],
            "b_rover": np.nonzero(bcomplete)[0] // nn, "tau_sum": np.where(alive, tau, 0.0).sum(axis=1),
            "tau_cnt": alive.sum(axis=1).astype(np.int64), "peak_w": np.where(alive, p_w, -np.inf).max(axis=1)}


def _awkward_tracks(rng, n=24, sols=6.0, dt=600.0):
    """Tracks that cross the date line both ways, reach the poles, die at random and start late."""
    m = int(sols * SOL_S / dt) + 1
    lat = np.clip(rng.uniform(-85, 85, n)[:, None] + np.cumsum(rng.normal(0, 0.3, (n, m)), axis=1), -89.9, 89.9)
    lon = np.mod(rng.choice([179.5, -179.5, 0.0, 90.0], n)[:, None] + np.cumsum(rng.normal(0, 0.4, (n, m)), axis=1)
                 + 180.0, 360.0) - 180.0
    end = rng.integers(1, m + 1, n)
    end[:3] = m  # some live the whole run
    begin = np.where(np.arange(n) % 5 == 4, rng.integers(0, m // 3, n), 0)
    dead = (np.arange(m)[None, :] >= end[:, None]) | (np.arange(m)[None, :] < begin[:, None])
    lat[dead], lon[dead] = np.nan, np.nan
    return np.arange(m) * dt, lat, lon


@pytest.mark.parametrize("orientation,tau_source", [("sphere", "climate"), ("horizontal", "fixed"),
                                                    ("tumbling_flat", "climate")])
def test_compiled_budget_is_its_numpy_form_bit_for_bit(orientation, tau_source):
    from sim_core import marstime
    from sim_core.metrics.coverage import track_arrays
    from sim_core.metrics.power import _budget_chunk, _ut_unwrapped_h

    rng = np.random.default_rng(7)
    t, lat, lon = _awkward_tracks(rng)
    r = synthetic_result(t, lat, lon)
    _, lat, lon, alive = track_arrays(r)
    days = r.provenance["start_j2000_tt_days"] + t / 86400.0
    ls, ut = np.asarray(marstime.mars_ls_deg(days)), np.asarray(marstime.true_solar_time_prime_meridian_h(days))
    cfg = PowerConfig(orientation=orientation, tau_source=tau_source, dust_degradation_per_sol=0.002,
                      load_day_w=3.0, load_night_w=1.5)
    climate = _climate([0.3, 0.9, 2.5]) if tau_source == "climate" else None
    prop = rng.uniform(0, 5e4, lat.shape[0])
    want = _budget_chunk_ref(lat, lon, alive, prop, t, _ut_unwrapped_h(days), ls, ut, cfg, climate)
    got = _budget_chunk(lat, lon, alive, prop, t, _ut_unwrapped_h(days), ls, ut, cfg, climate)
    assert want["rs_gen"].size > 50 and want["battery"].size > 50  # the tracks have complete sols
    assert set(got) == set(want)
    for k in want:
        assert got[k].dtype == want[k].dtype and np.array_equal(got[k], want[k]), k


def test_track_helpers_are_numpys_forward_fill_and_unwrap():
    from sim_core.metrics._tracks import hold_position, local_time_unwrapped_h

    rng = np.random.default_rng(3)
    t, lat, lon = _awkward_tracks(rng, n=12, sols=3.0)
    alive = np.isfinite(lat)
    latf, lonf = hold_position(lat, lon, alive)
    assert np.array_equal(latf, np.nan_to_num(_ffill_ref(np.where(alive, lat, np.nan))))
    assert np.array_equal(lonf, np.nan_to_num(_ffill_ref(np.where(alive, lon, np.nan))))
    ut_unw = 24.0 * t / SOL_S + 3.0
    want = ut_unw[None, :] + np.degrees(np.unwrap(np.radians(lonf), axis=1)) / 15.0
    assert np.array_equal(local_time_unwrapped_h(lonf, ut_unw), want)
    # the unwrap crosses the date line: local time keeps growing by ~24 h per sol
    assert np.all(np.diff(want, axis=1) > 0)
