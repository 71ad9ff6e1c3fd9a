"""sim_core.metrics.catalog: the catalogue knows exactly the keys mission_metrics produces (every
family on), its units agree with the unit suffixes of the key names, and paths resolve."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_metrics_mission import _swarm as every_family_swarm

from sim_core.metrics import METRICS, STATISTICS, iter_metrics, metric_info, metric_unit
from sim_core.metrics.catalog import FAMILIES, STAT_DOCS, SUMMARY_STATS
from sim_core.metrics.mission import mission_metrics, synthetic_result


@pytest.fixture(scope="module")
def every_family() -> dict:
    """mission_metrics of a small synthetic swarm with every family on: two targets, a relay in
    range (so telemetry.relay_link is filled), three sols (complete sols for power.by_sol)."""
    out = mission_metrics(every_family_swarm())  # the mission tests' synthetic swarm, every family on
    assert {"coverage", "reachability", "network", "power", "telemetry"} <= set(out)
    assert out["telemetry"]["relay_link"] is not None and out["power"]["by_sol"]["n"]
    return json.loads(json.dumps(out))


def test_catalogue_knows_every_produced_key_and_lists_no_stale_one(every_family):
    items = list(iter_metrics(every_family))
    unknown = [path for path, info, _ in items if info is None]
    assert not unknown, f"mission_metrics produces keys the catalogue does not know: {unknown}"
    produced = {info.path for _, info, _ in items}
    stale = set(METRICS) - produced
    assert not stale, f"catalogue lists keys mission_metrics no longer produces: {sorted(stale)}"


def test_kinds_match_the_values(every_family):
    for path, info, v in iter_metrics(every_family):
        if info.kind == "summary":
            assert isinstance(v, dict) and tuple(v) == info.stats, path  # the block's keys, in order
        elif info.is_array:
            assert isinstance(v, list), path
            assert all(x is None or (isinstance(x, int) if info.integer else isinstance(x, (int, float)))
                       for x in v), path
        elif info.kind == "text":
            assert isinstance(v, str), path
        elif info.kind == "flag":
            assert isinstance(v, bool), path
        elif info.kind == "count":
            assert isinstance(v, int) and not isinstance(v, bool), path
        elif info.kind == "fraction":
            assert v is None or 0.0 <= v <= 1.0, path
        else:
            assert v is None or isinstance(v, (int, float)), path


# unit suffixes of key names, longest first (independent of the catalogue's own unit column)
_SUFFIX_UNITS = (("_wh_per_sol", "Wh/sol"), ("_bits_per_hour", "bit/h"), ("_bits_per_km", "bit/km"), ("_per_km_bits", "bit/km"),
                 ("_km2", "km^2"), ("_km", "km"), ("_deg", "deg"), ("_sols", "sol"), ("_wh", "Wh"), ("_w", "W"),
                 ("_bits", "bit"), ("_mb", "MB"), ("_s", "s"))


def _name_unit(path: str) -> str | None:
    """Unit the name implies: the key's suffix, else its parent's (``timing_s.power``); a
    ``fraction`` is dimensionless; ``None`` where the name says nothing."""
    parts = [p.removesuffix("[]") for p in path.split(".")]
    for part in (parts[-1], parts[-2] if len(parts) > 1 else ""):
        if "fraction" in part:
            return "-"
        for suffix, unit in _SUFFIX_UNITS:
            if part.endswith((suffix, suffix + "_values")):
                return unit
    return None


def test_units_agree_with_the_key_names():
    checked = 0
    for path, info in METRICS.items():
        want = _name_unit(path)
        if want is not None:
            checked += 1
            assert info.unit == want, f"{path}: catalogue says [{info.unit}], the name says [{want}]"
    assert checked > 80  # most keys carry their unit in the name


def test_every_entry_is_documented():
    assert len(METRICS) > 100
    for path, info in METRICS.items():
        assert info.doc and info.unit and info.description.endswith(f"[{info.unit}]"), path
        assert info.family in FAMILIES and path.startswith(info.family if info.family != "run" else ""), path
        if info.kind == "summary":
            assert set(info.stats) <= set(STAT_DOCS) and info.over, path
        if info.is_array:
            assert info.over, path


def test_paths_resolve_summary_entries_indices_and_elements():
    assert metric_unit("power.margin_w") == "W"
    lo = metric_info("metrics.power.margin_w.ci95_low")
    assert (lo.unit, lo.kind, lo.path, lo.family) == ("W", "scalar", "power.margin_w.ci95_low", "power")
    n = metric_info("power.margin_w.n")
    assert (n.unit, n.kind, n.integer) == ("-", "count", True) and "rover-sols" in n.doc
    assert metric_unit("power.battery_needed_wh_per_night.p95") == "Wh"
    assert metric_unit("reachability.targets[1].first_arrival_sols.median_ci95_high") == "sol"
    t = metric_info("reachability.targets.0.fraction")
    assert (t.path, t.kind, t.unit) == ("reachability.targets[].fraction", "fraction", "-")
    el = metric_info("power.per_rover.battery_needed_wh[3]")
    assert (el.path, el.kind, el.unit) == ("power.per_rover.battery_needed_wh[3]", "scalar", "Wh")
    assert metric_info("power.by_sol.n[2]").kind == "count"
    assert metric_info("coverage.global_fraction").kind == "fraction"
    assert metric_unit("telemetry.relay_link.nearest_relay_km.quantiles_note") == "-"
    assert metric_unit("timing_s.power") == "s"
    for bad in ("power.margin_w.p95", "power.nope", "power.margin_w[0]", "coverage.global_fraction.avg"):
        with pytest.raises(KeyError):
            metric_info(bad)


def test_statistics_paths_come_from_the_stats_definitions():
    from sim_core.metrics.stats import DEFINITIONS

    assert {p.removeprefix("statistics.") for p in STATISTICS} >= set(DEFINITIONS)
    assert metric_unit("statistics.distance_km.avg") == "km"
    assert metric_unit("statistics.lifetime_sols.ci95_high") == "sol"
    assert metric_unit("statistics.mean_speed_moving_ms") == "m/s"
    assert metric_info("statistics.distance_km.n").kind == "count"
    assert metric_info("statistics.speed_elapsed_ratio_of_means_ms").kind == "scalar"
    assert set(metric_info("statistics.max_speed_ms").stats) == set(SUMMARY_STATS)


def test_iter_metrics_flags_unknown_keys_and_skips_null_groups():
    out = {"enabled": True, "power": {"margin_w": {"n": 1}, "brand_new_w": 3.0},
           "telemetry": {"relay_link": None}, "reachability": {"targets": [{"fraction": 0.5, "zz": 1}]}}
    got = {(p, i.path if i else None) for p, i, _ in iter_metrics(out)}
    assert got == {("enabled", "enabled"), ("power.margin_w", "power.margin_w"), ("power.brand_new_w", None),
                   ("reachability.targets[0].fraction", "reachability.targets[].fraction"),
                   ("reachability.targets[0].zz", None)}


def test_catalogue_does_not_import_the_service():
    import subprocess
    import sys

    code = "import sys, sim_core.metrics.catalog; print(any(m.split('.')[0] == 'service' for m in sys.modules))"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "False"


def test_every_group_is_documented():
    from sim_core.metrics.catalog import GROUPS

    groups = set()
    for path in METRICS:
        parts = path.split(".")
        groups |= {".".join(parts[:i]) for i in range(1, len(parts))}
    assert groups == set(GROUPS), groups ^ set(GROUPS)


def test_statistics_catalogue_matches_swarm_statistics():
    from sim_core.metrics import swarm_statistics

    rng = np.random.default_rng(1)
    lat = np.cumsum(rng.normal(0, 0.01, (4, 50)), axis=1)
    stats = swarm_statistics(synthetic_result(np.arange(50) * 600.0, lat, lat.copy()))
    produced = {f"statistics.{k}" for k in stats if k != "definitions"}
    assert produced == set(STATISTICS), produced ^ set(STATISTICS)
    for path, info in STATISTICS.items():
        v = stats[path.removeprefix("statistics.")]
        if info.kind == "summary":
            assert set(v) == set(info.stats), path
        else:
            assert isinstance(v, int) if info.integer else isinstance(v, float), path


def test_module_examples():
    import doctest

    from sim_core.metrics import catalog

    assert doctest.testmod(catalog).failed == 0
