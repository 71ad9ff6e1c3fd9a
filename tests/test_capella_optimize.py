"""``tumbleweed capella optimize`` and the "Optimize Swarm Design" button on real Capella models.

The shipped example (``examples/tumbleweed_mission``, component "Tumbleweed Rover") and capellambse's test
models (tests/data/capella) are copied to tmp_path and cut down to a run of seconds (3 rovers, 1 sol);
the optimisation runs ``--local`` (sim_core's ``run_optimization`` with ``LocalSimulationModel``, the real
simulation) with a budget of a few cases. The button runs through tests/p4c_shim.py (capellambse standing
in for Capella) with ``TUMBLEWEED_OPTIMIZE_LOCAL=1``.
"""

from __future__ import annotations

import ast
import csv
import os
import subprocess
import sys

import capellambse
import pytest

from capella_bridge import mapping as m
from capella_bridge import mbse_adapter as a
from capella_bridge import optimize as o
from capella_bridge._live_service import free_port
from capella_models import ROOT, digest, model_copy, pvmt_shared
from p4c_shim import run_script
from sim_core.cli import main as tumbleweed

pytestmark = pytest.mark.timeout(300)

ROVER = "Tumbleweed Rover"
MISSION = "Tumbleweed Swarm Mission"
BUTTON = ROOT / "capella_bridge" / "p4c" / "optimize_swarm_sim.py"
TINY = ["--budget-cases", "5", "--reevaluate-rovers", "4", "--seed", "3", "--local"]


def _example(tmp_path):
    """The shipped example, cut to 3 rovers and 1 sol (its thresholds and design as shipped)."""
    aird = model_copy("example", tmp_path)
    model = capellambse.MelodyModel(str(aird))
    g = model.pa.all_components.by_name(MISSION).property_value_groups.by_name(m.MISSION_GROUP)
    g.property_values.by_name("n_rovers").value = 3
    g.property_values.by_name("duration_sols").value = 1.0
    model.save()
    return aird


def _groups(aird, name=ROVER, layer="pa", uuid=None):
    model = capellambse.MelodyModel(str(aird))
    elem = model.by_uuid(uuid) if uuid else getattr(model, layer).all_components.by_name(name)
    return {g.name: {pv.name: pv for pv in g.property_values} for g in elem.property_value_groups}


def _csv(aird, opt):
    path = aird.parent / opt["front_csv"].value  # recorded relative to the model's folder
    with open(path, newline="", encoding="utf-8") as fh:
        return path, list(csv.DictReader(fh))


def _head():
    return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip()


# ----------------------------------------------------------------------------- the shipped example

def test_example_recommendation_written_design_unchanged_then_applied(tmp_path, capsys):
    aird = _example(tmp_path)
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                       *TINY]) == 0
    out = capsys.readouterr()
    g = _groups(aird)
    opt, design = g[o.OPT_GROUP], g[m.DESIGN_GROUP]
    # the shipped thresholds (min distance 50 km, min fraction moved 0.8) became the constraints
    assert opt["constraints"].value == "distance_km_avg >= 50; fraction_moved >= 0.8"
    assert opt["objectives"].value == "maximize distance_km_avg"
    assert opt["status"].value == "RECOMMENDED", opt["why"].value
    # default factors: radius and mass around the design's 2.5 m / 20 kg, and the recommendation inside them
    assert opt["factors"].value == "radius_m 1.667..3.75; mass_kg 13.33..30"
    r, mass = opt["recommended.radius_m"].value, opt["recommended.mass_kg"].value
    assert 1.667 <= r <= 3.75 and 13.33 <= mass <= 30
    assert type(opt["recommended.radius_m"]).__name__ == "FloatPropertyValue"
    # a recommended design is feasible: its re-evaluated values meet both thresholds, inside their interval
    d = opt["response.distance_km_avg"].value
    assert d >= 50.0 and opt["response.fraction_moved"].value >= 0.8
    assert opt["response.distance_km_avg.low"].value <= d <= opt["response.distance_km_avg.high"].value
    assert opt["why"].value and opt["n_evaluations"].value >= 5 and opt["front_size"].value >= 1
    # provenance as `capella run`: code version and commit, the study id, when
    assert opt["mode"].value == "local" and opt["study_id"].value.startswith("local-")
    assert opt["code_commit"].value == _head() and opt["code_version"].value
    assert opt["timestamp"].value.startswith("20") and opt["design_applied"].value is False
    assert str(opt["recommended.radius_m"].description).startswith("[m] recommended value of radius_m")
    # the user's design is untouched without --apply-design
    assert design["radius_m"].value == 2.5 and design["mass_kg"].value == 20.0
    # the front CSV beside the model, its recommended row = the model's values
    path, rows = _csv(aird, opt)
    assert path.parent == aird.parent and str(path) in out.out
    assert len(rows) == opt["front_size"].value
    rec = [row for row in rows if row["recommended"] == "True"]
    assert len(rec) == 1 and int(rec[0]["index"]) == opt["recommended_index"].value
    assert m.f32(float(rec[0]["radius_m"])) == r and m.f32(float(rec[0]["distance_km_avg"])) == d
    assert not [p for p in aird.parent.iterdir() if p.name.endswith(".tmp")]

    # the same study with --apply-design: the same recommendation (seeded), now also in SwarmSim.Design
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                       "--apply-design", *TINY]) == 0
    g2 = _groups(aird)
    opt2, design2 = g2[o.OPT_GROUP], g2[m.DESIGN_GROUP]
    assert opt2["recommended.radius_m"].value == r and opt2["design_applied"].value is True
    assert design2["radius_m"].value == r and design2["mass_kg"].value == mass
    assert design2["radius_m"].uuid == design["radius_m"].uuid  # updated in place, not duplicated
    assert set(opt2) == set(opt) and opt2["status"].uuid == opt["status"].uuid  # one group, rewritten in place
    assert "applied: SwarmSim.Design.radius_m = %s on 'Tumbleweed Rover'" % r in capsys.readouterr().out


def test_apply_design_puts_a_mission_factor_into_the_mission_element(tmp_path):
    aird = _example(tmp_path)
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "total_distance_km",
                       "--factor", "n_rovers=3,4", "--factor", "rover.radius_m=2:3", "--apply-design", *TINY]) == 0
    opt = _groups(aird)[o.OPT_GROUP]
    assert opt["status"].value == "RECOMMENDED" and opt["design_applied"].value is True
    n = opt["recommended.n_rovers"].value
    assert type(opt["recommended.n_rovers"]).__name__ == "IntegerPropertyValue" and n in (3, 4)
    mission = _groups(aird, MISSION)[m.MISSION_GROUP]  # n_rovers is a SwarmSim.Mission property of the PA root
    assert mission["n_rovers"].value == n and type(mission["n_rovers"]).__name__ == "IntegerPropertyValue"
    design = _groups(aird)[m.DESIGN_GROUP]
    assert design["radius_m"].value == opt["recommended.radius_m"].value and 2 <= design["radius_m"].value <= 3
    assert "n_rovers" not in design  # a mission parameter never lands in the rover's design group


def test_no_feasible_design_is_reported_and_never_applied(tmp_path, capsys):
    aird = _example(tmp_path)
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                       "--constraint", "distance_km_avg >= 100000", "--apply-design", *TINY]) == 0
    g = _groups(aird)
    opt, design = g[o.OPT_GROUP], g[m.DESIGN_GROUP]
    # the optimiser still names its least infeasible design; the model says it is not feasible
    assert opt["status"].value == "NO_FEASIBLE_DESIGN" and opt["feasible"].value is False
    assert "least infeasible" in opt["why"].value and opt["n_feasible"].value == 0
    assert opt["design_applied"].value is False
    assert design["radius_m"].value == 2.5 and design["mass_kg"].value == 20.0  # --apply-design did nothing
    assert "no feasible design: SwarmSim.Design was not changed" in capsys.readouterr().err


# ----------------------------------------------------------------------------- a capellambse test model

def test_capellambse_model_two_objectives_front_and_constraint(tmp_path):
    aird = model_copy("test-7.0", tmp_path)
    assert tumbleweed(["capella", "init", str(aird), "--component", "Card 1 OS", "--layer", "pa"]) == 0
    model = capellambse.MelodyModel(str(aird))
    elem = model.pa.all_components.by_name("Card 1 OS")
    mission = elem.property_value_groups.by_name(m.MISSION_GROUP)
    mission.property_values.by_name("n_rovers").value = 3
    mission.property_values.by_name("metrics_enabled").value = False
    mission.property_values.create("FloatPropertyValue", name="duration_sols", value=1.0)
    limits = elem.property_value_groups.by_name(m.THRESHOLDS_GROUP)
    limits.property_values.create("FloatPropertyValue", name="max_max_speed_ms_max", value=1000.0)
    model.save()
    uuid = elem.uuid
    before = {pv.name: pv.value for pv in _groups(aird, uuid=uuid)[m.DESIGN_GROUP].values()}
    assert tumbleweed(["capella", "optimize", str(aird), "--component", "Card 1 OS", "--layer", "pa",
                       "--maximize", "statistics.distance_km.avg", "--minimize",
                       "statistics.max_speed_ms.max", "--constraint", "fraction_moved >= 0.5",
                       "--factor", "radius_m=1.5:3.5", "--factor", "rolling_friction=0.02,0.05,0.1", *TINY]) == 0
    g = _groups(aird, uuid=uuid)
    opt = g[o.OPT_GROUP]
    # threshold and command-line constraint, both objectives; the Design is untouched
    assert opt["constraints"].value == "max_speed_ms_max <= 1000; fraction_moved >= 0.5"
    assert opt["objectives"].value == "maximize distance_km_avg; minimize max_speed_ms_max"
    assert opt["factors"].value == "radius_m 1.5..3.5; rolling_friction in {0.02, 0.05, 0.1}"
    assert {pv.name: pv.value for pv in g[m.DESIGN_GROUP].values()} == before
    assert opt["status"].value == "RECOMMENDED", opt["why"].value
    assert 1.5 <= opt["recommended.radius_m"].value <= 3.5
    assert opt["recommended.rolling_friction"].value in (0.02, 0.05, 0.1)
    path, rows = _csv(aird, opt)
    assert path.name == "Model Test 7.0.Card_1_OS.optimization.csv" and rows
    for row in rows:  # every front point inside the factor ranges, with an interval around each response
        assert 1.5 <= float(row["radius_m"]) <= 3.5 and float(row["rolling_friction"]) in (0.02, 0.05, 0.1)
        assert float(row["distance_km_avg_low"]) <= float(row["distance_km_avg"]) <= float(row["distance_km_avg_high"])
        assert float(row["fraction_moved"]) >= 0.5 and float(row["max_speed_ms_max"]) <= 1000  # front = feasible
    assert sum(row["recommended"] == "True" for row in rows) == 1


# ----------------------------------------------------------------------------- bad options: nothing changes

@pytest.mark.parametrize("args,words", [
    (["--maximize", "statistics.nope.avg"], "--maximize statistics.nope.avg: unknown response"),
    (["--maximize", "distance_km_avg", "--constraint", "distance_km_avg = 50"],
     "--constraint distance_km_avg = 50: expected 'PATH <= VALUE' or 'PATH >= VALUE'"),
    (["--maximize", "distance_km_avg", "--constraint", "metrics.power.margin_wh_per_sol <= 3"],
     "--constraint metrics.power.margin_wh_per_sol <= 3: metrics.power.margin_wh_per_sol is a summary"),
    (["--minimize", "distance_km_avg", "--factor", "radius_m=3:1"], "--factor radius_m=3:1: needs LO < HI"),
    (["--minimize", "distance_km_avg", "--factor", "wheel_count=1:4"], "--factor wheel_count=1:4: unknown parameter"),
    ([], "--maximize/--minimize: give 1 to 3 objectives"),
], ids=["response", "constraint-syntax", "not-a-number", "range", "factor-name", "no-objective"])
def test_bad_option_exits_2_naming_it_and_leaves_the_model_byte_identical(tmp_path, capsys, args, words):
    aird = _example(tmp_path)
    before = digest(aird)
    closed = "http://127.0.0.1:%d" % free_port()  # nothing may be submitted: exit 2, not 3
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, *args, "--url", closed]) == 2
    err = capsys.readouterr().err
    assert words in err and "the model was not changed" in err and "Traceback" not in err
    assert digest(aird) == before  # no file written, none created (no CSV)


def test_every_option_problem_is_reported_at_once(tmp_path, capsys):
    aird = _example(tmp_path)
    before = digest(aird)
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "bogus",
                       "--constraint", "x < 1", "--factor", "mass_kg=a:b", "--local"]) == 2
    err = capsys.readouterr().err
    assert "3 problems with the options" in err
    for opt in ("--maximize bogus", "--constraint x < 1", "--factor mass_kg=a:b"):
        assert "  - %s: " % opt in err
    assert digest(aird) == before


def test_a_value_the_study_refuses_is_blamed_on_the_option(tmp_path, capsys):
    """Bounds live in sim_core only: radius 0 is refused by the study parser, named by the --factor."""
    aird = _example(tmp_path)
    before = digest(aird)
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                       "--factor", "radius_m=0:2", *TINY]) == 2
    err = capsys.readouterr().err
    assert "--factor radius_m=0:2: rover.radius_m: low end" in err and "the model was not changed" in err
    assert digest(aird) == before


def test_thresholds_become_constraints_unless_turned_off(tmp_path):
    aird = _example(tmp_path)
    inp = a.read_inputs(a.open_model(aird), ROVER)
    objs, cons, facs = o.parse_options(["distance_km_avg"], [], ["distance_km_avg >= 80"], [], inp["thresholds"],
                                       inp["params"])
    spec = o.build_spec(inp["params"], objs, cons, facs, 5)
    # the command line's limit on the same path and side replaces the threshold's 50
    assert spec["design"]["constraints"] == [
        {"path": "statistics.fraction_of_rovers_that_moved", "op": ">=", "value": 0.8},
        {"path": "statistics.distance_km.avg", "op": ">=", "value": 80.0}]
    assert spec["base"] == inp["params"] and spec["seed"] == 1  # the model's seed: common random numbers
    _, cons2, _ = o.parse_options(["distance_km_avg"], [], [], [], inp["thresholds"], inp["params"],
                                  use_thresholds=False)
    assert cons2 == []


# ----------------------------------------------------------------------------- write safety

def test_a_study_whose_every_evaluation_fails_exits_4_and_changes_nothing(tmp_path, capsys):
    aird = _example(tmp_path)
    before = digest(aird)
    # coverage needs the mission metrics, which this factor switches off in every candidate
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "coverage_km2",
                       "--factor", "metrics.enabled=false,false", *TINY]) == 4
    err = capsys.readouterr().err
    assert "no evaluation of the study succeeded (5 evaluated): response 'metrics.coverage.union_area_km2'" in err
    assert digest(aird) == before


def test_read_only_model_is_refused_before_the_study_runs(tmp_path):
    from test_capella_models import _without_root_overrides  # root loses CAP_DAC_OVERRIDE: 0444 stops it

    aird = _example(tmp_path)
    for p in aird.parent.iterdir():
        os.chmod(p, 0o444)
    before = digest(aird)
    proc = subprocess.run([sys.executable, "-m", "sim_core.cli", "capella", "optimize", str(aird), "--component", ROVER,
                           "--maximize", "distance_km_avg", *TINY], capture_output=True, text=True, cwd=ROOT,
                          preexec_fn=_without_root_overrides(), timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert "cannot write the model file" in proc.stderr and "nothing was submitted" in proc.stderr
    assert "optimising in this process" not in proc.stderr  # refused before any evaluation
    assert digest(aird) == before


def test_failed_save_restores_every_file_and_leaves_no_csv(tmp_path, capsys):
    aird = _example(tmp_path)
    blocker = aird.parent / ".tumbleweed_mission.capella.tmp"  # capellambse's temporary file: saving fails
    blocker.mkdir()
    before, listing = digest(aird), sorted(p.name for p in aird.parent.iterdir())
    assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                       "--apply-design", *TINY]) == 5
    err = capsys.readouterr().err
    assert "IsADirectoryError" in err and "Traceback" not in err
    assert digest(aird) == before and sorted(p.name for p in aird.parent.iterdir()) == listing


# ----------------------------------------------------------------------------- the button

def test_button_pvmt_shared_design_gets_an_own_override_never_a_shared_change(tmp_path, monkeypatch, capsys):
    aird = model_copy("pvmt", tmp_path)
    shared_uuid = pvmt_shared(aird, tiny=True)
    model = capellambse.MelodyModel(str(aird))
    gpu = model.pa.all_components.by_name("GPU")
    setup = gpu.property_value_groups.create(name=o.SETUP_GROUP)
    for name, kind, value in (("maximize", "String", "distance_km_avg"), ("factors", "String", "radius_m=1.5:3"),
                              ("budget_cases", "Integer", 4), ("reevaluate_rovers", "Integer", 3),
                              ("seed", "Integer", 5), ("apply_design", "Boolean", True)):
        setup.property_values.create(kind + "PropertyValue", name=name, value=value)
    model.save()
    shared_before = {pv.name: getattr(pv.value, "uuid", pv.value) for pv in model.by_uuid(shared_uuid).property_values}
    monkeypatch.setenv("TUMBLEWEED_OPTIMIZE_LOCAL", "1")
    events = []
    run_script(BUTTON, aird, gpu.uuid, events)
    out = capsys.readouterr().out
    assert events == ["tx_start", "tx_commit", "save"], out  # one write transaction, then one save
    model = capellambse.MelodyModel(str(aird))
    gpu = model.pa.all_components.by_name("GPU")
    opt = {pv.name: pv.value for pv in gpu.property_value_groups.by_name(o.OPT_GROUP).property_values}
    assert opt["status"] == "RECOMMENDED" and opt["design_applied"] is True
    assert opt["constraints"] == "distance_km_avg >= 10"  # the thresholds applied from the package
    assert 1.5 <= opt["recommended.radius_m"] <= 3.0
    own = gpu.property_value_groups.by_name(m.DESIGN_GROUP)  # created: GPU had only the shared design
    assert {pv.name: pv.value for pv in own.property_values} == {"radius_m": opt["recommended.radius_m"]}
    after = {pv.name: getattr(pv.value, "uuid", pv.value) for pv in model.by_uuid(shared_uuid).property_values}
    assert after == shared_before  # CPU applies the same group: it must not change
    assert (aird.parent / opt["front_csv"]).is_file() and "values written to SwarmSim.Optimization" in out
    # what the headless path now reads for GPU: the recommended radius, the shared mass
    params = a.read_inputs(a.open_model(aird), "GPU")["params"]
    assert params["rover"]["radius_m"] == opt["recommended.radius_m"] and params["rover"]["mass_kg"] == 15.0


def test_button_bad_setup_writes_nothing(tmp_path, monkeypatch, capsys):
    aird = _example(tmp_path)
    model = capellambse.MelodyModel(str(aird))
    rover = model.pa.all_components.by_name(ROVER)
    setup = rover.property_value_groups.create(name=o.SETUP_GROUP)
    setup.property_values.create("StringPropertyValue", name="constraints", value="distance_km_avg > 5")
    model.save()
    before = digest(aird)
    monkeypatch.setenv("TUMBLEWEED_OPTIMIZE_LOCAL", "1")
    events = []
    run_script(BUTTON, aird, rover.uuid, events)
    out = capsys.readouterr().out
    assert events == [] and "SwarmSim.OptimizationSetup constraints distance_km_avg > 5: expected" in out and "nothing was written" in out
    assert digest(aird) == before


@pytest.mark.parametrize("path", ["capella_bridge/optimize.py", "capella_bridge/p4c_button.py",
                                  "capella_bridge/p4c/optimize_swarm_sim.py", "capella_bridge/client.py"])
def test_button_side_of_optimize_imports_only_the_standard_library(path):
    """Capella's Python has no numpy / sim_core: the button's modules import only the standard library."""
    for node in ast.walk(ast.parse((ROOT / path).read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            mods = [x.name for x in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level:
            mods = [node.module]
        else:
            continue
        for mod in mods:
            top = mod.split(".")[0]
            assert top in sys.stdlib_module_names or top in ("__future__", "capella_bridge", "simplified_api"), \
                f"{path} imports {mod}"



# ----------------------------------------------------------------------------- through the real service

def test_optimize_through_the_live_service_writes_the_services_recommendation(tmp_path, capsys, monkeypatch):
    """The real API + a Celery worker (capella_bridge._live_service, own key prefix and queue): the command,
    ``--study ID`` (writing an existing study's result) and the button, each against the service's own result."""
    from capella_bridge._live_service import LiveService, ServiceNotReady
    from capella_bridge.client import ServiceClient

    svc = LiveService(api_key="capella-opt-key", workers=1)
    try:
        svc.start()
    except ServiceNotReady as exc:
        pytest.fail("the real service could not be started: %s" % exc, pytrace=False)
    try:
        aird = _example(tmp_path)
        assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                           "--budget-cases", "4", "--reevaluate-rovers", "4", "--seed", "3", "--url", svc.url,
                           "--api-key", svc.api_key, "--timeout", "240"]) == 0
        err = capsys.readouterr().err
        opt = _groups(aird)[o.OPT_GROUP]
        sid = opt["study_id"].value
        assert opt["mode"].value == "service" and len(sid) == 32 and "study %s: %s/ui/studies/%s" % (
            sid, svc.url, sid) in err  # the study id and its page as soon as it is submitted
        assert opt["service_url"].value == svc.url and opt["dashboard_url"].value == "%s/ui/studies/%s" % (svc.url, sid)
        truth = ServiceClient(svc.url, api_key=svc.api_key).study_result(sid)["optimization"]
        rec = truth["recommended"]
        # the model holds the service's own numbers (32-bit floats)
        assert opt["recommended.radius_m"].value == m.f32(rec["factors"]["rover.radius_m"])
        assert opt["response.distance_km_avg"].value == m.f32(rec["responses"]["statistics.distance_km.avg"])
        assert [c["path"] for c in truth["constraints"]] == ["statistics.distance_km.avg",
                                                           "statistics.fraction_of_rovers_that_moved"]
        assert opt["status"].value == ("RECOMMENDED" if rec["index"] in truth["feasible"] else "NO_FEASIBLE_DESIGN")
        _, rows = _csv(aird, opt)
        assert len(rows) == len(truth["front"]) == opt["front_size"].value
        assert _groups(aird)[m.DESIGN_GROUP]["radius_m"].value == 2.5  # no --apply-design

        # --study ID writes an existing study's result (after a timeout or a failed save), here with --apply-design
        assert tumbleweed(["capella", "optimize", str(aird), "--component", ROVER, "--maximize", "distance_km_avg",
                           "--study", sid, "--apply-design", "--url", svc.url, "--api-key", svc.api_key]) == 0
        opt2 = _groups(aird)[o.OPT_GROUP]
        assert opt2["study_id"].value == sid and opt2["recommended.radius_m"].value == opt["recommended.radius_m"].value
        applied = opt2["status"].value == "RECOMMENDED"
        assert _groups(aird)[m.DESIGN_GROUP]["radius_m"].value == (opt2["recommended.radius_m"].value if applied else 2.5)

        # the button on the service: its own study, one write transaction after it ended
        model = capellambse.MelodyModel(str(aird))
        rover = model.pa.all_components.by_name(ROVER)
        setup = rover.property_value_groups.create(name=o.SETUP_GROUP)
        for name, kind, value in (("minimize", "String", "max_speed_ms_max"), ("budget_cases", "Integer", 3),
                                  ("reevaluate_rovers", "Integer", 3), ("use_thresholds", "Boolean", False)):
            setup.property_values.create(kind + "PropertyValue", name=name, value=value)
        model.save()
        for k, v in (("TUMBLEWEED_URL", svc.url), ("TUMBLEWEED_API_KEY", svc.api_key), ("TUMBLEWEED_TIMEOUT_S", "240")):
            monkeypatch.setenv(k, v)
        monkeypatch.delenv("TUMBLEWEED_OPTIMIZE_LOCAL", raising=False)
        events = []
        run_script(BUTTON, aird, rover.uuid, events)
        out = capsys.readouterr().out
        assert events == ["tx_start", "tx_commit", "save"], out
        opt3 = _groups(aird)[o.OPT_GROUP]
        assert opt3["mode"].value == "service" and opt3["study_id"].value != sid
        assert opt3["objectives"].value == "minimize max_speed_ms_max" and opt3["constraints"].value == "none"
        truth3 = ServiceClient(svc.url, api_key=svc.api_key).study_result(opt3["study_id"].value)["optimization"]
        assert opt3["recommended.mass_kg"].value == m.f32(truth3["recommended"]["factors"]["rover.mass_kg"])
    finally:
        svc.stop()
