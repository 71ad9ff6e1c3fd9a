"""Start the REAL viewpoint service for the capella_bridge tests (not a fake).

``LiveService`` runs ``uvicorn service.main:app`` on a free 127.0.0.1 port and a real
``celery -A service.worker worker -P prefork`` subprocess, both on the real Redis at
``$TUMBLEWEED_TEST_REDIS_URL`` (default ``redis://127.0.0.1:6379/0``), with a key prefix and a queue of
their own so parallel test sessions and a developer's stack do not see each other's runs.
If any part cannot start, :meth:`start` raises :class:`ServiceNotReady` with the reason and the
process logs: the tests then fail loudly, they are never skipped.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import uuid

__all__ = ["LiveService", "ServiceNotReady", "free_port"]


class ServiceNotReady(RuntimeError):
    pass


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveService:
    def __init__(self, api_key="capella-test-key", redis_url=None, workers=2, ready_timeout_s=120.0):
        self.api_key = api_key
        self.redis_url = redis_url or os.environ.get("TUMBLEWEED_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
        self.workers = workers
        self.ready_timeout_s = ready_timeout_s
        self.tag = "cb" + uuid.uuid4().hex[:8]
        self.port = free_port()
        self.url = "http://127.0.0.1:%d" % self.port
        self.dir = tempfile.mkdtemp(prefix="capella_live_")
        self.procs = []

    def env(self):
        env = dict(os.environ)
        env.update(TUMBLEWEED_REDIS_URL=self.redis_url, TUMBLEWEED_KEY_PREFIX=self.tag, TUMBLEWEED_QUEUE=self.tag,
                   TUMBLEWEED_ARTIFACTS_DIR=os.path.join(self.dir, "artifacts"), TUMBLEWEED_API_KEY=self.api_key or "",
                   PYTHONUNBUFFERED="1")
        return env

    def _spawn(self, name, args):
        log = open(os.path.join(self.dir, name + ".log"), "wb")
        p = subprocess.Popen(args, env=self.env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                             cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
        self.procs.append((name, p, log))
        return p

    def logs(self, tail=4000):
        out = []
        for name, _, log in self.procs:
            log.flush()
            with open(log.name, "rb") as fh:
                out.append("----- %s -----\n%s" % (name, fh.read()[-tail:].decode("utf-8", "replace")))
        return "\n".join(out)

    def start(self):
        try:
            import service.main  # noqa: F401  - the app module must exist
            import service.worker  # noqa: F401
        except Exception as exc:  # noqa: BLE001
            raise ServiceNotReady("the service package is not importable yet: %s: %s" % (type(exc).__name__, exc))
        py = sys.executable
        self._spawn("worker", [py, "-m", "celery", "-A", "service.worker", "worker", "-P", "prefork",
                               "-c", str(self.workers), "-Q", self.tag, "-n", self.tag + "@%h", "--loglevel=INFO"])
        self._spawn("api", [py, "-m", "uvicorn", "service.main:app", "--host", "127.0.0.1", "--port", str(self.port),
                            "--log-level", "warning"])
        t0 = time.monotonic()
        last = None
        while time.monotonic() - t0 < self.ready_timeout_s:
            for name, p, _ in self.procs:
                if p.poll() is not None:
                    self.stop()
                    raise ServiceNotReady("%s exited with %s during start-up\n%s" % (name, p.returncode, self.logs()))
            try:
                with urllib.request.urlopen(self.url + "/readyz", timeout=5) as r:
                    body = json.loads(r.read())
                    if any(self.tag in w for w in body.get("workers", [])) or body.get("status") == "ready":
                        if self._worker_up():
                            return self
                    last = body
            except Exception as exc:  # noqa: BLE001
                last = exc
            time.sleep(0.5)
        self.stop()
        raise ServiceNotReady("service not ready after %.0f s (last /readyz: %r)\n%s" % (self.ready_timeout_s, last,
                                                                                     self.logs()))

    def _worker_up(self):
        with open(os.path.join(self.dir, "worker.log"), "rb") as fh:
            return b" ready." in fh.read()

    def stop(self):
        for _, p, log in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        for _, p, log in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(timeout=10)
            log.close()
        self._cleanup_redis()
        if not getattr(self, "keep_logs", False):
            import shutil

            shutil.rmtree(self.dir, ignore_errors=True)

    def _cleanup_redis(self):
        try:
            import redis

            r = redis.Redis.from_url(self.redis_url)
            for key in r.scan_iter(match=self.tag + "*", count=1000):
                r.delete(key)
            r.delete(self.tag)  # the Celery queue list
            r.close()
        except Exception:  # noqa: BLE001 - best effort
            pass

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        self.stop()
