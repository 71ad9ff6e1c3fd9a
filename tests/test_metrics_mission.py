"""mission_metrics: every configured family in one strict-JSON dict; metrics parameters carry
units/docs, validate by dotted name and round-trip through the parameter parser."""

import dataclasses
import json
import math

import numpy as np
import pytest

from sim_core import ParameterError, from_dict, to_dict
from sim_core.metrics.config import MetricsConfig, NetworkConfig, ReachabilityConfig, check_metrics_config
from sim_core.metrics.mission import mission_metrics, synthetic_result
from sim_core.params import parameter_schema


def _swarm():
    rng = np.random.default_rng(7)
    n, m = 8, 3 * 148
    lat = np.cumsum(rng.normal(0, 0.01, (n, m)), axis=1) + rng.uniform(-2, 2, (n, 1))
    lon = np.cumsum(rng.normal(0.005, 0.01, (n, m)), axis=1) + rng.uniform(-2, 2, (n, 1))
    lat[3, 200:] = np.nan
    p = from_dict({"mission": {"n_rovers": n}})
    metrics = dataclasses.replace(
        p.metrics, reachability=ReachabilityConfig(targets=((0.0, 0.0, 50.0), (1.0, 1.5, 20.0))),
        network=NetworkConfig(comm_range_km=100.0, relays=((0.0, 0.0),)))
    p = dataclasses.replace(p, metrics=metrics)
    return synthetic_result(np.arange(m) * 600.0, lat, lon, p)


def test_mission_metrics_is_strict_json_with_every_family():
    out = mission_metrics(_swarm())
    text = json.dumps(out, allow_nan=False)
    back = json.loads(text)
    for k in ("coverage", "reachability", "network", "power", "telemetry", "timing_s"):
        assert k in back
    assert back["n_rovers"] == 8
    assert len(back["reachability"]["targets"]) == 2
    assert 0 < back["coverage"]["global_fraction"] < 1
    assert back["network"]["n_relays"] == 1
    assert back["power"]["rover_sols"] > 0
    assert 0 <= back["telemetry"]["fraction_returned"] <= 1


def test_disabled_families_are_skipped():
    r = _swarm()
    off = dataclasses.replace(r.params.metrics, enabled=False)
    assert mission_metrics(dataclasses.replace(r, params=dataclasses.replace(r.params, metrics=off))) == {"enabled": False}
    m = MetricsConfig(coverage=dataclasses.replace(MetricsConfig().coverage, enabled=False))
    out = mission_metrics(dataclasses.replace(r, params=dataclasses.replace(r.params, metrics=m)))
    assert "coverage" not in out and "reachability" not in out and "power" in out


def test_every_metrics_leaf_has_unit_and_doc():
    leaves = [p for p in parameter_schema() if p["name"].startswith("metrics.")]
    assert len(leaves) > 30
    for p in leaves:
        assert p["doc"], p["name"]
        assert "unit" in p


def test_scalar_metrics_parameters_parse_and_validate():
    p = from_dict({"metrics": {"coverage": {"nside": 512, "footprint_radius_km": 25},
                               "power": {"orientation": "horizontal"}}})
    assert p.metrics.coverage.nside == 512 and p.metrics.power.orientation == "horizontal"
    for data, field in (({"metrics": {"coverage": {"nside": 1000}}}, "metrics.coverage.nside"),
                        ({"metrics": {"power": {"cell_efficiency": 1.5}}}, "metrics.power.cell_efficiency"),
                        ({"metrics": {"network": {"comm_range_km": 0}}}, "metrics.network.comm_range_km"),
                        ({"metrics": {"telemetry": {"bogus": 1}}}, "metrics.telemetry.bogus")):
        with pytest.raises(ParameterError) as ei:
            from_dict(data)
        assert ei.value.field == field


def test_check_metrics_config_names_bad_entries():
    bad = MetricsConfig(reachability=ReachabilityConfig(targets=((0.0, 0.0, 5.0), (95.0, 0.0, 5.0))))
    with pytest.raises(ParameterError) as ei:
        check_metrics_config(bad)
    assert ei.value.field == "metrics.reachability.targets[1].lat_deg"
    bad = MetricsConfig(reachability=ReachabilityConfig(targets=((0.0, 0.0, -1.0),)))
    with pytest.raises(ParameterError, match="radius_km"):
        check_metrics_config(bad)
    bad = MetricsConfig(network=NetworkConfig(relays=((0.0, math.inf),)))
    with pytest.raises(ParameterError, match=r"relays\[0\].lon_deg"):
        check_metrics_config(bad)
    bad = MetricsConfig(coverage=dataclasses.replace(MetricsConfig().coverage, region="band", lat_min_deg=10, lat_max_deg=0))
    with pytest.raises(ParameterError, match="lat_max_deg"):
        check_metrics_config(bad)


def test_targets_and_relays_round_trip_through_the_parser():
    d = {"metrics": {"reachability": {"targets": [[1.0, 2.0, 30.0]]}, "network": {"relays": [[4.5, 135.6]]}}}
    p = from_dict(d)
    assert p.metrics.reachability.targets == ((1.0, 2.0, 30.0),)
    assert p.metrics.network.relays == ((4.5, 135.6),)
    assert from_dict(json.loads(json.dumps(to_dict(p)))) == p


def test_chunked_run_gives_identical_metrics():
    from sim_core.montecarlo import merge_results

    r = _swarm()
    per_rover = [f.name for f in dataclasses.fields(r) if isinstance(getattr(r, f.name), np.ndarray)
                 and getattr(r, f.name).shape[:1] == (8,)]
    parts = []
    for sl in (slice(0, 3), slice(3, 4), slice(4, 8)):
        parts.append(dataclasses.replace(r, **{k: getattr(r, k)[sl] for k in per_rover}))
    merged = merge_results(parts[::-1])
    a, b = mission_metrics(r), mission_metrics(merged)
    a.pop("timing_s"), b.pop("timing_s")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)



def test_families_in_threads_give_the_same_metrics():
    r = _swarm()
    one, three = mission_metrics(r), mission_metrics(r, threads=3)
    assert list(one) == list(three) and list(one["timing_s"]) == list(three["timing_s"])  # same key order
    one.pop("timing_s"), three.pop("timing_s")
    assert json.dumps(one) == json.dumps(three)


def test_metrics_from_chunk_partials_equal_the_unsplit_run(tmp_path):
    """The service's path: per-rover families computed chunk by chunk (through an .npz file, as
    between workers), merged in any order, summarised with the network of the merged run:
    byte-identical JSON to the one-process metrics."""
    from sim_core.environment.build import build_environment
    from sim_core.metrics.mission import (merge_metrics_partials, metrics_partial, partial_from_arrays,
                                          partial_to_arrays)
    from sim_core.montecarlo import merge_results, simulate, simulate_chunk

    p = from_dict({"mission": {"n_rovers": 7, "duration_sols": 4, "spawn": {"model": "landing_site", "lat_deg": 4.5,
                                                                           "lon_deg": 135.9, "semi_major_km": 60, "semi_minor_km": 30}},
                   "metrics": {"reachability": {"targets": [[4.5, 136.0, 30.0], [4.0, 137.0, 10.0]]},
                               "network": {"comm_range_km": 40.0, "relays": [[4.5, 135.9]]}}})
    _, climate = build_environment(p.environment, p.rover.radius_m)
    whole = simulate(p)
    parts, partials = [], []
    for i, (a, b) in enumerate(((0, 3), (3, 4), (4, 7))):
        c = simulate_chunk(p, a, b)
        parts.append(c)
        np.savez(tmp_path / f"{i}.npz", **partial_to_arrays(metrics_partial(c, climate)))
        with np.load(tmp_path / f"{i}.npz") as z:
            assert not any(z[k].dtype == object for k in z.files)  # loads without pickles
            partials.append(partial_from_arrays(z))
    merged = merge_results(parts)
    got = mission_metrics(merged, climate, partial=merge_metrics_partials(partials[::-1]))
    want = mission_metrics(whole, climate)
    assert set(got["timing_s"]) == set(want["timing_s"]) == {"coverage", "reachability", "network", "power",
                                                              "telemetry"}
    got.pop("timing_s"), want.pop("timing_s")
    assert want["reachability"]["targets"][0]["n_reached"] > 0 and want["network"]["n_relays"] == 1
    assert json.dumps(got, sort_keys=True) == json.dumps(want, sort_keys=True)


def test_partials_must_match_the_enabled_families():
    from sim_core.metrics.mission import merge_metrics_partials, metrics_partial

    r = _swarm()
    full = metrics_partial(r)
    no_power = {k: v for k, v in full.items() if k != "power"}
    with pytest.raises(ValueError, match="power"):
        mission_metrics(r, partial=no_power)
    with pytest.raises(ValueError, match="different metric families"):
        merge_metrics_partials([full, no_power])
    with pytest.raises(ValueError, match="share rovers"):
        merge_metrics_partials([full, full])

def test_per_rover_values_can_be_dropped():
    r = _swarm()
    m = dataclasses.replace(r.params.metrics, per_rover_values=False)
    out = mission_metrics(dataclasses.replace(r, params=dataclasses.replace(r.params, metrics=m)))
    text = json.dumps(out)
    assert "_values" not in text and "per_rover_median_km" not in text
    assert "area_km2" in out["coverage"]["per_rover"] and "mean_energy_wh_per_sol" not in out["power"]["per_rover"]


def test_output_carries_the_capella_bridge_result_paths():
    out = mission_metrics(_swarm())
    for path in ("coverage.union_area_km2", "coverage.global_fraction", "coverage.region.fraction",
                 "coverage.overlap", "reachability.targets.0.fraction",
                 "reachability.targets.0.first_arrival_sols.median", "network.per_rover_fraction_in_range.avg",
                 "power.margin_w.min", "power.battery_needed_wh.max", "power.negative_margin_fraction",
                 "telemetry.backlog_mb.max", "telemetry.fraction_returned"):
        node = out
        for part in path.split("."):
            node = node[int(part)] if isinstance(node, list) else node[part]
        assert isinstance(node, (int, float)), path
