"""/v1/runs: submit, inspect, cancel and list Monte Carlo runs; fetch results and products.

DELETE means *cancel*, not forget (Microsoft async request-reply; Google's CancelOperation):
the run ends as ``canceled`` and its record stays readable until it expires (``run_ttl_s``).
Cancellation is best-effort: a run whose last chunk is already done may still succeed.
"""

from __future__ import annotations

import hashlib
import logging
import json
import time
import uuid
from datetime import datetime, timezone
from typing import Annotated, Any

from fastapi import APIRouter, Header, Path as PathParam, Query, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field

from ... import _sim_adapter as sa
from ...artifacts import StoreUnavailable, run_key
from ...models import TERMINAL, RunList, RunRequest, RunResult, RunStatus
from ...store import RunStore, json_safe
from ..downloads import artifact_response
from ..deps import OwnerDep, QueueDep, SettingsDep, StoreDep, claim_idempotency, cost_problem, long_poll, require_owner
from ..problems import ProblemException, problem_responses

router = APIRouter(prefix="/runs", tags=["runs"])
log = logging.getLogger(__name__)

class RunLabels(BaseModel):
    model_config = ConfigDict(extra="forbid")
    labels: RunRequest.model_fields["labels"].annotation = Field(  # the same bounds as at submission
        max_length=32, description="the run's new labels (replace the old ones; null: none)")


RunId = Annotated[str, PathParam(pattern=r"^[0-9a-f]{32}$", description="run id (32 hex digits)")]
ARTIFACTS = {"trajectories": ("trajectories.nc", "application/x-netcdf"), "map": ("map.png", "image/png"),
             "coverage": ("coverage.png", "image/png"), "plots": ("plots.png", "image/png")}


def _ts(x: float | None) -> datetime | None:
    return None if x is None else datetime.fromtimestamp(x, tz=timezone.utc)


def _not_found(run_id: str) -> ProblemException:
    return ProblemException(404, f"no run {run_id}", kind="run-not-found", title="Run not found")


def _owned_record(st, run_id: str, owner, settings, action: str) -> dict:
    """The run's record, if it exists (404) and ``owner`` may ``action`` it (403)."""
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    require_owner(rec.get("owner"), owner, settings, f"{action} run {run_id}")
    return rec


def status_body(request: Request, st: RunStore, rec: dict, *, partial: bool = True, deduplicated: bool = False,
                caller: str | None = None, admins: frozenset[str] = frozenset()) -> dict:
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
        "read_only": caller is not None and rec.get("owner") not in (None, caller) and caller not in admins,
        "pinned": st.pinned(run_id), "archived": rec.get("archived") == "1",
        "progress": {"fraction": fraction, "chunks_done": chunks_done, "chunks_total": len(chunks),
                     "rovers_done": min(rovers_done, n), "rovers_total": n,
                     "rover_sols_done": sum(p.get("rover_sols_done", 0.0) for p in prog.values()),
                     "rover_sols_total": rec.get("rover_sols_total", 0.0)},
        "eta_seconds": eta,
        "partial": json_safe(sa.partial_statistics([summaries[i] for i in sorted(summaries) if i in done_idx])),
        "created_at": _ts(rec["created_at"]), "started_at": _ts(rec.get("started_at")),
        "finished_at": _ts(rec.get("finished_at")), "last_updated_at": _ts(rec["updated_at"]),
        "error": rec.get("error"), "links": links,
        **({"precision": _precision_status(rec)} if _adaptive(rec) else {}),
    }


def _adaptive(rec: dict) -> bool:
    return (rec.get("params") or {}).get("mission", {}).get("precision", {}).get("ci_halfwidth_rel") is not None


def _precision_status(rec: dict) -> dict:
    """A precision run's rover count is adaptive: ``progress.rovers_total`` (and the ETA) cover the
    rovers planned so far; rounds are added until the interval is narrow enough or ``max_rovers``."""
    pr = rec["params"]["mission"]["precision"]
    report = rec.get("precision_report")
    return json_safe({"adaptive": True, "response": pr["response"], "target_rel": pr["ci_halfwidth_rel"],
                      "max_rovers": pr["max_rovers"], "batches": rec.get("precision_batches") or [],
                      "rovers_total_final": bool(report), "last_round": rec.get("precision_last"),
                      "report": report})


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


def admit(params, settings, n_field: str = "mission.n_rovers"):
    """Per-run admission by cost (``sim_core.cost``): 422 naming the parameter, the estimate and the limit.

    Bounds: integration steps of the run, stored tracks, rovers (their per-rover results live in
    Redis) and the kernel time of the longest-lived rover (a rover cannot be split across chunks).
    ``n_field``: the parameter a rover-count limit names (a precision run is admitted at its
    worst case, ``mission.precision.max_rovers``)."""
    from sim_core.constants import SOL_S
    from sim_core.cost import STEPS_PER_S_PER_THREAD, estimate_cost, expected_horizon_sols

    cost = estimate_cost(params, threads=1)  # a pool process runs the kernel on one thread
    if params.mission.n_rovers > settings.max_rovers_per_run:
        raise cost_problem(n_field, "rovers", params.mission.n_rovers, settings.max_rovers_per_run,
                           "rovers", "split the swarm into several runs")
    if cost.rover_steps > settings.max_run_rover_steps:
        raise cost_problem("numerics.dt_s" if params.numerics.dt_s < 1.0 else n_field,
                           "integration steps (n_rovers x life / dt_s)", cost.rover_steps,
                           settings.max_run_rover_steps, "rover-steps",
                           "fewer rovers, a shorter duration_sols or a larger dt_s")
    if cost.memory_bytes > settings.max_run_memory_bytes:
        raise cost_problem("numerics.output_interval_s", "stored tracks (n_rovers x samples)", cost.memory_bytes,
                           settings.max_run_memory_bytes, "bytes", "a larger output_interval_s or fewer rovers")
    # a rover cannot be split across chunks: its whole life must fit well inside the soft limit
    # (the kernel runs it in slices, renewing the lease and checking the deadline in between)
    rover_wall_s = expected_horizon_sols(params) * SOL_S / params.numerics.dt_s / STEPS_PER_S_PER_THREAD
    rover_limit_s = 0.5 * settings.soft_time_limit_s
    if rover_wall_s > rover_limit_s:
        raise cost_problem("numerics.dt_s", "kernel time of the longest-lived rover", rover_wall_s, rover_limit_s,
                           "s", "a larger dt_s or a shorter duration_sols")
    return cost


def plan(params, cost, settings) -> list[tuple[int, int]]:
    """Chunks by expected work: none is expected to take more than a quarter of the soft time limit."""
    n = params.mission.n_rovers
    chunks = sa.plan_chunks(n, settings.chunk_rovers, settings.max_chunks, cost.rover_sols / max(n, 1),
                            settings.chunk_rover_sols)
    per_rover_s = cost.expected_wall_s / max(n, 1)
    cap = max(1, int(0.25 * settings.soft_time_limit_s / per_rover_s)) if per_rover_s > 0 else n
    if max(b - a for a, b in chunks) > cap:  # more (smaller) chunks than max_chunks, rather than near the limit
        chunks = [(s0, min(n, s0 + cap)) for s0 in range(0, n, cap)]
    return chunks


@router.post("", status_code=202, response_model=RunStatus,
             summary="Submit a Monte Carlo run",
             responses={**problem_responses(400, 401, 409, 413, 422, 429, 503)})
def submit_run(request: Request, response: Response, body: RunRequest, settings: SettingsDep, st: StoreDep,
               queue: QueueDep, owner: OwnerDep,
               idempotency_key: Annotated[str | None, Header(max_length=255, description="replays return the first run")] = None):
    """Body: the nested parameter dict of ``sim_core.params.to_dict`` (omitted fields: Table 9 defaults).

    202 + ``Location`` + ``Retry-After``. The same ``Idempotency-Key`` with the same body (labels
    included) returns the first run; with a different body, 422; a submission that failed (503)
    is never replayed. Identical canonical parameters + seed + code + data version return the
    existing run (``deduplicated: true``) unless it failed or was canceled; labels are not part
    of that key, so a deduplicated submission gets the existing run with the existing labels, and
    when that run is another team's, a read-only reference (``read_only: true``).

    Admission by cost (``sim_core.cost``): 422 naming the parameter with the estimate and the
    limit for the integration steps, stored tracks, rovers and one rover's kernel time; 429 when
    the key's queued + running runs would pass ``max_active_runs_per_key`` or
    ``max_key_inflight_rover_steps``."""
    from sim_core.params import ParameterError
    from sim_core.precision import check_precision, worst_case

    raw = body.model_dump(mode="json")
    labels = raw.pop("labels", None) or {}
    try:
        params, canon = sa.canonical(raw)
        check_precision(params)  # max_rovers must admit the first batch
    except ParameterError as exc:
        more = f" (and {len(exc.errors) - 1} more)" if len(exc.errors) > 1 else ""
        raise ProblemException(422, f"{exc.field}: {exc.message}{more}", kind="invalid-parameters",
                               title="Invalid parameters",
                               errors=[{"field": f, "message": m} for f, m in exc.errors]) from None
    env = params.environment
    if env.terrain != "builtin" and env.terrain not in settings.terrain_files:
        raise _field_problem("environment.terrain", "not a terrain this server offers (see GET /v1/environments)")
    if env.mcd_dir is not None and env.mcd_dir not in settings.mcd_dirs:
        raise _field_problem("environment.mcd_dir", "not an MCD directory this server offers (see GET /v1/environments)")
    # a precision run is admitted at its worst case, max_rovers (as study cases: service.studies.run_case)
    adaptive = params.mission.precision.ci_halfwidth_rel is not None
    worst = worst_case(params)
    n_field = "mission.precision.max_rovers" if adaptive else "mission.n_rovers"
    rover_sols = sa.expected_rover_sols(worst)
    if rover_sols > settings.max_rover_sols:
        raise ProblemException(422, f"run of {rover_sols:.3g} rover-sols exceeds the cap of {settings.max_rover_sols:.3g}",
                               kind="run-too-large", title="Run too large",
                               errors=[{"field": n_field, "message": f"n_rovers x sols must be <= {settings.max_rover_sols:g}",
                                        "estimate": rover_sols, "limit": settings.max_rover_sols, "unit": "rover-sols"}])
    cost = admit(worst, settings, n_field)

    # labels are in the Idempotency-Key fingerprint: a retry with other labels is a different request
    fingerprint = hashlib.sha256(json.dumps({"params": canon, "labels": labels}, sort_keys=True).encode()).hexdigest()
    run_id = uuid.uuid4().hex
    prior = None if idempotency_key is None else claim_idempotency(st, owner, idempotency_key, run_id, fingerprint,
                                                                   settings, "request body")
    if prior is not None:
        rec = st.get(prior)
        if rec is not None:
            _accepted(response, settings, rec["id"], request)
            return status_body(request, st, rec, partial=False, caller=owner, admins=settings.admins)
        st.idempotency_bind(owner, idempotency_key, run_id, fingerprint, settings.idempotency_ttl_s)

    try:
        dver = sa.data_version(env)
        dkey = sa.dedup_key(canon, dver)
    except Exception as exc:  # noqa: BLE001 - e.g. an unreadable configured terrain file
        _forget_idem(st, owner, idempotency_key, run_id)
        raise _field_problem("environment", f"cannot load the environment: {type(exc).__name__}") from None
    existing = _live_run(st, st.find_dedup(dkey))
    if existing is not None:
        return _dedup_reply(request, response, settings, st, existing, owner, idempotency_key, fingerprint)

    if st.active_count(owner) >= settings.max_active_runs_per_key:
        _forget_idem(st, owner, idempotency_key, run_id)
        raise ProblemException(429, f"{settings.max_active_runs_per_key} runs already queued or running for this key",
                               kind="too-many-runs", title="Too many active runs",
                               headers={"Retry-After": str(10 * settings.retry_after_s)})
    inflight = st.inflight_rover_steps(owner)
    if inflight + cost.rover_steps > settings.max_key_inflight_rover_steps:
        _forget_idem(st, owner, idempotency_key, run_id)
        raise cost_problem("mission.n_rovers", "integration steps queued or running for this key, this run included",
                           inflight + cost.rover_steps, settings.max_key_inflight_rover_steps, "rover-steps",
                           "wait for earlier runs to finish", status=429)
    if not adaptive:
        chunks = plan(params, cost, settings)
    else:
        # the first batch is planned like a fixed run of its size; later batches are cut in the chunk
        # size planned for the worst case (max_rovers), so max_chunks holds however far the run grows
        from sim_core.cost import estimate_cost

        later = plan(worst, cost, settings)
        chunk_rovers = later[0][1] - later[0][0]
        chunks = plan(params, estimate_cost(params, threads=1), settings)
    # rover_steps_total (the key's in-flight budget) holds the worst case; rover_sols_total the plan so far
    st.create(owner=owner, params=canon, chunks=chunks, dedup_key=dkey,
              rover_sols_total=sa.expected_rover_sols(params), run_id=run_id,
              labels=labels, rover_steps_total=cost.rover_steps, data_version=dver)
    if adaptive:
        st.init_precision(run_id, params.mission.n_rovers, chunk_rovers)
    holder = st.claim_dedup(dkey, run_id)
    if holder is not None and holder != run_id:
        other = _live_run(st, holder)
        if other is not None:  # lost a race against an identical submission
            st.delete_unstarted(run_id, owner)
            return _dedup_reply(request, response, settings, st, other, owner, idempotency_key, fingerprint)
        st.replace_dedup(dkey, holder, run_id)
    try:
        st.mark_dispatched(run_id, range(len(chunks)))
        queue.enqueue_chunks(run_id, len(chunks))
    except Exception:  # noqa: BLE001 - broker down: nothing of this submission stays (no record, no replay)
        log.warning("run %s: could not enqueue; submission withdrawn", run_id)
        try:
            st.release_dedup(dkey, run_id)
            _forget_idem(st, owner, idempotency_key, run_id)
            st.delete_unstarted(run_id, owner)
        except Exception:  # noqa: BLE001 - Redis down as well: the reaper drops the record (no chunk ever starts)
            pass
        raise ProblemException(503, "the work queue is unavailable; nothing was submitted, retry later",
                               kind="dependency-unavailable", title="Service Unavailable",
                               headers={"Retry-After": "10"}) from None
    _accepted(response, settings, run_id, request)
    out = status_body(request, st, st.get(run_id), partial=False, caller=owner, admins=settings.admins)
    out["estimate"] = {"rover_steps": cost.rover_steps, "memory_bytes": cost.memory_bytes,
                       "expected_wall_s": cost.expected_wall_s}
    return out


def _forget_idem(st: RunStore, owner: str, idempotency_key: str | None, run_id: str) -> None:
    if idempotency_key is not None:
        st.forget_idempotency(owner, idempotency_key, run_id)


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
    if rec.get("owner") != owner:
        st.add_interest(rec["id"], owner)  # another team's run: a read-only reference
    _accepted(response, settings, rec["id"], request)
    return status_body(request, st, rec, partial=False, deduplicated=True, caller=owner, admins=settings.admins)


@router.get("", response_model=RunList, summary="List runs, newest first", responses={**problem_responses(401, 422)})
def list_runs(request: Request, st: StoreDep, _owner: OwnerDep,
              limit: Annotated[int, Query(ge=1, le=100, description="page size")] = 20,
              offset: Annotated[int, Query(ge=0, le=1_000_000, description="items to skip")] = 0):
    ids, total = st.list(offset, limit)
    items = [status_body(request, st, rec, partial=False, caller=_owner) for rec in (st.get(i) for i in ids) if rec is not None]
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
    wait_s = min(wait_s, settings.max_wait_s)
    if rec["status"] not in TERMINAL and wait_s > 0:
        await long_poll(st.r, st.run_key(run_id), TERMINAL, wait_s)
        rec = await run_in_threadpool(st.get, run_id) or rec
    try:
        await run_in_threadpool(_watchdog, st, queue, rec, settings.aggregate_stale_s)
    except Exception:  # noqa: BLE001 - the watchdog must never break a status read
        pass
    body = await run_in_threadpool(lambda: status_body(request, st, rec, caller=_owner, admins=settings.admins))
    return body


@router.delete("/{run_id}", response_model=RunStatus, summary="Cancel a run (the record is kept)",
               responses={202: {"model": RunStatus, "description": "cancel requested"},
                          **problem_responses(401, 403, 404, 422)})
def cancel_run(request: Request, response: Response, run_id: RunId, st: StoreDep, settings: SettingsDep,
               owner: OwnerDep):
    """202 when a queued or running run was canceled: it is ``canceled`` at once, in any state
    (chunks in flight stop at their next kernel batch and release their leases); 200 with the
    unchanged record when the run had already ended. Only the owner (or an admin key) cancels;
    a team holding a read-only reference (deduplicated onto this run) withdraws its interest
    (200, the run goes on); anyone else gets 403."""
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    body = dict(partial=False, caller=owner, admins=settings.admins)
    if rec.get("owner") not in (None, owner) and owner not in settings.admins:
        if st.withdraw_interest(run_id, owner):
            return status_body(request, st, rec, **body)
        require_owner(rec.get("owner"), owner, settings, f"cancel run {run_id}")
    if rec["status"] in TERMINAL:
        return status_body(request, st, rec, **body)
    st.request_cancel(run_id)
    st.transition(run_id, "canceled")
    response.status_code = 202
    return status_body(request, st, st.get(run_id), **body)


@router.put("/{run_id}/labels", response_model=RunStatus, summary="Replace a run's labels (owner or admin)",
            responses={**problem_responses(400, 401, 403, 404, 413, 422)})
def relabel_run(request: Request, run_id: RunId, labels: RunLabels, st: StoreDep, settings: SettingsDep,
                owner: OwnerDep):
    """Labels are not parameters: changing them never changes the run nor its dedup key."""
    _owned_record(st, run_id, owner, settings, "relabel")
    st.set_labels(run_id, labels.model_dump(mode="json")["labels"] or {})
    return status_body(request, st, st.get(run_id), partial=False, caller=owner, admins=settings.admins)


@router.put("/{run_id}/pin", response_model=RunStatus, summary="Keep a run past the retention time and disk budget",
            responses={**problem_responses(401, 403, 404, 422)})
def pin_run(request: Request, run_id: RunId, st: StoreDep, settings: SettingsDep, owner: OwnerDep):
    rec = _owned_record(st, run_id, owner, settings, "pin")
    st.pin(run_id)
    return status_body(request, st, rec, partial=False, caller=owner, admins=settings.admins)


@router.delete("/{run_id}/pin", response_model=RunStatus, summary="Let a run expire again (retention time from now)",
               responses={**problem_responses(401, 403, 404, 422)})
def unpin_run(request: Request, run_id: RunId, st: StoreDep, settings: SettingsDep, owner: OwnerDep):
    rec = _owned_record(st, run_id, owner, settings, "unpin")
    st.unpin(run_id)
    return status_body(request, st, rec, partial=False, caller=owner, admins=settings.admins)


# ---- archive (issue 17, dashboard): a flag on the record that hides the run from the default run list
def _set_archived(request: Request, run_id: str, st: RunStore, settings, owner: str, on: bool) -> dict:
    _owned_record(st, run_id, owner, settings, "archive" if on else "unarchive")
    if not st.set_archived(run_id, on):  # purged meanwhile
        raise _not_found(run_id)
    return status_body(request, st, st.get(run_id), partial=False, caller=owner, admins=settings.admins)


@router.put("/{run_id}/archive", response_model=RunStatus, summary="Archive a run: hidden from the default run list",
            responses={**problem_responses(401, 403, 404, 422)})
def archive_run(request: Request, run_id: RunId, st: StoreDep, settings: SettingsDep, owner: OwnerDep):
    """Owner or admin; idempotent. The run, its products and its expiry are unchanged."""
    return _set_archived(request, run_id, st, settings, owner, True)


@router.delete("/{run_id}/archive", response_model=RunStatus, summary="Unarchive a run (listed again)",
               responses={**problem_responses(401, 403, 404, 422)})
def unarchive_run(request: Request, run_id: RunId, st: StoreDep, settings: SettingsDep, owner: OwnerDep):
    return _set_archived(request, run_id, st, settings, owner, False)


@router.post("/{run_id}/purge", status_code=204, summary="Delete a run's record and products now (cancels it first)",
             responses={**problem_responses(401, 403, 404, 422)})
def purge_run(run_id: RunId, st: StoreDep, settings: SettingsDep, owner: OwnerDep):
    rec = _owned_record(st, run_id, owner, settings, "purge")
    if rec["status"] not in TERMINAL:
        st.request_cancel(run_id)
        st.transition(run_id, "canceled")
    st.purge(run_id)
    try:
        settings.artifact_store().delete_prefix(run_key(run_id))
    except StoreUnavailable:  # the record is gone; the retention sweep removes orphaned objects later
        log.warning("purge of %s: artifact store unavailable; its objects stay until the store answers", run_id)
    return Response(status_code=204)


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
    # a precision run: parameters carry the final n_rovers, ``precision`` the PrecisionReport
    return {
        "id": run_id, "statistics": res["statistics"], "metrics": res.get("metrics", {}),
        "parameters": rec["params"], "provenance": res["provenance"],
        "artifacts": {k: str(request.url_for("get_artifact", run_id=run_id, name=k)) for k in ARTIFACTS},
        "wall_time_s": res["wall_time_s"], "created_at": _ts(rec["created_at"]),
        "finished_at": _ts(rec.get("finished_at")), "precision": res.get("precision")}


@router.get("/{run_id}/artifacts/{name}", summary="Download a product: trajectories (netCDF), map, coverage or plots (PNG)",
            responses={200: {"content": {"application/x-netcdf": {}, "image/png": {}}, "description": "the file"},
                       206: {"description": "the requested byte range (Range: bytes=a-b)"},
                       307: {"description": "redirect to a short-lived presigned URL (artifacts_presign_s > 0)"},
                       416: {"description": "the range lies outside the file"},
                       503: {"description": "the artifact store is unavailable (Retry-After)"},
                       **problem_responses(401, 404, 409, 422)})
def get_artifact(request: Request, run_id: RunId, name: Annotated[str, PathParam(pattern="^(trajectories|map|coverage|plots)$")],
                 st: StoreDep, settings: SettingsDep, _owner: OwnerDep):
    rec = st.get(run_id)
    if rec is None:
        raise _not_found(run_id)
    if rec["status"] != "succeeded":
        raise ProblemException(409, f"run {run_id} is {rec['status']}", kind="run-not-finished", title="Result not available")
    fname, media = ARTIFACTS[name]
    return artifact_response(request, settings.artifact_store(), run_key(run_id, fname), media, f"{run_id}-{fname}",
                             presign_s=settings.artifacts_presign_s,
                             missing=f"{name} of run {run_id} is no longer stored")
