"""Throughput through the service: POST /v1/runs -> result, with 1 and 2 worker processes.

    .venv/bin/python bench/service.py [--rovers 10000] [--sols 2] [--workers 1,2] [--metrics] [--repeat 3]

For each worker count it starts `tumbleweed serve --workers N` (real uvicorn, real Celery
prefork pool, the Redis at TUMBLEWEED_REDIS_URL / 127.0.0.1:6379 under a fresh key prefix and
queue), posts `--repeat` runs one after the other (new seeds: no cache hits), polls each until it
succeeds and prints the wall times, rover-steps/s, the speed-up over one worker and the
difference to the in-process kernel time of the same run on all cores (the issue's "result in
<= 2 s more than the kernel alone"), plus where the service's time went. Mission metrics are
off by default so the kernel dominates; `--metrics` keeps the default ones on (per-rover families
computed in the chunk tasks, the network and the figures in the two aggregation halves).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import socket
import statistics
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


def run_service(workers: int, params: dict, repeat: int = 1) -> list[tuple[float, dict]]:
    """Start the stack with ``workers`` pool processes, post ``repeat`` runs one after the other
    (seeds params["seed"] + k: no cache hits) and return [(POST -> succeeded wall [s], result)]."""
    return run_many(workers, [params], repeat)[0]


def run_many(workers: int, params_list: list[dict], repeat: int = 1) -> list[list[tuple[float, dict]]]:
    """:func:`run_service` for several parameter sets on one started stack."""
    port = _free_port()
    tag = f"bench{os.getpid()}w{workers}"
    env = dict(os.environ, TUMBLEWEED_KEY_PREFIX=tag, TUMBLEWEED_QUEUE=tag, TUMBLEWEED_NUMBA_THREADS="1")
    out = []
    with tempfile.TemporaryDirectory() as d:
        proc = subprocess.Popen([sys.executable, "-m", "sim_core.cli", "serve", "--workers", str(workers),
                                 "--port", str(port), "--data-dir", d], env=env,
                                cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        base = f"http://127.0.0.1:{port}"
        try:
            _wait_ready(base)
            # warm-up: every pool process loads the compiled kernel and the environment
            first = params_list[0]
            warm = dict(first, seed=999_999, mission=dict(first["mission"], n_rovers=4 * workers, duration_sols=0.05))
            _wait_done(base, _call("POST", base + "/v1/runs", warm)["id"])
            for params in params_list:
                runs = []
                for k in range(repeat):
                    t = time.perf_counter()
                    rid = _call("POST", base + "/v1/runs", dict(params, seed=params["seed"] + k))["id"]
                    st = _wait_done(base, rid)
                    wall = time.perf_counter() - t
                    if st["status"] != "succeeded":
                        raise RuntimeError(f"run ended {st['status']}: {st.get('error')}")
                    runs.append((wall, _call("GET", f"{base}/v1/runs/{rid}/result")))
                out.append(runs)
            return out
        finally:
            proc.terminate()
            proc.wait(timeout=60)


def _wait_done(base: str, rid: str) -> dict:
    while True:  # long poll: the service answers as soon as the run ends
        st = _call("GET", f"{base}/v1/runs/{rid}?wait_s=20")
        if st["status"] in ("succeeded", "failed", "canceled"):
            return st


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rovers", type=int, default=10000)
    ap.add_argument("--sols", type=float, default=2.0)
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--metrics", action="store_true", help="keep the default mission metrics on (computed once, "
                    "in the aggregation step); the in-process figure then includes them too")
    ap.add_argument("--repeat", type=int, default=1, help="runs per worker count (and in-process kernel runs)")
    args = ap.parse_args()
    params = {"mission": {"n_rovers": args.rovers, "lifetime": {"mean_sols": args.sols}},
              "metrics": {"enabled": bool(args.metrics)}, "seed": int(time.time())}

    import numba

    from sim_core import from_dict
    from sim_core.montecarlo import simulate

    simulate(from_dict(params))  # compile / load the cached kernel
    kernel = []
    for k in range(args.repeat):
        r = simulate(from_dict(dict(params, seed=params["seed"] + k)))
        kernel.append(r.wall_time_s)
    kernel_s = statistics.median(kernel)
    print(f"in-process kernel, {numba.get_num_threads()} threads: {r.rover_steps:.3e} rover-steps, wall "
          f"{_fmt(kernel)} s, median {kernel_s:.2f} s ({r.rover_steps / kernel_s / 1e6:.2f} M/s)")
    if args.metrics:
        from sim_core.environment.build import build_environment
        from sim_core.metrics.mission import mission_metrics

        climate = build_environment(r.params.environment)[1]
        mission_metrics(r, climate)  # imports and compiled code loaded once
        t = time.perf_counter()
        mission_metrics(r, climate)
        print(f"in-process mission metrics (warm): {time.perf_counter() - t:.2f} s")
    base = None
    for w in (int(x) for x in args.workers.split(",")):
        runs = run_service(w, params, args.repeat)
        walls = [wall for wall, _ in runs]
        wall = statistics.median(walls)
        rate = runs[0][1]["statistics"]["rover_steps"] / wall
        base = base or rate
        print(f"service, {w} worker process(es): POST -> succeeded {_fmt(walls)} s, median {wall:.2f} s, "
              f"{rate / 1e6:.2f} M rover-steps/s, speed-up {rate / base:4.2f}x; median {wall - kernel_s:+.2f} s over "
              f"the in-process kernel on {numba.get_num_threads()} threads"
              + (f" (target <= +2 s: {'met' if wall - kernel_s <= 2.0 else 'NOT met'})"
                 if w >= numba.get_num_threads() else ""))
        for _, res in runs:
            prov = res.get("provenance", {})
            t0 = datetime.datetime.fromisoformat(res["created_at"]).timestamp()
            done = [x for x in prov.get("chunks_finished_at") or [] if x]
            fin = prov.get("finish", {})
            if done and fin:
                print(f"    timeline from POST [s]: last chunk done {max(done) - t0:.2f}; "
                      + "; ".join(f"{k} {v['started_at'] - t0:.2f}-{v['started_at'] + v['wall_time_s'] - t0:.2f}"
                                  for k, v in fin.items() if "started_at" in v))
            print(f"    {len(prov.get('chunks', []))} chunk tasks, kernel time summed over chunks "
                  f"{sum(prov.get('chunk_wall_time_s') or [0]):.2f} s; aggregation halves [s] "
                  f"{json.dumps({k: round(v.get('wall_time_s', 0), 2) for k, v in prov.get('finish', {}).items()})}; "
                  f"metrics CPU per family [s] "
                  f"{json.dumps({k: round(v, 2) for k, v in (res.get('metrics') or {}).get('timing_s', {}).items()})}")


def _fmt(xs) -> str:
    return "/".join(f"{x:.2f}" for x in xs)


if __name__ == "__main__":
    main()
