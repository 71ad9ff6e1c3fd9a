"""Study specifications: factors (dotted parameter, range / levels / distribution), design, responses.

A study spec is a plain mapping (JSON / YAML / the body of ``POST /v1/studies``)::

    name: radius-vs-mass
    base: {mission: {n_rovers: 3, duration_sols: 1}}      # nested parameters (sim_core.params.to_dict)
    factors:
      - {name: rover.radius_m, levels: [2.5, 4.0]}
      - {name: rover.mass_kg, range: [10, 20], n_levels: 3}        # full factorial: 3 levels
      - {name: mission.start.ls_deg, distribution: {type: normal, mean: 90, std: 10}}
    design: {type: latin_hypercube, samples: 64}                  # or full_factorial, sobol, morris, list, monte_carlo
    responses: [statistics.distance_km.avg, {name: coverage, path: metrics.coverage.global_fraction}]
    seed: 42
    case_seeds: common                                            # or per_case (SeedSequence(seed).spawn)

An optimisation (:mod:`sim_core.studies.optimize`, Optuna ask/tell) replaces the design's cases by a
search; its responses default to the objectives' and constraints' paths::

    factors:
      - {name: rover.radius_m, range: [2, 4]}
      - {name: mission.n_rovers, range: [3, 8], integer: true}     # integers (implied by an int parameter)
      - {name: environment.climate, levels: [reference, reference-dust-storm]}   # categorical
    design:
      type: optimize
      objectives: [{path: metrics.coverage.union_area_km2, sense: maximize}]   # 1-3; optional `reference`
      constraints: ["metrics.power.negative_margin_fraction <= 0.05"]         # or {path, op, value}
      budget: {cases: 60, rover_steps: 1.0e9}    # at least one; search evaluations, estimated rover-steps
      algorithm: auto                            # auto | tpe | nsga2 | gp | random
      batch: 4                                   # candidates in flight
      reevaluate_rovers: 16                      # front re-evaluation (default 4 x base n_rovers)
      reevaluate_max: 10                         # front points re-evaluated at most

Parsing is strict: every problem raises :class:`StudyError` naming the offending field
(``factors[1].range``), so the service can answer 422 with the field, like ``/v1/runs``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

__all__ = ["StudyError", "Factor", "Distribution", "Design", "Response", "StudySpec", "parse_spec", "DESIGNS",
           "MAX_CASES", "n_cases", "Objective", "Constraint", "ALGORITHMS"]

DESIGNS = ("full_factorial", "latin_hypercube", "sobol", "morris", "monte_carlo", "list", "optimize")
#: optimize: samplers (``auto``: TPE, or NSGA-II for several objectives with a budget above 300 cases)
ALGORITHMS = ("auto", "tpe", "nsga2", "gp", "random")
DISTRIBUTIONS = ("uniform", "loguniform", "normal", "truncnormal", "lognormal", "triangular")
MAX_CASES = 100_000
_SPEC_KEYS = {"name", "description", "base", "factors", "design", "responses", "seed", "case_seeds", "analysis",
              "max_in_flight", "execution", "batch_cases"}


class StudyError(ValueError):
    """Invalid study specification; ``field`` is the dotted location (e.g. ``factors[0].range``).

    ``errors`` lists every problem found ({field, message}), the first being ``field``/``message``:
    :func:`parse_spec` reports all of them at once."""

    def __init__(self, field: str, message: str, errors: list[dict[str, str]] | None = None):
        errors = errors or [{"field": field, "message": message}]
        text = f"{field}: {message}" if len(errors) == 1 else "; ".join(f"{e['field']}: {e['message']}" for e in errors)
        super().__init__(text)
        self.field, self.message, self.errors = field, message, errors


def _num(x: Any, where: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(float(x)):
        raise StudyError(where, f"expected a finite number, got {x!r}")
    return float(x)


def _keys(d: Any, allowed: set[str], where: str) -> Mapping[str, Any]:
    if not isinstance(d, Mapping):
        raise StudyError(where, f"expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - allowed)
    if unknown:
        raise StudyError(f"{where}.{unknown[0]}" if where else unknown[0],
                         f"unknown key (allowed: {', '.join(sorted(allowed))})")
    return d


@dataclass(frozen=True)
class Distribution:
    """``type`` with its parameters: uniform(low, high), loguniform(low, high), normal(mean, std),
    truncnormal(mean, std, low, high), lognormal(median, sigma) and triangular(low, mode, high)."""

    type: str
    params: dict[str, float]

    _NEEDS = {"uniform": ("low", "high"), "loguniform": ("low", "high"), "normal": ("mean", "std"),
              "truncnormal": ("mean", "std", "low", "high"), "lognormal": ("median", "sigma"),
              "triangular": ("low", "mode", "high")}

    @classmethod
    def parse(cls, d: Any, where: str) -> "Distribution":
        if not isinstance(d, Mapping) or "type" not in d:
            raise StudyError(where, f"expected a mapping with 'type' (one of {', '.join(DISTRIBUTIONS)})")
        kind = d["type"]
        if kind not in cls._NEEDS:
            raise StudyError(f"{where}.type", f"must be one of {', '.join(DISTRIBUTIONS)}; got {kind!r}")
        need = cls._NEEDS[kind]
        _keys(d, {"type", *need}, where)
        missing = [k for k in need if k not in d]
        if missing:
            raise StudyError(f"{where}.{missing[0]}", f"required for a {kind} distribution")
        p = {k: _num(d[k], f"{where}.{k}") for k in need}
        if "std" in p and p["std"] <= 0 or "sigma" in p and p["sigma"] <= 0:
            raise StudyError(where, "the spread (std / sigma) must be > 0")
        if "low" in p and p["low"] >= p["high"]:
            raise StudyError(f"{where}.high", "must be above low")
        if kind == "loguniform" and p["low"] <= 0 or kind == "lognormal" and p["median"] <= 0:
            raise StudyError(where, "log distributions need positive values")
        if kind == "triangular" and not p["low"] <= p["mode"] <= p["high"]:
            raise StudyError(f"{where}.mode", "must lie within [low, high]")
        return cls(kind, p)

    def ppf(self, u):
        """Inverse CDF on ``u`` in (0, 1) (numpy array)."""
        import numpy as np
        from scipy import stats

        p, u = self.params, np.clip(np.asarray(u, dtype=float), 1e-12, 1 - 1e-12)
        if self.type == "uniform":
            return p["low"] + u * (p["high"] - p["low"])
        if self.type == "loguniform":
            return np.exp(math.log(p["low"]) + u * (math.log(p["high"]) - math.log(p["low"])))
        if self.type == "normal":
            return stats.norm.ppf(u, loc=p["mean"], scale=p["std"])
        if self.type == "truncnormal":
            a, b = (p["low"] - p["mean"]) / p["std"], (p["high"] - p["mean"]) / p["std"]
            return stats.truncnorm.ppf(u, a, b, loc=p["mean"], scale=p["std"])
        if self.type == "lognormal":
            return stats.lognorm.ppf(u, p["sigma"], scale=p["median"])
        c = (p["mode"] - p["low"]) / (p["high"] - p["low"])
        return stats.triang.ppf(u, c, loc=p["low"], scale=p["high"] - p["low"])

    def to_dict(self) -> dict:
        return {"type": self.type, **self.params}


@dataclass(frozen=True)
class Factor:
    """One varied parameter. Exactly one of ``levels`` (discrete values, any JSON scalar),
    ``range`` ([low, high], with ``scale`` linear|log and, for full factorial, ``n_levels``)
    or ``distribution`` (sampling designs only)."""

    name: str
    levels: tuple | None = None
    range: tuple[float, float] | None = None
    scale: str = "linear"
    n_levels: int | None = None
    distribution: Distribution | None = None
    integer: bool = False  # set from the parameter schema: values are rounded

    @property
    def kind(self) -> str:
        return "levels" if self.levels is not None else "range" if self.range is not None else "distribution"

    @property
    def numeric(self) -> bool:
        return self.levels is None or all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in self.levels)

    def factorial_levels(self, where: str) -> list:
        if self.levels is not None:
            return list(self.levels)
        if self.range is not None:
            if not self.n_levels:
                raise StudyError(f"{where}.n_levels", "a full factorial needs levels, or a range with n_levels")
            lo, hi = self.range
            if self.n_levels == 1:
                vals = [0.5 * (lo + hi)]
            elif self.scale == "log":
                vals = [math.exp(math.log(lo) + i * (math.log(hi) - math.log(lo)) / (self.n_levels - 1))
                        for i in range(self.n_levels)]
            else:
                vals = [lo + i * (hi - lo) / (self.n_levels - 1) for i in range(self.n_levels)]
            return [self._cast(v) for v in vals]
        raise StudyError(f"{where}.distribution", "a full factorial needs levels or a range, not a distribution")

    def from_unit(self, u) -> list:
        """Map unit-hypercube coordinates ``u`` in [0, 1] to factor values (levels: equal-width bins)."""
        import numpy as np

        u = np.asarray(u, dtype=float)
        if self.levels is not None:
            k = len(self.levels)
            idx = np.minimum((u * k).astype(int), k - 1)
            return [self.levels[i] for i in idx]
        if self.range is not None:
            lo, hi = self.range
            if self.scale == "log":
                x = np.exp(math.log(lo) + u * (math.log(hi) - math.log(lo)))
            else:
                x = lo + u * (hi - lo)
        else:
            x = self.distribution.ppf(u)
        return [self._cast(float(v)) for v in x]

    def _cast(self, v: float):
        return int(round(v)) if self.integer else float(v)

    def bounds(self) -> tuple[float, float] | None:
        if self.range is not None:
            return self.range
        if self.levels is not None and self.numeric:
            return (min(self.levels), max(self.levels))
        return None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"name": self.name}
        if self.levels is not None:
            d["levels"] = list(self.levels)
        if self.range is not None:
            d["range"] = list(self.range)
            d["scale"] = self.scale
            if self.n_levels:
                d["n_levels"] = self.n_levels
        if self.distribution is not None:
            d["distribution"] = self.distribution.to_dict()
        if self.integer:
            d["integer"] = True
        return d


@dataclass(frozen=True)
class Objective:
    """Optimise the response at ``path`` (``maximize`` / ``minimize``); ``reference``: the hypervolume
    reference point's coordinate in the response's units (None: from the evaluations' worst values)."""

    path: str
    sense: str = "maximize"
    reference: float | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"path": self.path, "sense": self.sense}
        if self.reference is not None:
            d["reference"] = self.reference
        return d


@dataclass(frozen=True)
class Constraint:
    """``path op value`` on a response, ``op`` ``<=`` or ``>=`` (value in the response's units)."""

    path: str
    op: str
    value: float

    def to_dict(self) -> dict:
        return {"path": self.path, "op": self.op, "value": self.value}

    def __str__(self) -> str:
        return f"{self.path} {self.op} {self.value:g}"


@dataclass(frozen=True)
class Design:
    type: str
    samples: int | None = None  # LHS / monte_carlo: cases; sobol: base N (power of 2); morris: trajectories
    second_order: bool = False  # sobol: also S2 (N(2D+2) cases instead of N(D+2))
    num_levels: int = 4  # morris grid levels
    optimization: str | None = None  # latin_hypercube: None | random-cd | lloyd
    cases: tuple[dict, ...] = ()  # list: explicit {factor: value} cases
    # optimize (see sim_core.studies.optimize)
    objectives: tuple[Objective, ...] = ()
    constraints: tuple[Constraint, ...] = ()
    budget_cases: int | None = None  # search evaluations (re-evaluations of the front come on top)
    budget_rover_steps: float | None = None  # summed estimated rover-steps of the search evaluations [-]
    algorithm: str = "auto"
    batch: int = 4  # candidates in flight at once
    reevaluate_rovers: int | None = None  # front re-evaluation swarm size (None: 4 x the base n_rovers)
    reevaluate_max: int = 10  # at most this many front points re-evaluated

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"type": self.type}
        if self.type in ("latin_hypercube", "sobol", "morris", "monte_carlo"):
            d["samples"] = self.samples
        if self.type == "sobol":
            d["second_order"] = self.second_order
        if self.type == "morris":
            d["num_levels"] = self.num_levels
        if self.type == "latin_hypercube" and self.optimization:
            d["optimization"] = self.optimization
        if self.type == "list":
            d["cases"] = [dict(c) for c in self.cases]
        if self.type == "optimize":
            d.update(objectives=[o.to_dict() for o in self.objectives],
                     constraints=[c.to_dict() for c in self.constraints],
                     budget={k: v for k, v in (("cases", self.budget_cases), ("rover_steps", self.budget_rover_steps))
                             if v is not None},
                     algorithm=self.algorithm, batch=self.batch, reevaluate_rovers=self.reevaluate_rovers,
                     reevaluate_max=self.reevaluate_max)
        return d


@dataclass(frozen=True)
class Response:
    """A scalar read from each case's result at a dotted ``path`` (e.g. ``statistics.distance_km.avg``)."""

    name: str
    path: str


@dataclass(frozen=True)
class StudySpec:
    factors: tuple[Factor, ...]
    design: Design
    responses: tuple[Response, ...]
    base: dict = field(default_factory=dict)
    seed: int = 0
    case_seeds: str = "common"  # common: every case keeps base.seed (or the study seed); per_case: spawned
    name: str = ""
    description: str = ""
    num_resamples: int = 100  # bootstrap resamples of the Sobol / Morris confidence intervals
    conf_level: float = 0.95
    max_in_flight: int = 16  # service: runs of this study queued or running at once (execution: runs)
    #: service: ``batched`` (many cases per worker task, statistics only unless a response needs the
    #: metrics; no maps/netCDF) or ``runs`` (every case a full run through POST /v1/runs, run cache shared)
    execution: str = "batched"
    batch_cases: int | None = None  # batched: cases per worker task (None: from the cost estimate)

    @property
    def needs_metrics(self) -> bool:
        """Whether a response reads the mission metrics (the expensive part after the kernel)."""
        return any(r.path.startswith("metrics.") for r in self.responses)

    @property
    def factor_names(self) -> list[str]:
        return [f.name for f in self.factors]

    def to_dict(self) -> dict:
        return {"name": self.name, "description": self.description, "base": self.base,
                "factors": [f.to_dict() for f in self.factors], "design": self.design.to_dict(),
                "responses": [{"name": r.name, "path": r.path} for r in self.responses], "seed": self.seed,
                "case_seeds": self.case_seeds, "max_in_flight": self.max_in_flight,
                "execution": self.execution, "batch_cases": self.batch_cases,
                "analysis": {"num_resamples": self.num_resamples, "conf_level": self.conf_level}}


def _schema_index() -> dict[str, dict]:
    from ..params import parameter_schema

    return {p["name"]: p for p in parameter_schema()}


def _parse_factor(d: Any, where: str, schema: dict[str, dict] | None) -> Factor:
    d = _keys(d, {"name", "levels", "range", "scale", "n_levels", "distribution", "integer"}, where)
    name = d.get("name")
    if not isinstance(name, str) or not name:
        raise StudyError(f"{where}.name", "required: a dotted parameter name, e.g. rover.radius_m")
    integer = False
    if schema is not None:
        if name not in schema or name == "seed":
            raise StudyError(f"{where}.name", f"not a parameter: {name!r} (dotted names as in parameter_schema())")
        typ = schema[name]["type"]
        if typ.startswith("tuple"):
            if "range" in d or "distribution" in d:
                raise StudyError(f"{where}.name", f"{name} is a list parameter: give levels (lists), not a range")
        integer = typ == "int"
        if d.get("integer") and typ not in ("int", "float", "float | None"):
            raise StudyError(f"{where}.integer", f"{name} is not numeric")
        if (schema[name].get("choices") or typ in ("bool", "str", "str | None")) and ("range" in d or "distribution" in d):
            raise StudyError(f"{where}.name", f"{name} is not numeric: give levels")
    if "integer" in d:
        if not isinstance(d["integer"], bool):
            raise StudyError(f"{where}.integer", "expected true/false")
        integer = integer or d["integer"]
    given = [k for k in ("levels", "range", "distribution") if k in d]
    if len(given) != 1:
        raise StudyError(where, "give exactly one of levels, range, distribution")
    levels = rng = dist = None
    scale, n_levels = d.get("scale", "linear"), d.get("n_levels")
    if scale not in ("linear", "log"):
        raise StudyError(f"{where}.scale", "must be linear or log")
    if n_levels is not None and (isinstance(n_levels, bool) or not isinstance(n_levels, int) or not 1 <= n_levels <= 1000):
        raise StudyError(f"{where}.n_levels", "must be an integer in [1, 1000]")
    if "levels" in d:
        lv = d["levels"]
        if not isinstance(lv, Sequence) or isinstance(lv, str) or not lv:
            raise StudyError(f"{where}.levels", "expected a non-empty list")
        for i, v in enumerate(lv):
            if isinstance(v, float) and not math.isfinite(v):
                raise StudyError(f"{where}.levels[{i}]", "must be finite")
        levels = tuple(tuple(v) if isinstance(v, list) else v for v in lv)
    elif "range" in d:
        r = d["range"]
        if not isinstance(r, Sequence) or isinstance(r, str) or len(r) != 2:
            raise StudyError(f"{where}.range", "expected [low, high]")
        lo, hi = _num(r[0], f"{where}.range[0]"), _num(r[1], f"{where}.range[1]")
        if not lo < hi:
            raise StudyError(f"{where}.range", f"low must be below high, got [{lo:g}, {hi:g}]")
        if scale == "log" and lo <= 0:
            raise StudyError(f"{where}.range", "a log scale needs low > 0")
        if integer and math.ceil(lo) > math.floor(hi):
            raise StudyError(f"{where}.range", f"an integer factor needs an integer within [{lo:g}, {hi:g}]")
        rng = (lo, hi)
    else:
        dist = Distribution.parse(d["distribution"], f"{where}.distribution")
    return Factor(name=name, levels=levels, range=rng, scale=scale, n_levels=n_levels, distribution=dist,
                  integer=integer)


def _bound_problem(v: Any, entry: dict) -> str | None:
    """Why value ``v`` is outside the parameter's schema (type, choices, bounds); None if it fits."""
    typ, choices = entry["type"], entry.get("choices")
    unit = entry.get("unit") or "-"
    if choices:
        return None if v in choices else f"must be one of {', '.join(map(str, choices))}; got {v!r}"
    if typ == "bool":
        return None if isinstance(v, bool) else f"expected true/false, got {v!r}"
    if typ.startswith("str"):
        return None if isinstance(v, str) or (v is None and "None" in typ) else f"expected a string, got {v!r}"
    if typ.startswith("tuple"):
        return None if isinstance(v, (list, tuple)) else f"expected a list, got {v!r}"
    if v is None:
        return None if "None" in typ else "null is not allowed"
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return f"expected a number, got {v!r}"
    if typ == "int" and float(v) != int(v):
        return f"expected an integer, got {v!r}"
    for key, bad, word in (("gt", lambda a, b: a <= b, ">"), ("ge", lambda a, b: a < b, ">="),
                           ("lt", lambda a, b: a >= b, "<"), ("le", lambda a, b: a > b, "<=")):
        b = entry.get(key)
        if b is not None and bad(v, b):
            return f"{v:g} [{unit}] is outside the parameter's bounds: must be {word} {b:g}"
    return None


def _factor_problems(f: Factor, entry: dict, where: str) -> list[dict[str, str]]:
    """Every value the factor can take checked against the parameter schema (bounds, type, choices).

    A range is checked at both ends (full factorials and samplers reach them), a distribution
    at the quantiles the samplers can reach (u clipped to [1e-12, 1 - 1e-12]), levels one by one."""
    out: list[dict[str, str]] = []
    if f.levels is not None:
        for i, v in enumerate(f.levels):
            msg = _bound_problem(list(v) if isinstance(v, tuple) else v, entry)
            if msg:
                out.append({"field": f"{where}.levels[{i}]", "message": f"{f.name}: {msg}"})
        return out
    if f.range is not None:
        lo, hi = (f._cast(x) for x in f.range)
        label = f"{where}.range"
    else:
        lo, hi = (f._cast(float(x)) for x in f.distribution.ppf([0.0, 1.0]))
        label = f"{where}.distribution"
    for end, v in (("low", lo), ("high", hi)):
        msg = _bound_problem(v, entry)
        if msg:
            what = "range" if f.range is not None else f"{f.distribution.type} distribution's reachable {end} end"
            out.append({"field": label, "message": f"{f.name}: {what} {msg}" if f.range is None
                        else f"{f.name}: {end} end {msg}"})
    return out


_OPTIMIZE_KEYS = {"type", "objectives", "constraints", "budget", "algorithm", "batch", "reevaluate_rovers",
                  "reevaluate_max"}
def _response_path(p: Any, where: str) -> str:
    if not isinstance(p, str) or not p or p.startswith(".") or p.endswith(".") or " " in p:
        raise StudyError(where, "expected a dotted response path into the run result, e.g. statistics.distance_km.avg")
    return p


def _parse_constraint(c: Any, where: str) -> Constraint:
    import re

    if isinstance(c, str):
        m = re.fullmatch(r"\s*(\S+?)\s*(<=|>=)\s*([-+0-9.eE]+)\s*", c)
        if not m:
            raise StudyError(where, f"expected 'PATH <= VALUE' or 'PATH >= VALUE', got {c!r}")
        try:
            value = float(m.group(3))
        except ValueError:
            raise StudyError(where, f"not a number: {m.group(3)!r}") from None
        c = {"path": m.group(1), "op": m.group(2), "value": value}
    c = _keys(c, {"path", "op", "value"}, where)
    path = _response_path(c.get("path"), f"{where}.path")
    if c.get("op") not in ("<=", ">="):
        raise StudyError(f"{where}.op", "must be <= or >=")
    return Constraint(path=path, op=c["op"], value=_num(c.get("value"), f"{where}.value"))


def _parse_optimize(d: Mapping[str, Any], factors: list[Factor], base: Mapping) -> Design:
    """Every problem of an optimize design at once (objectives, constraints, budget, algorithm...)."""
    probs = _Problems()
    unknown = sorted(set(d) - _OPTIMIZE_KEYS)
    for k in unknown:
        probs.add(f"design.{k}", f"unknown key (allowed: {', '.join(sorted(_OPTIMIZE_KEYS))})")
    raw_o = d.get("objectives")
    if isinstance(raw_o, (str, Mapping)):
        raw_o = [raw_o]
    objectives: list[Objective] = []
    if not isinstance(raw_o, Sequence) or not 1 <= len(raw_o) <= 3:
        probs.add("design.objectives", "list 1 to 3 objectives, e.g. {path: statistics.distance_km.avg, sense: maximize}")
        raw_o = raw_o if isinstance(raw_o, Sequence) and not isinstance(raw_o, str) else []
    for i, o in enumerate(raw_o):
        where = f"design.objectives[{i}]"

        def one(o=o, where=where):
            if isinstance(o, str):
                o = {"path": o}
            o = _keys(o, {"path", "sense", "reference"}, where)
            path = _response_path(o.get("path"), f"{where}.path")
            sense = o.get("sense", "maximize")
            if sense not in ("maximize", "minimize"):
                raise StudyError(f"{where}.sense", f"must be maximize or minimize; got {sense!r}")
            ref = o.get("reference")
            return Objective(path, sense, None if ref is None else _num(ref, f"{where}.reference"))
        ob = probs.run(one)
        if ob is not None:
            objectives.append(ob)
    if len({o.path for o in objectives}) != len(objectives):
        probs.add("design.objectives", "an objective is listed twice")
    raw_c = d.get("constraints") or []
    if isinstance(raw_c, (str, Mapping)):
        raw_c = [raw_c]
    constraints: list[Constraint] = []
    if not isinstance(raw_c, Sequence):
        probs.add("design.constraints", "expected a list such as ['metrics.power.negative_margin_fraction <= 0.05']")
        raw_c = []
    for i, c in enumerate(raw_c):
        con = probs.run(_parse_constraint, c, f"design.constraints[{i}]")
        if con is not None:
            constraints.append(con)
    budget = d.get("budget")
    bc = brs = None
    if not isinstance(budget, Mapping) or not ({"cases", "rover_steps"} & set(budget)):
        probs.add("design.budget", "give cases and/or rover_steps, e.g. {cases: 60}")
    else:
        for k in sorted(set(budget) - {"cases", "rover_steps"}):
            probs.add(f"design.budget.{k}", "unknown key (allowed: cases, rover_steps)")
        if "cases" in budget:
            bc = budget["cases"]
            if isinstance(bc, bool) or not isinstance(bc, int) or not 1 <= bc <= MAX_CASES:
                probs.add("design.budget.cases", f"must be an integer in [1, {MAX_CASES}]")
                bc = None
        if "rover_steps" in budget:
            brs = budget["rover_steps"]
            if isinstance(brs, bool) or not isinstance(brs, (int, float)) or not math.isfinite(brs) or brs <= 0:
                probs.add("design.budget.rover_steps", "must be a positive number of rover-steps")
                brs = None
            else:
                brs = float(brs)
    algorithm = d.get("algorithm", "auto")
    if algorithm not in ALGORITHMS:
        probs.add("design.algorithm", f"must be one of {', '.join(ALGORITHMS)}; got {algorithm!r}")
    elif algorithm == "gp":
        import importlib.util

        if importlib.util.find_spec("torch") is None:
            probs.add("design.algorithm", "gp (Optuna's GPSampler) needs PyTorch, which is not installed here; "
                                          "use tpe, nsga2, random or auto")
    batch = d.get("batch", 4)
    if isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 1000:
        probs.add("design.batch", "must be an integer in [1, 1000]")
    rr = d.get("reevaluate_rovers")
    if rr is not None and (isinstance(rr, bool) or not isinstance(rr, int) or not 1 <= rr <= 10_000_000):
        probs.add("design.reevaluate_rovers", "must be null or an integer in [1, 10000000]")
    rmax = d.get("reevaluate_max", 10)
    if isinstance(rmax, bool) or not isinstance(rmax, int) or not 0 <= rmax <= 1000:
        probs.add("design.reevaluate_max", "must be an integer in [0, 1000]")
    # an objective or constraint names a response of the run, not a design parameter: a parameter
    # path would fail every case at run time ("no 'rover' in the result"), so it is refused here
    params = _parameter_sections()
    fnames = {f.name for f in factors}
    for what, items in (("objectives", objectives), ("constraints", constraints)):
        for i, it in enumerate(items):
            head = it.path.split(".", 1)[0]
            if it.path in fnames:
                probs.add(f"design.{what}[{i}].path", f"{it.path!r} is a factor of this study, not a response: "
                          "bound it by the factor's range (or levels) instead")
            elif head in params:
                probs.add(f"design.{what}[{i}].path", f"{it.path!r} is a parameter, not a response of the run: "
                          "use a statistics.* or metrics.* path (tumbleweed params / the metric catalogue)")
    for i, f in enumerate(factors):
        if f.distribution is not None:
            probs.add(f"factors[{i}].distribution", "an optimize design searches a range or levels, not a distribution")
        elif f.n_levels is not None:
            probs.add(f"factors[{i}].n_levels", "an optimize design searches the whole range (no n_levels)")
    probs.raise_if_any()
    return Design(type="optimize", objectives=tuple(objectives), constraints=tuple(constraints), budget_cases=bc,
                  budget_rover_steps=brs, algorithm=algorithm, batch=batch, reevaluate_rovers=rr,
                  reevaluate_max=rmax)


def _parameter_sections() -> set[str]:
    """Top-level parameter sections that are not also result sections (``metrics`` is both)."""
    from sim_core.params import parameter_schema

    return {e["name"].split(".", 1)[0] for e in parameter_schema()} - {"metrics", "statistics"}


def _parse_design(d: Any, factors: list[Factor], schema, base: Mapping | None = None) -> Design:
    if isinstance(d, str):
        d = {"type": d}
    if isinstance(d, Mapping) and d.get("type") == "optimize":
        return _parse_optimize(d, factors, base or {})
    d = _keys(d, {"type", "samples", "second_order", "num_levels", "optimization", "cases"}, "design")
    kind = d.get("type")
    if kind not in DESIGNS:
        raise StudyError("design.type", f"must be one of {', '.join(DESIGNS)}; got {kind!r}")
    samples = d.get("samples")
    if samples is not None and (isinstance(samples, bool) or not isinstance(samples, int) or samples < 1):
        raise StudyError("design.samples", "must be a positive integer")
    if kind in ("latin_hypercube", "sobol", "morris", "monte_carlo") and samples is None:
        raise StudyError("design.samples", f"required for a {kind} design")
    if kind == "sobol" and samples & (samples - 1):
        raise StudyError("design.samples", f"Saltelli/Sobol' base N must be a power of 2, got {samples}")
    if kind == "morris" and samples < 2:
        raise StudyError("design.samples", "Morris needs at least 2 trajectories")
    second = d.get("second_order", False)
    if not isinstance(second, bool):
        raise StudyError("design.second_order", "expected true/false")
    nl = d.get("num_levels", 4)
    if isinstance(nl, bool) or not isinstance(nl, int) or not 2 <= nl <= 100 or nl % 2:
        raise StudyError("design.num_levels", "must be an even integer in [2, 100]")
    opt = d.get("optimization")
    if opt not in (None, "random-cd", "lloyd"):
        raise StudyError("design.optimization", "must be null, random-cd or lloyd")
    cases: tuple = ()
    if kind == "list":
        raw = d.get("cases")
        if not isinstance(raw, Sequence) or isinstance(raw, str) or not raw:
            raise StudyError("design.cases", "a list design needs a non-empty list of {factor: value} cases")
        names = {f.name for f in factors}
        out = []
        for i, c in enumerate(raw):
            if not isinstance(c, Mapping) or not c:
                raise StudyError(f"design.cases[{i}]", "expected a non-empty mapping {dotted parameter: value}")
            for k in c:
                if factors and k not in names:
                    raise StudyError(f"design.cases[{i}].{k}", "not one of the study's factors")
                if schema is not None and (k not in schema or k == "seed"):
                    raise StudyError(f"design.cases[{i}].{k}", f"not a parameter: {k!r}")
            out.append(dict(c))
        cases = tuple(out)
    elif "cases" in d:
        raise StudyError("design.cases", "only for a list design")
    return Design(type=kind, samples=samples, second_order=second, num_levels=nl, optimization=opt, cases=cases)


class _Problems:
    """Collects StudyErrors so that every problem of a spec is reported at once."""

    def __init__(self):
        self.items: list[dict[str, str]] = []

    def run(self, fn, *args, default=None):
        try:
            return fn(*args)
        except StudyError as exc:
            self.items += exc.errors
            return default

    def add(self, field: str, message: str) -> None:
        self.items.append({"field": field, "message": message})

    def raise_if_any(self) -> None:
        if self.items:
            raise StudyError(self.items[0]["field"], self.items[0]["message"], errors=list(self.items))


def _parse_responses(raw_r: Any) -> list[Response]:
    if isinstance(raw_r, (str, Mapping)):
        raw_r = [raw_r]
    if not isinstance(raw_r, Sequence) or not raw_r:
        raise StudyError("responses", "list at least one response, e.g. statistics.distance_km.avg")
    probs = _Problems()
    responses = []
    for i, r in enumerate(raw_r):
        def one(r=r, i=i):
            if isinstance(r, str):
                r = {"path": r}
            r = _keys(r, {"name", "path"}, f"responses[{i}]")
            path = r.get("path")
            if not isinstance(path, str) or not path or path.startswith(".") or path.endswith("."):
                raise StudyError(f"responses[{i}].path", "expected a dotted path into the run result, e.g. "
                                                         "statistics.distance_km.avg")
            name = r.get("name") or path
            if not isinstance(name, str):
                raise StudyError(f"responses[{i}].name", "expected a string")
            return Response(name=name, path=path)
        resp = probs.run(one)
        if resp is not None:
            responses.append(resp)
    if len({r.name for r in responses}) != len(responses):
        probs.add("responses", "response names must be unique")
    probs.raise_if_any()
    return responses


def parse_spec(d: Mapping[str, Any], *, validate_parameters: bool = True) -> StudySpec:
    """Validate a study mapping; a :class:`StudyError` lists every problem found (``errors``).

    ``validate_parameters``: factor names must be sim_core parameters, their ranges, levels and
    distributions within the parameter bounds, and ``base`` a valid parameter set (off for
    test-only models such as the Ishigami function, whose inputs are ``x1``, ``x2``...)."""
    d = _keys(d, _SPEC_KEYS, "")
    probs = _Problems()
    schema = _schema_index() if validate_parameters else None
    base = d.get("base") or {}
    if not isinstance(base, Mapping):
        probs.add("base", "expected a mapping of parameters")
        base = {}
    elif schema is not None:
        from ..params import ParameterError, from_dict

        try:
            from_dict(base)
        except ParameterError as exc:
            probs.add(f"base.{exc.field}", exc.message)
    raw_f = d.get("factors") or []
    if not isinstance(raw_f, Sequence) or isinstance(raw_f, str):
        probs.add("factors", "expected a list")
        raw_f = []
    factors: list[Factor] = []
    seen: set[str] = set()
    ok = True
    for i, fd in enumerate(raw_f):
        f = probs.run(_parse_factor, fd, f"factors[{i}]", schema)
        if f is None:
            ok = False
            continue
        if f.name in seen:
            probs.add(f"factors[{i}].name", f"{f.name} is listed twice")
            ok = False
        seen.add(f.name)
        if schema is not None:
            found = _factor_problems(f, schema[f.name], f"factors[{i}]")
            probs.items += found
            ok = ok and not found
        factors.append(f)
    raw_design = d.get("design", {"type": "full_factorial"})
    optimize = isinstance(raw_design, Mapping) and raw_design.get("type") == "optimize"
    design = probs.run(_parse_design, raw_design, factors if ok or optimize else [], schema, base)
    if design is not None and design.type == "list":
        if not factors and ok:  # factors implied by the cases (levels = the values seen)
            names: list[str] = []
            for c in design.cases:
                names += [k for k in c if k not in names]
            factors = [Factor(name=n, levels=tuple(dict.fromkeys(_hashable(c[n]) for c in design.cases if n in c)),
                              integer=bool(schema and schema[n]["type"] == "int")) for n in names]
        if schema is not None:
            for ci, c in enumerate(design.cases):
                for k, v in c.items():
                    msg = _bound_problem(v, schema[k]) if k in schema else None
                    if msg:
                        probs.add(f"design.cases[{ci}].{k}", msg)
    if not factors and ok and not probs.items:
        probs.add("factors", "a study needs at least one factor")
    if design is not None and design.type == "full_factorial":
        for i, f in enumerate(factors):
            probs.run(f.factorial_levels, f"factors[{i}]")  # raises for a distribution or a range without n_levels
    if optimize and not d.get("responses"):
        responses = []  # optimize: the objectives' and constraints' paths are the responses
    else:
        responses = probs.run(_parse_responses, d.get("responses"), default=[])
    if optimize and design is not None:
        have = {r.path for r in responses}
        for p in [o.path for o in design.objectives] + [c.path for c in design.constraints]:
            if p not in have:
                responses.append(Response(name=p, path=p))
                have.add(p)
        if len({r.name for r in responses}) != len(responses):
            probs.add("responses", "response names must be unique (objective and constraint paths are "
                                   "responses named by their path)")
    seed = d.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        probs.add("seed", "must be a non-negative integer")
    case_seeds = d.get("case_seeds", "common")
    if case_seeds not in ("common", "per_case"):
        probs.add("case_seeds", "must be common or per_case")
    an = probs.run(_keys, d.get("analysis") or {}, {"num_resamples", "conf_level"}, "analysis", default={})
    nr = an.get("num_resamples", 100)
    if isinstance(nr, bool) or not isinstance(nr, int) or not 10 <= nr <= 10_000:
        probs.add("analysis.num_resamples", "must be an integer in [10, 10000]")
    cl = an.get("conf_level", 0.95)
    if isinstance(cl, bool) or not isinstance(cl, (int, float)) or not 0.5 <= cl < 1:
        probs.add("analysis.conf_level", "must be in [0.5, 1)")
    mif = d.get("max_in_flight", 16)
    if isinstance(mif, bool) or not isinstance(mif, int) or not 1 <= mif <= 10_000:
        probs.add("max_in_flight", "must be an integer in [1, 10000]")
    execution = d.get("execution", "batched")
    if execution not in ("batched", "runs"):
        probs.add("execution", "must be batched or runs")
    bc = d.get("batch_cases")
    if bc is not None and (isinstance(bc, bool) or not isinstance(bc, int) or not 1 <= bc <= 10_000):
        probs.add("batch_cases", "must be null or an integer in [1, 10000]")
    for k in ("name", "description"):
        if not isinstance(d.get(k, ""), str):
            probs.add(k, "expected a string")
    probs.raise_if_any()
    spec = StudySpec(factors=tuple(factors), design=design, responses=tuple(responses), base=dict(base), seed=seed,
                     case_seeds=case_seeds, name=d.get("name", ""), description=d.get("description", ""),
                     num_resamples=nr, conf_level=float(cl), max_in_flight=mif, execution=execution,
                     batch_cases=bc)
    n = n_cases(spec)
    if n > MAX_CASES:
        raise StudyError("design", f"{n} cases exceed the cap of {MAX_CASES}")
    return spec


def n_cases(spec: StudySpec) -> int:
    """Number of cases of ``spec``'s design (without building it)."""
    d, k = spec.design, len(spec.factors)
    if d.type == "full_factorial":
        return math.prod(len(f.factorial_levels(f"factors[{i}]")) for i, f in enumerate(spec.factors))
    if d.type == "sobol":
        return d.samples * (2 * k + 2 if d.second_order else k + 2)
    if d.type == "morris":
        return d.samples * (k + 1)
    if d.type == "list":
        return len(d.cases)
    if d.type == "optimize":  # an upper bound: the search budget plus the front re-evaluations
        from .optimize import max_evaluations

        return max_evaluations(spec)
    return d.samples


def _hashable(v):
    return tuple(_hashable(x) for x in v) if isinstance(v, list) else v
