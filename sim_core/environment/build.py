"""Turn the ``environment`` parameters into the terrain and climate the kernel consumes."""

from __future__ import annotations

import functools

from ..params import Environment
from .climate import ClimateGrid, reference_climate, uniform_climate
from .terrain import TerrainGrid, constant_slope_terrain, flat_terrain, load_terrain

__all__ = ["build_environment"]


@functools.lru_cache(maxsize=4)
def _reference(terrain_spec: str, variant: str) -> tuple[TerrainGrid, ClimateGrid]:
    terrain = load_terrain(None if terrain_spec == "builtin" else terrain_spec)
    return terrain, reference_climate(terrain, variant=variant)


def build_environment(env: Environment) -> tuple[TerrainGrid, ClimateGrid]:
    """Terrain and climate for ``env`` (built once per process and cached for ``mars``)."""
    if env.kind == "uniform":
        u = env.uniform
        if u.slope_east_rad == 0.0 and u.slope_north_rad == 0.0:
            terrain = flat_terrain()
        else:
            terrain = constant_slope_terrain(u.slope_east_rad, u.slope_north_rad)
        return terrain, uniform_climate(u.wind_east_ms, u.wind_north_ms, u.density_kgm3)
    variant = "dust_storm" if env.climate == "reference-dust-storm" else "climatology"
    return _reference(env.terrain, variant)
