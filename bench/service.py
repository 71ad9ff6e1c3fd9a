"""Throughput through the service: POST /v1/runs -> result, with 1 and 2 worker processes.

    .venv/bin/python bench/service.py [--rovers 10000] [--sols 2] [--workers 1,2]

For each worker count it starts `tumbleweed serve --workers N` (real uvicorn, real Celery
prefork pool, the Redis at TUMBLEWEED_REDIS_URL / 127.0.0.1:6379 under a fresh key prefix and
queue), posts one run, polls until it succeeds and prints wall time, rover-steps/s and the
speed-up over one worker, and the difference to the in-process kernel time of the same run
on all cores (the issue's "result in <= 2 s more than the kernel alone"). Mission metrics are switched off so the kernel dominates (they run once, in
the aggregation step); `--metrics` keeps them on.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _call(method, url, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read() or b"null")


def _wait_ready(base: str, timeout: float = 120.0) -> None:
    t = time.time()
    while time.time() - t < timeout:
        try:
            urllib.request.urlopen(base + "/readyz", timeout=2)
            return
        except Exception:  # noqa: BLE001 - not up yet
            time.sleep(0.5)
    raise RuntimeError("service did not become ready")


def run_service(workers: int, params: dict) -> tuple[float, dict]:
    port = _free_port()
    tag = f"bench{os.getpid()}w{workers}"
    env = dict(os.environ, TUMBLEWEED_KEY_PREFIX=tag, TUMBLEWEED_QUEUE=tag, TUMBLEWEED_NUMBA_THREADS="1")
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.Popen([sys.executable, "-m", "sim_core.cli", "serve", "--workers", str(workers),
                                 "--port", str(port), "--data-dir", d], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        base = f"http://127.0.0.1:{port}"
        try:
            _wait_ready(base)
            # warm-up: every pool process loads the compiled kernel and the environment
            warm = dict(params, seed=999_999, mission=dict(params["mission"], n_rovers=4 * workers, duration_sols=0.05))
            rid = _call("POST", base + "/v1/runs", warm)["id"]
            while _call("GET", f"{base}/v1/runs/{rid}")["status"] not in ("succeeded", "failed"):
                time.sleep(0.2)
            t = time.perf_counter()
            rid = _call("POST", base + "/v1/runs", params)["id"]
            while True:
                st = _call("GET", f"{base}/v1/runs/{rid}")
                if st["status"] in ("succeeded", "failed", "canceled"):
                    break
                time.sleep(0.1)
            wall = time.perf_counter() - t
            if st["status"] != "succeeded":
                raise RuntimeError(f"run ended {st['status']}: {st.get('error')}")
            return wall, _call("GET", f"{base}/v1/runs/{rid}/result")
        finally:
            proc.terminate()
            proc.wait(timeout=60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rovers", type=int, default=10000)
    ap.add_argument("--sols", type=float, default=2.0)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--metrics", action="store_true", help="keep the default mission metrics on (computed once, "
                    "in the aggregation step); the in-process figure then includes them too")
    args = ap.parse_args()
    params = {"mission": {"n_rovers": args.rovers, "lifetime": {"mean_sols": args.sols}},
              "metrics": {"enabled": bool(args.metrics)}, "seed": int(time.time())}

    import numba

    from sim_core import from_dict
    from sim_core.montecarlo import simulate

    p = from_dict(params)
    simulate(p)  # compile / load the cached kernel
    r = simulate(p)
    kernel_s = r.wall_time_s
    print(f"in-process kernel, {numba.get_num_threads()} threads: {r.rover_steps:.3e} rover-steps in {kernel_s:.2f} s "
          f"({r.rover_steps / kernel_s / 1e6:.2f} M/s)")
    if args.metrics:
        from sim_core.environment.build import build_environment
        from sim_core.metrics.mission import mission_metrics

        t = time.perf_counter()
        mission_metrics(r, build_environment(p.environment)[1])
        print(f"in-process mission metrics: {time.perf_counter() - t:.2f} s")
    base = None
    for w in (int(x) for x in args.workers.split(",")):
        wall, res = run_service(w, params)
        steps = res["statistics"]["rover_steps"]
        rate = steps / wall
        base = base or rate
        print(f"service, {w} worker process(es): POST -> succeeded {wall:6.2f} s, {rate / 1e6:6.2f} M rover-steps/s, "
              f"speed-up {rate / base:4.2f}x, {wall - kernel_s:+.2f} s over the in-process kernel "
              f"(target <= +2 s: {'met' if wall - kernel_s <= 2.0 else 'NOT met'})")
        prov = res.get("provenance", {})
        print(f"    chunk tasks: {len(prov.get('chunks', []))}, sum of chunk wall times "
              f"{sum(prov.get('chunk_wall_time_s') or [0]):.2f} s (kernel only); aggregation halves "
              f"{json.dumps({k: round(v.get('wall_time_s', 0), 2) for k, v in prov.get('finish', {}).items()})} s; "
              f"metrics CPU per family [s]: {json.dumps({k: round(v, 2) for k, v in (res.get('metrics') or {}).get('timing_s', {}).items()})}")


if __name__ == "__main__":
    main()
