"""The Python client (service/client.py) against the real API (uvicorn) and real Celery workers.

No HTTP is mocked: the session stack of tests/conftest.py (workers + a uvicorn on their Redis and
queue) serves the run/study/download/problem tests and the notebook; the retry tests run their own
redis-server, API and worker, so Redis can be stopped and restarted and the per-key cap lowered.
"""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import socket
import stat
import sys
import threading
import time
import uuid

import httpx
import pytest
import redis
from conftest import ROOT, RedisServer, Worker, live_uvicorn, redis_port, service_env

from service.client import (
    AsyncClient,
    Client,
    RetryEvent,
    RunFailed,
    RunResult,
    RunStatus,
    ServiceError,
    ServiceUnreachable,
    WaitTimeout,
)

SMALL = {"mission": {"n_rovers": 4, "duration_sols": 1}}
DOWNLOADED = {**SMALL, "seed": 5}  # run once, reused (run cache) by the download tests


def _seeded(seed: int | None = None) -> dict:
    # a seed of its own: a fresh run, not a cache hit on an identical earlier one
    return {**SMALL, "seed": seed if seed is not None else uuid.uuid4().int % 2**31}


@pytest.fixture(scope="module")
def base_url(request, worker_settings, tmp_path_factory):
    """The real API over HTTP on the conftest workers' Redis and queue."""
    if any("own_stack" in item.fixturenames for item in request.session.items):
        request.getfixturevalue("own_stack_boot")  # its worker warms up while the session workers do
    request.getfixturevalue("workers")
    env = service_env(**worker_settings, warm_environment="false")
    with live_uvicorn(env, tmp_path_factory.mktemp("client-api") / "uvicorn.log") as base:
        yield base


def _runs_total(settings: dict) -> int:
    r = redis.Redis.from_url(settings["redis_url"])
    try:
        return r.zcard(f"{settings['key_prefix']}:runs")  # one entry per run record ever created
    finally:
        r.close()


# ---------------------------------------------------------------------------------------- runs

def test_run_waits_and_returns_the_typed_result(base_url, tmp_path):
    seen: list[RunStatus] = []
    with Client(base_url) as tw:
        res = tw.run(_seeded(), labels={"test": "client"}, on_progress=seen.append, poll=2)
        assert isinstance(res, RunResult) and res.parameters.mission.n_rovers == 4
        # the typed model keeps everything the service sent (dumped, it is the raw JSON again)
        raw = httpx.get(f"{base_url}/v1/runs/{res.id}/result").json()
        assert res.model_dump(mode="json", exclude_unset=True) == raw
        assert res.statistics.distance_km.avg == raw["statistics"]["distance_km"]["avg"]
        assert seen and all(isinstance(s, RunStatus) for s in seen) and seen[-1].status == "succeeded"
        assert seen[-1].labels == {"test": "client"}
        # the same parameters again: the existing run, without waiting
        again = tw.run(res.parameters.model_dump(mode="json", exclude_unset=True), wait=False)
        assert isinstance(again, RunStatus) and again.id == res.id and again.deduplicated
        assert tw.wait(again.id).status == "succeeded"


def test_download_streams_the_api_file(base_url, tmp_path):
    with Client(base_url) as tw:
        res = tw.run(DOWNLOADED)
        for name in ("trajectories", "map"):
            got = tw.download(res, name, tmp_path)  # a directory: the product's own file name
            expect = httpx.get(f"{base_url}/v1/runs/{res.id}/artifacts/{name}").content
            assert got.read_bytes() == expect and len(expect) > 0
        assert sorted(p.name for p in tmp_path.iterdir()) == ["map.png", "trajectories.nc"]  # no temp file left
        umask = os.umask(0)
        os.umask(umask)
        assert stat.S_IMODE((tmp_path / "map.png").stat().st_mode) == 0o666 & ~umask  # not mkstemp's 0600
        target = tmp_path / "named.png"
        assert tw.download(res.id, "map.png", target) == target and target.read_bytes()[:4] == b"\x89PNG"
        # an error writes nothing: no file, no temp file
        with pytest.raises(ServiceError) as ei:
            tw.download("0" * 32, "map", tmp_path / "missing.png")
        assert ei.value.status == 404 and not any("missing" in p.name for p in tmp_path.iterdir())


def test_problem_details_name_the_field(base_url):
    retries: list[RetryEvent] = []
    with Client(base_url, on_retry=retries.append) as tw:
        with pytest.raises(ServiceError) as ei:
            tw.run({"rover": {"mass_kg": 0}, "mission": {"n_rovers": 2}})
        exc = ei.value
        assert exc.status == 422 and exc.problem is not None and exc.problem.status == 422
        assert exc.fields == ["rover.mass_kg"] and "rover.mass_kg" in str(exc)
        assert exc.body["errors"][0]["field"] == "rover.mass_kg"  # the raw RFC 9457 body, as sent
        # a study spec: every problem at once, each naming its field
        with pytest.raises(ServiceError) as ei:
            tw.study({"factors": [{"name": "rover.radius_m", "range": [-1, 2]}, {"name": "no.such", "levels": [1]}],
                      "design": {"type": "latin_hypercube", "samples": 4}, "responses": ["statistics.distance_km.avg"]})
        assert ei.value.status == 422 and "factors[0].range" in ei.value.fields and len(ei.value.fields) >= 2
    assert retries == []  # a 4xx other than 429 is never retried


def test_wait_deadline_409_and_a_canceled_run(base_url):
    slow = {"mission": {"n_rovers": 80, "duration_sols": 60}, "seed": uuid.uuid4().int % 2**31}
    box: dict = {}
    waiting = threading.Event()

    def run_in_thread():
        with Client(base_url) as other:
            try:
                box["result"] = other.run(slow, on_progress=lambda st: waiting.set(), poll=5)
            except RunFailed as exc:
                box["exc"] = exc

    with Client(base_url) as tw:
        st = tw.run(slow, wait=False)
        thread = threading.Thread(target=run_in_thread)
        thread.start()
        assert waiting.wait(30)  # the thread's submission (the same run, deduplicated) is waiting
        t0 = time.monotonic()
        with pytest.raises(WaitTimeout) as ei:
            tw.wait(st, timeout=0.5)
        assert 0.5 <= time.monotonic() - t0 < 10 and ei.value.last.id == st.id
        assert ei.value.last.status in ("queued", "running")  # it keeps running on the service
        with pytest.raises(ServiceError) as ei:
            tw.result(st)
        assert ei.value.status == 409 and ei.value.body["run_status"] in ("queued", "running")
        assert tw.cancel(st).status == "canceled"
        thread.join(30)
    # the other caller's wait ended at once (long poll) with RunFailed carrying the final status
    assert not thread.is_alive() and "result" not in box
    assert box["exc"].final.id == st.id and box["exc"].final.status == "canceled"


def test_async_client_runs_and_downloads(base_url, tmp_path):
    params = _seeded()

    async def main():
        async with AsyncClient(base_url) as tw:
            # two runs at once on one event loop
            a, b = await asyncio.gather(tw.run(params), tw.run({**params, "seed": params["seed"] + 1}))
            path = await tw.download(a, "map", tmp_path / "a.png")
            return a, b, path

    a, b, path = asyncio.run(main())
    assert isinstance(a, RunResult) and a.id != b.id and a.parameters.seed == params["seed"]
    assert path.read_bytes() == httpx.get(f"{base_url}/v1/runs/{a.id}/artifacts/map").content
    with Client(base_url) as tw:
        assert tw.run(params, wait=False).id == a.id  # the same run, seen from the sync client


# ---------------------------------------------------------------------------------------- studies

def test_study_returns_the_table(base_url, tmp_path):
    spec = {"name": "client-study", "base": {"mission": {"n_rovers": 3, "duration_sols": 1}, "seed": 4},
            "factors": [{"name": "rover.radius_m", "levels": [2.5, 4.0]}, {"name": "rover.mass_kg", "levels": [10, 20]}],
            "design": {"type": "full_factorial"}, "responses": ["statistics.distance_km.avg"]}
    seen = []
    with Client(base_url) as tw:
        res = tw.study(spec, on_progress=seen.append, poll=0.3)
        assert res.n_cases == 4 and len(res.table) == 4 and res.n_failed == 0
        assert {r["factors"]["rover.radius_m"] for r in res.table} == {2.5, 4.0}
        assert all(r["responses"]["statistics.distance_km.avg"] > 0 for r in res.table)
        assert seen[-1].status == "succeeded" and seen[-1].progress.cases_succeeded == 4
        got = tw.download(res, "table.csv", tmp_path)
        assert got.read_bytes() == httpx.get(f"{base_url}/v1/studies/{res.id}/artifacts/table.csv").content
        assert got.read_text().count("\n") >= 5  # header + 4 cases
        # waiting long-polls: the end comes at once, not at the next of 30-s polls
        st = tw.study({**spec, "base": {**spec["base"], "seed": 5}}, wait=False)
        t0 = time.monotonic()
        assert tw.wait_study(st, poll=30).status == "succeeded"
        assert time.monotonic() - t0 < 25


# ---------------------------------------------------------------------------------------- idempotency

class CutOnce:
    """A TCP proxy in front of the API that passes everything through, except the answer to the first
    request starting with ``request_prefix``: it lets the API answer (the request was processed),
    passes ``pass_bytes`` of the answer on and then closes the client's connection, as a network that
    drops a connection would (0: the whole answer is lost)."""

    def __init__(self, upstream: str, request_prefix: bytes, pass_bytes: int = 0):
        url = httpx.URL(upstream)
        self.upstream, self.prefix, self.pass_bytes = (url.host, url.port), request_prefix, pass_bytes
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"
        self.cut = threading.Event()
        self._lock = threading.Lock()
        self._armed = False
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            threading.Thread(target=self._pipe, args=(conn,), daemon=True).start()

    def _pipe(self, conn):
        up = socket.create_connection(self.upstream)
        mine = threading.Event()  # this connection carries the request to cut

        def client_to_api():
            try:
                while data := conn.recv(65536):
                    with self._lock:
                        if not self._armed and data.startswith(self.prefix):
                            self._armed = True
                            mine.set()  # before forwarding: its answer cannot overtake this
                    up.sendall(data)
            except OSError:
                pass

        threading.Thread(target=client_to_api, daemon=True).start()
        budget = self.pass_bytes
        try:
            while data := up.recv(65536):
                if mine.is_set():
                    conn.sendall(data[:budget])
                    budget -= len(data[:budget])
                    if budget <= 0:
                        self.cut.set()
                        break
                    continue
                conn.sendall(data)
        except OSError:
            pass
        for sk in (conn, up):
            try:
                sk.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            sk.close()

    def close(self):
        self.sock.close()


def test_a_lost_response_is_replayed_not_run_twice(base_url, worker_settings):
    proxy = CutOnce(base_url, b"POST /v1/runs ")
    events: list[RetryEvent] = []
    before = _runs_total(worker_settings)
    try:
        with Client(proxy.url, on_retry=events.append, backoff_s=0.05) as tw:
            st = tw.run(_seeded(), wait=False)
    finally:
        proxy.close()
    assert proxy.cut.is_set() and len(events) == 1 and events[0].status is None  # a connection error
    assert _runs_total(worker_settings) == before + 1  # the first attempt created it; the retry did not
    # the retry carried the first attempt's Idempotency-Key: the API replayed that submission
    # (a new key would have been answered by the dedup path, with deduplicated: true)
    assert not st.deduplicated and events[0].idempotency_key
    r = redis.Redis.from_url(worker_settings["redis_url"], decode_responses=True)
    try:
        rec = json.loads(r.get(f"{worker_settings['key_prefix']}:idem:anonymous:{events[0].idempotency_key}"))
    finally:
        r.close()
    assert rec["id"] == st.id


def test_a_lost_study_response_is_replayed_not_started_twice(base_url, worker_settings):
    spec = {"name": "client-idem", "base": {"mission": {"n_rovers": 2, "duration_sols": 0.5}, "seed": 41},
            "factors": [{"name": "rover.radius_m", "levels": [2.5, 3.0]}], "design": {"type": "full_factorial"},
            "responses": ["statistics.distance_km.avg"]}
    r = redis.Redis.from_url(worker_settings["redis_url"], decode_responses=True)
    studies = f"{worker_settings['key_prefix']}:studies"
    proxy = CutOnce(base_url, b"POST /v1/studies ")
    events: list[RetryEvent] = []
    try:
        before = r.zcard(studies)
        with Client(proxy.url, on_retry=events.append, backoff_s=0.05) as tw:
            st = tw.study(spec, wait=False)
        assert proxy.cut.is_set() and len(events) == 1 and events[0].status is None  # a connection error
        assert r.zcard(studies) == before + 1  # the first attempt started it; the retry got it back
        key = events[0].idempotency_key
        assert json.loads(r.get(f"{worker_settings['key_prefix']}:idem:anonymous:study:{key}"))["id"] == st.id
        # the same key with another spec is refused, naming the reuse
        other = httpx.post(f"{base_url}/v1/studies", json={**spec, "name": "other"}, headers={"Idempotency-Key": key})
        assert other.status_code == 422 and other.json()["type"].endswith("idempotency-key-reused")
        assert r.zcard(studies) == before + 1
    finally:
        proxy.close()
        r.close()


def test_a_download_cut_short_leaves_no_file(base_url, tmp_path):
    with Client(base_url) as tw:
        res = tw.run(DOWNLOADED)
    expect = httpx.get(f"{base_url}/v1/runs/{res.id}/artifacts/trajectories").content
    assert len(expect) > 8192
    cut = f"GET /v1/runs/{res.id}/artifacts/".encode()
    # no retry: the call fails, and neither the file nor a temp file is left
    proxy = CutOnce(base_url, cut, pass_bytes=4096)  # headers and the first few kB of the body
    try:
        with Client(proxy.url, retries=0) as tw, pytest.raises(ServiceUnreachable):
            tw.download(res, "trajectories", tmp_path / "t.nc")
    finally:
        proxy.close()
    assert proxy.cut.is_set() and list(tmp_path.iterdir()) == []
    # with a retry (a GET may be sent again): the whole file, and only it
    (tmp_path / "t.nc").write_bytes(b"old")  # an earlier version stays whole until the new one is complete
    proxy = CutOnce(base_url, cut, pass_bytes=4096)
    events: list[RetryEvent] = []
    try:
        with Client(proxy.url, backoff_s=0.05, on_retry=events.append) as tw:
            tw.download(res, "trajectories", tmp_path / "t.nc")
    finally:
        proxy.close()
    assert proxy.cut.is_set() and len(events) == 1 and events[0].method == "GET"
    assert (tmp_path / "t.nc").read_bytes() == expect and [p.name for p in tmp_path.iterdir()] == ["t.nc"]


def test_unreachable_service_raises_after_the_retries():
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    events: list[RetryEvent] = []
    with (Client(f"http://127.0.0.1:{port}", retries=2, backoff_s=0.01, on_retry=events.append) as tw,
          pytest.raises(ServiceUnreachable) as ei):
        tw.run(SMALL)
    assert len(events) == 2 and ei.value.status is None and "ConnectError" in ei.value.reason


# ---------------------------------------------------------------------------------------- notebook

def test_trade_study_notebook_runs(base_url, tmp_path, monkeypatch):
    """examples/trade_study.ipynb, executed with nbclient on a kernel of this venv's python."""
    import nbformat
    from ipykernel.kernelspec import write_kernel_spec
    from jupyter_client.kernelspec import KernelSpecManager
    from jupyter_client.manager import KernelManager
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "examples" / "trade_study.ipynb", as_version=4)
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")  # committed without outputs
    kernels = tmp_path / "kernels"
    write_kernel_spec(kernels / "python3")  # argv[0] = sys.executable: this venv, whatever is on PATH
    assert json.loads((kernels / "python3" / "kernel.json").read_text())["argv"][0] == sys.executable
    monkeypatch.setenv("TUMBLEWEED_URL", base_url)
    monkeypatch.delenv("TUMBLEWEED_API_KEY", raising=False)
    monkeypatch.setenv("TUMBLEWEED_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    km = KernelManager(kernel_name="python3", kernel_spec_manager=KernelSpecManager(kernel_dirs=[str(kernels)]))
    t0 = time.monotonic()
    NotebookClient(nb, km=km, timeout=300, resources={"metadata": {"path": str(tmp_path)}}).execute()
    took = time.monotonic() - t0
    nbformat.write(nb, tmp_path / "trade_study.executed.ipynb")  # for a look when it fails

    def cell(tag):
        return next(c for c in nb.cells if tag in c.get("metadata", {}).get("tags", []))

    counts = cell("study").outputs[-1]["data"]["text/plain"]
    assert counts == "(6, 6, 0)", counts  # 3 radii x 2 masses, all succeeded
    table = "".join(o.get("text", "") for o in cell("table").outputs if o["output_type"] == "stream")
    assert "6 rows" in table and len([ln for ln in table.splitlines() if ln.rstrip().endswith("succeeded")]) == 6
    assert (tmp_path / "out" / "table.csv").read_text().count("\n") == 7  # header + 6 rows
    assert any("image/png" in o.get("data", {}) for o in cell("plot").outputs)  # the plot was drawn
    assert "best: radius" in "".join(o.get("text", "") for o in cell("best").outputs)
    assert (tmp_path / "out" / "map.png").read_bytes()[:4] == b"\x89PNG"
    print(f"notebook executed in {took:.1f} s ({tmp_path / 'trade_study.executed.ipynb'})")


# ---------------------------------------------------------------------------------------- own stack: 429 / 503

@pytest.fixture(scope="module")
def own_stack_boot(tmp_path_factory):
    """redis-server on its own port + uvicorn + one worker; at most one active run per key.

    Started by the module's first test (base_url asks for it) and not waited for: its worker warms
    up while the other tests run, on this 2-core machine."""
    if shutil.which("redis-server") is None:
        yield None
        return
    tmp = tmp_path_factory.mktemp("client-own")
    srv = RedisServer(redis_port(), tmp / "redis", tmp / "redis.log")
    srv.start()
    tag = uuid.uuid4().hex[:8]
    settings = {"redis_url": srv.url, "key_prefix": f"twcl-{tag}", "queue": f"twcl-{tag}",
                "artifacts_dir": str(tmp / "artifacts"), "chunk_rovers": 4, "chunk_rover_sols": 0, "batch_rovers": 1,
                "soft_time_limit_s": 120, "hard_time_limit_s": 150, "aggregate_stale_s": 5,
                "lease_ttl_s": 5, "reaper_interval_s": 1, "dispatch_grace_s": 5, "worker_soft_shutdown_timeout_s": 1,
                "max_active_runs_per_key": 1, "retry_after_s": 1, "api_keys": "alice:k-alice"}
    worker = Worker(f"cl-{tag}", 1, service_env(**settings), tmp / "worker.log")
    try:
        with live_uvicorn(service_env(**settings, warm_environment="false"), tmp / "uvicorn.log") as base:
            yield {"url": base, "redis": srv, "settings": settings, "worker": worker}
    finally:
        worker.stop()
        srv.kill()


@pytest.fixture()
def own_stack(own_stack_boot):
    if own_stack_boot is None:
        pytest.skip("needs the redis-server binary on PATH")
    own_stack_boot["worker"].wait_warm()
    return own_stack_boot


def test_429_retry_after_is_honoured(own_stack):
    events: list[RetryEvent] = []
    with Client(own_stack["url"], api_key="k-alice", on_retry=events.append) as tw:
        first = tw.run(_seeded(), wait=False)
        t0 = time.monotonic()
        res = tw.run(_seeded())  # the key's one active run is taken: 429 until the first one ends
        waited = time.monotonic() - t0
    e = events[0]
    assert e.status == 429 and e.retry_after == 10 and e.delay_s >= 10  # 10 x retry_after_s
    assert waited >= e.retry_after  # never retried sooner than the server asked
    assert isinstance(res, RunResult) and res.id != first.id
    assert len({ev.idempotency_key for ev in events}) == 1  # one logical call, one key


def test_redis_stopped_and_restarted_one_run(own_stack):
    srv, settings = own_stack["redis"], own_stack["settings"]
    before = _runs_total(settings)
    events: list[RetryEvent] = []
    out: dict = {}
    tw = Client(own_stack["url"], api_key="k-alice", on_retry=events.append)

    def call():
        try:
            out["result"] = tw.run(_seeded(), timeout=120)
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            out["error"] = exc

    srv.shutdown()  # SHUTDOWN NOSAVE: the AOF carries the data across the restart
    thread = threading.Thread(target=call)
    thread.start()
    try:
        t0 = time.monotonic()
        while not any(e.status == 503 for e in events):  # the API answered 503 + Retry-After: Redis is down
            assert time.monotonic() - t0 < 30 and thread.is_alive(), (events, out)
            time.sleep(0.05)
    finally:
        srv.start()
    thread.join(timeout=150)
    tw.close()
    assert not thread.is_alive() and "error" not in out, out
    res = out["result"]
    assert isinstance(res, RunResult) and res.statistics.distance_km.n == 4
    e = next(e for e in events if e.status == 503)
    assert e.method == "POST" and e.path == "/v1/runs" and e.delay_s >= e.retry_after == 10
    assert _runs_total(settings) == before + 1  # exactly one run created
    keys = {ev.idempotency_key for ev in events if ev.path == "/v1/runs"}
    assert len(keys) == 1  # every retry of the POST carried the same key, bound to that one run
    r = redis.Redis.from_url(settings["redis_url"], decode_responses=True)
    try:
        assert json.loads(r.get(f"{settings['key_prefix']}:idem:alice:{keys.pop()}"))["id"] == res.id
    finally:
        r.close()
