"""Catalogue of the mission metrics: every key :func:`~sim_core.metrics.mission.mission_metrics`
produces, with its unit, meaning, family, group and kind.

The metric families build their output dicts inline (:mod:`.coverage`, :mod:`.reachability`,
:mod:`.network`, :mod:`.power`, :mod:`.telemetry`), so this table is the one place their keys
are described. ``tests/test_metrics_catalog.py`` runs :func:`mission_metrics` with every family
on and fails when a key is produced that the catalogue does not know, when the catalogue lists a
key no longer produced, and when a unit disagrees with the unit suffix of the key's name
(``_km``, ``_wh_per_sol``, ``_bits`` ...).

Paths are dotted as in the output; ``[]`` stands for any entry of a list of records
(``reachability.targets[].fraction``). A *summary* is a block of statistics over a sample
(``n``, ``avg``, ``std``, ``min``, ``max``, ``ci95_low``, ``ci95_high``, some with quantiles);
:func:`metric_info` also resolves its entries (``power.margin_w.ci95_low``), list indices
(``reachability.targets[0].fraction``) and array elements
(``power.per_rover.battery_needed_wh[3]``), with or without a leading ``metrics.``; paths
``statistics.<quantity>[.<stat>]`` resolve to the Table-10 statistics of :mod:`.stats`.

>>> metric_unit("power.margin_w.ci95_low")
'W'
>>> metric_info("coverage.global_fraction").kind
'fraction'
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any, Literal

from .stats import DEFINITIONS, SWARM_SCALARS

__all__ = [
    "FAMILIES",
    "GROUPS",
    "METRICS",
    "STATISTICS",
    "STAT_DOCS",
    "SUMMARY_STATS",
    "MetricInfo",
    "MetricKind",
    "iter_metrics",
    "metric_info",
    "metric_unit",
]

#: kinds of catalogue entries: one number (``scalar``; ``count``: an integer; ``fraction``: in
#: [0, 1]), a boolean (``flag``), a string (``text``), a block of statistics (``summary``) or an
#: array: one value per rover (``per_rover``), per local sol (``by_sol``) or per time point (``series``)
MetricKind = Literal["scalar", "count", "fraction", "flag", "text", "summary", "per_rover", "by_sol", "series"]

#: top-level families of the output, in output order; ``run`` holds the top-level scalars
FAMILIES = ("run", "coverage", "reachability", "network", "power", "telemetry", "timing_s")

#: entries of a plain summary block (``sim_core.metrics.coverage._summary``)
SUMMARY_STATS = ("n", "avg", "std", "min", "max", "ci95_low", "ci95_high")

#: meaning of each entry a summary block may hold
STAT_DOCS: Mapping[str, str] = MappingProxyType({
    "n": "number of values summarised",
    "avg": "mean",
    "std": "sample standard deviation (ddof = 1; 0 for one value)",
    "min": "smallest value",
    "max": "largest value",
    "ci95_low": "lower end of the 95 % normal interval of the mean (mean - 1.96 std / sqrt(n))",
    "ci95_high": "upper end of the 95 % normal interval of the mean (mean + 1.96 std / sqrt(n))",
    "median": "median",
    "median_ci95_low": "lower end of the distribution-free 95 % interval of the median (binomial ranks)",
    "median_ci95_high": "upper end of the distribution-free 95 % interval of the median (binomial ranks)",
    "p10": "10th percentile",
    "p90": "90th percentile",
    "p95": "95th percentile",
    "quantiles_note": "how the quantiles were computed",
})

_DIMENSIONLESS_STATS = ("n", "quantiles_note")  # entries that do not carry the block's unit


@dataclass(frozen=True)
class MetricInfo:
    """One entry of the catalogue.

    path : dotted path in the :func:`mission_metrics` output (``[]``: any entry of a list);
    unit : unit of the value, of every element of an array and of a summary's statistics
    (``-``: dimensionless, a count or text); doc : one-line meaning; kind : see
    :data:`MetricKind`; family : top-level family (:data:`FAMILIES`); group : the path between
    the family and the key (``per_rover``, ``vs_time``, ``targets[].cdf`` ..., ``""`` for none);
    stats : the entries of a summary block; over : what a summary's ``n`` counts or what an
    array's index runs over; integer : values are integers (counts, integer arrays).
    """

    path: str
    unit: str
    doc: str
    kind: MetricKind
    family: str
    group: str = ""
    stats: tuple[str, ...] = ()
    over: str = ""
    integer: bool = False

    @property
    def key(self) -> str:
        """Last path segment (the key in its dict)."""
        return self.path.rsplit(".", 1)[-1]

    @property
    def is_array(self) -> bool:
        return self.kind in ("per_rover", "by_sol", "series")

    @property
    def label(self) -> str:
        """``path [unit]``, for axis labels and tables."""
        return f"{self.path} [{self.unit}]"

    @property
    def description(self) -> str:
        """The meaning with the unit last, ``... [unit]`` (the convention of the parameter schema)."""
        extra = f" (n: {self.over})" if self.kind == "summary" and self.over else \
            f" (one per {self.over})" if self.is_array and self.over else ""
        return f"{self.doc}{extra} [{self.unit}]"


_S = SUMMARY_STATS
_ROVERS = "rover"
# (path, kind, unit, doc[, over[, stats]]); integer arrays/counts are marked by _INT below
_TABLE: tuple[tuple, ...] = (
    # ---------------------------------------------------------------- run
    ("enabled", "flag", "-", "mission metrics were computed (metrics.enabled)"),
    ("n_rovers", "count", "-", "rovers in the run"),
    ("n_track_samples", "count", "-", "samples of the (decimated) track time axis the metrics use"),
    # ---------------------------------------------------------------- coverage
    ("coverage.definition", "text", "-", "definition of the coverage metrics"),
    ("coverage.nside", "count", "-", "HEALPix N_side of the coverage grid"),
    ("coverage.npix", "count", "-", "HEALPix pixels on the sphere (12 N_side^2, equal area)"),
    ("coverage.pixel_area_km2", "scalar", "km^2", "area of one HEALPix pixel"),
    ("coverage.pixel_size_km", "scalar", "km", "square root of the pixel area"),
    ("coverage.footprint_radius_km", "scalar", "km", "radius of the ground footprint around the path"),
    ("coverage.path_step_km", "scalar", "km", "arc-length step at which paths are resampled (footprint radius / 4)"),
    ("coverage.union_pixels", "count", "-", "pixels covered by at least one rover"),
    ("coverage.union_area_km2", "scalar", "km^2", "area covered by at least one rover"),
    ("coverage.global_fraction", "fraction", "-", "fraction of the planet's surface covered by the swarm"),
    ("coverage.region.kind", "text", "-", "region of the regional fraction: global | band | box"),
    ("coverage.region.lat_min_deg", "scalar", "deg", "region southern bound"),
    ("coverage.region.lat_max_deg", "scalar", "deg", "region northern bound"),
    ("coverage.region.lon_min_deg", "scalar", "deg", "region western bound (east longitude)"),
    ("coverage.region.lon_max_deg", "scalar", "deg", "region eastern bound (east longitude)"),
    ("coverage.region.n_pixels", "count", "-", "pixels whose centres lie in the region"),
    ("coverage.region.area_km2", "scalar", "km^2", "area of the region"),
    ("coverage.region.covered_pixels", "count", "-", "pixels of the region covered by at least one rover"),
    ("coverage.region.fraction", "fraction", "-", "fraction of the region covered by the swarm"),
    ("coverage.overlap", "scalar", "-", "mean number of rovers covering a covered pixel (sum of per-rover areas / union)"),
    ("coverage.per_rover.area_km2", "summary", "km^2", "area covered by one rover", _ROVERS),
    ("coverage.per_rover.unique_area_km2", "summary", "km^2", "area covered by one rover and no other", _ROVERS),
    ("coverage.per_rover.area_km2_values", "per_rover", "km^2", "area covered by each rover", _ROVERS),
    ("coverage.per_rover.unique_area_km2_values", "per_rover", "km^2", "area covered by each rover and no other",
     _ROVERS),
    ("coverage.vs_time.time_sols", "series", "sol", "time since the start", "time point (metrics.coverage.n_time_points)"),
    ("coverage.vs_time.global_fraction", "series", "-", "covered fraction of the planet up to that time", "time point"),
    ("coverage.vs_time.region_fraction", "series", "-", ("covered fraction of the region up to that time "
     "(empty when the region holds no pixel centre)"), "time point"),
    # ---------------------------------------------------------------- reachability
    ("reachability.definition", "text", "-", "definition of the reachability metrics"),
    ("reachability.targets[].name", "text", "-", "target name (target_<i>, i = index in metrics.reachability.targets)"),
    ("reachability.targets[].lat_deg", "scalar", "deg", "target latitude"),
    ("reachability.targets[].lon_deg", "scalar", "deg", "target east longitude"),
    ("reachability.targets[].radius_km", "scalar", "km", "target radius: reached when the path comes this close"),
    ("reachability.targets[].n", "count", "-", "rovers in the run"),
    ("reachability.targets[].n_reached", "count", "-", "rovers that reach the target"),
    ("reachability.targets[].fraction", "fraction", "-", "fraction of the rovers that reach the target"),
    ("reachability.targets[].fraction_ci95_low", "fraction", "-", "lower end of the Wilson 95 % interval of the fraction"),
    ("reachability.targets[].fraction_ci95_high", "fraction", "-", "upper end of the Wilson 95 % interval of the fraction"),
    ("reachability.targets[].first_arrival_sols", "summary", "sol", "first-arrival time at the target",
     "rovers that reach the target", _S + ("median", "median_ci95_low", "median_ci95_high", "p10", "p90")),
    ("reachability.targets[].first_arrival_sols_values", "per_rover", "sol",
     "first-arrival time of each rover that reaches the target (rover order)", "rover that reaches the target"),
    ("reachability.targets[].cdf.time_sols", "series", "sol", "time since the start",
     "CDF time step (metrics.reachability.cdf_step_sols)"),
    ("reachability.targets[].cdf.fraction", "series", "-", "fraction of all rovers that reached the target by then",
     "CDF time step"),
    ("reachability.targets[].cdf.ci95_low", "series", "-", "lower end of the Wilson 95 % interval of the CDF",
     "CDF time step"),
    ("reachability.targets[].cdf.ci95_high", "series", "-", "upper end of the Wilson 95 % interval of the CDF",
     "CDF time step"),
    ("reachability.targets[].closest_approach_km", "summary", "km", "closest approach of a rover's path to the site",
     _ROVERS),
    # ---------------------------------------------------------------- network
    ("network.definition", "text", "-", "definition of the network metrics"),
    ("network.comm_range_km", "scalar", "km", "communication range of the disk graph"),
    ("network.n_relays", "count", "-", "fixed relay nodes"),
    ("network.n_snapshots", "count", "-", "network snapshots evaluated"),
    ("network.sample_interval_s", "scalar", "s", "time between snapshots (a multiple of the track step)"),
    ("network.per_rover_fraction_in_range", "summary", "-",
     "fraction of a rover's alive snapshots with a neighbour (rover or relay) in range", "rovers alive at a snapshot"),
    ("network.per_rover_fraction_in_range_values", "per_rover", "-",
     "fraction of each rover's alive snapshots with a neighbour in range (null: never alive at a snapshot)", _ROVERS),
    ("network.fraction_of_time_connected", "fraction", "-", "fraction of the snapshots whose graph is connected (lambda2 > 0)"),
    ("network.summary.n_components", "summary", "-", "connected components of the graph (rovers and relays)",
     "snapshots with a rover alive"),
    ("network.summary.largest_component_fraction", "summary", "-", "fraction of the alive rovers in the largest component",
     "snapshots with a rover alive"),
    ("network.summary.fraction_with_neighbour", "summary", "-", "fraction of the alive rovers with at least one neighbour",
     "snapshots with a rover alive"),
    ("network.summary.fraction_connected_to_relay", "summary", "-",
     "fraction of the alive rovers with a multi-hop path to a relay", "snapshots with a rover alive and a relay"),
    ("network.summary.lambda2", "summary", "-", "algebraic connectivity: second-smallest Laplacian eigenvalue",
     "snapshots with a rover alive and at most metrics.network.max_nodes_lambda2 nodes"),
    ("network.summary.median_nearest_km", "summary", "km", "median distance from a rover to its nearest node",
     "snapshots with at least two nodes"),
    ("network.series.time_sols", "series", "sol", "time of the snapshot since the start", "snapshot"),
    ("network.series.n_alive", "series", "-", "rovers alive", "snapshot"),
    ("network.series.n_components", "series", "-", "connected components (null: no node)", "snapshot"),
    ("network.series.largest_component_fraction", "series", "-", "fraction of the alive rovers in the largest component",
     "snapshot"),
    ("network.series.fraction_with_neighbour", "series", "-", "fraction of the alive rovers with a neighbour", "snapshot"),
    ("network.series.fraction_connected_to_relay", "series", "-", ("fraction of the alive rovers connected to a relay "
     "(null without relays)"), "snapshot"),
    ("network.series.lambda2", "series", "-", "algebraic connectivity (null: too few or too many nodes)", "snapshot"),
    ("network.series.median_nearest_km", "series", "km", "median nearest-node distance of the rovers", "snapshot"),
    # ---------------------------------------------------------------- power
    ("power.definition", "text", "-", "definition of the power budget"),
    ("power.orientation", "text", "-", "cell orientation model: sphere | tumbling_flat | horizontal"),
    ("power.tau_source", "text", "-", "where the dust optical depth came from"),
    ("power.tau_mean", "scalar", "-", "dust optical depth averaged over the alive track samples"),
    ("power.peak_power_w", "scalar", "W", "highest electrical power of any rover"),
    ("power.rover_sols", "count", "sol", "complete local rover-sols in the statistics"),
    ("power.energy_generated_wh_per_sol", "summary", "Wh/sol", "energy generated in a complete local sol",
     "complete rover-sols"),
    ("power.load_wh_per_sol", "summary", "Wh/sol", "load energy of a complete local sol", "complete rover-sols"),
    ("power.margin_wh_per_sol", "summary", "Wh/sol", "energy generated minus load in a complete local sol",
     "complete rover-sols"),
    ("power.negative_margin_fraction", "fraction", "-", "fraction of the complete rover-sols with a negative margin"),
    ("power.negative_margin_ci95_low", "fraction", "-", "lower end of the Wilson 95 % interval of the negative-margin fraction"),
    ("power.negative_margin_ci95_high", "fraction", "-", "upper end of the Wilson 95 % interval of the negative-margin fraction"),
    ("power.negative_margin_count", "count", "-", "complete rover-sols with a negative margin"),
    ("power.margin_w", "summary", "W", "sol-averaged power margin (margin per sol / sol length)", "complete rover-sols"),
    ("power.battery_needed_wh", "summary", "Wh", "battery energy a rover needs for its worst complete night",
     "rovers with a complete night"),
    ("power.battery_needed_wh_per_night", "summary", "Wh",
     "battery energy needed for one night (maximum drawdown from local noon to noon)", "complete rover-nights",
     _S + ("p95",)),
    ("power.per_rover.mean_energy_wh_per_sol", "per_rover", "Wh/sol", "mean energy generated per complete local sol",
     _ROVERS),
    ("power.per_rover.min_margin_wh", "per_rover", "Wh", "smallest margin of a complete local sol", _ROVERS),
    ("power.per_rover.battery_needed_wh", "per_rover", "Wh", "battery energy needed for the worst complete night",
     _ROVERS),
    ("power.per_rover.complete_sols", "per_rover", "sol", "complete local sols of the rover", _ROVERS),
    ("power.by_sol.sol", "by_sol", "-", "local sol index since the start (0: the first, partial sol)", "local sol"),
    ("power.by_sol.n", "by_sol", "-", "rovers with this local sol complete", "local sol"),
    ("power.by_sol.mean_margin_wh", "by_sol", "Wh", "mean margin of the sol over the rovers (null: none complete)",
     "local sol"),
    ("power.by_sol.min_margin_wh", "by_sol", "Wh", "smallest margin of the sol over the rovers", "local sol"),
    ("power.by_sol.max_margin_wh", "by_sol", "Wh", "largest margin of the sol over the rovers", "local sol"),
    # ---------------------------------------------------------------- telemetry
    ("telemetry.definition", "text", "-", "definition of the telemetry budget"),
    ("telemetry.data_rate_bits_per_hour", "scalar", "bit/h", "data generated per (Earth) hour alive (setting)"),
    ("telemetry.data_per_km_bits", "scalar", "bit/km", "data generated per km travelled (setting)"),
    ("telemetry.orbiter_passes_per_sol", "count", "1/sol", "orbiter relay passes per sol (setting)"),
    ("telemetry.bits_per_pass", "scalar", "bit", "data volume returned per orbiter pass (setting)"),
    ("telemetry.total_generated_bits", "scalar", "bit", "data generated by the swarm"),
    ("telemetry.total_returned_bits", "scalar", "bit", "data returned by the swarm"),
    ("telemetry.total_lost_bits", "scalar", "bit", "data lost to storage overflow"),
    ("telemetry.fraction_returned", "fraction", "-", "fraction of the generated data returned"),
    ("telemetry.generated_bits_per_hour", "scalar", "bit/h", "data generated per (Earth) hour alive, swarm average"),
    ("telemetry.generated_bits_per_km", "scalar", "bit/km", "data generated per km travelled, swarm average"),
    ("telemetry.per_rover_summary.generated_bits", "summary", "bit", "data generated by a rover", _ROVERS),
    ("telemetry.per_rover_summary.returned_bits", "summary", "bit", "data returned by a rover", _ROVERS),
    ("telemetry.per_rover_summary.fraction_returned", "summary", "-", "fraction of a rover's data returned",
     "rovers that generated data"),
    ("telemetry.per_rover_summary.high_water_bits", "summary", "bit", "peak on-board storage of a rover", _ROVERS),
    ("telemetry.per_rover_summary.backlog_end_bits", "summary", "bit", "data still stored at a rover's end of life",
     _ROVERS),
    ("telemetry.per_rover_summary.lost_bits", "summary", "bit", "data a rover lost to storage overflow", _ROVERS),
    ("telemetry.backlog_mb", "summary", "MB", "data still stored at a rover's end of life (MB = 10^6 bytes)", _ROVERS),
    ("telemetry.per_rover.generated_bits", "per_rover", "bit", "data generated", _ROVERS),
    ("telemetry.per_rover.returned_bits", "per_rover", "bit", "data returned", _ROVERS),
    ("telemetry.per_rover.fraction_returned", "per_rover", "-", "fraction of the data returned (null: none generated)",
     _ROVERS),
    ("telemetry.per_rover.high_water_bits", "per_rover", "bit", "peak on-board storage", _ROVERS),
    ("telemetry.per_rover.backlog_end_bits", "per_rover", "bit", "data still stored at end of life", _ROVERS),
    ("telemetry.per_rover.lost_bits", "per_rover", "bit", "data lost to storage overflow", _ROVERS),
    ("telemetry.relay_link.nearest_relay_km", "summary", "km", ("distance from a rover to the nearest relay "
     "(relay_link is null without relays)"), "alive track samples of all rovers",
     ("n", "avg", "std", "min", "max", "median", "p90", "quantiles_note")),
    ("telemetry.relay_link.fraction_of_time_in_range", "fraction", "-",
     "fraction of the alive track samples within relay_range_km of a relay"),
    ("telemetry.relay_link.per_rover_min_km", "per_rover", "km", "closest distance to a relay", _ROVERS),
    ("telemetry.relay_link.per_rover_median_km", "per_rover", "km", "median distance to the nearest relay", _ROVERS),
    ("telemetry.relay_link.per_rover_fraction_in_range", "per_rover", "-",
     "fraction of the alive samples within relay range", _ROVERS),
    # ---------------------------------------------------------------- timing
    *((f"timing_s.{f}", "scalar", "s", f"time spent on the {f} metrics (chunks' CPU time summed)")
      for f in ("coverage", "reachability", "network", "power", "telemetry")),
)

#: arrays whose elements are integers
_INT = frozenset({"power.per_rover.complete_sols", "power.by_sol.sol", "power.by_sol.n"})


#: meaning of each family and group of the output (the dicts and lists that hold the entries)
GROUPS: Mapping[str, str] = MappingProxyType({
    "coverage": "footprint coverage of the swarm on an equal-area HEALPix grid (sim_core.metrics.coverage)",
    "coverage.region": "the configured region (metrics.coverage.region) and its coverage",
    "coverage.per_rover": "area covered per rover: summaries over the rovers and the values",
    "coverage.vs_time": "coverage versus time",
    "reachability": "reachability of the target sites (sim_core.metrics.reachability); present when targets are given",
    "reachability.targets[]": "one target site of metrics.reachability.targets, in order",
    "reachability.targets[].cdf": "first-arrival CDF P(T <= t) over all rovers with Wilson 95 % intervals",
    "network": "swarm communication network as a disk graph over time (sim_core.metrics.network)",
    "network.summary": "per-snapshot network quantities summarised over the snapshots",
    "network.series": "network quantities per snapshot",
    "power": "solar power budget after Appelbaum & Flood (sim_core.metrics.power)",
    "power.per_rover": "power budget per rover",
    "power.by_sol": "margin per local sol index over the rovers with that sol complete",
    "telemetry": "data generation, storage and downlink (sim_core.metrics.telemetry)",
    "telemetry.per_rover_summary": "telemetry budget per rover, summarised over the rovers",
    "telemetry.per_rover": "telemetry budget per rover",
    "telemetry.relay_link": "distance to the nearest relay of metrics.network.relays (null without relays)",
    "timing_s": "time spent per metric family",
})


def _entry(row: tuple) -> MetricInfo:
    path, kind, unit, doc, *rest = row
    over = rest[0] if rest else ""
    stats = rest[1] if len(rest) > 1 else (_S if kind == "summary" else ())
    head, _, _ = path.partition(".")
    family = head if "." in path else "run"
    group = path.rpartition(".")[0].partition(".")[2] if family != "run" else ""
    return MetricInfo(path=path, unit=unit, doc=doc, kind=kind, family=family, group=group, stats=tuple(stats),
                      over=over, integer=kind == "count" or path in _INT)


#: every mission metric: dotted path -> :class:`MetricInfo`, in output order
METRICS: Mapping[str, MetricInfo] = MappingProxyType({r[0]: _entry(r) for r in _TABLE})


def _statistics_catalogue() -> dict[str, MetricInfo]:
    # derived from stats.DEFINITIONS (its own "... [unit]" texts), plus its three swarm totals
    out = {}
    for q, d in DEFINITIONS.items():
        unit = d.split("[", 1)[1].split("]", 1)[0] if "[" in d else "-"
        kind = "scalar" if q in SWARM_SCALARS else "summary"
        out[f"statistics.{q}"] = MetricInfo(f"statistics.{q}", unit, d.replace(f" [{unit}]", ""), kind, "statistics",
                                            stats=_S if kind == "summary" else (), over="rovers" if kind == "summary" else "")
    for q, unit, kind, doc in (("total_distance_km", "km", "scalar", "distance summed over the rovers"),
                               ("fraction_of_rovers_that_moved", "-", "fraction", "rovers with non-zero moving time"),
                               ("rover_steps", "-", "count", "integration steps summed over the rovers")):
        out[f"statistics.{q}"] = MetricInfo(f"statistics.{q}", unit, doc, kind, "statistics", integer=kind == "count")
    return out


#: the Table-10 swarm statistics (``RunResult.statistics``): ``statistics.<quantity>`` -> :class:`MetricInfo`
STATISTICS: Mapping[str, MetricInfo] = MappingProxyType(_statistics_catalogue())

_INDEX = re.compile(r"\[(\d+)\]|\.(\d+)(?=\.|$)")


def metric_info(path: str) -> MetricInfo:
    """Catalogue entry of a metric path, e.g. ``power.margin_w``, ``metrics.power.margin_w.ci95_low``
    (a summary's entry: its unit, or ``-`` for ``n``), ``reachability.targets[0].fraction`` (any
    list index), ``power.per_rover.battery_needed_wh[3]`` (one element of an array) or
    ``statistics.distance_km.avg``. The returned ``path`` is the normalised one (no ``metrics.``,
    record indices as ``[]``, an array element's index kept). Raises ``KeyError`` for a path the
    catalogue does not know."""
    p = path.removeprefix("metrics.")
    table = STATISTICS if p.startswith("statistics.") else METRICS
    element = None
    m = _INDEX.search(p)
    while m is not None:  # a list index before the end names a record of a list; at the end, an array element
        if m.end() == len(p) and p[:m.start()] in table and table[p[:m.start()]].is_array:
            element, p = m.group(1) or m.group(2), p[:m.start()]
            break
        p = p[:m.start()] + "[]" + p[m.end():]
        m = _INDEX.search(p)
    if p in table:
        info = table[p]
        if element is None:
            return info
        kind = "count" if info.integer else "fraction" if info.unit == "-" and "fraction" in info.key else "scalar"
        return replace(info, path=f"{p}[{element}]", kind=kind, doc=f"{info.doc} (element {element})", stats=(), over="")
    parent, _, stat = p.rpartition(".")
    base = table.get(parent)
    if element is None and base is not None and base.kind == "summary" and stat in base.stats:
        unit = "-" if stat in _DIMENSIONLESS_STATS else base.unit
        kind = "text" if stat == "quantiles_note" else "count" if stat == "n" else \
            "fraction" if base.unit == "-" and "fraction" in base.key else "scalar"
        doc = f"number of values ({base.over}) of: {base.doc}" if stat == "n" and base.over else \
            f"{STAT_DOCS[stat]} of: {base.doc}"
        return replace(base, path=p, unit=unit, kind=kind, doc=doc, stats=(), integer=stat == "n")
    raise KeyError(f"{path!r} is not a mission metric of the catalogue (sim_core.metrics.catalog)")


def metric_unit(path: str) -> str:
    """Unit of a metric path (see :func:`metric_info`), e.g. ``"W"`` for ``power.margin_w.avg``."""
    return metric_info(path).unit


def _has_children(template: str) -> bool:
    return any(k.startswith((template + ".", template + "[]")) for k in METRICS)


def iter_metrics(metrics: Mapping[str, Any]) -> Iterator[tuple[str, MetricInfo | None, Any]]:
    """Walk a :func:`mission_metrics` output: ``(path, info, value)`` for each catalogue entry
    present (a summary block or an array is one item) and ``(path, None, value)`` for each key the
    catalogue does not know. ``path`` carries list indices (``reachability.targets[1].fraction``);
    ``info.path`` is the catalogue's template. A group that is null (``telemetry.relay_link``
    without relays) yields nothing."""

    def walk(node: Mapping[str, Any], template: str, concrete: str):
        for k, v in node.items():
            t = f"{template}.{k}" if template else k
            c = f"{concrete}.{k}" if concrete else k
            if t in METRICS:
                yield c, METRICS[t], v
            elif isinstance(v, Mapping) and _has_children(t):
                yield from walk(v, t, c)
            elif isinstance(v, list) and _has_children(t + "[]"):
                for i, item in enumerate(v):
                    if isinstance(item, Mapping):
                        yield from walk(item, t + "[]", f"{c}[{i}]")
                    else:
                        yield f"{c}[{i}]", None, item
            elif v is None and _has_children(t):
                continue
            else:
                yield c, None, v

    yield from walk(metrics, "", "")
