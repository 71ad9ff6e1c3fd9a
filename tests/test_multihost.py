"""Four hosts, no shared disk: network namespaces joined by veth pairs on a bridge of the test's own.

- host A (.1): Redis with a password + the API (uvicorn)
- host B (.2): an S3-compatible endpoint (moto's server mode)
- hosts C and D (.3, .4): one worker each (`tumbleweed worker --redis ... --artifacts s3://...`),
  each in its own empty private temp dir (HOME, TMPDIR, numba cache, cwd): no path shared with A or B.
  D compiles for another CPU: the generic x86-64 (or other baseline) target (``NUMBA_CPU_NAME=generic``:
  2-wide vectors, no FMA, where C uses this machine's), so every identity check below also says
  that worker hosts with different vector units give the same numbers

The test process (root namespace, .254 on the bridge) talks to the API on A only. Addresses are in a
documentation range (RFC 5737 TEST-NET-2/3/1, whichever this machine does not route); everything is
torn down at the end. The test skips
only where network namespaces cannot be made (not root, no iproute2), and says so.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TAG = uuid.uuid4().hex[:6]
NS = {h: f"tw{TAG}{h}" for h in "abcd"}


def _free_doc_net() -> str:
    """A documentation range (RFC 5737) that no route of this machine uses (one machine here sits
    in 192.0.2.0/24 itself)."""
    routes = subprocess.run(["ip", "-4", "route"], capture_output=True, text=True).stdout if shutil.which("ip") else ""
    for net in ("198.51.100", "203.0.113", "192.0.2"):
        if f"{net}." not in routes:
            return net
    return "198.51.100"


NET = _free_doc_net()
IP = {"a": f"{NET}.1", "b": f"{NET}.2", "c": f"{NET}.3", "d": f"{NET}.4"}
BRIDGE = f"twbr{TAG}"
PASSWORD = uuid.uuid4().hex
BUCKET = "tumbleweed-test"
S3_URL = f"s3://{BUCKET}/artifacts"
AWS = {"AWS_ACCESS_KEY_ID": "testing", "AWS_SECRET_ACCESS_KEY": "testing", "AWS_REGION": "us-east-1",
       "AWS_ENDPOINT_URL": f"http://{IP['b']}:5000"}
REDIS_URL = f"redis://:{PASSWORD}@{IP['a']}:6379/0"
API = f"http://{IP['a']}:8000"
SETTINGS = {"chunk_rovers": 4, "chunk_rover_sols": 0, "batch_rovers": 1, "lease_ttl_s": 4, "reaper_interval_s": 1,
            "dispatch_grace_s": 5, "aggregate_stale_s": 5, "store_retry_s": 8, "warm_environment": "true",
            "soft_time_limit_s": 300, "hard_time_limit_s": 360, "key_prefix": f"twmh-{TAG}",
            "queue": f"twmh-{TAG}", "max_active_runs_per_key": 50}


def _sh(*cmd: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, check=check, capture_output=True, text=True)


def _netns_available() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "iproute2 (ip) is not installed"
    probe = f"twprobe{TAG}"
    r = _sh("ip", "netns", "add", probe, check=False)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    _sh("ip", "netns", "del", probe, check=False)
    return None


def _teardown_net() -> None:
    for h in "abcd":
        _sh("ip", "netns", "pids", NS[h], check=False)
        pids = _sh("ip", "netns", "pids", NS[h], check=False).stdout.split()
        for pid in pids:
            try:
                os.kill(int(pid), signal.SIGKILL)
            except (ProcessLookupError, ValueError):
                pass
        _sh("ip", "netns", "del", NS[h], check=False)
        _sh("ip", "link", "del", f"v{TAG}{h}", check=False)
    _sh("ip", "link", "del", BRIDGE, check=False)


def _setup_net() -> None:
    _sh("ip", "link", "add", BRIDGE, "type", "bridge")
    _sh("ip", "addr", "add", f"{NET}.254/24", "dev", BRIDGE)
    _sh("ip", "link", "set", BRIDGE, "up")
    for h in "abcd":
        _sh("ip", "netns", "add", NS[h])
        outer, inner = f"v{TAG}{h}", f"i{TAG}{h}"
        _sh("ip", "link", "add", outer, "type", "veth", "peer", "name", inner)
        _sh("ip", "link", "set", inner, "netns", NS[h])
        _sh("ip", "link", "set", outer, "master", BRIDGE)
        _sh("ip", "link", "set", outer, "up")
        _sh("ip", "netns", "exec", NS[h], "ip", "addr", "add", f"{IP[h]}/24", "dev", inner)
        _sh("ip", "netns", "exec", NS[h], "ip", "link", "set", inner, "up")
        _sh("ip", "netns", "exec", NS[h], "ip", "link", "set", "lo", "up")


def link(host: str, up: bool) -> None:
    """Cut (or restore) a host's only network link."""
    _sh("ip", "link", "set", f"v{TAG}{host}", "up" if up else "down")


class Host:
    """Processes started in one namespace, with a private temp dir as HOME/TMPDIR/cwd."""

    def __init__(self, name: str):
        self.name, self.dir = name, Path(tempfile.mkdtemp(prefix=f"tw-host-{name}-"))
        self.procs: list[tuple[subprocess.Popen, object, Path]] = []

    def env(self, **extra) -> dict[str, str]:
        env = {k: v for k, v in os.environ.items() if not k.startswith(("TUMBLEWEED_", "AWS_"))}
        env.update(HOME=str(self.dir), TMPDIR=str(self.dir), NUMBA_CACHE_DIR=str(self.dir / "numba"),
                   MPLCONFIGDIR=str(self.dir / "mpl"), PYTHONPATH=str(ROOT))
        env.update({f"TUMBLEWEED_{k.upper()}": str(v) for k, v in SETTINGS.items()})
        env.update(extra)
        return env

    def start(self, label: str, cmd: list[str], env: dict[str, str]) -> Path:
        log = self.dir / f"{label}.log"
        fh = open(log, "wb")
        p = subprocess.Popen(["ip", "netns", "exec", NS[self.name], *cmd], env=env, cwd=self.dir, stdout=fh,
                             stderr=subprocess.STDOUT, start_new_session=True)
        self.procs.append((p, fh, log))
        return log

    def stop(self) -> None:
        for p, fh, _ in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
            fh.close()
        shutil.rmtree(self.dir, ignore_errors=True)

    def logs(self) -> str:
        return "\n".join(f"--- {log.name}\n" + log.read_text(errors="replace")[-2500:] for _, _, log in self.procs)


def _wait(pred, timeout: float, what: str, hosts=()):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            if pred():
                return
        except Exception:  # noqa: BLE001 - not up yet
            pass
        time.sleep(0.2)
    pytest.fail(f"{what} not within {timeout} s\n" + "\n".join(h.logs() for h in hosts))


@pytest.fixture(scope="module")
def cluster():
    why = _netns_available()
    if why:
        pytest.skip(f"multi-host test needs network namespaces: {why}")
    import httpx
    import redis

    _teardown_net()
    _setup_net()
    hosts = {h: Host(h) for h in "abcd"}
    try:
        a, b, c, d = (hosts[h] for h in "abcd")
        a.start("redis", ["redis-server", "--bind", IP["a"], "--port", "6379", "--requirepass", PASSWORD,
                          "--save", "", "--appendonly", "no", "--dir", str(a.dir)], a.env())
        b.start("moto", [str(Path(sys.executable).parent / "moto_server"), "-H", IP["b"], "-p", "5000"], b.env())
        _wait(lambda: redis.Redis.from_url(REDIS_URL, socket_connect_timeout=1).ping(), 30, "redis on A", [a])
        # an open Redis is refused: the password is needed
        with pytest.raises(redis.AuthenticationError):
            redis.Redis(host=IP["a"], port=6379, socket_connect_timeout=2).ping()
        import boto3

        def bucket():
            boto3.client("s3", endpoint_url=AWS["AWS_ENDPOINT_URL"], aws_access_key_id="testing",
                         aws_secret_access_key="testing", region_name="us-east-1").create_bucket(Bucket=BUCKET)
            return True

        _wait(bucket, 60, "moto on B", [b])
        common = dict(TUMBLEWEED_REDIS_URL=REDIS_URL, TUMBLEWEED_ARTIFACTS_URL=S3_URL, **AWS)
        a.start("api", [sys.executable, "-m", "uvicorn", "service.main:app", "--host", IP["a"], "--port", "8000",
                        "--log-level", "warning"], a.env(**common, TUMBLEWEED_API_KEY="mh-key"))
        tw = str(Path(sys.executable).parent / "tumbleweed")
        for h, cpu in ((c, {}), (d, {"NUMBA_CPU_NAME": "generic"})):
            h.start("worker", [tw, "worker", "--redis", REDIS_URL, "--artifacts", S3_URL, "-c", "1",
                               "--name", f"w{h.name}@host{h.name}"], h.env(**AWS, **cpu))
        _wait(lambda: httpx.get(API + "/healthz", timeout=2).status_code == 200, 60, "API on A", [a])
        # an empty numba cache: each worker compiles the SIMD kernel (~2 min, both hosts at once on 2 cores)
        for h in (c, d):
            _wait(lambda h=h: " warm" in (h.dir / "worker.log").read_text(errors="replace")
                  and "ready." in (h.dir / "worker.log").read_text(errors="replace"), 480, f"worker on {h.name}", [h])
        yield hosts
    finally:
        for h in hosts.values():
            h.stop()
        _teardown_net()


@pytest.fixture(scope="module")
def api(cluster):
    import httpx

    with httpx.Client(base_url=API, headers={"X-API-Key": "mh-key"}, timeout=30) as c:
        yield c


def _wait_run(api, run_id: str, timeout: float = 180) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        s = api.get(f"/v1/runs/{run_id}").json()
        if s["status"] in ("succeeded", "failed", "canceled"):
            return s
        time.sleep(0.3)
    raise TimeoutError(s)


def _local_stats(body: dict) -> dict:
    from service.store import json_safe
    from sim_core.metrics import swarm_statistics
    from sim_core.montecarlo import simulate
    from sim_core.params import from_dict

    return json.loads(json.dumps(json_safe(swarm_statistics(simulate(from_dict(body))))))


def _submit(api, body) -> str:
    r = api.post("/v1/runs", json=body)
    assert r.status_code in (200, 201, 202), r.text
    return r.json()["id"]


def test_run_on_two_worker_hosts_is_the_one_process_run(cluster, api):
    body = {"mission": {"n_rovers": 16, "duration_sols": 2}, "seed": 21}
    run_id = _submit(api, body)
    s = _wait_run(api, run_id)
    assert s["status"] == "succeeded", s
    res = api.get(f"/v1/runs/{run_id}/result").json()
    assert res["statistics"] == _local_stats(body)  # four chunks on two hosts == one process, exactly
    assert set(res["provenance"]["workers"]) == {"wc@hostc", "wd@hostd"}, res["provenance"]["workers"]
    # products come from the object store through the API on A, ranges included
    nc = api.get(res["artifacts"]["trajectories"])
    assert nc.status_code == 200 and nc.content[:4] == b"\x89HDF"
    part = api.get(res["artifacts"]["trajectories"], headers={"Range": "bytes=100-1099"})
    assert part.status_code == 206 and part.content == nc.content[100:1100]
    assert part.headers["content-range"] == f"bytes 100-1099/{len(nc.content)}"
    png = api.get(res["artifacts"]["map"])
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    assert api.get(res["artifacts"]["map"], headers={"X-API-Key": "wrong"}).status_code == 401
    # nothing was written to disk on the API host or the worker hosts
    for h in "acd":
        assert not list(cluster[h].dir.rglob("*.npz")) and not list(cluster[h].dir.rglob("trajectories.nc")), h
    # the operator's view: per-host chunk counts and durations, from any API process
    text = api.get("/metrics").text
    assert 'tumbleweed_chunks_done_total{host="hostc"}' in text and 'tumbleweed_chunks_done_total{host="hostd"}' in text
    assert "tumbleweed_chunk_duration_seconds_count" in text and "tumbleweed_queue_length" in text


def test_batched_study_on_two_worker_hosts(cluster, api):
    from sim_core.studies import LocalSimulationModel

    base = {"mission": {"n_rovers": 3, "duration_sols": 1}, "seed": 1}
    spec = {"name": "mh", "base": base, "factors": [{"name": "rover.radius_m", "levels": [2.5, 4.0]},
                                                    {"name": "rover.mass_kg", "levels": [10, 20]}],
            "design": {"type": "full_factorial"}, "responses": ["statistics.distance_km.avg"], "seed": 3}
    r = api.post("/v1/studies", json=spec)
    assert r.status_code == 202, r.text
    t0 = time.monotonic()
    while (st := api.get(r.headers["location"]).json())["status"] not in ("succeeded", "failed", "canceled"):
        assert time.monotonic() - t0 < 180, st
        time.sleep(0.3)
    assert st["status"] == "succeeded", st
    res = api.get(f"/v1/studies/{st['id']}/result").json()
    for row in res["table"]:
        f = row["factors"]
        want = LocalSimulationModel().evaluate({**base, "rover": {"radius_m": f["rover.radius_m"],
                                                                  "mass_kg": f["rover.mass_kg"]}})["statistics"]
        assert row["responses"]["statistics.distance_km.avg"] == want["distance_km"]["avg"], row
    table = api.get(res["artifacts"]["table.csv"])
    assert table.status_code == 200 and table.text.count("\n") >= 5


# long enough that a store outage and a link cut fall inside the run (8 chunks of a few seconds each)
SLOW = {"mission": {"n_rovers": 32, "duration_sols": 120}, "numerics": {"dt_s": 1}}


def _metric(api, name: str) -> float:
    """Sum of a metric's samples in /metrics (0 when absent)."""
    total = 0.0
    for line in api.get("/metrics").text.splitlines():
        if line.startswith(name) and line[len(name):len(name) + 1] in (" ", "{"):
            total += float(line.rsplit(" ", 1)[1])
    return total


def test_store_outage_is_retried_and_nothing_is_lost(cluster, api):
    body = {**SLOW, "seed": 31}
    before = _metric(api, "tumbleweed_store_errors_total")
    run_id = _submit(api, body)
    _wait(lambda: api.get(f"/v1/runs/{run_id}").json()["status"] == "running", 60, "the run to start")
    # The store goes away while the chunks compute and comes back once a worker has met the outage
    # (each failed attempt is counted), after at least 2 s and well inside store_retry_s (8 s). A
    # fixed-length outage could fall between two writes whatever the chunks' length on this machine
    # (CI once saw no store operation at all during a 4-s one).
    link("b", False)
    t0 = time.monotonic()
    try:
        _wait(lambda: _metric(api, "tumbleweed_store_errors_total") > before, 60,
              "a worker to meet the store outage", [cluster["c"], cluster["d"]])
        time.sleep(max(0.0, 2.0 - (time.monotonic() - t0)))
    finally:
        link("b", True)
    s = _wait_run(api, run_id, 300)
    assert s["status"] == "succeeded", s  # the writes that met the outage were retried, not lost
    assert api.get(f"/v1/runs/{run_id}/result").json()["statistics"] == _local_stats(body)


def test_cut_worker_host_mid_chunk_the_run_finishes_on_the_other(cluster, api):
    body = {**SLOW, "seed": 41}
    run_id = _submit(api, body)

    before = _metric(api, "tumbleweed_chunks_redispatched_total")

    def c_is_computing():  # C's worker log: a chunk task received and not yet finished
        lines = [x for x in (cluster["c"].dir / "worker.log").read_text(errors="replace").splitlines()
                 if "tumbleweed.run_chunk[" in x]
        got = sum("received" in x for x in lines)
        fin = sum(" succeeded in " in x or " raised " in x for x in lines)
        return api.get(f"/v1/runs/{run_id}").json()["status"] == "running" and got > fin

    _wait(c_is_computing, 120, "a chunk on host C", [cluster["c"]])
    link("c", False)  # host C drops off the network mid-chunk and never comes back
    s = _wait_run(api, run_id, 300)
    assert s["status"] == "succeeded", s
    res = api.get(f"/v1/runs/{run_id}/result").json()
    assert res["statistics"] == _local_stats(body)
    assert _metric(api, "tumbleweed_chunks_redispatched_total") > before  # the reaper moved C's chunk


def test_store_down_for_good_fails_the_run_naming_the_store(cluster, api):
    body = {**SLOW, "mission": {**SLOW["mission"], "n_rovers": 8}, "seed": 51}
    run_id = _submit(api, body)
    _wait(lambda: api.get(f"/v1/runs/{run_id}").json()["status"] == "running", 60, "the run to start")
    link("b", False)  # longer than store_retry_s (8 s)
    try:
        s = _wait_run(api, run_id, 120)
    finally:
        link("b", True)
    assert s["status"] == "failed", s
    detail = s["error"]["detail"]
    assert S3_URL in detail and "unavailable" in detail, s["error"]
    assert "Traceback" not in detail
