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
                            (optimize: + factors, params, n_rovers, reevaluation_of, sent_at/started_at/
                            ended_at, pid, duplicate_of: the optimiser's state, see "optimisation" below)
    P:study:{id}:inflight   set of case indices whose run is queued or running
    P:study:{id}:case_status hash case index -> status; P:study:{id}:counts hash status -> cases;
    P:study:{id}:cached     set of case indices answered by the run cache (the three kept by set_case)
    P:study:{id}:fullruns   hash case index -> run id of a batched case run in full
    P:study:{id}:paramhash  optimize: hash sha256(candidate parameters) -> first case that ran them
    P:study:{id}:lock       driver lock (SET NX EX): one tick at a time
    P:studies               sorted set id -> created_at
"""

from __future__ import annotations

import json
import logging
import os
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

__all__ = ["status_text", "ensure_plots", "StudyStore", "advance", "study_advance", "STUDY_TERMINAL", "TICK_S", "build_outcomes",
           "is_optimize", "advance_optimize", "OPT_ARTIFACTS"]

log = logging.getLogger(__name__)

STUDY_TERMINAL = frozenset({"succeeded", "failed", "canceled"})
TICK_S = 0.5  # driver poll interval [s]
LOCK_S = 120
OPT_LOCK_S = 30  # an optimisation step (replay + ask) takes well under a second: a killed holder stalls little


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

    def create(self, owner: str, spec: dict, n_cases: int, study_id: str | None = None) -> tuple[str, str]:
        """A queued study record: (id, driver tick token). ``study_id``: an id chosen by the caller
        (the Idempotency-Key binding is made before the record)."""
        sid, token, now = study_id or uuid.uuid4().hex, uuid.uuid4().hex, time.time()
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
        for sub in ("", "cases", "case_status", "counts", "cached", "inflight", "fullruns", "paramhash"):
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

    # set_case only while the study has not ended: a cancel (finish(), WATCH/MULTI) and this script
    # are atomic with respect to each other, so nothing is asked or recorded after a cancel returned
    _SET_CASE_LIVE = """
local st = redis.call('HGET', KEYS[5], 'status')
if st == 'succeeded' or st == 'failed' or st == 'canceled' then return 0 end
""" + _SET_CASE

    def set_case_live(self, study_id: str, index: int, case: dict) -> bool:
        keys = [self.key(study_id, k) for k in ("cases", "case_status", "counts", "cached")] + [self.key(study_id)]
        return bool(self.r.eval(self._SET_CASE_LIVE, 5, *keys, str(index), json.dumps(json_safe(case)),
                                case.get("status", "?"), "1" if case.get("deduplicated") else "0", self.ttl))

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

    def lock(self, study_id: str, ex: int = LOCK_S) -> bool:
        return bool(self.r.set(self.key(study_id, "lock"), "1", nx=True, ex=ex))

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


def spec_and_design(study_id: str, spec_dict: dict, ss: "StudyStore | None" = None) -> tuple[StudySpec, DesignMatrix]:
    """Designs are deterministic in the spec (seeded), so they are rebuilt, not stored; cached per process.

    An optimisation has no design up front: its "design" is the evaluations recorded so far (the
    optimiser's candidates, in index order), read from ``ss`` (empty without it)."""
    if is_optimize(spec_dict):
        spec = _DESIGNS.get(study_id, (None,))[0]
        if spec is None:
            spec = parse_spec(spec_dict)
            _DESIGNS[study_id] = (spec, DesignMatrix(cases=[], unit=None, seeds=[], problem={}))
            while len(_DESIGNS) > 8:
                _DESIGNS.popitem(last=False)
        return spec, optimize_design(ss.cases(study_id) if ss is not None else {})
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
    if not ss.lock(study_id, OPT_LOCK_S if is_optimize(rec["spec"]) else LOCK_S):
        return "locked"
    try:
        ss.update(study_id, last_tick_at=repr(time.time()))
        if is_optimize(rec["spec"]):
            if rec["status"] == "queued" and not ss.start(study_id):
                return "done"
            return advance_optimize(ss, study_id, rec)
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
    if "result.json" not in have:
        return
    if all(name in have for name in PLOT_FILES) or all(name in have for name in OPT_PLOT_FILES):
        return
    result = json.loads(store.get(study_key(study_id, "result.json")).decode("utf-8"))
    _put_outputs(store, study_id, lambda d: write_plots(result, d))  # optimisations: pareto, convergence, scatter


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
    if is_optimize(rec["spec"]):
        return optimize_cases(ss, study_id, rec, start, stop, self.request.hostname)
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
        sd = json.loads(ss.r.hget(ss.key(study_id), "spec") or "{}")
        batched = sd.get("execution") == "batched" or is_optimize(sd)
        study_advance.apply_async((study_id, token), countdown=4 * TICK_S if batched else TICK_S,
                                  queue=settings.queue)
    return state


# ------------------------------------------------------------------------------------ optimisation
#
# ``design: {type: optimize}``: no design up front. The optimiser (sim_core.studies.optimize, ask/tell)
# proposes candidates; each is a batched case (``tumbleweed.study_cases`` with one index) recorded in
# ``P:study:{id}:cases`` *before* its task is sent (status ``submitted``, with its factors, full
# parameters, rover count and ``reevaluation_of``), and updated in place when it ends. Those records
# are the optimiser's whole state: whoever advances the study (the driver tick, or the worker that
# has just finished a case) holds the study lock, rebuilds the optimiser with
# ``Optimizer.replay(spec, history)`` and asks for as many candidates as there are free slots, so two
# workers never ask twice for the same index and an API or worker restart loses nothing.
# ``P:study:{id}:paramhash`` maps a candidate's canonical parameters to the first case that ran them:
# an identical candidate is answered from that case (``deduplicated``, counted as cached).

OPT_PLOT_FILES = ("pareto.png", "convergence.png", "scatter.png")  # sim_core.studies.plots.OPTIMIZE_PLOT_FILES
OPT_ARTIFACTS = ("table.csv", "result.json") + OPT_PLOT_FILES


def is_optimize(spec_dict: Any) -> bool:
    d = spec_dict.get("design") if isinstance(spec_dict, dict) else None
    return isinstance(d, dict) and d.get("type") == "optimize"


def _jsonable(v):
    return v.item() if hasattr(v, "item") else list(v) if isinstance(v, tuple) else v


def optimize_design(cases: dict[int, dict]) -> DesignMatrix:
    """The evaluations recorded so far as a design matrix (factors and seed of each index)."""
    n = max(cases) + 1 if cases else 0
    rows = [dict((cases.get(i) or {}).get("factors") or {}) for i in range(n)]
    seeds = [((cases.get(i) or {}).get("params") or {}).get("seed") for i in range(n)]
    return DesignMatrix(cases=rows, unit=None, seeds=seeds, problem={})


def opt_settings(spec_dict: dict) -> dict:
    """The optimize design block of a stored spec (budget, batch, ...)."""
    return dict((spec_dict or {}).get("design") or {})


def planned_cases(spec_dict: dict, per_case_steps: float | None = None) -> int:
    """Evaluations the budget allows (progress denominator): ``budget.cases``, else the rover-step
    budget over the per-case estimate."""
    import math

    b = opt_settings(spec_dict).get("budget") or {}
    if b.get("cases"):
        return int(b["cases"])
    if b.get("rover_steps") and per_case_steps:
        return max(1, int(math.ceil(float(b["rover_steps"]) / per_case_steps)))
    return 1


def optimize_case_cost(spec: StudySpec, n_rovers: int | None = None) -> float:
    """Worst expected rover-steps of one candidate: every corner of the factors that change the cost
    (``mission.*`` / ``numerics.*``: range ends, extreme levels), at ``mission.precision``'s worst
    case; ``n_rovers``: at that swarm size (a re-evaluation)."""
    import itertools

    from sim_core.cost import estimate_cost
    from sim_core.params import ParameterError, from_dict
    from sim_core.precision import worst_case
    from sim_core.studies.design import case_parameters as _cp

    costly = [f for f in spec.factors if f.name.split(".")[0] in ("mission", "numerics")
              and not (n_rovers and f.name == "mission.n_rovers")]
    ends = []
    for f in costly[:10]:  # 2^10 corners at most
        b = f.bounds()
        ends.append([f._cast(b[0]), f._cast(b[1])] if b else list(f.levels or [])[:1])
    worst = 0.0
    for combo in itertools.product(*ends) if ends else [()]:
        d = _cp(spec, dict(zip([f.name for f in costly], combo)), None)
        if n_rovers:
            d.setdefault("mission", {})["n_rovers"] = int(n_rovers)
        try:
            p = from_dict({k: d[k] for k in ("mission", "numerics") if k in d})
            worst = max(worst, float(estimate_cost(worst_case(p), threads=1).rover_steps))
        except (ParameterError, ValueError, TypeError, KeyError):
            continue
    return worst


def _reeval_rovers(spec: StudySpec) -> int | None:
    d = spec.design
    if getattr(d, "reevaluate_max", 0) == 0:
        return None
    if getattr(d, "reevaluate_rovers", None):
        return int(d.reevaluate_rovers)
    base = int(((spec.base or {}).get("mission") or {}).get("n_rovers") or 0)
    return 4 * base if base else None


def optimize_cost(spec: StudySpec) -> tuple[float, str, str]:
    """(estimated rover-steps, what was counted, the field to blame) of an optimisation: the search
    budget (``budget.cases`` x the costliest candidate, or ``budget.rover_steps``, whichever is
    smaller) plus ``reevaluate_max`` re-evaluations of the front (``sim_core.studies.optimize.cost_bound``)."""
    from sim_core.studies.optimize import cost_bound

    d = spec.design
    bound = cost_bound(spec)
    total = float(bound.get("rover_steps") or 0.0)
    per_case = optimize_case_cost(spec)
    by_cases = d.budget_cases * per_case if d.budget_cases else None
    if d.budget_rover_steps is not None and (by_cases is None or d.budget_rover_steps <= by_cases):
        field, what = "design.budget.rover_steps", f"the rover-step budget {d.budget_rover_steps:.3g}"
    else:
        field, what = "design.budget.cases", (f"{d.budget_cases} evaluations x {per_case:.3g} rover-steps (the "
                                              "costliest corner of the factors)")
    what += f" + the re-evaluations of up to {d.reevaluate_max} front points"
    return total, f"estimated integration steps of the optimisation ({what})", field


def planned_evaluations(spec: StudySpec, per_case_steps: float | None = None) -> int:
    """Evaluations the budget allows, re-evaluations included (progress denominator)."""
    try:
        from sim_core.studies.optimize import max_evaluations

        return int(max_evaluations(spec))
    except Exception:  # noqa: BLE001
        return planned_cases(spec.to_dict(), per_case_steps)


def _canonical(params: dict) -> str:
    import hashlib

    return hashlib.sha256(json.dumps(json_safe(params), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _history(cases: dict[int, dict]) -> list[dict]:
    """The stored evaluation records in the contract's layout for ``Optimizer.replay`` (ended ones)."""
    out = []
    for i in sorted(cases):
        c = cases[i]
        if c.get("status") not in ("succeeded", "failed"):
            continue
        out.append({"index": i, "factors": c.get("factors") or {}, "n_rovers": c.get("n_rovers"),
                    "reevaluation_of": c.get("reevaluation_of"),
                    "responses": {k: (float("nan") if v is None else v) for k, v in (c.get("responses") or {}).items()},
                    "stderr": {k: v for k, v in (c.get("stderr") or {}).items() if v is not None},
                    "failed": c.get("status") != "succeeded", "rover_steps": c.get("rover_steps")})
    return out


def _pending(cases: dict[int, dict]) -> list[dict]:
    return [{"index": i, "factors": cases[i].get("factors") or {}, "n_rovers": cases[i].get("n_rovers"),
             "reevaluation_of": cases[i].get("reevaluation_of"), "responses": None, "stderr": None, "failed": False,
             "pending": True}
            for i in sorted(cases) if cases[i].get("status") == "submitted"]


def replay_optimizer(spec: StudySpec, cases: dict[int, dict]):
    """The optimiser rebuilt from the stored records: every ended evaluation told, and the candidates
    still in flight known as asked (so the next ask continues after the highest index)."""
    from sim_core.studies.optimize import Optimizer

    return Optimizer.replay(spec, sorted(_history(cases) + _pending(cases), key=lambda h: h["index"]))


_CAPACITY: dict[str, tuple[float, int]] = {}


def worker_capacity(default: int = 4) -> int:
    """Pool processes of the workers on the queue (``inspect().stats()``, cached 30 s per process)."""
    hit = _CAPACITY.get("n")
    if hit and time.time() - hit[0] < 30:
        return hit[1]
    n = 0
    try:
        stats = celery_app.control.inspect(timeout=1.0).stats() or {}
        n = sum(int((s.get("pool") or {}).get("max-concurrency") or 0) for s in stats.values())
    except Exception:  # noqa: BLE001 - broker trouble: the default
        n = 0
    n = n or default
    _CAPACITY["n"] = (time.time(), n)
    return n


def _in_flight_cap(spec_dict: dict) -> int:
    b = opt_settings(spec_dict).get("batch")
    return int(b) if b else worker_capacity()


def _send_case(study_id: str, index: int) -> None:
    celery_app.send_task("tumbleweed.study_cases", args=[study_id, index, index + 1], queue=get_settings().queue)


def _copy_result(case: dict, src: dict, src_index: int) -> dict:
    for k in ("status", "responses", "stderr", "error", "precision", "rover_steps"):
        if k in src:
            case[k] = src[k]
    case.update(deduplicated=True, duplicate_of=src_index, n_rovers=src.get("n_rovers", case.get("n_rovers")))
    return case


def advance_optimize(ss: StudyStore, study_id: str, rec: dict) -> str:
    """One step of an optimisation (the caller holds the study lock): fill duplicates, re-send lost
    cases, ask for the free slots, send them; finish when the optimiser is done and nothing is in flight.
    An optimiser that cannot be rebuilt from the records fails the study visibly (not a retry loop)."""
    import redis

    if ss.status(study_id) in STUDY_TERMINAL:
        return "done"
    try:
        return _advance_optimize(ss, study_id, rec)
    except redis.RedisError:
        raise  # Redis away: the next tick tries again
    except Exception as exc:  # noqa: BLE001
        log.exception("optimisation %s: step failed", study_id)
        ss.finish(study_id, "failed", error={"type": "https://tumbleweed.example/problems/optimizer-failed",
                                             "title": "Optimiser failed", "status": 500,
                                             "detail": f"{type(exc).__name__}: {exc}"})
        return "done"


def _advance_optimize(ss: StudyStore, study_id: str, rec: dict) -> str:
    settings = get_settings()
    spec = spec_and_design(study_id, rec["spec"])[0]
    cases = ss.cases(study_id)
    now = time.time()
    for i, c in sorted(cases.items()):  # duplicates of a case that has ended meanwhile; lost tasks
        if c.get("status") != "submitted":
            continue
        j = c.get("duplicate_of")
        if j is not None:
            src = cases.get(j) or {}
            if src.get("status") in ("succeeded", "failed"):
                cases[i] = _copy_result(dict(c), src, j)
                cases[i]["ended_at"] = time.time()
                if not ss.set_case_live(study_id, i, cases[i]):
                    return "done"
                ss.drop_inflight(study_id, i)
        elif now - float(c.get("sent_at") or now) > settings.hard_time_limit_s + 30:
            c["sent_at"] = now  # its message was lost with a worker host: send it again (idempotent)
            if not ss.set_case_live(study_id, i, c):
                return "done"
            _send_case(study_id, i)
    opt = replay_optimizer(spec, cases)
    inflight = {i for i, c in cases.items() if c.get("status") == "submitted"}
    cap = _in_flight_cap(rec["spec"])
    while len(inflight) < cap and not opt.done():
        if ss.status(study_id) in STUDY_TERMINAL:
            return "done"  # canceled during this step
        cands = opt.ask(cap - len(inflight))
        if not cands:
            break
        for cand in cands:
            i = int(cand.index)
            if i in cases:  # never ask twice for an index (a replay that lost track would show here)
                log.error("study %s: optimiser proposed index %d again; stopping asks", study_id, i)
                return "more" if inflight else _finish_optimize(ss, study_id, spec, opt, cases)
            params = json_safe(cand.params)
            case: dict[str, Any] = {"status": "submitted", "run_id": None, "deduplicated": False, "responses": {},
                                    "error": None, "factors": {k: _jsonable(v) for k, v in cand.factors.items()},
                                    "params": params, "n_rovers": cand.n_rovers,
                                    "reevaluation_of": cand.reevaluation_of, "sent_at": time.time()}
            h = _canonical(params)
            first = ss.r.hget(ss.key(study_id, "paramhash"), h)
            if first is not None and int(first) in cases:
                j = int(first)
                src = cases[j]
                if src.get("status") in ("succeeded", "failed"):
                    case = _copy_result(case, src, j)
                    case["ended_at"] = case["sent_at"]
                    if not ss.set_case_live(study_id, i, case):
                        return "done"
                    cases[i] = case
                    opt.tell(i, {k: (float("nan") if v is None else v) for k, v in (case.get("responses") or {}).items()},
                             stderr={k: v for k, v in (case.get("stderr") or {}).items() if v is not None} or None,
                             failed=case["status"] != "succeeded")
                    continue
                case["duplicate_of"] = j  # served when case j ends
                if not ss.set_case_live(study_id, i, case):
                    return "done"
            else:
                if not ss.set_case_live(study_id, i, case):
                    return "done"  # canceled meanwhile: nothing asked after the cancel
                ss.r.hset(ss.key(study_id, "paramhash"), h, i)
                ss.r.expire(ss.key(study_id, "paramhash"), ss.ttl)
                ss.add_inflight(study_id, i)
                _send_case(study_id, i)
            cases[i] = case
            inflight.add(i)
    n = max(int(rec.get("n_cases") or 0), len(cases))
    if n != rec.get("n_cases"):
        ss.update(study_id, n_cases=n)
    if inflight:
        return "more"
    if not opt.done():
        log.warning("study %s: nothing in flight and no candidate asked, but the optimiser is not done: finishing",
                    study_id)
    return _finish_optimize(ss, study_id, spec, opt, cases)


def optimize_table_csv(spec: StudySpec, rows: list[dict], optimization: dict | None) -> str:
    """The case table of an optimisation: the usual columns, plus rovers, re-evaluation, feasibility
    and membership of the reported front."""
    import csv
    import io

    from sim_core.studies.analysis import table_columns

    ev = {e["index"]: e for e in (optimization or {}).get("evaluations") or []}
    front = {p["index"] for p in (optimization or {}).get("front") or []}
    cols = table_columns(spec)
    cols = cols[:-1] + ["n_rovers", "reevaluation_of", "feasible", "violation", "on_front", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        err = r.get("error")
        if isinstance(err, dict):
            err = err.get("detail") or err.get("title") or json.dumps(err)
        e = ev.get(r["case"]) or {}
        w.writerow([r["case"], r["status"], r.get("run_id") or "", r.get("deduplicated", False),
                    "" if r.get("seed") is None else r["seed"]]
                   + [json.dumps(v) if isinstance(v, (list, tuple)) else v
                      for v in (r["factors"].get(n) for n in spec.factor_names)]
                   + ["" if r["responses"].get(x.name) is None else repr(r["responses"][x.name]) for x in spec.responses]
                   + ["" if r.get("n_rovers") is None else r["n_rovers"],
                      "" if e.get("reevaluation_of") is None else e["reevaluation_of"],
                      "" if e.get("feasible") is None else e["feasible"],
                      "" if e.get("violation") is None else repr(e["violation"]),
                      r["case"] in front, err or ""])
    return buf.getvalue()


def optimize_rows(spec: StudySpec, cases: dict[int, dict]) -> list[dict]:
    from sim_core.studies.analysis import table_rows

    design = optimize_design(cases)
    outcomes = []
    for i in range(len(design)):
        c = cases.get(i)
        outcomes.append(None if c is None else CaseOutcome(
            status=c["status"] if c["status"] in ("succeeded", "failed") else "pending", error=c.get("error"),
            run_id=c.get("run_id"), deduplicated=bool(c.get("deduplicated")),
            responses={k: (float("nan") if v is None else v) for k, v in (c.get("responses") or {}).items()},
            stderr={k: v for k, v in (c.get("stderr") or {}).items() if v is not None}, n_rovers=c.get("n_rovers")))
    rows = table_rows(spec, design, outcomes)
    for r in rows:
        r["reevaluation_of"] = (cases.get(r["case"]) or {}).get("reevaluation_of")
    return rows


def _finish_optimize(ss: StudyStore, study_id: str, spec: StudySpec, opt, cases: dict[int, dict]) -> str:
    try:
        base = opt.study_result()  # analyze() over the evaluations + the optimization block
        optimization = json_safe(base.pop("optimization"))
        design = optimize_design(cases)
        base["table"] = optimize_rows(spec, cases)  # with run cache flags and rovers, as recorded
        base["n_cases"] = len(design)
        result = {**base, "optimization": optimization}
        rows = result["table"]
        json_result = json_safe(result)

        def write(d: Path) -> None:
            (d / "result.json").write_text(json.dumps(json_result, indent=1, default=str))
            (d / "table.csv").write_text(optimize_table_csv(spec, rows, optimization))

        _put_outputs(get_settings().artifact_store(), study_id, write)
        stored = {k: v for k, v in json_result.items() if k not in ("table", "columns", "spec")}
        ss.finish(study_id, "succeeded", result=stored, n_cases=str(len(design)))
    except Exception as exc:  # noqa: BLE001
        log.exception("optimisation %s: result failed", study_id)
        ss.finish(study_id, "failed", error={"type": "https://tumbleweed.example/problems/study-analysis-failed",
                                             "title": "Optimisation result failed", "status": 500,
                                             "detail": f"{type(exc).__name__}: {exc}"})
    return "done"


def cached_run_case(spec: StudySpec, params: dict) -> dict | None:
    """The run cache: a succeeded run of ``POST /v1/runs`` with these very parameters (same dedup key:
    canonical parameters, code and data version; a study case run in full, or a hand-made run)
    answers the candidate, ``deduplicated`` with its ``run_id``; None when there is none."""
    from . import _sim_adapter as sa
    from .tasks import store

    try:
        from .models import RunRequest

        raw = RunRequest.model_validate(params).model_dump(mode="json")  # what POST /v1/runs canonicalises
        raw.pop("labels", None)
        p, canon = sa.canonical(raw)
        run_id = store().find_dedup(sa.dedup_key(canon, sa.data_version(p.environment)))
        run = store().get(run_id) if run_id else None
        if run is None or run.get("status") != "succeeded" or not run.get("result"):
            return None
        return {"status": "succeeded", "run_id": run_id, "deduplicated": True, "error": None,
                "responses": extract_responses(spec, run["result"]), "stderr": response_stderr(spec, run["result"]),
                "n_rovers": (run.get("params") or {}).get("mission", {}).get("n_rovers"),
                **({"precision": run["result"]["precision"]} if run["result"].get("precision") else {})}
    except Exception:  # noqa: BLE001 - no usable cached run (a missing response, an invalid case): simulate
        return None


def optimize_cases(ss: StudyStore, study_id: str, rec: dict, start: int, stop: int, worker: str | None) -> str:
    """Candidates ``start <= i < stop`` in this worker (each as recorded when it was asked), then the
    next step of the optimiser if the study lock is free (else the driver tick takes it)."""
    settings = get_settings()
    spec = spec_and_design(study_id, rec["spec"])[0]
    for i in range(start, stop):
        c = ss.case(study_id, i)
        if c is None or c.get("status") != "submitted" or c.get("duplicate_of") is not None:
            continue  # ended already (a redelivered task) or served by its twin
        if ss.status(study_id) in STUDY_TERMINAL:
            return "canceled"
        c.update(started_at=time.time(), pid=os.getpid(), worker=worker)  # still submitted: a lost pool process
        if not ss.set_case_live(study_id, i, c):  # is visible, and its redelivered task runs the case again
            return "canceled"
        cached = cached_run_case(spec, c["params"])
        out = cached or run_case(spec, c["params"], settings.max_rover_sols)
        if ss.status(study_id) in STUDY_TERMINAL:
            return "canceled"
        if cached:
            c.update(cached)
            c.pop("worker", None)
        else:
            c.update({k: v for k, v in out.items() if k not in ("run_id", "deduplicated")})
            c["worker"] = worker
        c["ended_at"] = time.time()
        if not ss.set_case_live(study_id, i, c):
            return "canceled"
        ss.drop_inflight(study_id, i)
    ss.update(study_id, last_tick_at=repr(time.time()))
    t0 = time.monotonic()
    while not ss.lock(study_id, OPT_LOCK_S):  # another step is asking: wait for it (it may not see this case)
        if time.monotonic() - t0 > 2.0:
            return "ok"  # the driver tick takes the next step
        time.sleep(0.02)
    if True:
        try:
            rec = ss.get(study_id)
            if rec is not None and rec["status"] not in STUDY_TERMINAL:
                advance_optimize(ss, study_id, rec)
        finally:
            ss.unlock(study_id)
    return "ok"
