"""Mars Climate Database (MCD v5.3 / v6.1) reader: near-surface fields as a :class:`ClimateGrid`.

The Mars Climate Database (Forget et al. 1999, JGR 104, 24155; Millour et al. 2018, EPSC;
www-mars.lmd.jussieu.fr) is free on request from LMD and **not redistributable**; this module
reads a user's copy directly with netCDF4 (no Fortran, no MCD code) and turns one scenario into
the same :class:`~sim_core.environment.climate.ClimateGrid` the built-in reference climate
produces, so there is one climate data path into the kernel.

Files read (``NN`` = 01..12, one per 30 deg of Ls, month NN centred on Ls = 30 (NN - 1) + 15):

* ``<dir>/<scenario dir>/<scen>_<NN>_me.nc``: monthly means at 12 UT, dims ``(Time, altitude,
  latitude, longitude)`` / ``(Time, latitude, longitude)``; only the first (lowest) level of
  ``u``, ``v``, ``rho``, ``temp`` and the 2-D ``ps``, ``tsurf``, ``tau_pref_gcm``,
  ``fluxsurf_dn_sw`` (optional), and the 1-D hybrid coefficients ``aps``, ``bps``;
* ``<scen>_<NN>_sd.nc``: day-to-day RMS without a ``Time`` dimension; level 1 of ``armsu``/
  ``armsv`` (altitude-wise, what MCD uses at a height above the surface), else ``rmsu``/``rmsv``,
  and when present ``armsrho``/``rmsrho``, ``armstemp``/``rmstemp``, ``rmsps``;
* ``<dir>/mountain.nc``: ``orography`` (GCM surface height above the areoid [m]) and ``z0`` [m].

Scenario directories (the same names in v5.3 and v6.1; the low files of all three EUV variants
live in ``clim_aveEUV``): ``clim`` -> ``clim_aveEUV`` (or a plain ``clim``), ``strm``, ``warm``,
``cold``, ``MY24`` .. ``MY35`` (MY34-35 in v6.1 only). The version is taken from a ``version``
or ``mcd_version`` global attribute when present, otherwise inferred: v6.1's ``mountain.nc``
carries ``albedodat``/``inertiedat``/``watercaptag`` and its data directory ``slope_map.nc``
(inference from the MCD 6.1 documentation; v5.3 has neither).

Axes of the result: ``lat_deg`` ascending (MCD stores north -> south; flipped), ``lon_deg`` as
stored (-180 .. 174.375, cyclic), ``ut_h`` = 0, 2, .., 22 (the ``Time`` values 2, 4, .., 24 are
UT = true solar time at 0 deg E; 24 h is 0 h; cyclic), ``ls_deg`` = 15, 45, .., 345 (cyclic:
the kernel interpolates linearly between month centres and wraps 12 <-> 1, as MCD's ``season2``).

Simplifications against MCD's ``call_mcd`` (documented, deliberate):

* **Wind below level 1: neutral log profile.** MCD uses Monin-Obukhov similarity with a bulk
  Richardson number and a convective gust term. Here u(z) = u1 ln(z/z0) / ln(z1/z0) with the
  local ``z0`` from ``mountain.nc``, direction that of level 1, zero at or below z0 and u1 at or
  above z1 (no extrapolation above level 1). This is exact for neutral stratification; it
  overestimates the wind under stable nights and underestimates it in convective afternoons
  (by ~10-30 % at a few metres; the rover sits well inside the first layer, so the mean flow
  is still level-1 driven).
* **Level-1 height** per cell and UT from MCD's own hydrostatic formula (``getsi``):
  z1 = -(R1 T1 / g) ln(sigma1), sigma1 = p1/ps, p1 = aps(1) + bps(1) ps, R1 = p1/(rho1 T1),
  g = 3.7257964 m/s^2 (MCD's g at the surface).
* **Temperature** at the rover height with the same neutral profile between ``tsurf`` at z0 and
  T1 at z1 (MCD reconstructs T similarly with its similarity functions).
* **Density** at the rover height h: p(h) = ps sigma1^(h/z1) (isothermal hydrostatic within
  the first layer) and rho(h) = p(h)/(R1 T(h)). It is then reduced to the areoid with the GCM
  orography, ``ln_density0 = ln rho(h) + z_orog / H`` with H = ``ClimateGrid.scale_height_m``
  (10.8 km); the kernel's ``exp(ln_density0 - z_MOLA / H)`` therefore reproduces "surface
  density corrected hydrostatically from the GCM to the MOLA height" (MCD's high-resolution
  mode uses a local H = 191 T(1 km)/3.73 and a seasonal pressure factor; the constant H differs
  by a few percent of (z_MOLA - z_GCM)/H, i.e. < 1 % for typical few-hundred-metre offsets).
  Surface pressure is reduced the same way (``extras['ln_pressure0']``).
* **Dust opacity**: ``tau_pref_gcm`` (visible, at 610 Pa) x ps/610 = column opacity at the GCM
  surface (no MOLA correction).
* **Wind standard deviations**: level-1 day-to-day RMS scaled by the UT-mean of the same
  log-profile factor as the mean wind (the log profile is linear in u1, so a day-to-day change
  of u1 changes u(h) by the same factor; MCD instead keeps the level-1 RMS below level 1).
  The unscaled level-1 values are in ``extras``.
* **Dust storm** (``strm``): MCD has storm months 07-12 only (Ls >= 180; ``call_mcd`` fails with
  ier = 14 below) and clamps to months 7 and 12 inside that range. The kernel's season axis is
  cyclic and regular, so the storm grid has 24 season nodes every 15 deg of Ls: month centres
  and month boundaries (boundary = mean of the two neighbours, so linear interpolation between
  centres is reproduced exactly). For Ls >= 180 it is exactly MCD's storm scenario (Ls 180 node
  = month 7, Ls 360 node = month 12: the clamps). Months 01-06 (Ls < 180), where no storm data
  exist, are filled from ``clim`` of the same directory with a :class:`MCDWarning` (the
  transitions are confined to Ls 165-180 and 0-15); ``storm_fill=None`` refuses instead, and
  a missing ``clim`` raises.
* **Mars-year scenarios** wrap 12 -> 1 within the same year (MCD wraps into the next year).
* Thermosphere files, EOF and gravity-wave perturbations, slope winds and the high-resolution
  pressure factor are not used.

Caching: each month's prepared arrays (a few MB) are written once to ``<cache>/mcd/`` as an
uncompressed ``.npz`` (atomic: temporary file + :func:`os.replace`) keyed by SHA-256 of the
reader version, the rover height and the name, size and mtime of the ``_me``, ``_sd`` and
``mountain.nc`` files; ``<cache>`` is ``$TUMBLEWEED_CACHE`` or ``~/.cache/tumbleweed``. A cache
hit opens no netCDF file. A simulation never reads the netCDF files per step: the kernel reads
only the in-memory :class:`ClimateGrid`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import P_DATUM_PA, SCALE_HEIGHT_M
from .grid import ClimateGrid

__all__ = [
    "MCDFileError",
    "MCDWarning",
    "MCDData",
    "MCD_GRAVITY_MS2",
    "STORM_MONTHS",
    "load_mcd",
    "read_mcd",
    "list_mcd_scenarios",
    "scenario_directory",
    "mcd_cache_dir",
]

#: Bump when the prepared arrays change meaning (invalidates the on-disk cache).
READER_VERSION = 1
#: Surface gravity MCD uses in its hydrostatic level heights [m s^-2] (``getsi``).
MCD_GRAVITY_MS2 = 3.7257964
#: Months that exist for the dust-storm scenario (Ls >= 180).
STORM_MONTHS = tuple(range(7, 13))
#: Month-centre Ls [deg] of months 1..12.
MONTH_LS_DEG = 15.0 + 30.0 * np.arange(12)

_FIELDS_3D = ("u", "v", "rho", "temp")
_FIELDS_2D = ("ps", "tsurf", "tau_pref_gcm")
_DIMS_3D = ("time", "altitude", "latitude", "longitude")
_DIMS_2D = ("time", "latitude", "longitude")
_SCEN_DIRS = {"clim": ("clim_aveEUV", "clim"), "strm": ("strm",), "warm": ("warm",), "cold": ("cold",)}
_ALIASES = {
    "clim": "clim", "climatology": "clim", "clim_aveeuv": "clim", "clim_mineuv": "clim",
    "clim_maxeuv": "clim", "strm": "strm", "storm": "strm", "dust_storm": "strm",
    "dust-storm": "strm", "warm": "warm", "cold": "cold",
}
_MY = re.compile(r"^my(\d{2})$", re.IGNORECASE)


class MCDFileError(ValueError):
    """An MCD data directory or file is missing, unreadable, or has the wrong layout."""


class MCDWarning(UserWarning):
    """A documented substitution was made while reading the MCD (e.g. storm months 1-6 from clim)."""


@dataclass(frozen=True)
class MCDData:
    """What :func:`load_mcd` returns.

    grid : the kernel's :class:`ClimateGrid`.
    extras : other prepared fields, all on the grid's axes (flipped latitudes, UT 0..22):
        ``ln_pressure0`` (season, ut, lat, lon) ln of surface pressure reduced to the areoid
        [ln Pa] (p(z) = exp(ln_pressure0 - z/H)); ``surface_temperature_k`` (tsurf);
        ``level1_height_m`` (z1 from aps/bps); ``surface_sw_flux_wm2`` (``fluxsurf_dn_sw``,
        if the files have it); ``level1_wind_sd_east_ms``/``_north_ms`` (season, lat, lon,
        unscaled level-1 RMS); ``density_sd_kgm3``, ``temperature_sd_k`` (level 1) and
        ``surface_pressure_sd_pa`` (season, lat, lon) where the ``_sd`` files have them;
        ``z0_m``, ``orography_m`` (lat, lon).
    info : version, scenario, directory, files, months filled from another scenario.
    """

    grid: ClimateGrid
    extras: dict[str, np.ndarray] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------- directory layout

def _canonical(scenario: str) -> str:
    s = str(scenario).strip()
    m = _MY.match(s)
    if m:
        return f"MY{m.group(1)}"
    key = s.lower()
    if key not in _ALIASES:
        raise MCDFileError(
            f"unknown MCD scenario {scenario!r}: expected clim, strm, warm, cold or MY24..MY35")
    return _ALIASES[key]


def _dir_candidates(scen: str) -> tuple[str, ...]:
    return _SCEN_DIRS.get(scen, (scen,))


def _data_dir(mcd_dir: str | os.PathLike) -> Path:
    if mcd_dir is None or str(mcd_dir) == "":
        raise MCDFileError("no MCD data directory given (environment.mcd_dir)")
    d = Path(mcd_dir).expanduser()
    if not d.is_dir():
        raise MCDFileError(f"{d}: MCD data directory does not exist or is not a directory")
    return d


def scenario_directory(mcd_dir: str | os.PathLike, scenario: str) -> Path:
    """The directory holding the low ``_me``/``_sd`` files of ``scenario`` in ``mcd_dir``."""
    d = _data_dir(mcd_dir)
    scen = _canonical(scenario)
    for name in _dir_candidates(scen):
        p = d / name
        if p.is_dir():
            return p
    raise MCDFileError(f"{d}: no directory for MCD scenario {scen!r} "
                       f"(looked for {', '.join(_dir_candidates(scen))})")


def _month_files(sdir: Path, scen: str, month: int) -> tuple[Path, Path]:
    return sdir / f"{scen}_{month:02d}_me.nc", sdir / f"{scen}_{month:02d}_sd.nc"


def _months_available(sdir: Path, scen: str) -> list[int]:
    return [m for m in range(1, 13) if all(p.is_file() for p in _month_files(sdir, scen, m))]


def list_mcd_scenarios(mcd_dir: str | os.PathLike) -> list[str]:
    """Scenarios :func:`read_mcd` can load with its defaults from ``mcd_dir``: ``mountain.nc``
    present and all 12 months of ``_me`` + ``_sd`` (``strm``: months 07-12, plus months 01-06
    of ``clim``, which fill Ls < 180). Order: clim, strm, warm, cold, MY24, MY25, ...; an empty
    list if there is no usable scenario. Only file names are checked (no file is opened)."""
    d = _data_dir(mcd_dir)
    if not (d / "mountain.nc").is_file():
        return []
    out = []
    names = ["clim", "strm", "warm", "cold"] + sorted(
        {f"MY{m.group(1)}" for p in d.iterdir() if p.is_dir() and (m := _MY.match(p.name))})
    for scen in names:
        try:
            sdir = scenario_directory(d, scen)
        except MCDFileError:
            continue
        have = set(_months_available(sdir, scen))
        need = set(STORM_MONTHS) if scen == "strm" else set(range(1, 13))
        if need <= have and (scen != "strm" or "clim" in out
                             or set(range(1, 7)) <= set(_clim_months(d))):
            out.append(scen)
    return out


def _clim_months(d: Path) -> list[int]:
    try:
        return _months_available(scenario_directory(d, "clim"), "clim")
    except MCDFileError:
        return []


def mcd_cache_dir() -> Path:
    """``$TUMBLEWEED_CACHE/mcd`` or ``~/.cache/tumbleweed/mcd``."""
    from .terrain import cache_dir

    return cache_dir() / "mcd"


# --------------------------------------------------------------------------- netCDF access

def _open(path: Path):
    import netCDF4

    if not path.is_file():
        raise MCDFileError(f"{path}: file not found")
    try:
        ds = netCDF4.Dataset(str(path), "r")
    except Exception as exc:  # noqa: BLE001 - netCDF4 raises OSError/RuntimeError variants
        raise MCDFileError(f"{path}: cannot open as netCDF (truncated or not a netCDF file): {exc}") from None
    if str(getattr(ds, "data_model", "")).startswith("NETCDF3"):
        # classic files are not self-checking: the library reads past the end as zeros
        need = sum(int(v.size) * v.dtype.itemsize for v in ds.variables.values() if hasattr(v.dtype, "itemsize"))
        size = path.stat().st_size
        if size < need:
            ds.close()
            raise MCDFileError(f"{path}: truncated file ({size} bytes; its variables need at least {need})")
    return ds


def _var(ds, path: Path, name: str, *, required: bool = True):
    if name in ds.variables:
        return ds.variables[name]
    if required:
        raise MCDFileError(f"{path}: variable {name!r} is missing")
    return None


def _dims_ok(var, expected: tuple[str, ...]) -> bool:
    return tuple(d.lower() for d in var.dimensions) == expected


def _values(var, path: Path, index=Ellipsis) -> np.ndarray:
    try:
        a = var[index]
    except Exception as exc:  # noqa: BLE001 - truncated data raise inside the netCDF library
        raise MCDFileError(f"{path}: cannot read variable {var.name!r} (truncated file?): {exc}") from None
    if np.ma.isMaskedArray(a):
        if np.ma.is_masked(a):
            raise MCDFileError(f"{path}: variable {var.name!r} has {int(np.ma.count_masked(a))} "
                               f"fill/missing values")
        a = np.ma.getdata(a)
    a = np.asarray(a, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise MCDFileError(f"{path}: variable {var.name!r} has non-finite values")
    if np.any(a == -999.0) and var.name not in ("orography",):
        raise MCDFileError(f"{path}: variable {var.name!r} holds MCD error values (-999)")
    return a


def _axis_values(ds, path: Path, name: str) -> np.ndarray:
    v = _var(ds, path, name)
    a = _values(v, path)
    if a.ndim != 1:
        raise MCDFileError(f"{path}: coordinate {name!r} must be 1-D, has shape {a.shape}")
    return a


@dataclass
class _Grid:
    lat: np.ndarray  # as stored
    lon: np.ndarray  # as stored, without a cyclic duplicate column
    n_lon_stored: int
    flip: bool  # stored north -> south
    ut_order: np.ndarray  # indices into the stored Time axis giving UT 0, dt, 2 dt, ...
    ut: np.ndarray  # 0, dt, ...


def _lat_lon(ds, path: Path) -> tuple[np.ndarray, np.ndarray, int, bool]:
    lat = _axis_values(ds, path, "latitude")
    lon = _axis_values(ds, path, "longitude")
    if lat.size < 2:
        raise MCDFileError(f"{path}: latitude axis needs at least 2 values, has {lat.size}")
    dl = np.diff(lat)
    if not (np.allclose(dl, dl[0], rtol=1e-5, atol=1e-6) and dl[0] != 0):
        raise MCDFileError(f"{path}: latitude axis is not regularly spaced")
    if lat.min() < -90.0 - 1e-6 or lat.max() > 90.0 + 1e-6:
        raise MCDFileError(f"{path}: latitudes outside [-90, 90]")
    n_stored = lon.size
    if lon.size >= 2 and abs(lon[-1] - lon[0] - 360.0) < 1e-4:
        lon = lon[:-1]  # cyclic duplicate column
    if lon.size < 2:
        raise MCDFileError(f"{path}: longitude axis needs at least 2 values")
    do = np.diff(lon)
    if not (np.allclose(do, do[0], rtol=1e-5, atol=1e-6) and do[0] > 0):
        raise MCDFileError(f"{path}: longitude axis is not regularly increasing")
    if abs(do[0] * lon.size - 360.0) > 1e-3:
        raise MCDFileError(f"{path}: longitude axis does not cover 360 deg "
                           f"({lon.size} x {do[0]:g} deg)")
    return lat, lon, n_stored, bool(dl[0] < 0)


def _time_axis(ds, path: Path, n_time: int) -> tuple[np.ndarray, np.ndarray]:
    """Order of the stored Time indices that gives UT = 0, dt, ..., and that UT axis [h]."""
    if "Time" in ds.variables or "time" in ds.variables:
        t = _values(ds.variables["Time" if "Time" in ds.variables else "time"], path)
        if t.shape != (n_time,):
            raise MCDFileError(f"{path}: Time coordinate has shape {t.shape}, expected ({n_time},)")
    else:
        t = 24.0 / n_time * np.arange(1, n_time + 1)  # MCD convention: index i is UT = 24 i / n
    if n_time == 12 and np.allclose(t, np.arange(1, 13)):
        t = 2.0 * t  # Time stored as the index 1..12 (i is UT = 2i h)
    ut = np.mod(t, 24.0)
    order = np.argsort(ut, kind="stable")
    us = ut[order]
    step = 24.0 / n_time
    if not np.allclose(us - us[0], step * np.arange(n_time), atol=1e-4):
        raise MCDFileError(f"{path}: Time axis {t.tolist()} is not {n_time} regular UT values over 24 h")
    return order, us


def _grid_of(ds, path: Path) -> _Grid:
    lat, lon, n_stored, flip = _lat_lon(ds, path)
    tdim = next((d for d in ds.dimensions if d.lower() == "time"), None)
    if tdim is None:
        raise MCDFileError(f"{path}: no 'Time' dimension (expected a monthly-mean _me file)")
    order, ut = _time_axis(ds, path, len(ds.dimensions[tdim]))
    return _Grid(lat, lon, n_stored, flip, order, ut)


def _check_shape(var, path: Path, dims: tuple[str, ...], shape: tuple[int, ...]) -> None:
    if not _dims_ok(var, dims):
        raise MCDFileError(f"{path}: variable {var.name!r} has dimensions {var.dimensions}, "
                           f"expected ({', '.join(dims)})")
    if tuple(var.shape) != tuple(shape):
        raise MCDFileError(f"{path}: variable {var.name!r} has shape {var.shape}, expected {shape}")


def _fix_lonlat(a: np.ndarray, g: _Grid) -> np.ndarray:
    """Drop a cyclic duplicate longitude column and flip to ascending latitude (last two axes)."""
    a = a[..., : g.lon.size]
    if g.flip:
        a = a[..., ::-1, :]
    return a


def _level1_index(ds, path: Path, n_alt: int) -> int:
    if "altitude" in ds.variables and n_alt > 1:
        alt = _values(ds.variables["altitude"], path)
        if alt.shape == (n_alt,) and alt[-1] < alt[0]:
            return n_alt - 1
    return 0


def _read_mountain(path: Path, lat: np.ndarray, lon_n: int, n_lat: int) -> tuple[np.ndarray, np.ndarray, str | None]:
    """(orography [m], z0 [m], version hint) on the stored (lat, lon) grid of the _me files."""
    ds = _open(path)
    try:
        hint = None
        for key in ("version", "mcd_version", "MCD_version"):
            if key in ds.ncattrs():
                hint = str(ds.getncattr(key))
        if hint is None and any(n in ds.variables for n in ("albedodat", "inertiedat", "watercaptag")):
            hint = "6.1"
        flip_rel = False
        if "latitude" in ds.variables:
            mlat = _values(ds.variables["latitude"], path)
            if mlat.shape != (n_lat,):
                raise MCDFileError(f"{path}: latitude has {mlat.size} values, the _me files have {n_lat}")
            if np.allclose(mlat, lat[::-1], atol=1e-3) and not np.allclose(mlat, lat, atol=1e-3):
                flip_rel = True
            elif not np.allclose(mlat, lat, atol=1e-3):
                raise MCDFileError(f"{path}: latitudes differ from those of the _me files")
        out = []
        for name in ("orography", "z0"):
            v = _var(ds, path, name)
            a = _values(v, path)
            while a.ndim > 2 and a.shape[0] == 1:
                a = a[0]
            if a.ndim != 2 or a.shape[0] != n_lat or a.shape[1] not in (lon_n, lon_n + 1):
                raise MCDFileError(f"{path}: variable {name!r} has shape {v.shape}, expected "
                                   f"(latitude={n_lat}, longitude={lon_n})")
            a = a[:, :lon_n]
            out.append(a[::-1] if flip_rel else a)
        if np.any(out[1] <= 0):
            raise MCDFileError(f"{path}: variable 'z0' has non-positive roughness lengths")
        return out[0], out[1], hint
    finally:
        ds.close()


# --------------------------------------------------------------------------- preparation

def _log_factor(h: float, z0: np.ndarray, z1: np.ndarray) -> np.ndarray:
    """Neutral log-profile factor ln(h/z0)/ln(z1/z0), 0 at or below z0, 1 at or above z1."""
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.log(h / z0) / np.log(z1 / z0)
    f = np.where(h <= z0, 0.0, np.where(h >= z1, 1.0, f))
    return np.clip(f, 0.0, 1.0)


def _prepare_month(me: Path, sd: Path, orog: np.ndarray, z0: np.ndarray, rover_height_m: float,
                   scale_height_m: float, expect: _Grid | None) -> tuple[dict[str, np.ndarray], _Grid]:
    """Read one month's files and return its prepared arrays on the output axes (float32)."""
    ds = _open(me)
    try:
        g = _grid_of(ds, me)
        if expect is not None and (g.lat.shape != expect.lat.shape or not np.allclose(g.lat, expect.lat)
                                   or g.lon.shape != expect.lon.shape or not np.allclose(g.lon, expect.lon)
                                   or g.ut.shape != expect.ut.shape):
            raise MCDFileError(f"{me}: grid differs from the other months of the scenario")
        n_t = g.ut.size
        n_lat, n_lon_s = g.lat.size, g.n_lon_stored
        u_var = _var(ds, me, "u")
        if len(u_var.shape) != 4:
            raise MCDFileError(f"{me}: variable 'u' has shape {u_var.shape}, expected "
                               f"(Time, altitude, latitude, longitude)")
        n_alt = u_var.shape[1]
        shape3 = (n_t, n_alt, n_lat, n_lon_s)
        k1 = _level1_index(ds, me, n_alt)
        lev = {}
        for name in _FIELDS_3D:
            v = _var(ds, me, name)
            _check_shape(v, me, _DIMS_3D, shape3)
            lev[name] = _values(v, me, (slice(None), k1, slice(None), slice(None)))
        sfc = {}
        for name in _FIELDS_2D + ("fluxsurf_dn_sw",):
            v = _var(ds, me, name, required=name != "fluxsurf_dn_sw")
            if v is None:
                continue
            _check_shape(v, me, _DIMS_2D, (n_t, n_lat, n_lon_s))
            sfc[name] = _values(v, me)
        hyb = []
        for name in ("aps", "bps"):
            v = _var(ds, me, name)
            a = _values(v, me)
            if a.shape != (n_alt,):
                raise MCDFileError(f"{me}: variable {name!r} has shape {a.shape}, expected (altitude={n_alt},)")
            hyb.append(float(a[k1]))
    finally:
        ds.close()

    for name, vals in (("ps", sfc["ps"]), ("rho", lev["rho"]), ("temp", lev["temp"]), ("tsurf", sfc["tsurf"])):
        if np.any(vals <= 0):
            raise MCDFileError(f"{me}: variable {name!r} has non-positive values")

    # order: stored Time -> UT 0..; then longitudes/latitudes to the output axes
    def fix(a):
        return _fix_lonlat(a[g.ut_order], g)

    u1, v1, rho1, t1 = (fix(lev[k]) for k in ("u", "v", "rho", "temp"))
    ps, tsurf, taup = (fix(sfc[k]) for k in ("ps", "tsurf", "tau_pref_gcm"))
    zo = _fix_lonlat(orog, g)[None]
    z0o = _fix_lonlat(z0, g)[None]

    p1 = hyb[0] + hyb[1] * ps
    sigma1 = p1 / ps
    if np.any(sigma1 <= 0) or np.any(sigma1 >= 1):
        raise MCDFileError(f"{me}: level 1 from aps/bps is not above the surface (p1/ps = "
                           f"{float(sigma1.min()):.4g}..{float(sigma1.max()):.4g})")
    r1 = p1 / (rho1 * t1)
    z1 = -(r1 * t1 / MCD_GRAVITY_MS2) * np.log(sigma1)
    h = float(rover_height_m)
    f = _log_factor(h, z0o, z1)
    temp_h = tsurf + (t1 - tsurf) * f
    ln_p_h = np.log(ps) + (h / z1) * np.log(sigma1)
    ln_rho_h = ln_p_h - np.log(r1 * temp_h)
    H = scale_height_m
    out = {
        "wind_east_ms": u1 * f,
        "wind_north_ms": v1 * f,
        "ln_density0": ln_rho_h + zo / H,
        "temperature_k": temp_h,
        "dust_opacity": taup * ps / P_DATUM_PA,
        "ln_pressure0": np.log(ps) + zo / H,
        "surface_temperature_k": tsurf,
        "level1_height_m": z1,
    }
    if "fluxsurf_dn_sw" in sfc:
        out["surface_sw_flux_wm2"] = fix(sfc["fluxsurf_dn_sw"])
    f_mean = f.mean(axis=0)

    ds = _open(sd)
    try:
        lat_sd = _axis_values(ds, sd, "latitude") if "latitude" in ds.variables else g.lat
        if lat_sd.shape != g.lat.shape or not np.allclose(lat_sd, g.lat, atol=1e-3):
            raise MCDFileError(f"{sd}: latitudes differ from those of {me.name}")
        def level1_sd(names):
            for name in names:
                v = _var(ds, sd, name, required=False)
                if v is None:
                    continue
                dims = tuple(x.lower() for x in v.dimensions)
                lead = 1 if dims and dims[0] == "time" else 0  # tolerate a Time dim: MCD uses index 1
                if v.ndim - lead == 3:
                    if dims[lead:] != ("altitude", "latitude", "longitude") or v.shape[lead + 1:] != (n_lat, n_lon_s):
                        raise MCDFileError(f"{sd}: variable {name!r} has dimensions {v.dimensions} {v.shape}, "
                                           f"expected (altitude, latitude={n_lat}, longitude={n_lon_s})")
                    if v.shape[lead] != n_alt:
                        raise MCDFileError(f"{sd}: variable {name!r} has {v.shape[lead]} levels, {me.name} has {n_alt}")
                    idx = ((0,) if lead else ()) + (k1, slice(None), slice(None))
                    a = _values(v, sd, idx)
                elif v.ndim - lead == 2:
                    if dims[lead:] != ("latitude", "longitude") or v.shape[lead:] != (n_lat, n_lon_s):
                        raise MCDFileError(f"{sd}: variable {name!r} has dimensions {v.dimensions} {v.shape}, "
                                           f"expected (latitude={n_lat}, longitude={n_lon_s})")
                    a = _values(v, sd, ((0,) if lead else ()) + (slice(None), slice(None)))
                else:
                    raise MCDFileError(f"{sd}: variable {name!r} has dimensions {v.dimensions}, "
                                       f"expected (altitude, latitude, longitude)")
                if np.any(a < 0):
                    raise MCDFileError(f"{sd}: variable {name!r} has negative standard deviations")
                return _fix_lonlat(a, g)
            return None

        su = level1_sd(("armsu", "rmsu"))
        sv = level1_sd(("armsv", "rmsv"))
        if su is None or sv is None:
            raise MCDFileError(f"{sd}: variables 'armsu'/'armsv' (or 'rmsu'/'rmsv') are missing")
        out["level1_wind_sd_east_ms"] = su
        out["level1_wind_sd_north_ms"] = sv
        out["wind_sd_east_ms"] = su * f_mean
        out["wind_sd_north_ms"] = sv * f_mean
        for key, names in (("density_sd_kgm3", ("armsrho", "rmsrho")),
                           ("temperature_sd_k", ("armstemp", "rmstemp")),
                           ("surface_pressure_sd_pa", ("rmsps",))):
            a = level1_sd(names)
            if a is not None:
                out[key] = a
    finally:
        ds.close()
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in out.items()}, g


# --------------------------------------------------------------------------- cache

def _file_id(p: Path) -> list:
    st = p.stat()
    return [p.name, st.st_size, st.st_mtime_ns]


def _cache_key(me: Path, sd: Path, mountain: Path, rover_height_m: float, scale_height_m: float) -> str:
    blob = json.dumps({"reader": READER_VERSION, "files": [_file_id(me), _file_id(sd), _file_id(mountain)],
                       "dir": str(me.parent.resolve()), "h": float(rover_height_m),
                       "H": float(scale_height_m)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _cache_load(path: Path) -> dict[str, np.ndarray] | None:
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError):
        return None  # damaged cache entry: rebuild


def _cache_store(path: Path, arrays: dict[str, np.ndarray]) -> None:
    from ..output import atomic_path

    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
    except OSError as exc:
        warnings.warn(f"MCD cache {path.parent} not writable ({exc}); not caching", MCDWarning, stacklevel=4)


# --------------------------------------------------------------------------- public API

def _load_months(d: Path, scen: str, months: list[int], rover_height_m: float, scale_height_m: float,
                 cache: Path | None, state: dict) -> dict[int, dict[str, np.ndarray]]:
    sdir = scenario_directory(d, scen)
    mountain = d / "mountain.nc"
    if not mountain.is_file():
        raise MCDFileError(f"{mountain}: file not found (MCD mountain.nc with orography and z0)")
    missing = [p for m in months for p in _month_files(sdir, scen, m) if not p.is_file()]
    if missing:
        raise MCDFileError(f"{missing[0]}: file not found" + (
            f" (and {len(missing) - 1} more: {', '.join(p.name for p in missing[1:])})" if len(missing) > 1 else ""))
    out = {}
    for m in months:
        me, sd = _month_files(sdir, scen, m)
        target = None
        if cache is not None:
            key = _cache_key(me, sd, mountain, rover_height_m, scale_height_m)
            target = cache / f"{scen}_{m:02d}-{key[:32]}.npz"
            hit = _cache_load(target)
            if hit is not None:
                out[m] = hit
                state["files"] += [str(me), str(sd)]
                continue
        if "mountain" not in state:
            probe = _open(me)
            try:
                g = _grid_of(probe, me)
            finally:
                probe.close()
            state["mountain"] = _read_mountain(mountain, g.lat, g.lon.size, g.lat.size)
            state["grid"] = g
        orog, z0, hint = state["mountain"]
        arrays, g = _prepare_month(me, sd, orog, z0, rover_height_m, scale_height_m, state.get("grid"))
        state["grid"] = g
        version = hint or ("6.1" if (d / "slope_map.nc").is_file() else "5.3")
        arrays["_lat"] = np.where(g.flip, g.lat[::-1], g.lat).astype(np.float64)
        arrays["_lon"] = g.lon.astype(np.float64)
        arrays["_ut"] = g.ut.astype(np.float64)
        arrays["_version"] = np.array(version)
        arrays["z0_m"] = np.ascontiguousarray(_fix_lonlat(z0, g), dtype=np.float32)
        arrays["orography_m"] = np.ascontiguousarray(_fix_lonlat(orog, g), dtype=np.float32)
        if target is not None:
            _cache_store(target, arrays)
        out[m] = arrays
        state["files"] += [str(me), str(sd)]
    return out


def load_mcd(mcd_dir: str | os.PathLike, scenario: str = "clim", *, terrain=None,
             rover_height_m: float = 2.5, cache_dir: str | os.PathLike | None = None,
             use_cache: bool = True, storm_fill: str | None = "clim",
             scale_height_m: float = SCALE_HEIGHT_M) -> MCDData:
    """Read one MCD scenario; return the :class:`ClimateGrid` plus the other prepared fields.

    See :func:`read_mcd` for the parameters; ``storm_fill`` is the scenario that supplies
    months 01-06 for ``strm`` (``None``: refuse ``strm``, which has no data for Ls < 180).
    """
    if not (np.isfinite(rover_height_m) and rover_height_m > 0):
        raise ValueError(f"rover_height_m must be > 0, got {rover_height_m!r}")
    d = _data_dir(mcd_dir)
    scen = _canonical(scenario)
    cache = None
    if use_cache:
        cache = Path(cache_dir).expanduser() if cache_dir is not None else mcd_cache_dir()
    state: dict[str, Any] = {"files": []}
    filled: list[int] = []
    if scen == "strm":
        if storm_fill is None:
            raise MCDFileError(f"{scenario_directory(d, scen)}: the MCD dust-storm scenario has no data for "
                               f"Ls < 180 (months 01-06); set storm_fill='clim' to take those months from the "
                               f"climatology")
        fill = _canonical(storm_fill)
        storm = _load_months(d, scen, list(STORM_MONTHS), rover_height_m, scale_height_m, cache, state)
        try:
            base = _load_months(d, fill, list(range(1, 7)), rover_height_m, scale_height_m, cache, state)
        except MCDFileError as exc:
            raise MCDFileError(f"dust-storm scenario: months 01-06 (Ls < 180, no storm data in MCD) are "
                               f"taken from {fill!r}, which cannot be read: {exc}") from None
        warnings.warn(f"MCD 'strm' has no data for Ls < 180: months 01-06 are taken from {fill!r}; "
                      f"Ls >= 180 is the dust storm (clamped to months 07 and 12 at its ends)",
                      MCDWarning, stacklevel=2)
        months = {**base, **storm}
        filled = list(range(1, 7))
    else:
        months = _load_months(d, scen, list(range(1, 13)), rover_height_m, scale_height_m, cache, state)
    first = months[min(months)]
    for m, a in months.items():
        if a["_lat"].shape != first["_lat"].shape or not np.allclose(a["_lat"], first["_lat"]) \
                or a["_lon"].shape != first["_lon"].shape or a["_ut"].shape != first["_ut"].shape:
            raise MCDFileError(f"month {m:02d} of {scen!r} has a different grid from month {min(months):02d}")
    version = str(first["_version"])
    keys = [k for k in first if not k.startswith("_") and k not in ("z0_m", "orography_m")]
    per_month = {k: np.stack([months[m][k] for m in range(1, 13)]) if all(k in months[m] for m in range(1, 13))
                 else None for k in keys}
    if scen == "strm":
        ls = 15.0 * np.arange(24)
        per_month = {k: None if a is None else _storm_nodes(a) for k, a in per_month.items()}
    else:
        ls = MONTH_LS_DEG.copy()
    extras = {k: np.ascontiguousarray(a) for k, a in per_month.items() if a is not None}
    extras["z0_m"] = first["z0_m"]
    extras["orography_m"] = first["orography_m"]
    main = ("wind_east_ms", "wind_north_ms", "ln_density0", "temperature_k", "dust_opacity")
    kw = {k: extras.pop(k) for k in main}
    optional = {f.name for f in dataclasses.fields(ClimateGrid)}
    for k in ("wind_sd_east_ms", "wind_sd_north_ms", "surface_sw_flux_wm2"):
        if k in optional and k in extras:
            kw[k] = extras.pop(k)
    if "surface_sw_flux_wm2" not in kw and "surface_sw_flux_wm2" not in extras:
        warnings.warn(f"{d}: no 'fluxsurf_dn_sw' in the {scen} _me files; no surface SW flux", MCDWarning, stacklevel=2)
    sdir = scenario_directory(d, scen)
    src = (f"Mars Climate Database v{version} (Forget et al. 1999; Millour et al. 2018), scenario {scen} "
           f"from {sdir}; near-surface fields at {rover_height_m:g} m with a neutral log profile and local z0")
    if filled:
        src += f"; months 01-06 (Ls < 180) from {_canonical(storm_fill)}"
    if terrain is not None:
        src += f"; hydrostatic correction to {getattr(terrain, 'name', 'terrain')} in the kernel"
    grid = ClimateGrid(ls_deg=ls, ut_h=first["_ut"].copy(), lat_deg=first["_lat"].copy(),
                       lon_deg=first["_lon"].copy(), scale_height_m=float(scale_height_m),
                       name=f"MCD v{version} {scen}", source=src, **kw)
    info = {"version": version, "scenario": scen, "directory": str(d), "scenario_directory": str(sdir),
            "files": state["files"], "months_filled_from": {m: _canonical(storm_fill) for m in filled},
            "rover_height_m": float(rover_height_m)}
    return MCDData(grid=grid, extras=extras, info=info)


def _storm_nodes(a: np.ndarray) -> np.ndarray:
    """Months (12, ...) -> 24 season nodes every 15 deg of Ls from Ls 0 (boundary, centre, ...).

    Boundary nodes are the mean of the neighbouring months, except Ls 180 (= month 7) and
    Ls 0 = 360 (= month 12): MCD's clamps of the storm scenario to months 7-12."""
    out = np.empty((24,) + a.shape[1:], dtype=a.dtype)
    out[1::2] = a
    for k in range(12):  # boundary node 2k at Ls 30 k, between months k (0 -> 12) and k + 1
        out[2 * k] = 0.5 * (a[k - 1] + a[k])
    out[12] = a[6]
    out[0] = a[11]
    return out


def read_mcd(mcd_dir: str | os.PathLike, scenario: str = "clim", *, terrain=None,
             rover_height_m: float = 2.5, cache_dir: str | os.PathLike | None = None,
             use_cache: bool = True, storm_fill: str | None = "clim") -> ClimateGrid:
    """Read an MCD scenario from a user's data directory into the kernel's :class:`ClimateGrid`.

    Parameters
    ----------
    mcd_dir : path
        The MCD ``data`` directory (holds ``mountain.nc`` and the scenario directories).
    scenario : str
        ``clim`` (``clim_aveEUV``), ``strm`` (dust storm, tau = 5; see the module notes),
        ``warm``, ``cold``, ``MY24`` .. ``MY35``.
    terrain : TerrainGrid or None
        The terrain the run uses; only recorded in ``source`` (the hydrostatic correction from
        the GCM orography to the MOLA height happens in the kernel at the rover's position).
    rover_height_m : float
        Height of the rover's centre above the ground [m] (its radius) for the log profile.
    cache_dir : path or None
        Cache directory for the prepared months (default ``$TUMBLEWEED_CACHE/mcd`` or
        ``~/.cache/tumbleweed/mcd``); ``use_cache=False`` disables the cache.
    storm_fill : str or None
        For ``strm``: scenario supplying months 01-06 (default ``clim``); ``None`` refuses.

    Raises
    ------
    MCDFileError
        Missing directory or file, unreadable/truncated file, missing variable, wrong
        dimensions or sizes, fill values; the message names the file and the problem.

    Notes
    -----
    The simplifications against MCD (neutral log profile, level-1 height, density and pressure
    reduction, storm months) are listed in the module docstring of :mod:`sim_core.environment.mcd`.
    """
    return load_mcd(mcd_dir, scenario, terrain=terrain, rover_height_m=rover_height_m,
                    cache_dir=cache_dir, use_cache=use_cache, storm_fill=storm_fill).grid
