"""The climate grid: the one representation of the near-surface climate that the kernel consumes.

:class:`ClimateGrid` (season, UT, latitude, longitude; the Mars Climate Database layout) is filled
by the reference climate (:mod:`.climate`) and the MCD reader (:mod:`.mcd`), assembled for a run by
:mod:`.build` and sampled by :mod:`.sampling`. It sits at the bottom of sim_core.environment: it
imports none of those modules (its :meth:`ClimateGrid.climate_at` uses :mod:`.pointwise`, the
kernel's point sampler, and :mod:`.terrain`, neither of which imports a climate module).
"""

from __future__ import annotations

import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from ..constants import SCALE_HEIGHT_M

__all__ = ["ClimateGrid", "KERNEL_CHANNELS", "channel_views"]

#: ln(density) floor used for zero density (exp of it is exactly 0.0 in float64).
_LN_ZERO = -1.0e4


#: The grid fields packed for the kernel, in the order of the packed array's last axis.
KERNEL_CHANNELS = ("wind_east_ms", "wind_north_ms", "ln_density0", "wind_sd_east_ms", "wind_sd_north_ms")


def channel_views(fields: np.ndarray, writeable: bool = False) -> list[np.ndarray]:
    """The packed ``fields`` (lat, lon, season, UT, channel) as per-channel views in the grid's
    (season, UT, lat, lon) order, one per :data:`KERNEL_CHANNELS` entry; read-only unless
    ``writeable`` (they are the kernel's data: a write would bypass the grid's checksum)."""
    views = []
    for c in range(fields.shape[-1]):
        v = fields[..., c].transpose(2, 3, 0, 1)
        v.flags.writeable = writeable
        views.append(v)
    return views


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
    wind_sd_east_ms, wind_sd_north_ms : (n_season, n_lat, n_lon), the main shape (with a UT axis)
        or None: standard deviation of the wind components [m/s] (MCD ``_sd``; the reference
        climate's varies with local time), drives the stochastic perturbations.
    surface_sw_flux_wm2 : main shape or None, downward short-wave flux at the surface [W/m^2].
    scale_height_m : hydrostatic scale height used for the height correction [m].
    wind_factor : multiplies the wind and wind-SD arrays wherever they are read (the kernel,
        :func:`sim_core.climate_at`) [-]. :func:`at_height` moves a grid to another height by
        setting it, sharing every array (and the packed kernel arrays) with the grid it came from:
        a study over the rover radius builds and packs the climate once, not once per case.
    name, source : description and provenance.

    The kernel reads the winds, ln rho0 and wind SDs from one packed array (:meth:`kernel_arrays`,
    built on first use). Packing stores them once: each of those fields that the packed array holds
    bit for bit becomes a read-only view of it, in the shape above (the same values; a write,
    which the kernel would not have seen once the grid was packed, is now refused).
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
    wind_factor: float = 1.0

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
            if a is not None and a.shape != sd_shape and a.shape != shape:
                raise ValueError(f"ClimateGrid.{f} has shape {a.shape}, expected {sd_shape} (season, lat, lon) "
                                 f"or {shape} (season, UT, lat, lon)")
        for ax in ("ls_deg", "ut_h", "lat_deg", "lon_deg"):
            _regular(getattr(self, ax), ax)

    def kernel_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(fields, cgeom) for the kernel: the cached :meth:`_pack` (a grid is immutable; packing
        100 MB costs ~0.3 s) and cgeom = the 4 axis (origin, 1/step) pairs + ``wind_factor``."""
        cached = self.__dict__.get("_kernel_cache")
        if cached is None:
            fields, geo = self._packed()[:2]
            cached = (fields, np.append(geo, float(self.wind_factor)))
            object.__setattr__(self, "_kernel_cache", cached)  # frozen dataclass: memo only
        return cached

    def _packed(self) -> tuple[np.ndarray, np.ndarray, str]:
        """(fields, axis geometry, SHA-256 of fields), memoised; shared by the grids at_height makes.

        Packing makes the fields the one copy of the kernel's channels: each channel array that
        the fields hold bit for bit becomes a read-only view of them (the original is freed with
        its last reference), so a grid holds the winds, density and wind SDs once, not twice."""
        packed = self.__dict__.get("_packed_cache")
        if packed is None:
            fields, geo = self._pack()
            packed = (fields, geo, hashlib.sha256(memoryview(fields).cast("B")).hexdigest())
            object.__setattr__(self, "_packed_cache", packed)
            for name, view in zip(KERNEL_CHANNELS, channel_views(fields)):
                a = getattr(self, name)
                if (a is not None and a.dtype == view.dtype and a.shape == view.shape
                        and np.array_equal(a.view(np.uint32), view.view(np.uint32))):
                    object.__setattr__(self, name, view)  # frozen dataclass: the same values, stored once
        return packed

    def _pack(self) -> tuple[np.ndarray, np.ndarray]:
        """(fields, geo): fields (n_lat, n_lon, n_season, n_ut, 5) float32 of (u, v, ln rho0,
        sd_u, sd_v) as stored (``wind_factor`` not applied), place-major for cache locality;
        geo the 4 axis (origin, 1/step) pairs."""
        n_s, n_t, n_la, n_lo = self.wind_east_ms.shape
        fields = np.empty((n_la, n_lo, n_s, n_t, len(KERNEL_CHANNELS)), np.float32)
        for name, dst in zip(KERNEL_CHANNELS, channel_views(fields, writeable=True)):  # in place: no stacked copy
            a = getattr(self, name)
            if a is None:
                dst[...] = 0.0
            elif name == "ln_density0":
                dst[...] = np.maximum(a, _LN_ZERO)
            else:
                dst[...] = a if a.ndim == 4 else a[:, None]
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
        _, cgeom = self.kernel_arrays()
        h = hashlib.sha256(self._packed()[2].encode())  # the fields' own hash: 100 MB hashed once
        h.update(cgeom.tobytes())  # axes and wind_factor
        h.update(np.float64(self.scale_height_m).tobytes())
        object.__setattr__(self, "_checksum_cache", h.hexdigest())
        return h.hexdigest()

    def climate_at(self, lat_deg, lon_deg, ls_deg, local_time_h, terrain=None, samples: int = 0,
                   seed: int = 0) -> dict[str, np.ndarray]:
        """:func:`sim_core.climate_at` on this grid as it is (winds at the grid's own height);
        ``terrain`` gives the hydrostatic density correction (None: flat ground at the areoid)."""
        from .pointwise import prepare_points, sample_points
        from .terrain import flat_terrain

        points = prepare_points(lat_deg, lon_deg, ls_deg, local_time_h, samples, seed)
        return sample_points(flat_terrain() if terrain is None else terrain, self, 1.0, points, samples, seed)

    def replace(self, **changes) -> "ClimateGrid":
        """A copy with some fields changed (its kernel arrays are packed afresh; ``wind_factor``
        is kept unless changed, and applies to new wind arrays too)."""
        return dataclasses.replace(self, **changes)
