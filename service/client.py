"""HTTP client helpers of the ``tumbleweed submit`` and ``tumbleweed study`` commands (stdlib only:
the commands work against a remote service without the service's own dependencies)."""

from __future__ import annotations

import json
import sys
import time
import urllib.error
import urllib.request

__all__ = ["Http", "poll_until_done", "problem_text"]


class Http:
    def __init__(self, base: str, api_key: str | None):
        self.base, self.api_key = base.rstrip("/"), api_key

    def __call__(self, method: str, path: str, body: dict | None = None, headers: dict | None = None):
        url = path if path.startswith("http") else self.base + path
        h = {"Accept": "application/json", **(headers or {})}
        data = None
        if body is not None:
            data, h["Content-Type"] = json.dumps(body).encode(), "application/json"
        if self.api_key:
            h["X-API-Key"] = self.api_key
        req = urllib.request.Request(url, data=data, method=method, headers=h)
        try:
            with urllib.request.urlopen(req, timeout=60) as resp:
                raw = resp.read()
                return resp.status, dict(resp.headers), raw
        except urllib.error.HTTPError as exc:
            return exc.code, dict(exc.headers), exc.read()


def problem_text(status: int, raw: bytes) -> str:
    try:
        p = json.loads(raw)
        return f"{status} {p.get('title', '')}: {p.get('detail', '')}"
    except ValueError:
        return f"{status}: {raw[:200]!r}"


def poll_until_done(http, location: str, status: dict, *, render, timeout: float, interval: float,
                    prog: str, what: str, long_poll: bool = False,
                    cancel_on_interrupt: bool = True) -> tuple[int | None, dict]:
    """Poll ``location`` until the job (run or study) ends, drawing ``render(status)`` on stderr.
    ``long_poll``: the endpoint takes ``?wait_s=`` (runs): the server holds each request up to
    ``interval`` and answers as soon as the job ends, instead of the client sleeping.

    Returns (None, final status), or (exit code, last status) on timeout (4), an HTTP problem
    (1) or Ctrl-C (130, after asking the service to cancel the job; with ``cancel_on_interrupt``
    False the job is left running: an identical run this invocation did not create)."""
    t0 = time.monotonic()
    try:
        while status["status"] not in ("succeeded", "failed", "canceled"):
            sys.stderr.write(render(status))
            sys.stderr.flush()
            if time.monotonic() - t0 > timeout:
                print(f"\n{prog}: still {status['status']} after {timeout:g} s", file=sys.stderr)
                return 4, status
            if long_poll:
                code, _h, raw = http("GET", f"{location}?wait_s={interval:g}")
            else:
                time.sleep(interval)
                code, _h, raw = http("GET", location)
            if code != 200:
                print(f"\n{prog}: {problem_text(code, raw)}", file=sys.stderr)
                return 1, status
            status = json.loads(raw)
    except KeyboardInterrupt:
        if not cancel_on_interrupt:
            print(f"\n{prog}: left {what} {status['id']} running (not created by this submission)", file=sys.stderr)
            return 130, status
        http("DELETE", location)  # for another team's run (read-only reference) this withdraws our interest only
        print(f"\n{prog}: {'withdrew from' if status.get('read_only') else 'canceled'} {what} {status['id']}",
              file=sys.stderr)
        return 130, status
    return None, status
