"""Simulation parameters: rover design, mission, environment, numerics.

Parameters are frozen dataclasses that store what they are given (scikit-learn style);
:func:`validate` checks them and :func:`from_dict` / :func:`load_params` build them from
JSON/YAML-like mappings, rejecting unknown keys. Defaults are the paper's Table 9
(Weiss et al., Tumbleweed swarm simulation: 20 kg, r = 2.5 m, mu = 0.05, c_D = 1.3,
g = 3.72 m/s^2, R = 3.3895e6 m, 100 rovers, 80 sols fixed lifetime).

Every error is a :class:`ParameterError` whose ``field`` is the dotted parameter name.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Literal, Mapping

from .constants import MARS_GRAVITY_MS2, MARS_RADIUS_M

__all__ = [
    "ParameterError",
    "RoverDesign",
    "Lifetime",
    "Spawn",
    "StartTime",
    "Mission",
    "UniformEnvironment",
    "Environment",
    "Numerics",
    "Planet",
    "SimulationParams",
    "from_dict",
    "to_dict",
    "load_params",
    "validate",
]


class ParameterError(ValueError):
    """Invalid simulation parameter; ``field`` is its dotted name (e.g. ``rover.mass_kg``)."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field
        self.message = message


@dataclass(frozen=True)
class RoverDesign:
    """Tumbleweed rover design.

    mass_kg : total mass m [kg].
    radius_m : active aerodynamic radius r [m]; cross-section A = pi r^2 [m^2].
    drag_coefficient : aerodynamic drag coefficient c_D [-].
    rolling_friction : rolling-friction coefficient mu [-] (paper: 10x smooth-ground value).
    """

    mass_kg: float = 20.0
    radius_m: float = 2.5
    drag_coefficient: float = 1.3
    rolling_friction: float = 0.05

    @property
    def area_m2(self) -> float:
        """Aerodynamic cross-section A = pi r^2 [m^2]."""
        return math.pi * self.radius_m**2


@dataclass(frozen=True)
class Lifetime:
    """Mobile lifetime model.

    model : ``fixed`` (every rover lives ``mean_sols``), ``exponential`` (mean ``mean_sols``,
        paper eq. 8) or ``weibull`` (scale chosen so the mean is ``mean_sols``, shape ``weibull_shape``).
    mean_sols : fixed or expected lifetime t_R / t_E [sol].
    weibull_shape : Weibull shape k [-] (only for ``weibull``).
    """

    model: Literal["fixed", "exponential", "weibull"] = "fixed"
    mean_sols: float = 80.0
    weibull_shape: float = 1.5


@dataclass(frozen=True)
class Spawn:
    """Initial positions.

    model : ``uniform`` (uniform on the sphere, inverse CDF lat = asin(2x - 1)),
        ``points`` (``points`` list of [lat_deg, lon_deg], cycled over rovers) or
        ``landing_site`` (Gaussian dispersion ellipse around ``lat_deg``/``lon_deg``).
    lat_deg, lon_deg : landing-site centre [deg N, deg E].
    semi_major_km, semi_minor_km : 1-sigma ellipse semi-axes [km].
    azimuth_deg : azimuth of the major axis, clockwise from north [deg].
    """

    model: Literal["uniform", "points", "landing_site"] = "uniform"
    points: tuple[tuple[float, float], ...] = ()
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    semi_major_km: float = 50.0
    semi_minor_km: float = 20.0
    azimuth_deg: float = 0.0


@dataclass(frozen=True)
class StartTime:
    """Simulation start: either ``ls_deg`` (+ ``mars_year``) or a ``utc`` ISO date.

    ls_deg : areocentric solar longitude at start [deg].
    mars_year : Mars year (Clancy et al. numbering) [-].
    utc : start instant, ISO 8601 UTC (overrides ls_deg/mars_year when given).
    """

    ls_deg: float = 0.0
    mars_year: int = 37
    utc: str | None = None


@dataclass(frozen=True)
class Mission:
    """Swarm mission set-up.

    n_rovers : number of rovers [-].
    lifetime : lifetime model, see :class:`Lifetime`.
    spawn : initial positions, see :class:`Spawn`.
    start : start time, see :class:`StartTime`.
    duration_sols : simulated span [sol]; ``None`` runs until the last rover's lifetime ends.
    """

    n_rovers: int = 100
    lifetime: Lifetime = field(default_factory=Lifetime)
    spawn: Spawn = field(default_factory=Spawn)
    start: StartTime = field(default_factory=StartTime)
    duration_sols: float | None = None


@dataclass(frozen=True)
class UniformEnvironment:
    """Constant wind, density and slope (calibration and sanity runs).

    wind_east_ms, wind_north_ms : wind vector [m/s].
    density_kgm3 : air density [kg/m^3] (paper tests: 0.0070872).
    slope_east_rad, slope_north_rad : ground angles alpha_e, alpha_n [rad]; positive means
        the ground descends toward east/north (gravity pushes that way).
    """

    wind_east_ms: float = 0.0
    wind_north_ms: float = 0.0
    density_kgm3: float = 0.0070872
    slope_east_rad: float = 0.0
    slope_north_rad: float = 0.0


@dataclass(frozen=True)
class Environment:
    """Where the rovers roll.

    kind : ``mars`` (terrain + climate) or ``uniform`` (see :class:`UniformEnvironment`).
    terrain : ``builtin`` (shipped MOLA MEGDR 4 px/deg) or a path to a MEGDR ``.lbl``/``.img``
        or a ``mola32.nc``-style file.
    climate : ``reference`` (the built-in analytic reference climate, not MCD) or
        ``reference-dust-storm``.
    uniform : constants for ``kind = uniform``.
    """

    kind: Literal["mars", "uniform"] = "mars"
    terrain: str = "builtin"
    climate: str = "reference"
    uniform: UniformEnvironment = field(default_factory=UniformEnvironment)


@dataclass(frozen=True)
class Numerics:
    """Time integration.

    integrator : ``semi_implicit`` (default; implicit drag, unconditionally stable, first
        order) or ``euler`` (the paper's explicit scheme, first order).
    dt_s : time step [s].
    output_interval_s : spacing of stored trajectory points [s] (rounded to a multiple of dt_s).
    """

    integrator: Literal["semi_implicit", "euler"] = "semi_implicit"
    dt_s: float = 20.0
    output_interval_s: float = 600.0


@dataclass(frozen=True)
class Planet:
    """gravity_ms2 : surface gravity g [m/s^2]; radius_m : planetary radius R [m]."""

    gravity_ms2: float = MARS_GRAVITY_MS2
    radius_m: float = MARS_RADIUS_M


@dataclass(frozen=True)
class SimulationParams:
    """All parameters of one Monte Carlo run; ``seed`` is the root seed (non-negative int)."""

    rover: RoverDesign = field(default_factory=RoverDesign)
    mission: Mission = field(default_factory=Mission)
    environment: Environment = field(default_factory=Environment)
    numerics: Numerics = field(default_factory=Numerics)
    planet: Planet = field(default_factory=Planet)
    seed: int = 0


# ---------------------------------------------------------------- dict <-> dataclass

def _build(cls: type, data: Any, path: str):
    if not isinstance(data, Mapping):
        raise ParameterError(path or "params", f"expected a mapping, got {type(data).__name__}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = f"{path}." if path else ""
        raise ParameterError(where + unknown[0], f"unknown parameter (allowed: {', '.join(fields)})")
    kwargs = {}
    hints = {f.name: f.type for f in dataclasses.fields(cls)}
    for name, value in data.items():
        fpath = f"{path}.{name}" if path else name
        default = fields[name].default_factory() if fields[name].default_factory is not dataclasses.MISSING else fields[name].default  # type: ignore[misc]
        if dataclasses.is_dataclass(default):
            kwargs[name] = _build(type(default), value, fpath)
        elif name == "points":
            try:
                kwargs[name] = tuple((float(p[0]), float(p[1])) for p in value)
                if any(len(p) != 2 for p in value):
                    raise TypeError
            except (TypeError, ValueError, IndexError):
                raise ParameterError(fpath, "expected a list of [lat_deg, lon_deg] pairs") from None
        else:
            kwargs[name] = _coerce(value, default, hints[name], fpath)
    return cls(**kwargs)


def _coerce(value: Any, default: Any, hint: str, path: str):
    if value is None:
        if "None" in str(hint):
            return None
        raise ParameterError(path, "must not be null")
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ParameterError(path, f"expected true/false, got {value!r}")
        return value
    if isinstance(default, int) and "float" not in str(hint):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or float(value) != int(value):
            raise ParameterError(path, f"expected an integer, got {value!r}")
        return int(value)
    if isinstance(default, float) or "float" in str(hint):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(path, f"expected a number, got {value!r}")
        return float(value)
    if isinstance(default, str) or "str" in str(hint):
        if not isinstance(value, str):
            raise ParameterError(path, f"expected a string, got {value!r}")
        return value
    return value


def from_dict(data: Mapping[str, Any]) -> SimulationParams:
    """Build and validate :class:`SimulationParams` from a (nested) mapping."""
    params = _build(SimulationParams, data, "")
    validate(params)
    return params


def to_dict(params: SimulationParams) -> dict[str, Any]:
    """Nested plain-dict form (JSON-serialisable); ``from_dict(to_dict(p)) == p``."""
    d = dataclasses.asdict(params)
    d["mission"]["spawn"]["points"] = [list(p) for p in params.mission.spawn.points]
    return d


def load_params(path: str | os.PathLike | None) -> SimulationParams:
    """Read parameters from a JSON or YAML file (``None``: all defaults)."""
    if path is None:
        return from_dict({})
    path = os.fspath(path)
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except OSError as exc:
        raise ParameterError("params", f"cannot read parameter file {path!r}: {exc.strerror}") from None
    try:
        if path.endswith((".yaml", ".yml")):
            import yaml

            data = yaml.safe_load(text) or {}
        else:
            data = json.loads(text)
    except Exception as exc:  # noqa: BLE001 - any parse error is reported with the file name
        raise ParameterError("params", f"cannot parse parameter file {path!r}: {exc}") from None
    return from_dict(data)


# ---------------------------------------------------------------- validation

def _check(path: str, value: float, *, gt: float | None = None, ge: float | None = None,
           le: float | None = None, lt: float | None = None) -> None:
    if value is None or not math.isfinite(value):
        raise ParameterError(path, f"must be a finite number, got {value!r}")
    if gt is not None and not value > gt:
        raise ParameterError(path, f"must be > {gt}, got {value!r}")
    if ge is not None and not value >= ge:
        raise ParameterError(path, f"must be >= {ge}, got {value!r}")
    if le is not None and not value <= le:
        raise ParameterError(path, f"must be <= {le}, got {value!r}")
    if lt is not None and not value < lt:
        raise ParameterError(path, f"must be < {lt}, got {value!r}")


def _choice(path: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ParameterError(path, f"must be one of {', '.join(allowed)}; got {value!r}")


def validate(p: SimulationParams) -> SimulationParams:
    """Check every parameter's range; raise :class:`ParameterError` naming the first bad one."""
    r = p.rover
    _check("rover.mass_kg", r.mass_kg, gt=0)
    _check("rover.radius_m", r.radius_m, gt=0, le=100)
    _check("rover.drag_coefficient", r.drag_coefficient, ge=0, le=10)
    _check("rover.rolling_friction", r.rolling_friction, ge=0, le=10)
    m = p.mission
    if not 1 <= m.n_rovers <= 10_000_000:
        raise ParameterError("mission.n_rovers", f"must be between 1 and 10000000, got {m.n_rovers}")
    _choice("mission.lifetime.model", m.lifetime.model, ("fixed", "exponential", "weibull"))
    _check("mission.lifetime.mean_sols", m.lifetime.mean_sols, gt=0, le=1e5)
    _check("mission.lifetime.weibull_shape", m.lifetime.weibull_shape, gt=0, le=100)
    s = m.spawn
    _choice("mission.spawn.model", s.model, ("uniform", "points", "landing_site"))
    if s.model == "points" and not s.points:
        raise ParameterError("mission.spawn.points", "must list at least one [lat_deg, lon_deg] for model 'points'")
    for i, (lat, lon) in enumerate(s.points):
        _check(f"mission.spawn.points[{i}].lat_deg", lat, ge=-90, le=90)
        _check(f"mission.spawn.points[{i}].lon_deg", lon, ge=-360, le=360)
    _check("mission.spawn.lat_deg", s.lat_deg, ge=-90, le=90)
    _check("mission.spawn.lon_deg", s.lon_deg, ge=-360, le=360)
    _check("mission.spawn.semi_major_km", s.semi_major_km, ge=0, le=1e4)
    _check("mission.spawn.semi_minor_km", s.semi_minor_km, ge=0, le=1e4)
    _check("mission.spawn.azimuth_deg", s.azimuth_deg, ge=-360, le=360)
    _check("mission.start.ls_deg", m.start.ls_deg, ge=0, lt=360)
    if not -100 <= m.start.mars_year <= 1000:
        raise ParameterError("mission.start.mars_year", f"must be between -100 and 1000, got {m.start.mars_year}")
    if m.start.utc is not None:
        from datetime import datetime

        try:
            datetime.fromisoformat(m.start.utc.replace("Z", "+00:00"))
        except ValueError:
            raise ParameterError("mission.start.utc", f"not an ISO 8601 date: {m.start.utc!r}") from None
    if m.duration_sols is not None:
        _check("mission.duration_sols", m.duration_sols, gt=0, le=1e5)
    e = p.environment
    _choice("environment.kind", e.kind, ("mars", "uniform"))
    _choice("environment.climate", e.climate, ("reference", "reference-dust-storm"))
    if not e.terrain:
        raise ParameterError("environment.terrain", "must be 'builtin' or a file path")
    u = e.uniform
    _check("environment.uniform.wind_east_ms", u.wind_east_ms, ge=-200, le=200)
    _check("environment.uniform.wind_north_ms", u.wind_north_ms, ge=-200, le=200)
    _check("environment.uniform.density_kgm3", u.density_kgm3, ge=0, le=100)
    _check("environment.uniform.slope_east_rad", u.slope_east_rad, gt=-math.pi / 2, lt=math.pi / 2)
    _check("environment.uniform.slope_north_rad", u.slope_north_rad, gt=-math.pi / 2, lt=math.pi / 2)
    n = p.numerics
    _choice("numerics.integrator", n.integrator, ("semi_implicit", "euler"))
    _check("numerics.dt_s", n.dt_s, gt=0, le=3600)
    _check("numerics.output_interval_s", n.output_interval_s, gt=0, le=1e7)
    _check("planet.gravity_ms2", p.planet.gravity_ms2, gt=0, le=100)
    _check("planet.radius_m", p.planet.radius_m, gt=1e3, le=1e9)
    if isinstance(p.seed, bool) or not isinstance(p.seed, int) or not 0 <= p.seed < 2**63:
        raise ParameterError("seed", f"must be an integer in [0, 2**63), got {p.seed!r}")
    return p
