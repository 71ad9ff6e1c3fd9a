# name                 : Run Swarm Simulation
# script-type          : Python
# description          : Send the rover's SwarmSim.Design (and the mission's SwarmSim.Mission) to the Tumbleweed swarm simulation service and write SwarmSim.Results back
# popup                : enableFor(org.polarsys.capella.core.data.pa.PhysicalComponent)
# toolbar              : capella.project.explorer
'''
Python4Capella button for the Tumbleweed swarm simulation service.

Select the rover PhysicalComponent (Project Explorer or a diagram) and choose
"Run Swarm Simulation" from its context menu or the Project Explorer toolbar.

What it does (see capella_bridge/README.md):
  1. reads SwarmSim.Design on the selected component and SwarmSim.Mission / SwarmSim.Thresholds on
     the nearest owner that has them -- no transaction is open while reading or waiting;
  2. checks types and presence (an error names the element and the property; nothing is written);
  3. POSTs the parameters to the service and polls it (progress on the console);
  4. writes SwarmSim.Results in ONE short write transaction, then saves the model.

Set-up (once):
  * pip install --no-deps -e /path/to/tumbleweed  into the Python interpreter Python4Capella uses
    (capella_bridge.client and capella_bridge.mapping need only the standard library), or set
    TUMBLEWEED_BRIDGE_PATH to the repository folder that contains capella_bridge/;
  * TUMBLEWEED_URL (default http://127.0.0.1:8000) and TUMBLEWEED_API_KEY if the service has a key,
    in the environment Capella is started from;
  * add this folder under Preferences > Scripting > Script Locations.

Standard library only. All model calls stay on this (the script's) thread: EMF transactions are
thread-owned and Py4J maps each Python thread to its own Java thread.
'''

include('workspace://Python4Capella/simplified_api/capella.py')
if False:
    from simplified_api.capella import *

import os
import sys

try:
    from capella_bridge import mapping, client as service
except ImportError:
    _path = os.environ.get('TUMBLEWEED_BRIDGE_PATH')
    if not _path:
        raise ImportError('capella_bridge is not importable: pip install --no-deps -e <repository> into the '
                          'Python4Capella interpreter, or set TUMBLEWEED_BRIDGE_PATH to the repository folder')
    sys.path.insert(0, _path)
    from capella_bridge import mapping, client as service

TIMEOUT_S = float(os.environ.get('TUMBLEWEED_TIMEOUT_S', '1800'))

_KIND = {'FloatPropertyValue': 'Float', 'IntegerPropertyValue': 'Integer', 'StringPropertyValue': 'String',
         'BooleanPropertyValue': 'Boolean', 'EnumerationPropertyValue': 'Enumeration'}


def _label(elem):
    return elem.get_name() or elem.get_id()


def _pv_record(pv):
    kind = _KIND.get(pv.get_kind(), pv.get_kind())
    value = pv.get_value()
    if kind == 'Enumeration':
        value = None if value is None else value.getName()   # an EnumerationPropertyLiteral (Java object)
    elif kind == 'Float' and value is not None:
        value = float(value)
    elif kind == 'Integer' and value is not None:
        value = int(value)
    elif kind == 'Boolean' and value is not None:
        value = bool(value)
    return mapping.PV(pv.get_name(), kind, value)


def _groups(elem):
    out = {}
    for g in elem.get_owned_property_value_groups():
        out.setdefault(g.get_name(), []).append(g)
    return out


def element_pvs(elem):
    groups = {}
    for name, gs in _groups(elem).items():
        if name is None or not name.startswith('SwarmSim.'):
            continue
        if len(gs) > 1:
            raise mapping.ModelError(_label(elem), None, "has %d property-value groups named '%s'" % (len(gs), name))
        groups[name] = [_pv_record(pv) for pv in gs[0].get_owned_property_values()]
    return mapping.ElementPVs(_label(elem), groups)


def find_mission(rover, se):
    if mapping.MISSION_GROUP in _groups(rover):
        return rover
    e = rover.get_container()
    while e is not None:
        if isinstance(e, CapellaElement) and mapping.MISSION_GROUP in _groups(e):
            return e
        e = e.get_container()
    owners = [g.get_container() for g in se.get_all_contents_by_type(PropertyValueGroup)
              if g.get_name() == mapping.MISSION_GROUP]
    if len(owners) == 1:
        return owners[0]
    if not owners:
        raise mapping.ModelError(_label(rover), None, "no element has a property-value group '%s'" % mapping.MISSION_GROUP)
    raise mapping.BridgeError("several elements have a '%s' group: keep one" % mapping.MISSION_GROUP)


def write_results(rover, pvs, absent):
    '''Inside the write transaction: create/update SwarmSim.Results on the rover.'''
    gs = _groups(rover).get(mapping.RESULTS_GROUP)
    if gs:
        group = gs[0]
    else:
        group = PropertyValueGroup()
        group.set_name(mapping.RESULTS_GROUP)
        rover.get_owned_property_value_groups().add(group)
    existing = dict((pv.get_name(), pv) for pv in group.get_owned_property_values())
    owned = group.get_owned_property_values()
    names = set(r.name for r in pvs)
    for rec in pvs:
        cls = rec.kind + 'PropertyValue'
        old = existing.get(rec.name)
        if old is not None and old.get_kind() == cls:
            old.set_value(rec.value)
            continue
        if old is not None:
            owned.remove(old)
        pv = PropertyValue(None, cls)
        pv.set_name(rec.name)
        pv.set_value(rec.value)
        owned.add(pv)
    for name in absent:
        if name in existing and name not in names:
            owned.remove(existing[name])


def open_model(elem):
    aird_path = '/' + CapellaPlatform.getModelPath(elem)
    try:                       # Python4Capella >= 1.2: CapellaModel(); open(path)
        model = CapellaModel()
        model.open(aird_path)
    except TypeError:          # older builds: CapellaModel(path)
        model = CapellaModel(aird_path)
    return model


def main():
    java_sel = CapellaPlatform.getFirstSelectedElement()
    if java_sel is None:
        print('Run Swarm Simulation: select the rover PhysicalComponent first')
        return
    cls = EObject.get_class(java_sel)
    rover = cls(java_sel) if cls is not None else None
    if not isinstance(rover, PhysicalComponent):
        print('Run Swarm Simulation: the selection is not a PhysicalComponent')
        return
    model = open_model(rover)
    se = model.get_system_engineering()

    # 1-2. read and check, no transaction open
    try:
        mission = find_mission(rover, se)
        rpv = element_pvs(rover)
        mpv = rpv if mission.get_id() == rover.get_id() else element_pvs(mission)
        params, origin = mapping.build_request(rpv, mpv)
        thresholds = mapping.read_thresholds([mpv, rpv] if mpv is not rpv else [rpv])
    except mapping.BridgeError as exc:
        print('Run Swarm Simulation: %s -- nothing was written' % exc)
        return
    print("Run Swarm Simulation: '%s' (mission element '%s')" % (_label(rover), _label(mission)))

    # 3. the service, still no transaction (the UI stays responsive while we wait)
    c = service.ServiceClient(timeout_s=TIMEOUT_S)
    print('service: %s' % c.base_url)
    try:
        result = c.run(params, progress=lambda r: print(service.progress_line(r)))
    except service.ProblemError as exc:
        print('Run Swarm Simulation: %s' % exc)
        for e in exc.errors:
            print('  -> %s: %s' % (mapping.locate_field(e.get('field'), origin), e.get('message')))
        print('nothing was written')
        return
    except service.ServiceError as exc:
        print('Run Swarm Simulation: %s -- nothing was written' % exc)
        return
    pvs, absent = mapping.results_to_pvs(result, thresholds)

    # 4. one short write transaction, then save
    model.start_transaction()
    try:
        write_results(rover, pvs, absent)
    except:
        model.rollback_transaction()
        raise
    else:
        model.commit_transaction()
    model.save()
    for rec in pvs:
        print('  %s = %s' % (rec.name, rec.value))
    print('Run Swarm Simulation: %d values written to %s and the model saved' % (len(pvs), mapping.RESULTS_GROUP))


main()
