"""capella_bridge without the service: the mapping table, type checks, results, the button script.

Real capellambse on copies of the example model; no HTTP here (see test_capella_live.py)."""

from __future__ import annotations

import ast
import shutil
import sys
from pathlib import Path

import pytest

from capella_bridge import mapping as m
from sim_core.params import from_dict, parameter_schema

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "tumbleweed_mission"
P4C = ROOT / "capella_bridge" / "p4c" / "run_swarm_sim.py"


# ----------------------------------------------------------------------------- the table

def test_every_row_matches_the_parameter_schema():
    schema = {r["name"]: r for r in parameter_schema()}
    pytypes = {"float": "float", "int": "int", "bigint": "int", "bool": "bool", "points": "tuple", "triples": "tuple"}
    for row in m.DESIGN + m.MISSION:
        assert row.api in schema, f"{row.prop}: {row.api} is not a simulator parameter"
        sch = schema[row.api]
        assert row.unit == sch["unit"], f"{row.prop}: unit {row.unit!r} != schema {sch['unit']!r}"
        if row.type == "str":
            assert "str" in sch["type"] or "Literal" in sch["type"], (row.prop, sch["type"])
        else:
            assert pytypes[row.type] in sch["type"], (row.prop, sch["type"])


def test_capella_names_are_unique_and_plain():
    names = [r.prop for r in m.DESIGN + m.MISSION]
    assert len(names) == len(set(names))
    assert all("." not in n for n in names)
    assert len({r.prop for r in m.RESULTS}) == len(m.RESULTS)
    assert len({r.api for r in m.DESIGN + m.MISSION}) == len(m.DESIGN + m.MISSION)


def test_readme_mapping_section_is_current():
    text = (ROOT / "capella_bridge" / "README.md").read_text(encoding="utf-8")
    section = text.split("<!-- mapping:begin -->\n", 1)[1].split("<!-- mapping:end -->", 1)[0]
    assert section == m.markdown_tables(), "regenerate with: python -m capella_bridge.mapping"


@pytest.mark.parametrize("path", ["capella_bridge/mapping.py", "capella_bridge/client.py", "capella_bridge/__init__.py",
                                  "capella_bridge/p4c/run_swarm_sim.py"])
def test_python4capella_side_imports_only_the_standard_library(path):
    tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: inside capella_bridge
                continue
            mods = [node.module]
        else:
            continue
        for mod in mods:
            top = mod.split(".")[0]
            if top == "simplified_api":  # under `if False:` for PyDev only
                continue
            assert top in sys.stdlib_module_names or top in ("__future__", "capella_bridge"), f"{path} imports {mod}"


# ----------------------------------------------------------------------------- request building

def _elem(label, **groups):
    return m.ElementPVs(label, {g.replace("_", "."): pvs for g, pvs in groups.items()})


DESIGN_OK = [m.PV("mass_kg", "Float", 20.0), m.PV("radius_m", "Integer", 3), m.PV("drag_coefficient", "Float", 1.3),
             m.PV("rolling_friction", "Float", 0.05)]
MISSION_OK = [m.PV("n_rovers", "Integer", 5), m.PV("duration_sols", "Float", 2.0),
              m.PV("lifetime_model", "Enumeration", "exponential"), m.PV("targets", "String", "-5,137,20; 10,20,5"),
              m.PV("seed", "String", "9000000000"), m.PV("planet.gravity_ms2", "Float", 3.71)]


def test_build_request_nests_and_types_values():
    params, origin = m.build_request(_elem("Rover", SwarmSim_Design=DESIGN_OK), _elem("Mission", SwarmSim_Mission=MISSION_OK))
    assert params["rover"] == {"mass_kg": 20.0, "radius_m": 3.0, "drag_coefficient": 1.3, "rolling_friction": 0.05}
    assert params["mission"] == {"n_rovers": 5, "duration_sols": 2.0, "lifetime": {"model": "exponential"}}
    assert params["metrics"]["reachability"]["targets"] == [[-5.0, 137.0, 20.0], [10.0, 20.0, 5.0]]
    assert params["seed"] == 9000000000 and params["planet"] == {"gravity_ms2": 3.71}
    assert origin["rover.radius_m"] == ("Rover", "SwarmSim.Design", "radius_m")
    from_dict(params)  # the simulator accepts it


@pytest.mark.parametrize("design,mission,prop,words", [
    ([p for p in DESIGN_OK if p.name != "mass_kg"], MISSION_OK, "mass_kg", "missing"),
    ([m.PV("mass_kg", "String", "twenty")] + DESIGN_OK[1:], MISSION_OK, "mass_kg", "expected a FloatPropertyValue"),
    ([m.PV("mass_kg", "Boolean", True)] + DESIGN_OK[1:], MISSION_OK, "mass_kg", "expected a FloatPropertyValue"),
    ([m.PV("mass_kg", "Float", float("nan"))] + DESIGN_OK[1:], MISSION_OK, "mass_kg", "finite"),
    (DESIGN_OK, [m.PV("n_rovers", "Float", 5.0)] + MISSION_OK[1:], "n_rovers", "expected an IntegerPropertyValue"),
    (DESIGN_OK, MISSION_OK + [m.PV("lifetime_model", "String", "fixed")], "lifetime_model", "twice"),
    (DESIGN_OK + [m.PV("mass_kgg", "Float", 1.0)], MISSION_OK, "mass_kgg", "unknown property"),
    (DESIGN_OK + [m.PV("n_rovers", "Integer", 3)], MISSION_OK, "n_rovers", "belongs in group 'SwarmSim.Mission'"),
    (DESIGN_OK, MISSION_OK + [m.PV("relays", "String", "1,2,3")], "relays", "lat,lon"),
    (DESIGN_OK, MISSION_OK + [m.PV("start_utc", "String", "  ")], "start_utc", "empty"),
])
def test_bad_property_values_name_element_and_property(design, mission, prop, words):
    with pytest.raises(m.ModelError) as ei:
        m.build_request(_elem("Tumbleweed Rover", SwarmSim_Design=design), _elem("Mission", SwarmSim_Mission=mission))
    msg = str(ei.value)
    assert f"property '{prop}'" in msg and words in msg
    assert "element 'Tumbleweed Rover'" in msg or "element 'Mission'" in msg


def test_missing_group_is_named():
    with pytest.raises(m.ModelError, match="element 'R'.*no property-value group 'SwarmSim.Design'"):
        m.build_request(_elem("R"), _elem("M", SwarmSim_Mission=MISSION_OK))


# ----------------------------------------------------------------------------- results and thresholds

RESULT = {"id": "0123456789abcdef0123456789abcdef", "provenance": {"code_version": "1.2.3"},
          "statistics": {"distance_km": {"avg": 123.456789012, "min": 1.0, "max": 2e40, "ci95_low": float("nan"),
                                         "ci95_high": 3.0, "n": 5},
                         "lifetime_sols": {"avg": 2.0001, "min": 2.0}, "fraction_of_rovers_that_moved": 0.6,
                         "rover_steps": 2**40, "total_distance_km": 617.28},
          "metrics": {"reachability": {"targets": [{"fraction": 0.4}]}}}


def test_results_are_32_bit_safe_and_stale_names_reported():
    pvs, absent = m.results_to_pvs(RESULT, [])
    got = {p.name: p for p in pvs}
    assert got["run_id"] == m.PV("run_id", "String", RESULT["id"])
    assert got["distance_km_avg"].value == 123.4568  # 7 significant digits
    assert got["distance_km_max"].value == m.FLOAT32_MAX  # clamped
    assert "distance_km_ci95_low" in absent  # NaN is not written
    assert got["rover_steps"] == m.PV("rover_steps", "String", str(2**40))
    assert got["n_rovers"] == m.PV("n_rovers", "Integer", 5)
    assert got["reach_target1_fraction"].value == 0.4
    assert got["status"].value == "NO_THRESHOLDS" and "pass" in absent and "coverage_km2" in absent
    assert got["timestamp"].kind == "String" and got["timestamp"].value.endswith("+00:00")


def test_thresholds_pass_fail_and_unknown_names():
    th = m.read_thresholds([_elem("M", SwarmSim_Thresholds=[m.PV("min_distance_km_avg", "Float", 100.0),
                                                             m.PV("max_fraction_moved", "Integer", 1)])])
    pvs, _ = m.results_to_pvs(RESULT, th)
    got = {p.name: p.value for p in pvs}
    assert got["status"] == "PASS" and got["pass"] is True
    th = m.read_thresholds([_elem("M", SwarmSim_Thresholds=[m.PV("min_distance_km_avg", "Float", 200.0),
                                                             m.PV("min_coverage_km2", "Float", 1.0)])])
    got = {p.name: p.value for p in m.results_to_pvs(RESULT, th)[0]}
    assert got["status"] == "FAIL" and got["pass"] is False
    assert "distance_km_avg = 123.457 < min 200" in got["status_detail"] and "coverage_km2 not computed" in got["status_detail"]
    with pytest.raises(m.ModelError, match="property 'min_distance'"):
        m.read_thresholds([_elem("M", SwarmSim_Thresholds=[m.PV("min_distance", "Float", 1.0)])])


def test_locate_field_points_back_into_the_model():
    origin = {"rover.radius_m": ("Rover", "SwarmSim.Design", "radius_m")}
    assert m.locate_field("rover.radius_m", origin) == "element 'Rover', group 'SwarmSim.Design', property 'radius_m'"
    assert "property 'n_rovers' of group 'SwarmSim.Mission'" in m.locate_field("mission.n_rovers", origin)


# ----------------------------------------------------------------------------- the example model (capellambse)

@pytest.fixture()
def example(tmp_path):
    dst = tmp_path / "model"
    shutil.copytree(EXAMPLE, dst)
    return dst / "tumbleweed_mission.aird"


def test_example_model_reads_into_valid_parameters(example):
    from capella_bridge import mbse_adapter as a

    inp = a.read_inputs(a.open_model(example), "Tumbleweed Rover")
    assert inp["mission"].name == "Tumbleweed Swarm Mission"
    p = from_dict(inp["params"])
    assert p.rover.mass_kg == 20.0 and p.mission.n_rovers == 50 and p.mission.spawn.model == "landing_site"
    assert {(t, s) for t, s, _, _ in inp["thresholds"]} == {("distance_km_avg", "min"), ("fraction_moved", "min")}
    for f in ("LICENSE-Apache-2.0.txt", "tumbleweed_mission.capella.license", "SOURCE.md", "MODIFICATIONS.md"):
        assert (EXAMPLE / f).is_file()


def test_unknown_component_lists_candidates(example):
    from capella_bridge import mbse_adapter as a

    with pytest.raises(m.BridgeError, match="no PhysicalComponent named 'Nope'.*'Tumbleweed Rover'"):
        a.find_component(a.open_model(example), "Nope")


# ----------------------------------------------------------------------------- the button script

def test_button_header_and_transaction_order():
    src = P4C.read_text(encoding="utf-8")
    head = src.split("'''", 1)[0]
    assert "# script-type          : Python" in head
    assert "# popup                : enableFor(org.polarsys.capella.core.data.pa.PhysicalComponent)" in head
    assert "# toolbar              : capella.project.explorer" in head
    compile(src, str(P4C), "exec")
    body = src.split("def main():", 1)[1]
    i_run, i_tx = body.index("c.run("), body.index("model.start_transaction()")
    assert i_run < i_tx and body.count("start_transaction") == 1  # nothing open while waiting
    assert body.index("model.commit_transaction()") < body.index("model.save()")
    assert "mapping.build_request(" in body and "mapping.results_to_pvs(" in body
