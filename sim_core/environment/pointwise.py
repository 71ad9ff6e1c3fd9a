"""The kernel's point sampler on a built (terrain, climate grid) pair: the lowest layer of climate sampling.

:func:`prepare_points` checks and flattens the places and times, :func:`sample_points` reads the grid
with the kernel's compiled ``climate_sample`` (multilinear in season, UT, latitude and longitude; Ls,
UT and longitude cyclic, latitude clamped), corrects the density hydrostatically to the MOLA height
under each point and draws the semi-stochastic winds. :func:`interpolate_climate` samples any other
(season, UT, lat, lon) field with the same weights. Imports no climate module (the grid is passed
in), so :class:`~sim_core.environment.grid.ClimateGrid` and :func:`sim_core.climate_at`
(:mod:`.sampling`, which builds the pair from the parameters) both stand on it without a loop.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

__all__ = ["Points", "prepare_points", "sample_points", "interpolate_climate"]


def interpolate_climate(field: np.ndarray, climate, ls_deg, ut_h, lat_deg, lon_deg) -> np.ndarray:
    """A (season, UT, lat, lon) climate field at the given points, with the swarm kernel's own
    sampler (multilinear; Ls, UT and longitude cyclic, latitude clamped), so the budgets see
    the climate exactly as the rovers do. Ls [deg], UT [h], lat [deg N], lon [deg E]."""
    from ..kernel._physics import climate_field_many

    _, cgeom = climate.kernel_arrays()
    values = _kernel_order(field, climate)
    b = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in (ls_deg, ut_h, lat_deg, lon_deg)))
    flat = [np.ascontiguousarray(x.ravel()) for x in b]
    flat[3] = np.mod(flat[3], 360.0)
    return climate_field_many(values, cgeom, *flat).reshape(b[0].shape)[()]


def _kernel_order(field: np.ndarray, climate) -> np.ndarray:
    """``field`` (season, UT, lat, lon) as the sampler reads it, place-major float32, memoised on
    the grid while ``field`` is one of its own arrays (the power budget samples the dust opacity
    in blocks of rovers: the transposed copy of the whole field cost more than the sampling)."""
    memo = getattr(climate, "__dict__", {}).get("_kernel_order_memo")
    if memo is not None and memo[0] is field:
        return memo[1]
    values = np.ascontiguousarray(np.asarray(field, dtype=np.float32).transpose(2, 3, 0, 1))
    if hasattr(climate, "__dict__") and any(field is v for v in vars(climate).values()):
        object.__setattr__(climate, "_kernel_order_memo", (field, values))  # frozen grid: memo only
    return values


class Points(NamedTuple):
    """Flattened, checked sample points: the broadcast shape, lat [deg N], lon [deg E, 0-360),
    Ls [deg] and UT [h] (true solar time at 0 E)."""

    shape: tuple[int, ...]
    lat: np.ndarray
    lon: np.ndarray
    ls: np.ndarray
    ut: np.ndarray


def prepare_points(lat_deg: Any, lon_deg: Any, ls_deg: Any, local_time_h: Any, samples: int = 0,
                   seed: int = 0) -> Points:
    """Check ``samples``, ``seed`` and the places and times (a :class:`sim_core.params.ParameterError`
    names the first bad one), broadcast them and convert local time to UT."""
    from ..params import ParameterError

    if int(samples) != samples or samples < 0:
        raise ParameterError("samples", f"must be an integer >= 0, got {samples!r}")
    if int(seed) != seed or seed < 0:
        raise ParameterError("seed", f"must be an integer >= 0, got {seed!r}")
    arrays = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (lat_deg, lon_deg, ls_deg, local_time_h)))
    names = ("lat_deg", "lon_deg", "ls_deg", "local_time_h")
    for name, a in zip(names, arrays):
        if not np.all(np.isfinite(a)):
            raise ParameterError(name, "contains NaN or infinite values")
    if np.any(np.abs(arrays[0]) > 90.0):
        raise ParameterError("lat_deg", "must lie in [-90, 90]")
    shape = arrays[0].shape
    lat, lon, ls, lt = (np.ascontiguousarray(a.ravel()) for a in arrays)
    lon = np.mod(lon, 360.0)
    ut = np.mod(lt - lon / 15.0, 24.0)  # the grid's time axis is UT = true solar time at 0 E
    return Points(shape, lat, lon, ls, ut)


def sample_points(terrain, climate, wind_scale: float, points: Points, samples: int = 0,
                  seed: int = 0) -> dict[str, np.ndarray]:
    """Wind and density of ``climate`` (a ClimateGrid) at ``points`` over ``terrain``; see
    :func:`sim_core.climate_at` for the draws (``samples`` > 0) and the returned arrays."""
    from ..kernel._physics import climate_sample_many, wind_draws
    from .terrain import height_at

    shape, lat, lon, ls, ut = points
    fields, cgeom = climate.kernel_arrays()
    s = climate_sample_many(np.mod(ls, 360.0), ut, lat, lon, fields, cgeom, samples > 0)
    inv_h = 0.0 if not math.isfinite(climate.scale_height_m) else 1.0 / climate.scale_height_m
    z = np.asarray(height_at(terrain, lat, lon), dtype=np.float64) if inv_h else 0.0
    rho = np.exp(s[2] - z * inv_h)
    if samples == 0:
        return {"u_east_ms": s[0].reshape(shape), "v_north_ms": s[1].reshape(shape),
                "density_kgm3": rho.reshape(shape)}
    d = wind_draws(s[0], s[1], s[3], s[4], wind_scale, int(seed), int(samples))
    out_shape = shape + (int(samples),)
    return {"u_east_ms": d[0].reshape(out_shape), "v_north_ms": d[1].reshape(out_shape),
            "density_kgm3": np.repeat(rho[:, None], int(samples), axis=1).reshape(out_shape)}
