"""Rebuild ``examples/tumbleweed_mission/`` from the empty Capella 7.0 project (capellambse).

    .venv/bin/python examples/build_example.py [--template ../shared/data/capella/empty] [--out examples/tumbleweed_mission]

Copies the template (Apache-2.0, DB InfraGO AG; its licence files come along), renames the files to
``tumbleweed_mission.*`` and then, through capellambse only, adds:

* the PA root component renamed "Tumbleweed Swarm Mission", with ``SwarmSim.Mission`` (swarm set-up)
  and ``SwarmSim.Thresholds`` (mission requirements),
* a node PhysicalComponent "Tumbleweed Rover" (HARDWARE) with ``SwarmSim.Design``,
* a node PhysicalComponent "Lander Relay" (no simulation properties; context only).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
NAME = "tumbleweed_mission"

DESIGN = [("mass_kg", "Float", 20.0), ("radius_m", "Float", 2.5), ("drag_coefficient", "Float", 1.3),
          ("rolling_friction", "Float", 0.05), ("panel_area_m2", "Float", 2.0), ("cell_efficiency", "Float", 0.2),
          ("load_day_W", "Float", 15.0), ("load_night_W", "Float", 5.0),
          ("data_rate_bits_per_hour", "Float", 1.0e6), ("comm_range_km", "Float", 10.0)]
MISSION = [("n_rovers", "Integer", 50), ("duration_sols", "Float", 30.0), ("lifetime_model", "String", "fixed"),
           ("lifetime_mean_sols", "Float", 80.0), ("spawn_model", "String", "landing_site"),
           ("landing_lat_deg", "Float", -4.6), ("landing_lon_deg", "Float", 137.4),
           ("landing_semi_major_km", "Float", 50.0), ("landing_semi_minor_km", "Float", 20.0),
           ("start_ls_deg", "Float", 0.0), ("start_mars_year", "Integer", 38), ("dt_s", "Float", 20.0),
           ("seed", "Integer", 1), ("targets", "String", "-5.4,137.8,25"), ("relays", "String", "-4.6,137.4")]
THRESHOLDS = [("min_distance_km_avg", "Float", 50.0), ("min_fraction_moved", "Float", 0.8)]


def copy_template(template: Path, out: Path) -> Path:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    for src in template.iterdir():
        name = src.name.replace("empty.", NAME + ".")
        shutil.copyfile(src, out / name)
        os.chmod(out / name, 0o644)
    aird = out / (NAME + ".aird")
    aird.write_text(aird.read_text(encoding="utf-8").replace(">empty.", ">" + NAME + "."), encoding="utf-8")
    proj = out / ".project"
    proj.write_text(proj.read_text(encoding="utf-8").replace("<name>empty</name>", "<name>%s</name>" % NAME),
                    encoding="utf-8")
    (out / "MODIFICATIONS.md").write_text(
        "# Modifications\n\nDerived from the capellambse `empty` test model (Apache-2.0, Copyright DB InfraGO AG; "
        "see SOURCE.md and LICENSE-Apache-2.0.txt): files renamed from `empty.*` to `%s.*`, project renamed, and the "
        "Tumbleweed mission elements and property values added by `examples/build_example.py` (capellambse).\n" % NAME,
        encoding="utf-8")
    return aird


def populate(aird: Path) -> None:
    import capellambse

    model = capellambse.MelodyModel(str(aird))
    model.project.name = "Tumbleweed Mission"
    model.project.model_root.name = "Tumbleweed Mission"
    system = model.pa.root_component
    system.name = "Tumbleweed Swarm Mission"
    system.description = ("<p>Mission-level element of the Tumbleweed swarm: <b>SwarmSim.Mission</b> holds the swarm "
                          "set-up, <b>SwarmSim.Thresholds</b> the mission requirements the results are checked against."
                          "</p>")
    rover = system.owned_components.create(name="Tumbleweed Rover", nature="NODE", kind="HARDWARE")
    rover.description = ("<p>Wind-driven spherical rover. Right-click, <i>Run Swarm Simulation</i> sends "
                         "<b>SwarmSim.Design</b> to the simulation service and writes <b>SwarmSim.Results</b>.</p>")
    system.owned_components.create(name="Lander Relay", nature="NODE", kind="HARDWARE")
    for elem, group, rows in ((rover, "SwarmSim.Design", DESIGN), (system, "SwarmSim.Mission", MISSION),
                              (system, "SwarmSim.Thresholds", THRESHOLDS)):
        g = elem.property_value_groups.create(name=group)
        for name, kind, value in rows:
            g.property_values.create(kind + "PropertyValue", name=name, value=value)
    model.save()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--template", type=Path, default=HERE.parent.parent / "shared/data/capella/empty")
    ap.add_argument("--out", type=Path, default=HERE / NAME)
    a = ap.parse_args(argv)
    if not (a.template / "empty.aird").is_file():
        print("no empty.aird under %s" % a.template, file=sys.stderr)
        return 2
    aird = copy_template(a.template, a.out)
    populate(aird)
    print(aird)
    return 0


if __name__ == "__main__":
    sys.exit(main())
