"""One rover under prescribed wind, density and slope time series (the paper's tests 1-5)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

from ..params import ParameterError, Planet, RoverDesign
from ._physics import EULER, SEMI_IMPLICIT, integrate_series

__all__ = ["PrescribedResult", "integrate_prescribed"]

Series = Union[float, np.ndarray, Callable[[np.ndarray], np.ndarray]]
_SCHEMES = {"euler": EULER, "semi_implicit": SEMI_IMPLICIT}


@dataclass(frozen=True)
class PrescribedResult:
    """Velocity history: ``time_s`` (N+1,) [s]; ``velocity_east_ms``, ``velocity_north_ms``,
    ``speed_ms`` (N+1,) [m/s] at t = 0, dt, ..., N dt."""

    time_s: np.ndarray
    velocity_east_ms: np.ndarray
    velocity_north_ms: np.ndarray
    speed_ms: np.ndarray


def _series(name: str, value: Series, t: np.ndarray) -> np.ndarray:
    out = value(t) if callable(value) else value
    out = np.broadcast_to(np.asarray(out, dtype=float), t.shape).copy() if np.ndim(out) == 0 else np.asarray(out, float)
    if out.shape != t.shape:
        raise ParameterError(name, f"expected {t.size} values (one per step), got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ParameterError(name, "contains NaN or infinite values")
    return out


def integrate_prescribed(*, dt_s: float, n_steps: int, wind_east_ms: Series = 0.0, wind_north_ms: Series = 0.0,
                         density_kgm3: Series = 0.0070872, slope_east_rad: Series = 0.0,
                         slope_north_rad: Series = 0.0, v0_east_ms: float = 0.0, v0_north_ms: float = 0.0,
                         rover: RoverDesign = RoverDesign(), planet: Planet = Planet(),
                         integrator: str = "semi_implicit") -> PrescribedResult:
    """Integrate one rover's velocity under prescribed forcing, with the swarm kernel's step.

    Each forcing is a constant, an array with one value per step, or a callable of the step
    start times ``t_i = i dt_s`` [s]; it is held constant over step i (as in the paper).
    Slopes are alpha_e/alpha_n [rad], positive where the ground descends toward east/north;
    beta follows from cos(beta) = cos(alpha_e) cos(alpha_n). Set ``density_kgm3=0`` to switch
    the wind force off (the paper's test 3 uses v_W = v_R, which is the same thing).
    """
    if not (np.isfinite(dt_s) and dt_s > 0):
        raise ParameterError("dt_s", f"must be > 0, got {dt_s!r}")
    if int(n_steps) != n_steps or n_steps < 1:
        raise ParameterError("n_steps", f"must be a positive integer, got {n_steps!r}")
    if integrator not in _SCHEMES:
        raise ParameterError("integrator", f"must be one of {', '.join(_SCHEMES)}; got {integrator!r}")
    if not rover.mass_kg > 0:
        raise ParameterError("rover.mass_kg", f"must be > 0, got {rover.mass_kg!r}")
    t = np.arange(int(n_steps)) * float(dt_s)
    we, wn, rho, ae, an = (_series(n, v, t) for n, v in (
        ("wind_east_ms", wind_east_ms), ("wind_north_ms", wind_north_ms), ("density_kgm3", density_kgm3),
        ("slope_east_rad", slope_east_rad), ("slope_north_rad", slope_north_rad)))
    if np.any(rho < 0):
        raise ParameterError("density_kgm3", "must be >= 0")
    k = 0.5 * rover.area_m2 * rover.drag_coefficient / rover.mass_kg
    ve, vn = integrate_series(float(v0_east_ms), float(v0_north_ms), we, wn, rho, np.sin(ae), np.sin(an),
                              np.cos(ae) * np.cos(an), float(dt_s), k, planet.gravity_ms2,
                              rover.rolling_friction, _SCHEMES[integrator])
    return PrescribedResult(np.arange(int(n_steps) + 1) * float(dt_s), ve, vn, np.hypot(ve, vn))
