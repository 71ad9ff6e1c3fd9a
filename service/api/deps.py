"""Dependencies as ``Annotated`` aliases (template style): settings, store, queue, API key."""

from __future__ import annotations

import hashlib
import secrets
from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader

from ..core.config import Settings
from ..store import RunStore
from .problems import ProblemException

__all__ = ["SettingsDep", "StoreDep", "QueueDep", "OwnerDep", "RunQueue"]


class RunQueue:
    """Sends chunk and aggregate tasks by name (the API never imports the kernel)."""

    def __init__(self, celery_app, queue: str):
        self.celery, self.queue = celery_app, queue

    def enqueue_chunks(self, run_id: str, n_chunks: int) -> None:
        with self.celery.producer_or_acquire() as producer:
            for i in range(n_chunks):
                self.celery.send_task("tumbleweed.run_chunk", args=[run_id, i], queue=self.queue, producer=producer)

    def enqueue_aggregate(self, run_id: str) -> None:
        self.celery.send_task("tumbleweed.aggregate", args=[run_id], queue=self.queue)

    def workers(self, timeout: float = 1.0) -> list[str]:
        replies = self.celery.control.ping(timeout=timeout) or []
        return [name for r in replies for name in r]


def get_settings_dep(request: Request) -> Settings:
    return request.app.state.settings


def get_store(request: Request) -> RunStore:
    return request.app.state.store


def get_queue(request: Request) -> RunQueue:
    return request.app.state.queue


SettingsDep = Annotated[Settings, Depends(get_settings_dep)]
StoreDep = Annotated[RunStore, Depends(get_store)]
QueueDep = Annotated[RunQueue, Depends(get_queue)]

api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                              description="required on every endpoint except /healthz and /readyz when the server has a key")


def get_owner(settings: SettingsDep, key: Annotated[str | None, Security(api_key_header)] = None) -> str:
    """The caller's identity for per-key caps and idempotency keys ('anonymous' without a server key).

    A named team key (``api_keys``) gives its name; the single ``api_key`` gives ``key-<hash>``."""
    named = settings.named_keys
    if not settings.api_key and not named:
        return "anonymous"
    if key is not None:
        found = None
        for k, name in named.items():  # compare every key: timing does not tell which one matched
            if secrets.compare_digest(key.encode(), k.encode()):
                found = name
        if found is not None:
            return found
    if key is None or not settings.api_key or not secrets.compare_digest(key.encode(), settings.api_key.encode()):
        raise ProblemException(401, "missing or invalid X-API-Key header", kind="unauthorized", title="Unauthorized",
                               headers={"WWW-Authenticate": 'ApiKey header="X-API-Key"'})
    return "key-" + hashlib.sha256(key.encode()).hexdigest()[:16]


OwnerDep = Annotated[str, Depends(get_owner)]


def reject_unknown_query(request: Request) -> None:
    """Unknown query parameters are client errors (a typo such as ``?limt=5`` must not pass silently)."""
    route = request.scope.get("route")
    if route is None or not request.query_params:
        return
    allowed: set[str] = set()
    stack = [route.dependant]
    while stack:  # the route's own query parameters and those of its sub-dependencies
        d = stack.pop()
        allowed |= {p.alias for p in d.query_params}
        stack.extend(d.dependencies)
    unknown = sorted(set(request.query_params) - allowed)
    if unknown:
        raise ProblemException(422, f"unknown query parameter {unknown[0]!r}", kind="invalid-parameters",
                               title="Invalid parameters",
                               errors=[{"field": f"query.{u}", "message": "unknown query parameter"} for u in unknown])
