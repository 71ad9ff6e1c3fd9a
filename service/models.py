"""Request and response models.

The request model is *generated* from the sim_core parameter dataclasses and their field
metadata (bounds, unit, doc): there is one parameter schema, in ``sim_core.params``.
"""

from __future__ import annotations

import dataclasses
import typing
from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model

from sim_core.params import SimulationParams

__all__ = ["RunRequest", "StudyBaseParameters", "Statistics", "Problem", "FieldError", "RunStatus", "RunList", "RunResult", "STATUSES", "TERMINAL"]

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


def _model_for(cls: type, name: str) -> type[BaseModel]:
    hints = typing.get_type_hints(cls)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        if f.default_factory is not dataclasses.MISSING and dataclasses.is_dataclass(f.default_factory):
            sub = _model_for(f.default_factory, f"{name}{f.name.title().replace('_', '')}")
            fields[f.name] = (sub, Field(default_factory=sub, description=(f.default_factory.__doc__ or "").strip().split("\n")[0]))
            continue
        default = f.default
        if isinstance(default, tuple):
            default = [list(p) for p in default]
        unit = md.get("unit") or "-"
        desc = f"{md.get('doc', '')} [{unit}]".strip()
        bounds = {k: md[k] for k in ("gt", "ge", "lt", "le") if md.get(k) is not None}
        ann = _leaf_annotation(hints[f.name], md)
        if typing.get_origin(ann) is list:  # value bounds of list items are checked by sim_core
            fields[f.name] = (ann, Field(default=default, description=desc, max_length=10_000))
        elif ann in (str, str | None):  # bound every input, strings included
            fields[f.name] = (ann, Field(default=default, description=desc, max_length=4096))
        else:
            fields[f.name] = (ann, Field(default=default, description=desc, **bounds))
    model = create_model(name, __config__=_MODEL_CONFIG, __doc__=(cls.__doc__ or "").strip(), **fields)
    return model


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


def _statistics_model() -> type[BaseModel]:
    from sim_core.metrics.stats import DEFINITIONS, SWARM_SCALARS

    fields: dict[str, Any] = {q: ((float | None) if q in SWARM_SCALARS else (_quantity_model(q, d) | None),
                                  Field(None, description=d)) for q, d in DEFINITIONS.items()}
    fields.update(
        total_distance_km=(float | None, Field(None, description="distance summed over the rovers [km]")),
        fraction_of_rovers_that_moved=(float | None, Field(None, ge=0, le=1, description="rovers with non-zero moving time [-]")),
        rover_steps=(int | None, Field(None, description="integration steps summed over the rovers [-]")),
        definitions=(dict[str, str], Field(default_factory=dict, description="quantity -> definition with its unit")))
    return create_model("Statistics", __config__=ConfigDict(extra="allow"),
                        __doc__="sim_core.metrics.swarm_statistics: Table-10 quantities, each with its unit", **fields)


#: typed result statistics: every quantity and bound documented with its unit in the OpenAPI spec
Statistics: type[BaseModel] = _statistics_model()


class RunResult(BaseModel):
    id: str
    statistics: Statistics = Field(description="sim_core.metrics.swarm_statistics: Table-10 quantities with "  # type: ignore[valid-type]
                                   "avg/max/min/std/ci95 and n, units in each field's description")
    metrics: dict[str, Any] = Field(default_factory=dict, description="mission metrics (sim_core.metrics.mission_metrics): "
                                    "coverage, reachability, network, power, telemetry, timing_s [s]")
    parameters: dict[str, Any]
    provenance: dict[str, Any]
    artifacts: dict[str, str] = Field(description="product URLs: trajectories (netCDF), map, coverage and plots (PNG)")
    wall_time_s: float = Field(description="sum of chunk kernel times [s]")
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
