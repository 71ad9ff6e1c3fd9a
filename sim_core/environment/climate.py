"""Near-surface climate as the kernel consumes it: one gridded representation.

:class:`ClimateGrid` holds near-surface wind at the rover's centre height, air density reduced
to the areoid (so the kernel can correct it hydrostatically to the MOLA height under the rover)
and temperature on a (season, UT, latitude, longitude) grid, the layout of the Mars Climate
Database (MCD): 12 months centred on Ls = 15, 45, ..., 345 deg and a UT axis (true solar time at
0 deg E, cyclic). The built-in :func:`reference_climate` and any MCD reader produce this same
object, so there is one climate data path into the kernel.

The **reference climate** is a semi-empirical global model written for this tool; it is *not*
the MCD and it is not calibrated to the paper's Table 10. Its structure follows GCM and
zonally-symmetric model results: low-latitude surface easterlies and high-latitude westerlies in
winter ("A numerical model of the Martian polar cap winds", zonally symmetric primitive-equation
model), a cross-equatorial Hadley return flow toward the summer hemisphere made asymmetric by the
north-south topography slope (Zalucha, Plumb & Wilson 2010, J. Atmos. Sci. 67, 673), easterlies
around the summer polar cap (Tyler & Barnes 2005, JGR, doi:10.1029/2004JE002356). Its amplitudes and
phases are taken from the landed stations it is validated against (``sim_core.validation.climate``,
README "Climate validation"):

* InSight TWINS (4.5 N; Banfield et al. 2020): seasonal harmonics of the tropical mean flow, the
  diurnal tide (eastward maximum near 00:30, northward ~8-10 h later: anticlockwise) and the
  daytime spread of the wind direction;
* Viking Lander 1 (22 N; Hess et al. 1976): prevailing wind from the south, anticlockwise rotation;
* Viking Lander 2 (48 N; Hess et al. 1977, Tillman 1988): calm summers, windy autumn-winter with
  afternoon maxima and p95 of 12-17 m/s (storm-season westerlies and their spread);
* Phoenix (68 N; Holstein-Rathlou et al. 2010): summer easterlies of ~4 m/s;
* surface pressure ~610 Pa at the datum with the seasonal CO2 cycle of about +-10 % seen by the
  Viking landers (Hess et al. 1980, GRL 7, 197), scale height ~10.8 km; density 0.01-0.02 kg/m^3.

The northern-hemisphere terms are mirrored to the south (no station there). Slope winds follow
the MOLA gradient (up-slope by day, down-slope at night). The winds are given at
:data:`REFERENCE_HEIGHT_M` and moved to any height by a neutral log profile (:func:`at_height`).
"""

from __future__ import annotations

import math

import numpy as np

from ..constants import P_DATUM_PA, R_CO2_JKGK, SCALE_HEIGHT_M
from .grid import _LN_ZERO, ClimateGrid  # the grid lives below this module; imported from here too

__all__ = ["ClimateGrid", "reference_climate", "uniform_climate", "at_height", "log_profile_factor",
           "OBLIQUITY_DEG", "REFERENCE_HEIGHT_M", "ROUGHNESS_M"]

#: Mars obliquity [deg] (MCD value).
OBLIQUITY_DEG = 25.1919
#: Peak slope-wind speed [m/s] (katabatic/anabatic flow on the grid-scale slopes).
SLOPE_WIND_MAX_MS = 3.0


def uniform_climate(wind_east_ms: float, wind_north_ms: float, density_kgm3: float,
                    temperature_k: float = 210.0) -> ClimateGrid:
    """Constant wind [m/s] and density [kg/m^3] everywhere, with no height correction."""
    one = np.ones((1, 1, 1, 1), dtype=np.float32)
    ln_rho = np.log(density_kgm3) if density_kgm3 > 0 else _LN_ZERO
    return ClimateGrid(
        ls_deg=np.array([0.0]), ut_h=np.array([0.0]), lat_deg=np.array([0.0]), lon_deg=np.array([0.0]),
        wind_east_ms=one * wind_east_ms, wind_north_ms=one * wind_north_ms,
        ln_density0=one * ln_rho, temperature_k=one * temperature_k, dust_opacity=one * 0.0,
        scale_height_m=np.inf, name="uniform",
        source=f"uniform wind=({wind_east_ms}, {wind_north_ms}) m/s, rho={density_kgm3} kg/m^3",
    )


def _datum_pressure_pa(ls_deg: np.ndarray) -> np.ndarray:
    """Seasonal CO2 cycle of surface pressure at the areoid [Pa]: minimum near Ls 150
    (southern-winter cap), maximum near Ls 255, as at the Viking landers."""
    ls = np.radians(ls_deg)
    return P_DATUM_PA * (1.0 + 0.09 * np.cos(ls - np.radians(255.0))
                         + 0.07 * np.cos(2.0 * (ls - np.radians(240.0))))


#: Height of the analytic model's winds above the ground [m] (between the TWINS 1.4 m and the
#: Viking 1.6 m booms, so the station comparison hardly depends on the profile).
REFERENCE_HEIGHT_M = 1.5
#: Roughness length of the neutral log profile [m] (MCD's z0 over most of the planet).
ROUGHNESS_M = 0.01


def log_profile_factor(height_m: float, from_height_m: float = REFERENCE_HEIGHT_M, z0_m: float = ROUGHNESS_M) -> float:
    """Neutral log-profile ratio u(h)/u(h_from) = ln(h/z0)/ln(h_from/z0) [-] (0 at or below z0)."""
    if not (math.isfinite(height_m) and height_m > 0):
        raise ValueError(f"height_m must be > 0, got {height_m!r}")
    if height_m <= z0_m:
        return 0.0
    return math.log(height_m / z0_m) / math.log(from_height_m / z0_m)


def at_height(grid: ClimateGrid, height_m: float, from_height_m: float = REFERENCE_HEIGHT_M,
              z0_m: float = ROUGHNESS_M) -> ClimateGrid:
    """The grid with its winds and wind SDs moved from ``from_height_m`` to ``height_m`` [m] by the
    neutral log profile with roughness ``z0_m`` [m] (direction unchanged)."""
    f = log_profile_factor(height_m, from_height_m, z0_m)
    if f == 1.0:
        return grid
    # the factor rides along (ClimateGrid.wind_factor) instead of scaled copies of the arrays:
    # every height shares one packed grid (no rebuild, no 100 MB copy per rover radius)
    moved = grid.replace(wind_factor=grid.wind_factor * f,
                         name=grid.name.replace(f"at {from_height_m:g} m", f"at {height_m:g} m"),
                         source=grid.source + f"; winds moved {from_height_m:g} -> {height_m:g} m "
                                               f"(neutral log profile, z0 = {z0_m:g} m)")
    object.__setattr__(moved, "_packed_cache", grid._packed())
    return moved


# ----------------------------------------------------------------- the analytic circulation
# Written for the northern hemisphere as functions of |latitude| a [deg] and the *local* season
# L (Ls in the north, Ls + 180 in the south); the south is its mirror image (u even, v odd in
# latitude), blended across the equator over a few degrees so the cross-equatorial flow is smooth.

def _gauss(x, w):
    return np.exp(-(x / w) ** 2)


def _tropical_shape(a):
    return _gauss(a, 22.0) / _gauss(4.5, 22.0)  # 1 at InSight's latitude


def _tide_shape(a):
    # diurnal-tide amplitude: strongest in the tropics, about half of it at mid and high latitudes
    return (0.45 + 0.55 * _gauss(a, 15.0)) / (0.45 + 0.55 * _gauss(4.5, 15.0))


def _winter(L):
    """Storm-season weight: northern autumn to early spring, peak near Ls 300 (VL2: Ls 180-30)."""
    return 0.5 * (1.0 + np.cos(L - np.radians(300.0)))


def _northern_terms(a, L, lt):
    """Wind terms for the northern hemisphere at |lat| a [deg], local season L [rad], local time lt [h].

    Returns (u_mean, v_mean, u_tide, v_tide, u_mixed, storm_sd): sol-mean flow, diurnal tide,
    the mid-latitude westerly (mixed down by daytime convection) and the storm-activity SD."""
    sL, cL = np.sin(L), np.cos(L)
    w = 2.0 * np.pi / 24.0
    T = _tropical_shape(a)
    # tropical mean flow: easterly trades in local summer, westerlies in local winter, and the
    # Hadley cell's near-surface return flow toward the summer hemisphere (harmonics of TWINS)
    u_mean = (1.5 + 0.4 * cL - 3.6 * sL) * T
    v_mean = (1.1 - 0.3 * cL + 2.8 * sL) * T
    # polar summer easterlies around the retreating cap (Phoenix: ~4 m/s from the east)
    u_mean = u_mean - 3.5 * np.maximum(0.0, sL) * _gauss(a - 70.0, 18.0)
    # diurnal tide: eastward maximum near 00:30, northward maximum Delta hours later; Delta in
    # (0, 12) h is anticlockwise (TWINS, VL1); poleward of the critical latitude (~30 deg, where
    # the inertial period is one sol) the forced ellipse turns clockwise (Delta -> 18 h)
    P = _tide_shape(a)
    U1 = (3.5 + 1.8 * sL) * P
    V1 = (2.9 + 0.4 * sL) * P
    s = 0.5 * (1.0 + np.tanh((a - 30.0) / 5.0))
    delta = (7.8 + 2.2 * sL) * (1.0 - s) + 18.0 * s
    u_tide = U1 * np.cos(w * (lt - 0.5))
    v_tide = V1 * np.cos(w * (lt - 0.5 - delta))
    # mid-latitude westerlies of the storm season, mixed down by daytime convection (afternoon
    # maximum at VL2 in autumn and winter), weak under the stable night
    westerly = 5.5 * _winter(L) * _gauss(a - 55.0, 14.0)
    day = np.maximum(0.0, np.sin(np.pi * (lt - 8.0) / 12.0))
    u_mixed = westerly * (0.3 + 1.3 * day)
    storm_sd = 5.5 * _winter(L) * _gauss(a - 55.0, 14.0) * (0.7 + 0.6 * day)
    # daytime convective / mesoscale variability of the tropics: at InSight the midday mean vector
    # is a small fraction of the mean speed when the large-scale flow is weak (TWINS, Ls 180-360);
    # confined to low latitudes by VL2's small summer spread
    conv_sd = CONVECTIVE_SD_MS * _gauss(a, 28.0) * np.maximum(0.0, np.sin(np.pi * (lt - 7.5) / 9.0))
    return u_mean, v_mean, u_tide, v_tide, u_mixed, storm_sd + conv_sd


def _circulation(lat, ls_r, lt):
    """(u, v, storm SD) of the large-scale flow and tide at latitude lat [deg] (broadcast)."""
    wn = 0.5 * (1.0 + np.tanh(lat / 3.0))
    a = np.abs(lat)
    n = _northern_terms(a, ls_r, lt)
    sth = _northern_terms(a, ls_r + np.pi, lt)
    u = wn * (n[0] + n[2] + n[4]) + (1.0 - wn) * (sth[0] + sth[2] + sth[4])
    v = wn * (n[1] + n[3]) - (1.0 - wn) * (sth[1] + sth[3])
    sd = wn * n[5] + (1.0 - wn) * sth[5]
    return u, v, sd


#: Per-component day-to-day SD outside the storm belts [m/s] (VL2 summer: p95 - median ~ 1.5 m/s).
QUIET_SD_MS = 0.8
#: Peak (13 h) per-component SD of the tropical daytime convective variability [m/s].
CONVECTIVE_SD_MS = 4.5


def reference_climate(terrain=None, *, variant: str = "climatology", resolution_deg: float = 2.0,
                      n_ut: int = 24, height_m: float = REFERENCE_HEIGHT_M) -> ClimateGrid:
    """Build the analytic reference climate on a regular grid.

    Parameters
    ----------
    terrain : TerrainGrid or None
        Terrain for the slope winds (smoothed to the grid); ``None`` gives no slope winds.
    variant : {"climatology", "dust_storm"}
        ``dust_storm`` scales all winds by 1.5 (cf. Mars-GRAM's wind scale), sets the dust
        opacity to tau = 3 and halves the diurnal temperature amplitude.
    resolution_deg : float
        Grid spacing [deg]; 180 must be a multiple of it.
    n_ut : int
        Number of UT samples per sol (24: hourly).
    height_m : float
        Height above the ground of the winds [m]; the model is written for
        :data:`REFERENCE_HEIGHT_M` (1.5 m) and moved with a neutral log profile, z0 = 0.01 m.

    Notes
    -----
    A semi-empirical global circulation (see the module docstring and README "Climate
    validation"). With local true solar time LT [h], the northern-hemisphere terms at |lat| a and
    local season L (the south mirrors them: u even, v odd, seasons shifted by 180 deg):

    * tropical mean flow, shape exp(-(a/22)^2): u = 1.5 + 0.4 cos L - 3.6 sin L,
      v = 1.1 - 0.3 cos L + 2.8 sin L [m/s] (harmonic fit of the InSight TWINS seasonal means;
      summer easterlies and the Hadley return flow toward the summer hemisphere, winter westerlies);
    * polar summer easterlies: -3.5 max(0, sin L) exp(-((a - 70)/18)^2) (Phoenix);
    * diurnal tide: u = U1 cos(w(LT - 0.5)), v = V1 cos(w(LT - 0.5 - Delta)), U1 = (3.5 + 1.8 sin L) P,
      V1 = (2.9 + 0.4 sin L) P, P = 0.45 + 0.55 exp(-(a/15)^2) (normalised at 4.5 deg);
      Delta = 7.8 + 2.2 sin L h equatorward of 30 deg (anticlockwise, TWINS and VL1), 18 h poleward
      (clockwise, the inertial sense beyond the critical latitude);
    * storm-season westerlies 5.5 W(L) exp(-((a - 55)/14)^2), W(L) = (1 + cos(L - 300 deg))/2,
      times 0.55 + 0.9 max(0, sin(pi (LT - 8)/12)) (daytime mixing);
    * slope winds: 3 tanh(|grad h| / tan 1 deg) m/s along grad h of the MOLA terrain smoothed to
      the grid, times cos(2 pi (LT - 14)/24): up-slope by day, down-slope (katabatic) at night;
    * SD per component (semi-stochastic model): 0.8 m/s + 5.5 W(L) exp(-((a - 55)/14)^2)
      (baroclinic storms; VL2's autumn and winter p95 of 12-17 m/s) + 4.5 exp(-(a/28)^2)
      max(0, sin(pi (LT - 8.5)/9)) (tropical daytime convection; TWINS midday spread);
    * temperature: T = max(145, 150 + 65 sqrt(max(0, cos(phi - delta))) + 30 max(0, cos(phi - delta))
      cos(2 pi (LT - 15)/24)) K; pressure at the areoid from :func:`_datum_pressure_pa`;
      rho0 = p0 / (R_CO2 T).
    """
    if variant not in ("climatology", "dust_storm"):
        raise ValueError(f"variant must be 'climatology' or 'dust_storm', got {variant!r}")
    nlat = int(round(180.0 / resolution_deg))
    if abs(nlat * resolution_deg - 180.0) > 1e-9:
        raise ValueError(f"resolution_deg must divide 180, got {resolution_deg}")
    lat = -90.0 + resolution_deg * (np.arange(nlat) + 0.5)
    lon = resolution_deg * (np.arange(2 * nlat) + 0.5)
    ls = 15.0 + 30.0 * np.arange(12)
    ut = 24.0 * np.arange(n_ut) / n_ut

    shape = (12, n_ut, nlat, 2 * nlat)
    names = ("wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k", "dust_opacity", "wind_sd_east_ms")
    out = {k: np.empty(shape, np.float32) for k in names}
    slope = _slope_winds(terrain, lat, lon, resolution_deg)
    for i in range(ls.size):  # one season at a time: the float64 temporaries stay ~3 MB, not ~35 MB each
        for k, a in zip(names, _season_fields(ls[i:i + 1], ut, lat, lon, slope, variant, height_m)):
            out[k][i:i + 1] = np.broadcast_to(a, (1, *shape[1:]))
    return ClimateGrid(
        ls_deg=ls, ut_h=ut, lat_deg=lat, lon_deg=lon,
        wind_east_ms=out["wind_east_ms"], wind_north_ms=out["wind_north_ms"], ln_density0=out["ln_density0"],
        temperature_k=out["temperature_k"], dust_opacity=out["dust_opacity"], scale_height_m=SCALE_HEIGHT_M,
        wind_sd_east_ms=out["wind_sd_east_ms"], wind_sd_north_ms=out["wind_sd_east_ms"].copy(),
        name=f"reference climate ({variant}, {resolution_deg} deg, {n_ut} UT/sol, winds at {height_m:g} m)",
        source="sim_core analytic reference climate (not MCD)"
        + (f"; slope winds from {terrain.name}" if terrain is not None else ""),
    )


def _slope_winds(terrain, lat, lon, res):
    """(speed [m/s], e_x, e_y) of the slope winds on the (lat, lon) grid of spacing ``res`` [deg]:
    up the gradient of the terrain smoothed to the grid; None without a terrain map."""
    if terrain is None or terrain.constant_slope_rad is not None or terrain.height_m.size <= 1:
        return None
    gx, gy = _smoothed_gradient(terrain, lat, lon, res)
    gmag = np.hypot(gx, gy)
    speed = SLOPE_WIND_MAX_MS * np.tanh(gmag / np.tan(np.radians(1.0)))
    with np.errstate(invalid="ignore", divide="ignore"):
        return speed, np.where(gmag > 0, gx / gmag, 0.0), np.where(gmag > 0, gy / gmag, 0.0)


def _season_fields(ls, ut, lat, lon, slope, variant, height_m):
    """(u, v, ln rho0, T, tau, wind SD) [SI, float64, broadcastable to (season, UT, lat, lon)] of
    the reference climate for the seasons ``ls`` [deg]; ``slope`` = (speed, e_x, e_y) of the slope
    winds on the (lat, lon) grid or None. Elementwise in every axis, so any split of the seasons
    gives the same numbers."""
    L = ls[:, None, None, None]
    U = ut[None, :, None, None]
    PHI = lat[None, None, :, None]
    LAM = lon[None, None, None, :]
    phi_r = np.radians(PHI)
    ls_r = np.radians(L)
    lt = (U + LAM / 15.0) % 24.0
    decl = np.arcsin(np.sin(np.radians(OBLIQUITY_DEG)) * np.sin(ls_r))

    u, v, storm_sd = _circulation(PHI, ls_r, lt)
    if slope is not None:
        speed, ex, ey = slope
        diurnal = np.cos(2.0 * np.pi * (lt - 14.0) / 24.0)
        u = u + speed[None, None] * ex[None, None] * diurnal
        v = v + speed[None, None] * ey[None, None] * diurnal

    cz = np.maximum(0.0, np.cos(phi_r - decl))
    t_amp = 30.0 * cz * (0.5 if variant == "dust_storm" else 1.0)
    temp = np.maximum(145.0, 150.0 + 65.0 * np.sqrt(cz) + t_amp * np.cos(2.0 * np.pi * (lt - 15.0) / 24.0))
    p0 = _datum_pressure_pa(L)
    ln_rho0 = np.log(p0 / (R_CO2_JKGK * temp))
    tau = 3.0 if variant == "dust_storm" else 0.4
    f = log_profile_factor(height_m) * (1.5 if variant == "dust_storm" else 1.0)
    return f * u, f * v, ln_rho0, temp, np.float64(tau), f * (QUIET_SD_MS + storm_sd)


def _smoothed_gradient(terrain, lat, lon, res):
    """Gradient (dh/dx_east, dh/dy_north) [-] of the terrain block-averaged to the climate grid."""
    from .terrain import height_at

    sub = 4  # 4 x 4 samples per climate cell
    fl = -90.0 + res * (np.arange(lat.size * sub) + 0.5) / sub
    fo = res * (np.arange(lon.size * sub) + 0.5) / sub
    hh = height_at(terrain, fl[:, None], fo[None, :])
    hb = hh.reshape(lat.size, sub, lon.size, sub).mean(axis=(1, 3))
    r = 3.3895e6
    dy = np.radians(res) * r
    gy = np.gradient(hb, dy, axis=0)
    dx = np.radians(res) * r * np.maximum(np.cos(np.radians(lat)), 1e-3)[:, None]
    gx = (np.roll(hb, -1, axis=1) - np.roll(hb, 1, axis=1)) / (2.0 * dx)
    return gx, gy
