"""Optimisation throughput: evaluations per second through the service against in process, and the
wall time until the Pareto front first holds ``--front`` points.

    .venv/bin/python bench/optimize.py [--budget 100] [--workers 2] [--rovers N] [--sols N] [--front 20]
                                       [--objectives swarm|means] [--batch 4] [--reevaluate-max 0]
                                       [--seed 7] [--json FILE]

The problem: 3 factors (``rover.radius_m`` in [2, 4] m, ``rover.mass_kg`` in [10, 30] kg searched in
log space, ``rover.rolling_friction`` in [0.02, 0.1]), 2 objectives, TPE (``design.type: optimize``,
``algorithm: tpe``, ``batch`` candidates in flight, the same spec shape as
examples/studies/optimize_*.yaml), on the **default mission** (``mission`` left at the defaults of
``sim_core.params``: 100 rovers x 80 sols) unless ``--rovers`` / ``--sols``
(``mission.lifetime.mean_sols``) change it. No mission metrics are needed (``spec.needs_metrics`` is
false): an evaluation is the kernel and the swarm statistics.

The objectives trade off because a rover that rolls far also rolls fast: ``--objectives swarm``
(default) maximises the swarm's total distance ``statistics.total_distance_km`` (ground traversed)
and minimises the fastest rover's peak speed ``statistics.max_speed_ms.max`` (the impact load the
shell must be designed for); the result gives neither with an interval, so the front is the ordinary
Pareto front. ``--objectives means`` uses the swarm means ``statistics.distance_km.avg`` /
``statistics.max_speed_ms.avg``, which carry their Monte Carlo intervals, so the front is the
noise-aware one (dominated only beyond the 95 % intervals). That front stays small on this problem:
along the trade-off one interval width of mean distance (~320 km at 100 rovers) costs less than one
interval width of mean peak speed (~1.8 m/s), so near neighbours dominate each other beyond the
noise: 9 points after 60 evaluations at 100 rovers x 10 sols, where the same 60 points have 36 on
the ordinary front (measured 2026-12-21). ``--reevaluate-max`` is 0 by default: the budget is all
search evaluations, so the evaluations/s compare like with like (with re-evaluations, each front
point is run again, here as replicate missions with other seeds, on top of the budget, and the final
front is computed from those numbers; the time to ``--front`` points is always the search's).

Default budget, 100 evaluations: the 20-point front needs ~95 here (seed 7: first 20 points after 95
evaluations, in process and through the service alike, as the candidates are the same; after 60
evaluations the front had 17 points at most). On 2026-12-21 on this shared 2-core machine the
default command took 22 min while other jobs kept the load average at ~4.5 (6.4 s per evaluation
in process) and 5.8 min on a quieter spell (load average 1.3 at the start, 3.2 at the end; 1.7 s per
evaluation in process); ``--budget 60`` takes about 60 % of that.

1. **In process**: ``run_optimization(spec, LocalSimulationModel(...))``, what ``tumbleweed study
   --local`` runs (numba on every core), after one tiny warm-up case (kernel and environment loaded).
   Timed from the first ask to the result; each evaluation's tell time is recorded.
2. **Through the service**, for each ``--workers`` count: ``tumbleweed serve --workers N`` (uvicorn,
   Celery prefork pool with one numba thread per process; the Redis at TUMBLEWEED_REDIS_URL /
   127.0.0.1:6379 under a fresh key prefix and queue, as bench/service.py and bench/study.py), a
   tiny optimisation warms every pool process, then the study is POSTed to ``/v1/studies`` and its
   status polled until it succeeds. The evaluation records the service keeps in Redis
   (``P:study:{id}:cases``: factors, responses, ``sent_at`` / ``ended_at``) give each evaluation's
   finish time.

Printed for each: evaluations/s (search evaluations / wall), the wall time and the number of
evaluations until the front of the evaluations ended so far first had ``--front`` points (the front
recomputed after every completion by ``Optimizer.replay`` over the ended records, the optimiser's own
rule) or, when it never did, the largest front reached; the final reported front and hypervolume.
Then the identity check, a line of text, not an assert: the service's candidates and responses
against the in-process ones index by index. Candidates are a deterministic function of the records
the optimiser held when it asked (see ``sim_core.studies.optimize``): the first ``n_startup_trials``
(random sampling) never depend on them, later ones do, and the service asks as soon as a worker frees
a slot, so where its asks saw other records than the in-process loop's (which tells in index order)
its later candidates may legitimately differ from the in-process sequence. Hence a second
check: every service candidate is asked again from ``Optimizer.replay`` of the records that had
ended when the service asked it (``ended_at <= sent_at``), and must come out identical. Responses of
identical parameter sets must be bit-identical. Finally the peak RSS of this process and of its
children (the service processes, once torn down). Every process started is in its own process group
and is killed with it on exit, failure or Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_spec = importlib.util.spec_from_file_location("bench_service", Path(__file__).with_name("service.py"))
_bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_bench)
_call, _free_port, _wait_ready = _bench._call, _bench._free_port, _bench._wait_ready

ROOT = Path(__file__).resolve().parent.parent
#: the objective pairs: "swarm" (default) the swarm's total distance and its fastest rover's peak speed, numbers the
#: result gives without an interval (so the front is the ordinary Pareto front); "means" the swarm means, which
#: carry their Monte Carlo intervals (the noise-aware front)
OBJECTIVE_SETS = {
    "swarm": [{"path": "statistics.total_distance_km", "sense": "maximize"},
              {"path": "statistics.max_speed_ms.max", "sense": "minimize"}],
    "means": [{"path": "statistics.distance_km.avg", "sense": "maximize"},
              {"path": "statistics.max_speed_ms.avg", "sense": "minimize"}],
}


def study_spec(budget: int, rovers: int | None, sols: float | None, seed: int, batch: int, reevaluate_max: int,
               objectives: str = "swarm", name: str = "bench-optimize") -> dict:
    mission: dict = {}
    if rovers is not None:
        mission["n_rovers"] = rovers
    if sols is not None:
        mission["lifetime"] = {"mean_sols": sols}
    base: dict = {"seed": seed}
    if mission:
        base["mission"] = mission
    return {"name": name, "base": base,
            "factors": [{"name": "rover.radius_m", "range": [2.0, 4.0]},
                        {"name": "rover.mass_kg", "range": [10.0, 30.0], "scale": "log"},
                        {"name": "rover.rolling_friction", "range": [0.02, 0.1]}],
            "design": {"type": "optimize", "objectives": OBJECTIVE_SETS[objectives], "budget": {"cases": budget},
                       "algorithm": "tpe", "batch": batch, "reevaluate_max": reevaluate_max},
            "seed": seed}


def _mission_size(spec: dict) -> str:
    from sim_core.params import from_dict

    p = from_dict(spec["base"])
    sols = p.mission.duration_sols or p.mission.lifetime.mean_sols
    return f"{p.mission.n_rovers} rovers x {sols:g} sols ({p.mission.lifetime.model} lifetime)"


# ------------------------------------------------------------------------------------------ the front

def front_timeline(spec_dict: dict, records: list[dict]) -> list[int]:
    """Size of the reported front after each of ``records`` (search evaluations in the order they
    ended): ``Optimizer.replay`` over the records ended so far, the optimiser's own front rule."""
    from sim_core.studies import Optimizer, parse_spec

    spec = parse_spec(spec_dict)
    sizes = []
    for k in range(1, len(records) + 1):
        opt = Optimizer.replay(spec, records[:k])
        sizes.append(len(opt.result()["front"]))
    return sizes


def first_reaching(sizes: list[int], times: list[float], target: int) -> tuple[int, float] | None:
    """(evaluations, seconds) when the front first had ``target`` points; None if it never did."""
    for k, (n, t) in enumerate(zip(sizes, times)):
        if n >= target:
            return k + 1, t
    return None


def _record(i: int, factors: dict, responses: dict | None, stderr: dict | None, failed: bool, n_rovers) -> dict:
    return {"index": i, "factors": factors, "n_rovers": n_rovers, "reevaluation_of": None,
            "responses": responses, "stderr": stderr, "failed": failed}


# ------------------------------------------------------------------------------------------ in process

def in_process(spec_dict: dict) -> dict:
    """What ``tumbleweed study --local`` runs, timed; each tell's time from the start."""
    from sim_core.studies import LocalSimulationModel, case_parameters, parse_spec
    from sim_core.studies.optimize import run_optimization
    from sim_core.studies.runner import simulate_case

    spec = parse_spec(spec_dict)
    warm = case_parameters(spec, {}, 1)
    warm.setdefault("mission", {})["n_rovers"] = 4
    warm["mission"]["duration_sols"] = 0.05
    simulate_case(warm, metrics=False)  # compiled kernel and environment loaded once, like a warm worker
    told: list[float] = []
    t0 = time.perf_counter()
    res = run_optimization(spec, LocalSimulationModel(metrics=spec.needs_metrics), None,
                           progress=lambda i, n: told.append(time.perf_counter() - t0), plots=False)
    wall = time.perf_counter() - t0
    o = res["optimization"]
    search = [e for e in o["evaluations"] if e["reevaluation_of"] is None]
    # run_optimization tells the oldest candidate first: the k-th tell is evaluation k - 1
    recs = [_record(e["index"], e["factors"], e["responses"], e["stderr"], e["status"] != "succeeded", e["n_rovers"])
            for e in search]
    return {"wall_s": wall, "optimization": o, "records": recs, "times": told[:len(recs)]}


# ------------------------------------------------------------------------------------------ the service

class Stack:
    """``tumbleweed serve --workers N`` in its own process group, torn down with it."""

    def __init__(self, workers: int, data_dir: str):
        self.workers = workers
        self.port = _free_port()
        self.tag = f"benchopt{os.getpid()}w{workers}"
        self.base = f"http://127.0.0.1:{self.port}"
        env = dict(os.environ, TUMBLEWEED_KEY_PREFIX=self.tag, TUMBLEWEED_QUEUE=self.tag, TUMBLEWEED_NUMBA_THREADS="1")
        self.proc = subprocess.Popen([sys.executable, "-m", "sim_core.cli", "serve", "--workers", str(workers),
                                      "--port", str(self.port), "--data-dir", data_dir], env=env, cwd=ROOT,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, signal.SIGTERM)  # serve, uvicorn, the Celery main and its pool
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)  # whatever is left of the group
        except ProcessLookupError:
            pass
        self.proc.wait()
        try:
            r = _redis()
            for _ in range(2):  # twice: a write still in flight when the group was killed
                keys = list(r.scan_iter(f"*{self.tag}*", count=1000))  # the tag holds this pid: only ours
                if keys:
                    r.delete(*keys)
                time.sleep(0.5)
        except Exception:  # noqa: BLE001 - tidying only
            pass


def _redis():
    import redis

    return redis.Redis.from_url(os.environ.get("TUMBLEWEED_REDIS_URL", "redis://127.0.0.1:6379/0"),
                                decode_responses=True)


def _wait_study(base: str, sid: str, poll_s: float) -> dict:
    while True:
        st = _call("GET", f"{base}/v1/studies/{sid}")
        if st["status"] in ("succeeded", "failed", "canceled"):
            return st
        time.sleep(poll_s)


def through_service(workers: int, spec_dict: dict, poll_s: float) -> dict:
    with tempfile.TemporaryDirectory() as d:
        stack = Stack(workers, d)
        try:
            _wait_ready(stack.base)
            warm = json.loads(json.dumps(spec_dict))
            warm.update(name="warm-up", seed=spec_dict["seed"] + 1)
            warm["base"] = {"seed": spec_dict["seed"] + 1, "mission": {"n_rovers": 4, "duration_sols": 0.05}}
            warm["design"].update(budget={"cases": 2 * workers}, batch=2 * workers, reevaluate_max=0)
            st = _wait_study(stack.base, _call("POST", stack.base + "/v1/studies", warm)["id"], 0.2)
            if st["status"] != "succeeded":
                raise RuntimeError(f"warm-up study ended {st['status']}: {st.get('error')}")
            t_post = time.time()
            t = time.perf_counter()
            sid = _call("POST", stack.base + "/v1/studies", spec_dict)["id"]
            st = _wait_study(stack.base, sid, poll_s)
            wall = time.perf_counter() - t
            if st["status"] != "succeeded":
                raise RuntimeError(f"study ended {st['status']}: {st.get('error')}")
            res = _call("GET", f"{stack.base}/v1/studies/{sid}/result")
            cases = {int(k): json.loads(v) for k, v in _redis().hgetall(f"{stack.tag}:study:{sid}:cases").items()}
        finally:
            stack.close()
    o = res["optimization"]
    search = {i: c for i, c in cases.items() if c.get("reevaluation_of") is None}
    order = sorted(search, key=lambda i: (float(search[i].get("ended_at") or 0.0), i))
    recs = [_record(i, search[i].get("factors") or {}, search[i].get("responses"), search[i].get("stderr"),
                    search[i].get("status") != "succeeded", search[i].get("n_rovers")) for i in order]
    times = [float(search[i].get("ended_at") or t_post) - t_post for i in order]
    fin = st.get("finished_at")
    return {"wall_s": wall, "optimization": o, "records": recs, "times": times, "cases": search,
            "worker_case_s": sum(float(c.get("wall_s") or 0.0) for c in search.values()),
            "worker_kernel_s": sum(float(c.get("kernel_s") or 0.0) for c in search.values()),
            "deduplicated": sum(1 for c in search.values() if c.get("deduplicated")), "finished_at": fin}


# ------------------------------------------------------------------------------------------ identity

def identity(spec_dict: dict, local: dict, svc: dict) -> list[str]:
    """The identity lines: candidates and responses index by index; the service's candidates asked
    again from the records each one's ask saw."""
    from sim_core.studies import Optimizer, parse_spec

    spec = parse_spec(spec_dict)
    mine = {r["index"]: r for r in local["records"]}
    theirs = {r["index"]: r for r in svc["records"]}
    n = min(len(mine), len(theirs))
    same_prefix = 0
    while same_prefix < n and mine[same_prefix]["factors"] == theirs[same_prefix]["factors"]:
        same_prefix += 1
    same_anywhere = sum(1 for i in range(n) if mine[i]["factors"] == theirs[i]["factors"])
    by_factors = {json.dumps(r["factors"], sort_keys=True): r for r in local["records"]}
    compared = differ = 0
    for r in svc["records"]:
        m = by_factors.get(json.dumps(r["factors"], sort_keys=True))
        if m is not None:
            compared += 1
            differ += (m["responses"] != r["responses"]) or (m["stderr"] != r["stderr"])
    cases = svc["cases"]
    batch = int(spec_dict["design"]["batch"])
    budget = int(spec_dict["design"]["budget"]["cases"])
    startup = max(10, min(20, budget // 10))  # TPE's random start-up candidates (Optimizer._make_sampler)
    ended = {i: float(c.get("ended_at") or 0.0) for i, c in cases.items()}
    # each service candidate asked again from the records that had ended when the service asked it
    reproduced, racy, first_other_view = 0, 0, None
    for i in sorted(cases):
        sent = float(cases[i].get("sent_at") or 0.0)

        def ask(told: set) -> dict:
            hist = [dict(theirs[j]) if j in told else _record(j, theirs[j]["factors"], None, None, False,
                                                               theirs[j]["n_rovers"]) for j in range(i)]
            return Optimizer.replay(spec, hist).ask(1)[0].factors

        told = {j for j in range(i) if ended[j] <= sent}
        seen = None
        if ask(told) == theirs[i]["factors"]:
            seen = told
        else:
            # an evaluation stored just before the ask's sent_at may not have been read by that ask: try the
            # views of the records ended before each moment of the last 2 s
            for cut in sorted((ended[j] for j in told if sent - ended[j] < 2.0), reverse=True):
                view = {j for j in told if ended[j] < cut}
                if ask(view) == theirs[i]["factors"]:
                    seen, racy = view, racy + 1
                    break
        if seen is None:
            continue
        reproduced += 1
        local_view = set(range(i - batch + 1)) if i >= batch else set()  # run_optimization: oldest told first
        if first_other_view is None and i >= startup and seen != local_view:
            first_other_view = (i, sorted(seen - local_view), sorted(local_view - seen))
    lines = [f"identity, candidates: the first {same_prefix} of {n} service candidates equal the in-process ones "
             f"index by index ({same_anywhere} of {n} at the same index in all)"
             + (f"; every TPE ask after the {startup} random start-up candidates saw the same ended records as in "
                f"process" if first_other_view is None else
                f"; the first TPE ask after the {startup} random start-up candidates that saw other records "
                f"than in process: candidate {first_other_view[0]}, asked with evaluation(s) {first_other_view[1]} "
                f"ended that were still running in process (and {first_other_view[2]} the other way round): the "
                f"service asks as soon as a worker frees a slot, the in-process loop after each evaluation in "
                f"index order, so from there on candidates may differ, as designed"),
             f"identity, responses: {compared} service evaluations have parameters the in-process run also "
             f"evaluated; responses and stderr {'bit-identical for all' if not differ else f'DIFFERENT for {differ}'}",
             f"identity, replay: {reproduced} of {len(cases)} service candidates reproduced exactly by "
             f"Optimizer.replay of the records ended when each was asked"
             + (f" ({racy} of them from the records ended a moment (< 2 s) before the ask was stored)" if racy else "")
             + ("" if reproduced == len(cases) else " -- MISMATCH")]
    return lines


# ------------------------------------------------------------------------------------------ printing

def report(label: str, run: dict, budget: int, target: int) -> dict:
    o = run["optimization"]
    n = len(run["records"])
    sizes = front_timeline(run["spec"], run["records"])
    hit = first_reaching(sizes, run["times"], target)
    conv = [c for c in o.get("convergence") or [] if c.get("hypervolume") is not None]
    rate = n / run["wall_s"]
    print(f"{label}: {n} evaluations in {run['wall_s']:.1f} s = {rate:.3f} evaluations/s "
          f"({run['wall_s'] / n:.2f} s per evaluation)")
    if hit:
        print(f"    front of >= {target} points first after {hit[0]} evaluations, {hit[1]:.1f} s "
              f"(front sizes after 10/20/.../{n}: {'/'.join(str(sizes[k - 1]) for k in range(10, n + 1, 10))})")
    else:
        print(f"    front NEVER reached {target} points within the budget of {budget}: largest front "
              f"{max(sizes) if sizes else 0} points (after {sizes.index(max(sizes)) + 1 if sizes else 0} evaluations)")
    print(f"    final reported front: {len(o['front'])} points, hypervolume "
          f"{conv[-1]['hypervolume'] if conv else float('nan'):.4g} (reference {o.get('reference_point')}); "
          f"{o['budget']['reevaluations']} re-evaluations")
    return {"evaluations": n, "wall_s": run["wall_s"], "evaluations_per_s": rate,
            "front_target": target, "front_reached": None if not hit else {"evaluations": hit[0], "wall_s": hit[1]},
            "max_front": max(sizes) if sizes else 0, "final_front": len(o["front"]), "front_sizes": sizes,
            "records": run["records"], "times_s": run["times"], "cases": run.get("cases")}


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", type=int, default=100, help="search evaluations (design.budget.cases)")
    ap.add_argument("--workers", default="2", help="worker process counts to measure, comma-separated (e.g. 1,2)")
    ap.add_argument("--rovers", type=int, default=None, help="mission.n_rovers (default: the parameter default)")
    ap.add_argument("--sols", type=float, default=None,
                    help="mission.lifetime.mean_sols (default: the parameter default)")
    ap.add_argument("--front", type=int, default=20, help="front size whose wall time is reported")
    ap.add_argument("--batch", type=int, default=4, help="design.batch: candidates in flight")
    ap.add_argument("--reevaluate-max", type=int, default=0, help="design.reevaluate_max (front re-evaluations)")
    ap.add_argument("--objectives", choices=sorted(OBJECTIVE_SETS), default="swarm",
                    help="swarm: total distance / fastest rover's peak speed (no intervals); means: the swarm means "
                         "(with Monte Carlo intervals: the noise-aware front)")
    ap.add_argument("--seed", type=int, default=7, help="study and simulation seed (the same for both runs)")
    ap.add_argument("--poll", type=float, default=0.5, help="status poll interval [s]")
    ap.add_argument("--skip-local", action="store_true", help="service only (no identity check)")
    ap.add_argument("--json", default=None, help="write the numbers to this file")
    args = ap.parse_args()
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))  # run the finally blocks (tear-down) on SIGTERM too
    signal.signal(signal.SIGINT, signal.default_int_handler)  # Ctrl-C also where the shell started us ignoring it

    import numba

    spec = study_spec(args.budget, args.rovers, args.sols, args.seed, args.batch, args.reevaluate_max,
                      args.objectives)
    objectives = OBJECTIVE_SETS[args.objectives]
    print(f"optimisation: 3 factors (rover.radius_m, rover.mass_kg [log], rover.rolling_friction), objectives "
          f"max {objectives[0]['path']} / min {objectives[1]['path']}, TPE, batch {args.batch}, budget "
          f"{args.budget} evaluations, reevaluate_max {args.reevaluate_max}, seed {args.seed}; mission "
          f"{_mission_size(spec)}; {os.cpu_count()} CPUs; {_load()} at the start")
    out: dict = {"budget": args.budget, "mission": _mission_size(spec), "load_start": os.getloadavg()}
    local = None
    if not args.skip_local:
        local = in_process(spec)
        local["spec"] = spec
        out["in_process"] = report(f"in process ({numba.get_num_threads()} numba threads)", local, args.budget,
                                   args.front)
    for w in (int(x) for x in args.workers.split(",") if x.strip() and int(x) > 0):
        svc = through_service(w, spec, args.poll)
        svc["spec"] = spec
        r = report(f"service, {w} worker process(es), POST -> succeeded", svc, args.budget, args.front)
        outside = svc["wall_s"] * w - svc["worker_case_s"]
        print(f"    inside the workers: kernel {svc['worker_kernel_s']:.1f} s, whole evaluations "
              f"{svc['worker_case_s']:.1f} s summed; wall x workers - evaluation time = {outside:.1f} s outside "
              f"the evaluations ({outside / max(1, len(svc['records'])):.2f} s per evaluation); "
              f"{svc['deduplicated']} answered by an identical earlier candidate")
        if local is not None:
            print(f"    service / in process: {r['evaluations_per_s'] / out['in_process']['evaluations_per_s']:.2f} x "
                  f"the in-process evaluations/s")
            lines = identity(spec, local, svc)
            for line in lines:
                print("    " + line)
            r["identity"] = lines
        out[f"service_{w}"] = r
        print(f"    ({_load()} after this run)")
    me = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    kids = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    print(f"peak RSS: this process {me:.0f} MiB, largest child process (service, once torn down) {kids:.0f} MiB")
    print(f"{_load()} at the end")
    out.update(peak_rss_mib=me, peak_child_rss_mib=kids, load_end=os.getloadavg())
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:
        print("interrupted: every started process group was killed", file=sys.stderr)
        sys.exit(130)
