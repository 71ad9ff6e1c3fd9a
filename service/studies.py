"""Trade studies on the service: records in Redis, the fan-out driver and its Celery task.

A study's cases go through the *same* submission path as ``POST /v1/runs``
(:func:`service.api.routes.runs.submit_run`: validation, rover-sol cap, per-key active cap,
dedup/run cache, enqueueing), so an identical case is the existing run and a run submitted by
hand is reused by a study and vice versa. The driver is the ``tumbleweed.study_advance`` task:
each tick collects finished runs, submits pending cases (at most ``max_in_flight`` of the
study's runs queued or running, and backing off on 429/503), re-schedules itself, and when
every case has ended analyses the study (sim_core.studies) and writes its artifacts.
A case whose parameters are rejected, whose run fails or whose response is missing is recorded
as failed with its problem details; it never aborts the study.

Keys (``P`` = ``settings.key_prefix``)::

    P:study:{id}            hash: owner, status, spec (JSON, canonical), n_cases, next_case, tick,
                            created_at/started_at/finished_at/updated_at/last_tick_at, error, result (JSON)
    P:study:{id}:cases      hash case index -> {status, run_id, deduplicated, responses, error} JSON
    P:study:{id}:inflight   set of case indices whose run is queued or running
    P:study:{id}:case_status hash case index -> status; P:study:{id}:counts hash status -> cases;
    P:study:{id}:cached     set of case indices answered by the run cache (the three kept by set_case)
    P:study:{id}:fullruns   hash case index -> run id of a batched case run in full
    P:study:{id}:lock       driver lock (SET NX EX): one tick at a time
    P:studies               sorted set id -> created_at
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections import OrderedDict
from pathlib import Path
from typing import Any

from sim_core.studies import (CaseOutcome, ResponseError, analyze, build_design, case_parameters,
                              extract_responses, parse_spec, write_outputs)
from sim_core.studies.analysis import response_stderr
from sim_core.studies.design import DesignMatrix
from sim_core.studies.spec import StudySpec

from .core.config import get_settings
from .store import json_safe
from .worker import celery_app

__all__ = ["status_text", "ensure_plots", "StudyStore", "advance", "study_advance", "STUDY_TERMINAL", "TICK_S", "build_outcomes"]

log = logging.getLogger(__name__)

STUDY_TERMINAL = frozenset({"succeeded", "failed", "canceled"})
TICK_S = 0.5  # driver poll interval [s]
LOCK_S = 120


def status_text(status: str, n_cases: int, counts: dict[str, int]) -> str:
    """Status with what it hides: ``succeeded, 2 of 4 cases failed``; ``running (3 of 8 cases ended)``."""
    failed, ended = counts.get("failed", 0), counts.get("failed", 0) + counts.get("succeeded", 0)
    text = status
    if failed:
        text += f", {failed} of {n_cases} cases failed"
    if status in ("queued", "running"):
        text += f" ({ended} of {n_cases} cases ended)"
    elif status == "canceled" and ended < n_cases:
        text += f" after {ended} of {n_cases} cases"
    return text


def _put_outputs(store, study_id: str, write) -> None:
    """Run sim_core's writer ``write(dir)`` in a private temporary directory and put its files into
    the artifact store under ``studies/<id>/`` (each object whole)."""
    import tempfile

    from .artifacts import study_key

    with tempfile.TemporaryDirectory(prefix=f"tw-study-{study_id[:8]}-") as d:
        write(Path(d))
        store.put_dir(study_key(study_id), d)


class StudyStore:
    def __init__(self, client, prefix: str, ttl_s: int):
        self.r, self.p, self.ttl = client, prefix, ttl_s

    def key(self, study_id: str, *sub: str) -> str:
        return ":".join((self.p, "study", study_id, *sub))

    def create(self, owner: str, spec: dict, n_cases: int) -> tuple[str, str]:
        sid, token, now = uuid.uuid4().hex, uuid.uuid4().hex, time.time()
        pipe = self.r.pipeline()
        pipe.hset(self.key(sid), mapping={"id": sid, "owner": owner, "status": "queued", "spec": json.dumps(spec),
                                          "n_cases": n_cases, "next_case": 0, "tick": token,
                                          "created_at": repr(now), "updated_at": repr(now), "last_tick_at": repr(now)})
        pipe.expire(self.key(sid), self.ttl)
        pipe.zadd(f"{self.p}:studies", {sid: now})
        pipe.execute()
        return sid, token

    def get(self, study_id: str) -> dict | None:
        raw = self.r.hgetall(self.key(study_id))
        if not raw:
            return None
        rec: dict[str, Any] = dict(raw)
        for f in ("spec", "error", "result"):
            if f in rec:
                rec[f] = json.loads(rec[f])
        for f in ("n_cases", "next_case", "n_batches"):
            if f not in rec:
                continue
            rec[f] = int(rec[f])
        for f in ("created_at", "updated_at", "started_at", "finished_at", "last_tick_at"):
            if f in rec:
                rec[f] = float(rec[f])
        return rec

    def update(self, study_id: str, **fields: Any) -> None:
        m = {k: v if isinstance(v, (str, int)) else json.dumps(json_safe(v)) for k, v in fields.items()}
        m["updated_at"] = repr(time.time())
        self.r.hset(self.key(study_id), mapping=m)

    def finish(self, study_id: str, status: str, **fields: Any) -> bool:
        """Terminal status once (a canceled study is never turned into succeeded)."""
        with self.r.pipeline() as pipe:
            pipe.watch(self.key(study_id))
            if pipe.hget(self.key(study_id), "status") in STUDY_TERMINAL:
                pipe.reset()
                return False
            pipe.multi()
            m = {k: v if isinstance(v, str) else json.dumps(json_safe(v)) for k, v in fields.items()}
            now = repr(time.time())
            pipe.hset(self.key(study_id), mapping={"status": status, "finished_at": now, "updated_at": now, **m})
            try:
                pipe.execute()
            except Exception:  # noqa: BLE001 - WatchError: someone else ended it
                return False
        for sub in ("", "cases", "case_status", "counts", "cached", "inflight", "fullruns"):
            self.r.expire(self.key(study_id, sub) if sub else self.key(study_id), self.ttl)
        return True

    def start(self, study_id: str) -> bool:
        """queued -> running, atomically: a study canceled meanwhile stays canceled (issue 16)."""
        with self.r.pipeline() as pipe:
            try:
                pipe.watch(self.key(study_id))
                if pipe.hget(self.key(study_id), "status") != "queued":
                    pipe.reset()
                    return False
                pipe.multi()
                now = repr(time.time())
                pipe.hset(self.key(study_id), mapping={"status": "running", "started_at": now, "updated_at": now})
                pipe.execute()
                return True
            except Exception:  # noqa: BLE001 - WatchError: canceled (or started) meanwhile
                return False

    def status(self, study_id: str) -> str | None:
        return self.r.hget(self.key(study_id), "status")

    def n_ended(self, study_id: str) -> int:
        return int(self.r.hlen(self.key(study_id, "cases")))

    def cases(self, study_id: str) -> dict[int, dict]:
        return {int(k): json.loads(v) for k, v in self.r.hgetall(self.key(study_id, "cases")).items()}

    # the case record, its status and the per-status counters in one step: a status read is O(1)
    # (HGETALL of a small hash), not a parse of every case of a 10^4-case study on each poll
    _SET_CASE = """
local old = redis.call('HGET', KEYS[2], ARGV[1])
if old then redis.call('HINCRBY', KEYS[3], old, -1) end
redis.call('HSET', KEYS[1], ARGV[1], ARGV[2])
redis.call('HSET', KEYS[2], ARGV[1], ARGV[3])
redis.call('HINCRBY', KEYS[3], ARGV[3], 1)
if ARGV[4] == '1' then redis.call('SADD', KEYS[4], ARGV[1]) else redis.call('SREM', KEYS[4], ARGV[1]) end
for i = 1, 4 do redis.call('EXPIRE', KEYS[i], tonumber(ARGV[5])) end
return 1
"""

    def set_case(self, study_id: str, index: int, case: dict) -> None:
        keys = [self.key(study_id, k) for k in ("cases", "case_status", "counts", "cached")]
        self.r.eval(self._SET_CASE, 4, *keys, str(index), json.dumps(json_safe(case)), case.get("status", "?"),
                    "1" if case.get("deduplicated") else "0", self.ttl)

    def case(self, study_id: str, index: int) -> dict | None:
        raw = self.r.hget(self.key(study_id, "cases"), str(index))
        return None if raw is None else json.loads(raw)

    def recorded(self, study_id: str) -> set[int]:
        """Indices of the cases with a record (ended, or submitted as a run)."""
        return {int(k) for k in self.r.hkeys(self.key(study_id, "cases"))}

    def counts(self, study_id: str) -> tuple[dict[str, int], int]:
        """({status: cases}, cases answered by the run cache) without reading the case records
        (studies recorded before the counters existed are counted from their records)."""
        counts = {k: int(v) for k, v in self.r.hgetall(self.key(study_id, "counts")).items() if int(v)}
        if counts or not self.r.exists(self.key(study_id, "cases")):
            return counts, int(self.r.scard(self.key(study_id, "cached")))
        out: dict[str, int] = {}
        cached = 0
        for c in self.cases(study_id).values():
            out[c.get("status", "?")] = out.get(c.get("status", "?"), 0) + 1
            cached += bool(c.get("deduplicated"))
        return out, cached

    def full_run(self, study_id: str, index: int) -> str | None:
        """Run id of a batched case run in full (POST /v1/studies/{id}/cases/{i}/run), if any."""
        return self.r.hget(self.key(study_id, "fullruns"), str(index))

    def set_full_run(self, study_id: str, index: int, run_id: str) -> None:
        self.r.hset(self.key(study_id, "fullruns"), str(index), run_id)
        self.r.expire(self.key(study_id, "fullruns"), self.ttl)

    def inflight(self, study_id: str) -> set[int]:
        return {int(x) for x in self.r.smembers(self.key(study_id, "inflight"))}

    def add_inflight(self, study_id: str, index: int) -> None:
        self.r.sadd(self.key(study_id, "inflight"), index)
        self.r.expire(self.key(study_id, "inflight"), self.ttl)

    def drop_inflight(self, study_id: str, index: int) -> None:
        self.r.srem(self.key(study_id, "inflight"), index)

    def lock(self, study_id: str) -> bool:
        return bool(self.r.set(self.key(study_id, "lock"), "1", nx=True, ex=LOCK_S))

    def unlock(self, study_id: str) -> None:
        self.r.delete(self.key(study_id, "lock"))

    def new_tick(self, study_id: str) -> str:
        token = uuid.uuid4().hex
        self.update(study_id, tick=token, last_tick_at=repr(time.time()))
        return token

    def list(self, offset: int, limit: int) -> tuple[list[str], int]:
        k = f"{self.p}:studies"
        return list(self.r.zrevrange(k, offset, offset + limit - 1)), int(self.r.zcard(k))


# ------------------------------------------------------------------------------------ design cache

_DESIGNS: "OrderedDict[str, tuple[StudySpec, DesignMatrix]]" = OrderedDict()


def spec_and_design(study_id: str, spec_dict: dict) -> tuple[StudySpec, DesignMatrix]:
    """Designs are deterministic in the spec (seeded), so they are rebuilt, not stored; cached per process."""
    hit = _DESIGNS.get(study_id)
    if hit is None:
        spec = parse_spec(spec_dict)
        hit = _DESIGNS[study_id] = (spec, build_design(spec))
        while len(_DESIGNS) > 8:
            _DESIGNS.popitem(last=False)
    return hit


# ------------------------------------------------------------------------------------ submission

class _Ctx:
    """What ``runs.submit_run`` needs, outside of an HTTP request (the driver runs in a worker)."""

    def __init__(self, settings, run_store, queue, owner: str, request=None):
        self.settings, self.st, self.queue, self.owner = settings, run_store, queue, owner
        self.request = request or _internal_request(settings)


def _internal_request(settings):
    from fastapi import APIRouter
    from starlette.requests import Request

    from .api.routes import runs

    router = APIRouter()
    router.include_router(runs.router, prefix=settings.api_v1_str)
    return Request({"type": "http", "method": "POST", "path": f"{settings.api_v1_str}/studies", "root_path": "",
                    "scheme": "http", "server": ("tumbleweed-study-driver", 80), "headers": [], "query_string": b"",
                    "router": router})


class _Retry(Exception):
    """The service is busy (429 active-run cap, 503 queue down): leave the case pending."""


def submit_case(ctx: _Ctx, params: dict) -> dict:
    """POST /v1/runs semantics for one case; returns the run status body or raises ProblemException."""
    from fastapi import Response
    from pydantic import ValidationError

    from .api.problems import ProblemException, _field
    from .api.routes import runs
    from .models import RunRequest

    try:
        body = RunRequest.model_validate_json(json.dumps(params))
    except ValidationError as exc:  # the same problem details the API's validation handler gives
        items = [{"field": _field(tuple(e.get("loc", ()))) or "body", "message": e.get("msg", ""), "type": e.get("type")}
                 for e in exc.errors()]
        raise ProblemException(422, "; ".join(f"{i['field']}: {i['message']}" for i in items[:5]),
                               kind="invalid-parameters", title="Invalid parameters", errors=items) from None
    return runs.submit_run(ctx.request, Response(), body, ctx.settings, ctx.st, ctx.queue, ctx.owner, None)


def _problem_of(exc) -> dict:
    from .api.problems import problem_body

    return problem_body(exc.status, exc.detail, kind=exc.kind, title=exc.title, **exc.extra)


def _collect(ss: StudyStore, run_store, study_id: str, spec: StudySpec, index: int, case: dict) -> bool:
    """Update a submitted case from its run; True when the case has ended."""
    run = run_store.get(case["run_id"])
    if run is None:
        case.update(status="failed", error={"type": "about:blank", "title": "Run record missing", "status": 500,
                                            "detail": f"run {case['run_id']} no longer exists (expired?)"})
    elif run["status"] == "succeeded":
        try:
            case.update(status="succeeded", responses=extract_responses(spec, run["result"]), error=None,
                        stderr=response_stderr(spec, run["result"]),
                        n_rovers=(run.get("params") or {}).get("mission", {}).get("n_rovers"))
            if run["result"].get("precision"):  # a precision run: the case says how many rovers it took
                case["precision"] = run["result"]["precision"]
        except ResponseError as exc:
            case.update(status="failed", error={"type": "https://tumbleweed.example/problems/response-missing",
                                                "title": "Response missing", "status": 422, "detail": str(exc)})
    elif run["status"] in ("failed", "canceled"):
        case.update(status="failed", error=run.get("error") or {"type": "about:blank", "title": f"Run {run['status']}",
                                                                 "status": 500, "detail": f"run {run['status']}"})
    else:
        return False
    ss.set_case(study_id, index, case)
    ss.drop_inflight(study_id, index)
    return True


def advance(ss: StudyStore, ctx_factory, study_id: str) -> str:
    """One driver tick: ``"more"`` (call again), ``"done"``, ``"locked"`` or ``"gone"``."""
    rec = ss.get(study_id)
    if rec is None:
        return "gone"
    if rec["status"] in STUDY_TERMINAL:
        return "done"
    if not ss.lock(study_id):
        return "locked"
    try:
        ss.update(study_id, last_tick_at=repr(time.time()))
        spec, design = spec_and_design(study_id, rec["spec"])
        ctx = ctx_factory(rec["owner"])
        if rec["status"] == "queued" and not ss.start(study_id):
            return "done"  # canceled between the read above and now: never flip it back to running
        if spec.execution == "batched":
            return _advance_batched(ss, study_id, rec, spec, design)
        cases = ss.cases(study_id)
        for i in sorted(ss.inflight(study_id)):
            _collect(ss, ctx.st, study_id, spec, i, cases.get(i, {"status": "submitted", "run_id": None}))
        inflight = ss.inflight(study_id)
        nxt, n = rec["next_case"], rec["n_cases"]
        while nxt < n and len(inflight) < spec.max_in_flight:
            if ss.status(study_id) in STUDY_TERMINAL:
                return "done"  # canceled during this tick
            params = case_parameters(spec, design.cases[nxt], design.seeds[nxt])
            case: dict[str, Any] = {"status": "submitted", "run_id": None, "deduplicated": False, "responses": {},
                                    "error": None}
            try:
                status = submit_case(ctx, params)
            except Exception as exc:  # noqa: BLE001 - a failed case never aborts the study
                from .api.problems import ProblemException

                if isinstance(exc, ProblemException) and exc.status in (429, 503):
                    break  # busy: this case stays pending until a later tick
                if isinstance(exc, ProblemException):
                    case.update(status="failed", error=_problem_of(exc))
                else:
                    log.exception("study %s case %d: submission error", study_id, nxt)
                    case.update(status="failed", error={"type": "about:blank", "title": "Submission failed",
                                                        "status": 500, "detail": f"{type(exc).__name__}: {exc}"})
                ss.set_case(study_id, nxt, case)
            else:
                case.update(run_id=status["id"], deduplicated=bool(status.get("deduplicated")))
                ss.set_case(study_id, nxt, case)
                ss.add_inflight(study_id, nxt)
                if not _collect(ss, ctx.st, study_id, spec, nxt, case):  # a cached run may be finished already
                    inflight.add(nxt)
            nxt += 1
            ss.update(study_id, next_case=nxt)
        if nxt < n or ss.inflight(study_id):
            return "more"
        _finish(ss, study_id, spec, design)
        return "done"
    finally:
        ss.unlock(study_id)


def build_outcomes(ss: StudyStore, study_id: str, n: int) -> list[CaseOutcome | None]:
    cases = ss.cases(study_id)
    out: list[CaseOutcome | None] = []
    for i in range(n):
        c = cases.get(i)
        out.append(None if c is None else CaseOutcome(
            status=c["status"], error=c.get("error"), run_id=c.get("run_id"), deduplicated=bool(c.get("deduplicated")),
            responses={k: (float("nan") if v is None else v) for k, v in (c.get("responses") or {}).items()},
            stderr={k: v for k, v in (c.get("stderr") or {}).items() if v is not None}, n_rovers=c.get("n_rovers")))
    return out


def _finish(ss: StudyStore, study_id: str, spec: StudySpec, design: DesignMatrix) -> None:
    try:
        result = analyze(spec, design, build_outcomes(ss, study_id, len(design)))
        # the plots are drawn on their first request (ensure_plots): the study ends without matplotlib
        _put_outputs(get_settings().artifact_store(), study_id, lambda d: write_outputs(result, spec, d, plots=False))
        stored = {k: v for k, v in result.items() if k not in ("table", "columns", "spec")}
        ss.finish(study_id, "succeeded", result=stored)
    except Exception as exc:  # noqa: BLE001
        log.exception("analysis of study %s failed", study_id)
        ss.finish(study_id, "failed", error={"type": "https://tumbleweed.example/problems/study-analysis-failed",
                                             "title": "Study analysis failed", "status": 500,
                                             "detail": f"{type(exc).__name__}: {exc}"})


def ensure_plots(ss: StudyStore, study_id: str, store) -> None:
    """Draw a succeeded study's PNGs if they are not in the store yet (first request).

    The figures come from the stored result.json (written when the study ended), so every request
    sees the same plots; objects are written whole, so two concurrent first requests are harmless."""
    from sim_core.studies import PLOT_FILES, write_plots

    from .artifacts import study_key

    have = store.list(study_key(study_id))
    if all(name in have for name in PLOT_FILES) or "result.json" not in have:
        return
    result = json.loads(store.get(study_key(study_id, "result.json")).decode("utf-8"))
    _put_outputs(store, study_id, lambda d: write_plots(result, d))


def cancel(ss: StudyStore, run_store, study_id: str) -> bool:
    """Stop submitting; cancel the in-flight runs this study created (deduplicated ones belong to others)."""
    if not ss.finish(study_id, "canceled"):
        return False
    cases = ss.cases(study_id)
    for i in ss.inflight(study_id):
        c = cases.get(i) or {}
        if c.get("run_id") and not c.get("deduplicated"):
            rec = run_store.get(c["run_id"])
            if rec is not None and rec["status"] not in STUDY_TERMINAL:
                run_store.request_cancel(c["run_id"])
                if rec["status"] == "queued":
                    run_store.transition(c["run_id"], "canceled")
    return True


# ------------------------------------------------------------------------------------ batched cases

def plan_batches(spec: StudySpec, design: DesignMatrix) -> list[tuple[int, int]]:
    """Case ranges [start, stop) of the ``study_cases`` tasks: ``spec.batch_cases`` cases each, or
    about 1 s of expected one-thread kernel time (sim_core.cost), and up to 32 tasks so that the
    workers share the study evenly to its end (a task costs a few ms of bookkeeping); results never
    depend on the batching (each case has its own seed)."""
    import math

    n = len(design)
    size = spec.batch_cases
    if size is None:
        from sim_core.cost import estimate_cost
        from sim_core.params import ParameterError, from_dict

        try:
            est = estimate_cost(from_dict(case_parameters(spec, design.cases[0], design.seeds[0])), threads=1)
            per_case = max(est.expected_wall_s, 1e-3) + 0.01  # + bookkeeping of a case [s]
        except ParameterError:
            per_case = 0.1
        size = max(1, min(math.ceil(n / 32), math.ceil(1.0 / per_case), 256))
    return [(a, min(n, a + size)) for a in range(0, n, size)]


def _advance_batched(ss: StudyStore, study_id: str, rec: dict, spec: StudySpec, design: DesignMatrix) -> str:
    """Enqueue every batch once; afterwards only watch (the last batch task finishes the study)."""
    settings = get_settings()
    if "n_batches" not in rec:
        batches = plan_batches(spec, design)
        ss.update(study_id, n_batches=len(batches))
        for a, b in batches:
            celery_app.send_task("tumbleweed.study_cases", args=[study_id, a, b], queue=settings.queue)
    if ss.n_ended(study_id) < rec["n_cases"]:
        return "more"
    _finish(ss, study_id, spec, design)
    return "done"


def case_problem(exc: Exception) -> dict:
    """Problem details of a failed batched case (parameter errors name their field, like POST /v1/runs)."""
    from sim_core.params import ParameterError

    if isinstance(exc, ParameterError):
        return {"type": "https://tumbleweed.example/problems/invalid-parameters", "title": "Invalid parameters",
                "status": 422, "detail": str(exc), "errors": [{"field": exc.field, "message": exc.message}]}
    return {"type": "https://tumbleweed.example/problems/run-failed", "title": "Case failed", "status": 500,
            "detail": f"{type(exc).__name__}: {exc}"}


def run_case(spec: StudySpec, params: dict, max_rover_sols: float) -> dict:
    """One batched case in this worker: the case record (status, responses, stderr, n_rovers ...)."""
    from sim_core.params import ParameterError, from_dict
    from sim_core.precision import worst_case
    from sim_core.studies.analysis import response_stderr
    from sim_core.studies.runner import simulate_case

    from . import _sim_adapter as sa

    case: dict[str, Any] = {"status": "failed", "run_id": None, "deduplicated": False, "responses": {}, "error": None}
    try:
        p = from_dict(params)
        if sa.expected_rover_sols(worst_case(p)) > max_rover_sols:  # the same per-run cap as POST /v1/runs
            raise ParameterError("mission.n_rovers", f"n_rovers x sols must be <= {max_rover_sols:g}")
        t = time.perf_counter()
        result = simulate_case(params, metrics=spec.needs_metrics)
        case.update(wall_s=time.perf_counter() - t, kernel_s=result["wall_time_s"], n_rovers=result["n_rovers"],
                    rover_steps=result["rover_steps"])
        if "precision" in result:
            case["precision"] = result["precision"]
        case.update(status="succeeded", responses=extract_responses(spec, result),
                    stderr=response_stderr(spec, result))
    except ResponseError as exc:
        case["error"] = {"type": "https://tumbleweed.example/problems/response-missing", "title": "Response missing",
                         "status": 422, "detail": str(exc)}
    except Exception as exc:  # noqa: BLE001 - a failed case never aborts the study
        if not isinstance(exc, (ParameterError, ValueError)):
            log.exception("study case failed")
        case["error"] = case_problem(exc)
    return case


@celery_app.task(name="tumbleweed.study_cases", bind=True, acks_late=True, reject_on_worker_lost=True,
                 ignore_result=True)
def study_cases(self, study_id: str, start: int, stop: int) -> str:
    """Cases ``start <= i < stop`` of a batched study, one after the other in this process (the
    environment and the compiled kernel are built once per worker). Idempotent: a redelivered batch
    skips the cases already recorded. The task that records the last case finishes the study."""
    from .tasks import store

    settings = get_settings()
    ss = StudyStore(store().r, settings.key_prefix, settings.run_ttl_s)
    rec = ss.get(study_id)
    if rec is None or rec["status"] in STUDY_TERMINAL:
        return "nothing to do"
    spec, design = spec_and_design(study_id, rec["spec"])
    done = ss.recorded(study_id)
    for i in range(start, stop):
        if i in done:
            continue
        if ss.status(study_id) in STUDY_TERMINAL:
            return "canceled"
        case = run_case(spec, case_parameters(spec, design.cases[i], design.seeds[i]), settings.max_rover_sols)
        case["worker"] = self.request.hostname
        ss.set_case(study_id, i, case)
    ss.update(study_id, last_tick_at=repr(time.time()))  # the batches are the driver's heartbeat
    if ss.n_ended(study_id) >= rec["n_cases"] and ss.lock(study_id):
        try:
            if ss.status(study_id) not in STUDY_TERMINAL:
                _finish(ss, study_id, spec, design)
        finally:
            ss.unlock(study_id)
    return "ok"


# ------------------------------------------------------------------------------------ Celery task

def _worker_ctx_factory():
    from .api.deps import RunQueue
    from .tasks import store

    settings = get_settings()
    queue = RunQueue(celery_app, settings.queue)
    request = _internal_request(settings)
    return lambda owner: _Ctx(settings, store(), queue, owner, request)


def enqueue_tick(celery, queue_name: str, study_id: str, token: str, countdown: float | None = None) -> None:
    celery.send_task("tumbleweed.study_advance", args=[study_id, token], queue=queue_name, countdown=countdown)


@celery_app.task(name="tumbleweed.study_advance", bind=True, acks_late=True, ignore_result=True)
def study_advance(self, study_id: str, token: str) -> str:
    from .tasks import store

    settings = get_settings()
    ss = StudyStore(store().r, settings.key_prefix, settings.run_ttl_s)
    if ss.r.hget(ss.key(study_id), "tick") != token:
        return "stale tick"  # the API's watchdog started a new chain
    state = advance(ss, _worker_ctx_factory(), study_id)
    if state in ("more", "locked"):
        batched = json.loads(ss.r.hget(ss.key(study_id), "spec") or "{}").get("execution") == "batched"
        study_advance.apply_async((study_id, token), countdown=4 * TICK_S if batched else TICK_S,
                                  queue=settings.queue)
    return state
