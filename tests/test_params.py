"""Parameter parsing and validation: defaults are Table 9, every error names its field."""

import json
import math

import pytest

from sim_core import ParameterError, from_dict, load_params, to_dict


def test_defaults_are_paper_table9():
    p = from_dict({})
    assert (p.rover.mass_kg, p.rover.radius_m, p.rover.rolling_friction, p.rover.drag_coefficient) == (20, 2.5, 0.05, 1.3)
    assert p.planet.gravity_ms2 == 3.72 and p.planet.radius_m == 3.3895e6
    assert p.mission.n_rovers == 100 and p.mission.lifetime.model == "fixed" and p.mission.lifetime.mean_sols == 80
    assert p.rover.area_m2 == pytest.approx(math.pi * 6.25)


def test_round_trip_and_files(tmp_path):
    d = {"rover": {"mass_kg": 12.5}, "mission": {"spawn": {"model": "points", "points": [[1, 2], [3, 4]]}}, "seed": 3}
    p = from_dict(d)
    assert from_dict(to_dict(p)) == p
    (tmp_path / "a.json").write_text(json.dumps(d))
    (tmp_path / "a.yaml").write_text("rover:\n  mass_kg: 12.5\nmission:\n  spawn:\n    model: points\n    points: [[1, 2], [3, 4]]\nseed: 3\n")
    assert load_params(tmp_path / "a.json") == p == load_params(tmp_path / "a.yaml")


@pytest.mark.parametrize("data,field", [
    ({"rover": {"mass_kg": 0}}, "rover.mass_kg"),
    ({"rover": {"mass_kg": -1}}, "rover.mass_kg"),
    ({"rover": {"radius_m": 0}}, "rover.radius_m"),
    ({"rover": {"rolling_friction": -0.1}}, "rover.rolling_friction"),
    ({"rover": {"drag_coefficient": float("nan")}}, "rover.drag_coefficient"),
    ({"numerics": {"dt_s": 0}}, "numerics.dt_s"),
    ({"numerics": {"dt_s": float("inf")}}, "numerics.dt_s"),
    ({"numerics": {"integrator": "rk4"}}, "numerics.integrator"),
    ({"mission": {"lifetime": {"mean_sols": 0}}}, "mission.lifetime.mean_sols"),
    ({"mission": {"lifetime": {"model": "gamma"}}}, "mission.lifetime.model"),
    ({"mission": {"n_rovers": 0}}, "mission.n_rovers"),
    ({"mission": {"n_rovers": 2.5}}, "mission.n_rovers"),
    ({"mission": {"start": {"utc": "yesterday"}}}, "mission.start.utc"),
    ({"rover": {"mass": 20}}, "rover.mass"),
    ({"rovers": {}}, "rovers"),
    ({"rover": {"mass_kg": "heavy"}}, "rover.mass_kg"),
    ({"rover": {"mass_kg": True}}, "rover.mass_kg"),
    ({"mission": {"spawn": {"model": "points"}}}, "mission.spawn.points"),
    ({"mission": {"spawn": {"model": "points", "points": [[95, 0]]}}}, "mission.spawn.points[0].lat_deg"),
    ({"seed": -1}, "seed"),
    ({"environment": {"uniform": {"density_kgm3": -1}}}, "environment.uniform.density_kgm3"),
])
def test_bad_values_name_the_parameter(data, field):
    with pytest.raises(ParameterError) as ei:
        from_dict(data)
    assert ei.value.field == field
    assert str(ei.value).startswith(field)


def test_unreadable_files(tmp_path):
    with pytest.raises(ParameterError, match="cannot read"):
        load_params(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ParameterError, match="bad.json"):
        load_params(bad)


def test_big_integer_seeds_are_exact():
    assert from_dict({"seed": 2**53 + 1}).seed == 2**53 + 1
    assert from_dict({"seed": 2**63 - 1}).seed == 2**63 - 1
    with pytest.raises(ParameterError, match="seed"):
        from_dict({"seed": 2**63})
    with pytest.raises(ParameterError, match="seed"):
        from_dict({"seed": 1.5})
