"""Synthetic Mars Climate Database (MCD) data directories with analytic fields.

The real MCD is not redistributable, so tests (and users checking a set-up) use
:func:`write_synthetic_mcd`, which writes the MCD v5.3 / v6.1 *layout* (directory and file
names, dimension names and order, coordinate conventions; see
``shared/docs/mcd_and_mola_formats.md`` section 8) with fields that are closed-form functions
of (scenario, month, UT, latitude, longitude), defined below, so a reader's output can be
checked against formulas:

* ``<dir>/clim_aveEUV/clim_NN_me.nc`` (``strm/strm_NN_me.nc``, ``warm``, ``cold``, ``MYnn``):
  dims ``Time`` (12: UT = 2, 4, ..., 24 h), ``altitude`` (pseudo-altitude [km]),
  ``latitude`` (90 -> -90, north to south), ``longitude`` (-180 .. 180 - step); 3-D variables
  ``(Time, altitude, latitude, longitude)``, 2-D ``(Time, latitude, longitude)``, hybrid
  coefficients ``aps``, ``bps`` ``(altitude)`` with p = aps + bps ps;
* ``<scen>_NN_sd.nc`` without ``Time``: ``rms*`` / ``arms*`` ``(altitude, latitude, longitude)``,
  ``rmsps``, ``rmstsurf`` ``(latitude, longitude)``;
* ``<dir>/mountain.nc``: ``orography``, ``areoid``, ``substd``, ``z0`` ``(latitude, longitude)``;
  version 6.1 adds ``inertiedat``, ``albedodat``, ``watercaptag`` and a small ``slope_map.nc``.

Level 1 (the lowest level, index 0 of ``altitude``), with s the scenario's constants from
:func:`scenario_constants`, m the month 1..12, t the UT [h], phi/lam latitude/longitude [deg]:

* ``u = s.wind (3 + 0.05 phi + 2 cos(2 pi t/24) + 0.2 m + sin lam)`` [m/s]
* ``v = s.wind (-1 + 0.02 phi + 1.5 sin(2 pi t/24) - 0.1 m + 0.5 cos lam)`` [m/s]
* ``temp = 200 + s.dT + 15 cos(2 pi (t - 15)/24) + 10 cos phi + m`` [K]
* ``ps = 650 (1 + 0.01 m) (1 + 0.01 cos(2 pi t/24)) exp(-orography/10800)`` [Pa]
* ``rho = p1 / (R_CO2 temp)``, ``p1 = APS1 + BPS1 ps`` [kg/m^3] (so R1 = R_CO2 exactly)
* ``tsurf = temp + 10 cos(2 pi (LT - 13)/24)``, LT = t + lam/15 [K]
* ``tau_pref_gcm = s.tau + 0.01 m``; ``fluxsurf_dn_sw = 500 max(0, cos(2 pi (LT - 12)/24))``
* ``orography = 1500 cos phi sin lam - 1000 sin phi`` [m]; ``z0 = 0.01 (1 + 0.5 sin phi)`` [m]
* ``armsu = 1 + 0.01 |phi| + 0.05 m``, ``armsv = 0.5 + 0.01 |phi| + 0.05 m`` [m/s];
  ``rmsu = 1.2 armsu``, ``rmsv = 1.2 armsv``; ``armsrho = 1e-4``, ``armstemp = 3``, ``rmsps = 5``.

Upper levels scale the wind by (1 + 0.1 l) and keep the temperature; they are there for the
layout (and the file size of a full-size fixture), not for the near-surface reader.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from ..constants import R_CO2_JKGK

__all__ = [
    "APS1",
    "BPS1",
    "write_synthetic_mcd",
    "scenario_constants",
    "level1_fields",
    "sd_fields",
    "orography_m",
    "z0_m",
    "grid_axes",
    "FULL_SIZE_LEVELS",
]

#: Level-1 hybrid coefficients: p1 = APS1 + BPS1 ps [Pa, -] (sigma1 ~ 0.999, z1 ~ 10 m).
APS1 = 0.2
BPS1 = 0.9987
#: Number of levels in a low ``_me`` file: v6.1 53 (MCD61); v5.3 30 *(assumption: 49 levels
#: in total, split between low and thermosphere files unconfirmed)*.
FULL_SIZE_LEVELS = {"6.1": 53, "5.3": 30}

_SCEN_DIR = {"clim": "clim_aveEUV", "strm": "strm", "warm": "warm", "cold": "cold"}
_3D_OTHER = ("w", "vmr_co2", "vmr_co", "vmr_o", "vmr_o2", "vmr_o3", "vmr_h", "vmr_h2", "vmr_n2",
             "vmr_ar", "vmr_he", "vmr_h2ovapor", "vmr_h2oice", "dustq", "reffdust", "reffice", "vmr_no")
_2D_OTHER = ("co2ice", "fluxsurf_lw", "fluxtop_lw", "fluxsurf_up_sw", "fluxtop_up_sw", "fluxtop_dn_sw",
             "col_h2ovapor", "col_h2oice", "zmax", "hfmax", "wstar", "c_co2", "c_n2", "c_ar", "c_co",
             "c_o", "c_o2", "c_o3", "c_h", "c_h2", "c_he")


def scenario_constants(scenario: str) -> dict[str, float]:
    """Per-scenario constants of the analytic fields: wind factor, temperature offset, tau."""
    fixed = {"clim": (1.0, 0.0, 0.3), "strm": (1.5, -10.0, 5.0), "warm": (1.1, 5.0, 0.4), "cold": (0.9, -5.0, 0.2)}
    if scenario in fixed:
        w, dt, tau = fixed[scenario]
    else:
        m = re.fullmatch(r"MY(\d{2})", scenario)
        if not m:
            raise ValueError(f"unknown scenario {scenario!r}")
        k = int(m.group(1)) - 24
        w, dt, tau = 1.0 + 0.01 * k, 0.0, 0.3 + 0.01 * k
    return {"wind": w, "dT": dt, "tau": tau}


def orography_m(lat, lon):
    """GCM orography [m] at (lat, lon) [deg]."""
    p, lam = np.radians(lat), np.radians(lon)
    return 1500.0 * np.cos(p) * np.sin(lam) - 1000.0 * np.sin(p)


def z0_m(lat, lon):
    """Roughness length [m]."""
    return 0.01 * (1.0 + 0.5 * np.sin(np.radians(lat))) + 0.0 * np.asarray(lon, dtype=float)


def level1_fields(scenario: str, month: int, ut_h, lat, lon) -> dict[str, np.ndarray]:
    """Level-1 and surface fields (broadcast over ut_h, lat, lon) of the synthetic MCD."""
    s = scenario_constants(scenario)
    ut_h, lat, lon = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (ut_h, lat, lon)))
    w = 2.0 * np.pi * ut_h / 24.0
    phi, lam = np.radians(lat), np.radians(lon)
    lt = ut_h + lon / 15.0
    u = s["wind"] * (3.0 + 0.05 * lat + 2.0 * np.cos(w) + 0.2 * month + np.sin(lam))
    v = s["wind"] * (-1.0 + 0.02 * lat + 1.5 * np.sin(w) - 0.1 * month + 0.5 * np.cos(lam))
    temp = 200.0 + s["dT"] + 15.0 * np.cos(2.0 * np.pi * (ut_h - 15.0) / 24.0) + 10.0 * np.cos(phi) + month
    ps = 650.0 * (1.0 + 0.01 * month) * (1.0 + 0.01 * np.cos(w)) * np.exp(-orography_m(lat, lon) / 10800.0)
    p1 = APS1 + BPS1 * ps
    return {
        "u": u, "v": v, "temp": temp, "ps": ps, "rho": p1 / (R_CO2_JKGK * temp),
        "tsurf": temp + 10.0 * np.cos(2.0 * np.pi * (lt - 13.0) / 24.0),
        "tau_pref_gcm": s["tau"] + 0.01 * month + 0.0 * u,
        "fluxsurf_dn_sw": 500.0 * np.maximum(0.0, np.cos(2.0 * np.pi * (lt - 12.0) / 24.0)),
    }


def sd_fields(scenario: str, month: int, lat, lon) -> dict[str, np.ndarray]:
    """Level-1 day-to-day RMS of the synthetic MCD ``_sd`` files."""
    lat, lon = np.broadcast_arrays(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
    au = 1.0 + 0.01 * np.abs(lat) + 0.05 * month
    av = 0.5 + 0.01 * np.abs(lat) + 0.05 * month
    one = np.ones_like(lat)
    return {"armsu": au, "armsv": av, "rmsu": 1.2 * au, "rmsv": 1.2 * av, "armsrho": 1e-4 * one,
            "rmsrho": 1.2e-4 * one, "armstemp": 3.0 * one, "rmstemp": 3.5 * one, "armsw": 0.1 * one,
            "rmsw": 0.1 * one, "rmsps": 5.0 * one, "rmstsurf": 4.0 * one, "rmstau_pref_gcm": 0.05 * one,
            "armspressure": 5.0 * one}


def grid_axes(n_lat: int, n_lon: int) -> tuple[np.ndarray, np.ndarray]:
    """MCD-style stored axes: latitude 90 -> -90 (n_lat), longitude -180 .. 180 - 360/n_lon."""
    return np.linspace(90.0, -90.0, n_lat), -180.0 + (360.0 / n_lon) * np.arange(n_lon)


def _levels(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """aps [Pa], bps [-], pseudo-altitude [km] of n levels, level 1 = (APS1, BPS1)."""
    sig = BPS1 * np.exp(-0.35 * np.arange(n) ** 1.3 / 2.0)
    aps = np.where(np.arange(n) == 0, APS1, 5.0 * (1.0 - sig))
    bps = sig.copy()
    bps[0] = BPS1
    alt = -10.0 * np.log((aps + bps * 610.0) / 610.0)
    return aps, bps, alt


def _coords(ds, lat, lon, *, time=True, levels=None, omit=()):
    ds.createDimension("longitude", lon.size)
    ds.createDimension("latitude", lat.size)
    if levels is not None:
        ds.createDimension("altitude", levels[2].size)
    if time:
        ds.createDimension("Time", 12)
    v = ds.createVariable("longitude", "f4", ("longitude",))
    v[:] = lon
    v.units, v.long_name = "degrees_east", "East longitude"
    v = ds.createVariable("latitude", "f4", ("latitude",))
    v[:] = lat
    v.units, v.long_name = "degrees_north", "North latitude"
    if levels is not None:
        v = ds.createVariable("altitude", "f4", ("altitude",))
        v[:] = levels[2]
        v.units, v.long_name = "km", "pseudo-altitude -10 ln(p/610 Pa)"
        for name, vals, unit in (("aps", levels[0], "Pa"), ("bps", levels[1], "")):
            if name in omit:
                continue
            a = ds.createVariable(name, "f4", ("altitude",))
            a[:] = vals
            a.units = unit
    if time:
        v = ds.createVariable("Time", "f4", ("Time",))
        v[:] = 2.0 * np.arange(1, 13)
        v.units, v.long_name = "hours", "universal time (true solar time at 0E)"


def write_synthetic_mcd(path: str | os.PathLike, *, version: str = "6.1", months: Iterable[int] = range(1, 13),
                        scenarios: Iterable[str] = ("clim",), full_size: bool = False,
                        n_lat: int | None = None, n_lon: int | None = None, n_levels: int | None = None,
                        all_variables: bool | None = None, with_sw_flux: bool = True,
                        omit_variables: Iterable[str] = (), file_format: str = "NETCDF3_64BIT_OFFSET") -> Path:
    """Write a synthetic MCD data directory at ``path``; return ``path``.

    Parameters
    ----------
    version : "6.1" or "5.3"
        Layout details: v6.1 ``mountain.nc`` has ``inertiedat``/``albedodat``/``watercaptag``
        and the directory a ``slope_map.nc``; the number of levels of a full-size file.
    months : months 1..12 to write (per scenario; ``strm`` is always limited to 7..12).
    scenarios : ``clim``, ``strm``, ``warm``, ``cold``, ``MYnn``.
    full_size : the real MCD grid (64 lon x 49 lat x 12 UT, 53 levels in v6.1, 30 in v5.3) and,
        unless ``all_variables=False``, every 2-D and 3-D variable (~170 MB per v6.1 month).
        Otherwise 12 lon x 13 lat (30 x 15 deg) x 12 UT x 4 levels, only the read variables.
    n_lat, n_lon, n_levels : override the grid size.
    with_sw_flux : write ``fluxsurf_dn_sw``.
    omit_variables : variable names to leave out of every ``_me``/``_sd``/``mountain`` file
        (to test error handling).
    file_format : netCDF format for :class:`netCDF4.Dataset` (MCD files are netCDF classic).
    """
    import netCDF4

    if version not in FULL_SIZE_LEVELS:
        raise ValueError(f"version must be '6.1' or '5.3', got {version!r}")
    root = Path(path)
    root.mkdir(parents=True, exist_ok=True)
    n_lat = n_lat or (49 if full_size else 13)
    n_lon = n_lon or (64 if full_size else 12)
    n_levels = n_levels or (FULL_SIZE_LEVELS[version] if full_size else 4)
    if all_variables is None:
        all_variables = full_size
    omit = set(omit_variables)
    lat, lon = grid_axes(n_lat, n_lon)
    levels = _levels(n_levels)
    ut = 2.0 * np.arange(1, 13)
    T, LA, LO = ut[:, None, None], lat[None, :, None], lon[None, None, :]

    with netCDF4.Dataset(root / "mountain.nc", "w", format=file_format) as ds:
        _coords(ds, lat, lon, time=False)
        la2, lo2 = lat[:, None], lon[None, :]
        mvars = {"orography": orography_m(la2, lo2), "areoid": 3.396e6 + 0.0 * la2 * lo2,
                 "substd": 100.0 + 0.0 * la2 * lo2, "z0": z0_m(la2, lo2)}
        if version == "6.1":
            mvars.update(inertiedat=250.0 + 0.0 * la2 * lo2, albedodat=0.25 + 0.0 * la2 * lo2,
                         watercaptag=0.0 * la2 * lo2)
        for name, vals in mvars.items():
            if name in omit:
                continue
            v = ds.createVariable(name, "f4", ("latitude", "longitude"))
            v[:] = vals
        ds.orography_units = "m"
    if version == "6.1":
        with netCDF4.Dataset(root / "slope_map.nc", "w", format=file_format) as ds:
            _coords(ds, lat, lon, time=False)
            for name in ("Theta_s_max", "psi_s_max"):
                ds.createVariable(name, "f4", ("latitude", "longitude"))[:] = 0.0

    for scen in scenarios:
        sdir = root / _SCEN_DIR.get(scen, scen)
        sdir.mkdir(exist_ok=True)
        for m in months:
            if scen == "strm" and m < 7:
                continue
            f = level1_fields(scen, m, T, LA, LO)
            with netCDF4.Dataset(sdir / f"{scen}_{m:02d}_me.nc", "w", format=file_format) as ds:
                _coords(ds, lat, lon, levels=levels, omit=omit)
                ds.title = f"synthetic MCD v{version} layout (sim_core.testing), {scen} month {m:02d}"
                d3 = ("Time", "altitude", "latitude", "longitude")
                d2 = ("Time", "latitude", "longitude")
                lf = (1.0 + 0.1 * np.arange(n_levels))[None, :, None, None]
                three = {"u": f["u"][:, None] * lf, "v": f["v"][:, None] * lf,
                         "temp": np.broadcast_to(f["temp"][:, None], (12, n_levels, n_lat, n_lon)),
                         "rho": f["rho"][:, None] * (levels[1] / BPS1)[None, :, None, None]}
                if all_variables:
                    for name in _3D_OTHER[: 21 - len(three)]:
                        three[name] = np.zeros((12, n_levels, n_lat, n_lon))
                for name, vals in three.items():
                    if name not in omit:
                        ds.createVariable(name, "f4", d3)[:] = vals
                two = {k: f[k] for k in ("ps", "tsurf", "tau_pref_gcm")}
                if with_sw_flux:
                    two["fluxsurf_dn_sw"] = f["fluxsurf_dn_sw"]
                    if version == "6.1":
                        two["fluxsurf_dir_dn_sw"] = 0.8 * f["fluxsurf_dn_sw"]
                if all_variables:
                    for name in _2D_OTHER[: (28 if version == "6.1" else 25) - len(two)]:
                        two[name] = np.zeros((12, n_lat, n_lon))
                for name, vals in two.items():
                    if name not in omit:
                        ds.createVariable(name, "f4", d2)[:] = np.broadcast_to(vals, (12, n_lat, n_lon))
            sdv = sd_fields(scen, m, lat[:, None], lon[None, :])
            with netCDF4.Dataset(sdir / f"{scen}_{m:02d}_sd.nc", "w", format=file_format) as ds:
                _coords(ds, lat, lon, time=False, levels=levels)
                for name, vals in sdv.items():
                    if name in omit:
                        continue
                    if name in ("rmsps", "rmstsurf", "rmstau_pref_gcm"):
                        ds.createVariable(name, "f4", ("latitude", "longitude"))[:] = vals
                    else:
                        ds.createVariable(name, "f4", ("altitude", "latitude", "longitude"))[:] = \
                            np.broadcast_to(vals, (n_levels, n_lat, n_lon))
    return root
