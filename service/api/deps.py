"""Dependencies as ``Annotated`` aliases (template style): settings, store, queue, API key."""

from __future__ import annotations

import asyncio
import hashlib
import secrets
import time
import types
import typing
from typing import Annotated

from fastapi import Depends, Request, Security
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyHeader

from ..core.config import Settings
from ..store import RunStore
from .problems import ProblemException

__all__ = ["SettingsDep", "StoreDep", "QueueDep", "OwnerDep", "RunQueue", "require_owner", "is_admin",
           "cost_problem"]


class RunQueue:
    """Sends chunk and aggregate tasks by name (the API never imports the kernel)."""

    def __init__(self, celery_app, queue: str):
        self.celery, self.queue = celery_app, queue

    def enqueue_chunks(self, run_id: str, n_chunks: int) -> None:
        with self.celery.producer_or_acquire() as producer:
            for i in range(n_chunks):
                self.celery.send_task("tumbleweed.run_chunk", args=[run_id, i], queue=self.queue, producer=producer)

    def enqueue_chunk(self, run_id: str, index: int) -> None:
        self.celery.send_task("tumbleweed.run_chunk", args=[run_id, index], queue=self.queue)

    def enqueue_aggregate(self, run_id: str) -> None:
        self.celery.send_task("tumbleweed.aggregate", args=[run_id], queue=self.queue)

    def queue_length(self) -> int:
        """Messages waiting in the broker list of the chunk queue (kombu's Redis transport)."""
        with self.celery.connection_for_read() as conn:
            return int(conn.default_channel.client.llen(self.queue))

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


def _is_list(annotation) -> bool:
    """``list[str]``, ``tuple[...]``, ``set[...]`` (also inside ``X | None``): may repeat in a query."""
    origin = typing.get_origin(annotation)
    if origin in (list, tuple, set, frozenset):
        return True
    return origin in (typing.Union, types.UnionType) and any(_is_list(a) for a in typing.get_args(annotation))


def reject_unknown_query(request: Request) -> None:
    """Unknown query parameters are client errors (a typo such as ``?limt=5`` must not pass silently),
    and so is a single-valued parameter given twice (``?offset=5&offset=0``: which one counts?)."""
    route = request.scope.get("route")
    if route is None or not request.query_params:
        return
    allowed: dict[str, bool] = {}
    stack = [route.dependant]
    while stack:  # the route's own query parameters and those of its sub-dependencies
        d = stack.pop()
        allowed.update({p.alias: _is_list(p.field_info.annotation) for p in d.query_params})
        stack.extend(d.dependencies)
    names = [k for k, _ in request.query_params.multi_items()]
    errors = [{"field": f"query.{u}", "message": "unknown query parameter"} for u in sorted(set(names) - set(allowed))]
    errors += [{"field": f"query.{k}", "message": f"given {names.count(k)} times; it takes one value"}
               for k in sorted(set(names)) if k in allowed and not allowed[k] and names.count(k) > 1]
    if errors:
        first = errors[0]
        raise ProblemException(422, f"{first['field'].removeprefix('query.')!r}: {first['message']}",
                               kind="invalid-parameters", title="Invalid parameters", errors=errors)


# ------------------------------------------------------------------ teams
def is_admin(caller: str, settings: Settings) -> bool:
    return caller in settings.admins


def require_owner(owner: str | None, caller: str, settings: Settings, what: str) -> None:
    """Only the owner of a run or study (or an admin key) may change it; everyone may read it.

    ``what``: e.g. "cancel run 1234..." for the 403 detail."""
    if owner is None or owner == caller or is_admin(caller, settings):
        return
    raise ProblemException(403, f"only its owner ({owner}) or an admin key may {what}", kind="not-owner",
                           title="Not the owner")


# ------------------------------------------------------------------ admission by cost
def cost_problem(field: str, quantity: str, estimate: float, limit: float, unit: str, hint: str,
                 status: int = 422) -> ProblemException:
    """A 422 (or 429 for quotas) naming the parameter, the estimate and the limit."""
    msg = f"{quantity}: estimate {estimate:.3g} {unit} exceeds the limit of {limit:.3g} {unit} ({hint})"
    headers = {"Retry-After": "60"} if status == 429 else None
    return ProblemException(status, f"{field}: {msg}", kind="run-too-large" if status == 422 else "quota-exceeded",
                            title="Run too large" if status == 422 else "Quota exceeded", headers=headers,
                            errors=[{"field": field, "message": msg, "estimate": estimate, "limit": limit,
                                     "unit": unit}])


def claim_idempotency(st: RunStore, owner: str, key: str, new_id: str, fingerprint: str, settings: Settings,
                      what: str) -> str | None:
    """Bind an ``Idempotency-Key`` to ``new_id`` and return None, or return the id it already names
    (a replay: the caller answers with that job if it still exists). 422 when the key was used with
    another request (``what``: "request body", "study spec")."""
    prior = st.idempotency_claim(owner, key, new_id, fingerprint, settings.idempotency_ttl_s)
    if prior is None:
        return None
    if prior["fingerprint"] != fingerprint:
        raise ProblemException(422, f"Idempotency-Key was already used with a different {what}",
                               kind="idempotency-key-reused", title="Idempotency-Key reused")
    return prior["id"]


async def long_poll(r, key: str, terminal, wait_s: float) -> None:
    """Hold a status read until the ``status`` field of Redis hash ``key`` is in ``terminal`` or
    ``wait_s`` [s] have passed (one cheap field read every 50 ms): the long poll of
    ``GET /v1/runs/{id}`` and ``GET /v1/studies/{id}`` (the caller reads the record again after)."""
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        await asyncio.sleep(min(0.05, max(deadline - time.monotonic(), 0.0)))
        if await run_in_threadpool(r.hget, key, "status") in terminal:
            return


def check_study_cost(spec, design, settings: Settings) -> float:
    """Study admission: the summed estimated steps of every case (``sim_core.cost``) must stay
    within ``max_study_rover_steps``; cases that fail their own validation are skipped here (they
    are recorded as failed cases). Returns the sum [rover-steps].

    Only ``mission.*`` and ``numerics.*`` enter the estimate: when no factor varies them, every
    case costs what the base costs (a 10^5-case study is checked at once). A case with
    ``mission.precision`` counts at ``max_rovers``, its worst case (as ``POST /v1/runs``)."""
    from sim_core.cost import estimate_cost
    from sim_core.params import ParameterError, from_dict
    from sim_core.precision import worst_case
    from sim_core.studies.design import case_parameters

    limit = settings.max_study_rover_steps
    if spec.design.type == "optimize":  # no design up front: the budget is what is admitted
        from ..studies import optimize_cost

        total, what, field = optimize_cost(spec)
        if total > limit:
            raise cost_problem(field, what, total, limit, "rover-steps",
                               "a smaller budget, fewer rovers per case, fewer re-evaluations or a larger dt_s")
        return total
    limit, n = settings.max_study_rover_steps, len(design.cases)
    if n == 0:
        return 0.0

    def cost_of(i: int) -> float | None:
        d = case_parameters(spec, design.cases[i], design.seeds[i])
        try:
            p = from_dict({k: d[k] for k in ("mission", "numerics") if k in d})
            return estimate_cost(worst_case(p), threads=1).rover_steps  # a precision case: at max_rovers
        except (ParameterError, ValueError, TypeError, KeyError):
            return None

    def refuse(total: float, seen: int):
        return cost_problem("design", f"integration steps summed over the study's cases ({seen} of {n} cases "
                            "counted)", total, limit, "rover-steps",
                            "fewer cases, fewer rovers per case or a larger dt_s")

    if not any(f.split(".")[0] in ("mission", "numerics") for f in spec.factor_names):
        one = cost_of(0) or 0.0
        if one * n > limit:
            raise refuse(one * n, n)
        return one * n
    total = 0.0
    for i in range(n):
        total += cost_of(i) or 0.0
        if total > limit:  # stop early: a huge study of huge cases is refused at once
            raise refuse(total, i + 1)
    return total
