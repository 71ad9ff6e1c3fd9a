"""/v1/runs: submit, inspect, cancel and list Monte Carlo runs; fetch results and products.

DELETE means *cancel*, not forget (Microsoft async request-reply; Google's CancelOperation):
the run ends as ``canceled`` and its record stays readable until it expires (``run_ttl_s``).
Cancellation is best-effort: a run whose last chunk is already done may still succeed.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Header, Path as PathParam, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import FileResponse

from ... import _sim_adapter as sa
from ...models import TERMINAL, RunList, RunRequest, RunResult, RunStatus
from ...store import RunStore, json_safe
from ..deps import OwnerDep, QueueDep, SettingsDep, StoreDep
from ..problems import ProblemException, problem_responses

router = APIRouter(prefix="/runs", tags=["runs"])

RunId = Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$", description="run id (32 hex digits)")]
ARTIFACTS = {"trajectories": ("trajectories.nc", "application/x-netcdf"), "map": ("map.png", "image/png"),
             "coverage": ("coverage.png", "image/png"), "plots": ("plots.png", "image/png")}


def _ts(x: float | None) -> datetime | None:
    return None if x is None else datetime.fromtimestamp(x, tz=timezone.utc)


def _not_found(run_id: str) -> ProblemException:
    return ProblemException(404, f"no run {run_id}", kind="run-not-found", title="Run not found")


def status_body(request: Request, st: RunStore, rec: dict, *, partial: bool = True, deduplicated: bool = False) -> dict:
    run_id, chunks = rec["id"], rec["chunks"]
    n = chunks[-1][1] if chunks else 0
    terminal = rec["status"] in TERMINAL
    summaries = st.chunk_summaries(run_id) if partial and not terminal else {}
    done_idx = st.done_indices(run_id)
    if rec["status"] == "succeeded":
        done_idx = set(range(len(chunks)))
    prog = st.progress(run_id)
    frac_num, rovers_done = 0.0, 0
    for i, (a, b) in enumerate(chunks):
        if i in done_idx:
            frac_num += b - a
            rovers_done += b - a
        elif i in prog and prog[i]["steps_total"]:
            frac_num += (b - a) * prog[i]["steps_done"] / prog[i]["steps_total"]
            rovers_done += prog[i]["rovers_done"]
    fraction = min(1.0, frac_num / n) if n else 1.0
    chunks_done = len(done_idx)
    eta = None
    if not terminal and rec.get("started_at") and chunks_done and 0 < fraction < 1:
        eta = (time.time() - rec["started_at"]) * (1 - fraction) / fraction
    links = {"self": str(request.url_for("get_run", run_id=run_id))}
    if rec["status"] == "succeeded":
        links["result"] = str(request.url_for("get_result", run_id=run_id))
    return {
        "id": run_id, "status": rec["status"], "target_status": rec.get("target_status", "succeeded"),
        "cancel_requested": rec["cancel_requested"], "deduplicated": deduplicated,
        "owner": rec.get("owner"), "labels": rec.get("labels") or {},
        "progress": {"fraction": fraction, "chunks_done": chunks_done, "chunks_total": len(chunks),
                     "rovers_done": min(rovers_done, n), "rovers_total": n,
                     "rover_sols_done": sum(p.get("rover_sols_done", 0.0) for p in prog.values()),
                     "rover_sols_total": rec.get("rover_sols_total", 0.0)},
        "eta_seconds": eta,
        "partial": json_safe(sa.partial_statistics([summaries[i] for i in sorted(summaries) if i in done_idx])),
        "created_at": _ts(rec["created_at"]), "started_at": _ts(rec.get("started_at")),
        "finished_at": _ts(rec.get("finished_at")), "last_updated_at": _ts(rec["updated_at"]),
        "error": rec.get("error"), "links": links,
    }


def _watchdog(st: RunStore, queue, rec: dict, stale_s: float) -> None:
    """Re-trigger aggregation when every chunk is done but nothing finished the run."""
    if rec["status"] in TERMINAL or st.chunks_done(rec["id"]) < len(rec["chunks"]) or st.aggregate_locked(rec["id"]):
        return
    asked = float(rec.get("aggregate_requested_at") or 0.0)
    if time.time() - asked > stale_s:
        st.reset_aggregate_request(rec["id"])
        queue.enqueue_aggregate(rec["id"])


def _accepted(response: Response, settings, run_id: str, request: Request) -> None:
    response.headers["Location"] = f"{settings.api_v1_str}/runs/{run_id}"
    response.headers["Retry-After"] = str(settings.retry_after_s)


@router.post("", status_code=202, response_model=RunStatus,
             summary="Submit a Monte Carlo run",
             responses={**problem_responses(400, 401, 409, 413, 422, 429, 503)})
def submit_run(request: Request, response: Response, body: RunRequest, settings: SettingsDep, st: StoreDep,
               queue: QueueDep, owner: OwnerDep,
               idempotency_key: Annotated[str | None, Header(max_length=255, description="replays return the first run")] = None):
    """Body: the nested parameter dict of ``sim_core.params.to_dict`` (omitted fields: Table 9 defaults).

    202 + ``Location`` + ``Retry-After``. The same ``Idempotency-Key`` with the same body returns the
    first run; with a different body, 422. Identical canonical parameters + seed + code + data
    version return the existing run (``deduplicated: true``) unless it failed or was canceled."""
    from sim_core.params import ParameterError

    raw = body.model_dump(mode="json")
    labels = raw.pop("labels", None) or {}
    try:
        params, canon = sa.canonical(raw)
    except ParameterError as exc:
        raise ProblemException(422, f"{exc.field}: {exc.message}", kind="invalid-parameters", title="Invalid parameters",
                               errors=[{"field": exc.field, "message": exc.message}]) from None
    env = params.environment
    if env.terrain != "builtin" and env.terrain not in settings.terrain_files:
        raise _field_problem("environment.terrain", "not a terrain this server offers (see GET /v1/environments)")
    if env.mcd_dir is not None and env.mcd_dir not in settings.mcd_dirs:
        raise _field_problem("environment.mcd_dir", "not an MCD directory this server offers (see GET /v1/environments)")
    rover_sols = sa.expected_rover_sols(params)
    if rover_sols > settings.max_rover_sols:
        raise ProblemException(422, f"run of {rover_sols:.3g} rover-sols exceeds the cap of {settings.max_rover_sols:.3g}",
                               kind="run-too-large", title="Run too large",
                               errors=[{"field": "mission.n_rovers", "message": f"n_rovers x sols must be <= {settings.max_rover_sols:g}"}])

    fingerprint = hashlib.sha256(json.dumps(canon, sort_keys=True).encode()).hexdigest()
    run_id = uuid.uuid4().hex
    if idempotency_key is not None:
        prior = st.idempotency_claim(owner, idempotency_key, run_id, fingerprint, settings.idempotency_ttl_s)
        if prior is not None:
            if prior["fingerprint"] != fingerprint:
                raise ProblemException(422, "Idempotency-Key was already used with a different request body",
                                       kind="idempotency-key-reused", title="Idempotency-Key reused")
            rec = st.get(prior["id"])
            if rec is not None:
                _accepted(response, settings, rec["id"], request)
                return status_body(request, st, rec, partial=False)
            st.idempotency_bind(owner, idempotency_key, run_id, fingerprint, settings.idempotency_ttl_s)

    try:
        dkey = sa.dedup_key(canon, sa.data_version(env))
    except Exception as exc:  # noqa: BLE001 - e.g. an unreadable configured terrain file
        raise _field_problem("environment", f"cannot load the environment: {exc}") from None
    existing = _live_run(st, st.find_dedup(dkey))
    if existing is not None:
        return _dedup_reply(request, response, settings, st, existing, owner, idempotency_key, fingerprint)

    if st.active_count(owner) >= settings.max_active_runs_per_key:
        raise ProblemException(429, f"{settings.max_active_runs_per_key} runs already queued or running for this key",
                               kind="too-many-runs", title="Too many active runs",
                               headers={"Retry-After": str(10 * settings.retry_after_s)})
    chunks = sa.plan_chunks(params.mission.n_rovers, settings.chunk_rovers, settings.max_chunks,
                            rover_sols / max(params.mission.n_rovers, 1), settings.chunk_rover_sols)
    st.create(owner=owner, params=canon, chunks=chunks, dedup_key=dkey, rover_sols_total=rover_sols, run_id=run_id,
              labels=labels)
    holder = st.claim_dedup(dkey, run_id)
    if holder is not None and holder != run_id:
        other = _live_run(st, holder)
        if other is not None:  # lost a race against an identical submission
            st.delete_unstarted(run_id, owner)
            return _dedup_reply(request, response, settings, st, other, owner, idempotency_key, fingerprint)
        st.replace_dedup(dkey, holder, run_id)
    try:
        queue.enqueue_chunks(run_id, len(chunks))
    except Exception as exc:  # noqa: BLE001 - broker down: fail visibly, nothing half-queued stays "queued"
        st.transition(run_id, "failed", error={"type": "about:blank", "title": "Service Unavailable", "status": 503,
                                               "detail": f"could not enqueue: {exc}"})
        raise ProblemException(503, "the work queue is unavailable", headers={"Retry-After": "10"}) from None
    _accepted(response, settings, run_id, request)
    return status_body(request, st, st.get(run_id), partial=False)


def _field_problem(field: str, message: str) -> ProblemException:
    return ProblemException(422, f"{field}: {message}", kind="invalid-parameters", title="Invalid parameters",
                            errors=[{"field": field, "message": message}])


def _live_run(st: RunStore, run_id: str | None) -> dict | None:
    if not run_id:
        return None
    rec = st.get(run_id)
    return rec if rec is not None and rec["status"] not in ("failed", "canceled") else None


def _dedup_reply(request, response, settings, st, rec, owner, idempotency_key, fingerprint):
    if idempotency_key is not None:
        st.idempotency_bind(owner, idempotency_key, rec["id"], fingerprint, settings.idempotency_ttl_s)
    _accepted(response, settings, rec["id"], request)
    return status_body(request, st, rec, partial=False, deduplicated=True)


@router.get("", response_model=RunList, summary="List runs, newest first", responses={**problem_responses(401, 422)})
def list_runs(request: Request, st: StoreDep, _owner: OwnerDep,
              limit: Annotated[int, Query(ge=1, le=100, description="page size")] = 20,
              offset: Annotated[int, Query(ge=0, le=1_000_000, description="items to skip")] = 0):
    ids, total = st.list(offset, limit)
    items = [status_body(request, st, rec, partial=False) for rec in (st.get(i) for i in ids) if rec is not None]
    nxt = None
    if offset + limit < total:
        nxt = str(request.url.include_query_params(offset=offset + limit, limit=limit))
    return {"items": items, "total": total, "offset": offset, "limit": limit, "next": nxt}


@router.get("/{run_id}", response_model=RunStatus, summary="Run status, progress, ETA and partial statistics",
            responses={**problem_responses(401, 404, 422)})
async def get_run(request: Request, run_id: RunId, st: StoreDep, queue: QueueDep, settings: SettingsDep,
                  _owner: OwnerDep,
                  wait_s: Annotated[float, Query(ge=0, le=60, description="long poll: answer as soon as the run has "
                                                 "ended, at the latest after wait_s [s] (capped by the server's "
                                                 "max_wait_s); 0 answers at once")] = 0.0):
    """Status of a run. With ``wait_s`` a client learns of the end at once instead of at its next
    poll, and the server does the waiting with one cheap status read every 50 ms."""
    rec = await run_in_threadpool(st.get, run_id)
    if rec is None:
        raise _not_found(run_id)
    deadline = time.monotonic() + min(wait_s, settings.max_wait_s)
    if rec["status"] not in TERMINAL and time.monotonic() < deadline:
        key = st.run_key(run_id)
        while time.monotonic() < deadline:
            await asyncio.sleep(min(0.05, max(deadline - time.monotonic(), 0.0)))
            if await run_in_threadpool(st.r.hget, key, "status") in TERMINAL:
                break
        rec = await run_in_threadpool(st.get, run_id) or rec
    try:
        await run_in_threadpool(_watchdog, st, queue, rec, settings.aggregate_stale_s)
    except Exception:  # noqa: BLE001 - the watchdog must never break a status read
        pass
    return await run_in_threadpool(status_body, request, st, rec)


@router.delete("/{run_id}", response_model=RunStatus, summary="Cancel a run (the record is kept)",
               responses={202: {"model": RunStatus, "description": "cancel requested"}, **problem_responses(401, 404, 422)})
def cancel_run(request: Request, response: Response, run_id: RunId, st: StoreDep, _owner: OwnerDep):
    """202 when a cancel was requested for a queued or running run (queued runs end at once, running
    ones at the next kernel batch); 200 with the unchanged record when the run had already ended."""
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    if rec["status"] in TERMINAL:
        return status_body(request, st, rec, partial=False)
    st.request_cancel(run_id)
    if rec["status"] == "queued":
        st.transition(run_id, "canceled")
    response.status_code = 202
    return status_body(request, st, st.get(run_id), partial=False)


@router.get("/{run_id}/result", response_model=RunResult, summary="Final statistics, parameters, provenance, products",
            responses={**problem_responses(401, 404, 409, 422)})
def get_result(request: Request, run_id: RunId, st: StoreDep, _owner: OwnerDep):
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    if rec["status"] != "succeeded":
        raise ProblemException(409, f"run {run_id} is {rec['status']}; the result exists once it has succeeded",
                               kind="run-not-finished", title="Result not available", run_status=rec["status"])
    res: dict[str, Any] = rec["result"]
    return {"id": run_id, "statistics": res["statistics"], "metrics": res.get("metrics", {}),
            "parameters": rec["params"], "provenance": res["provenance"],
            "artifacts": {k: str(request.url_for("get_artifact", run_id=run_id, name=k)) for k in ARTIFACTS},
            "wall_time_s": res["wall_time_s"], "created_at": _ts(rec["created_at"]),
            "finished_at": _ts(rec.get("finished_at"))}


@router.get("/{run_id}/artifacts/{name}", summary="Download a product: trajectories (netCDF), map, coverage or plots (PNG)",
            response_class=FileResponse,
            responses={200: {"content": {"application/x-netcdf": {}, "image/png": {}}, "description": "the file"},
                       **problem_responses(401, 404, 409, 422)})
def get_artifact(request: Request, run_id: RunId, name: Annotated[str, PathParam(pattern="^(trajectories|map|coverage|plots)$")],
                 st: StoreDep, settings: SettingsDep, _owner: OwnerDep):
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    if rec["status"] != "succeeded":
        raise ProblemException(409, f"run {run_id} is {rec['status']}", kind="run-not-finished", title="Result not available")
    fname, media = ARTIFACTS[name]
    path = Path(settings.artifacts_dir) / "runs" / run_id / fname
    if not path.is_file():
        raise ProblemException(404, f"{name} of run {run_id} is no longer stored", kind="artifact-missing")
    return FileResponse(path, media_type=media, filename=f"{run_id}-{fname}")
