"""Headless path: capellambse reads the design, the service computes, the results go back and are saved.

All-or-nothing: the model is read and checked completely, the service is called, and only when every
run has succeeded are the ``SwarmSim.Results`` / ``SwarmSim.Sweep.*`` groups written in memory and the
model saved once. Any error before that leaves the model files byte-identical.
"""

from __future__ import annotations

import csv
import itertools
import os

from . import mapping as m
from .client import ProblemError, ServiceClient, ServiceError, progress_line

__all__ = ["open_model", "find_component", "find_mission", "element_pvs", "read_inputs", "write_group",
           "run_component", "sweep_component", "SWEEP_PREFIX", "VariantsFailed"]

SWEEP_PREFIX = "SwarmSim.Sweep."


class VariantsFailed(ServiceError):
    """Some sweep variants failed or timed out (the model is unchanged, the CSV says which)."""


def open_model(path):
    """``capellambse.MelodyModel`` for an ``.aird`` path (a :class:`BridgeError` if it cannot be loaded)."""
    import capellambse

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise m.BridgeError("no such model file: %s" % path)
    if not path.endswith(".aird"):
        raise m.BridgeError("expected the model's .aird file, got %s" % path)
    try:
        return capellambse.MelodyModel(path)
    except Exception as exc:  # noqa: BLE001 - capellambse raises many kinds; report with the path
        raise m.BridgeError("cannot load Capella model %s: %s: %s" % (path, type(exc).__name__, exc)) from None


def _physical_components(model):
    return list(model.search("PhysicalComponent"))


def find_component(model, name):
    """The PhysicalComponent named ``name`` (or with that UUID); errors list the candidates."""
    pcs = _physical_components(model)
    hits = [c for c in pcs if c.uuid == name] or [c for c in pcs if c.name == name]
    if not hits:
        hits = [c for c in pcs if (c.name or "").strip().lower() == name.strip().lower()]
    if len(hits) == 1:
        return hits[0]
    if not hits:
        raise m.BridgeError("no PhysicalComponent named %r in the model; physical components: %s"
                            % (name, ", ".join(repr(c.name) for c in pcs) or "none"))
    raise m.BridgeError("%d PhysicalComponents are named %r: give the UUID instead (%s)"
                        % (len(hits), name, ", ".join(c.uuid for c in hits)))


def _groups(elem):
    out = {}
    seen = set()
    for g in itertools.chain(elem.property_value_groups, getattr(elem, "applied_property_value_groups", [])):
        if g.uuid in seen:
            continue
        seen.add(g.uuid)
        out.setdefault(g.name, []).append(g)
    return out


def _label(elem):
    return elem.name or elem.uuid


def _pv_record(pv):
    kind = type(pv).__name__.replace("PropertyValue", "")
    value = pv.value
    if kind == "Enumeration":
        value = getattr(value, "name", None)
    return m.PV(pv.name, kind, value)


def element_pvs(elem):
    """:class:`mapping.ElementPVs` of one element (only the SwarmSim groups)."""
    groups = {}
    for name, gs in _groups(elem).items():
        if not name.startswith("SwarmSim."):
            continue
        if len(gs) > 1:
            raise m.ModelError(_label(elem), None, "has %d property-value groups named '%s'" % (len(gs), name))
        groups[name] = [_pv_record(pv) for pv in gs[0].property_values]
    return m.ElementPVs(_label(elem), groups)


def find_mission(model, rover, mission=None):
    """The mission-level element: ``mission`` (name or UUID of any element), else the nearest owner
    of the rover with a ``SwarmSim.Mission`` group, else the only element of the model that has one."""
    if mission:
        hits = [e for e in model.search() if getattr(e, "uuid", None) == mission]
        hits = hits or [e for e in model.search() if getattr(e, "name", None) == mission
                        and hasattr(e, "property_value_groups")]
        if len(hits) != 1:
            raise m.BridgeError("%s elements named %r for --mission" % (len(hits) or "no", mission))
        return hits[0]
    if m.MISSION_GROUP in _groups(rover):
        return rover
    e = getattr(rover, "parent", None)
    while e is not None:
        if hasattr(e, "property_value_groups") and m.MISSION_GROUP in _groups(e):
            return e
        e = getattr(e, "parent", None)
    owners = []
    for g in model.search("PropertyValueGroup"):
        if g.name == m.MISSION_GROUP and g.parent is not None and g.parent.uuid not in {o.uuid for o in owners}:
            owners.append(g.parent)
    if len(owners) == 1:
        return owners[0]
    if not owners:
        raise m.ModelError(_label(rover), None, "no element of the model (the component, its owners or any other) "
                           "has a property-value group '%s' with the mission parameters" % m.MISSION_GROUP)
    raise m.BridgeError("several elements have a '%s' group (%s): choose one with --mission"
                        % (m.MISSION_GROUP, ", ".join(repr(_label(o)) for o in owners)))


def read_inputs(model, component, mission=None):
    """Read and check everything the run needs. Returns a dict with ``rover``, ``mission`` (elements),
    ``params`` (API dict), ``origin`` and ``thresholds``."""
    rover = find_component(model, component) if isinstance(component, str) else component
    mel = find_mission(model, rover, mission)
    rpv = element_pvs(rover)
    mpv = rpv if mel.uuid == rover.uuid else element_pvs(mel)
    params, origin = m.build_request(rpv, mpv)
    thresholds = m.read_thresholds([mpv, rpv] if mpv is not rpv else [rpv])
    return {"rover": rover, "mission": mel, "params": params, "origin": origin, "thresholds": thresholds}


def write_group(elem, group_name, pvs, absent=()):
    """Create/update the PVs of ``group_name`` on ``elem`` in memory (no save). An existing PV of another
    kind is replaced; names in ``absent`` are removed."""
    gs = _groups(elem).get(group_name, [])
    group = gs[0] if gs else elem.property_value_groups.create(name=group_name)
    existing = {pv.name: pv for pv in group.property_values}
    for rec in pvs:
        cls = rec.kind + "PropertyValue"
        old = existing.get(rec.name)
        if old is not None and type(old).__name__ == cls:
            old.value = rec.value
            continue
        if old is not None:
            group.property_values.remove(old)
        group.property_values.create(cls, name=rec.name, value=rec.value)
    for name in absent:
        if name in existing and name not in {r.name for r in pvs}:
            group.property_values.remove(existing[name])
    return group


def _service_error(exc, origin):
    """A ServiceError message with validation errors pointed at the model element/property."""
    errors = getattr(exc, "errors", None)
    if not errors:
        return str(exc)
    lines = ["the service rejected the parameters:"]
    for e in errors:
        lines.append("  - %s: %s" % (m.locate_field(e.get("field"), origin), e.get("message")))
    return "\n".join(lines)


def run_component(model_path, component, client=None, mission=None, timeout_s=None, log=print):
    """``tumbleweed capella run``: read, run, write ``SwarmSim.Results``, save. Returns the written PVs."""
    client = client or ServiceClient()
    model = open_model(model_path)
    inp = read_inputs(model, component, mission)
    log("model %s: component '%s', mission element '%s'" % (model_path, _label(inp["rover"]), _label(inp["mission"])))
    try:
        result = client.run(inp["params"], timeout_s=timeout_s, progress=lambda r: log(progress_line(r)))
    except ProblemError as exc:
        if not exc.errors:
            raise
        raise ProblemError(exc.status, exc.title, _service_error(exc, inp["origin"]), [], exc.body, exc.url) from None
    pvs, absent = m.results_to_pvs(result, inp["thresholds"])
    write_group(inp["rover"], m.RESULTS_GROUP, pvs, absent)
    model.save()
    log("wrote %d values to %s on '%s' and saved the model" % (len(pvs), m.RESULTS_GROUP, _label(inp["rover"])))
    return pvs


def parse_vary(specs):
    """``["rover.radius_m=2,2.5,3", ...]`` -> ``[(key, [values])]`` (typed by the mapping; list-valued
    parameters such as ``targets`` separate their values with ``|``)."""
    out = []
    for spec in specs:
        key, sep, vals = spec.partition("=")
        key = key.strip()
        if not sep or not key or not vals.strip():
            raise m.BridgeError("--vary expects NAME=V1,V2,...; got %r" % spec)
        sep_char = "|" if m.param_type(key) in ("points", "triples") else ","
        out.append((key, [m.parse_value(key, v.strip()) for v in vals.split(sep_char) if v.strip()]))
    keys = [m.resolve_name(k) for k, _ in out]
    if len(set(keys)) != len(keys):
        raise m.BridgeError("--vary names a parameter twice")
    return out


def _vary_pv(key, value):
    name = "vary." + key
    if isinstance(value, bool):
        return m.PV(name, "Boolean", value)
    if isinstance(value, int) and abs(value) <= m.INT32_MAX:
        return m.PV(name, "Integer", value)
    if isinstance(value, float):
        return m.PV(name, "Float", m.f32(value))
    return m.PV(name, "String", str(value))


def sweep_component(model_path, component, vary, csv_path=None, client=None, mission=None, timeout_s=None,
                    log=print):
    """``tumbleweed capella sweep``: full-factorial variants of the ``vary`` specs; every variant's results
    go to a ``SwarmSim.Sweep.<n>`` group on the component (older sweep groups are replaced) and to CSV.
    The model is written only when every variant succeeded; the CSV always (failed rows carry the error)."""
    client = client or ServiceClient()
    axes = parse_vary(vary)
    model = open_model(model_path)
    inp = read_inputs(model, component, mission)
    variants = [dict(zip([k for k, _ in axes], combo)) for combo in itertools.product(*[v for _, v in axes])]
    log("sweep of %d variants on '%s'" % (len(variants), _label(inp["rover"])))
    runs = []
    for i, var in enumerate(variants, 1):
        params = m.apply_overrides(inp["params"], var)
        try:
            run = client.submit(params)
        except ProblemError as exc:
            raise ProblemError(exc.status, exc.title, "variant %d %s: %s" % (i, var, _service_error(exc, inp["origin"])),
                               [], exc.body, exc.url) from None
        log("variant %d/%d %s -> run %s" % (i, len(variants), var, run["id"]))
        runs.append((var, run["id"]))
    rows, failures, written = [], 0, []
    for i, (var, rid) in enumerate(runs, 1):
        row = {"variant": i, **{k: v for k, v in var.items()}, "run_id": rid}
        try:
            final = client.wait(rid, timeout_s=timeout_s, progress=lambda r: log(progress_line(r)))
            result = final.get("_result") or client.result(rid)
        except ServiceError as exc:
            failures += 1
            row.update(status="ERROR", status_detail=str(exc))
            rows.append(row)
            continue
        pvs, absent = m.results_to_pvs(result, inp["thresholds"])
        row.update({p.name: p.value for p in pvs})
        rows.append(row)
        written.append((i, var, pvs, absent))
    if csv_path:
        cols = ["variant"] + [k for k, _ in axes] + [r.prop for r in m.RESULTS]
        cols = [c for c in cols if any(c in r for r in rows)]
        with open(csv_path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
            w.writeheader()
            w.writerows(rows)
        log("wrote %s (%d rows)" % (csv_path, len(rows)))
    if failures:
        raise VariantsFailed("%d of %d variants failed; the model was not changed%s"
                           % (failures, len(rows), " (see %s)" % csv_path if csv_path else ""))
    rover = inp["rover"]
    for g in [g for g in rover.property_value_groups if (g.name or "").startswith(SWEEP_PREFIX)]:
        rover.property_value_groups.remove(g)
    width = len(str(len(written)))
    for i, var, pvs, _ in written:
        write_group(rover, "%s%0*d" % (SWEEP_PREFIX, width, i), [_vary_pv(k, v) for k, v in var.items()] + pvs)
    model.save()
    log("wrote %d %s* groups on '%s' and saved the model" % (len(written), SWEEP_PREFIX, _label(rover)))
    return rows
