"""Mission metrics computed from a :class:`~sim_core.montecarlo.SwarmResult`.

Table-10 statistics (:mod:`.stats`), coverage, reachability, swarm network, power and telemetry
budgets (:mod:`.mission` runs whatever ``params.metrics`` enables); :mod:`.catalog` describes
every metric they produce (unit, meaning, kind).
"""

from .catalog import (
    METRICS,
    STATISTICS,
    MetricInfo,
    iter_metrics,
    metric_info,
    metric_unit,
)
from .stats import swarm_statistics

__all__ = [
    "METRICS",
    "STATISTICS",
    "MetricInfo",
    "iter_metrics",
    "metric_info",
    "metric_unit",
    "mission_metrics",
    "swarm_statistics",
    "synthetic_result",
]


def __getattr__(name):  # lazy: sim_core.params imports .config, which must not pull in the rest
    if name in ("mission_metrics", "synthetic_result"):
        from . import mission

        return getattr(mission, name)
    raise AttributeError(name)
