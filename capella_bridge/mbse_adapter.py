"""Headless path: capellambse reads the design, the service computes, the results go back and are saved.

All-or-nothing: the model is read and checked completely (every problem in one message), the model
files are checked to be writable, the service is called, and only when every run has succeeded are the
``SwarmSim.Results`` / ``SwarmSim.Sweep.*`` groups written in memory and the model saved once. Any error
before the save leaves the model files byte-identical; a failed save restores them and removes the
temporary files, and the run id is reported with the ``tumbleweed capella fetch`` command that writes the
result later.

Elements: components and actors of every Arcadia level, System Analysis (system, actors), Logical
Architecture (system, components, actors) and Physical Architecture (root system, node and behaviour
components, actors), found by name (``layer`` to disambiguate) or UUID.
"""

from __future__ import annotations

import csv
import itertools
import os
import re
import warnings

from . import mapping as m
from . import safety
from .client import ProblemError, Progress, RunTimeout, ServiceClient, ServiceError

__all__ = ["open_model", "find_component", "find_mission", "element_pvs", "read_inputs", "write_group",
           "init_component", "run_component", "fetch_component", "sweep_component", "show_results", "check_writable", "save_model",
           "describe_element", "LAYERS", "SWEEP_PREFIX", "VariantsFailed", "WriteFailed", "InputRejected",
           "optimize_component", "OptimizationFailed"]

SWEEP_PREFIX = "SwarmSim.Sweep."
#: Arcadia levels the bridge works on: capellambse attribute -> name for messages.
LAYERS = {"sa": "System Analysis", "la": "Logical Architecture", "pa": "Physical Architecture"}


class VariantsFailed(ServiceError):
    """Some sweep variants failed or timed out (the model is unchanged, the CSV says which)."""


class InputRejected(m.BridgeError):
    """The service refused the parameters (HTTP 422); the message names the model properties."""


class WriteFailed(m.BridgeError):
    """The run succeeded but the model could not be saved; the files are restored, ``run_id`` is kept."""

    def __init__(self, message, run_id=None):
        self.run_id = run_id
        super().__init__(message)


# ----------------------------------------------------------------------------- model and elements

def open_model(path):
    """``capellambse.MelodyModel`` for an ``.aird`` path (a :class:`BridgeError` if it cannot be loaded)."""
    import capellambse

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise m.BridgeError("no such model file: %s" % path)
    if not path.endswith(".aird"):
        raise m.BridgeError("expected the model's .aird file, got %s" % path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return capellambse.MelodyModel(path)
    except Exception as exc:  # noqa: BLE001 - capellambse raises many kinds; report with the path
        raise m.BridgeError("cannot load Capella model %s: %s: %s" % (path, type(exc).__name__, exc)) from None


def _label(elem):
    return elem.name or elem.uuid


def _layer_components(model, layer):
    arch = getattr(model, layer, None)
    if arch is None:
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            comps = list(arch.all_components)
        except Exception:  # noqa: BLE001 - a model without that layer
            return []
        root = getattr(arch, "root_component", None)
    if root is not None and root.uuid not in {c.uuid for c in comps}:
        comps.insert(0, root)
    return comps


def components(model, layer=None):
    """``[(layer, element)]``: every component and actor of the given (or every) level."""
    out = []
    for lay in LAYERS if layer is None else (layer,):
        out.extend((lay, c) for c in _layer_components(model, lay))
    return out


def _kind(model, layer, c):
    root = getattr(getattr(model, layer), "root_component", None)
    if getattr(c, "is_actor", False):
        return {"sa": "actor", "la": "logical actor", "pa": "physical actor"}[layer]
    if root is not None and c.uuid == root.uuid:
        return {"sa": "system", "la": "logical system", "pa": "physical system (root)"}[layer]
    if layer == "pa":
        nature = str(getattr(c, "nature", "") or "").rsplit(".", 1)[-1]
        return "physical component" + (" (%s)" % nature if nature and nature != "UNSET" else "")
    return {"sa": "system component", "la": "logical component"}[layer]


def _path(c):
    names = []
    e = c
    while e is not None and type(e).__name__ not in ("SystemEngineering", "Project"):
        n = getattr(e, "name", None)
        if n:
            names.append(n)
        e = getattr(e, "parent", None)
    return " / ".join(reversed(names))


def describe_element(model, layer, c):
    """``"[pa] physical component (NODE) 'Rover' at Physical Architecture / ... / Rover (uuid)"``."""
    return "[%s] %s '%s' at %s (%s)" % (layer, _kind(model, layer, c), _label(c), _path(c), c.uuid)


def _candidates(model, items, limit=40):
    lines = [describe_element(model, lay, c) for lay, c in items[:limit]]
    if len(items) > limit:
        lines.append("... and %d more" % (len(items) - limit))
    return "\n  ".join([""] + lines) if lines else " none"


def find_component(model, name=None, layer=None, uuid=None):
    """The component or actor named ``name`` (or with ``uuid``) at any Arcadia level, ``layer``
    (``sa`` | ``la`` | ``pa``) narrowing the search. Names match exactly (case included); errors list the
    candidates with their level and path in the model."""
    if layer is not None and layer not in LAYERS:
        raise m.BridgeError("--layer must be one of %s, got %r" % (", ".join(LAYERS), layer))
    items = components(model, layer)
    if uuid:
        hits = [(lay, c) for lay, c in items if c.uuid == uuid]
        if len(hits) == 1:
            return hits[0][1]
        other = _any_element(model, uuid=uuid)
        if other is not None:
            raise m.BridgeError("element %s is a %s, not a component or actor of %s" % (
                uuid, type(other).__name__, " / ".join(LAYERS[x] for x in ([layer] if layer else LAYERS))))
        raise m.BridgeError("no element with UUID %s in the model" % uuid)
    if not name:
        raise m.BridgeError("give --component NAME or --uuid UUID")
    hits = [(lay, c) for lay, c in items if c.name == name]
    if len(hits) == 1:
        return hits[0][1]
    if len(hits) > 1:
        raise m.BridgeError("%d components are named %r: choose one with --layer sa|la|pa or --uuid:%s"
                            % (len(hits), name, _candidates(model, hits)))
    folded = [(lay, c) for lay, c in items if (c.name or "").strip().lower() == name.strip().lower()]
    if folded:
        raise m.BridgeError("no component named %r (names are case-sensitive); did you mean:%s"
                            % (name, _candidates(model, folded)))
    if layer is not None:
        elsewhere = [(lay, c) for lay, c in components(model) if c.name == name]
        if elsewhere:
            raise m.BridgeError("no component named %r in %s, but found:%s" % (name, LAYERS[layer],
                                                                             _candidates(model, elsewhere)))
    other = _any_element(model, name=name)
    if other is not None:
        raise m.BridgeError("element %r was found but it is a %s, not a component or actor; components and actors:%s"
                            % (name, type(other).__name__, _candidates(model, items)))
    raise m.BridgeError("no component or actor named %r in the model; components and actors:%s"
                        % (name, _candidates(model, items)))


def _any_element(model, name=None, uuid=None):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if uuid:
            try:
                return model.by_uuid(uuid)
            except Exception:  # noqa: BLE001 - KeyError or a capellambse error
                return None
        for e in model.search():
            if getattr(e, "name", None) == name and type(e).__name__ not in ("Part",):
                return e
    return None


def _own_groups(elem):
    return list(elem.property_value_groups)


def _applied_groups(elem):
    own = {g.uuid for g in elem.property_value_groups}
    return [g for g in getattr(elem, "applied_property_value_groups", []) if g.uuid not in own]


def _pv_record(pv, source=None):
    kind = type(pv).__name__.replace("PropertyValue", "")
    value = pv.value
    if kind == "Enumeration":
        value = getattr(value, "name", None)
    return m.read_pv(pv.name, kind, value, source)


def _source(group):
    parent = getattr(group, "parent", None)
    return "applied from '%s'" % (_label(parent) if parent is not None else "?")


def element_pvs(elem):
    """:class:`mapping.ElementPVs` of one element: its own ``SwarmSim.*`` groups and the ones it applies
    (PVMT), merged with :func:`mapping.merge_groups` (the element's own values win)."""
    owned = [(g.name, [_pv_record(pv) for pv in g.property_values]) for g in _own_groups(elem)]
    applied = [(g.name, [_pv_record(pv, _source(g)) for pv in g.property_values], _source(g))
               for g in _applied_groups(elem)]
    return m.merge_groups(_label(elem), owned, applied)


def _group_names(elem):
    return {g.name for g in _own_groups(elem)} | {g.name for g in _applied_groups(elem)}


def find_mission(model, rover, mission=None, layer=None):
    """The mission-level element: ``mission`` (name or UUID of a component or actor of any level), else the rover
    itself if it has a ``SwarmSim.Mission`` group (own or applied), else its nearest owner with one,
    else the only element of the model that has one."""
    if mission:  # any level; --layer only settles a name used on several levels
        try:
            return find_component(model, uuid=mission)
        except m.BridgeError:
            pass
        try:
            return find_component(model, mission)
        except m.BridgeError as exc:
            if layer:
                try:
                    return find_component(model, mission, layer=layer)
                except m.BridgeError:
                    pass
            raise m.BridgeError("--mission: %s" % exc) from None
    if m.MISSION_GROUP in _group_names(rover):
        return rover
    e = getattr(rover, "parent", None)
    while e is not None:
        if hasattr(e, "property_value_groups") and m.MISSION_GROUP in _group_names(e):
            return e
        e = getattr(e, "parent", None)
    owners = {}
    for _lay, c in components(model):
        if m.MISSION_GROUP in _group_names(c):
            owners.setdefault(c.uuid, c)
    if len(owners) == 1:
        return next(iter(owners.values()))
    if not owners:
        raise m.ModelError(_label(rover), None, "no element of the model (the component, its owners or any other) "
                           "has a property-value group '%s' with the mission parameters; `tumbleweed capella init` "
                           "creates one" % m.MISSION_GROUP)
    raise m.BridgeError("several elements have a '%s' group (%s): choose one with --mission"
                        % (m.MISSION_GROUP, ", ".join("%r (%s)" % (_label(o), o.uuid) for o in owners.values())))


def resolve(model, component=None, layer=None, uuid=None):
    """The element for ``component`` (a name, or already an element) / ``uuid``."""
    if component is not None and not isinstance(component, str):
        return component
    return find_component(model, component, layer=layer, uuid=uuid)


def read_inputs(model, component=None, mission=None, layer=None, uuid=None):
    """Read and check everything the run needs (every problem in one message). Returns a dict with
    ``rover``, ``mission`` (elements), ``params`` (API dict), ``origin`` and ``thresholds``."""
    rover = resolve(model, component, layer, uuid)
    mel = find_mission(model, rover, mission, layer)
    rpv = element_pvs(rover)
    mpv = rpv if mel.uuid == rover.uuid else element_pvs(mel)
    params, origin, thresholds = m.read_inputs(rpv, mpv)
    return {"rover": rover, "mission": mel, "params": params, "origin": origin, "thresholds": thresholds}


def _thresholds(model, rover, mission=None, layer=None):
    """Thresholds only (for fetch: the design may have changed since the run)."""
    rpv = element_pvs(rover)
    try:
        mel = find_mission(model, rover, mission, layer)
    except m.ModelError:
        return m.read_thresholds([rpv])
    mpv = rpv if mel.uuid == rover.uuid else element_pvs(mel)
    return m.read_thresholds([mpv, rpv] if mpv is not rpv else [rpv])


# ----------------------------------------------------------------------------- writing

def _set_description(obj, text):
    """Set ``obj.description`` when it differs; True when it changed."""
    if text and getattr(obj, "description", None) != text:
        try:
            obj.description = text
            return True
        except Exception:  # noqa: BLE001 - an element type without a description: skip
            pass
    return False


def write_group(elem, group_name, pvs, absent=(), describe=m.describe):
    """Create/update the PVs of ``group_name`` on ``elem`` in memory (no save). Always the element's OWN
    group (created if missing), never a group it applies from a package: a shared group would hand the
    results to every element that applies it. An existing PV of another kind is replaced; names in
    ``absent`` and stale bridge results (:func:`mapping.is_result_name`) are removed; each written PV
    gets its unit and meaning as description."""
    own = [g for g in elem.property_value_groups if g.name == group_name]
    group = own[0] if own else elem.property_value_groups.create(name=group_name)
    existing = {pv.name: pv for pv in group.property_values}
    names = {r.name for r in pvs}
    for rec in pvs:
        cls = rec.kind + "PropertyValue"
        old = existing.get(rec.name)
        if old is not None and type(old).__name__ == cls:
            if old.value != rec.value:
                old.value = rec.value
            _set_description(old, describe(rec.name))
            continue
        if old is not None:
            group.property_values.remove(old)
        new = group.property_values.create(cls, name=rec.name, value=rec.value)
        _set_description(new, describe(rec.name))
    for name, pv in existing.items():
        if name not in names and (name in absent or m.is_result_name(name)):
            group.property_values.remove(pv)
    return group


def check_writable(model_path):
    """:class:`BridgeError` unless the model files and their folder can be written (before submitting)."""
    try:
        safety.check_writable(model_path)
    except safety.ModelNotWritable as exc:
        raise m.BridgeError("%s; nothing was submitted" % exc) from None


def save_model(model, model_path, run_id=None, fetch_hint=None):
    """``model.save()`` that leaves no trace on failure (:func:`safety.save_restoring`); :class:`WriteFailed`
    names the real cause, the run id and the command that writes the result later."""
    def save():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.save()
    try:
        safety.save_restoring(save, model_path)
    except safety.SaveFailed as exc:
        msg = "the model could not be saved: %s" % exc
        if run_id:
            msg += "\nthe run %s succeeded; its result stays on the service" % run_id
            if fetch_hint:
                msg += "; write it into the model later with:\n  %s" % fetch_hint
        raise WriteFailed(msg, run_id) from None


def _fetch_hint(model, model_path, rover, run_id):
    """The ``tumbleweed capella fetch`` command line that writes ``run_id`` into ``rover`` later."""
    import shlex

    items = components(model)
    layer = next((lay for lay, c in items if c.uuid == rover.uuid), None)
    same = [c for lay, c in items if lay == layer and c.name == rover.name]
    who = ("--component %s --layer %s" % (shlex.quote(rover.name), layer)) if rover.name and len(same) == 1 \
        else "--uuid %s" % rover.uuid
    return "tumbleweed capella fetch %s %s --run %s" % (shlex.quote(os.fspath(model_path)), who, run_id)


def _service_error(exc, origin):
    """A ServiceError message with validation errors pointed at the model element/property."""
    errors = getattr(exc, "errors", None)
    if not errors:
        return str(exc)
    lines = ["the service rejected the parameters (HTTP %s):" % exc.status]
    for e in errors:
        lines.append("  - %s: %s" % (m.locate_field(e.get("field"), origin), e.get("message")))
    return "\n".join(lines)


def _submit(client, params, origin):
    try:
        return client.submit(params)
    except ProblemError as exc:
        if exc.status == 422:
            raise InputRejected(_service_error(exc, origin)) from None
        raise


# ----------------------------------------------------------------------------- commands

def init_component(model_path, component=None, mission=None, layer=None, uuid=None, log=print):
    """``tumbleweed capella init``: create ``SwarmSim.Design``, ``SwarmSim.Mission`` (on the component,
    unless an owner or ``mission`` element already has one) and ``SwarmSim.Thresholds`` with the service's
    defaults, each property described with unit, bounds and meaning. Idempotent: an existing property
    (own or applied) is never changed. Returns ``{group: [created property names]}``."""
    model = open_model(model_path)
    elem = resolve(model, component, layer, uuid)
    if mission:
        mel = find_mission(model, elem, mission, layer)
    else:
        try:
            mel = find_mission(model, elem, None, layer)
        except m.BridgeError:
            mel = elem
        if mel.uuid != elem.uuid and mel not in _owners(elem):
            mel = elem  # an unrelated element's mission group is not this component's
    check_writable(model_path)
    created, changed = {}, False
    for target, group in ((elem, m.DESIGN_GROUP), (mel, m.MISSION_GROUP), (mel, m.THRESHOLDS_GROUP)):
        have = element_pvs(target).groups.get(group)
        present = {pv.name for pv in have or []}
        own = [g for g in target.property_value_groups if g.name == group]
        todo = [(pv, d) for pv, d in m.init_pvs(group) if pv.name not in present]
        if own:
            g = own[0]
        elif have is not None and not todo:
            created[(_label(target), group)] = []
            continue  # applied from a package and complete: nothing to add
        else:
            g = target.property_value_groups.create(name=group)
            changed = True
        changed |= _set_description(g, g.description or m.group_description(group))
        for pv, desc in todo:
            new = g.property_values.create(pv.kind + "PropertyValue", name=pv.name, value=pv.value)
            _set_description(new, desc)
            changed = True
        for old in g.property_values:  # describe the user's own properties too, never touching values
            if not getattr(old, "description", None):
                changed |= _set_description(old, m.param_description(group, old.name))
        created[(_label(target), group)] = [pv.name for pv, _ in todo]
    if changed:
        save_model(model, model_path)
    for (who, group), names in created.items():
        if names:
            log("%s on '%s': added %s" % (group, who, ", ".join(names)))
        elif group == m.THRESHOLDS_GROUP:
            log("%s on '%s': add min_<result> / max_<result> limits here for a budget status" % (group, who))
        else:
            log("%s on '%s': complete, nothing added" % (group, who))
    if not changed:
        log("nothing to change: the model was not written")
    return created


def _owners(elem):
    out, e = [], getattr(elem, "parent", None)
    while e is not None:
        out.append(e)
        e = getattr(e, "parent", None)
    return out


def _results_into_model(model, model_path, rover, result, thresholds, client, run_id, log):
    pvs, absent = m.results_to_pvs(result, thresholds, service_url=client.base_url)
    write_group(rover, m.RESULTS_GROUP, pvs, absent)
    save_model(model, model_path, run_id, _fetch_hint(model, model_path, rover, run_id))
    log("wrote %d values to %s on '%s' and saved the model" % (len(pvs), m.RESULTS_GROUP, _label(rover)))
    return pvs


def run_component(model_path, component=None, client=None, mission=None, timeout_s=None, log=print, layer=None,
                  uuid=None, progress=None):
    """``tumbleweed capella run``: read, check writable, run, write ``SwarmSim.Results``, save. Returns the
    written PVs."""
    client = client or ServiceClient()
    model = open_model(model_path)
    inp = read_inputs(model, component, mission, layer, uuid)
    rover = inp["rover"]
    check_writable(model_path)
    log("model %s: component '%s', mission element '%s'" % (model_path, _label(rover), _label(inp["mission"])))
    progress = progress or Progress(log)
    progress.phase("submitting to %s" % client.base_url)
    run = _submit(client, inp["params"], inp["origin"])
    rid = run["id"]
    progress.note("run %s: %s" % (rid, m.dashboard_url(client.base_url, rid)))
    try:
        final = client.wait(rid, timeout_s=timeout_s, progress=progress)
        result = final.get("_result") or client.result(rid)
    except RunTimeout as exc:
        progress.end()
        raise RunTimeout(exc.run_id, exc.waited_s, exc.last,
                         hint=_fetch_hint(model, model_path, rover, rid)) from None
    progress.phase("writing results")
    try:
        return _results_into_model(model, model_path, rover, result, inp["thresholds"], client, rid, log)
    finally:
        progress.end()


def fetch_component(model_path, run_id, component=None, client=None, mission=None, timeout_s=None, log=print,
                    layer=None, uuid=None):
    """``tumbleweed capella fetch``: write the result of an existing run (e.g. one whose save failed or
    that timed out) into ``SwarmSim.Results`` of the component, with the model's current thresholds."""
    client = client or ServiceClient()
    model = open_model(model_path)
    rover = resolve(model, component, layer, uuid)
    thresholds = _thresholds(model, rover, mission, layer)
    check_writable(model_path)
    progress = Progress(log)
    try:
        final = client.wait(run_id, timeout_s=timeout_s, progress=progress)
        result = final.get("_result") or client.result(run_id)
        progress.phase("writing results")
        return _results_into_model(model, model_path, rover, result, thresholds, client, run_id, log)
    finally:
        progress.end()


def show_results(model_path, component=None, layer=None, uuid=None):
    """``tumbleweed capella show``: the element's own ``SwarmSim.Results`` as ``[(name, value, unit)]``,
    status and summary first. A :class:`ModelError` when the element has none yet."""
    model = open_model(model_path)
    elem = resolve(model, component, layer, uuid)
    own = [g for g in elem.property_value_groups if g.name == m.RESULTS_GROUP]
    if not own:
        raise m.ModelError(_label(elem), None, "has no '%s' group yet: run `tumbleweed capella run` first"
                           % m.RESULTS_GROUP)
    rows = []
    for pv in own[0].property_values:
        value = pv.value
        unit = m.unit_of(pv.name)
        rows.append((pv.name, value, unit))
    first = ("status", "summary", "pass")
    rows.sort(key=lambda r: (first.index(r[0]) if r[0] in first else len(first)))
    return rows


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


def sweep_component(model_path, component=None, vary=(), csv_path=None, client=None, mission=None, timeout_s=None,
                    log=print, layer=None, uuid=None):
    """``tumbleweed capella sweep``: full-factorial variants of the ``vary`` specs; every variant's results
    go to a ``SwarmSim.Sweep.<n>`` group on the component (older sweep groups are replaced) and to CSV.
    The model is written only when every variant succeeded; the CSV always (failed rows carry the error)."""
    client = client or ServiceClient()
    axes = parse_vary(vary)
    model = open_model(model_path)
    inp = read_inputs(model, component, mission, layer, uuid)
    check_writable(model_path)
    variants = [dict(zip([k for k, _ in axes], combo)) for combo in itertools.product(*[v for _, v in axes])]
    log("sweep of %d variants on '%s'" % (len(variants), _label(inp["rover"])))
    runs = []
    for i, var in enumerate(variants, 1):
        params = m.apply_overrides(inp["params"], var)
        origin = dict(inp["origin"])
        for k, v in var.items():  # a rejected --vary value is blamed on the command line, not the model
            origin[m.resolve_name(k)] = (None, "--vary", "%s=%s" % (k, v))
        try:
            run = _submit(client, params, origin)
        except InputRejected as exc:
            raise InputRejected("variant %d %s: %s" % (i, var, exc)) from None
        log("variant %d/%d %s -> run %s" % (i, len(variants), var, run["id"]))
        runs.append((var, run["id"]))
    rows, failures, written = [], 0, []
    for i, (var, rid) in enumerate(runs, 1):
        row = {"variant": i, **{k: v for k, v in var.items()}, "run_id": rid}
        progress = Progress(log)
        try:
            final = client.wait(rid, timeout_s=timeout_s, progress=progress)
            result = final.get("_result") or client.result(rid)
        except ServiceError as exc:
            failures += 1
            row.update(status="ERROR", summary=str(exc))
            rows.append(row)
            continue
        finally:
            progress.end()
        pvs, absent = m.results_to_pvs(result, inp["thresholds"], service_url=client.base_url)
        row.update({p.name: p.value for p in pvs})
        rows.append(row)
        written.append((i, var, pvs, absent))
    if csv_path:
        cols = ["variant"] + [k for k, _ in axes] + [r.prop for r in m.RESULTS]
        cols += sorted({k for r in rows for k in r if k.startswith((m.BUDGET_STATUS, m.BUDGET_MARGIN))})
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
    save_model(model, model_path)
    log("wrote %d %s* groups on '%s' and saved the model" % (len(written), SWEEP_PREFIX, _label(rover)))
    return rows


# ----------------------------------------------------------------------------- optimize

class OptimizationFailed(ServiceError):
    """The optimisation study failed, was canceled or timed out (exit 4); the model is unchanged."""


def _study_progress(progress):
    """A ``wait_study`` callback that shows one line per phase / 10 % of the cases."""
    state = {"last": None}

    def cb(st):
        p = st.get("progress") or {}
        frac = p.get("fraction")
        bucket = int(10 * frac) if isinstance(frac, (int, float)) else None
        key = (st.get("status"), bucket)
        if key != state["last"]:
            state["last"] = key
            extra = ""
            if isinstance(p.get("cases_total"), int):
                extra = " (%s of %s cases ended)" % (p.get("cases_succeeded", 0) + p.get("cases_failed", 0),
                                                     p["cases_total"])
            progress.phase("study %s: %s%s" % (st.get("id"), st.get("status"), extra))
    return cb


def _code_commit():
    from sim_core.provenance import code_commit

    return code_commit()


def _study_errors(exc_errors, objs, cons, facs, origin):
    from . import optimize as o

    return ["  - %s: %s" % (o.locate_study_field(e.get("field"), objs, cons, facs, origin), e.get("message"))
            for e in exc_errors]


def run_optimization_local(spec, log=print):
    """The study in this process (sim_core's ``run_optimization`` with ``LocalSimulationModel``); a
    :class:`ValueError` carrying ``errors`` (``sim_core.studies.StudyError``) for a spec it refuses."""
    from sim_core.studies import parse_spec
    from sim_core.studies.optimize import run_optimization
    from sim_core.studies.runner import LocalSimulationModel

    parsed = parse_spec(spec)
    return run_optimization(parsed, LocalSimulationModel(metrics=parsed.needs_metrics))


def local_provenance(spec):
    """Provenance of a ``--local`` study: ``local-<digest of the spec>``, sim_core's version, the commit."""
    import hashlib
    import json

    import sim_core

    return {"mode": "local", "code_version": sim_core.__version__, "code_commit": _code_commit(),
            "study_id": "local-" + hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:16]}


def _front_csv_path(model_path, elem):
    """``<model>.<element>.optimization.csv`` beside the .aird (the name recorded in the model)."""
    stem = os.path.splitext(os.path.basename(os.fspath(model_path)))[0]
    slug = re.sub(r"[^A-Za-z0-9]+", "_", _label(elem)).strip("_") or elem.uuid
    return "%s.%s.optimization.csv" % (stem, slug)


def _set_input_pv(group, pv, describe=None):
    """Set one input PV in ``group`` in memory (replaced when the kind changes); nothing else is touched."""
    cls = pv.kind + "PropertyValue"
    old = next((x for x in group.property_values if x.name == pv.name), None)
    if old is not None and type(old).__name__ == cls:
        if old.value != pv.value:
            old.value = pv.value
        return old
    if old is not None:
        group.property_values.remove(old)
    new = group.property_values.create(cls, name=pv.name, value=pv.value)
    if describe:
        _set_description(new, describe)
    return new


def _apply_design(rover, mission, changes):
    """``--apply-design``: each recommended value into the element's OWN group (a value that came from an
    applied, shared group gets an override in the element's own group: the shared one is never changed)."""
    done = []
    for group_name, prop, pv in changes:
        target = mission if group_name == m.MISSION_GROUP else rover
        own = [g for g in target.property_value_groups if g.name == group_name]
        group = own[0] if own else target.property_value_groups.create(name=group_name)
        _set_input_pv(group, pv, m.param_description(group_name, prop))
        done.append("%s.%s = %s on '%s'" % (group_name, prop, pv.value, _label(target)))
    return done


def optimize_component(model_path, component=None, maximize=(), minimize=(), constraints=(), factors=(),
                       use_thresholds=True, budget_cases=None, budget_rover_steps=None, seed=None, algorithm=None,
                       batch=None, reevaluate_rovers=None, apply_design=False, client=None, local=False,
                       study_id=None, mission=None, layer=None, uuid=None, timeout_s=None, log=print, progress=None):
    """``tumbleweed capella optimize``: read the model (and its ``SwarmSim.OptimizationSetup``, which the
    arguments override), check every option, check the model is writable, run the optimisation study
    (on the service, ``local`` in this process, or take the result of ``study_id``), then write
    ``SwarmSim.Optimization`` (and, with ``apply_design``, the recommended values into ``SwarmSim.Design`` /
    ``SwarmSim.Mission``) and the front CSV beside the model, and save once. Returns
    ``(pvs, csv_path, applied)``."""
    from . import optimize as o

    model = open_model(model_path)
    inp = read_inputs(model, component, mission, layer, uuid)
    rover, mel = inp["rover"], inp["mission"]
    setup = o.setup_options(element_pvs(rover).groups.get(o.SETUP_GROUP), _label(rover))
    if not maximize and not minimize:  # objectives: the command line's, else the setup group's
        maximize, minimize = setup.get("maximize", []), setup.get("minimize", [])
    constraints = list(constraints or []) or setup.get("constraints", [])
    factors = list(factors or []) or setup.get("factors", [])
    budget_cases = budget_cases if budget_cases is not None else setup.get("budget_cases")
    budget_rover_steps = budget_rover_steps if budget_rover_steps is not None else setup.get("budget_rover_steps")
    seed = seed if seed is not None else setup.get("seed")
    algorithm = algorithm or setup.get("algorithm")
    reevaluate_rovers = reevaluate_rovers or setup.get("reevaluate_rovers")
    use_thresholds = use_thresholds and setup.get("use_thresholds", True)
    apply_design = apply_design or setup.get("apply_design", False)
    objs, cons, facs = o.parse_options(maximize, minimize, constraints, factors, inp["thresholds"], inp["params"],
                                       budget_cases, budget_rover_steps, algorithm, use_thresholds)
    spec = o.build_spec(inp["params"], objs, cons, facs, budget_cases, budget_rover_steps, seed, algorithm, batch,
                        reevaluate_rovers, name="capella optimize %s" % _label(rover))
    check_writable(model_path)
    log("model %s: component '%s', mission element '%s'" % (model_path, _label(rover), _label(mel)))
    log("optimising %s over %s subject to %s, budget %d cases" % (
        ", ".join("%s %s" % (x.sense, x.label) for x in objs), ", ".join(o._factor_text(f) for f in facs),
        ", ".join("%s %s %g" % (c.label, c.op, c.value) for c in cons) or "no constraints",
        spec["design"]["budget"]["cases"]))
    progress = progress or Progress(log)
    client = client or (None if local else ServiceClient())
    hint = None
    if local:
        from sim_core.studies import StudyError

        progress.phase("optimising in this process")
        try:
            result = run_optimization_local(spec, log)
        except StudyError as exc:
            raise InputRejected("the optimisation study was refused:\n%s"
                                % "\n".join(_study_errors(exc.errors, objs, cons, facs, inp["origin"]))) from None
        finally:
            progress.end()
        prov = local_provenance(spec)
    else:
        if study_id is None:
            progress.phase("submitting the study to %s" % client.base_url)
            try:
                sub = client.submit_study(spec)
            except ProblemError as exc:
                if exc.status == 422:
                    raise InputRejected(("the service refused the optimisation study (HTTP 422):\n%s" % "\n".join(
                        _study_errors(exc.errors, objs, cons, facs, inp["origin"]))) if exc.errors else str(exc)) \
                        from None
                raise
            study_id = sub["id"]
            progress.note("study %s: %s" % (study_id, o.dashboard_url(client.base_url, study_id)))
        import shlex

        hint = "tumbleweed capella optimize %s --uuid %s --study %s (with the same options)" % (
            shlex.quote(os.fspath(model_path)), rover.uuid, study_id)
        from .client import StudyFailed, StudyTimeout

        try:
            client.wait_study(study_id, timeout_s=timeout_s, progress=_study_progress(progress))
            result = client.study_result(study_id)
        except StudyTimeout as exc:
            raise OptimizationFailed("%s; write its result into the model later with\n  %s" % (exc, hint)) from None
        except StudyFailed as exc:
            raise OptimizationFailed(str(exc)) from None
        finally:
            progress.end()
        prov = {"mode": "service", "study_id": study_id, "service_url": client.base_url}
        sprov = result.get("provenance") or (result.get("optimization") or {}).get("provenance") or {}
        prov["code_version"] = sprov.get("sim_core_version") or sprov.get("code_version")
        prov["code_commit"] = sprov.get("code_commit") or sprov.get("commit")
        prov["timestamp"] = result.get("finished_at")
    opt = result.get("optimization")
    if not isinstance(opt, dict):
        raise OptimizationFailed("the study result has no 'optimization' block (is it an optimisation study?)")
    failed = o.all_failed(opt, result.get("table"))
    if failed:
        raise OptimizationFailed(failed)
    csv_name = _front_csv_path(model_path, rover)
    values = o.recommended_values(opt, facs) if o.is_feasible(opt) else {}
    applied = []
    if apply_design and values:
        applied = _apply_design(rover, mel, o.design_changes(values, facs))
    pvs = o.optimization_pvs(opt, objs, cons, facs, prov, csv_name, applied=bool(applied))
    own = [g for g in rover.property_value_groups if g.name == o.OPT_GROUP]
    stale = [pv.name for pv in own[0].property_values] if own else []
    group = write_group(rover, o.OPT_GROUP, pvs, absent=stale, describe=o.describe)
    _set_description(group, "Written by `tumbleweed capella optimize`: the recommended design, its results with "
                            "intervals, the front CSV and provenance (SwarmSim.Design is changed only with "
                            "--apply-design)")
    csv_path = os.path.join(os.path.dirname(os.path.abspath(os.fspath(model_path))), csv_name)
    _save_with_csv(model, model_path, csv_path, o.front_csv(opt, objs, cons, facs),
                   hint if prov["mode"] == "service" else None, prov["study_id"])
    log("wrote %d values to %s on '%s'%s, the front (%d points) to %s, and saved the model" % (
        len(pvs), o.OPT_GROUP, _label(rover), (" and " + "; ".join(applied)) if applied else "",
        len(opt.get("front") or []), csv_path))
    if apply_design and not values:
        log("no feasible design: SwarmSim.Design was not changed (the least infeasible one is in %s)" % o.OPT_GROUP)
    return pvs, csv_path, applied


def _save_with_csv(model, model_path, csv_path, text, hint=None, study_id=None):
    """Write the front CSV (atomically), then save the model; a failed save also puts the CSV's earlier
    bytes back (or removes it), so the folder is as before."""
    old = None
    if os.path.exists(csv_path):
        with open(csv_path, "rb") as fh:
            old = fh.read()
    tmp = csv_path + ".tmp"
    try:
        with open(tmp, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
        os.replace(tmp, csv_path)
    except OSError as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise WriteFailed("cannot write the front CSV %s: %s" % (csv_path, exc)) from None
    try:
        save_model(model, model_path)
    except WriteFailed as exc:
        if old is None:
            os.remove(csv_path)
        else:
            with open(csv_path, "wb") as fh:
                fh.write(old)
        msg = str(exc)
        if hint:
            msg += "\nthe study %s succeeded; its result stays on the service; write it into the model later " \
                   "with:\n  %s" % (study_id, hint)
        raise WriteFailed(msg, study_id) from None
