"""Request and response models.

The request model is *generated* from the sim_core parameter dataclasses and their field
metadata (bounds, unit, doc): there is one parameter schema, in ``sim_core.params``. The result's
``parameters`` reuse it (a response variant); its ``metrics`` are generated from the metric
catalogue ``sim_core.metrics.catalog`` and its ``statistics`` from ``sim_core.metrics.stats``, so
the OpenAPI spec documents every parameter, metric and statistic with its unit.
"""

from __future__ import annotations

import dataclasses
import typing
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, model_serializer

from sim_core.params import SimulationParams

__all__ = [
    "STATUSES",
    "TERMINAL",
    "FieldError",
    "PrecisionReport",
    "PrecisionStatus",
    "Metrics",
    "Problem",
    "ResultParameters",
    "RunList",
    "RunRequest",
    "RunResult",
    "RunStatus",
    "Statistics",
    "StudyBaseParameters",
]

STATUSES = ("queued", "running", "succeeded", "failed", "canceled")
TERMINAL = frozenset({"succeeded", "failed", "canceled"})

# strict: "20" is not a mass; JSON ints are still accepted for floats. Inf/NaN are rejected.
_MODEL_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


def _leaf_annotation(hint: Any, md: dict) -> Any:
    if md.get("choices"):
        return Literal[tuple(md["choices"])]  # type: ignore[misc]
    if typing.get_origin(hint) is tuple:  # tuple[tuple[float, ...k], ...] -> JSON arrays of k numbers
        inner = typing.get_args(hint)[0]
        args = typing.get_args(inner)
        if typing.get_origin(inner) is tuple and args and Ellipsis not in args:
            return list[Annotated[list[args[0]], Field(min_length=len(args), max_length=len(args))]]
        return list[inner]
    return hint


class _ResponseModel(BaseModel):
    """Base of the generated response models: unknown keys are kept (results stored by other code
    versions still validate) and only the keys the stored data has are returned, so a field
    the data lacks comes back absent, not as an invented null or default."""

    model_config = ConfigDict(extra="allow")

    @model_serializer(mode="wrap")
    def _only_given(self, handler):
        out = handler(self)
        given = self.model_fields_set | set(self.__pydantic_extra__ or {})
        return {k: v for k, v in out.items() if k in given}


_SCHEMA_BOUNDS = {"gt": "exclusiveMinimum", "ge": "minimum", "lt": "exclusiveMaximum", "le": "maximum"}


def _model_for(cls: type, name: str, *, response: bool = False) -> type[BaseModel]:
    """Pydantic model of a parameter dataclass: bounds, choices, units and docs from its field metadata.

    ``response``: the variant for returning stored parameters: the same fields and documentation,
    bounds and choices only in the JSON schema (a record stored before a bound was tightened must
    not make its result a 500), unknown keys kept."""
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory):
            sub = _model_for(f.default_factory, f"{name}{f.name.title().replace('_', '')}", response=response)
            fields[f.name] = (sub, Field(default_factory=sub, description=(f.default_factory.__doc__ or "").strip().split("\n")[0]))
            continue
        default = f.default
        if isinstance(default, tuple):
            default = [list(p) for p in default]
        unit = md.get("unit") or "-"
        desc = f"{md.get('doc', '')} [{unit}]".strip()
        bounds = {k: md[k] for k in ("gt", "ge", "lt", "le") if md.get(k) is not None}
        if response:
            ann = _leaf_annotation(hints[f.name], {})
            schema = {_SCHEMA_BOUNDS[k]: v for k, v in bounds.items()}
            if md.get("choices"):
                schema["enum"] = list(md["choices"])
            fields[f.name] = (ann, Field(default=default, description=desc, json_schema_extra=schema or None))
            continue
        ann = _leaf_annotation(hints[f.name], md)
        if typing.get_origin(ann) is list:  # value bounds of list items are checked by sim_core
            fields[f.name] = (ann, Field(default=default, description=desc, max_length=10_000))
        elif ann in (str, str | None):  # bound every input, strings included
            fields[f.name] = (ann, Field(default=default, description=desc, max_length=4096))
        else:
            fields[f.name] = (ann, Field(default=default, description=desc, **bounds))
    doc = (cls.__doc__ or "").strip()
    if response:
        return create_model(name, __base__=_ResponseModel, __doc__=doc, **fields)
    return create_model(name, __config__=_MODEL_CONFIG, __doc__=doc, **fields)


#: POST /v1/runs body: the nested parameter dict of ``sim_core.params.to_dict``; omitted fields
#: take the paper's Table 9 defaults.
_LabelKey = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]
_LabelValue = Annotated[str, Field(max_length=256)]
#: free-form labels on a run (team, design variant, session ...): stored with the run record,
#: not simulation parameters, so they are outside the canonical parameters and the dedup key
_RunRequestBase: type[BaseModel] = create_model(
    "RunRequestBase", __base__=_model_for(SimulationParams, "RunParameters"),
    labels=(dict[_LabelKey, _LabelValue] | None,
            Field(default=None, max_length=32, description="labels of the run, e.g. {\"variant\": \"B\"} "
                                                          "(not simulation parameters; not part of the dedup key)")))
#: a study's base parameter set: a run body, mission.precision allowed (batched cases honour it)
StudyBaseParameters: type[BaseModel] = _RunRequestBase


class RunRequest(_RunRequestBase):  # type: ignore[valid-type, misc]
    """POST /v1/runs body (see ``sim_core.params``); omitted fields take the paper's defaults."""


class FieldError(BaseModel):
    field: str = Field(description="dotted parameter name, e.g. rover.mass_kg")
    message: str
    type: str | None = None


class Problem(BaseModel):
    """RFC 9457 problem details (served as application/problem+json)."""

    model_config = ConfigDict(extra="allow")
    type: str = "about:blank"
    title: str
    status: int
    detail: str | None = None
    instance: str | None = None
    errors: list[FieldError] | None = None


class Progress(BaseModel):
    fraction: float = Field(ge=0, le=1, description="share of rover-steps done [-]")
    chunks_done: int
    chunks_total: int
    rovers_done: int
    rovers_total: int
    rover_sols_done: float = Field(description="simulated rover lifetime so far [rover-sol]")
    rover_sols_total: float = Field(description="rover lifetime the run simulates in total, expected [rover-sol]")


class Interval(BaseModel):
    mean: float | None
    std: float | None
    n: int
    ci95: list[float | None] = Field(description="95 % normal confidence interval of the mean")


class PrecisionReport(BaseModel):
    """How a run at a chosen precision ended (sim_core.precision.PrecisionReport)."""

    response: str = Field(description="per-rover quantity whose mean the target is on, e.g. distance_km")
    target_rel: float | None = Field(description="asked half-width of the 95 % interval relative to the mean [-]")
    achieved_rel: float | None = Field(description="relative half-width of the final 95 % interval [-] (null: mean 0)")
    mean: float | None = Field(description="final mean of the response [unit of the response]")
    halfwidth: float | None = Field(description="final 95 % half-width [unit of the response]")
    n_rovers: int = Field(description="rovers it took [-]")
    batches: list[int] = Field(description="rovers after each batch [-]")
    reached: bool = Field(description="false when max_rovers was hit before the target")


class PrecisionRound(BaseModel):
    n_rovers: int | None = Field(None, description="rovers of the finished rounds [-] (null before the first round ends)")
    mean: float | None = Field(None, description="mean of the response over them [unit of the response]")
    halfwidth: float | None = Field(None, description="95 % half-width [unit of the response]")
    achieved_rel: float | None = Field(None, description="half-width relative to the mean [-]")


class PrecisionStatus(BaseModel):
    """A run with mission.precision: the rover count grows by rounds until the interval is narrow enough."""

    adaptive: bool = Field(True, description="the rover count is adaptive: progress.rovers_total and the ETA "
                           "cover the rovers planned so far")
    response: str
    target_rel: float = Field(description="asked relative half-width of the 95 % interval [-]")
    max_rovers: int = Field(description="rover cap [-]")
    batches: list[int] = Field(default_factory=list, description="planned rovers after each round [-]")
    rovers_total_final: bool = Field(description="true once the run stops growing")
    last_round: PrecisionRound | None = Field(None, description="the interval after the last finished round")
    report: PrecisionReport | None = Field(None, description="how it ended (once it stops growing)")


class RunStatus(BaseModel):
    id: str
    status: Literal["queued", "running", "succeeded", "failed", "canceled"]
    target_status: Literal["succeeded", "canceled"] = Field(description="where the run is heading (canceled after DELETE)")
    cancel_requested: bool
    deduplicated: bool = Field(False, description="POST only: an identical earlier run was returned")
    owner: str | None = Field(None, description="name of the API key that submitted the run (team keys) or a key hash")
    labels: dict[str, str] = Field(default_factory=dict, description="labels given at submission")
    read_only: bool = Field(False, description="the caller is not the owner (nor an admin): it may read the run; "
                            "its DELETE withdraws its own interest and never cancels another team's run")
    pinned: bool = Field(False, description="kept past the retention time and the disk budget")
    archived: bool = Field(False, description="hidden from the dashboard's default run list (PUT /v1/runs/{id}/archive)")
    estimate: dict[str, float] | None = Field(None, description="POST only: the admission estimate "
                                              "(rover_steps [-], memory_bytes [byte], expected_wall_s [s])")
    progress: Progress
    eta_seconds: float | None = Field(None, description="estimated time to completion [s]; null until measurable")
    partial: dict[str, Interval] = Field(default_factory=dict, description="statistics from the chunks finished so far (units as in the result)")
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    last_updated_at: datetime
    error: Problem | None = None
    precision: PrecisionStatus | None = Field(None, description="mission.precision runs only: rounds and how it ended")
    links: dict[str, str] = Field(default_factory=dict)


class RunList(BaseModel):
    items: list[RunStatus]
    total: int
    offset: int
    limit: int
    next: str | None = Field(None, description="URL of the next page; null on the last")


def _quantity_model(name: str, definition: str) -> type[BaseModel]:
    unit = definition.split("[", 1)[1].split("]", 1)[0] if "[" in definition else "-"
    num = float | None
    return create_model(
        f"Statistic_{name}", __config__=ConfigDict(extra="allow"), __doc__=f"{definition}: swarm statistics",
        avg=(num, Field(None, description=f"mean over the rovers [{unit}]")),
        max=(num, Field(None, description=f"largest rover value [{unit}]")),
        min=(num, Field(None, description=f"smallest rover value [{unit}]")),
        std=(num, Field(None, description=f"sample standard deviation over the rovers [{unit}]")),
        ci95_low=(num, Field(None, description=f"lower end of the 95 % normal interval of the mean [{unit}]")),
        ci95_high=(num, Field(None, description=f"upper end of the 95 % normal interval of the mean [{unit}]")),
        n=(int | None, Field(None, description="rovers [-]")))


#: schema-only bounds of a fraction (documented, not enforced on stored results)
_FRACTION = {"minimum": 0, "maximum": 1}


def _camel(key: str) -> str:
    return "".join(w[:1].upper() + w[1:] for w in key.removesuffix("[]").split("_"))


def _summary_model(name: str, info) -> type[BaseModel]:
    from sim_core.metrics.catalog import STAT_DOCS

    fields: dict[str, Any] = {}
    for stat in info.stats:
        unit = "-" if stat in ("n", "quantiles_note") else info.unit
        ann = int | None if stat == "n" else str | None if stat == "quantiles_note" else float | None
        doc = f"number of values ({info.over})" if stat == "n" and info.over else STAT_DOCS[stat]
        fields[stat] = (ann, Field(None, description=f"{doc} [{unit}]"))
    return create_model(name, __base__=_ResponseModel, __doc__=info.description, **fields)


def _metric_annotation(name: str, info) -> Any:
    if info.kind == "summary":
        return _summary_model(name, info) | None
    if info.is_array:
        return list[int | None] | None if info.integer else list[float | None] | None
    return {"flag": bool, "text": str, "count": int}.get(info.kind, float) | None


def _statistics_model() -> type[BaseModel]:
    from sim_core.metrics.catalog import STATISTICS
    from sim_core.metrics.stats import DEFINITIONS, SWARM_SCALARS

    fields: dict[str, Any] = {q: ((float | None) if q in SWARM_SCALARS else (_quantity_model(q, d) | None),
                                  Field(None, description=d)) for q, d in DEFINITIONS.items()}
    for path, info in STATISTICS.items():  # the swarm totals beside the Table-10 quantities
        q = path.removeprefix("statistics.")
        if q not in fields:
            fields[q] = (_metric_annotation(q, info), Field(None, description=info.description,
                                                             json_schema_extra=_FRACTION if info.kind == "fraction" else None))
    fields["definitions"] = (dict[str, str], Field(default_factory=dict, description="quantity -> definition with its unit"))
    return create_model("Statistics", __config__=ConfigDict(extra="allow"),
                        __doc__="sim_core.metrics.swarm_statistics: Table-10 quantities, each with its unit", **fields)


#: typed result statistics: every quantity and bound documented with its unit in the OpenAPI spec
Statistics: type[BaseModel] = _statistics_model()


def _metrics_model() -> type[BaseModel]:
    """One model per family and group of ``sim_core.metrics.catalog.METRICS``, one field per entry
    (description: meaning and ``[unit]``); every field optional, as families are configurable."""
    from sim_core.metrics.catalog import GROUPS, METRICS

    tree: dict[str, Any] = {}
    for path, info in METRICS.items():
        node = tree
        *groups, key = path.split(".")
        for g in groups:
            node = node.setdefault(g, {})
        node[key] = info
    names: set[str] = set()

    def build(name: str, node: dict[str, Any], prefix: str, doc: str) -> type[BaseModel]:
        fields: dict[str, Any] = {}
        for key, sub in node.items():
            sub_name, path = name + _camel(key), f"{prefix}{key}"
            assert sub_name not in names, sub_name  # generated schema names must be unique
            names.add(sub_name)
            if isinstance(sub, dict):
                model = build(sub_name, sub, path + ".", GROUPS[path])
                ann = list[model] if key.endswith("[]") else model  # type: ignore[valid-type]
                fields[key.removesuffix("[]")] = (ann | None, Field(None, description=GROUPS[path]))
            else:
                fields[key] = (_metric_annotation(sub_name, sub),
                               Field(None, description=sub.description,
                                     json_schema_extra=_FRACTION if sub.kind == "fraction" else None))
        return create_model(name, __base__=_ResponseModel, __doc__=doc, **fields)

    return build("Metrics", tree, "", "sim_core.metrics.mission_metrics: every mission metric with its unit "
                 "(sim_core.metrics.catalog); a family is present when enabled in metrics")


#: typed mission metrics: every metric, summary statistic and array documented with its unit
Metrics: type[BaseModel] = _metrics_model()

#: the parameters of a stored run, documented like the request (units, bounds, choices)
ResultParameters: type[BaseModel] = _model_for(SimulationParams, "ResultParameters", response=True)


class RunResult(BaseModel):
    id: str
    statistics: Statistics = Field(description="sim_core.metrics.swarm_statistics: Table-10 quantities with "  # type: ignore[valid-type]
                                   "avg/max/min/std/ci95 and n, units in each field's description")
    metrics: Metrics = Field(default_factory=Metrics, description="mission metrics (sim_core.metrics.mission_metrics): "  # type: ignore[valid-type]
                             "coverage, reachability, network, power, telemetry, timing_s; units in each field's "
                             "description (sim_core.metrics.catalog)")
    parameters: ResultParameters = Field(description="the run's canonical parameters (as POST /v1/runs takes them, "  # type: ignore[valid-type]
                                         "defaults filled in), units in each field's description")
    provenance: dict[str, Any]
    artifacts: dict[str, str] = Field(description="product URLs: trajectories (netCDF), map, coverage and plots (PNG)")
    wall_time_s: float = Field(description="sum of chunk kernel times [s]")
    precision: PrecisionReport | None = Field(None, description="mission.precision runs only: how many rovers it took "
                                              "(parameters.mission.n_rovers is that final count)")
    created_at: datetime
    finished_at: datetime | None = None


class Environment(BaseModel):
    id: str
    kind: Literal["mars", "uniform"]
    terrain: str | None = None
    climate: str | None = None
    mcd_dir: str | None = None
    description: str
    parameters: dict[str, Any] = Field(description="the environment section to send in POST /v1/runs")


class EnvironmentList(BaseModel):
    items: list[Environment]
