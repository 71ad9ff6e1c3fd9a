"""``capella optimize``: options -> optimisation study spec -> ``SwarmSim.Optimization`` (standard library only).

Shared by the headless path (``tumbleweed capella optimize``, :func:`capella_bridge.mbse_adapter.optimize_component`)
and the Python4Capella button (``p4c/optimize_swarm_sim.py``), so both build the same study from the same
model and write the same property values.

* Objectives and constraints name a response by its Capella result name (``distance_km_avg``, as in
  ``SwarmSim.Results`` / ``SwarmSim.Thresholds``) or by its dotted path in the run result
  (``statistics.distance_km.avg``, ``metrics.power.negative_margin_fraction``).
* ``SwarmSim.Thresholds`` become constraints: ``min_<result> = v`` -> ``<path> >= v``, ``max_<result>`` -> ``<=``.
* Factors: ``NAME=LO:HI`` (``:log``, ``:int``) or ``NAME=a,b,c``; NAME is a Capella property name
  (``radius_m``) or an API name (``rover.radius_m``). Default: ``rover.radius_m`` and ``rover.mass_kg`` from
  the element's ``SwarmSim.Design``, each from 1/1.5 to 1.5 times its current value (within its bounds).
* Results go into the element's OWN ``SwarmSim.Optimization`` group (:data:`OPT_GROUP`); the user's
  ``SwarmSim.Design`` changes only when asked (``--apply-design``, :func:`design_changes`).

Every problem with the options is reported at once, each naming the option (:class:`OptionErrors`).
"""

from __future__ import annotations

import csv
import io
import math
import re
from datetime import datetime, timezone

from . import mapping as m

__all__ = ["OPT_GROUP", "SETUP_GROUP", "OptionErrors", "Objective", "Constraint", "OptFactor", "parse_options",
           "resolve_response", "thresholds_to_constraints", "default_factors", "build_spec", "locate_study_field",
           "optimization_pvs", "front_csv", "recommended_values", "design_changes", "describe", "dashboard_url",
           "SENSES", "ALGORITHMS", "DEFAULT_BUDGET_CASES"]

OPT_GROUP = "SwarmSim.Optimization"
#: optional input group on the element (the button's options; the command line overrides it)
SETUP_GROUP = "SwarmSim.OptimizationSetup"
SENSES = ("maximize", "minimize")
ALGORITHMS = ("auto", "tpe", "nsga2", "gp", "random")
DEFAULT_BUDGET_CASES = 30
#: default factors: (API name, Capella property) spread x/1.5 .. 1.5x around the model's value
DEFAULT_FACTORS = ("rover.radius_m", "rover.mass_kg")
DEFAULT_SPREAD = 1.5
#: how messages name the options (the command line's)
OPTION_NAMES = {"maximize": "--maximize", "minimize": "--minimize", "constraint": "--constraint", "factor": "--factor"}
#: ... and the button's (the properties of SwarmSim.OptimizationSetup)
SETUP_NAMES = {k: "%s %s" % (SETUP_GROUP, v) for k, v in
               (("maximize", "maximize"), ("minimize", "minimize"), ("constraint", "constraints"), ("factor", "factors"))}


class OptionErrors(m.BridgeError):
    """Bad ``capella optimize`` options: ``errors`` is ``[(option text, message)]``, all reported at once."""

    def __init__(self, errors):
        self.errors = list(errors)
        if len(self.errors) == 1:
            text = "%s: %s" % self.errors[0]
        else:
            text = "%d problems with the options:\n%s" % (len(self.errors),
                                                         "\n".join("  - %s: %s" % e for e in self.errors))
        super().__init__(text)


class Objective(tuple):
    """``(sense, path, label, option)``: ``label`` is the Capella result name (or the path), ``option`` the
    text that asked for it (for messages)."""
    __slots__ = ()

    def __new__(cls, sense, path, label, option):
        return tuple.__new__(cls, (sense, path, label, option))

    sense, path, label, option = (property(lambda s, i=i: s[i]) for i in range(4))


class Constraint(tuple):
    """``(path, op, value, label, option)``; ``op`` is ``<=`` or ``>=``."""
    __slots__ = ()

    def __new__(cls, path, op, value, label, option):
        return tuple.__new__(cls, (path, op, value, label, option))

    path, op, value, label, option = (property(lambda s, i=i: s[i]) for i in range(5))


class OptFactor(tuple):
    """``(api, prop, spec, option)``: ``spec`` is the study factor mapping, ``prop`` the Capella property
    name (``None`` for an unmapped dotted name)."""
    __slots__ = ()

    def __new__(cls, api, prop, spec, option):
        return tuple.__new__(cls, (api, prop, spec, option))

    api, prop, spec, option = (property(lambda s, i=i: s[i]) for i in range(4))


# ----------------------------------------------------------------------------- responses

#: dotted result path -> Capella result name, for every numeric mapped result
_BY_PATH = {}
for _r in m.RESULTS:
    if _r.kind in ("Float", "Integer"):
        for _s in _r.source:
            if _s:
                _BY_PATH.setdefault(_s, _r.prop)
_NUMERIC = {r.prop: r for r in m.RESULTS if r.kind in ("Float", "Integer") and any(r.source)}


def _catalog_check(path):
    """``None`` if the sim_core metric catalogue knows ``path`` as a number, else why not; ``True`` when
    the catalogue is not importable (Capella's Python: the service checks the path)."""
    import importlib

    try:  # not a static import: Capella's Python (the button) has only the standard library
        metric_info = importlib.import_module("sim_core.metrics.catalog").metric_info
    except ImportError:
        return True
    try:
        info = metric_info(path)
    except KeyError:
        return "unknown response"
    if info.kind not in ("scalar", "count", "fraction", "flag"):
        return "%s is a %s, not one number: name one of its entries (e.g. %s.avg)" % (path, info.kind, path)
    return None


def resolve_response(text):
    """``(path, label)`` for a response given as a Capella result name or a dotted result path; a
    :class:`ValueError` says why it is not one."""
    name = (text or "").strip()
    if not name:
        raise ValueError("empty response")
    if name in _NUMERIC:
        path = next(s for s in _NUMERIC[name].source if s)
        return path, name
    if name in _BY_PATH:
        return name, _BY_PATH[name]
    if "." in name and name.split(".", 1)[0] in ("statistics", "metrics"):
        why = _catalog_check(name)
        if why is None or why is True:
            return name, name
    else:
        why = "unknown response"
    raise ValueError("%s %r: give a result name of SwarmSim.Results (distance_km_avg, coverage_km2, "
                     "negative_margin_fraction, ...) or a dotted path into the run result (statistics.distance_km.avg, "
                     "metrics.coverage.global_fraction, ...)" % (why, name))


_CONSTRAINT = re.compile(r"^\s*([^\s<>=]+)\s*(<=|>=)\s*(\S+)\s*$")


def parse_constraint(text, option="--constraint"):
    """``"PATH <= V"`` / ``"PATH >= V"`` -> :class:`Constraint` (a :class:`ValueError` says why not)."""
    mt = _CONSTRAINT.match(text or "")
    if not mt:
        raise ValueError("expected 'PATH <= VALUE' or 'PATH >= VALUE', e.g. 'metrics.power.negative_margin_fraction "
                         "<= 0.05'")
    path, label = resolve_response(mt.group(1))
    try:
        value = float(mt.group(3))
    except ValueError:
        raise ValueError("the limit %r is not a number" % mt.group(3)) from None
    if not math.isfinite(value):
        raise ValueError("the limit must be finite")
    return Constraint(path, mt.group(2), value, label, "%s %s" % (option, text))


def thresholds_to_constraints(thresholds):
    """``SwarmSim.Thresholds`` (``[(result, 'min'|'max', limit, element)]``) as constraints: min -> ``>=``."""
    out = []
    for target, side, limit, where in thresholds:
        row = m._BY_RESULT[target]
        path = next(s for s in row.source if s)
        out.append(Constraint(path, ">=" if side == "min" else "<=", float(limit), target,
                              "element '%s', group '%s', property '%s_%s'" % (where, m.THRESHOLDS_GROUP, side, target)))
    return out


# ----------------------------------------------------------------------------- factors

def _bounds(api):
    from ._defaults import DEFAULTS

    return DEFAULTS.get(api, {})


def _prop_of(api):
    g = m._BY_API.get(api)
    return g[1].prop if g else None


def parse_factor(text, option_name="--factor"):
    """``NAME=LO:HI[:log][:int]`` or ``NAME=a,b,c`` -> :class:`OptFactor` (:class:`ValueError` on bad text)."""
    name, sep, rest = (text or "").partition("=")
    name, rest = name.strip(), rest.strip()
    if not sep or not name or not rest:
        raise ValueError("expected NAME=LO:HI[:log|:int] or NAME=a,b,c")
    try:
        api = m.resolve_name(name)
    except m.BridgeError as exc:
        raise ValueError(str(exc)) from None
    option = "%s %s" % (option_name, text)
    if ":" in rest:
        parts = [p.strip() for p in rest.split(":")]
        flags = parts[2:]
        bad = [f for f in flags if f not in ("log", "int")]
        if len(parts) < 2 or bad:
            raise ValueError("expected NAME=LO:HI with optional :log and :int, got %r" % rest)
        try:
            lo, hi = float(parts[0]), float(parts[1])
        except ValueError:
            raise ValueError("LO and HI must be numbers, got %r" % rest) from None
        if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
            raise ValueError("needs LO < HI (finite), got %g:%g" % (lo, hi))
        if "log" in flags and lo <= 0:
            raise ValueError("a log scale needs LO > 0")
        spec = {"name": api, "range": [lo, hi]}
        if "log" in flags:
            spec["scale"] = "log"
        if "int" in flags or m.param_type(api) in ("int", "bigint"):
            spec["integer"] = True
        return OptFactor(api, _prop_of(api), spec, option)
    sep_char = "|" if m.param_type(api) in ("points", "triples") else ","
    try:
        levels = [m.parse_value(api, v.strip()) for v in rest.split(sep_char) if v.strip()]
    except m.BridgeError as exc:
        raise ValueError(str(exc).replace("--vary ", "")) from None
    if len(levels) < 2:
        raise ValueError("give at least two levels, or a range LO:HI")
    return OptFactor(api, _prop_of(api), {"name": api, "levels": levels}, option)


def _get(params, api):
    return m._get(params, api)


def default_factors(params):
    """``rover.radius_m`` and ``rover.mass_kg`` from 1/1.5 to 1.5 times the model's value (the service's
    default when the model has none), kept inside each parameter's bounds."""
    out = []
    for api in DEFAULT_FACTORS:
        b = _bounds(api)
        v = _get(params, api)
        v = float(v if isinstance(v, (int, float)) and not isinstance(v, bool) else b.get("default"))
        lo, hi = v / DEFAULT_SPREAD, v * DEFAULT_SPREAD
        if b.get("le") is not None:
            hi = min(hi, float(b["le"]))
        if b.get("ge") is not None:
            lo = max(lo, float(b["ge"]))
        lo, hi = float("%.4g" % lo), float("%.4g" % hi)
        prop = _prop_of(api)
        out.append(OptFactor(api, prop, {"name": api, "range": [lo, hi]},
                             "default factor %s=%g:%g (around the model's %s = %g)" % (prop, lo, hi, prop, v)))
    return out


# ----------------------------------------------------------------------------- options -> spec

def parse_options(maximize=(), minimize=(), constraints=(), factors=(), thresholds=(), params=None,
                  budget_cases=None, budget_rover_steps=None, algorithm=None, use_thresholds=True, names=None):
    """Check every option at once: ``(objectives, constraints, factors)`` or :class:`OptionErrors`.

    ``thresholds``: the model's ``SwarmSim.Thresholds`` (become constraints unless ``use_thresholds`` is
    false); an explicit ``--constraint`` on the same path and side replaces a threshold's. ``names``: how
    messages call the options (the button: its setup group's properties)."""
    n = dict(OPTION_NAMES, **(names or {}))
    errors, objs, cons, facs = [], [], [], []
    for sense, items in (("maximize", maximize), ("minimize", minimize)):
        for text in items or ():
            try:
                path, label = resolve_response(text)
            except ValueError as exc:
                errors.append(("%s %s" % (n[sense], text), str(exc)))
                continue
            objs.append(Objective(sense, path, label, "%s %s" % (n[sense], text)))
    both = "%s/%s" % (n["maximize"], n["minimize"])
    if not objs and not errors:
        errors.append((both, "give 1 to 3 objectives, e.g. %s distance_km_avg" % n["maximize"]))
    elif len(objs) > 3:
        errors.append((both, "at most 3 objectives, got %d" % len(objs)))
    if len({o.path for o in objs}) != len(objs):
        errors.append((both, "an objective is named twice"))
    for text in constraints or ():
        try:
            cons.append(parse_constraint(text, n["constraint"]))
        except ValueError as exc:
            errors.append(("%s %s" % (n["constraint"], text), str(exc)))
    if use_thresholds:
        given = {(c.path, c.op) for c in cons}
        cons = [c for c in thresholds_to_constraints(thresholds) if (c.path, c.op) not in given] + cons
    for text in factors or ():
        try:
            facs.append(parse_factor(text, n["factor"]))
        except ValueError as exc:
            errors.append(("%s %s" % (n["factor"], text), str(exc)))
    if not factors:
        facs = default_factors(params or {})
    if len({f.api for f in facs}) != len(facs):
        errors.append((n["factor"], "a parameter is named twice"))
    for opt, v, lo in (("--budget-cases", budget_cases, 2), ("--budget-rover-steps", budget_rover_steps, 1)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < lo):
            errors.append((opt, "must be an integer >= %d, got %r" % (lo, v)))
    if algorithm is not None and algorithm not in ALGORITHMS:
        errors.append(("--algorithm", "must be one of %s, got %r" % (", ".join(ALGORITHMS), algorithm)))
    if errors:
        raise OptionErrors(errors)
    return objs, cons, facs


def build_spec(params, objectives, constraints, factors, budget_cases=None, budget_rover_steps=None, seed=None,
               algorithm=None, batch=None, reevaluate_rovers=None, name=""):
    """The study spec (``POST /v1/studies`` body / ``run_optimization``'s input) of the optimisation."""
    budget = {"cases": int(budget_cases or DEFAULT_BUDGET_CASES)}
    if budget_rover_steps:
        budget["rover_steps"] = int(budget_rover_steps)
    design = {"type": "optimize", "objectives": [{"path": o.path, "sense": o.sense} for o in objectives],
              "constraints": [{"path": c.path, "op": c.op, "value": c.value} for c in constraints],
              "budget": budget, "algorithm": algorithm or "auto"}
    if batch:
        design["batch"] = int(batch)
    if reevaluate_rovers:
        design["reevaluate_rovers"] = int(reevaluate_rovers)
    seed_ = seed if seed is not None else params.get("seed", 0)
    return {"name": name[:200], "base": params, "factors": [dict(f.spec) for f in factors], "design": design,
            "seed": int(seed_) if isinstance(seed_, int) and not isinstance(seed_, bool) else 0}


_FIELD = re.compile(r"^(?:body\.)?(factors|design\.objectives|design\.constraints)\[(\d+)\](.*)$")


def locate_study_field(field, objectives, constraints, factors, origin):
    """The option (or model property) a study-validation ``field`` points at: ``factors[1].range`` ->
    ``--factor mass_kg=1:2``, ``design.constraints[0]`` -> the threshold or ``--constraint``, ``base.x`` -> the
    model property (:func:`mapping.locate_field`)."""
    f = (field or "").replace("body.", "", 1)
    mt = _FIELD.match(f)
    if mt:
        items = {"factors": factors, "design.objectives": objectives, "design.constraints": constraints}[mt.group(1)]
        i = int(mt.group(2))
        if i < len(items):
            return items[i].option
    if f.startswith("base."):
        return m.locate_field(f[5:], origin)
    if f.startswith("design.budget"):
        return "--budget-cases / --budget-rover-steps (%s)" % f
    if f.startswith("design.algorithm"):
        return "--algorithm"
    if f.startswith("design.reevaluate_rovers"):
        return "--reevaluate-rovers"
    if f == "seed":
        return "--seed"
    return f or "the study"


# ----------------------------------------------------------------------------- result -> model

def _lookup(d, *keys):
    if not isinstance(d, dict):
        return None
    for k in keys:
        if k in d:
            return d[k]
    return None


def _number_pv(name, v):
    if isinstance(v, bool):
        return m.PV(name, "Boolean", v)
    if isinstance(v, int) and abs(v) <= m.INT32_MAX:
        return m.PV(name, "Integer", v)
    if isinstance(v, (int, float)):
        x = m.f32(v)
        return None if x is None else m.PV(name, "Float", x)
    if v is None:
        return None
    return m.PV(name, "String", str(v))


def _fkey(f):
    return f.prop or f.api


def all_failed(opt, table=()):
    """``None`` when some evaluation succeeded, else a line saying why every one failed (the first error,
    from the evaluations or the study's ``table``)."""
    evals = [e for e in opt.get("evaluations") or [] if isinstance(e, dict)]
    if opt.get("recommended") or any(e.get("status", "succeeded") == "succeeded" for e in evals):
        return None
    errs = [e.get("error") for e in list(evals) + [r for r in table or () if isinstance(r, dict)] if e.get("error")]
    err = errs[0] if errs else None
    if isinstance(err, dict):
        err = err.get("detail") or err.get("title")
    return "no evaluation of the study succeeded (%d evaluated)%s" % (len(evals), ": %s" % err if err else "")


def is_feasible(opt):
    """Whether the recommended design meets every constraint (the optimiser recommends the least
    infeasible one when none does)."""
    rec = opt.get("recommended") or None
    if rec is None:
        return False
    f = rec.get("feasible")
    if isinstance(f, bool):
        return f
    if str(rec.get("why") or "").startswith("least infeasible"):
        return False
    feas = opt.get("feasible")
    if isinstance(feas, list) and rec.get("index") is not None:  # the service's result: indices (or records)
        return rec["index"] in [x.get("index") if isinstance(x, dict) else x for x in feas]
    for c in opt.get("constraints") or []:  # last resort: the recommended means against the constraints
        if isinstance(c, dict) and c.get("path") in (rec.get("responses") or {}):
            v = rec["responses"][c["path"]]
            if v is None or (v > c["value"] if c.get("op") == "<=" else v < c["value"]):
                return False
    return True


def recommended_values(opt, factors):
    """``{api: value}`` of the recommended design (``{}`` when there is none)."""
    rec = opt.get("recommended") or {}
    vals = rec.get("factors") or {}
    out = {}
    for f in factors:
        v = _lookup(vals, f.api, f.prop)
        if v is not None:
            out[f.api] = v
    return out


def _responses(objectives, constraints):
    seen, out = set(), []
    for path, label in [(o.path, o.label) for o in objectives] + [(c.path, c.label) for c in constraints]:
        if path not in seen:
            seen.add(path)
            out.append((path, label))
    return out


def dashboard_url(service_url, study_id):
    """The study's page on the service dashboard (``/ui/studies/{id}``)."""
    return "%s/ui/studies/%s" % (service_url.rstrip("/"), study_id)


def optimization_pvs(opt, objectives, constraints, factors, provenance, front_csv_path, applied=False, now=None):
    """The ``SwarmSim.Optimization`` PVs for an optimisation result block ``opt`` (the ``optimization``
    mapping of the study result). ``provenance``: ``study_id``, ``mode`` (service | local), ``service_url``,
    ``code_version``, ``code_commit``; ``front_csv_path`` as recorded in the model."""
    rec = opt.get("recommended") or None
    pvs = []
    feasible = is_feasible(opt)
    status = "RECOMMENDED" if feasible else "NO_FEASIBLE_DESIGN" if rec else "NO_RESULT"
    pvs.append(m.PV("status", "String", status))
    why = (rec or {}).get("why") or ("no evaluation succeeded" if not rec else "")
    if rec and not feasible:
        why = "%s: no evaluated design meets every constraint; this one violates them least" % (why or "least infeasible")
    if why:
        pvs.append(m.PV("why", "String", str(why)))
    if rec is not None:
        pvs.append(m.PV("feasible", "Boolean", bool(feasible)))
    if rec:
        vals = recommended_values(opt, factors)
        for f in factors:
            if f.api in vals:
                pv = _number_pv("recommended.%s" % _fkey(f), vals[f.api])
                if pv is not None:
                    pvs.append(pv)
        resp = rec.get("responses") or {}
        iv = rec.get("intervals") or {}
        for path, label in _responses(objectives, constraints):
            v = _lookup(resp, path, label)
            pv = _number_pv("response.%s" % label, v) if isinstance(v, (int, float)) else None
            if pv is not None:
                pvs.append(pv._replace(kind="Float", value=m.f32(v)) if pv.kind == "Integer" else pv)
            lohi = _lookup(iv, path, label)
            if isinstance(lohi, (list, tuple)) and len(lohi) == 2:
                for side, x in zip(("low", "high"), lohi):
                    if isinstance(x, (int, float)) and not isinstance(x, bool) and m.f32(x) is not None:
                        pvs.append(m.PV("response.%s.%s" % (label, side), "Float", m.f32(x)))
        if rec.get("index") is not None:
            pvs.append(m.PV("recommended_index", "Integer", int(rec["index"])))
    pvs.append(m.PV("objectives", "String", "; ".join("%s %s" % (o.sense, o.label) for o in objectives)))
    pvs.append(m.PV("constraints", "String", "; ".join("%s %s %g" % (c.label, c.op, c.value) for c in constraints)
                    or "none"))
    pvs.append(m.PV("factors", "String", "; ".join(_factor_text(f) for f in factors)))
    budget = opt.get("budget") if isinstance(opt.get("budget"), dict) else {}
    evals = opt.get("evaluations") or []
    n_re = budget.get("reevaluations")
    if not isinstance(n_re, int):
        n_re = sum(1 for e in evals if isinstance(e, dict) and e.get("reevaluation_of") is not None)
    n_search = budget.get("used_cases")
    if not isinstance(n_search, int):
        n_search = len(evals) - n_re
    for name, v in (("algorithm", opt.get("algorithm")), ("seed", opt.get("seed")), ("n_evaluations", n_search),
                    ("n_reevaluations", n_re), ("reevaluate_rovers", budget.get("reevaluate_rovers")),
                    ("n_feasible", len(opt.get("feasible") or [])), ("front_size", len(opt.get("front") or [])),
                    ("budget_cases", budget.get("cases"))):
        pv = _number_pv(name, v)
        if pv is not None:
            if name == "seed" and pv.kind != "Integer":
                pv = m.PV(name, "String", str(v))
            pvs.append(pv)
    if budget.get("rover_steps"):
        pvs.append(m.PV("budget_rover_steps", "String", "%d" % budget["rover_steps"]))
    pvs.append(m.PV("front_csv", "String", front_csv_path))
    pvs.append(m.PV("design_applied", "Boolean", bool(applied and feasible)))
    for key in ("study_id", "mode", "code_version", "code_commit", "service_url"):
        if provenance.get(key):
            pvs.append(m.PV(key, "String", str(provenance[key])))
    if provenance.get("service_url") and provenance.get("study_id") and provenance.get("mode") == "service":
        pvs.append(m.PV("dashboard_url", "String", dashboard_url(provenance["service_url"], provenance["study_id"])))
    ts = provenance.get("timestamp") or (now or datetime.now(timezone.utc)).replace(microsecond=0).isoformat()
    pvs.append(m.PV("timestamp", "String", str(ts)))
    return pvs


def _factor_text(f):
    s = f.spec
    if "range" in s:
        return "%s %g..%g%s%s" % (_fkey(f), s["range"][0], s["range"][1], " log" if s.get("scale") == "log" else "",
                                  " int" if s.get("integer") else "")
    return "%s in {%s}" % (_fkey(f), ", ".join(str(v) for v in s["levels"]))


_DOCS = {
    "status": "[-] RECOMMENDED (a feasible design was found) | NO_FEASIBLE_DESIGN (the least infeasible one is "
              "reported, never applied) | NO_RESULT",
    "why": "[-] why the optimiser recommends this design (best feasible, or the knee of the front)",
    "recommended_index": "[-] evaluation index of the recommended design in the study",
    "objectives": "[-] the objectives: maximize / minimize a result",
    "constraints": "[-] the constraints (from SwarmSim.Thresholds and --constraint)",
    "factors": "[-] the varied parameters and their ranges or levels",
    "algorithm": "[-] the optimiser's sampler",
    "seed": "[-] study seed (common random numbers: every candidate runs with the same seeds)",
    "n_evaluations": "[-] candidate designs evaluated by the search",
    "n_reevaluations": "[-] front candidates re-evaluated with more rovers before they were reported",
    "reevaluate_rovers": "[-] rovers of each re-evaluation",
    "budget_cases": "[-] the search budget in evaluations",
    "budget_rover_steps": "[-] the search budget in rover-steps (large count, as text)",
    "feasible": "[-] true when the recommended design meets every constraint (else it is the least infeasible)",
    "n_feasible": "[-] evaluated designs that meet every constraint",
    "front_size": "[-] designs on the Pareto front (re-evaluated with more rovers)",
    "front_csv": "[-] the Pareto front as CSV, relative to the model's folder",
    "design_applied": "[-] true when the recommended values were also written into SwarmSim.Design (--apply-design)",
    "study_id": "[-] service study id (mode service) or the local study's digest (mode local)",
    "mode": "[-] service (computed by the viewpoint service) | local (in the bridge's process)",
    "code_version": "[-] sim_core package version that computed the study",
    "code_commit": "[-] code commit that computed the study",
    "service_url": "[-] base URL of the service that computed the study",
    "dashboard_url": "[-] the study's page on the service dashboard (Pareto and convergence plots)",
    "timestamp": "[-] when the bridge wrote the optimisation result, ISO 8601 UTC",
}


def describe(name):
    """Description of a ``SwarmSim.Optimization`` PV: unit first, then the meaning."""
    if name in _DOCS:
        return _DOCS[name] + " (written by the Tumbleweed bridge)"
    if name.startswith("recommended."):
        key = name[len("recommended."):]
        api = m.resolve_name(key) if key else key
        row = m._BY_API.get(api, (None, None))[1]
        return "[%s] recommended value of %s (%s)" % (row.unit if row else "as " + api, key, row.doc if row else api)
    if name.startswith("response."):
        key = name[len("response."):]
        side = None
        for s in (".low", ".high"):
            if key.endswith(s):
                key, side = key[:-len(s)], s[1:]
        unit = m.unit_of(key) or "-"
        what = "the recommended design's %s" % key if side is None else \
            "%s end of the interval of the recommended design's %s (re-evaluated with more rovers)" % (side, key)
        return "[%s] %s (written by the Tumbleweed bridge)" % (unit, what)
    return None


def front_csv(opt, objectives, constraints, factors):
    """The Pareto front as CSV text: one row per front point with its factors, responses and intervals;
    ``recommended`` marks the recommendation."""
    rec_index = (opt.get("recommended") or {}).get("index")
    resp = _responses(objectives, constraints)
    cols = ["index", "recommended"] + [_fkey(f) for f in factors]
    for _path, label in resp:
        cols += [label, label + "_low", label + "_high"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for p in opt.get("front") or []:
        fv, rv, iv = p.get("factors") or {}, p.get("responses") or {}, p.get("intervals") or {}
        row = [p.get("index"), p.get("index") is not None and p.get("index") == rec_index]
        row += [_lookup(fv, f.api, f.prop) for f in factors]
        for path, label in resp:
            lohi = _lookup(iv, path, label)
            lohi = lohi if isinstance(lohi, (list, tuple)) and len(lohi) == 2 else (None, None)
            row += [_lookup(rv, path, label), lohi[0], lohi[1]]
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def design_changes(values, factors):
    """``[(group, prop, PV)]`` that ``--apply-design`` writes: each recommended factor value into the group
    that maps it (``SwarmSim.Design`` / ``SwarmSim.Mission``); unmapped dotted names into ``SwarmSim.Design``."""
    out = []
    for f in factors:
        if f.api not in values:
            continue
        v = values[f.api]
        g = m._BY_API.get(f.api)
        group, prop, type_ = (g[0], g[1].prop, g[1].type) if g else (m.DESIGN_GROUP, f.api, None)
        if type_ == "float" and isinstance(v, (int, float)) and not isinstance(v, bool):
            pv = m.PV(prop, "Float", m.f32(v))
        elif type_ in ("int", "bigint") and isinstance(v, (int, float)) and float(v) == int(v):
            pv = m.PV(prop, "Integer", int(v))
        elif isinstance(v, (list, tuple)):
            pv = m.PV(prop, "String", "; ".join(",".join("%g" % c for c in p) for p in v))
        else:
            pv = _number_pv(prop, v)
        if pv is not None:
            out.append((group, prop, pv))
    return out


def setup_options(pvs, label="?"):
    """Options from an element's ``SwarmSim.OptimizationSetup`` group (the button's way to set them;
    the command line overrides): String PVs ``maximize``, ``minimize``, ``constraints``, ``factors``
    (several separated by ``;``), ``algorithm``; Integer PVs ``budget_cases``, ``seed``, ``reevaluate_rovers``;
    Boolean ``use_thresholds`` and ``apply_design``."""
    out = {}
    for pv in pvs or ():
        if pv.name in ("maximize", "minimize", "constraints", "factors") and isinstance(pv.value, str):
            out[pv.name] = [s.strip() for s in pv.value.split(";") if s.strip()]
        elif pv.name in ("budget_cases", "seed", "reevaluate_rovers", "budget_rover_steps") and pv.kind == "Integer":
            out[pv.name] = pv.value
        elif pv.name == "algorithm" and isinstance(pv.value, str):
            out[pv.name] = pv.value.strip()
        elif pv.name in ("use_thresholds", "apply_design") and pv.kind == "Boolean":
            out[pv.name] = pv.value
        else:
            raise m.ModelError(label, pv.name, "unknown property of %s (known: maximize, minimize, constraints, "
                               "factors, algorithm, budget_cases, budget_rover_steps, seed, reevaluate_rovers, "
                               "use_thresholds, apply_design)" % SETUP_GROUP, SETUP_GROUP)
    return out
