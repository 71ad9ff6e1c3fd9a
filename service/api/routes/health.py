"""Liveness and readiness (no API key: orchestrators call these)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from ..deps import QueueDep, StoreDep
from ..problems import problem_response, problem_responses

router = APIRouter(tags=["health"])


@router.get("/healthz", summary="Liveness: the API process answers")
def healthz() -> dict:
    return {"status": "ok"}


@router.get("/readyz", summary="Readiness: Redis answers and at least one worker replies to a ping",
            responses={**problem_responses(503)})
def readyz(st: StoreDep, queue: QueueDep):
    try:
        st.ping()
    except Exception as exc:  # noqa: BLE001
        return problem_response(503, f"redis unreachable: {exc}", kind="not-ready", title="Not ready")
    try:
        workers = queue.workers(timeout=1.0)
    except Exception as exc:  # noqa: BLE001
        return problem_response(503, f"broker unreachable: {exc}", kind="not-ready", title="Not ready")
    if not workers:
        return problem_response(503, "no worker replied to a ping", kind="not-ready", title="Not ready")
    return JSONResponse({"status": "ready", "redis": "ok", "workers": workers})
