"""Reference climate: structure against observations and theory, kernel interpolation
(the station-by-station validation is in test_climate_validation.py)."""

import numpy as np
import pytest

from sim_core.environment.climate import reference_climate, uniform_climate
from sim_core.environment.terrain import builtin_terrain, height_at
from sim_core.kernel._physics import climate_sample


@pytest.fixture(scope="module")
def clim():
    return reference_climate(builtin_terrain())


def _ij(c, lat, lon):
    return int(np.argmin(abs(c.lat_deg - lat))), int(np.argmin(abs(c.lon_deg - lon)))


def test_layout_is_mcd_like(clim):
    assert clim.ls_deg.tolist() == [15.0 + 30 * k for k in range(12)]
    assert clim.wind_east_ms.shape == (12, 24, 90, 180) and clim.wind_east_ms.dtype == np.float32


def test_insight_sol_mean_flow_follows_the_seasons_observed_by_twins(clim):
    # InSight 4.5 N 135.6 E (TWINS, Banfield et al. 2020; shipped table): the sol-mean wind blows
    # from the SSE in northern spring and summer (Ls 0-180) and from the WNW in autumn and winter
    i, j = _ij(clim, 4.5, 135.6)
    u, v = clim.wind_east_ms[:, :, i, j].mean(axis=1), clim.wind_north_ms[:, :, i, j].mean(axis=1)
    frm = np.degrees(np.arctan2(-u, -v)) % 360
    assert np.all((frm[1:5] > 120) & (frm[1:5] < 200))  # Ls 30-150: from SE-S
    assert np.all((frm[7:11] > 250) & (frm[7:11] < 320))  # Ls 210-330: from W-WNW
    s = np.hypot(clim.wind_east_ms[:, :, i, j], clim.wind_north_ms[:, :, i, j])
    assert 3.0 < s.mean() < 6.0 and s.max() < 15.0  # mean field; the draws add the spread


def test_tide_rotation_sense_by_latitude(clim):
    """Anticlockwise in the northern tropics (TWINS at 4.5 N, VL1 at 22 N: Hess et al. 1976),
    mirrored (clockwise) in the southern tropics, and the inertial sense (clockwise in the north)
    poleward of the critical latitude."""
    flat = reference_climate(None)

    def area(lat, lon, s):
        i, j = _ij(flat, lat, lon)
        lt = (flat.ut_h + flat.lon_deg[j] / 15.0) % 24
        o = np.argsort(lt)
        u, v = flat.wind_east_ms[s, o, i, j], flat.wind_north_ms[s, o, i, j]
        return 0.5 * np.sum(u * np.roll(v, -1) - np.roll(u, -1) * v)

    for s in (0, 3, 6, 9):
        assert area(5.0, 135.0, s) > 0 and area(23.0, 312.0, s) > 0
        assert area(-5.0, 135.0, s) < 0 and area(-23.0, 312.0, s) < 0
    # mid-latitudes in local summer (no storm-season westerlies whose daytime mixing adds its own loop)
    assert area(49.0, 135.0, 3) < 0 and area(-49.0, 135.0, 9) > 0


def test_mirror_symmetry_of_the_large_scale_flow():
    flat = reference_climate(None)
    # u is even and v odd in latitude with the seasons shifted by 180 deg (Ls 15 <-> Ls 195)
    u, v = flat.wind_east_ms, flat.wind_north_ms
    np.testing.assert_allclose(u[0], u[6][:, ::-1], atol=1e-5)
    np.testing.assert_allclose(v[0], -v[6][:, ::-1], atol=1e-5)
    assert np.abs(v[0]).max() > 1.0  # not trivially zero


def test_storm_season_at_viking2_latitude(clim):
    # VL2 (48 N): calm summer, windy autumn-winter with afternoon maxima and large spread
    i, j = _ij(clim, 48.0, 134.3)
    s = np.hypot(clim.wind_east_ms[:, :, i, j], clim.wind_north_ms[:, :, i, j])
    lt = (clim.ut_h + clim.lon_deg[j] / 15.0) % 24
    winter, summer = s[9], s[3]  # Ls 285, Ls 105
    assert winter.mean() > 1.5 * summer.mean()
    assert winter[(lt > 12) & (lt < 16)].mean() > 1.5 * winter[(lt < 5) | (lt > 22)].mean()
    sd = clim.wind_sd_east_ms[:, :, i, j].mean(axis=1)
    assert sd[9] > 3.0 * sd[3]


def test_density_and_pressure(clim):
    rho0 = np.exp(clim.ln_density0)
    assert 0.010 < rho0.min() and rho0.max() < 0.025  # near-surface 0.01-0.02 kg/m^3 at the datum
    # hydrostatic: at Olympus Mons (21 km) density is ~e^-2 of the datum value
    assert np.exp(-21e3 / clim.scale_height_m) == pytest.approx(0.143, abs=0.01)


def test_slope_winds_up_by_day_down_at_night(clim):
    # slope winds on the west flank of Olympus Mons (ground rises toward east): up-slope
    # (eastward component grows) by day, down-slope at night, relative to a flat-terrain climate
    flat = reference_climate(None)
    i2, j2 = _ij(clim, 18.0, 221.0)
    assert height_at(builtin_terrain(), 18.0, 222.0) > height_at(builtin_terrain(), 18.0, 220.0)
    du = clim.wind_east_ms[:, :, i2, j2] - flat.wind_east_ms[:, :, i2, j2]
    lt2 = (clim.ut_h + clim.lon_deg[j2] / 15.0) % 24
    assert np.all(du[:, (lt2 > 11) & (lt2 < 17)] > 0) and np.all(du[:, (lt2 < 5) | (lt2 > 23)] < 0)


def test_dust_storm_variant(clim):
    storm = reference_climate(builtin_terrain(), variant="dust_storm")
    assert np.abs(storm.wind_east_ms).max() > 1.4 * np.abs(clim.wind_east_ms).max()
    assert storm.dust_opacity.min() > clim.dust_opacity.max()


def test_kernel_interpolation_against_grid(clim):
    fields, cgeom = clim.kernel_arrays()
    s, t, i, j = 4, 7, 50, 33
    u, v, q, su, sv = climate_sample(clim.ls_deg[s], clim.ut_h[t], clim.lat_deg[i], clim.lon_deg[j], fields, cgeom, True)
    assert (u, v, q) == pytest.approx((clim.wind_east_ms[s, t, i, j], clim.wind_north_ms[s, t, i, j], clim.ln_density0[s, t, i, j]), rel=1e-6)
    assert (su, sv) == pytest.approx((clim.wind_sd_east_ms[s, t, i, j], clim.wind_sd_north_ms[s, t, i, j]), rel=1e-6)
    assert climate_sample(clim.ls_deg[s], clim.ut_h[t], clim.lat_deg[i], clim.lon_deg[j], fields, cgeom, False)[3] == 0.0
    # halfway in season, UT and longitude: mean of the 8 neighbours
    u2 = climate_sample(clim.ls_deg[s] + 15, clim.ut_h[t] + 0.5, clim.lat_deg[i], clim.lon_deg[j] + 1.0, fields, cgeom, False)[0]
    ref = clim.wind_east_ms[s:s + 2, t:t + 2, i, j:j + 2].mean()
    assert u2 == pytest.approx(ref, rel=1e-5)
    # cyclic wraps: Ls 345 -> 15 (month 12 -> 1), UT 23 -> 0, lon 359 -> 1
    a = climate_sample(0.0, 23.5, clim.lat_deg[i], 0.0, fields, cgeom, False)[0]
    ref = clim.wind_east_ms[[11, 0]][:, [23, 0]][:, :, i][:, :, [179, 0]].mean()
    assert a == pytest.approx(ref, rel=1e-5)
    # latitude clamps beyond the outermost centres
    assert climate_sample(15.0, 0.0, 89.9, 1.0, fields, cgeom, False)[0] == pytest.approx(clim.wind_east_ms[0, 0, -1, 0], rel=1e-6)


def test_uniform_climate_zero_density():
    c = uniform_climate(3.0, -1.0, 0.0)
    fields, cgeom = c.kernel_arrays()
    u, v, q, su, sv = climate_sample(123.0, 7.0, -40.0, 300.0, fields, cgeom, True)
    assert (u, v) == (3.0, -1.0) and np.exp(q) == 0.0 and su == sv == 0.0


@pytest.mark.parametrize("variant", ["climatology", "dust_storm"])
def test_built_a_season_at_a_time_equals_all_seasons_at_once(variant):
    """reference_climate fills its grid one season at a time (to bound its memory); the model is
    elementwise, so all twelve seasons evaluated at once give the same bits."""
    from sim_core.environment import climate as cl

    terrain = builtin_terrain()
    g = reference_climate(terrain, variant=variant, resolution_deg=6.0, n_ut=8)
    slope = cl._slope_winds(terrain, g.lat_deg, g.lon_deg, 6.0)
    assert slope is not None and np.ptp(slope[0]) > 0.5  # slope winds present
    whole = cl._season_fields(g.ls_deg, g.ut_h, g.lat_deg, g.lon_deg, slope, variant, cl.REFERENCE_HEIGHT_M)
    shape = g.wind_east_ms.shape
    for name, a in zip(("wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k", "dust_opacity",
                        "wind_sd_east_ms"), whole):
        want = np.broadcast_to(a, shape).astype(np.float32)
        assert np.array_equal(getattr(g, name).view(np.uint32), want.view(np.uint32)), name
    assert np.array_equal(g.wind_sd_north_ms, g.wind_sd_east_ms)
    assert np.ptp(g.wind_east_ms) > 1.0 and np.ptp(g.ln_density0) > 0.1  # a real field, not a constant
