"""Turn the ``environment`` parameters into the terrain and climate the kernel consumes."""

from __future__ import annotations

import functools
import os

from ..params import Environment
from .cache import cached_climate
from .climate import REFERENCE_HEIGHT_M, at_height, reference_climate, uniform_climate
from .grid import ClimateGrid
from .mcd import read_mcd
from .terrain import TerrainGrid, constant_slope_terrain, flat_terrain, load_terrain

__all__ = ["build_environment"]


@functools.lru_cache(maxsize=4)
def _terrain(terrain_spec: str) -> TerrainGrid:
    return load_terrain(None if terrain_spec == "builtin" else terrain_spec)


@functools.lru_cache(maxsize=2)
def _reference(terrain_spec: str, variant: str) -> tuple[TerrainGrid, ClimateGrid]:
    terrain = _terrain(terrain_spec)

    def build():
        return reference_climate(terrain, variant=variant, height_m=REFERENCE_HEIGHT_M)

    if not terrain.sha256:  # nothing identifies the terrain's data: no key, no cache
        return terrain, build()
    # ~2 s to build, ~0.3 s to read back verified (sim_core.environment.cache)
    return terrain, cached_climate(build, builder="reference_climate", variant=variant,
                                   height_m=float(REFERENCE_HEIGHT_M).hex(), terrain_sha256=terrain.sha256,
                                   terrain_shape=list(terrain.height_m.shape), terrain_dtype=terrain.height_m.dtype.str,
                                   terrain_geometry=[float(x).hex() for x in (terrain.lat0_deg, terrain.dlat_deg,
                                                                              terrain.lon0_deg, terrain.dlon_deg)])


@functools.lru_cache(maxsize=64)
def _reference_at(terrain_spec: str, variant: str, height_m: float) -> tuple[TerrainGrid, ClimateGrid]:
    # one grid per process, moved to each rover height by a factor (shares every array): a
    # study over rover.radius_m builds and packs the climate once instead of ~2 s per case
    terrain, base = _reference(terrain_spec, variant)
    return terrain, at_height(base, height_m)


@functools.lru_cache(maxsize=8)
def _mcd(terrain_spec: str, mcd_dir: str, scenario: str, rover_height_m: float) -> tuple[TerrainGrid, ClimateGrid]:
    # the prepared months are also cached on disk (sim_core.environment.mcd); this keeps the
    # assembled grid for the life of the process, like the reference climate
    terrain = _terrain(terrain_spec)
    return terrain, read_mcd(mcd_dir, scenario, terrain=terrain, rover_height_m=rover_height_m)


def build_environment(env: Environment, rover_height_m: float = 2.5) -> tuple[TerrainGrid, ClimateGrid]:
    """Terrain and climate for ``env`` (built once per process and cached for ``mars``).

    ``rover_height_m`` is the height of the rover's centre [m] (its radius), where the MCD
    near-surface wind is evaluated (MCD and the reference climate: neutral log profile).
    """
    if env.kind == "uniform":
        u = env.uniform
        if u.slope_east_rad == 0.0 and u.slope_north_rad == 0.0:
            terrain = flat_terrain()
        else:
            terrain = constant_slope_terrain(u.slope_east_rad, u.slope_north_rad)
        return terrain, uniform_climate(u.wind_east_ms, u.wind_north_ms, u.density_kgm3)
    if env.climate == "mcd":
        return _mcd(env.terrain, os.path.abspath(os.path.expanduser(str(env.mcd_dir))), env.mcd_scenario,
                    float(rover_height_m))
    variant = "dust_storm" if env.climate == "reference-dust-storm" else "climatology"
    return _reference_at(env.terrain, variant, float(rover_height_m))
