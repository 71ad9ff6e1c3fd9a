"""Load on the service: N concurrent clients submitting and polling runs for a fixed time.

    .venv/bin/python bench/load.py --start [--workers 2] [--clients 4] [--seconds 30]
    .venv/bin/python bench/load.py --url http://127.0.0.1:8000 [--clients 4] [--seconds 30] [--dedup]

Each client (a thread with its own keep-alive HTTP connection) loops until the time is up:
POST /v1/runs a small run (default 4 rovers x 1 sol, a distinct seed per run so deduplication
does not short-circuit it; ``--dedup`` reuses one body, so after the first run every POST returns
the existing run), polls GET /v1/runs/{id} every ``--poll`` seconds until the run ends, then
GET /v1/runs/{id}/result. A run still in flight when the time is up is counted as unfinished.

Prints latency percentiles (p50/p90/p99/max) of POST, of GET status and of GET result, the
submit-to-result latency (POST sent -> result received; its resolution is the poll interval),
errors by HTTP status code (and connection errors), runs per second completed and requests per
second.

``--start`` launches ``tumbleweed serve --workers K`` itself on a free loopback port, under a
fresh TUMBLEWEED_KEY_PREFIX / TUMBLEWEED_QUEUE (the Redis at TUMBLEWEED_REDIS_URL /
127.0.0.1:6379 if one answers, else the embedded one), waits for /readyz, warms every pool
process with one run, and stops it and deletes its keys at the end (like bench/service.py).
Without ``--start`` it loads the service at ``--url``.
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
import uuid
from collections import Counter
from pathlib import Path
from urllib.parse import urlsplit

TERMINAL = ("succeeded", "failed", "canceled")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Http:
    """One keep-alive connection; reconnects after an error. Returns (status, headers, body, seconds)."""

    def __init__(self, base: str, api_key: str | None, timeout: float):
        u = urlsplit(base)
        self.cls = http.client.HTTPSConnection if u.scheme == "https" else http.client.HTTPConnection
        self.host, self.port = u.hostname, u.port or (443 if u.scheme == "https" else 80)
        self.prefix = u.path.rstrip("/")
        self.headers = {"Content-Type": "application/json", "Accept": "application/json"}
        if api_key:
            self.headers["X-API-Key"] = api_key
        self.timeout = timeout
        self.conn = None

    def __call__(self, method: str, path: str, body: dict | None = None):
        data = None if body is None else json.dumps(body).encode()
        t = time.perf_counter()
        try:
            if self.conn is None:
                self.conn = self.cls(self.host, self.port, timeout=self.timeout)
            self.conn.request(method, self.prefix + path, body=data, headers=self.headers)
            resp = self.conn.getresponse()
            raw = resp.read()
            dt = time.perf_counter() - t
            if resp.getheader("Connection", "").lower() == "close":
                self.close()
            try:
                payload = json.loads(raw) if raw else None
            except ValueError:
                payload = None
            return resp.status, resp.headers, payload, dt
        except (OSError, http.client.HTTPException) as exc:
            self.close()
            kind = "timeout" if isinstance(exc, TimeoutError) else f"conn:{type(exc).__name__}"
            return kind, None, None, time.perf_counter() - t

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()
            self.conn = None


class Client(threading.Thread):
    def __init__(self, args, base: str, deadline: float, next_seed):
        super().__init__(daemon=True)
        self.args, self.deadline, self.next_seed = args, deadline, next_seed
        self.http = Http(base, args.api_key, args.timeout)
        self.lat = {"post": [], "get": [], "result": [], "s2r": []}
        self.codes: Counter = Counter()  # every response, by status (or connection error kind)
        self.runs: Counter = Counter()   # submitted, succeeded, failed, canceled, unfinished, deduplicated

    def call(self, kind: str, method: str, path: str, body=None):
        code, headers, payload, dt = self.http(method, path, body)
        self.codes[code] += 1
        if isinstance(code, int):
            self.lat[kind].append(dt)
        return code, headers, payload

    def body(self) -> dict:
        a = self.args
        return {"mission": {"n_rovers": a.rovers, "duration_sols": a.sols}, "seed": self.next_seed()}

    def run(self) -> None:
        try:
            while time.monotonic() < self.deadline:
                self.one_run()
        finally:
            self.http.close()

    def one_run(self) -> None:
        t0 = time.perf_counter()
        code, headers, st = self.call("post", "POST", "/v1/runs", self.body())
        if code != 202 or not st:
            wait = 0.5
            if code == 429 and headers is not None:
                wait = min(float(headers.get("Retry-After") or 1), 2.0)
            time.sleep(min(wait, max(0.0, self.deadline - time.monotonic())))
            return
        self.runs["submitted"] += 1
        self.runs["deduplicated"] += bool(st.get("deduplicated"))
        rid = st["id"]
        while st is None or st.get("status") not in TERMINAL:
            if time.monotonic() >= self.deadline:
                self.runs["unfinished"] += 1
                return
            time.sleep(self.args.poll)
            code, _, body = self.call("get", "GET", f"/v1/runs/{rid}")
            st = body if code == 200 else None
        self.runs[st["status"]] += 1
        if st["status"] == "succeeded":
            code, _, _ = self.call("result", "GET", f"/v1/runs/{rid}/result")
            if code == 200:
                self.lat["s2r"].append(time.perf_counter() - t0)


def percentile(xs: list[float], q: float) -> float:
    """Linear interpolation between closest ranks (numpy's default)."""
    s = sorted(xs)
    pos = (len(s) - 1) * q / 100.0
    lo = int(pos)
    hi = min(lo + 1, len(s) - 1)
    return s[lo] + (s[hi] - s[lo]) * (pos - lo)


def report(clients: list[Client], seconds: float, args, base: str, where: str) -> None:
    lat = {k: [x for c in clients for x in c.lat[k]] for k in ("post", "get", "result", "s2r")}
    codes = sum((c.codes for c in clients), Counter())
    runs = sum((c.runs for c in clients), Counter())
    n_req = sum(codes.values())
    mode = "one body (--dedup)" if args.dedup else "distinct seeds"
    print(f"load: {len(clients)} clients x {seconds:.1f} s against {base} ({where}); "
          f"runs of {args.rovers} rovers x {args.sols:g} sols, {mode}, poll every {args.poll:g} s")
    print(f"runs: submitted {runs['submitted']}, succeeded {runs['succeeded']}, failed {runs['failed']}, "
          f"canceled {runs['canceled']}, unfinished at the end {runs['unfinished']}, deduplicated {runs['deduplicated']}")
    print(f"throughput: {runs['succeeded'] / seconds:.2f} runs/s succeeded, {n_req / seconds:.1f} requests/s "
          f"({n_req} requests)")
    print(f"{'latency [ms]':<24}{'n':>7}{'p50':>9}{'p90':>9}{'p99':>9}{'max':>9}")
    for key, label in (("post", "POST /v1/runs"), ("get", "GET /v1/runs/{id}"), ("result", "GET /v1/runs/{id}/result"),
                       ("s2r", "submit -> result")):
        xs = lat[key]
        if xs:
            cells = "".join(f"{percentile(xs, q) * 1e3:9.1f}" for q in (50, 90, 99)) + f"{max(xs) * 1e3:9.1f}"
        else:
            cells = "".join(f"{'-':>9}" for _ in range(4))
        print(f"{label:<24}{len(xs):>7}{cells}")
    errors = {k: v for k, v in codes.items() if not (isinstance(k, int) and 200 <= k < 300)}
    print("errors: " + (", ".join(f"{k}: {v}" for k, v in sorted(errors.items(), key=lambda kv: str(kv[0])))
                        if errors else "none") + f" (of {n_req} responses; by status: "
          + ", ".join(f"{k}: {v}" for k, v in sorted(codes.items(), key=lambda kv: str(kv[0]))) + ")")


# ----------------------------------------------------------------------------- --start

def _wait_ready(base: str, proc: subprocess.Popen, log: Path, timeout: float = 180.0) -> None:
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if proc.poll() is not None:
            raise RuntimeError(f"tumbleweed serve exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
        try:
            with urllib.request.urlopen(base + "/readyz", timeout=2) as r:
                if r.status == 200:
                    return
        except Exception:  # noqa: BLE001 - not up yet
            pass
        time.sleep(0.5)
    raise RuntimeError(f"service not ready after {timeout} s:\n{log.read_text()[-3000:]}")


def _warm(base: str, args, workers: int) -> None:
    """One run with a chunk per pool process: every process has loaded the kernel before timing."""
    h = Http(base, args.api_key, 120)
    body = {"mission": {"n_rovers": 4 * workers, "duration_sols": min(args.sols, 0.1)}, "seed": random.getrandbits(40)}
    code, _, st, _ = h("POST", "/v1/runs", body)
    if code != 202:
        raise RuntimeError(f"warm-up POST answered {code}: {st}")
    t = time.monotonic()
    while st["status"] not in TERMINAL and time.monotonic() - t < 300:
        time.sleep(0.2)
        code, _, st, _ = h("GET", f"/v1/runs/{st['id']}")
    h.close()
    if st["status"] != "succeeded":
        raise RuntimeError(f"warm-up run ended {st['status']}: {st.get('error')}")


def _cleanup(env: dict, prefix: str, queue: str) -> None:
    """Delete the fresh prefix's run records and the queue's broker keys from a shared Redis."""
    try:
        import redis

        url = env.get("TUMBLEWEED_REDIS_URL", "redis://127.0.0.1:6379/0")
        r = redis.Redis.from_url(url, socket_connect_timeout=1, socket_timeout=5)
        r.ping()
    except Exception:  # noqa: BLE001 - embedded Redis: its data went with the temporary directory
        return
    for pattern in (f"{prefix}:*", f"{queue}*", f"*{queue}*"):
        keys = list(r.scan_iter(match=pattern, count=1000))
        if keys:
            r.delete(*keys)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="http://127.0.0.1:8000", help="service base URL (without --start)")
    ap.add_argument("--start", action="store_true", help="launch `tumbleweed serve` on a free port for the run")
    ap.add_argument("--workers", type=int, default=2, help="worker pool processes with --start (default 2)")
    ap.add_argument("--clients", type=int, default=4, help="concurrent clients (default 4)")
    ap.add_argument("--seconds", type=float, default=30.0, help="how long the clients submit and poll (default 30)")
    ap.add_argument("--rovers", type=int, default=4, help="rovers per run (default 4)")
    ap.add_argument("--sols", type=float, default=1.0, help="simulated sols per run (default 1)")
    ap.add_argument("--poll", type=float, default=0.1, help="status poll interval [s] (default 0.1)")
    ap.add_argument("--dedup", action="store_true", help="reuse one body (same seed): deduplication answers")
    ap.add_argument("--timeout", type=float, default=30.0, help="per-request timeout [s]")
    ap.add_argument("--api-key", default=os.environ.get("TUMBLEWEED_API_KEY"), help="X-API-Key (default $TUMBLEWEED_API_KEY)")
    args = ap.parse_args()

    seed_base, lock, counter = random.getrandbits(40), threading.Lock(), [0]

    def next_seed() -> int:
        if args.dedup:
            return seed_base
        with lock:
            counter[0] += 1
            return seed_base + counter[0]

    proc = tmp = None
    env = dict(os.environ)
    tag = f"load{os.getpid()}-{uuid.uuid4().hex[:6]}"
    base, where = args.url.rstrip("/"), "running service"
    try:
        if args.start:
            tmp = tempfile.TemporaryDirectory(prefix="tw-load-")
            port = _free_port()
            env.update(TUMBLEWEED_KEY_PREFIX=tag, TUMBLEWEED_QUEUE=tag, TUMBLEWEED_NUMBA_THREADS="1")
            log = Path(tmp.name) / "serve.log"
            with open(log, "wb") as fh:
                proc = subprocess.Popen([sys.executable, "-m", "sim_core.cli", "serve", "--workers", str(args.workers),
                                         "--port", str(port), "--data-dir", str(Path(tmp.name) / "data")],
                                        env=env, stdout=fh, stderr=subprocess.STDOUT)
            base, where = f"http://127.0.0.1:{port}", f"tumbleweed serve --workers {args.workers}, started here"
            _wait_ready(base, proc, log)
            _warm(base, args, args.workers)
        t0 = time.monotonic()
        clients = [Client(args, base, t0 + args.seconds, next_seed) for _ in range(args.clients)]
        for c in clients:
            c.start()
        for c in clients:
            c.join()
        report(clients, time.monotonic() - t0, args, base, where)
    finally:
        if proc is not None:
            proc.terminate()
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            _cleanup(env, tag, tag)
        if tmp is not None:
            tmp.cleanup()


if __name__ == "__main__":
    main()
