"""Reference climate: calibration against published magnitudes, kernel interpolation."""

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


def test_insight_winds_within_published_ranges(clim):
    # InSight 4.5 N 135.6 E: TWINS means 3.6 (winter) - 5.8 m/s (summer), Banfield et al. 2020;
    # daytime 2-5 m/s, periodic 10-20 m/s (Antol et al., NTRS 20050081845)
    i, j = _ij(clim, 4.5, 135.6)
    s = np.hypot(clim.wind_east_ms[:, :, i, j], clim.wind_north_ms[:, :, i, j])
    monthly = s.mean(axis=1)
    assert 2.5 < s.mean() < 5.8
    assert monthly.max() >= 3.6  # reaches the TWINS range in its windy season
    assert monthly.max() / monthly.min() > 1.3  # seasonal cycle
    assert 5.0 < s.max() < 20.0


def test_density_and_pressure(clim):
    rho0 = np.exp(clim.ln_density0)
    assert 0.010 < rho0.min() and rho0.max() < 0.025  # near-surface 0.01-0.02 kg/m^3 at the datum
    # hydrostatic: at Olympus Mons (21 km) density is ~e^-2 of the datum value
    assert np.exp(-21e3 / clim.scale_height_m) == pytest.approx(0.143, abs=0.01)


def test_diurnal_cycle_rotation_strength_and_slope_winds(clim):
    i, j = _ij(clim, 22.0, 200.0)  # flat northern plains, away from big slopes
    u, v = clim.wind_east_ms[3, :, i, j], clim.wind_north_ms[3, :, i, j]
    lt = (clim.ut_h + clim.lon_deg[j] / 15.0) % 24
    speed = np.hypot(u, v)
    day = (lt > 11) & (lt < 16)
    night = (lt < 5) | (lt > 22)
    assert speed[day].mean() > 1.5 * speed[night].mean()  # convective afternoons, stable nights
    ang = np.unwrap(np.arctan2(v, u)[np.argsort(lt)] - np.arctan2(v, u)[np.argsort(lt)].mean())
    assert ang[-1] - ang[0] < -np.pi  # clockwise rotation in the north over one sol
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
    assert (su, sv) == pytest.approx((clim.wind_sd_east_ms[s, i, j], clim.wind_sd_north_ms[s, i, j]), rel=1e-6)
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
