"""Near-surface climate as the kernel consumes it: one gridded representation.

:class:`ClimateGrid` holds near-surface wind at the rover's centre height, air density reduced
to the areoid (so the kernel can correct it hydrostatically to the MOLA height under the rover)
and temperature on a (season, UT, latitude, longitude) grid, the layout of the Mars Climate
Database (MCD): 12 months centred on Ls = 15, 45, ..., 345 deg and a UT axis (true solar time at
0 deg E, cyclic). The built-in :func:`reference_climate` and any MCD reader produce this same
object, so there is one climate data path into the kernel.

The **reference climate** is an analytic model written for this tool; it is *not* the MCD. It
is calibrated to published magnitudes only:

* mean near-surface winds at InSight (4.5 N, 135.6 E) ~3.6 m/s (northern winter) to 5.8 m/s
  (summer) (InSight/TWINS, Banfield et al. 2020, Nat. Geosci. 13, 190); typical daytime winds
  2-5 m/s with periodic 10-20 m/s (Antol et al., NTRS 20050081845);
* surface pressure ~610 Pa at the datum with the seasonal CO2 cycle of about +-10 % seen by the
  Viking landers (Hess et al. 1980, GRL 7, 197), scale height ~10.8 km;
* near-surface density 0.01-0.02 kg/m^3 (rho = p / (R_CO2 T)).

Its parts (all documented in :func:`reference_climate`): a large-scale flow (tropical easterlies,
winter-hemisphere westerlies, a cross-equatorial Hadley return flow toward the summer
hemisphere), a diurnal tide whose vector rotates once per sol (clockwise in the north), a
diurnal strength cycle (weak, stable nights; convective afternoons), slope winds from the
terrain gradient (up-slope by day, down-slope at night), and a diurnal temperature cycle.
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from ..constants import P_DATUM_PA, R_CO2_JKGK, SCALE_HEIGHT_M

__all__ = ["ClimateGrid", "reference_climate", "uniform_climate", "OBLIQUITY_DEG"]

#: Mars obliquity [deg] (MCD value).
OBLIQUITY_DEG = 25.1919
#: Scale on the synoptic + tidal winds, calibrated to InSight's mean speeds [-].
WIND_CALIBRATION = 1.4
#: Peak slope-wind speed [m/s] (katabatic/anabatic flow on the grid-scale slopes).
SLOPE_WIND_MAX_MS = 4.0
#: ln(density) floor used for zero density (exp of it is exactly 0.0 in float64).
_LN_ZERO = -1.0e4


def _regular(x: np.ndarray, name: str) -> tuple[float, float]:
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"climate axis {name} must be a non-empty 1-D array")
    if x.size == 1:
        return float(x[0]), 1.0
    d = np.diff(x)
    if not np.allclose(d, d[0], rtol=1e-6, atol=1e-9) or d[0] == 0:
        raise ValueError(f"climate axis {name} must be regularly spaced")
    return float(x[0]), float(d[0])


@dataclass(frozen=True)
class ClimateGrid:
    """Near-surface climate on a regular (season, UT, lat, lon) grid.

    ls_deg : (n_season,) season axis, areocentric solar longitude [deg], regular, cyclic over 360.
    ut_h : (n_ut,) universal time = true solar time at 0 deg E [h], regular, cyclic over 24.
    lat_deg : (n_lat,) latitude [deg N], regular (either direction), clamped beyond the ends.
    lon_deg : (n_lon,) east longitude [deg], regular, cyclic over 360 (may start at -180).
    wind_east_ms, wind_north_ms : (n_season, n_ut, n_lat, n_lon) wind at rover centre height [m/s].
    ln_density0 : same shape, ln of air density reduced to the areoid [ln(kg m^-3)];
        rho(z) = exp(ln_density0 - z / scale_height_m) at height z above the areoid.
    temperature_k : same shape, near-surface air temperature [K].
    dust_opacity : same shape, visible dust optical depth tau [-] (for the power budget).
    wind_sd_east_ms, wind_sd_north_ms : (n_season, n_lat, n_lon) or None, day-to-day standard
        deviation of the wind components [m/s] (MCD ``_sd``), drives the stochastic perturbations.
    surface_sw_flux_wm2 : main shape or None, downward short-wave flux at the surface [W/m^2].
    scale_height_m : hydrostatic scale height used for the height correction [m].
    name, source : description and provenance.
    """

    ls_deg: np.ndarray
    ut_h: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    wind_east_ms: np.ndarray
    wind_north_ms: np.ndarray
    ln_density0: np.ndarray
    temperature_k: np.ndarray
    dust_opacity: np.ndarray
    scale_height_m: float = SCALE_HEIGHT_M
    name: str = ""
    source: str = ""
    wind_sd_east_ms: np.ndarray | None = None
    wind_sd_north_ms: np.ndarray | None = None
    surface_sw_flux_wm2: np.ndarray | None = None

    def __post_init__(self) -> None:
        shape = (len(self.ls_deg), len(self.ut_h), len(self.lat_deg), len(self.lon_deg))
        for f in ("wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k", "dust_opacity"):
            a = getattr(self, f)
            if a.shape != shape:
                raise ValueError(f"ClimateGrid.{f} has shape {a.shape}, expected {shape}")
        if self.surface_sw_flux_wm2 is not None and self.surface_sw_flux_wm2.shape != shape:
            raise ValueError(f"ClimateGrid.surface_sw_flux_wm2 has shape {self.surface_sw_flux_wm2.shape}, expected {shape}")
        sd_shape = (shape[0], shape[2], shape[3])
        for f in ("wind_sd_east_ms", "wind_sd_north_ms"):
            a = getattr(self, f)
            if a is not None and a.shape != sd_shape:
                raise ValueError(f"ClimateGrid.{f} has shape {a.shape}, expected {sd_shape} (season, lat, lon)")
        for ax in ("ls_deg", "ut_h", "lat_deg", "lon_deg"):
            _regular(getattr(self, ax), ax)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Cached :meth:`_pack` (a grid is immutable; packing 100 MB costs ~0.3 s)."""
        cached = self.__dict__.get("_kernel_cache")
        if cached is None:
            cached = self._pack()
            object.__setattr__(self, "_kernel_cache", cached)  # frozen dataclass: memo only
        return cached

    def _pack(self) -> tuple[np.ndarray, np.ndarray]:
        """(fields, cgeom) for the kernel: fields (n_lat, n_lon, n_season, n_ut, 5) float32 of
        (u, v, ln rho0, sd_u, sd_v), place-major for cache locality; cgeom the 4 axis (origin, 1/step) pairs."""
        shape = self.wind_east_ms.shape
        sd = []
        for a in (self.wind_sd_east_ms, self.wind_sd_north_ms):
            sd.append(np.zeros(shape, np.float32) if a is None else np.broadcast_to(a[:, None], shape))
        stack = np.stack([self.wind_east_ms, self.wind_north_ms,
                          np.maximum(self.ln_density0, _LN_ZERO), sd[0], sd[1]], axis=-1)
        fields = np.ascontiguousarray(stack.transpose(2, 3, 0, 1, 4), dtype=np.float32)
        geo = []
        for ax in ("ls_deg", "ut_h", "lat_deg", "lon_deg"):
            x0, dx = _regular(getattr(self, ax), ax)
            geo.extend((x0, 1.0 / dx))
        return fields, np.array(geo, dtype=np.float64)

    def checksum(self) -> str:
        """SHA-256 over the kernel inputs: identifies the climate data used by a run."""
        cached = self.__dict__.get("_checksum_cache")
        if cached is not None:
            return cached
        fields, geo = self.kernel_arrays()
        h = hashlib.sha256(fields.tobytes())
        h.update(geo.tobytes())
        h.update(np.float64(self.scale_height_m).tobytes())
        object.__setattr__(self, "_checksum_cache", h.hexdigest())
        return h.hexdigest()

    def replace(self, **changes) -> "ClimateGrid":
        """A copy with some fields changed (its kernel arrays are packed afresh)."""
        return dataclasses.replace(self, **changes)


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


def reference_climate(terrain=None, *, variant: str = "climatology", resolution_deg: float = 2.0,
                      n_ut: int = 24) -> ClimateGrid:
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

    Notes
    -----
    At local true solar time LT [h], latitude phi, season Ls, with solar declination
    delta = asin(sin(25.19 deg) sin Ls):

    * large scale: u = -2 exp(-(phi/20)^2) + 5 [w_N G(phi-50) + w_S G(phi+50)] m/s with
      G(x) = exp(-(x/15)^2) and winter weights w_N = (1 - sin Ls)/2, w_S = (1 + sin Ls)/2;
      v = 1.5 sin(Ls) exp(-(phi/30)^2) m/s (toward the summer hemisphere);
    * tide: 2.5 cos(phi) m/s rotating once per sol, clockwise in the north
      (angle -tanh(phi/10) 2 pi LT/24), as the Viking/Pathfinder winds did;
    * day-to-day variability (per component SD): 0.5 m/s + 0.3 x the sol-mean speed;
    * calibration: (large scale + tide) x WIND_CALIBRATION (1.4) x strength;
    * strength: (0.6 + 0.9 max(0, sin(pi (LT - 7)/12))): weak stable
      nights, strongest early afternoon;
    * slope winds: 4 tanh(|grad h| / tan 1 deg) m/s along grad h, times cos(2 pi (LT - 14)/24):
      up-slope by day, down-slope at night (katabatic);
    * temperature: T = max(145, 150 + 65 sqrt(max(0, cos(phi - delta))) + 30 max(0, cos(phi - delta))
      cos(2 pi (LT - 15)/24)) K;
    * pressure at the areoid from :func:`_datum_pressure_pa`; rho0 = p0 / (R_CO2 T).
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

    L = ls[:, None, None, None]
    U = ut[None, :, None, None]
    PHI = lat[None, None, :, None]
    LAM = lon[None, None, None, :]
    phi_r = np.radians(PHI)
    ls_r = np.radians(L)
    lt = (U + LAM / 15.0) % 24.0
    decl = np.arcsin(np.sin(np.radians(OBLIQUITY_DEG)) * np.sin(ls_r))

    g = lambda x: np.exp(-(x / 15.0) ** 2)  # noqa: E731 - jet profile
    w_n = 0.5 * (1.0 - np.sin(ls_r))
    w_s = 0.5 * (1.0 + np.sin(ls_r))
    u_ls = -2.0 * np.exp(-(PHI / 20.0) ** 2) + 5.0 * (w_n * g(PHI - 50.0) + w_s * g(PHI + 50.0))
    v_ls = 1.5 * np.sin(ls_r) * np.exp(-(PHI / 30.0) ** 2)
    ang = -np.tanh(PHI / 10.0) * 2.0 * np.pi * lt / 24.0
    amp = 2.5 * np.cos(phi_r)
    u_tide = amp * np.cos(ang)
    v_tide = amp * np.sin(ang) * np.abs(np.tanh(PHI / 10.0))
    strength = 0.6 + 0.9 * np.maximum(0.0, np.sin(np.pi * (lt - 7.0) / 12.0))
    # one calibration factor on the synoptic + tidal flow: puts the monthly mean speed at
    # InSight's grid point into the published 3.6-5.8 m/s range (tests/test_climate.py)
    u = WIND_CALIBRATION * (u_ls + u_tide) * strength
    v = WIND_CALIBRATION * (v_ls + v_tide) * strength

    if terrain is not None and terrain.constant_slope_rad is None and terrain.height_m.size > 1:
        gx, gy = _smoothed_gradient(terrain, lat, lon, resolution_deg)
        gmag = np.hypot(gx, gy)
        speed = SLOPE_WIND_MAX_MS * np.tanh(gmag / np.tan(np.radians(1.0)))
        with np.errstate(invalid="ignore", divide="ignore"):
            ex = np.where(gmag > 0, gx / gmag, 0.0)
            ey = np.where(gmag > 0, gy / gmag, 0.0)
        diurnal = np.cos(2.0 * np.pi * (lt - 14.0) / 24.0)
        u = u + speed[None, None] * ex[None, None] * diurnal
        v = v + speed[None, None] * ey[None, None] * diurnal

    cz = np.maximum(0.0, np.cos(phi_r - decl))
    t_amp = 30.0 * cz * (0.5 if variant == "dust_storm" else 1.0)
    temp = np.maximum(145.0, 150.0 + 65.0 * np.sqrt(cz) + t_amp * np.cos(2.0 * np.pi * (lt - 15.0) / 24.0))
    p0 = _datum_pressure_pa(L)
    ln_rho0 = np.log(p0 / (R_CO2_JKGK * temp))
    tau = np.full(temp.shape, 3.0 if variant == "dust_storm" else 0.4)
    if variant == "dust_storm":
        u, v = 1.5 * u, 1.5 * v
    shape = (12, n_ut, nlat, 2 * nlat)
    f32 = lambda a: np.ascontiguousarray(np.broadcast_to(a, shape), dtype=np.float32)  # noqa: E731
    # day-to-day wind variability: 0.5 m/s floor plus 30 % of the sol-mean speed per component
    # (the order of MCD's near-surface rmsu/rmsv)
    sd = (0.5 + 0.3 * np.hypot(np.broadcast_to(u, shape), np.broadcast_to(v, shape)).mean(axis=1)).astype(np.float32)
    return ClimateGrid(
        ls_deg=ls, ut_h=ut, lat_deg=lat, lon_deg=lon,
        wind_east_ms=f32(u), wind_north_ms=f32(v), ln_density0=f32(ln_rho0),
        temperature_k=f32(temp), dust_opacity=f32(tau), scale_height_m=SCALE_HEIGHT_M,
        wind_sd_east_ms=sd, wind_sd_north_ms=sd.copy(),
        name=f"reference climate ({variant}, {resolution_deg} deg, {n_ut} UT/sol)",
        source="sim_core analytic reference climate (not MCD)"
        + (f"; slope winds from {terrain.name}" if terrain is not None else ""),
    )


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
