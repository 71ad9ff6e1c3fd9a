"""Pluggable models and the synchronous study driver.

A *model* turns one case's nested parameter dict into a result mapping (from which responses
are read by dotted path) or raises; :func:`run_study` drives any model through design ->
evaluation -> analysis -> plots. The service drives the same pieces asynchronously (runs fan out
through its queue), the tests plug in the Ishigami function, ``tumbleweed study --local`` uses
:class:`LocalSimulationModel` (sim_core in this process).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

from .analysis import CaseOutcome, ResponseError, analyze, extract_responses, response_stderr, table_csv
from .design import build_design, case_parameters
from .spec import StudySpec

__all__ = ["Model", "FunctionModel", "LocalSimulationModel", "simulate_case", "run_study", "evaluate_case", "write_outputs"]


@runtime_checkable
class Model(Protocol):
    def evaluate(self, params: dict[str, Any]) -> Mapping[str, Any]:
        """Result mapping of one case (raise on failure: the case is recorded as failed)."""


class FunctionModel:
    """Adapter for a plain function of the factor values: ``fn(**{factor: value})`` -> number or mapping.

    Factor names are used as given (dotted names become nested keys in the case parameters and
    are read back here), so a test can plug ``ishigami(x1, x2, x3)`` with responses ``y``."""

    def __init__(self, fn: Callable[..., Any], factor_names: list[str], output: str = "y"):
        self.fn, self.names, self.output = fn, factor_names, output

    def evaluate(self, params: dict[str, Any]) -> Mapping[str, Any]:
        def get(name):
            cur: Any = params
            for p in name.split("."):
                cur = cur[p]
            return cur

        out = self.fn(**{n.replace(".", "_"): get(n) for n in self.names})
        return out if isinstance(out, Mapping) else {self.output: out}


def simulate_case(params: dict[str, Any], *, metrics: bool = True, environment=None) -> dict[str, Any]:
    """One case in this process: ``{"statistics", "provenance", "n_rovers", "wall_time_s", "rover_steps"}``,
    ``"precision"`` (when ``mission.precision`` is on: rovers are added until the interval is narrow)
    and ``"metrics"`` when ``metrics`` (mission metrics cost far more than a small case's kernel).
    No maps, no netCDF. Raises :class:`sim_core.params.ParameterError` for invalid parameters."""
    from ..metrics import swarm_statistics
    from ..params import from_dict
    from ..precision import simulate_to_precision

    p = from_dict(params)
    res, rep = simulate_to_precision(p, environment=environment)
    out: dict[str, Any] = {"statistics": swarm_statistics(res), "provenance": res.provenance,
                           "n_rovers": rep.n_rovers, "wall_time_s": res.wall_time_s, "rover_steps": res.rover_steps}
    if p.mission.precision.ci_halfwidth_rel is not None:
        out["precision"] = rep.to_dict()
    if metrics and res.params.metrics.enabled:
        from .. import metrics as m

        try:
            out["metrics"] = json.loads(json.dumps(m.mission_metrics(res), default=float))
        except Exception as exc:  # noqa: BLE001 - metrics are optional responses
            out["metrics_error"] = f"{type(exc).__name__}: {exc}"
    return out


class LocalSimulationModel:
    """sim_core in this process (:func:`simulate_case`); ``metrics=False`` skips the mission metrics
    (use ``spec.needs_metrics``)."""

    def __init__(self, metrics: bool = True):
        self.metrics = metrics

    def evaluate(self, params: dict[str, Any]) -> Mapping[str, Any]:
        return simulate_case(params, metrics=self.metrics)


def evaluate_case(spec: StudySpec, model: Model, params: dict[str, Any]) -> CaseOutcome:
    try:
        result = model.evaluate(params)
    except Exception as exc:  # noqa: BLE001 - a failed case never aborts the study
        field = getattr(exc, "field", None)
        return CaseOutcome(status="failed", error={"title": "Case failed", "detail": f"{type(exc).__name__}: {exc}",
                                                   **({"field": field} if field else {})})
    try:
        return CaseOutcome(status="succeeded", result=result, responses=extract_responses(spec, result),
                           stderr=response_stderr(spec, result), n_rovers=result.get("n_rovers"))
    except ResponseError as exc:
        return CaseOutcome(status="failed", error={"title": "Response missing", "detail": str(exc)})


def write_outputs(result: Mapping[str, Any], spec: StudySpec, out_dir: str | os.PathLike, plots: bool = True) -> dict[str, Path]:
    """``result.json``, ``table.csv`` and (``plots``) the PNGs, each written atomically."""
    from .plots import _atomic_bytes, write_plots

    out = Path(out_dir)
    paths = {"result.json": out / "result.json", "table.csv": out / "table.csv"}
    _atomic_bytes(paths["result.json"], json.dumps(result, indent=1, default=str).encode())
    _atomic_bytes(paths["table.csv"], table_csv(spec, result["table"]).encode())
    if plots:
        paths.update(write_plots(result, out))
    return paths


def run_study(spec: StudySpec, model: Model, out_dir: str | os.PathLike | None = None, *, plots: bool = True,
              progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Evaluate every case of ``spec``'s design with ``model`` and analyse; write outputs to ``out_dir``.

    An optimize design goes to :func:`sim_core.studies.optimize.run_optimization` (ask/tell loop; the
    result carries ``optimization`` besides the usual table)."""
    if spec.design.type == "optimize":
        from .optimize import run_optimization

        return run_optimization(spec, model, out_dir, progress, plots=plots)
    design = build_design(spec)
    outcomes = []
    for i, (vals, seed) in enumerate(zip(design.cases, design.seeds)):
        outcomes.append(evaluate_case(spec, model, case_parameters(spec, vals, seed)))
        if progress:
            progress(i + 1, len(design))
    result = analyze(spec, design, outcomes)
    if out_dir is not None:
        write_outputs(result, spec, out_dir, plots=plots)
    return result
