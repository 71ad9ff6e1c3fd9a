"""HTTP client of the Tumbleweed viewpoint service (standard library only: urllib, json).

Shared by the headless path (``tumbleweed capella``) and the Python4Capella button, so it must import
nothing outside the standard library::

    c = ServiceClient("http://127.0.0.1:8000", api_key=None, timeout_s=600)
    run = c.submit({"rover": {"radius_m": 3.0}, "mission": {"n_rovers": 5, "duration_sols": 2}})
    c.wait(run["id"], progress=print)          # polls with backoff until succeeded/failed/canceled
    result = c.result(run["id"])

Every failure is a :class:`ServiceError` subclass whose ``str()`` is the message for the engineer:
:class:`ServiceUnreachable` (connection refused, DNS, TLS), :class:`ProblemError` (4xx/5xx with the
RFC 9457 problem details: ``status``, ``title``, ``detail``, ``errors``), :class:`RunTimeout` (the run did
not finish in time; it keeps running on the server) and :class:`RunFailed` (the run ended failed or
canceled).
"""

from __future__ import annotations

import json
import os
import socket
import time
import urllib.error
import urllib.parse
import urllib.request

__all__ = ["ServiceClient", "ServiceError", "ServiceUnreachable", "ProblemError", "RunTimeout", "RunFailed",
           "StudyTimeout", "StudyFailed", "Progress", "progress_line", "DEFAULT_URL", "TERMINAL"]

DEFAULT_URL = "http://127.0.0.1:8000"
TERMINAL = ("succeeded", "failed", "canceled")


class ServiceError(Exception):
    """Base class of the client's errors."""


class ServiceUnreachable(ServiceError):
    """No HTTP answer at all (connection refused, name resolution, socket timeout)."""


class ProblemError(ServiceError):
    """The service answered with an error status; carries the problem details."""

    def __init__(self, status, title, detail=None, errors=None, body=None, url=None):
        self.status, self.title, self.detail = status, title, detail
        self.errors = errors or []
        self.body, self.url = body, url
        msg = "service error %s %s" % (status, title)
        if detail:
            msg += ": %s" % detail
        for e in self.errors:
            msg += "\n  - %s: %s" % (e.get("field", "?"), e.get("message", ""))
        super().__init__(msg)


def _timeout_message(kind, job_id, waited_s, last, hint, otherwise):
    """What a run or study that outlived its wait says: its last status and progress, and how to get
    its result into the model later (``hint``) or ``otherwise``."""
    frac = ((last or {}).get("progress") or {}).get("fraction")
    msg = "%s %s did not finish within %.0f s (last status %s%s); it keeps running on the service" % (
        kind, job_id, waited_s, (last or {}).get("status", "?"),
        ", %.0f %% done" % (100 * frac) if isinstance(frac, (int, float)) else "")
    return msg + (": write its result into the model later with\n  %s" % hint if hint else otherwise)


class RunTimeout(ServiceError):
    """The run did not finish in time; it keeps running on the service. ``hint``: how to write its
    result into the model later (``tumbleweed capella fetch ...``)."""

    def __init__(self, run_id, waited_s, last, hint=None):
        self.run_id, self.waited_s, self.last, self.hint = run_id, waited_s, last, hint
        super().__init__(_timeout_message("run", run_id, waited_s, last, hint, ": raise --timeout or fetch it later"))


class RunFailed(ServiceError):
    def __init__(self, run):
        self.run = run
        err = run.get("error") or {}
        what = err.get("detail") or err.get("title") or "no detail"
        super().__init__("run %s ended %s: %s" % (run.get("id"), run.get("status"), what))


class StudyTimeout(ServiceError):
    """The study did not finish in time; it keeps running on the service (``study_id``)."""

    def __init__(self, study_id, waited_s, last, hint=None):
        self.study_id, self.waited_s, self.last, self.hint = study_id, waited_s, last, hint
        super().__init__(_timeout_message("study", study_id, waited_s, last, hint, ""))


class StudyFailed(ServiceError):
    def __init__(self, study):
        self.study = study
        err = study.get("error") or {}
        what = err.get("detail") or err.get("title") or study.get("status_text") or "no detail"
        super().__init__("study %s ended %s: %s" % (study.get("id"), study.get("status"), what))


class ServiceClient:
    """Client of ``{base_url}/v1``.

    base_url : service root, default ``$TUMBLEWEED_URL`` or ``http://127.0.0.1:8000``.
    api_key : sent as ``X-API-Key``; default ``$TUMBLEWEED_API_KEY`` (none when unset).
    timeout_s : how long :meth:`wait` waits for a run [s].
    request_timeout_s : socket timeout of one HTTP request [s].
    poll_initial_s, poll_max_s : polling interval, growing x1.5 per poll up to the max; the server's
        ``Retry-After`` is honoured when it is shorter than the max.
    """

    def __init__(self, base_url=None, api_key=None, timeout_s=600.0, request_timeout_s=30.0,
                 poll_initial_s=0.5, poll_max_s=5.0):
        self.base_url = (base_url or os.environ.get("TUMBLEWEED_URL") or DEFAULT_URL).rstrip("/")
        self.api_key = api_key if api_key is not None else (os.environ.get("TUMBLEWEED_API_KEY") or None)
        self.timeout_s = float(timeout_s)
        self.request_timeout_s = float(request_timeout_s)
        self.poll_initial_s, self.poll_max_s = float(poll_initial_s), float(poll_max_s)

    # ------------------------------------------------------------------ HTTP

    def _request(self, method, path, body=None, headers=None):
        url = self.base_url + path
        data = None
        hdrs = {"Accept": "application/json, application/problem+json", "User-Agent": "tumbleweed-capella-bridge"}
        if body is not None:
            data = json.dumps(body, ensure_ascii=False, allow_nan=False).encode("utf-8")
            hdrs["Content-Type"] = "application/json; charset=utf-8"
        if self.api_key:
            hdrs["X-API-Key"] = self.api_key
        hdrs.update(headers or {})
        req = urllib.request.Request(url, data=data, headers=hdrs, method=method)
        try:
            with urllib.request.urlopen(req, timeout=self.request_timeout_s) as resp:
                raw = resp.read()
                return resp.status, dict(resp.headers.items()), _json(raw), resp.geturl()
        except urllib.error.HTTPError as exc:
            raw = exc.read() if exc.fp is not None else b""
            raise _problem(exc.code, exc.reason, raw, url) from None
        except urllib.error.URLError as exc:
            reason = exc.reason
            if isinstance(reason, ConnectionRefusedError):
                why = "connection refused (is the service running? start it with `tumbleweed serve`)"
            elif isinstance(reason, socket.timeout):
                why = "no answer within %.0f s" % self.request_timeout_s
            else:
                why = str(reason)
            raise ServiceUnreachable("cannot reach the Tumbleweed service at %s: %s" % (self.base_url, why)) from None
        except (socket.timeout, TimeoutError):
            raise ServiceUnreachable("the Tumbleweed service at %s did not answer %s %s within %.0f s"
                                     % (self.base_url, method, path, self.request_timeout_s)) from None
        except (ConnectionError, OSError) as exc:  # reset mid-response, etc.
            raise ServiceUnreachable("connection to the Tumbleweed service at %s failed: %s" % (self.base_url, exc)) from None

    # ------------------------------------------------------------------ API

    def submit(self, params, idempotency_key=None):
        """``POST /v1/runs``; returns the run JSON (``id``, ``status``, ...). Validation errors raise
        :class:`ProblemError` with ``errors = [{field, message}]``."""
        headers = {"Idempotency-Key": idempotency_key} if idempotency_key else None
        status, hdrs, body, _ = self._request("POST", "/v1/runs", params, headers)
        if not isinstance(body, dict) or not body.get("id"):
            raise ServiceError("unexpected answer to POST /v1/runs (HTTP %s): %r" % (status, body))
        body.setdefault("_retry_after", _retry_after(hdrs))
        return body

    def status(self, run_id, wait_s=None):
        """``GET /v1/runs/{id}``; ``wait_s`` [s] long-polls (the service answers as soon as the run
        ends, at the latest after wait_s)."""
        path = "/v1/runs/%s" % urllib.parse.quote(str(run_id))
        if wait_s:
            path += "?wait_s=%g" % min(float(wait_s), max(1.0, self.request_timeout_s - 5.0))
        _, hdrs, body, final = self._request("GET", path)
        if isinstance(body, dict) and "statistics" in body and "status" not in body:  # followed a 303 to /result
            body = {"id": run_id, "status": "succeeded", "_result": body}
        if not isinstance(body, dict) or "status" not in body:
            raise ServiceError("unexpected answer to GET /v1/runs/%s: %r" % (run_id, body))
        body["_retry_after"] = _retry_after(hdrs)
        return body

    def result(self, run_id):
        """``GET /v1/runs/{id}/result`` (a :class:`ProblemError` 409 while not finished)."""
        _, _, body, _ = self._request("GET", "/v1/runs/%s/result" % urllib.parse.quote(str(run_id)))
        if not isinstance(body, dict):
            raise ServiceError("unexpected answer to GET /v1/runs/%s/result: %r" % (run_id, body))
        return body

    def cancel(self, run_id):
        """``DELETE /v1/runs/{id}``."""
        _, _, body, _ = self._request("DELETE", "/v1/runs/%s" % urllib.parse.quote(str(run_id)))
        return body

    def wait(self, run_id, timeout_s=None, progress=None, sleep=time.sleep, clock=time.monotonic):
        """Poll until the run is terminal; returns the final status JSON or raises
        :class:`RunFailed` / :class:`RunTimeout`. ``progress(status_json)`` is called after every poll.
        Each poll long-polls for the back-off interval, so the end of a run is seen at once."""
        timeout_s = self.timeout_s if timeout_s is None else float(timeout_s)
        t0 = clock()
        interval = self.poll_initial_s
        last = self.status(run_id)
        while True:
            if progress is not None:
                progress(last)
            st = last.get("status")
            if st == "succeeded":
                return last
            if st in ("failed", "canceled"):
                raise RunFailed(last)
            waited = clock() - t0
            if waited >= timeout_s:
                raise RunTimeout(run_id, waited, last)
            ra = last.get("_retry_after")
            delay = min(interval, ra) if isinstance(ra, (int, float)) and ra > 0 else interval
            delay = min(delay, max(0.05, timeout_s - waited))
            t = clock()
            last = self.status(run_id, wait_s=delay)
            rest = delay - (clock() - t)
            if rest > 0.01 and last.get("status") not in ("succeeded", "failed", "canceled"):
                sleep(rest)  # a service without long polling answered at once
            interval = min(self.poll_max_s, interval * 1.5)

    # ------------------------------------------------------------------ studies

    def submit_study(self, spec):
        """``POST /v1/studies``; returns the study status JSON (``id``, ``status``, ``progress``)."""
        status, hdrs, body, _ = self._request("POST", "/v1/studies", spec)
        if not isinstance(body, dict) or not body.get("id"):
            raise ServiceError("unexpected answer to POST /v1/studies (HTTP %s): %r" % (status, body))
        body.setdefault("_retry_after", _retry_after(hdrs))
        return body

    def study_status(self, study_id):
        """``GET /v1/studies/{id}``."""
        _, hdrs, body, _ = self._request("GET", "/v1/studies/%s" % urllib.parse.quote(str(study_id)))
        if not isinstance(body, dict) or "status" not in body:
            raise ServiceError("unexpected answer to GET /v1/studies/%s: %r" % (study_id, body))
        body["_retry_after"] = _retry_after(hdrs)
        return body

    def study_result(self, study_id):
        """``GET /v1/studies/{id}/result`` (a :class:`ProblemError` 409 while not finished)."""
        _, _, body, _ = self._request("GET", "/v1/studies/%s/result" % urllib.parse.quote(str(study_id)))
        if not isinstance(body, dict):
            raise ServiceError("unexpected answer to GET /v1/studies/%s/result: %r" % (study_id, body))
        return body

    def wait_study(self, study_id, timeout_s=None, progress=None, sleep=time.sleep, clock=time.monotonic):
        """Poll the study until it is terminal (back-off as :meth:`wait`); returns the final status JSON or
        raises :class:`StudyFailed` / :class:`StudyTimeout`. ``progress(status_json)`` after every poll."""
        timeout_s = self.timeout_s if timeout_s is None else float(timeout_s)
        t0, interval = clock(), self.poll_initial_s
        while True:
            last = self.study_status(study_id)
            if progress is not None:
                progress(last)
            st = last.get("status")
            if st == "succeeded":
                return last
            if st in ("failed", "canceled"):
                raise StudyFailed(last)
            waited = clock() - t0
            if waited >= timeout_s:
                raise StudyTimeout(study_id, waited, last)
            sleep(min(interval, max(0.05, timeout_s - waited)))
            interval = min(self.poll_max_s, interval * 1.5)

    def run(self, params, timeout_s=None, progress=None):
        """submit + wait + result; returns the result JSON."""
        run = self.submit(params)
        if progress is not None:
            progress(run)
        final = self.wait(run["id"], timeout_s=timeout_s, progress=progress)
        return final.get("_result") or self.result(run["id"])


def _json(raw):
    if not raw:
        return None
    try:
        return json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return raw.decode("utf-8", "replace")


def _problem(code, reason, raw, url):
    body = _json(raw)
    if isinstance(body, dict):
        errors = body.get("errors") if isinstance(body.get("errors"), list) else []
        detail = body.get("detail")
        if detail is not None and not isinstance(detail, str):  # e.g. FastAPI's default {"detail": [...]}
            detail = json.dumps(detail, ensure_ascii=False)
        return ProblemError(body.get("status", code), body.get("title") or reason, detail, errors, body, url)
    text = (body or "").strip() if isinstance(body, str) else ""
    return ProblemError(code, reason, text[:500] or None, [], body, url)


def _retry_after(headers):
    for k, v in (headers or {}).items():
        if k.lower() == "retry-after":
            try:
                return float(v)
            except ValueError:
                return None
    return None


def progress_line(run):
    """One console line for a status JSON (shared by the CLI and the button)."""
    p = run.get("progress") or {}
    frac = p.get("fraction")
    txt = "run %s: %s" % (run.get("id"), run.get("status"))
    if isinstance(frac, (int, float)):
        txt += " %5.1f %%" % (100 * frac)
    eta = run.get("eta_seconds")
    if isinstance(eta, (int, float)):
        txt += ", eta %.0f s" % eta
    return txt


def _phase(run):
    """The phase of a status JSON, for people: waiting for a worker / running 37 % / aggregating ..."""
    st = run.get("status")
    frac = (run.get("progress") or {}).get("fraction")
    if st == "queued":
        return "waiting for a worker"
    if st == "running":
        if isinstance(frac, (int, float)) and frac >= 1.0:
            return "aggregating results"
        return "running %3.0f %%" % (100 * frac) if isinstance(frac, (int, float)) else "running"
    return st or "?"


class Progress:
    """ONE progress line that updates, with the phase, for both paths.

    ``write(text)`` prints a line (the CLI: stderr; the button: the EASE console). On a terminal
    (``stream`` a TTY) the line is redrawn in place (carriage return); elsewhere a new line is printed
    only when the phase changes or the run advances by ``step_pct`` -- never a flood of identical
    lines while the worker warms up. Pass it as the ``progress`` callback of :meth:`ServiceClient.wait`."""

    def __init__(self, write=print, stream=None, step_pct=10.0):
        self.write, self.stream, self.step_pct = write, stream, float(step_pct)
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.last, self.last_bucket, self.open = None, None, False

    def _emit(self, text):
        if self.tty:
            self.stream.write("\r\x1b[K" + text)
            self.stream.flush()
            self.open = True
        elif text != self.last:
            self.write(text)
        self.last = text

    def phase(self, text):
        """Show a phase of the bridge itself (submitting, writing results)."""
        self.last_bucket = None
        self._emit(text)

    def note(self, text):
        """A line that stays (e.g. the run id and its dashboard URL)."""
        self.end()
        self.write(text)

    def __call__(self, run):
        phase = _phase(run)
        frac = (run.get("progress") or {}).get("fraction")
        text = "run %s: %s" % (run.get("id"), phase)
        eta = run.get("eta_seconds")
        if isinstance(eta, (int, float)) and run.get("status") == "running":
            text += ", eta %.0f s" % eta
        if self.tty:
            self._emit(text)
            return
        bucket = (run.get("status"), int(100 * frac // self.step_pct) if isinstance(frac, (int, float)) else None)
        if bucket != self.last_bucket:
            self.last_bucket = bucket
            self._emit(text)

    def end(self):
        """Close the updating line (a newline on a terminal)."""
        if self.tty and self.open:
            self.stream.write("\n")
            self.stream.flush()
        self.open = False
