"""Answers at a chosen precision: add rovers in batches until the 95 % interval is narrow enough.

``mission.precision`` (:class:`sim_core.params.Precision`) names a per-rover quantity
(``distance_km`` ...), a target half-width of the 95 % interval of its mean relative to the mean
and a rover cap. ``mission.n_rovers`` is the first batch. Rover ``i``'s stream depends only on
``(seed, i)``, so the rovers of later batches are exactly the rovers ``n, n+1, ...`` of a bigger
fixed-size run: the result equals ``simulate`` with ``n_rovers`` = the final count, bit for bit
(tracks of earlier batches are NaN-padded to the final time axis, which is what they hold there).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .environment.build import build_environment
from .metrics.stats import per_rover_table
from .montecarlo import SwarmResult, merge_results, simulate_chunk
from .params import ParameterError, SimulationParams, validate

__all__ = [
    "PrecisionReport",
    "check_precision",
    "halfwidth_rel",
    "pad_tracks",
    "precision_report",
    "precision_step",
    "simulate_to_precision",
    "with_n_rovers",
    "worst_case",
]

#: two-sided 95 % normal quantile, as in sim_core.metrics.stats
Z95 = 1.96


@dataclass(frozen=True)
class PrecisionReport:
    """How a precision run ended.

    response : per-rover quantity; target_rel : asked relative half-width [-];
    achieved_rel : relative half-width of the final 95 % interval [-] (inf when the mean is 0);
    mean, halfwidth : the final mean and 95 % half-width [unit of the response];
    n_rovers : rovers it took [-]; batches : rovers after each batch [-];
    reached : False when ``max_rovers`` was hit before the target.
    """

    response: str
    target_rel: float
    achieved_rel: float
    mean: float
    halfwidth: float
    n_rovers: int
    batches: tuple[int, ...]
    reached: bool

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["batches"] = list(self.batches)
        if not math.isfinite(d["achieved_rel"]):
            d["achieved_rel"] = None
        return d


def with_n_rovers(params: SimulationParams, n: int) -> SimulationParams:
    """``params`` with ``mission.n_rovers = n`` (everything else, the seed included, unchanged)."""
    return dataclasses.replace(params, mission=dataclasses.replace(params.mission, n_rovers=int(n)))


def halfwidth_rel(x: np.ndarray) -> tuple[float, float, float]:
    """(mean, 95 % half-width, half-width / |mean|) of the sample ``x``."""
    n = x.size
    mean = float(np.mean(x)) if n else math.nan
    half = Z95 * float(np.std(x, ddof=1)) / math.sqrt(n) if n > 1 else math.inf
    rel = half / abs(mean) if mean != 0 and math.isfinite(mean) else (0.0 if half == 0 else math.inf)
    return mean, half, rel


def _next_count(n: int, rel: float, target: float, cap: int, first: int) -> int:
    """Rovers for the next batch: the count the current spread predicts (n (rel/target)^2), 10 %
    more so one more batch usually suffices, at least one first-batch more and at most 4x."""
    want = n * (rel / target) ** 2 * 1.1 if math.isfinite(rel) else 4 * n
    return int(min(cap, max(n + first, min(4 * n, math.ceil(want)))))


def worst_case(params: SimulationParams) -> SimulationParams:
    """The run as large as it may grow: ``mission.n_rovers = max_rovers`` when a precision target is
    on (what cost admission counts), else ``params`` itself."""
    pr = params.mission.precision
    return with_n_rovers(params, pr.max_rovers) if pr.ci_halfwidth_rel is not None else params


def check_precision(params: SimulationParams) -> None:
    """ParameterError unless ``mission.precision.max_rovers`` admits the first batch (target on)."""
    pr = params.mission.precision
    first, cap = params.mission.n_rovers, pr.max_rovers
    if pr.ci_halfwidth_rel is not None and first > cap:
        raise ParameterError("mission.precision.max_rovers",
                             f"must be >= mission.n_rovers (the first batch), got {cap} < {first}")


def precision_step(x: np.ndarray, pr, first: int) -> tuple[float, float, float, int | None]:
    """One round of the batching rule: ``x`` is the response of rovers ``0 .. n-1`` (in rover
    order), ``pr`` the :class:`sim_core.params.Precision`, ``first`` the first batch
    (``mission.n_rovers``). Returns (mean, 95 % half-width, relative half-width, rover count after
    the next batch, or None when the run stops here: target met, at ``max_rovers``, or target off).

    The one copy of the rule: :func:`simulate_to_precision` and the chunked service use it."""
    n = int(x.size)
    mean, half, rel = halfwidth_rel(x)
    target = pr.ci_halfwidth_rel
    cap = pr.max_rovers if target is not None else first
    if target is None or rel <= target or n >= cap:
        return mean, half, rel, None
    return mean, half, rel, _next_count(n, rel, target, cap, first)


def precision_report(pr, mean: float, half: float, rel: float, batches) -> PrecisionReport:
    """The :class:`PrecisionReport` of a run that stopped after ``batches`` (rovers after each)."""
    target = pr.ci_halfwidth_rel
    return PrecisionReport(response=pr.response, target_rel=float(target) if target is not None else math.nan,
                           achieved_rel=float(rel), mean=mean, halfwidth=float(half), n_rovers=int(batches[-1]),
                           batches=tuple(int(b) for b in batches), reached=target is None or rel <= target)


def pad_tracks(res: SwarmResult, n_out: int) -> SwarmResult:
    """``res`` with its tracks NaN-padded to ``n_out`` samples (what a longer run's axis holds there)."""
    k = res.track_lat_deg.shape[1]
    if k == n_out:
        return res
    pad = np.full((res.track_lat_deg.shape[0], n_out - k), np.nan, dtype=res.track_lat_deg.dtype)
    return dataclasses.replace(res, track_lat_deg=np.hstack([res.track_lat_deg, pad]),
                               track_lon_deg=np.hstack([res.track_lon_deg, pad]))


def simulate_to_precision(params: SimulationParams, *, environment=None,
                          batch_rovers: int | None = None) -> tuple[SwarmResult, PrecisionReport]:
    """Run ``params`` in batches until ``mission.precision`` is met (or its ``max_rovers``).

    Without a precision target (``ci_halfwidth_rel`` null) this is one batch of ``n_rovers``.
    The returned result's ``params`` carry the final ``n_rovers``; it equals
    ``simulate(with_n_rovers(params, report.n_rovers))``.
    """
    validate(params)
    check_precision(params)
    pr = params.mission.precision
    first = params.mission.n_rovers
    env = environment if environment is not None else build_environment(params.environment, params.rover.radius_m)
    parts: list[SwarmResult] = []
    n, batches = 0, []
    want = first
    while True:
        p = with_n_rovers(params, want)
        parts.append(simulate_chunk(p, n, want, environment=env, batch_rovers=batch_rovers))
        n = want
        batches.append(n)
        x = np.concatenate([per_rover_table(r)[pr.response] for r in parts])
        mean, half, rel, want = precision_step(x, pr, first)
        if want is None:
            break
    final = with_n_rovers(params, n)
    n_out = parts[-1].time_s.size  # the final run's time axis is the longest (horizon grows with n)
    merged = merge_results([dataclasses.replace(pad_tracks(r, n_out), params=final, time_s=parts[-1].time_s)
                            for r in parts])
    report = precision_report(pr, mean, half, rel, batches)
    if pr.ci_halfwidth_rel is not None:  # stats.json and every product's provenance say how many rovers it took
        merged = dataclasses.replace(merged, provenance={**merged.provenance, "precision": report.to_dict()})
    return merged, report
