"""Sampling the climate exactly as the rovers feel it (the kernel's own compiled sampler).

:func:`climate_at` is the public entry point (``sim_core.climate_at``): wind and density at any
places, seasons and local times for an :class:`~sim_core.params.Environment`, built through the
same :func:`~sim_core.environment.build.build_environment` a run uses and read with the kernel's
``climate_sample`` (multilinear in season, UT, latitude and longitude; Ls, UT and longitude
cyclic, latitude clamped) and ``terrain_sample`` (the hydrostatic density correction to the MOLA
height under the point). :func:`interpolate_climate` samples any other (season, UT, lat, lon)
field of a grid with the same weights (the power budget's dust opacity).

The top of sim_core.environment: it builds the environment (:mod:`.build`) and reads it with the
kernel's point sampler (:mod:`.pointwise`); nothing below imports it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .pointwise import interpolate_climate, prepare_points, sample_points

__all__ = ["climate_at", "interpolate_climate"]


def _resolve(environment, height_m):
    """(terrain, climate grid, wind_scale) for an Environment, a SimulationParams or a built pair."""
    from ..params import Environment, ParameterError, RoverDesign, SimulationParams
    from .build import build_environment
    from .grid import ClimateGrid

    if isinstance(environment, tuple) and len(environment) == 2 and isinstance(environment[1], ClimateGrid):
        if height_m is not None:
            raise ParameterError("height_m", "a pre-built (terrain, climate) pair is sampled at its own height: "
                                 "pass height_m=None")
        return environment[0], environment[1], 1.0
    if isinstance(environment, SimulationParams):
        env, radius = environment.environment, environment.rover.radius_m
    elif isinstance(environment, Environment):
        env, radius = environment, RoverDesign().radius_m
    else:
        raise ParameterError("environment", f"must be a sim_core Environment (or SimulationParams, or a "
                             f"(terrain, climate) pair), got {type(environment).__name__}")
    h = radius if height_m is None else height_m
    if isinstance(h, bool) or not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ParameterError("height_m", f"must be a height above the ground > 0 [m] or None, got {height_m!r}")
    terrain, climate = build_environment(env, float(h))
    return terrain, climate, float(env.variability.wind_scale)


def climate_at(environment, lat_deg: Any, lon_deg: Any, ls_deg: Any, local_time_h: Any,
               height_m: float | None = None, samples: int = 0, seed: int = 0) -> dict[str, np.ndarray]:
    """Wind and air density that a rover would feel, broadcast over the inputs.

    Parameters
    ----------
    environment : Environment
        A :class:`sim_core.Environment` (terrain, climate, variability); a whole
        :class:`sim_core.SimulationParams` is accepted too (then its rover radius is the centre height),
        and so is an already built ``(terrain, climate)`` pair (sampled as is: ``height_m=None``,
        draws with ``wind_scale`` 1).
    lat_deg, lon_deg : array_like
        Latitude [deg N] and east longitude [deg E].
    ls_deg : array_like
        Areocentric solar longitude [deg].
    local_time_h : array_like
        Local true solar time [h] at ``lon_deg``.
    height_m : float or None
        Height above the ground [m]; ``None`` is the rover's centre height (its radius, 2.5 m
        for the default rover). The environment is built for this height exactly as a run with
        a rover of that radius builds it (reference climate and MCD: neutral log profile).
    samples : int
        ``0``: the climate's mean wind. ``> 0``: the arrays gain a trailing axis of this many
        draws of the semi-stochastic wind model (mean + ``variability.wind_scale`` x the
        climate's day-to-day SD x a unit normal per component; the stationary distribution the
        kernel's perturbations start in and keep). Drawn whether or not
        ``variability.enabled`` is set.
    seed : int
        Seed of the draws (counter-based: draw j at point k depends only on (seed, k, j)).

    Returns
    -------
    dict
        ``u_east_ms``, ``v_north_ms`` [m/s] and ``density_kgm3`` [kg/m^3] (the density is the same
        for every draw; it is repeated along the draw axis).
    """
    points = prepare_points(lat_deg, lon_deg, ls_deg, local_time_h, samples, seed)  # checked before the build
    terrain, climate, wind_scale = _resolve(environment, height_m)
    return sample_points(terrain, climate, wind_scale, points, samples, seed)
