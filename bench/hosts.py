"""Worker hosts and the object store: a 10 000-rover x 2-sol run on 1 and 2 workers, S3 vs local directory.

    python bench/hosts.py [--rovers 10000] [--sols 2] [--repeat 1]

Each "host" is a `tumbleweed worker` process (one pool process) with its own empty private
directory (HOME, TMPDIR, numba cache): no disk shared with the API or the store, as on separate
machines; Redis (with a password) and moto's S3 server run on loopback. Prints the wall time from
submission to success for: S3 store + 1 worker, S3 store + 2 workers, local directory + 2 workers,
the speed-up of 2 workers over 1, the store's overhead over the local directory, and the peak RSS
of the worker processes. On a 2-core machine two workers use both cores (the API, Redis and moto
share them). tests/test_multihost.py runs the same stack in network namespaces for correctness.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Proc:
    def __init__(self, cmd, env, cwd, log):
        self.fh = open(log, "wb")
        self.log = log
        self.p = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=self.fh, stderr=subprocess.STDOUT,
                                  start_new_session=True)

    def stop(self):
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGTERM)
            try:
                self.p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(self.p.pid, signal.SIGKILL)
                self.p.wait()
        self.fh.close()


def _wait(pred, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            if pred():
                return
        except Exception:  # noqa: BLE001
            pass
        time.sleep(0.2)
    raise SystemExit(f"bench/hosts.py: {what} not up within {timeout} s")


def _peak_rss_mb(pids) -> float:
    import psutil

    total = 0.0
    for pid in pids:
        try:
            p = psutil.Process(pid)
            for q in [p, *p.children(recursive=True)]:
                total = max(total, q.memory_info().rss / 2**20)
        except psutil.Error:
            pass
    return total


def _finish(api: str, run_id: str, pids) -> tuple[dict, float]:
    """(final status, peak worker RSS [MiB]) of a run, polled every 0.2 s."""
    import httpx

    peak = 0.0
    while True:
        s = httpx.get(f"{api}/v1/runs/{run_id}", timeout=30).json()
        peak = max(peak, _peak_rss_mb(pids))
        if s["status"] in ("succeeded", "failed", "canceled"):
            return s, peak
        time.sleep(0.2)


def one(store: str, n_workers: int, body: dict, tmp: Path, redis_url: str, aws: dict) -> tuple[float, float]:
    import httpx

    tag = uuid.uuid4().hex[:8]
    base = {k: v for k, v in os.environ.items() if not k.startswith(("TUMBLEWEED_", "AWS_"))}
    settings = {"TUMBLEWEED_REDIS_URL": redis_url, "TUMBLEWEED_KEY_PREFIX": f"twb-{tag}",
                "TUMBLEWEED_QUEUE": f"twb-{tag}", "PYTHONPATH": str(ROOT)}
    if store == "s3":
        settings |= {"TUMBLEWEED_ARTIFACTS_URL": f"s3://bench/{tag}", **aws}
    else:
        settings |= {"TUMBLEWEED_ARTIFACTS_URL": (tmp / f"local-{tag}").as_uri()}
    procs = []
    try:
        api_dir = Path(tempfile.mkdtemp(dir=tmp, prefix="api-"))
        port = _port()
        env = base | settings | {"HOME": str(api_dir), "TMPDIR": str(api_dir)}
        procs.append(Proc([sys.executable, "-m", "uvicorn", "service.main:app", "--host", "127.0.0.1", "--port",
                           str(port), "--log-level", "warning"], env, api_dir, api_dir / "api.log"))
        for i in range(n_workers):
            d = Path(tempfile.mkdtemp(dir=tmp, prefix=f"host{i}-"))
            # numba's cache stays beside the installed code (a host that ran before: first-run
            # compilation is not what this bench measures; bench/jit_cache.py does)
            env = base | settings | {"HOME": str(d), "TMPDIR": str(d), "MPLCONFIGDIR": str(d / "mpl")}
            procs.append(Proc([str(BIN / "tumbleweed"), "worker", "-c", "1", "--name", f"w{i}@host{i}"],
                              env, d, d / "worker.log"))
        api = f"http://127.0.0.1:{port}"
        _wait(lambda: httpx.get(api + "/healthz", timeout=2).status_code == 200, 60, "API")
        for p in procs[1:]:
            _wait(lambda p=p: " warm" in p.log.read_text(errors="replace"), 300, "worker")
        # a warm cluster, as in service: one tiny run first (the API's data checksum, each worker's
        # store and Redis connections); the workers warmed their environment and kernel at start
        _finish(api, httpx.post(api + "/v1/runs", json={"mission": {"n_rovers": 1, "duration_sols": 0.05}},
                                timeout=60).json()["id"], [])
        t0 = time.perf_counter()
        r = httpx.post(api + "/v1/runs", json=body, timeout=60)
        r.raise_for_status()
        run_id = r.json()["id"]
        s, peak = _finish(api, run_id, [p.p.pid for p in procs[1:]])
        wall = time.perf_counter() - t0
        if s["status"] != "succeeded":
            raise SystemExit(f"bench/hosts.py: run {s['status']}: {s.get('error')}")
        prov = httpx.get(f"{api}/v1/runs/{run_id}/result", timeout=30).json()["provenance"]
        chunks = [x for x in prov.get("chunk_wall_time_s") or [] if x is not None]
        fin = prov.get("finish") or {}
        ph = prov.get("chunk_phases_s") or {}

        def parts(d):
            return ", ".join(f"{k} {v:.1f}" for k, v in d.items())

        print(f"    {len(chunks)} chunks: {ph.get('total', float('nan')):.1f} s of chunk tasks summed "
              f"({parts({k: v for k, v in ph.items() if k != 'total'})}); longest kernel {max(chunks):.1f} s",
              flush=True)
        for half in ("summary", "maps"):
            f = fin.get(half, {})
            print(f"    aggregation {half}: {f.get('wall_time_s', float('nan')):.1f} s "
                  f"({parts(f.get('phases_s') or {})})", flush=True)
        return wall, peak
    finally:
        for p in procs:
            p.stop()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rovers", type=int, default=10_000)
    ap.add_argument("--sols", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=1)
    a = ap.parse_args()
    import boto3

    tmp = Path(tempfile.mkdtemp(prefix="tw-bench-hosts-"))
    pw = uuid.uuid4().hex
    rport, sport = _port(), _port()
    redis = Proc(["redis-server", "--bind", "127.0.0.1", "--port", str(rport), "--requirepass", pw, "--save", "",
                  "--appendonly", "no", "--dir", str(tmp)], dict(os.environ), tmp, tmp / "redis.log")
    moto = Proc([str(BIN / "moto_server"), "-H", "127.0.0.1", "-p", str(sport)], dict(os.environ), tmp, tmp / "moto.log")
    aws = {"AWS_ENDPOINT_URL": f"http://127.0.0.1:{sport}", "AWS_ACCESS_KEY_ID": "bench",
           "AWS_SECRET_ACCESS_KEY": "bench", "AWS_REGION": "us-east-1"}
    try:
        _wait(lambda: boto3.client("s3", endpoint_url=aws["AWS_ENDPOINT_URL"], aws_access_key_id="bench",
                                   aws_secret_access_key="bench", region_name="us-east-1").create_bucket(Bucket="bench"),
              60, "moto")
        redis_url = f"redis://:{pw}@127.0.0.1:{rport}/0"
        rows = []
        for rep in range(a.repeat):
            body = {"mission": {"n_rovers": a.rovers, "duration_sols": a.sols}, "seed": 100 + rep}
            for store, n in (("s3", 1), ("s3", 2), ("local", 2)):
                wall, peak = one(store, n, body, tmp, redis_url, aws)
                rows.append((rep, store, n, wall, peak))
                print(f"repeat {rep}: store {store:5s} workers {n}: {wall:6.1f} s wall, peak worker RSS {peak:.0f} MiB",
                      flush=True)
        for rep in range(a.repeat):
            w = {(s, n): wall for r, s, n, wall, _ in rows if r == rep}
            print(f"repeat {rep}: {a.rovers} rovers x {a.sols:g} sols: speed-up 2 vs 1 worker hosts (S3) "
                  f"x{w[('s3', 1)] / w[('s3', 2)]:.2f}; object store over local directory (2 workers) "
                  f"{100 * (w[('s3', 2)] / w[('local', 2)] - 1):+.1f} % of the wall time")
    finally:
        redis.stop()
        moto.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
