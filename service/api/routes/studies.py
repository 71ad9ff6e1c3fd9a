"""/v1/studies: trade studies (design of experiments + global sensitivity) over the run API.

``POST`` validates the spec, builds its design and starts the study driver (``service.studies``),
which submits every case through ``POST /v1/runs``'s own code path (same queue, same run cache).
``GET /{id}`` shows progress; ``GET /{id}/result`` the table of inputs and responses (JSON, or
CSV with ``?format=csv``), Sobol' / Morris indices, main effects and the failed cases; plots and
the table are artifacts.
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from datetime import datetime, timezone
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Path as PathParam, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from ...models import Problem, RunStatus, StudyBaseParameters
from ... import studies as S
from ...artifacts import StoreUnavailable, study_key
from ..downloads import artifact_response
from ..deps import OwnerDep, QueueDep, SettingsDep, StoreDep, check_study_cost, claim_idempotency, long_poll, require_owner
from ..problems import ProblemException, problem_responses

router = APIRouter(prefix="/studies", tags=["studies"])

StudyId = Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$", description="study id (32 hex digits)")]
ARTIFACTS = {"table.csv": "text/csv", "result.json": "application/json", "sensitivity.png": "image/png",
             "tornado.png": "image/png", "scatter.png": "image/png", "pareto.png": "image/png",
             "convergence.png": "image/png"}
#: the files of each kind of study (an optimisation has a Pareto and a convergence plot instead)
DOE_ARTIFACTS = ("table.csv", "result.json", "sensitivity.png", "tornado.png", "scatter.png")


def artifact_names(spec: dict) -> tuple[str, ...]:
    return S.OPT_ARTIFACTS if S.is_optimize(spec) else DOE_ARTIFACTS
_CFG = ConfigDict(extra="forbid")


class DistributionModel(BaseModel):
    model_config = _CFG
    type: Literal["uniform", "loguniform", "normal", "truncnormal", "lognormal", "triangular"]
    low: float | None = None
    high: float | None = None
    mean: float | None = None
    std: float | None = None
    median: float | None = None
    sigma: float | None = None
    mode: float | None = None


class FactorModel(BaseModel):
    """A varied parameter: exactly one of ``levels``, ``range`` or ``distribution``."""

    model_config = _CFG
    name: str = Field(max_length=200, description="dotted parameter name, e.g. rover.radius_m")
    levels: list[Any] | None = Field(None, max_length=1000, description="discrete values (full factorial, list, or equal-probability bins)")
    range: list[float] | None = Field(None, min_length=2, max_length=2, description="[low, high] (uniform sampling)")
    scale: Literal["linear", "log"] = "linear"
    n_levels: int | None = Field(None, ge=1, le=1000, description="full factorial: levels spread over the range")
    distribution: DistributionModel | None = None


class ObjectiveModel(BaseModel):
    model_config = _CFG
    path: str = Field(max_length=500, description="dotted path of the response, e.g. metrics.coverage.global_fraction")
    sense: str = Field("maximize", max_length=20, description="maximize (default) or minimize")
    reference: float | None = Field(None, description="hypervolume reference coordinate in the response's units "
                                    "(null: from the evaluations' worst values)")


class ConstraintModel(BaseModel):
    model_config = _CFG
    path: str = Field(max_length=500, description="dotted path of the response")
    op: str = Field(max_length=2, description="<= or >=")
    value: float


class BudgetModel(BaseModel):
    model_config = _CFG
    cases: int | None = Field(None, description="search evaluations (the re-evaluations of the "
                              "front, at most reevaluate_max, come on top)")
    rover_steps: float | None = Field(None, description="estimated integration steps summed over the search "
                                      "evaluations [rover-steps]")


class DesignModel(BaseModel):
    model_config = _CFG
    type: Literal["full_factorial", "latin_hypercube", "sobol", "morris", "monte_carlo", "list", "optimize"]
    samples: int | None = Field(None, ge=1, le=1_000_000, description="LHS / Monte Carlo: cases; sobol: base N (power of 2; N(D+2) cases, N(2D+2) with second_order); morris: trajectories (N(D+1) cases)")
    second_order: bool = False
    num_levels: int = Field(4, ge=2, le=100, description="Morris grid levels (even)")
    optimization: Literal["random-cd", "lloyd"] | None = None
    cases: list[dict[str, Any]] | None = Field(None, max_length=20_000, description="list design: {factor: value} per case")
    objectives: list[ObjectiveModel | str] | None = Field(None, max_length=3, description="optimize: 1-3 objectives "
                                                          "{path, sense: maximize|minimize, reference}")
    constraints: list[str | ConstraintModel] | None = Field(
        None, max_length=100, description="optimize: constraints on responses, 'PATH <= VALUE' / 'PATH >= VALUE' "
        "or {path, op, value}, e.g. 'metrics.power.negative_margin_fraction <= 0.05'")
    budget: BudgetModel | None = Field(None, description="optimize: evaluation budget (cases and/or rover_steps), "
                                       "admitted by cost like every study")
    algorithm: str | None = Field(None, max_length=20, description="optimize: the Optuna sampler, one of auto "
                                  "(default: TPE, or NSGA-II for several objectives and over 300 cases), tpe, nsga2, "
                                  "gp, random")
    batch: int | None = Field(None, description="optimize: candidates in flight at once (1-1000, default 4) on the "
                              "workers (asynchronous ask/tell: a finished case is told and the next asked at once)")
    reevaluate_rovers: int | None = Field(None, description="optimize: rovers of the re-evaluation of the "
                                          "front's candidates before they are reported (null: 4 x base n_rovers)")
    reevaluate_max: int | None = Field(None, description="optimize: front points re-evaluated at most (0-1000, "
                                       "default 10)")


class ResponseModel(BaseModel):
    model_config = _CFG
    name: str | None = Field(None, max_length=200)
    path: str = Field(max_length=500, description="dotted path into the run result, e.g. statistics.distance_km.avg")


class AnalysisModel(BaseModel):
    model_config = _CFG
    num_resamples: int = Field(100, ge=10, le=10_000, description="bootstrap resamples of the confidence intervals")
    conf_level: float = Field(0.95, ge=0.5, lt=1)


class StudyRequest(BaseModel):
    model_config = _CFG
    name: str = Field("", max_length=200)
    description: str = Field("", max_length=4096)
    base: StudyBaseParameters = Field(default_factory=StudyBaseParameters,  # type: ignore[valid-type]
                                      description="base parameter set (as POST /v1/runs; mission.precision "
                                                  "makes every batched case reach that precision)")
    factors: list[FactorModel] = Field(default_factory=list, max_length=100)
    design: DesignModel
    responses: list[str | ResponseModel] = Field(default_factory=list, max_length=100,
                                                 description="at least one (optimize: the objectives' and "
                                                             "constraints' paths are added)")
    seed: int = Field(0, ge=0, lt=2**63, description="seeds the design (and per-case seeds)")
    case_seeds: Literal["common", "per_case"] = Field("common", description="common: every case runs with base.seed (common random numbers; identical cases hit the run cache); per_case: SeedSequence(seed).spawn")
    max_in_flight: int = Field(16, ge=1, le=10_000, description="execution runs: runs of this study queued or running at once")
    execution: Literal["batched", "runs"] = Field("batched", description="batched: many cases per worker task, "
                                                  "statistics only (metrics when a response needs them), no maps or "
                                                  "netCDF; runs: every case a full run of POST /v1/runs (run cache shared)")
    batch_cases: int | None = Field(None, ge=1, le=10_000, description="batched: cases per worker task (null: "
                                    "about 1 s of expected kernel time each, at most n/32 cases)")
    analysis: AnalysisModel = Field(default_factory=AnalysisModel)


class StudyProgress(BaseModel):
    fraction: float = Field(ge=0, le=1, description="share of cases ended")
    cases_total: int
    cases_pending: int
    cases_in_flight: int
    cases_succeeded: int
    cases_failed: int
    cases_cached: int = Field(description="cases answered by an existing identical run (run cache)")


class StudyStatus(BaseModel):
    id: str
    name: str
    status: Literal["queued", "running", "succeeded", "failed", "canceled"]
    status_text: str = Field(description="status with the failed cases, e.g. 'succeeded, 2 of 4 cases failed'")
    design: dict[str, Any]
    progress: StudyProgress
    created_at: datetime
    started_at: datetime | None = None
    finished_at: datetime | None = None
    last_updated_at: datetime
    error: Problem | None = None
    links: dict[str, str] = Field(default_factory=dict)


class StudyList(BaseModel):
    items: list[StudyStatus]
    total: int
    offset: int
    limit: int
    next: str | None = None


_OPEN = ConfigDict(extra="allow")  # the optimiser may add fields: they pass through


class OptimizationEvaluation(BaseModel):
    model_config = _OPEN
    index: int = Field(description="case index (row of the table)")
    factors: dict[str, Any]
    responses: dict[str, float | None] | None = Field(None, description="by response name (null: still pending)")
    stderr: dict[str, float | None] | None = Field(None, description="Monte Carlo standard error per response")
    status: Literal["pending", "succeeded", "failed"] | None = None
    feasible: bool | None = Field(None, description="every constraint met by the mean")
    surely_feasible: bool | None = Field(None, description="every constraint met by the whole 95 % interval")
    violation: float | None = Field(None, description="summed relative constraint violation (0: feasible)")
    n_rovers: int | None = Field(None, description="rovers the evaluation ran [-]")
    reevaluation_of: int | None = Field(None, description="the evaluation this one repeats with more rovers")
    seed: int | None = Field(None, description="simulation seed (the study's common seed)")
    rover_steps: float | None = Field(None, description="integration steps of the evaluation [rover-steps]")


class FrontPoint(BaseModel):
    model_config = _OPEN
    index: int = Field(description="case index of the search evaluation")
    factors: dict[str, Any]
    responses: dict[str, float | None] = Field(default_factory=dict, description="reported numbers (re-evaluated "
                                               "where the point was re-evaluated)")
    stderr: dict[str, float | None] = Field(default_factory=dict)
    intervals: dict[str, list[float | None] | None] = Field(default_factory=dict, description="per objective and "
                                                            "constraint path: [low, high] 95 % Monte Carlo interval")
    reevaluated: bool | None = Field(None, description="the numbers come from the re-evaluation with more rovers")
    n_rovers: int | None = None
    feasible: bool | None = None
    surely_feasible: bool | None = None
    violation: float | None = None


class Recommended(FrontPoint):
    why: str | None = Field(None, description="best feasible (one objective), knee of the front (several), "
                                              "least infeasible (no feasible point)")


class ConvergencePoint(BaseModel):
    model_config = _OPEN
    evaluations: int = Field(description="search evaluations told so far")
    best: float | None = Field(None, description="one objective: best feasible value so far")
    hypervolume: float | None = Field(None, description="several objectives: hypervolume of the feasible points")


class OptimizationResult(BaseModel):
    model_config = _OPEN
    objectives: list[dict[str, Any]] = Field(description="{path, sense[, reference]}")
    constraints: list[dict[str, Any]] = Field(default_factory=list, description="{path, op, value, text}")
    algorithm: str | None = Field(None, description="the sampler used (auto resolved)")
    evaluations: list[OptimizationEvaluation] = Field(description="every evaluation, re-evaluations included")
    feasible: list[int] = Field(default_factory=list, description="indices of the feasible search evaluations")
    front: list[FrontPoint] = Field(description="the Pareto front: feasible points no other one dominates by its "
                                    "interval, with their intervals")
    recommended: Recommended | None = None
    convergence: list[ConvergencePoint] = Field(default_factory=list, description="best value / hypervolume by "
                                                "evaluation")
    reference_point: list[float] | None = Field(None, description="hypervolume reference (objective units)")
    budget: dict[str, Any] = Field(default_factory=dict, description="budget and what was used of it")
    seed: int | None = Field(None, description="the optimiser's seed")
    common_seed: int | None = Field(None, description="the simulation seed of every candidate (common random numbers)")
    done: bool | None = None
    dominance: str | None = Field(None, description="the dominance rule used for the front")


class StudyResult(BaseModel):
    id: str
    status: str
    spec: dict[str, Any]
    n_cases: int
    n_succeeded: int
    n_failed: int
    columns: list[str]
    table: list[dict[str, Any]] = Field(description="one row per case: factors, seed, run_id, responses, status, error")
    summary: dict[str, Any]
    sobol: dict[str, Any] | None = Field(description="per response: S1, S1_conf, ST, ST_conf (SALib layout) and intervals")
    morris: dict[str, Any] | None = Field(description="per response: mu, mu_star, sigma, mu_star_conf")
    warnings: list[dict[str, Any]] = Field(default_factory=list, description="Sobol/Morris indices the sample cannot "
                                           "resolve (outside [0, 1], or an interval wider than the index), with the "
                                           "sample size to try: message, response, factor, index, value, conf, "
                                           "problem, samples, suggested_samples")
    effects: dict[str, Any] = Field(description="per response and factor: low/high group means, swing, Spearman rho")
    noise: dict[str, Any] = Field(default_factory=dict, description="per response: do the differences between cases "
                                  "exceed their Monte Carlo noise (chi^2 test on the cases' standard errors)")
    failed_cases: list[dict[str, Any]]
    optimization: OptimizationResult | None = Field(None, description="design optimize: every evaluation, the "
                                                    "feasible set, the Pareto front with intervals, the recommended "
                                                    "design and the convergence")
    artifacts: dict[str, str]
    created_at: datetime
    finished_at: datetime | None = None


class StudyCase(BaseModel):
    index: int = Field(description="case index in the design (row of the table)")
    study_id: str
    factors: dict[str, Any] = Field(description="the case's factor values, at their dotted parameter names")
    seed: int | None = Field(None, description="the case's seed")
    parameters: dict[str, Any] = Field(description="the case's full parameter set (base + factor values + seed), "
                                       "a POST /v1/runs body")
    status: Literal["pending", "submitted", "succeeded", "failed"]
    responses: dict[str, float | None] = Field(default_factory=dict, description="response values (units as the "
                                               "quantities named in the path)")
    stderr: dict[str, float | None] = Field(default_factory=dict, description="Monte Carlo standard error of each "
                                            "response, where it has one (unit of the response)")
    n_rovers: int | None = Field(None, description="rovers the case ran (mission.precision: the final count) [-]")
    precision: dict[str, Any] | None = Field(None, description="mission.precision: the PrecisionReport of the case")
    error: Problem | None = None
    run_id: str | None = Field(None, description="the case's full run: execution runs, or a batched case "
                                                 "run in full with POST .../run")
    links: dict[str, str] = Field(default_factory=dict)


def _ts(x: float | None) -> datetime | None:
    return None if x is None else datetime.fromtimestamp(x, tz=timezone.utc)


def _ss(st, settings) -> S.StudyStore:
    return S.StudyStore(st.r, settings.key_prefix, settings.run_ttl_s)


def _not_found(study_id: str) -> ProblemException:
    return ProblemException(404, f"no study {study_id}", kind="study-not-found", title="Study not found")


def _celery(request: Request, queue, settings):
    c = getattr(queue, "celery", None)
    if c is None:  # a queue without a Celery app (tests' recorders): one of our own, on the same broker
        c = getattr(request.app.state, "study_celery", None)
        if c is None:
            from ...worker import make_celery

            c = request.app.state.study_celery = make_celery(settings)
    return c


def _status(request: Request, ss: S.StudyStore, rec: dict) -> dict:
    counts, cached = ss.counts(rec["id"])
    counts = {"succeeded": 0, "failed": 0, "submitted": 0, **counts}
    n_recorded = sum(counts.values())
    n = rec["n_cases"]
    ended = counts["succeeded"] + counts["failed"]
    links = {"self": str(request.url_for("get_study", study_id=rec["id"]))}
    if rec["status"] == "succeeded":
        links["result"] = str(request.url_for("get_study_result", study_id=rec["id"]))
        for name in artifact_names(rec["spec"]):
            links[name] = str(request.url_for("get_study_artifact", study_id=rec["id"], name=name))
    spec = rec["spec"]
    text = S.status_text(rec["status"], n, counts)
    return {"id": rec["id"], "name": spec.get("name", ""), "status": rec["status"], "status_text": text,
            "design": {**{k: v for k, v in spec["design"].items() if k != "cases"}, "n_cases": n,
                       "factors": [f["name"] for f in spec["factors"]], "execution": spec.get("execution", "runs")},
            "progress": {"fraction": ended / n if n else 1.0, "cases_total": n, "cases_pending": n - n_recorded,
                         "cases_in_flight": counts["submitted"], "cases_succeeded": counts["succeeded"],
                         "cases_failed": counts["failed"], "cases_cached": cached},
            "created_at": _ts(rec["created_at"]), "started_at": _ts(rec.get("started_at")),
            "finished_at": _ts(rec.get("finished_at")), "last_updated_at": _ts(rec["updated_at"]),
            "error": rec.get("error"), "links": links}


@router.post("", status_code=202, response_model=StudyStatus, summary="Start a trade study",
             responses={**problem_responses(400, 401, 413, 422, 503)})
def submit_study(request: Request, response: Response, body: StudyRequest, settings: SettingsDep, st: StoreDep,
                 queue: QueueDep, owner: OwnerDep,
                 idempotency_key: Annotated[str | None, Header(max_length=255, description="replays return the first study")] = None):
    """202 + ``Location``. Factor names, the design and the base parameter set are checked here
    (422 naming the field); a *case* whose values are out of bounds is not rejected: it is
    recorded as a failed case of the study with its problem details. The same ``Idempotency-Key``
    with the same spec returns the first study; with a different spec, 422; a submission that
    failed (503) is never replayed."""
    from sim_core.studies import StudyError, build_design, parse_spec

    raw = body.model_dump(mode="json", exclude_unset=True)
    raw["base"] = body.base.model_dump(mode="json", exclude_unset=True)
    raw["design"] = body.design.model_dump(mode="json", exclude_unset=True)
    raw["factors"] = [f.model_dump(mode="json", exclude_unset=True) for f in body.factors]
    for f, m in zip(raw["factors"], body.factors):
        if m.distribution is not None:
            f["distribution"] = m.distribution.model_dump(mode="json", exclude_none=True)
    raw["responses"] = [r if isinstance(r, str) else r.model_dump(mode="json", exclude_none=True) for r in body.responses]
    for k in ("objectives", "constraints"):
        if body.design.__dict__.get(k) is not None:
            raw["design"][k] = [x if isinstance(x, str) else x.model_dump(mode="json", exclude_none=True)
                                for x in getattr(body.design, k)]
    if body.design.budget is not None:
        raw["design"]["budget"] = body.design.budget.model_dump(mode="json", exclude_none=True)
    try:  # parse_spec checks base, factor ranges / levels / distributions against the parameter schema
        spec = parse_spec(raw)
        design = None if spec.design.type == "optimize" else build_design(spec)
    except StudyError as exc:  # every problem at once, each naming its field (factors[0].range ...)
        kind = "invalid-parameters" if all(e["field"].startswith("base.") for e in exc.errors) else "invalid-study"
        raise ProblemException(422, str(exc), kind=kind, title="Invalid study", errors=exc.errors) from None
    except ValueError as exc:  # a sampler's own check (SALib / scipy)
        raise ProblemException(422, f"design: {exc}", kind="invalid-study", title="Invalid study",
                               errors=[{"field": "design", "message": str(exc)}]) from None
    check_study_cost(spec, design, settings)  # 422 / 429 when the study is over its budgets
    ss = _ss(st, settings)
    sid = uuid.uuid4().hex
    # the keys of studies and of runs are apart: one key may serve a run and a study
    idem = None if idempotency_key is None else f"study:{idempotency_key}"
    fingerprint = hashlib.sha256(json.dumps(spec.to_dict(), sort_keys=True).encode()).hexdigest()
    prior = None if idem is None else claim_idempotency(st, owner, idem, sid, fingerprint, settings, "study spec")
    if prior is not None:
        rec = ss.get(prior)
        if rec is not None:  # a replay: the first study
            response.headers["Location"] = f"{settings.api_v1_str}/studies/{rec['id']}"
            response.headers["Retry-After"] = str(settings.retry_after_s)
            return _status(request, ss, rec)
        st.idempotency_bind(owner, idem, sid, fingerprint, settings.idempotency_ttl_s)  # its record is gone
    if spec.design.type == "optimize":
        sd = spec.to_dict()
        n = S.planned_evaluations(spec, S.optimize_case_cost(spec))  # what the budget allows (progress)
        sid, token = ss.create(owner, sd, n, study_id=sid)
    else:
        sid, token = ss.create(owner, spec.to_dict(), len(design), study_id=sid)
    try:
        S.enqueue_tick(_celery(request, queue, settings), settings.queue, sid, token)
    except Exception:  # noqa: BLE001 - broker down: fail visibly
        ss.finish(sid, "failed", error={"type": "about:blank", "title": "Service Unavailable", "status": 503,
                                        "detail": "could not enqueue the study driver"})
        if idem is not None:
            st.forget_idempotency(owner, idem, sid)
        raise ProblemException(503, "the work queue is unavailable", headers={"Retry-After": "10"}) from None
    response.headers["Location"] = f"{settings.api_v1_str}/studies/{sid}"
    response.headers["Retry-After"] = str(settings.retry_after_s)
    return _status(request, ss, ss.get(sid))


@router.get("", response_model=StudyList, summary="List studies, newest first", responses={**problem_responses(401, 422)})
def list_studies(request: Request, st: StoreDep, settings: SettingsDep, _owner: OwnerDep,
                 limit: Annotated[int, Query(ge=1, le=100, description="page size")] = 20,
                 offset: Annotated[int, Query(ge=0, le=1_000_000, description="items to skip")] = 0):
    ss = _ss(st, settings)
    ids, total = ss.list(offset, limit)
    items = [_status(request, ss, rec) for rec in (ss.get(i) for i in ids) if rec is not None]
    nxt = str(request.url.include_query_params(offset=offset + limit, limit=limit)) if offset + limit < total else None
    return {"items": items, "total": total, "offset": offset, "limit": limit, "next": nxt}


@router.get("/{study_id}", response_model=StudyStatus, summary="Study status and progress",
            responses={**problem_responses(401, 404, 422)})
async def get_study(request: Request, study_id: StudyId, st: StoreDep, queue: QueueDep, settings: SettingsDep,
                    _owner: OwnerDep,
                    wait_s: Annotated[float, Query(ge=0, le=60, description="long poll: answer as soon as the study "
                                                   "has ended, at the latest after wait_s [s] (capped by the "
                                                   "server's max_wait_s); 0 answers at once")] = 0.0):
    """Status and progress of a study. With ``wait_s`` a client learns of the end at once, not at
    its next poll (one cheap status read every 50 ms on the server, as for runs)."""
    ss = _ss(st, settings)
    rec = await run_in_threadpool(ss.get, study_id)
    if rec is None:
        raise _not_found(study_id)
    wait_s = min(wait_s, settings.max_wait_s)
    if rec["status"] not in S.STUDY_TERMINAL and wait_s > 0:
        await long_poll(st.r, ss.key(study_id), S.STUDY_TERMINAL, wait_s)
        rec = await run_in_threadpool(ss.get, study_id) or rec
    await run_in_threadpool(_study_watchdog, request, st, queue, settings, ss, study_id, rec)
    return await run_in_threadpool(_status, request, ss, rec)


def _study_watchdog(request: Request, st, queue, settings, ss: S.StudyStore, study_id: str, rec: dict) -> None:
    """The driver chain was lost (killed worker, lost message) when its ticks stopped: start a new one."""
    if rec["status"] not in S.STUDY_TERMINAL and time.time() - rec.get("last_tick_at", 0.0) > max(
            10 * S.TICK_S, settings.aggregate_stale_s) and not st.r.exists(ss.key(study_id, "lock")):
        try:
            S.enqueue_tick(_celery(request, queue, settings), settings.queue, study_id, ss.new_tick(study_id))
        except Exception:  # noqa: BLE001 - never break a status read
            pass


@router.delete("/{study_id}", response_model=StudyStatus, summary="Cancel a study (the record is kept)",
               responses={202: {"model": StudyStatus, "description": "canceled"}, **problem_responses(401, 403, 404, 422)})
def cancel_study(request: Request, response: Response, study_id: StudyId, st: StoreDep, settings: SettingsDep,
                 _owner: OwnerDep):
    """Stops submitting cases and cancels the in-flight runs the study created (runs it shares
    through the run cache are left alone). 200 with the unchanged record if it had ended."""
    ss = _ss(st, settings)
    rec = ss.get(study_id)
    if rec is None:
        raise _not_found(study_id)
    require_owner(rec.get("owner"), _owner, settings, f"cancel study {study_id}")
    if S.cancel(ss, st, study_id):
        response.status_code = 202
    return _status(request, ss, ss.get(study_id))


def _finished(ss: S.StudyStore, study_id: str) -> dict:
    rec = ss.get(study_id)
    if rec is None:
        raise _not_found(study_id)
    if rec["status"] != "succeeded":
        raise ProblemException(409, f"study {study_id} is {rec['status']}; the result exists once it has succeeded",
                               kind="study-not-finished", title="Result not available", study_status=rec["status"])
    return rec


@router.get("/{study_id}/result", response_model=StudyResult,
            summary="Table of inputs and responses, Sobol' / Morris indices, main effects, failed cases",
            responses={200: {"content": {"text/csv": {"schema": {"type": "string"}}},
                             "description": "JSON (default) or the table as CSV (?format=csv)"},
                       **problem_responses(401, 404, 409, 422)})
def get_study_result(request: Request, study_id: StudyId, st: StoreDep, settings: SettingsDep, _owner: OwnerDep,
                     format: Annotated[Literal["json", "csv"], Query(description="json (default) or csv (the table)")] = "json"):
    from sim_core.studies import table_csv, table_rows
    from sim_core.studies.analysis import table_columns

    ss = _ss(st, settings)
    rec = _finished(ss, study_id)
    res = rec["result"]
    if S.is_optimize(rec["spec"]):
        spec = S.spec_and_design(study_id, rec["spec"])[0]
        rows = S.optimize_rows(spec, ss.cases(study_id))
        text = S.optimize_table_csv(spec, rows, res.get("optimization"))
    else:
        spec, design = S.spec_and_design(study_id, rec["spec"])
        rows = table_rows(spec, design, S.build_outcomes(ss, study_id, len(design)))
        text = None
    if format == "csv":
        return Response(text if text is not None else table_csv(spec, rows), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="{study_id}-table.csv"'})
    return {"id": study_id, "status": rec["status"], "spec": rec["spec"], "n_cases": res["n_cases"],
            "n_succeeded": res["n_succeeded"], "n_failed": res["n_failed"], "columns": table_columns(spec),
            "table": rows, "summary": res["summary"], "sobol": res.get("sobol"), "morris": res.get("morris"),
            "effects": res["effects"], "noise": res.get("noise") or {}, "failed_cases": res["failed_cases"],
            "optimization": res.get("optimization"),
            "artifacts": {n: str(request.url_for("get_study_artifact", study_id=study_id, name=n))
                          for n in artifact_names(rec["spec"])},
            "created_at": _ts(rec["created_at"]), "finished_at": _ts(rec.get("finished_at"))}


@router.get("/{study_id}/artifacts/{name}", summary="Download the table (CSV), the result (JSON) or a plot (PNG)",
            responses={200: {"content": {m: {} for m in set(ARTIFACTS.values())}, "description": "the file"},
                       206: {"description": "the requested byte range (Range: bytes=a-b)"},
                       503: {"description": "the artifact store is unavailable (Retry-After)"},
                       **problem_responses(401, 404, 409, 422)})
def get_study_artifact(request: Request, study_id: StudyId,
                       name: Annotated[str, PathParam(pattern="^(table\\.csv|result\\.json|sensitivity\\.png|tornado\\.png|scatter\\.png|pareto\\.png|convergence\\.png)$")],
                       st: StoreDep, settings: SettingsDep, _owner: OwnerDep):
    ss = _ss(st, settings)
    rec = _finished(ss, study_id)
    if name not in artifact_names(rec["spec"]):
        raise ProblemException(404, f"study {study_id} ({rec['spec']['design']['type']}) has no {name}",
                               kind="artifact-missing", title="Artifact not found")
    store = settings.artifact_store()
    try:
        S.ensure_plots(ss, study_id, store)  # plots: drawn on first request
    except StoreUnavailable as exc:
        raise ProblemException(503, str(exc), kind="store-unavailable", title="Artifact store unavailable",
                               headers={"Retry-After": "10"}) from None
    return artifact_response(request, store, study_key(study_id, name), ARTIFACTS[name], f"{study_id}-{name}",
                             missing=f"{name} of study {study_id} is no longer stored")


def _case_index(ss: S.StudyStore, study_id: str, index: int) -> tuple[dict, Any, Any]:
    rec = ss.get(study_id)
    if rec is None:
        raise _not_found(study_id)
    spec, design = S.spec_and_design(study_id, rec["spec"], ss)
    if not 0 <= index < len(design):
        raise ProblemException(404, f"study {study_id} has cases 0..{len(design) - 1}, not {index}",
                               kind="case-not-found", title="Case not found")
    return rec, spec, design


def _case_body(request: Request, ss: S.StudyStore, study_id: str, index: int, spec, design) -> dict:
    from sim_core.studies import case_parameters

    c = ss.case(study_id, index) or {"status": "pending"}
    run_id = c.get("run_id") or ss.full_run(study_id, index)
    links = {"study": str(request.url_for("get_study", study_id=study_id)),
             "self": str(request.url_for("get_study_case", study_id=study_id, index=index)),
             "run_in_full": str(request.url_for("run_study_case", study_id=study_id, index=index))}
    if run_id:
        links["run"] = str(request.url_for("get_run", run_id=run_id))
    values = {k: (v.item() if hasattr(v, "item") else v) for k, v in design.cases[index].items()}
    seed = design.seeds[index]
    params = c.get("params") or case_parameters(spec, design.cases[index], seed)  # optimize: as asked
    return {"index": index, "study_id": study_id, "factors": values, "seed": None if seed is None else int(seed),
            "parameters": params, "status": c["status"],
            "responses": c.get("responses") or {}, "stderr": c.get("stderr") or {}, "n_rovers": c.get("n_rovers"),
            "precision": c.get("precision"), "error": c.get("error"), "run_id": run_id, "links": links}


CaseIndex = Annotated[int, PathParam(ge=0, le=10_000_000, description="case index (row of the table)")]


@router.get("/{study_id}/cases/{index}", response_model=StudyCase, summary="One case: factors, parameters, responses",
            responses={**problem_responses(401, 404, 422)})
def get_study_case(request: Request, study_id: StudyId, index: CaseIndex, st: StoreDep, settings: SettingsDep,
                   _owner: OwnerDep):
    ss = _ss(st, settings)
    _, spec, design = _case_index(ss, study_id, index)
    return _case_body(request, ss, study_id, index, spec, design)


@router.post("/{study_id}/cases/{index}/run", status_code=202, response_model=RunStatus,
             summary="Run one case in full (maps, netCDF, mission metrics) as an ordinary run",
             responses={200: {"model": RunStatus, "description": "the case's run exists already"},
                        **problem_responses(401, 404, 409, 413, 422, 429, 503)})
def run_study_case(request: Request, response: Response, study_id: StudyId, index: CaseIndex, st: StoreDep,
                   queue: QueueDep, settings: SettingsDep, owner: OwnerDep):
    """A batched case keeps statistics only; this submits its parameters through ``POST /v1/runs``
    (same admission, dedup and run cache: the numbers are the case's, bit for bit) with labels
    ``study`` and ``study_case``. A case that reached ``mission.precision`` runs with its final
    rover count (identical statistics; the precision loop is not repeated). 200 with the existing
    run when the case has one (execution ``runs``, or run in full before)."""
    from ...models import RunRequest
    from . import runs

    ss = _ss(st, settings)
    _, spec, design = _case_index(ss, study_id, index)
    body = _case_body(request, ss, study_id, index, spec, design)
    if body["run_id"] and st.get(body["run_id"]) is not None:
        response.status_code = 200
        response.headers["Location"] = f"{settings.api_v1_str}/runs/{body['run_id']}"
        return runs.status_body(request, st, st.get(body["run_id"]), caller=owner, admins=settings.admins)
    params = body["parameters"]
    if body.get("precision") and body.get("n_rovers"):  # the case's final count, fixed
        params = {**params, "mission": {**params.get("mission", {}), "n_rovers": int(body["n_rovers"])}}
        params["mission"].pop("precision", None)
    req = RunRequest.model_validate({**params, "labels": {"study": study_id, "study_case": str(index)}})
    status = runs.submit_run(request, response, req, settings, st, queue, owner, None)
    ss.set_full_run(study_id, index, status["id"])
    return status
