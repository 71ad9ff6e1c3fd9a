"""Liveness and readiness (no API key: orchestrators call these)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse, Response

from ..deps import QueueDep, StoreDep
from ..problems import problem_response, problem_responses

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Liveness: the API process answers")
def healthz() -> dict:
    return {"status": "ok"}


@router.get("/readyz", summary="Readiness: Redis answers and at least one worker replies to a ping",
            responses={**problem_responses(503)})
def readyz(st: StoreDep, queue: QueueDep):
    """Unauthenticated: says how many workers answered, never their host names nor where Redis is."""
    retry = {"Retry-After": "10"}
    try:
        st.ping()
    except Exception:  # noqa: BLE001
        return problem_response(503, "the run store (Redis) is unreachable", kind="not-ready", title="Not ready",
                                headers=retry)
    try:
        workers = queue.workers(timeout=1.0)
    except Exception:  # noqa: BLE001
        return problem_response(503, "the work queue (broker) is unreachable", kind="not-ready", title="Not ready",
                                headers=retry)
    if not workers:
        return problem_response(503, "no worker replied to a ping", kind="not-ready", title="Not ready", headers=retry)
    return JSONResponse({"status": "ready", "redis": "ok", "worker_count": len(workers)})


@router.get("/metrics", summary="Prometheus metrics of the whole cluster (queue, runs, chunks, workers, store)",
            response_class=Response,
            responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text exposition format"},
                       **problem_responses(503)})
def metrics(st: StoreDep, queue: QueueDep):
    """Unauthenticated like the probes (counts only: no run ids, parameters or owners); counters are
    kept in Redis by every worker and API process, so any API process shows the whole cluster."""
    from prometheus_client import CONTENT_TYPE_LATEST

    from ...observe import metrics_text

    try:
        body = metrics_text(st, queue)
    except Exception:  # noqa: BLE001 - Redis down
        return problem_response(503, "the run store (Redis) is unreachable", kind="not-ready", title="Not ready",
                                headers={"Retry-After": "10"})
    return Response(body, media_type=CONTENT_TYPE_LATEST)
