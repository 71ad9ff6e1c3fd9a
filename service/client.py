"""Python client of the Tumbleweed viewpoint service, for study scripts and notebooks.

Synchronous :class:`Client` and asynchronous :class:`AsyncClient` (httpx), typed with the service's
own response models (``service.models.RunStatus`` / ``RunResult`` / ``Problem`` and the study models
of ``/v1/studies``)::

    from service.client import Client

    with Client("http://127.0.0.1:8000", api_key=None) as tw:
        result = tw.run({"rover": {"radius_m": 3.0}, "mission": {"n_rovers": 20, "duration_sols": 5}})
        print(result.statistics.distance_km.avg)                       # [km]
        tw.download(result, "map", "map.png")
        study = tw.study({"factors": [{"name": "rover.radius_m", "levels": [2, 3]}],
                          "design": {"type": "full_factorial"}, "responses": ["statistics.distance_km.avg"]})
        print(study.table)

Behaviour shared by every call:

* **Retries** with exponential backoff (``backoff_s * 2**attempt``, capped at ``max_backoff_s``,
  jittered) on 429, 502, 503, 504 and connection errors, at most ``retries`` times per call; a
  ``Retry-After`` header is honoured: the client never retries sooner than the server asked.
* **Idempotency**: every ``POST /v1/runs`` and ``POST /v1/studies`` carries an ``Idempotency-Key``
  (a uuid4 per logical call, the same on each of its retries), so a retry after a lost response
  returns the first run or study instead of starting a second one.
* **Waiting** for a run or a study long-polls ``GET /v1/runs/{id}?wait_s=`` or
  ``GET /v1/studies/{id}?wait_s=``: the server answers as soon as the job ends (a study's progress
  comes every ``poll``). ``timeout`` bounds the whole wait [s]; :class:`WaitTimeout` leaves the job
  running on the service.
* **Errors** are :class:`ServiceError` (``.status``, ``.problem``: the RFC 9457 body as
  ``service.models.Problem`` with its ``errors`` list, ``.body``: the raw JSON with its extension
  members); ``str()`` names the fields. :class:`ServiceUnreachable` when no answer came,
  :class:`RunFailed` / :class:`StudyFailed` when the job ended failed or canceled.

``base_url`` defaults to ``$TUMBLEWEED_URL`` (else ``http://127.0.0.1:8000``), ``api_key`` to
``$TUMBLEWEED_API_KEY``. Needs the ``service`` extra (httpx, pydantic).
"""

from __future__ import annotations

import asyncio
import dataclasses
import email.utils
import logging
import os
import random
import sys
import time
import uuid
from collections.abc import Callable, Generator, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self, TypeVar

import httpx
from pydantic import BaseModel, ValidationError

from .models import TERMINAL, FieldError, Problem, RunResult, RunStatus

if TYPE_CHECKING:  # the study models live with their route (imported on first use: fastapi, celery)
    from .api.routes.studies import StudyResult, StudyStatus

__all__ = ["DEFAULT_URL", "AsyncClient", "Client", "Problem", "RetryEvent", "RunFailed", "RunResult", "RunStatus",
           "ServiceError", "ServiceUnreachable", "StudyFailed", "StudyResult", "StudyStatus", "WaitTimeout"]

log = logging.getLogger(__name__)

DEFAULT_URL = "http://127.0.0.1:8000"
#: statuses worth retrying: rate limit / active-run cap, and a gateway or dependency that is down
RETRY_STATUSES = frozenset({429, 502, 503, 504})
#: run products (the API's artifact names; the file names the service writes are accepted too)
RUN_ARTIFACTS = {"trajectories": "trajectories.nc", "map": "map.png", "coverage": "coverage.png", "plots": "plots.png"}
_MAX_WAIT_S = 60.0  # the route's upper bound of ?wait_s= [s]

T = TypeVar("T")
RunRef = str | RunStatus | RunResult


def __getattr__(name: str):  # StudyStatus / StudyResult, imported lazily (they pull in the route module)
    if name in ("StudyStatus", "StudyResult"):
        from .api.routes import studies

        return getattr(studies, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _study_models():
    from .api.routes.studies import StudyResult, StudyStatus

    return StudyStatus, StudyResult


# ---------------------------------------------------------------------------------------- errors

class ServiceError(Exception):
    """The service answered with an error (or, for subclasses, could not be reached / a job failed).

    ``status``: HTTP status (None when no answer came); ``problem``: the RFC 9457 problem details
    (:class:`service.models.Problem`: ``title``, ``detail``, ``errors`` = [{field, message}]) or None;
    ``body``: the decoded JSON body as sent (extension members such as ``estimate``/``limit``/``unit``
    included); ``method``/``url``: the request; ``retry_after``: the server's hint [s] or None."""

    def __init__(self, message: str, *, status: int | None = None, problem: Problem | None = None,
                 body: Any = None, method: str | None = None, url: str | None = None,
                 retry_after: float | None = None):
        super().__init__(message)
        self.status, self.problem, self.body = status, problem, body
        self.method, self.url, self.retry_after = method, url, retry_after

    @property
    def errors(self) -> list[FieldError]:
        """Per-field problems (``field`` is the dotted parameter name, e.g. ``rover.mass_kg``)."""
        return list(self.problem.errors or []) if self.problem is not None else []

    @property
    def fields(self) -> list[str]:
        return [e.field for e in self.errors]

    @property
    def title(self) -> str:
        return self.problem.title if self.problem is not None else ""

    @property
    def detail(self) -> str:
        return (self.problem.detail or "") if self.problem is not None else ""

    @classmethod
    def from_response(cls, resp: httpx.Response) -> ServiceError:
        body: Any = None
        try:
            body = resp.json()
        except ValueError:
            pass
        problem = None
        if isinstance(body, dict):
            try:
                problem = Problem.model_validate(body)
            except ValidationError:
                problem = None
        req = resp.request
        where = f"{req.method} {req.url.path}"
        if problem is not None:
            detail = problem.detail or ""
            msg = f"{where}: {resp.status_code} {problem.title}" + (f": {detail}" if detail else "")
            for e in problem.errors or []:
                if f"{e.field}: {e.message}" not in detail:  # each field named once
                    msg += f"\n  {e.field}: {e.message}"
        else:
            msg = f"{where}: {resp.status_code} {resp.reason_phrase}: {resp.text[:200]!r}"
        return cls(msg, status=resp.status_code, problem=problem, body=body, method=req.method, url=str(req.url),
                   retry_after=_retry_after(resp.headers.get("Retry-After")))


class ServiceUnreachable(ServiceError):
    """No HTTP answer (connection refused, DNS, timeout, connection dropped), after the retries.
    ``reason``: what went wrong, in words."""

    def __init__(self, message: str, *, reason: str, method: str | None = None, url: str | None = None):
        super().__init__(message, method=method, url=url)
        self.reason = reason


class RunFailed(ServiceError):
    """The run ended ``failed`` or ``canceled``. ``final``: its last :class:`RunStatus`; ``problem``:
    the run's error (problem details) when it has one."""

    def __init__(self, final):
        err = final.error
        what = (err.detail or err.title) if err is not None else "no detail"
        super().__init__(f"{self._kind} {final.id} ended {final.status}: {what}",
                         status=err.status if err is not None else None, problem=err)
        self.final = final

    _kind = "run"


class StudyFailed(RunFailed):
    """The study ended ``failed`` or ``canceled``; ``final``: its last ``StudyStatus``."""

    _kind = "study"


class WaitTimeout(ServiceError, TimeoutError):
    """The job did not end within ``timeout`` [s]; it keeps running on the service.
    ``last``: the last status seen."""

    def __init__(self, last, timeout: float):
        frac = last.progress.fraction
        super().__init__(f"{'study' if not isinstance(last, RunStatus) else 'run'} {last.id} still {last.status} "
                         f"({100 * frac:.0f} % done) after {timeout:g} s; it keeps running on the service")
        self.last, self.timeout = last, timeout


@dataclasses.dataclass(frozen=True)
class RetryEvent:
    """One retry, as passed to ``on_retry`` (and logged at INFO).

    ``attempt``: 1 for the first retry; ``delay_s``: the wait before it [s] (at least the server's
    ``Retry-After``); ``status``: the HTTP status that caused it (None: a connection error);
    ``retry_after``: the server's hint [s] or None; ``idempotency_key``: the key the retried request
    carries (the same on every retry of one call)."""

    method: str
    path: str
    attempt: int
    delay_s: float
    status: int | None
    retry_after: float | None
    reason: str
    idempotency_key: str | None


def _retry_after(value: str | None) -> float | None:
    """``Retry-After`` as seconds: delta-seconds or an HTTP-date (RFC 9110 §10.2.3)."""
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - time.time())


# ---------------------------------------------------------------------------------------- sans-I/O core
# Every operation is a generator yielding what to do (_Call: one HTTP exchange, _Sleep) and receiving
# the httpx.Response (or, thrown in, the transport error); Client and AsyncClient only drive them.

@dataclasses.dataclass
class _Call:
    method: str
    path: str
    params: dict | None = None
    json: Any = None
    headers: dict | None = None
    timeout: float | None = None
    stream_to: Path | None = None  # a 200 body goes to this file (temp file, then rename)
    bare: bool = False  # without X-API-Key (a redirect to another origin: a presigned object-store URL)


@dataclasses.dataclass
class _Sleep:
    seconds: float


_Op = Generator[_Call | _Sleep, Any, T]

# no byte of the request reached the server: safe to retry whatever the method
_NOT_SENT = (httpx.ConnectError, httpx.ConnectTimeout, httpx.PoolTimeout)
# not transient: a wrong URL or a request httpx refuses to send
_FATAL = (httpx.UnsupportedProtocol, httpx.LocalProtocolError, httpx.InvalidURL)


def _params_body(params: Any, labels: Mapping[str, str] | None) -> dict:
    if params is None:
        body: dict = {}
    elif isinstance(params, BaseModel):
        body = params.model_dump(mode="json", exclude_unset=True)
    elif dataclasses.is_dataclass(params) and not isinstance(params, type):
        from sim_core.params import to_dict

        body = to_dict(params)
    elif isinstance(params, Mapping):
        body = dict(params)
    else:
        raise TypeError(f"params must be a mapping, a RunRequest or SimulationParams, not {type(params).__name__}")
    if labels is not None:
        body["labels"] = dict(labels)
    return body


def _run_id(run: RunRef) -> str:
    return run if isinstance(run, str) else run.id


class _Core:
    """Configuration and the generator operations shared by :class:`Client` and :class:`AsyncClient`."""

    def __init__(self, base_url: str | None = None, api_key: str | None = None, *, timeout: float = 30.0,
                 retries: int = 6, backoff_s: float = 0.5, max_backoff_s: float = 30.0, poll: float = 30.0,
                 on_retry: Callable[[RetryEvent], None] | None = None, headers: Mapping[str, str] | None = None):
        self.base_url = (base_url or os.environ.get("TUMBLEWEED_URL") or DEFAULT_URL).rstrip("/")
        self.api_key = api_key if api_key is not None else (os.environ.get("TUMBLEWEED_API_KEY") or None)
        self.timeout, self.retries = float(timeout), int(retries)
        self.backoff_s, self.max_backoff_s, self.poll = float(backoff_s), float(max_backoff_s), float(poll)
        self.on_retry = on_retry
        self._headers = {"Accept": "application/json, application/problem+json",
                         "User-Agent": "tumbleweed-swarm-client", **(headers or {})}
        if self.api_key:
            self._headers["X-API-Key"] = self.api_key

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.base_url!r})"

    def _backoff(self, attempt: int) -> float:
        d = min(self.max_backoff_s, self.backoff_s * 2 ** attempt)
        return d * (0.5 + 0.5 * random.random())  # jitter: clients retrying together spread out

    # -- one request with retries
    def _op_request(self, method: str, path: str, *, params: dict | None = None, json: Any = None,
                    headers: dict | None = None, timeout: float | None = None, stream_to: Path | None = None,
                    ok: Iterable[int] = (200,), replay_safe: bool | None = None,
                    deadline: float | None = None, bare: bool = False) -> _Op[httpx.Response]:
        """``replay_safe``: the request may be sent twice (GET, DELETE, PUT, or a POST with an
        Idempotency-Key); else it is retried only when it cannot have reached the server or the server
        answered 429/503 (it refused the work). ``deadline`` (monotonic [s]): no retry would start later."""
        if replay_safe is None:
            replay_safe = method in ("GET", "HEAD", "PUT", "DELETE")
        ok = tuple(ok)
        idem = (headers or {}).get("Idempotency-Key")
        url = path if "://" in path else self.base_url + path  # for messages (a redirect is absolute)
        attempt = 0
        while True:
            status = retry_after = None
            try:
                resp = yield _Call(method, path, params, json, headers, timeout, stream_to, bare)
            except httpx.TransportError as exc:
                reason = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
                if isinstance(exc, _FATAL) or attempt >= self.retries or (
                        not replay_safe and not isinstance(exc, _NOT_SENT)):
                    raise ServiceUnreachable(f"{method} {url}: {reason}", reason=reason, method=method,
                                             url=url) from exc
                delay = self._backoff(attempt)
            else:
                if resp.status_code in ok:
                    return resp
                err = ServiceError.from_response(resp)
                status, retry_after = resp.status_code, err.retry_after
                retryable = status in RETRY_STATUSES and (replay_safe or status in (429, 503))
                if not retryable or attempt >= self.retries:
                    raise err
                reason = f"{status} {err.title or resp.reason_phrase}"
                delay = max(self._backoff(attempt), retry_after or 0.0)
            if deadline is not None and time.monotonic() + delay > deadline:
                if status is None:
                    raise ServiceUnreachable(f"{method} {url}: {reason}", reason=reason, method=method, url=url)
                raise err
            attempt += 1
            event = RetryEvent(method, path, attempt, delay, status, retry_after, reason, idem)
            log.info("%s %s: %s; retry %d/%d in %.1f s", method, path, reason, attempt, self.retries, delay)
            if self.on_retry is not None:
                self.on_retry(event)
            yield _Sleep(delay)

    # -- runs
    def _op_submit(self, params, labels, idempotency_key) -> _Op[RunStatus]:
        key = idempotency_key or str(uuid.uuid4())  # one per logical call, reused by its retries
        resp = yield from self._op_request("POST", "/v1/runs", json=_params_body(params, labels),
                                           headers={"Idempotency-Key": key}, ok=(202,), replay_safe=True)
        return RunStatus.model_validate_json(resp.content)

    def _op_status(self, run_id: str, wait_s: float = 0.0, deadline: float | None = None) -> _Op[RunStatus]:
        wait_s = max(0.0, min(float(wait_s), _MAX_WAIT_S))
        resp = yield from self._op_request("GET", f"/v1/runs/{run_id}",
                                           params={"wait_s": f"{wait_s:g}"} if wait_s > 0 else None,
                                           timeout=self.timeout + wait_s, deadline=deadline)
        return RunStatus.model_validate_json(resp.content)

    def _op_wait(self, run: RunRef, timeout: float | None, on_progress, poll: float | None) -> _Op[RunStatus]:
        poll = self.poll if poll is None else float(poll)
        t0 = time.monotonic()
        deadline = None if timeout is None else t0 + float(timeout)
        st = run if isinstance(run, RunStatus) else (yield from self._op_status(_run_id(run)))
        while True:
            if on_progress is not None:
                on_progress(st)
            if st.status in TERMINAL:
                return st
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise WaitTimeout(st, float(timeout))
            # long poll: the server holds the request until the run ends or wait_s passes
            st = yield from self._op_status(st.id, poll if left is None else min(poll, left), deadline)

    def _op_result(self, run: RunRef) -> _Op[RunResult]:
        resp = yield from self._op_request("GET", f"/v1/runs/{_run_id(run)}/result")
        return RunResult.model_validate_json(resp.content)

    def _op_run(self, params, wait, labels, idempotency_key, timeout, on_progress, poll):
        st = yield from self._op_submit(params, labels, idempotency_key)
        if not wait:
            return st
        st = yield from self._op_wait(st, timeout, on_progress, poll)
        if st.status != "succeeded":
            raise RunFailed(st)
        return (yield from self._op_result(st))

    def _op_cancel(self, run: RunRef) -> _Op[RunStatus]:
        resp = yield from self._op_request("DELETE", f"/v1/runs/{_run_id(run)}", ok=(200, 202))
        return RunStatus.model_validate_json(resp.content)

    # -- studies
    def _op_study_submit(self, spec) -> _Op[Any]:
        StudyStatus, _ = _study_models()
        body = spec.model_dump(mode="json", exclude_unset=True) if isinstance(spec, BaseModel) else dict(spec)
        # one key for every retry of this call: a retry after a lost response gets the first study
        resp = yield from self._op_request("POST", "/v1/studies", json=body, ok=(202,), replay_safe=True,
                                           headers={"Idempotency-Key": str(uuid.uuid4())})
        return StudyStatus.model_validate_json(resp.content)

    def _op_study_status(self, study, deadline: float | None = None, wait_s: float = 0.0) -> _Op[Any]:
        StudyStatus, _ = _study_models()
        wait_s = max(0.0, min(float(wait_s), _MAX_WAIT_S))
        resp = yield from self._op_request("GET", f"/v1/studies/{_run_id(study)}",
                                           params={"wait_s": f"{wait_s:g}"} if wait_s > 0 else None,
                                           timeout=self.timeout + wait_s, deadline=deadline)
        return StudyStatus.model_validate_json(resp.content)

    def _op_study_wait(self, study, timeout: float | None, on_progress, poll: float | None) -> _Op[Any]:
        StudyStatus, _ = _study_models()
        poll = 1.0 if poll is None else float(poll)
        deadline = None if timeout is None else time.monotonic() + float(timeout)
        st = study if isinstance(study, StudyStatus) else (yield from self._op_study_status(study))
        while True:
            if on_progress is not None:
                on_progress(st)
            if st.status in TERMINAL:
                return st
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                raise WaitTimeout(st, float(timeout))
            # long poll: the end is seen at once, progress every ``poll``; a server that answers
            # a running study early (one without the long poll) is not polled faster than ``poll``
            wait = poll if left is None else min(poll, left)
            t0 = time.monotonic()
            st = yield from self._op_study_status(st.id, deadline, wait)
            if st.status not in TERMINAL and time.monotonic() - t0 < 0.5 * wait:
                yield _Sleep(wait - (time.monotonic() - t0))

    def _op_study_result(self, study) -> _Op[Any]:
        _, StudyResult = _study_models()
        resp = yield from self._op_request("GET", f"/v1/studies/{_run_id(study)}/result")
        return StudyResult.model_validate_json(resp.content)

    def _op_study(self, spec, wait, timeout, on_progress, poll):
        st = yield from self._op_study_submit(spec)
        if not wait:
            return st
        st = yield from self._op_study_wait(st, timeout, on_progress, poll)
        if st.status != "succeeded":
            raise StudyFailed(st)
        return (yield from self._op_study_result(st))

    def _op_cancel_study(self, study) -> _Op[Any]:
        StudyStatus, _ = _study_models()
        resp = yield from self._op_request("DELETE", f"/v1/studies/{_run_id(study)}", ok=(200, 202))
        return StudyStatus.model_validate_json(resp.content)

    # -- products
    def _download_target(self, job, name: str, path) -> tuple[str, Path]:
        studies = sys.modules.get(f"{__package__}.api.routes.studies")  # not imported: job is no study model
        if studies is not None and isinstance(job, (studies.StudyStatus, studies.StudyResult)):
            url, fname = f"/v1/studies/{job.id}/artifacts/{name}", name
        else:
            key = next((k for k, f in RUN_ARTIFACTS.items() if name in (k, f)), None)
            if key is None:
                raise ValueError(f"unknown run product {name!r}: one of {', '.join(RUN_ARTIFACTS)}")
            url, fname = f"/v1/runs/{_run_id(job)}/artifacts/{key}", RUN_ARTIFACTS[key]
        target = Path(path)
        if target.is_dir():
            target = target / fname
        return url, target

    def _op_download(self, job, name: str, path) -> _Op[Path]:
        url, target = self._download_target(job, name, path)
        redirects, bare = (301, 302, 303, 307, 308), False
        home = httpx.URL(self.base_url)
        for _hop in range(6):
            resp = yield from self._op_request("GET", url, stream_to=target, timeout=max(self.timeout, 300.0),
                                               ok=(200, *redirects), bare=bare)
            if resp.status_code == 200:
                return target
            # followed here, not by httpx: the API key must not travel to another origin (httpx would
            # strip Authorization there, but not X-API-Key)
            nxt = resp.request.url.join(resp.headers.get("Location", ""))
            bare = bare or (nxt.scheme, nxt.host, nxt.port) != (home.scheme, home.host, home.port)
            url = str(nxt)
        raise ServiceError(f"GET {url}: too many redirects", status=resp.status_code, method="GET", url=url)


# ---------------------------------------------------------------------------------------- file writing

def _part_file(path: Path):
    """A new temp file beside ``path`` (same file system: the rename is atomic), with the mode a
    plain new file gets (0666 less the umask, not mkstemp's 0600)."""
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:12]}.part")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    return tmp, os.fdopen(fd, "wb")


def _finish_part(tmp: Path, fh, path: Path) -> None:
    fh.flush()
    os.fsync(fh.fileno())
    fh.close()
    os.replace(tmp, path)  # readers see the old file or the whole new one, never a half-written one


def _build(http: httpx.Client | httpx.AsyncClient, c: _Call) -> httpx.Request:
    req = http.build_request(c.method, c.path, params=c.params, json=c.json, headers=c.headers,
                             timeout=c.timeout if c.timeout is not None else httpx.USE_CLIENT_DEFAULT)
    if c.bare:
        req.headers.pop("X-API-Key", None)
    return req


# ---------------------------------------------------------------------------------------- sync

class Client(_Core):
    """Synchronous client of ``{base_url}/v1``. Use as a context manager (or call :meth:`close`).

    base_url: service root (default ``$TUMBLEWEED_URL``, else ``http://127.0.0.1:8000``);
    api_key: sent as ``X-API-Key`` (default ``$TUMBLEWEED_API_KEY``; none when unset);
    timeout: limit of one HTTP exchange [s] (a long poll adds its ``wait_s``);
    retries: retries per call at most; backoff_s: first backoff [s], doubling; max_backoff_s: cap [s];
    poll: long-poll window of a run wait [s] (the server caps it, 30 s by default) and the default
    ``poll`` of :meth:`wait`; on_retry: called with a :class:`RetryEvent` before each retry;
    transport: an ``httpx.BaseTransport`` (e.g. to route through a proxy); headers: extra headers."""

    def __init__(self, base_url: str | None = None, api_key: str | None = None, *,
                 transport: httpx.BaseTransport | None = None, **kw: Any):
        super().__init__(base_url, api_key, **kw)
        self._http = httpx.Client(base_url=self.base_url, headers=self._headers, timeout=self.timeout,
                                  transport=transport)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._http.close()

    def _drive(self, op: _Op[T]) -> T:
        send: Any = None
        err: BaseException | None = None
        try:
            while True:
                try:
                    action = op.throw(err) if err is not None else op.send(send)
                except StopIteration as stop:
                    return stop.value
                send, err = None, None
                if isinstance(action, _Sleep):
                    time.sleep(action.seconds)
                    continue
                try:
                    send = self._exchange(action)
                except httpx.TransportError as exc:
                    err = exc
        finally:
            op.close()

    def _exchange(self, c: _Call) -> httpx.Response:
        req = _build(self._http, c)
        resp = self._http.send(req, stream=c.stream_to is not None)
        if c.stream_to is None:
            return resp
        try:
            if resp.status_code != 200:
                resp.read()
                return resp
            tmp, fh = _part_file(c.stream_to)
            try:
                for chunk in resp.iter_bytes(1 << 20):
                    fh.write(chunk)
                _finish_part(tmp, fh, c.stream_to)
            except BaseException:
                fh.close()
                tmp.unlink(missing_ok=True)
                raise
            return resp
        finally:
            resp.close()

    # -- runs
    def run(self, params: Any = None, wait: bool = True, *, labels: Mapping[str, str] | None = None,
            idempotency_key: str | None = None, timeout: float | None = None,
            on_progress: Callable[[RunStatus], None] | None = None, poll: float | None = None):
        """Submit a run (``POST /v1/runs``) and, with ``wait``, wait for it and return its
        :class:`RunResult`; without, return the :class:`RunStatus` of the submission (``deduplicated``
        when an identical run existed).

        params: the nested parameter dict (omitted fields: the paper's Table 9), a ``RunRequest`` or a
        ``sim_core.params.SimulationParams``; labels: run labels; idempotency_key: default a new uuid4;
        timeout: longest wait for the end [s] (None: no limit), then :class:`WaitTimeout`;
        on_progress: called with each status seen (the terminal one included); poll: long-poll
        window [s]. Raises :class:`ServiceError` (422: ``.errors`` name the parameters) and
        :class:`RunFailed`."""
        return self._drive(self._op_run(params, wait, labels, idempotency_key, timeout, on_progress, poll))

    def submit(self, params: Any = None, **kw: Any) -> RunStatus:
        """``run(params, wait=False)``."""
        return self.run(params, wait=False, **kw)

    def status(self, run: RunRef, wait_s: float = 0.0) -> RunStatus:
        """``GET /v1/runs/{id}``; ``wait_s`` > 0 long-polls: the answer comes when the run ends, at the
        latest after ``wait_s`` [s] (at most 60, capped by the server)."""
        return self._drive(self._op_status(_run_id(run), wait_s))

    def wait(self, run: RunRef, *, timeout: float | None = None,
             on_progress: Callable[[RunStatus], None] | None = None, poll: float | None = None) -> RunStatus:
        """Wait until the run ends; return its terminal status (succeeded, failed or canceled: not
        raised). timeout: [s], then :class:`WaitTimeout`; poll: long-poll window [s]."""
        return self._drive(self._op_wait(run, timeout, on_progress, poll))

    def result(self, run: RunRef) -> RunResult:
        """``GET /v1/runs/{id}/result`` (409 :class:`ServiceError` while the run has not succeeded)."""
        return self._drive(self._op_result(run))

    def cancel(self, run: RunRef) -> RunStatus:
        """``DELETE /v1/runs/{id}``: cancel (or, for another team's run, withdraw this key's interest)."""
        return self._drive(self._op_cancel(run))

    def download(self, run, name: str, path: str | os.PathLike) -> Path:
        """Save a product to ``path`` (a directory: under the product's file name); return the path.

        run: a run (id, :class:`RunStatus`, :class:`RunResult`; names ``trajectories``, ``map``,
        ``coverage``, ``plots`` or their file names) or a study (``StudyStatus``/``StudyResult``: names
        ``table.csv``, ``result.json``, ``sensitivity.png``, ``tornado.png``, ``scatter.png``). The body
        is streamed to a temp file beside ``path`` and renamed: ``path`` never holds half a file."""
        return self._drive(self._op_download(run, name, path))

    # -- studies
    def study(self, spec: Any, wait: bool = True, *, timeout: float | None = None,
              on_progress: Callable[[Any], None] | None = None, poll: float | None = None):
        """Start a trade study (``POST /v1/studies``; spec: the study dict, as ``tumbleweed study``
        reads it) and, with ``wait``, wait and return its ``StudyResult`` (``table``: one row per case);
        without, its ``StudyStatus``. timeout: [s]; poll: polling interval [s] (default 1).
        Raises :class:`ServiceError` (422 naming ``factors[0].range`` ...) and :class:`StudyFailed`."""
        return self._drive(self._op_study(spec, wait, timeout, on_progress, poll))

    def study_status(self, study) -> StudyStatus:
        return self._drive(self._op_study_status(study))

    def wait_study(self, study, *, timeout: float | None = None, on_progress: Callable[[Any], None] | None = None,
                   poll: float | None = None) -> StudyStatus:
        """Poll until the study ends; return its terminal status (not raised). timeout, poll: [s]."""
        return self._drive(self._op_study_wait(study, timeout, on_progress, poll))

    def study_result(self, study) -> StudyResult:
        return self._drive(self._op_study_result(study))

    def cancel_study(self, study) -> StudyStatus:
        return self._drive(self._op_cancel_study(study))


# ---------------------------------------------------------------------------------------- async

class AsyncClient(_Core):
    """Asynchronous twin of :class:`Client` (same arguments and methods, as coroutines); use
    ``async with AsyncClient(...) as tw:``. ``transport``: an ``httpx.AsyncBaseTransport``."""

    def __init__(self, base_url: str | None = None, api_key: str | None = None, *,
                 transport: httpx.AsyncBaseTransport | None = None, **kw: Any):
        super().__init__(base_url, api_key, **kw)
        self._http = httpx.AsyncClient(base_url=self.base_url, headers=self._headers, timeout=self.timeout,
                                       transport=transport)

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        await self._http.aclose()

    async def _drive(self, op: _Op[T]) -> T:
        send: Any = None
        err: BaseException | None = None
        try:
            while True:
                try:
                    action = op.throw(err) if err is not None else op.send(send)
                except StopIteration as stop:
                    return stop.value
                send, err = None, None
                if isinstance(action, _Sleep):
                    await asyncio.sleep(action.seconds)
                    continue
                try:
                    send = await self._exchange(action)
                except httpx.TransportError as exc:
                    err = exc
        finally:
            op.close()

    async def _exchange(self, c: _Call) -> httpx.Response:
        req = _build(self._http, c)
        resp = await self._http.send(req, stream=c.stream_to is not None)
        if c.stream_to is None:
            return resp
        try:
            if resp.status_code != 200:
                await resp.aread()
                return resp
            tmp, fh = _part_file(c.stream_to)
            try:
                async for chunk in resp.aiter_bytes(1 << 20):
                    fh.write(chunk)  # local disk writes of <= 1 MiB: not worth a thread hop
                _finish_part(tmp, fh, c.stream_to)
            except BaseException:
                fh.close()
                tmp.unlink(missing_ok=True)
                raise
            return resp
        finally:
            await resp.aclose()

    async def run(self, params: Any = None, wait: bool = True, *, labels: Mapping[str, str] | None = None,
                  idempotency_key: str | None = None, timeout: float | None = None,
                  on_progress: Callable[[RunStatus], None] | None = None, poll: float | None = None):
        """See :meth:`Client.run`."""
        return await self._drive(self._op_run(params, wait, labels, idempotency_key, timeout, on_progress, poll))

    async def submit(self, params: Any = None, **kw: Any) -> RunStatus:
        return await self.run(params, wait=False, **kw)

    async def status(self, run: RunRef, wait_s: float = 0.0) -> RunStatus:
        return await self._drive(self._op_status(_run_id(run), wait_s))

    async def wait(self, run: RunRef, *, timeout: float | None = None,
                   on_progress: Callable[[RunStatus], None] | None = None, poll: float | None = None) -> RunStatus:
        return await self._drive(self._op_wait(run, timeout, on_progress, poll))

    async def result(self, run: RunRef) -> RunResult:
        return await self._drive(self._op_result(run))

    async def cancel(self, run: RunRef) -> RunStatus:
        return await self._drive(self._op_cancel(run))

    async def download(self, run, name: str, path: str | os.PathLike) -> Path:
        """See :meth:`Client.download`."""
        return await self._drive(self._op_download(run, name, path))

    async def study(self, spec: Any, wait: bool = True, *, timeout: float | None = None,
                    on_progress: Callable[[Any], None] | None = None, poll: float | None = None):
        """See :meth:`Client.study`."""
        return await self._drive(self._op_study(spec, wait, timeout, on_progress, poll))

    async def study_status(self, study) -> StudyStatus:
        return await self._drive(self._op_study_status(study))

    async def wait_study(self, study, *, timeout: float | None = None,
                         on_progress: Callable[[Any], None] | None = None, poll: float | None = None) -> StudyStatus:
        return await self._drive(self._op_study_wait(study, timeout, on_progress, poll))

    async def study_result(self, study) -> StudyResult:
        return await self._drive(self._op_study_result(study))

    async def cancel_study(self, study) -> StudyStatus:
        return await self._drive(self._op_cancel_study(study))
