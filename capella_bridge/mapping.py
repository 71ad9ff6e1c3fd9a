"""The Capella property-value <-> service API mapping (standard library only).

Capella side: property values (PVs) in named property-value groups.

* ``SwarmSim.Design``     on the rover PhysicalComponent: the rover design (:data:`DESIGN`).
* ``SwarmSim.Mission``    on a mission-level element: swarm and run set-up (:data:`MISSION`).
* ``SwarmSim.Thresholds`` on the mission element and/or the rover: ``min_<result>`` / ``max_<result>``
  limits on any numeric result of :data:`RESULTS`; they decide ``status`` and ``pass``.
* ``SwarmSim.Results``    on the rover: what the bridge writes back (:data:`RESULTS`).

A PV whose name contains a dot (``metrics.power.panel_area_m2``) is passed through verbatim as that
API parameter, so any parameter of the service can be set before it has a row here.

This module is pure: it works on :class:`PV` records (name, kind, value) that the two model
adapters (capellambse headless, Python4Capella in Capella) read from and write to the model. Bounds
are *not* duplicated here: the service validates ranges and its errors are translated back to
element + property by :func:`locate_field`. Types and presence are checked here, before anything is
sent, so a bad model is reported with the element and property name.

Capella ``FloatPropertyValue`` is an EMF ``EFloat`` and ``IntegerPropertyValue`` an ``EInt`` (32 bit):
floats are written rounded to 7 significant digits, identifiers and large counts as strings.

Adding a parameter = adding one :class:`Param` line to :data:`DESIGN` or :data:`MISSION`; adding a result
= one :class:`Result` line to :data:`RESULTS`. ``tests/test_capella_mapping.py`` checks every row against
``sim_core.params.parameter_schema()`` (name, type, unit) and that the README table is current.
"""

from __future__ import annotations

import math
from collections import namedtuple
from datetime import datetime, timezone

__all__ = [
    "DESIGN_GROUP", "MISSION_GROUP", "THRESHOLDS_GROUP", "RESULTS_GROUP",
    "PV", "Param", "Result", "DESIGN", "MISSION", "RESULTS",
    "BridgeError", "ModelError", "ModelErrors", "ElementPVs",
    "read_pv", "merge_groups", "read_inputs", "build_request", "apply_overrides", "results_to_pvs", "locate_field",
    "budget", "describe", "dashboard_url", "is_result_name", "init_pvs",
    "f32", "markdown_tables",
]

DESIGN_GROUP = "SwarmSim.Design"
MISSION_GROUP = "SwarmSim.Mission"
THRESHOLDS_GROUP = "SwarmSim.Thresholds"
RESULTS_GROUP = "SwarmSim.Results"

#: One property value as read from / written to the model. ``kind`` is one of
#: ``Float``, ``Integer``, ``String``, ``Boolean``, ``Enumeration`` (the Capella class without
#: ``PropertyValue``); ``value`` is the Python value (an enumeration's literal name); ``source`` is
#: ``None`` for a PV of the element's own group, else where an applied group comes from (messages only).
#: Build it with :func:`read_pv` so both model adapters normalise (round) values the same way.
PV = namedtuple("PV", "name kind value source", defaults=(None,))

#: A mapped input parameter. ``type``: ``float`` | ``int`` | ``str`` | ``bool`` | ``points``
#: (a string ``"lat,lon; lat,lon"``) | ``triples`` (``"lat,lon,radius_km; ..."``) | ``bigint`` (an integer that may exceed 32 bits: Integer or a
#: decimal String PV). ``required``: the bridge refuses to run when it is missing.
Param = namedtuple("Param", "prop type unit api required doc")

#: A result written to ``SwarmSim.Results``. ``kind`` is the PV kind; ``source`` a tuple of dotted paths
#: into the result JSON (first present one wins); absent optional results are not written (and a
#: stale value from an earlier run is removed).
Result = namedtuple("Result", "prop kind unit source doc")


def _p(prop, type_, unit, api, required=False, doc=""):
    return Param(prop, type_, unit, api, required, doc)


# ----------------------------------------------------------------------------- the tables
# Units are those of sim_core.params.parameter_schema() ("-" = dimensionless); the test suite checks it.

DESIGN = (
    _p("mass_kg", "float", "kg", "rover.mass_kg", True, "total rover mass m"),
    _p("radius_m", "float", "m", "rover.radius_m", True, "active aerodynamic radius r (A = pi r^2)"),
    _p("drag_coefficient", "float", "-", "rover.drag_coefficient", True, "aerodynamic drag coefficient c_D"),
    _p("rolling_friction", "float", "-", "rover.rolling_friction", True, "rolling-friction coefficient mu"),
    # subsystems (metrics.*): power, telemetry, communication, instrument footprint
    _p("panel_area_m2", "float", "m^2", "metrics.power.panel_area_m2", False, "total solar-cell area"),
    _p("cell_efficiency", "float", "-", "metrics.power.cell_efficiency", False, "cell conversion efficiency"),
    _p("power_loss_factor", "float", "-", "metrics.power.loss_factor", False,
       "other losses (temperature, wiring, MPPT) as a factor"),
    _p("dust_degradation_per_sol", "float", "1/sol", "metrics.power.dust_degradation_per_sol", False,
       "fractional output loss per sol"),
    _p("panel_orientation", "str", "-", "metrics.power.orientation", False, "sphere | tumbling_flat | horizontal"),
    _p("load_day_W", "float", "W", "metrics.power.load_day_w", False, "electrical load while the sun is up"),
    _p("load_night_W", "float", "W", "metrics.power.load_night_w", False, "electrical load while the sun is down"),
    _p("data_rate_bits_per_hour", "float", "bit/h", "metrics.telemetry.data_rate_bits_per_hour", False,
       "housekeeping + science data generated per hour alive"),
    _p("data_per_km_bits", "float", "bit/km", "metrics.telemetry.data_per_km_bits", False,
       "data generated per km travelled"),
    _p("storage_capacity_bits", "float", "bit", "metrics.telemetry.storage_capacity_bits", False,
       "on-board storage; 0 = unlimited"),
    _p("relay_link_rate_bits_per_s", "float", "bit/s", "metrics.telemetry.relay_rate_bits_per_s", False,
       "direct rover-relay link rate while in range"),
    _p("relay_link_range_km", "float", "km", "metrics.telemetry.relay_range_km", False,
       "range of the direct rover-relay link"),
    _p("comm_range_km", "float", "km", "metrics.network.comm_range_km", False,
       "rover-rover and rover-relay communication range (network metrics)"),
    _p("footprint_radius_km", "float", "km", "metrics.coverage.footprint_radius_km", False,
       "radius of the ground footprint seen from the path (coverage)"),
)

MISSION = (
    _p("n_rovers", "int", "-", "mission.n_rovers", True, "number of rovers in the swarm"),
    _p("duration_sols", "float", "sol", "mission.duration_sols", False,
       "simulated span; absent = until the last lifetime ends"),
    _p("lifetime_model", "str", "-", "mission.lifetime.model", False, "fixed | exponential | weibull"),
    _p("lifetime_mean_sols", "float", "sol", "mission.lifetime.mean_sols", False, "fixed or mean mobile lifetime"),
    _p("lifetime_weibull_shape", "float", "-", "mission.lifetime.weibull_shape", False, "Weibull shape k"),
    _p("spawn_model", "str", "-", "mission.spawn.model", False, "uniform | points | landing_site"),
    _p("spawn_points", "points", "deg", "mission.spawn.points", False,
       "spawn points as text 'lat,lon; lat,lon' (model points)"),
    _p("landing_lat_deg", "float", "deg", "mission.spawn.lat_deg", False, "landing-site latitude (north positive)"),
    _p("landing_lon_deg", "float", "deg", "mission.spawn.lon_deg", False, "landing-site east longitude"),
    _p("landing_semi_major_km", "float", "km", "mission.spawn.semi_major_km", False,
       "1-sigma semi-major axis of the landing ellipse"),
    _p("landing_semi_minor_km", "float", "km", "mission.spawn.semi_minor_km", False,
       "1-sigma semi-minor axis of the landing ellipse"),
    _p("landing_azimuth_deg", "float", "deg", "mission.spawn.azimuth_deg", False,
       "azimuth of the major axis, clockwise from north"),
    _p("start_ls_deg", "float", "deg", "mission.start.ls_deg", False, "areocentric solar longitude Ls at start"),
    _p("start_mars_year", "int", "-", "mission.start.mars_year", False, "Mars year of the start"),
    _p("start_utc", "str", "-", "mission.start.utc", False, "start instant, ISO 8601 UTC (overrides Ls)"),
    _p("environment_kind", "str", "-", "environment.kind", False, "mars | uniform"),
    _p("terrain", "str", "-", "environment.terrain", False, "builtin or a MEGDR / mola32.nc path on the server"),
    _p("climate", "str", "-", "environment.climate", False, "reference | reference-dust-storm | mcd"),
    _p("mcd_scenario", "str", "-", "environment.mcd_scenario", False, "MCD scenario (climate mcd)"),
    _p("wind_east_ms", "float", "m/s", "environment.uniform.wind_east_ms", False, "uniform wind, east (kind uniform)"),
    _p("wind_north_ms", "float", "m/s", "environment.uniform.wind_north_ms", False,
       "uniform wind, north (kind uniform)"),
    _p("density_kgm3", "float", "kg/m^3", "environment.uniform.density_kgm3", False,
       "uniform air density (kind uniform)"),
    _p("integrator", "str", "-", "numerics.integrator", False, "semi_implicit | euler"),
    _p("dt_s", "float", "s", "numerics.dt_s", False, "time step"),
    _p("output_interval_s", "float", "s", "numerics.output_interval_s", False, "spacing of stored trajectory points"),
    _p("metrics_enabled", "bool", "-", "metrics.enabled", False, "compute mission metrics after the run"),
    _p("targets", "triples", "deg, deg, km", "metrics.reachability.targets", False,
       "target sites as text 'lat,lon,radius_km; ...'"),
    _p("relays", "points", "deg", "metrics.network.relays", False, "fixed relay / lander nodes as text 'lat,lon; ...'"),
    _p("orbiter_passes_per_sol", "int", "1/sol", "metrics.telemetry.orbiter_passes_per_sol", False,
       "orbiter relay passes per sol"),
    _p("bits_per_pass", "float", "bit", "metrics.telemetry.bits_per_pass", False, "data volume returned per pass"),
    _p("first_pass_ltst_h", "float", "h", "metrics.telemetry.first_pass_ltst_h", False,
       "local true solar time of the first pass of a sol"),
    _p("coverage_region", "str", "-", "metrics.coverage.region", False, "global | band | box"),
    _p("coverage_lat_min_deg", "float", "deg", "metrics.coverage.lat_min_deg", False, "region southern bound"),
    _p("coverage_lat_max_deg", "float", "deg", "metrics.coverage.lat_max_deg", False, "region northern bound"),
    _p("coverage_lon_min_deg", "float", "deg", "metrics.coverage.lon_min_deg", False, "region western bound (east lon)"),
    _p("coverage_lon_max_deg", "float", "deg", "metrics.coverage.lon_max_deg", False, "region eastern bound (east lon)"),
    _p("coverage_nside", "int", "-", "metrics.coverage.nside", False, "HEALPix N_side (power of two)"),
    _p("dust_tau_source", "str", "-", "metrics.power.tau_source", False, "climate | fixed"),
    _p("dust_tau_fixed", "float", "-", "metrics.power.tau_fixed", False, "dust optical depth when fixed"),
    _p("albedo", "float", "-", "metrics.power.albedo", False, "surface albedo"),
    _p("seed", "bigint", "-", "seed", False, "root random seed (a decimal String PV when > 2^31 - 1)"),
)


def _r(prop, kind, unit, source, doc):
    return Result(prop, kind, unit, tuple(source.split("|")), doc)


_S = "statistics."
RESULTS = (
    _r("run_id", "String", "-", "id", "service run id"),
    _r("timestamp", "String", "-", "provenance.finished_at|finished_at|provenance.created_at",
       "run finish time, ISO 8601 UTC (else the time the bridge wrote the results)"),
    _r("status", "String", "-", "", "MET | MARGINAL | VIOLATED | NO_THRESHOLDS: the worst budget status against "
       "SwarmSim.Thresholds (like the green / orange / red of Capella's mass budget)"),
    _r("pass", "Boolean", "-", "", "true when no threshold is violated (marginal ones pass)"),
    _r("summary", "String", "-", "", "one line: how many thresholds are met, and each one that is not"),
    _r("n_rovers", "Integer", "-", _S + "distance_km.n", "rovers simulated (sample size)"),
    _r("distance_km_avg", "Float", "km", _S + "distance_km.avg", "mean path length per rover"),
    _r("distance_km_ci95_low", "Float", "km", _S + "distance_km.ci95_low", "95 % CI of the mean, low"),
    _r("distance_km_ci95_high", "Float", "km", _S + "distance_km.ci95_high", "95 % CI of the mean, high"),
    _r("distance_km_min", "Float", "km", _S + "distance_km.min", "shortest path of a rover"),
    _r("distance_km_max", "Float", "km", _S + "distance_km.max", "longest path of a rover"),
    _r("total_distance_km", "Float", "km", _S + "total_distance_km", "swarm total path length"),
    _r("lifetime_sols_avg", "Float", "sol", _S + "lifetime_sols.avg", "mean mobile lifetime"),
    _r("lifetime_sols_min", "Float", "sol", _S + "lifetime_sols.min", "shortest mobile lifetime"),
    _r("mean_speed_elapsed_ms_avg", "Float", "m/s", _S + "mean_speed_elapsed_ms.avg",
       "distance / lifetime, swarm mean"),
    _r("mean_speed_moving_ms_avg", "Float", "m/s", _S + "mean_speed_moving_ms.avg",
       "distance / moving time, swarm mean"),
    _r("max_speed_ms_max", "Float", "m/s", _S + "max_speed_ms.max", "highest instantaneous speed"),
    _r("fraction_moved", "Float", "-", _S + "fraction_of_rovers_that_moved", "fraction of rovers that moved"),
    _r("rover_steps", "String", "-", _S + "rover_steps", "integration steps (large count, as text)"),
    # mission metrics (issue 4); written when the service returns them
    _r("coverage_km2", "Float", "km^2", "metrics.coverage.union_area_km2", "swarm union coverage area"),
    _r("coverage_global_fraction", "Float", "-", "metrics.coverage.global_fraction",
       "union coverage, fraction of Mars"),
    _r("coverage_region_fraction", "Float", "-", "metrics.coverage.region.fraction",
       "union coverage, fraction of the coverage region"),
    _r("coverage_overlap", "Float", "-", "metrics.coverage.overlap", "sum of per-rover coverage / union"),
    _r("reach_target1_fraction", "Float", "-", "metrics.reachability.targets.0.fraction",
       "fraction of rovers reaching the first target"),
    _r("reach_target1_arrival_median_sols", "Float", "sol", "metrics.reachability.targets.0.first_arrival_sols.median",
       "median first-arrival time at the first target"),
    _r("network_fraction_in_range_avg", "Float", "-", "metrics.network.per_rover_fraction_in_range.avg",
       "mean fraction of time a rover is within range of another node"),
    _r("power_margin_Wh_per_sol_avg", "Float", "Wh", "metrics.power.margin_wh_per_sol.avg",
       "energy margin per rover-sol against the load profile, mean"),
    _r("power_margin_Wh_per_sol_min", "Float", "Wh", "metrics.power.margin_wh_per_sol.min",
       "energy margin per rover-sol, worst"),
    _r("negative_margin_fraction", "Float", "-", "metrics.power.negative_margin_fraction",
       "fraction of rover-sols with negative power margin"),
    _r("battery_needed_Wh_max", "Float", "Wh", "metrics.power.battery_needed_wh_per_night.max",
       "battery capacity needed to survive the worst night"),
    _r("battery_needed_Wh_p95", "Float", "Wh", "metrics.power.battery_needed_wh_per_night.p95",
       "battery capacity covering 95 % of the rover-nights"),
    _r("data_backlog_bits_max", "Float", "bit", "metrics.telemetry.per_rover_summary.backlog_end_bits.max",
       "data left on board at end of life, worst rover"),
    _r("data_backlog_bits_avg", "Float", "bit", "metrics.telemetry.per_rover_summary.backlog_end_bits.avg",
       "data left on board at end of life, mean"),
    _r("storage_high_water_bits_max", "Float", "bit", "metrics.telemetry.per_rover_summary.high_water_bits.max",
       "storage high-water mark, worst rover"),
    _r("data_returned_fraction", "Float", "-", "metrics.telemetry.fraction_returned",
       "fraction of the generated data returned"),
    _r("code_version", "String", "-", "provenance.sim_core_version|provenance.code_version",
       "sim_core package version that produced the run"),
    _r("code_commit", "String", "-", "provenance.code_commit|provenance.commit",
       "code commit the service's workers ran (git hash, or the image's TUMBLEWEED_COMMIT)"),
    _r("service_url", "String", "-", "", "base URL of the service that computed the run"),
    _r("dashboard_url", "String", "-", "", "the run's page on the service dashboard (maps, plots, provenance)"),
)

#: Written by the bridge itself (not read from the result JSON).
_DERIVED = ("status", "pass", "summary", "service_url", "dashboard_url")
#: Per-threshold budget PVs in SwarmSim.Results: ``status.<min|max>_<result>`` (met | marginal |
#: violated | not computed) and ``margin_pct.<min|max>_<result>`` [%].
BUDGET_STATUS, BUDGET_MARGIN = "status.", "margin_pct."
#: A threshold met with less than this margin is MARGINAL [%] (Capella's mass budget: orange at the max).
MARGINAL_PCT = 10.0
_KINDS = ("Float", "Integer", "String", "Boolean", "Enumeration")
INT32_MAX = 2**31 - 1
FLOAT32_MAX = 3.4028234e38


# ----------------------------------------------------------------------------- errors

class BridgeError(Exception):
    """Anything that stops a bridge run; ``str()`` is the message for the engineer."""


class ModelError(BridgeError):
    """A problem in the Capella model: names the element, the group and the property.

    ``source``: where an applied group comes from (``"applied from 'Shared designs'"``), if it is one."""

    def __init__(self, element, prop, message, group=None, source=None):
        self.element, self.prop, self.group, self.message, self.source = element, prop, group, message, source
        where = "element '%s'" % element
        if group:
            where += ", group '%s'" % group
            if source:
                where += " (%s)" % source
        if prop:
            where += ", property '%s'" % prop
        super().__init__("%s: %s" % (where, message))


class ModelErrors(ModelError):
    """Several model problems found in one pass (``errors``: the :class:`ModelError` list), so the
    engineer fixes them all at once instead of one per run."""

    def __init__(self, errors):
        self.errors = list(errors)
        first = self.errors[0]
        self.element, self.prop, self.group, self.source = first.element, first.prop, first.group, first.source
        self.message = "%d problems in the model" % len(self.errors)
        BridgeError.__init__(self, "%d problems in the model:\n%s" % (
            len(self.errors), "\n".join("  - %s" % e for e in self.errors)))


def raise_all(errors):
    """Raise the one :class:`ModelError` or a :class:`ModelErrors` of several; nothing when empty."""
    flat = []
    for e in errors:
        flat.extend(e.errors if isinstance(e, ModelErrors) else [e])
    if len(flat) == 1:
        raise flat[0]
    if flat:
        raise ModelErrors(flat)


#: The PVs the bridge reads from one element: ``label`` (for messages) and ``groups``
#: (group name -> list of :class:`PV`); a group absent from the element is absent from the dict.
#: Build it with :func:`merge_groups` (owned and applied groups, one precedence for both paths).
ElementPVs = namedtuple("ElementPVs", "label groups")


# ----------------------------------------------------------------------------- numbers

def f32(x):
    """A float as Capella can store it: 7 significant digits, clamped to the float32 range.
    Returns ``None`` for NaN/inf (not written)."""
    x = float(x)
    if not math.isfinite(x):
        return None
    x = float("%.7g" % x)
    return max(-FLOAT32_MAX, min(FLOAT32_MAX, x))


# ----------------------------------------------------------------------------- reading the model (both paths)

def read_pv(name, kind, value, source=None):
    """The :class:`PV` for a value read from the model, normalised the same way in both paths.

    A ``FloatPropertyValue`` is an ``EFloat``: Capella hands 1.3 to Python4Capella as the float32
    1.2999999523 while capellambse reads the text "1.3"; both are rounded to 7 significant digits
    here, so the button and the headless path send identical parameters. NaN/inf are kept (the
    checks reject them with the property's name)."""
    if value is None:
        return PV(name, kind, None, source)
    if kind == "Float" and isinstance(value, (int, float)) and not isinstance(value, bool):
        value = float(value)
        if math.isfinite(value):
            value = float("%.7g" % value)
    elif kind == "Integer" and isinstance(value, (int, float)) and not isinstance(value, bool) and float(value) == int(value):
        value = int(value)
    elif kind == "Boolean" and isinstance(value, (bool, int)):
        value = bool(value)
    elif kind in ("String", "Enumeration"):
        value = str(value)
    return PV(name, kind, value, source)


def merge_groups(label, owned, applied=()):
    """:class:`ElementPVs` from an element's groups, with ONE precedence for both paths.

    ``owned``: ``[(group_name, [PV])]`` of the groups the element contains; ``applied``:
    ``[(group_name, [PV], source)]`` of groups it applies from elsewhere (a PVMT property-value package;
    ``source`` says where, for messages). Only ``SwarmSim.*`` groups are kept. For each property the
    element's own group wins over an applied group of the same name; two owned groups of one name, or
    two applied groups setting the same property, are errors (ambiguous)."""
    errors, groups, seen_owned = [], {}, set()
    for name, pvs, source in applied:
        if not (name or "").startswith("SwarmSim."):
            continue
        merged = groups.setdefault(name, {})
        for pv in pvs:
            pv = pv._replace(source=source)
            if pv.name in merged and merged[pv.name].source != source:
                errors.append(ModelError(label, pv.name, "set by two applied groups (%s and %s)"
                                         % (merged[pv.name].source, source), name))
            merged[pv.name] = pv
    for name, pvs in owned:
        if not (name or "").startswith("SwarmSim."):
            continue
        if name in seen_owned:
            errors.append(ModelError(label, None, "has two property-value groups named '%s'" % name))
            continue
        seen_owned.add(name)
        merged = groups.setdefault(name, {})
        own = {}
        for pv in pvs:
            if pv.name in own:
                errors.append(ModelError(label, pv.name, "appears twice", name))
            own[pv.name] = pv
        merged.update(own)  # the element's own values override the applied ones
    raise_all(errors)
    return ElementPVs(label, {name: list(pvs.values()) for name, pvs in groups.items()})


# ----------------------------------------------------------------------------- request

_BY_PROP = {DESIGN_GROUP: {p.prop: p for p in DESIGN}, MISSION_GROUP: {p.prop: p for p in MISSION}}
_BY_API = {p.api: (g, p) for g, rows in _BY_PROP.items() for p in rows.values()}


def _set(tree, dotted, value):
    keys = dotted.split(".")
    for k in keys[:-1]:
        nxt = tree.setdefault(k, {})
        if not isinstance(nxt, dict):
            raise BridgeError("parameter %s conflicts with %s" % (dotted, k))
        tree = nxt
    tree[keys[-1]] = value


def _get(tree, dotted):
    for k in dotted.split("."):
        if isinstance(tree, list) and k.isdigit():
            if int(k) >= len(tree):
                return None
            tree = tree[int(k)]
        elif isinstance(tree, dict) and k in tree:
            tree = tree[k]
        else:
            return None
    return tree


def convert(pv, type_, element, group):
    """Check one PV against its parameter type; return the JSON value or raise :class:`ModelError`."""
    kind, v = pv.kind, pv.value

    def bad(expected):
        return ModelError(element, pv.name, "expected %s, got %sPropertyValue %r" % (expected, kind, v), group)

    if type_ == "float":
        if kind not in ("Float", "Integer") or isinstance(v, bool) or not isinstance(v, (int, float)):
            raise bad("a FloatPropertyValue (number)")
        if not math.isfinite(float(v)):
            raise ModelError(element, pv.name, "must be a finite number, got %r" % v, group)
        return float(v)
    if type_ in ("int", "bigint"):
        if kind == "Integer" and isinstance(v, int) and not isinstance(v, bool):
            return int(v)
        if type_ == "bigint" and kind == "String" and isinstance(v, str) and v.strip().isdigit():
            return int(v.strip())
        raise bad("an IntegerPropertyValue" + (" (or a decimal StringPropertyValue)" if type_ == "bigint" else ""))
    if type_ == "str":
        if kind not in ("String", "Enumeration") or not isinstance(v, str):
            raise bad("a StringPropertyValue or EnumerationPropertyValue")
        if not v.strip():
            raise ModelError(element, pv.name, "is empty", group)
        return v.strip()
    if type_ == "bool":
        if kind != "Boolean" or not isinstance(v, bool):
            raise bad("a BooleanPropertyValue")
        return v
    if type_ in ("points", "triples"):
        n, fmt = (2, "'lat,lon; lat,lon'") if type_ == "points" else (3, "'lat,lon,radius_km; lat,lon,radius_km'")
        if kind != "String" or not isinstance(v, str):
            raise bad("a StringPropertyValue " + fmt)
        try:
            pts = [[float(c) for c in item.split(",")] for item in v.split(";") if item.strip()]
        except ValueError:
            pts = None
        if not pts or any(len(p) != n or not all(math.isfinite(c) for c in p) for p in pts):
            raise ModelError(element, pv.name, "expected %s, got %r" % (fmt, v), group)
        return pts
    if type_ == "raw":  # dotted pass-through: the PV's own type decides
        if kind == "Float":
            return convert(pv, "float", element, group)
        if kind == "Integer":
            return convert(pv, "int", element, group)
        if kind == "Boolean":
            return convert(pv, "bool", element, group)
        return convert(pv, "str", element, group)
    raise AssertionError(type_)


def _group_pvs(elem, group, required, errors):
    pvs = elem.groups.get(group)
    if pvs is None:
        if required:
            errors.append(ModelError(elem.label, None, "has no property-value group '%s' (required properties: %s; "
                                     "`tumbleweed capella init` creates it with the defaults)"
                                     % (group, ", ".join(p.prop for p in _BY_PROP[group].values() if p.required))))
        return []
    seen, out = set(), []
    for pv in pvs:
        if pv.kind not in _KINDS:
            errors.append(ModelError(elem.label, pv.name, "unsupported property-value kind %r" % pv.kind, group,
                                     pv.source))
        elif pv.name in seen:
            errors.append(ModelError(elem.label, pv.name, "appears twice", group, pv.source))
        else:
            seen.add(pv.name)
            out.append(pv)
    return out


def build_request(rover, mission):
    """Parameters for ``POST /v1/runs`` from the rover's and mission element's PVs.

    ``rover`` and ``mission`` are :class:`ElementPVs` (``mission`` may be the same element).
    Returns ``(params, origin)``: the nested parameter dict and ``{api_name: (element, group, prop)}``
    for translating the service's validation errors back to the model. Every problem found is reported
    at once: a :class:`ModelError` for one, a :class:`ModelErrors` for several."""
    params, origin, errors = {}, {}, []
    for elem, group in ((rover, DESIGN_GROUP), (mission, MISSION_GROUP)):
        rows = _BY_PROP[group]
        pvs = _group_pvs(elem, group, True, errors)
        if group not in elem.groups:
            continue
        present = {pv.name for pv in pvs}
        for prop, row in rows.items():
            if row.required and prop not in present:
                errors.append(ModelError(elem.label, prop, "missing (%s, unit %s: %s)" % (row.type, row.unit, row.doc),
                                         group))
        for pv in pvs:
            try:
                if "." in pv.name:
                    api, value = pv.name, convert(pv, "raw", elem.label, group)
                elif pv.name in rows:
                    row = rows[pv.name]
                    api, value = row.api, convert(pv, row.type, elem.label, group)
                else:
                    hint = ""
                    for other, orows in _BY_PROP.items():
                        if other != group and pv.name in orows:
                            hint = " (it belongs in group '%s')" % other
                    raise ModelError(elem.label, pv.name, "unknown property%s; known: %s, or a dotted API name"
                                     % (hint, ", ".join(rows)), group)
                if api in origin:
                    raise ModelError(elem.label, pv.name, "sets %s, already set by %s" % (api, origin[api][2]), group)
                _set(params, api, value)
            except ModelError as exc:
                if pv.source and not exc.source:
                    exc = ModelError(exc.element, exc.prop, exc.message, exc.group, pv.source)
                errors.append(exc)
                continue
            except BridgeError as exc:
                errors.append(ModelError(elem.label, pv.name, str(exc), group, pv.source))
                continue
            origin[api] = (elem.label, group, pv.name)
    raise_all(errors)
    return params, origin


def read_inputs(rover, mission):
    """Everything a run needs from the two :class:`ElementPVs`, checked in ONE pass (both paths call
    this): ``(params, origin, thresholds)``. Raises :class:`ModelError` / :class:`ModelErrors` listing
    every missing or invalid property, request and thresholds together."""
    errors = []
    params = origin = thresholds = None
    try:
        params, origin = build_request(rover, mission)
    except ModelError as exc:
        errors.append(exc)
    try:
        thresholds = read_thresholds([mission, rover] if mission is not rover else [rover])
    except ModelError as exc:
        errors.append(exc)
    raise_all(errors)
    return params, origin, thresholds


def apply_overrides(params, overrides):
    """Copy of ``params`` with ``{api_or_prop_name: value}`` applied (sweep variants)."""
    import copy

    out = copy.deepcopy(params)
    for key, value in overrides.items():
        api = resolve_name(key)
        _set(out, api, value)
    return out


def resolve_name(key):
    """API dotted name for a Capella property name or an API name."""
    if key in _BY_API or "." in key:
        return key
    for rows in _BY_PROP.values():
        if key in rows:
            return rows[key].api
    raise BridgeError("unknown parameter %r (a property of %s/%s or a dotted API name)"
                      % (key, DESIGN_GROUP, MISSION_GROUP))


def param_type(key):
    """The mapping type of a property or API name (``None`` for an unmapped dotted name)."""
    row = _BY_API.get(resolve_name(key), (None, None))[1]
    return row.type if row else None


def parse_value(key, text):
    """A sweep value given on the command line, typed by the parameter's row."""
    api = resolve_name(key)
    row = _BY_API.get(api, (None, None))[1]
    type_ = row.type if row else None
    try:
        if type_ == "float":
            return float(text)
        if type_ in ("int", "bigint"):
            return int(text)
        if type_ == "bool":
            if text.lower() not in ("true", "false"):
                raise ValueError(text)
            return text.lower() == "true"
        if type_ in ("str", "points", "triples"):
            return convert(PV(key, "String", text), type_, "command line", None)
        for conv in (int, float):  # unmapped dotted name: best guess
            try:
                return conv(text)
            except ValueError:
                pass
        return text
    except ValueError:
        raise BridgeError("--vary %s: %r is not a valid %s" % (key, text, type_)) from None


def locate_field(field, origin):
    """'element X, group G, property P' for a service error ``field`` (dotted API name), or the field.
    An origin entry ``(None, "--vary", "radius_m=3")`` points at the command line instead."""
    f = (field or "").replace("body.", "", 1)
    if "[" in f:  # list entries (targets[1].radius_km) belong to the list's property
        import re

        f = re.sub(r"\[\d+\]", "", f)
    while f:
        if f in origin:
            e, g, p = origin[f]
            if e is None:
                return "%s %s (command line, not the model)" % (g, p)
            return "element '%s', group '%s', property '%s'" % (e, g, p)
        if "." not in f:
            break
        f = f.rsplit(".", 1)[0]
    if field in _BY_API:
        g, row = _BY_API[field]
        return "parameter %s (property '%s' of group '%s', not set in the model)" % (field, row.prop, g)
    return "parameter %s" % field


# ----------------------------------------------------------------------------- thresholds and results

_NUMERIC_RESULTS = {r.prop: r for r in RESULTS if r.kind in ("Float", "Integer")}
_RESULT_NAMES = {r.prop for r in RESULTS}
_BY_RESULT = {r.prop: r for r in RESULTS}


def read_thresholds(elements):
    """``[(result_prop, 'min'|'max', limit, where)]`` from the ``SwarmSim.Thresholds`` groups of the
    given :class:`ElementPVs` (later elements override earlier ones). Raises :class:`ModelError` /
    :class:`ModelErrors` naming every bad threshold."""
    found, errors = {}, []
    for elem in elements:
        for pv in elem.groups.get(THRESHOLDS_GROUP, []):
            side, _, target = pv.name.partition("_")
            try:
                if side not in ("min", "max") or target not in _NUMERIC_RESULTS:
                    raise ModelError(elem.label, pv.name, "threshold names are min_<result> or max_<result>; "
                                     "numeric results: %s" % ", ".join(_NUMERIC_RESULTS), THRESHOLDS_GROUP, pv.source)
                limit = convert(pv, "float", elem.label, THRESHOLDS_GROUP)
            except ModelError as exc:
                errors.append(exc)
                continue
            found[(target, side)] = (target, side, limit, elem.label)
    raise_all(errors)
    return list(found.values())


def _value_of(result, row):
    for path in row.source:
        if path:
            v = _get(result, path)
            if v is not None:
                return v
    return None


def budget(value, side, limit):
    """``(status, margin_pct)`` of one result against one threshold, like Capella's mass budget
    (green below the max, orange at it, red above): ``violated`` when it fails, ``marginal`` when it
    holds by less than :data:`MARGINAL_PCT` of the limit, else ``met``; ``not computed`` when the run
    has no such value. ``margin_pct`` [%] is positive when the threshold holds (``None`` when the limit
    is 0 or the value is missing)."""
    if value is None:
        return "not computed", None
    slack = (value - limit) if side == "min" else (limit - value)
    margin = f32(100.0 * slack / abs(limit)) if limit != 0 else None
    if slack < 0:
        return "violated", margin
    if (margin is not None and margin < MARGINAL_PCT) or slack == 0:
        return "marginal", margin
    return "met", margin


def is_result_name(name):
    """True for a PV the bridge writes in a results group (a stale one is removed on the next run)."""
    return name in _RESULT_NAMES or name.startswith(BUDGET_STATUS) or name.startswith(BUDGET_MARGIN)


def results_to_pvs(result, thresholds=(), now=None, service_url=None):
    """The ``SwarmSim.Results`` PVs for a finished run.

    ``result`` is the ``GET /v1/runs/{id}/result`` JSON; ``service_url`` the service's base URL (for
    ``service_url`` and the run's ``dashboard_url``). Returns ``(pvs, absent)``: the :class:`PV` list to
    write (32-bit safe) and the names of mapped results that this run does not provide (to be removed
    from the group, so no stale value survives; see also :func:`is_result_name`)."""
    values = {}
    for row in RESULTS:
        if row.prop in _DERIVED:
            continue
        v = _value_of(result, row)
        if v is None:
            continue
        if row.kind == "Float":
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            v = f32(v)
            if v is None:
                continue
        elif row.kind == "Integer":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or float(v) != int(v) or abs(v) > INT32_MAX:
                continue
            v = int(v)
        elif row.kind == "Boolean":
            v = bool(v)
        else:
            v = str(v)
        values[row.prop] = v
    if "timestamp" not in values:
        values["timestamp"] = (now or datetime.now(timezone.utc)).replace(microsecond=0).isoformat()
    if service_url:
        values["service_url"] = service_url.rstrip("/")
        if values.get("run_id"):
            values["dashboard_url"] = dashboard_url(service_url, values["run_id"])

    extra, counts, notes = [], {}, []
    for target, side, limit, _where in thresholds:
        v = values.get(target)
        status, margin = budget(v, side, limit)
        counts[status] = counts.get(status, 0) + 1
        key = "%s_%s" % (side, target)
        extra.append(PV(BUDGET_STATUS + key, "String", status))
        if margin is not None:
            extra.append(PV(BUDGET_MARGIN + key, "Float", margin))
        if status != "met":
            unit = _BY_RESULT[target].unit
            unit = "" if unit == "-" else " " + unit
            if v is None:
                notes.append("%s: %s not computed (%s %g%s)" % (status, target, side, limit, unit))
            else:
                notes.append("%s: %s %g %s %s %g%s%s" % (
                    status, target, v, {"min": "<" if status == "violated" else ">=",
                                         "max": ">" if status == "violated" else "<="}[side], side, limit, unit,
                    "" if margin is None else " (%+.1f %%)" % margin))
    if not thresholds:
        values.update(status="NO_THRESHOLDS", summary="no SwarmSim.Thresholds in the model: add min_<result> / "
                      "max_<result> properties to get a budget status")
    else:
        bad = counts.get("violated", 0) + counts.get("not computed", 0)
        values["status"] = "VIOLATED" if bad else "MARGINAL" if counts.get("marginal") else "MET"
        values["pass"] = not bad
        values["summary"] = "; ".join(["%d of %d thresholds met" % (counts.get("met", 0), len(thresholds))] + notes)
    pvs = [PV(r.prop, r.kind, values[r.prop]) for r in RESULTS if r.prop in values] + extra
    absent = [r.prop for r in RESULTS if r.prop not in values]
    return pvs, absent


def unit_of(name):
    """Unit of a results PV (``-`` for dimensionless, ``%`` for a budget margin, ``None`` if unknown)."""
    if name in _BY_RESULT:
        return _BY_RESULT[name].unit
    if name.startswith(BUDGET_MARGIN):
        return "%"
    if name.startswith(BUDGET_STATUS):
        return "-"
    return None


def dashboard_url(service_url, run_id):
    """The run's page on the service dashboard (``service/dashboard/routes.py``: ``/ui/runs/{id}``)."""
    return "%s/ui/runs/%s" % (service_url.rstrip("/"), run_id)


def describe(name):
    """The description written on a results PV: unit first, then the meaning (Capella shows it in the
    Properties view). ``None`` for a name the bridge does not write."""
    if name in _BY_RESULT:
        r = _BY_RESULT[name]
        return "[%s] %s (written by the Tumbleweed bridge)" % (r.unit, r.doc)
    for prefix, what in ((BUDGET_STATUS, "[-] met | marginal (margin < %g %%) | violated | not computed: "
                          % MARGINAL_PCT), (BUDGET_MARGIN, "[%] margin to the threshold, positive = holds: ")):
        if name.startswith(prefix):
            side, _, target = name[len(prefix):].partition("_")
            row = _BY_RESULT.get(target)
            unit = "" if row is None or row.unit == "-" else " [%s]" % row.unit
            return "%s%s against SwarmSim.Thresholds %s_%s%s" % (what, target, side, target, unit)
    if name.startswith("vary."):
        return "[as %s] sweep value of %s" % (name[5:], name[5:])
    return None


# ----------------------------------------------------------------------------- init (defaults, descriptions)

def _bounds_text(d):
    """Bounds as an interval, ``(0, 10000]`` (no < or >: Capella descriptions are HTML)."""
    def num(v):
        return "%g" % v if isinstance(v, float) else str(v)
    parts = []
    lo = ("(" + num(d["gt"])) if d.get("gt") is not None else ("[" + num(d["ge"])) if d.get("ge") is not None else None
    hi = (num(d["lt"]) + ")") if d.get("lt") is not None else (num(d["le"]) + "]") if d.get("le") is not None else None
    if lo or hi:
        parts.append("%s, %s" % (lo or "(-inf", hi or "inf)"))
    if d.get("choices"):
        parts.append("one of " + " | ".join(str(c) for c in d["choices"]))
    return ", ".join(parts)


def param_description(group, prop):
    """The description ``init`` writes on an input PV: unit, meaning, bounds, default, API name."""
    row = _BY_PROP.get(group, {}).get(prop)
    if row is None:
        if group == THRESHOLDS_GROUP:
            side, _, target = prop.partition("_")
            r = _BY_RESULT.get(target)
            if side in ("min", "max") and r is not None:
                return "[%s] %s limit on result %s (%s)" % (r.unit, "lower" if side == "min" else "upper", target, r.doc)
        return None
    from ._defaults import DEFAULTS

    d = DEFAULTS.get(row.api, {})
    text = "[%s] %s" % (row.unit, row.doc)
    bounds = _bounds_text(d)
    if bounds:
        text += "; bounds: %s" % bounds
    if d.get("default") not in (None, [], ""):
        text += "; default %s" % _default_text(row, d["default"])
    return text + "; API parameter %s%s" % (row.api, "; required" if row.required else "")


def _default_text(row, v):
    if row.type in ("points", "triples"):
        return "; ".join(",".join("%g" % c for c in p) for p in v)
    return ("%r" % v) if isinstance(v, float) else str(v)


def group_description(group):
    return {
        DESIGN_GROUP: "Tumbleweed rover design: inputs of the swarm simulation (see capella_bridge/README.md)",
        MISSION_GROUP: "Tumbleweed swarm and run set-up: inputs of the swarm simulation",
        THRESHOLDS_GROUP: "Mission requirements on the results: add min_<result> / max_<result> properties "
                          "(e.g. min_distance_km_avg = 50); each gets a met / marginal / violated status in "
                          "SwarmSim.Results",
        RESULTS_GROUP: "Written by the Tumbleweed bridge after each run: results, budget status, provenance",
    }.get(group)


def init_pvs(group):
    """``[(PV, description)]`` that ``init`` creates in ``group``: every mapped parameter that has a
    default (the service's own default, from ``_defaults.py``); none for ``SwarmSim.Thresholds``."""
    from ._defaults import DEFAULTS

    out = []
    for row in _BY_PROP.get(group, {}).values():
        v = DEFAULTS.get(row.api, {}).get("default")
        if v is None or v == [] or v == "":
            continue
        if row.type == "float":
            pv = PV(row.prop, "Float", f32(v))
        elif row.type in ("int", "bigint"):
            pv = PV(row.prop, "Integer", int(v)) if abs(int(v)) <= INT32_MAX else PV(row.prop, "String", str(int(v)))
        elif row.type == "bool":
            pv = PV(row.prop, "Boolean", bool(v))
        elif row.type in ("points", "triples"):
            pv = PV(row.prop, "String", _default_text(row, v))
        else:
            pv = PV(row.prop, "String", str(v))
        out.append((pv, param_description(group, row.prop)))
    return out


# ----------------------------------------------------------------------------- documentation

def markdown_tables():
    """The mapping as markdown (the README embeds this text; a test keeps it current)."""
    out = ["### `%s` (rover PhysicalComponent) and `%s` (mission element)" % (DESIGN_GROUP, MISSION_GROUP), "",
           "| Group | Capella property | PV kind | Unit | API parameter | Required | Meaning |",
           "|---|---|---|---|---|---|---|"]
    kinds = {"float": "Float (or Integer)", "int": "Integer", "bigint": "Integer or decimal String",
             "str": "String or Enumeration", "bool": "Boolean", "points": "String", "triples": "String"}
    for group, rows in ((DESIGN_GROUP, DESIGN), (MISSION_GROUP, MISSION)):
        for p in rows:
            out.append("| %s | `%s` | %s | %s | `%s` | %s | %s |" % (
                group.split(".")[1], p.prop, kinds[p.type], p.unit, p.api, "yes" if p.required else "",
                p.doc.replace("|", "\\|")))
    out += ["", "Any PV whose name contains a dot is sent verbatim as that API parameter "
            "(e.g. `planet.gravity_ms2`); its PV kind gives the JSON type.", "",
            "### `%s` (rover PhysicalComponent, written by the bridge)" % RESULTS_GROUP, "",
            "| Capella property | PV kind | Unit | Source in the run result | Meaning |", "|---|---|---|---|---|"]
    for r in RESULTS:
        src = " or ".join("`%s`" % s for s in r.source if s) or "bridge"
        out.append("| `%s` | %s | %s | %s | %s |" % (r.prop, r.kind, r.unit, src, r.doc.replace("|", "\\|")))
    out += ["", "Per threshold, the bridge also writes `%s<min|max>_<result>` (met \\| marginal \\| violated \\| "
            "not computed) and `%s<min|max>_<result>` [%%] (positive = holds). Every written property carries its "
            "unit and meaning as its description." % (BUDGET_STATUS, BUDGET_MARGIN), "",
            "### `%s` (mission element and/or rover; the rover's win)" % THRESHOLDS_GROUP, "",
            "`min_<result>` / `max_<result>` (Float or Integer PV) for any numeric result above, e.g. "
            "`min_distance_km_avg = 50`, `max_negative_margin_fraction = 0.05`. Like Capella's mass budget (green "
            "below the max, orange at it, red above), each threshold is *met*, *marginal* (it holds by less than "
            "%g %% of the limit) or *violated*; a threshold on a result the run did not compute is *not computed* "
            "and counts as violated. `status` is the worst of them, `pass` is true unless one is violated, "
            "`summary` is one line (\"1 of 2 thresholds met; violated: reach_target1_fraction 0.41 < min 0.5 "
            "(-18.0 %%)\"). No thresholds: `status = NO_THRESHOLDS` and no `pass` value." % MARGINAL_PCT]
    return "\n".join(out) + "\n"


def update_readme(path):
    """Rewrite the text between ``<!-- mapping:begin -->`` and ``<!-- mapping:end -->`` in ``path``."""
    with open(path, encoding="utf-8") as fh:
        text = fh.read()
    head, rest = text.split("<!-- mapping:begin -->\n", 1)
    tail = rest.split("<!-- mapping:end -->", 1)[1]
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(head + "<!-- mapping:begin -->\n" + markdown_tables() + "<!-- mapping:end -->" + tail)


if __name__ == "__main__":  # python -m capella_bridge.mapping [--update capella_bridge/README.md]
    import sys

    if sys.argv[1:2] == ["--update"]:
        update_readme(sys.argv[2])
    elif sys.argv[1:2] == ["--update-defaults"]:
        # the generator imports this module: running it from here made an import loop (and a second
        # copy of this module under __main__), so it has its own entry point
        sys.exit("capella_bridge.mapping: --update-defaults moved: python -m capella_bridge._defaults_gen")
    else:
        print(markdown_tables(), end="")
