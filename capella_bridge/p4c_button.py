"""The Python4Capella buttons' code (standard library only): "Run Swarm Simulation" and "Init Swarm Simulation".

``p4c/run_swarm_sim.py`` and ``p4c/init_swarm_sim.py`` are thin EASE scripts: they include Python4Capella's
``simplified_api/capella.py`` and call :func:`run` / :func:`init` with their globals (``api``), through which
this module reaches the simplified-API classes (``EObject``, ``PropertyValue``, ``CapellaPlatform`` ...).
It reads and writes the model only through that API, and maps values with the SAME :mod:`mapping`
functions as the headless path (``read_pv`` rounding, ``merge_groups`` precedence, ``read_inputs``,
``results_to_pvs``), so both paths send identical parameters for the same model.

Capella cannot run on the development machine: the tests run this code with capellambse standing in for
Capella behind the simplified-API calls (``tests/p4c_shim.py``); the service, HTTP, mapping and file
handling are real there.

Every model call stays on the script's thread (EMF transactions are thread-owned; Py4J maps each Python
thread to its own Java thread), and no transaction is open while the service computes.
"""

from __future__ import annotations

import os

from . import client as service
from . import mapping, safety

__all__ = ["run", "init", "optimize", "read_inputs", "element_pvs", "find_mission", "ACCEPTED", "layer_of"]

#: simplified-API class name -> Arcadia level; Python4Capella's ``EObject.get_class`` returns these for
#: components and actors (``PhysicalSystem`` / ``PhysicalActor`` are NOT PhysicalComponent subclasses).
ACCEPTED = {"System": "sa", "SystemActor": "sa", "SystemComponent": "sa",
            "LogicalSystem": "la", "LogicalComponent": "la", "LogicalActor": "la",
            "PhysicalSystem": "pa", "PhysicalComponent": "pa", "PhysicalActor": "pa", "BehaviorPC": "pa", "NodePC": "pa"}

_KIND = {"FloatPropertyValue": "Float", "IntegerPropertyValue": "Integer", "StringPropertyValue": "String",
         "BooleanPropertyValue": "Boolean", "EnumerationPropertyValue": "Enumeration"}

TITLE, INIT_TITLE, OPT_TITLE = "Run Swarm Simulation", "Init Swarm Simulation", "Optimize Swarm Design"


def layer_of(elem):
    """``sa`` | ``la`` | ``pa`` for an accepted element, else ``None``."""
    for cls in type(elem).__mro__:
        if cls.__name__ in ACCEPTED:
            return ACCEPTED[cls.__name__]
    return None


def _label(elem):
    return elem.get_name() or elem.get_id()


def _literal_name(v):
    """An EnumerationPropertyValue's value: the wrapper has ``get_name()``; a raw Java literal ``getName()``."""
    for attr in ("get_name", "getName"):
        f = getattr(v, attr, None)
        if callable(f):
            return f()
    return str(v)


def _pv_record(pv, source=None):
    kind = _KIND.get(pv.get_kind(), pv.get_kind())
    value = pv.get_value()
    if kind == "Enumeration" and value is not None:
        value = _literal_name(value)
    elif kind == "Float" and value is not None:
        value = float(value)  # a Java float (EFloat): 1.3 arrives as 1.2999999523; read_pv rounds it
    elif kind == "Integer" and value is not None:
        value = int(value)
    elif kind == "Boolean" and value is not None:
        value = bool(value)
    return mapping.read_pv(pv.get_name(), kind, value, source)


def _own_groups(elem):
    return list(elem.get_owned_property_value_groups())


def _applied_groups(elem):
    own = {g.get_id() for g in _own_groups(elem)}
    try:
        applied = elem.get_applied_property_value_groups() or []
    except Exception:  # noqa: BLE001 - an older simplified API without the query
        applied = []
    return [g for g in applied if g.get_id() not in own]


def _source(group):
    parent = group.get_container()
    return "applied from '%s'" % (_label(parent) if parent is not None else "?")


def element_pvs(elem):
    """:class:`mapping.ElementPVs`: own and applied (PVMT) groups, merged with the headless precedence."""
    owned = [(g.get_name(), [_pv_record(pv) for pv in g.get_owned_property_values()]) for g in _own_groups(elem)]
    applied = [(g.get_name(), [_pv_record(pv, _source(g)) for pv in g.get_owned_property_values()], _source(g))
               for g in _applied_groups(elem)]
    return mapping.merge_groups(_label(elem), owned, applied)


def _group_names(elem):
    return {g.get_name() for g in _own_groups(elem)} | {g.get_name() for g in _applied_groups(elem)}


def find_mission(api, rover, se):
    """Same rule as the headless path: the component itself, its nearest owner, else the only component
    of the model with a ``SwarmSim.Mission`` group (own or applied)."""
    if mapping.MISSION_GROUP in _group_names(rover):
        return rover
    e = rover.get_container()
    while e is not None:
        if layer_of(e) and mapping.MISSION_GROUP in _group_names(e):
            return e
        e = e.get_container()
    owners = {}
    for g in se.get_all_contents_by_type(api["PropertyValueGroup"]):
        if g.get_name() != mapping.MISSION_GROUP:
            continue
        holder = g.get_container()
        holders = [holder] if holder is not None and layer_of(holder) else list(g.get_valued_elements() or [])
        for h in holders:
            if layer_of(h):
                owners.setdefault(h.get_id(), h)
    if len(owners) == 1:
        return next(iter(owners.values()))
    if not owners:
        raise mapping.ModelError(_label(rover), None, "no element has a property-value group '%s'; prepare the "
                                 "element with 'Init Swarm Simulation' (or `tumbleweed capella init`) first"
                                 % mapping.MISSION_GROUP)
    raise mapping.BridgeError("several elements have a '%s' group (%s): keep one"
                              % (mapping.MISSION_GROUP, ", ".join("'%s'" % _label(o) for o in owners.values())))


def read_inputs(api, elem, se):
    """``(mission_element, params, origin, thresholds)`` -- the same checks as the headless path."""
    mission = find_mission(api, elem, se)
    rpv = element_pvs(elem)
    mpv = rpv if mission.get_id() == elem.get_id() else element_pvs(mission)
    params, origin, thresholds = mapping.read_inputs(rpv, mpv)
    return mission, params, origin, thresholds


def _set_description(obj, text):
    if text and (obj.get_description() or "") != text:
        obj.set_description(text)
        return True
    return False


def _own_group(api, elem, name):
    for g in _own_groups(elem):
        if g.get_name() == name:
            return g, False
    group = api["PropertyValueGroup"]()
    group.set_name(name)
    elem.get_owned_property_value_groups().add(group)
    return group, True


def write_results(api, elem, pvs, absent, group_name=mapping.RESULTS_GROUP, describe=mapping.describe):
    """Inside the write transaction: create/update the element's OWN ``SwarmSim.Results`` (never a group it
    applies from a package), with unit and meaning as descriptions; stale bridge results are removed."""
    group, _ = _own_group(api, elem, group_name)
    owned = group.get_owned_property_values()
    existing = dict((pv.get_name(), pv) for pv in owned)
    names = set(r.name for r in pvs)
    for rec in pvs:
        cls = rec.kind + "PropertyValue"
        old = existing.get(rec.name)
        if old is not None and old.get_kind() == cls:
            old.set_value(rec.value)
            _set_description(old, describe(rec.name))
            continue
        if old is not None:
            owned.remove(old)
        pv = api["PropertyValue"](None, cls)
        pv.set_name(rec.name)
        pv.set_value(rec.value)
        pv.set_description(describe(rec.name))
        owned.add(pv)
    for name, pv in existing.items():
        if name not in names and (name in absent or mapping.is_result_name(name)):
            owned.remove(pv)


def _selected(api, out, title=TITLE):
    java_sel = api["CapellaPlatform"].getFirstSelectedElement()
    if java_sel is None:
        out("%s: select a component or actor (System Analysis, Logical or Physical Architecture) first" % title)
        return None
    cls = api["EObject"].get_class(java_sel)
    elem = cls(java_sel) if cls is not None else None
    if elem is None or layer_of(elem) is None:
        try:
            what = cls.__name__ if cls is not None else java_sel.eClass().getName()
        except Exception:  # noqa: BLE001 - not an EMF object
            what = type(java_sel).__name__
        out("%s: the selection is a %s; choose a system, component or actor of System Analysis, Logical or "
            "Physical Architecture" % (title, what))
        return None
    return elem


def open_model(api, elem):
    aird_path = "/" + api["CapellaPlatform"].getModelPath(elem)
    try:                       # Python4Capella >= 1.2: CapellaModel(); open(path)
        model = api["CapellaModel"]()
        model.open(aird_path)
    except TypeError:          # older builds: CapellaModel(path)
        model = api["CapellaModel"](aird_path)
    return model, aird_path


def _file_path(api, aird_path):
    """Absolute file-system path of the .aird (for the write check), or None when not resolvable."""
    try:
        p = api["CapellaPlatform"].getAbsolutePath(api["CapellaPlatform"].getWorkspaceFile(aird_path.lstrip("/")))
        return p if p and os.path.isfile(p) else None
    except Exception:  # noqa: BLE001 - not a workspace file: no check, the save reports
        return None


def _fetch_hint(path, elem, run_id):
    import shlex

    return "tumbleweed capella fetch %s --uuid %s --run %s" % (shlex.quote(path or "MODEL.aird"), elem.get_id(), run_id)


def _save(model, path):
    if path is None:
        model.save()
    else:
        safety.save_restoring(model.save, path)


def _write_transaction(model, fn):
    """One short write transaction (rollback on any error)."""
    model.start_transaction()
    try:
        fn()
    except:  # noqa: E722 - roll back whatever went wrong, then re-raise it
        model.rollback_transaction()
        raise
    else:
        model.commit_transaction()


def run(api, out=print, timeout_s=None):
    """The "Run Swarm Simulation" button. Returns the written PVs (``None`` when it stopped: the reason
    is printed, the model unchanged)."""
    elem = _selected(api, out)
    if elem is None:
        return None
    model, aird_path = open_model(api, elem)
    se = model.get_system_engineering()
    path = _file_path(api, aird_path)

    # 1-2. read and check everything, no transaction open; every problem in one message
    try:
        mission, params, origin, thresholds = read_inputs(api, elem, se)
        if path is not None:
            safety.check_writable(path)
    except (mapping.BridgeError, safety.ModelNotWritable) as exc:
        out("%s: %s\nnothing was submitted, nothing was written" % (TITLE, exc))
        return None
    out("%s: [%s] '%s' (mission element '%s')" % (TITLE, layer_of(elem), _label(elem), _label(mission)))

    # 3. the service, still no transaction (the UI stays responsive while we wait)
    c = service.ServiceClient(timeout_s=timeout_s or float(os.environ.get("TUMBLEWEED_TIMEOUT_S", "1800")))
    progress = service.Progress(out)
    progress.phase("submitting to %s" % c.base_url)
    try:
        sub = c.submit(params)
        rid = sub["id"]
        progress.note("run %s: %s" % (rid, mapping.dashboard_url(c.base_url, rid)))
        final = c.wait(rid, progress=progress)
        result = final.get("_result") or c.result(rid)
    except service.ProblemError as exc:
        out("%s: %s" % (TITLE, exc))
        for e in exc.errors:
            out("  -> %s: %s" % (mapping.locate_field(e.get("field"), origin), e.get("message")))
        out("nothing was written")
        return None
    except service.RunTimeout as exc:
        out("%s: %s\nwrite its result later with:\n  %s" % (TITLE, exc, _fetch_hint(path, elem, exc.run_id)))
        return None
    except service.ServiceError as exc:
        out("%s: %s -- nothing was written" % (TITLE, exc))
        return None
    pvs, absent = mapping.results_to_pvs(result, thresholds, service_url=c.base_url)

    # 4. one short write transaction, then save
    progress.phase("writing results")
    _write_transaction(model, lambda: write_results(api, elem, pvs, absent))
    try:
        _save(model, path)
    except Exception as exc:  # noqa: BLE001 - report the run id so the result is not lost
        cause = exc.cause if isinstance(exc, safety.SaveFailed) else exc
        out("%s: the model could not be saved (%s: %s); the run %s succeeded and its result stays on the service;"
            " write it later with:\n  %s" % (TITLE, type(cause).__name__, cause, rid, _fetch_hint(path, elem, rid)))
        return None
    finally:
        progress.end()
    for rec in pvs:
        out("  %s = %s" % (rec.name, rec.value))
    out("%s: %d values written to %s and the model saved" % (TITLE, len(pvs), mapping.RESULTS_GROUP))
    return pvs


def init(api, out=print):
    """The "Init Swarm Simulation" button: ``SwarmSim.Design`` / ``Mission`` / ``Thresholds`` on the selected
    element with the defaults and described properties; never changes an existing value (idempotent)."""
    elem = _selected(api, out, INIT_TITLE)
    if elem is None:
        return None
    model, aird_path = open_model(api, elem)
    se = model.get_system_engineering()
    path = _file_path(api, aird_path)
    try:
        mission = find_mission(api, elem, se)
        if mission.get_id() != elem.get_id() and not _is_owner(mission, elem):
            mission = elem
    except mapping.BridgeError:
        mission = elem
    try:
        if path is not None:
            safety.check_writable(path)
    except safety.ModelNotWritable as exc:
        out("%s: %s\nnothing was written" % (INIT_TITLE, exc))
        return None
    created = {}

    def edit():
        for target, group in ((elem, mapping.DESIGN_GROUP), (mission, mapping.MISSION_GROUP),
                              (mission, mapping.THRESHOLDS_GROUP)):
            have = element_pvs(target).groups.get(group)
            present = set(pv.name for pv in have or [])
            todo = [(pv, d) for pv, d in mapping.init_pvs(group) if pv.name not in present]
            if have is not None and not todo and not any(g.get_name() == group for g in _own_groups(target)):
                created[(_label(target), group)] = []
                continue
            g, _ = _own_group(api, target, group)
            _set_description(g, g.get_description() or mapping.group_description(group))
            for pv, desc in todo:
                new = api["PropertyValue"](None, pv.kind + "PropertyValue")
                new.set_name(pv.name)
                new.set_value(pv.value)
                new.set_description(desc)
                g.get_owned_property_values().add(new)
            created[(_label(target), group)] = [pv.name for pv, _ in todo]

    _write_transaction(model, edit)
    try:
        _save(model, path)
    except Exception as exc:  # noqa: BLE001
        out("%s: the model could not be saved: %s" % (INIT_TITLE, exc))
        return None
    for (who, group), names in created.items():
        out("%s on '%s': %s" % (group, who, ("added " + ", ".join(names)) if names else "nothing to add"))
    return created


def _is_owner(owner, elem):
    e = elem.get_container()
    while e is not None:
        if e.get_id() == owner.get_id():
            return True
        e = e.get_container()
    return False


# ----------------------------------------------------------------------------- optimize

def _set_input(api, elem, group_name, rec, desc):
    """Inside the transaction: one input PV into the element's OWN group (an applied shared group is never
    changed: the own value overrides it)."""
    group, _ = _own_group(api, elem, group_name)
    owned = group.get_owned_property_values()
    cls = rec.kind + "PropertyValue"
    old = next((pv for pv in owned if pv.get_name() == rec.name), None)
    if old is not None and old.get_kind() == cls:
        old.set_value(rec.value)
        return
    if old is not None:
        owned.remove(old)
    pv = api["PropertyValue"](None, cls)
    pv.set_name(rec.name)
    pv.set_value(rec.value)
    if desc:
        pv.set_description(desc)
    owned.add(pv)


def _run_local(spec):
    from .mbse_adapter import run_optimization_local

    return run_optimization_local(spec)


def optimize(api, out=print, timeout_s=None):
    """The "Optimize Swarm Design" button: the same study as ``tumbleweed capella optimize`` with the options
    of the element's ``SwarmSim.OptimizationSetup`` group (default: maximize ``distance_km_avg``, the
    thresholds as constraints, radius and mass around the design's values); the service computes it
    (``TUMBLEWEED_OPTIMIZE_LOCAL=1``: in Capella's Python, when sim_core is installed there). Writes
    ``SwarmSim.Optimization`` (and, with ``apply_design = true`` in the setup group, the recommended values
    into ``SwarmSim.Design``) in ONE transaction, the front CSV beside the model, then saves. Returns the PVs."""
    from . import optimize as o

    elem = _selected(api, out, OPT_TITLE)
    if elem is None:
        return None
    model, aird_path = open_model(api, elem)
    se = model.get_system_engineering()
    path = _file_path(api, aird_path)
    local = os.environ.get("TUMBLEWEED_OPTIMIZE_LOCAL", "") not in ("", "0")
    try:
        mission, params, origin, thresholds = read_inputs(api, elem, se)
        setup = o.setup_options(element_pvs(elem).groups.get(o.SETUP_GROUP), _label(elem))
        maximize, minimize = setup.get("maximize", []), setup.get("minimize", [])
        if not maximize and not minimize:
            maximize = ["distance_km_avg"]
        objs, cons, facs = o.parse_options(maximize, minimize, setup.get("constraints", []), setup.get("factors", []),
                                           thresholds, params, setup.get("budget_cases"),
                                           setup.get("budget_rover_steps"), setup.get("algorithm"),
                                           setup.get("use_thresholds", True), names=o.SETUP_NAMES)
        spec = o.build_spec(params, objs, cons, facs, setup.get("budget_cases"), setup.get("budget_rover_steps"),
                            setup.get("seed"), setup.get("algorithm"), None, setup.get("reevaluate_rovers"),
                            name="Capella button: %s" % _label(elem))
        if path is None:
            raise mapping.BridgeError("the model's file could not be located: the front CSV is written beside it")
        safety.check_writable(path)
    except (mapping.BridgeError, safety.ModelNotWritable) as exc:
        out("%s: %s\nnothing was submitted, nothing was written" % (OPT_TITLE, exc))
        return None
    out("%s: [%s] '%s': %s; constraints: %s" % (OPT_TITLE, layer_of(elem), _label(elem),
                                               ", ".join("%s %s" % (x.sense, x.label) for x in objs),
                                               ", ".join("%s %s %g" % (c.label, c.op, c.value) for c in cons) or "none"))
    progress = service.Progress(out)
    if local:
        progress.phase("optimising in this process")
        try:
            result = _run_local(spec)
        except ValueError as exc:  # sim_core's StudyError
            out("%s: the optimisation study was refused:" % OPT_TITLE)
            for e in getattr(exc, "errors", None) or [{"field": "", "message": str(exc)}]:
                out("  -> %s: %s" % (o.locate_study_field(e.get("field"), objs, cons, facs, origin), e.get("message")))
            out("nothing was written")
            return None
        finally:
            progress.end()
        from .mbse_adapter import local_provenance

        prov = local_provenance(spec)
    else:
        c = service.ServiceClient(timeout_s=timeout_s or float(os.environ.get("TUMBLEWEED_TIMEOUT_S", "1800")))
        progress.phase("submitting the study to %s" % c.base_url)
        try:
            sid = c.submit_study(spec)["id"]
            progress.note("study %s: %s" % (sid, o.dashboard_url(c.base_url, sid)))
            c.wait_study(sid, progress=lambda st: progress.phase("study %s: %s %s" % (
                sid, st.get("status"), st.get("status_text") or "")))
            result = c.study_result(sid)
        except service.ProblemError as exc:
            out("%s: %s" % (OPT_TITLE, exc))
            for e in exc.errors:
                out("  -> %s: %s" % (o.locate_study_field(e.get("field"), objs, cons, facs, origin), e.get("message")))
            out("nothing was written")
            return None
        except service.ServiceError as exc:
            out("%s: %s -- nothing was written" % (OPT_TITLE, exc))
            return None
        finally:
            progress.end()
        sprov = result.get("provenance") or {}
        prov = {"mode": "service", "study_id": sid, "service_url": c.base_url, "timestamp": result.get("finished_at"),
                "code_version": sprov.get("sim_core_version"), "code_commit": sprov.get("code_commit")}
    opt = result.get("optimization")
    if not isinstance(opt, dict):
        out("%s: the study result has no 'optimization' block -- nothing was written" % OPT_TITLE)
        return None
    if o.all_failed(opt, result.get("table")):
        out("%s: %s -- nothing was written" % (OPT_TITLE, o.all_failed(opt, result.get("table"))))
        return None
    folder = os.path.dirname(os.path.abspath(path))
    stem = os.path.splitext(os.path.basename(path))[0]
    import re

    csv_name = "%s.%s.optimization.csv" % (stem, re.sub(r"[^A-Za-z0-9]+", "_", _label(elem)).strip("_") or elem.get_id())
    values = o.recommended_values(opt, facs) if o.is_feasible(opt) else {}
    changes = o.design_changes(values, facs) if setup.get("apply_design") and values else []
    pvs = o.optimization_pvs(opt, objs, cons, facs, prov, csv_name, applied=bool(changes))
    stale = []
    for g in _own_groups(elem):
        if g.get_name() == o.OPT_GROUP:
            stale = [pv.get_name() for pv in g.get_owned_property_values()]

    def edit():
        write_results(api, elem, pvs, stale, group_name=o.OPT_GROUP, describe=o.describe)
        for group_name, prop, rec in changes:
            _set_input(api, mission if group_name == mapping.MISSION_GROUP else elem, group_name, rec,
                       mapping.param_description(group_name, prop))

    progress.phase("writing the optimisation result")
    csv_path = os.path.join(folder, csv_name)
    old = None
    if os.path.exists(csv_path):
        with open(csv_path, "rb") as fh:
            old = fh.read()
    _write_transaction(model, edit)
    try:
        with open(csv_path + ".tmp", "w", encoding="utf-8", newline="") as fh:
            fh.write(o.front_csv(opt, objs, cons, facs))
        os.replace(csv_path + ".tmp", csv_path)
        _save(model, path)
    except Exception as exc:  # noqa: BLE001 - put the CSV back; the study stays on the service
        for p in (csv_path + ".tmp",) + (() if old is not None else (csv_path,)):
            if os.path.exists(p):
                os.remove(p)
        if old is not None:
            with open(csv_path, "wb") as fh:
                fh.write(old)
        cause = exc.cause if isinstance(exc, safety.SaveFailed) else exc
        out("%s: the model could not be saved (%s: %s)%s" % (
            OPT_TITLE, type(cause).__name__, cause, "" if local else "; the study %s succeeded, write it later "
            "with:\n  tumbleweed capella optimize %s --uuid %s --study %s" % (prov["study_id"], path, elem.get_id(),
                                                                            prov["study_id"])))
        return None
    finally:
        progress.end()
    for rec in pvs:
        out("  %s = %s" % (rec.name, rec.value))
    for group_name, prop, rec in changes:
        out("  applied: %s.%s = %s" % (group_name, prop, rec.value))
    out("%s: %d values written to %s, the front to %s, and the model saved" % (OPT_TITLE, len(pvs), o.OPT_GROUP,
                                                                              csv_path))
    return pvs
