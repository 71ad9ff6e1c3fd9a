"""Optimisation studies on the service (issue 23, points 3 and 4): candidates run as batched cases on
the real Celery worker processes of conftest, asynchronously (ask/tell, up to ``batch`` in flight),
with the optimiser's whole state in the study's Redis records; an API SIGKILL and a pool-process
SIGKILL mid-study change nothing (the workers carry on, the lost case reruns, a restarted API reports
the same study to the same budget); results, downloads,
the run cache for identical candidates, cancel and admission by cost."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import time

import httpx
import pytest
import redis

from conftest import live_uvicorn, service_env

pytestmark = pytest.mark.timeout(300)

SEED = 5
BUDGET = 12
SPEC = {"name": "radius-mass-opt",
        "base": {"mission": {"n_rovers": 12, "duration_sols": 20}, "metrics": {"enabled": False}, "seed": SEED},
        "factors": [{"name": "rover.radius_m", "range": [1.5, 4.5]}, {"name": "rover.mass_kg", "range": [8, 30]}],
        "design": {"type": "optimize",
                   "objectives": [{"path": "statistics.distance_km.avg", "sense": "maximize"},
                                  {"path": "statistics.max_speed_ms.avg", "sense": "minimize"}],
                   "constraints": ["statistics.moving_fraction.avg >= 0.2"],
                   "budget": {"cases": BUDGET}, "batch": 2, "reevaluate_max": 2, "reevaluate_rovers": 24},
        "seed": 11}
PNG = b"\x89PNG\r\n\x1a\n"


def _store(worker_settings):
    from service.studies import StudyStore

    r = redis.Redis.from_url(worker_settings["redis_url"], decode_responses=True)
    return StudyStore(r, worker_settings["key_prefix"], 3600)


def _ended(ss, sid) -> int:
    return sum(1 for c in ss.cases(sid).values() if c["status"] in ("succeeded", "failed"))


def _until(cond, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _uvicorn_pid(base: str) -> int:
    import psutil

    port = base.rsplit(":", 1)[1]
    kids = [p for p in psutil.Process(os.getpid()).children() if "uvicorn" in " ".join(p.cmdline())
            and port in p.cmdline()]
    assert len(kids) == 1, kids
    return kids[0].pid


def _wait_done(base, sid, timeout=150):
    def done():
        s = httpx.get(f"{base}/v1/studies/{sid}", timeout=10).json()
        return s if s["status"] in ("succeeded", "failed", "canceled") else None
    return _until(done, timeout, f"study {sid} to end")


def _kill_inside_a_case(ss, sid, workers, timeout=60) -> tuple[int, int]:
    """SIGKILL a pool process while it runs a case; (case, pid). A case takes ~0.1 s here, so a
    kill can land just after its case ended (the pid then stays on a succeeded case): only a kill
    after which the case is still submitted to the dead process counts; otherwise try again."""
    import psutil

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert ss.status(sid) == "running", "the study ended before a kill landed inside a running case"
        pool = {p for w in workers for p in w.children()}
        cand = next(((i, c["pid"]) for i, c in ss.cases(sid).items()
                     if c["status"] == "submitted" and c.get("pid") in pool), None)
        if cand is None:
            time.sleep(0.005)
            continue
        os.kill(cand[1], signal.SIGKILL)
        try:  # dead: gone, or a zombie until its worker reaps it
            proc = psutil.Process(cand[1])
            _until(lambda: not proc.is_running() or proc.status() == psutil.STATUS_ZOMBIE, 10, "the kill")
        except psutil.NoSuchProcess:
            pass
        c = ss.cases(sid)[cand[0]]
        if c["status"] == "submitted" and c.get("pid") == cand[1]:
            return cand
    raise AssertionError(f"no pool-process kill landed inside a running case in {timeout} s")


def test_optimisation_on_workers_survives_an_api_sigkill(worker_settings, workers, tmp_path, capsys):
    from sim_core.studies import LocalSimulationModel, parse_spec
    from sim_core.studies.optimize import Optimizer

    from service.studies import _history

    ss = _store(worker_settings)
    env = service_env(**worker_settings, warm_environment="false")
    t0 = time.monotonic()
    with live_uvicorn(env, tmp_path / "api-1.log") as base:
        r = httpx.post(base + "/v1/studies", json=SPEC, timeout=30)
        assert r.status_code == 202, r.text
        sid = r.json()["id"]
        assert r.json()["progress"]["cases_total"] == BUDGET + 2  # search budget + re-evaluations at most
        assert r.json()["design"]["type"] == "optimize"
        _until(lambda: _ended(ss, sid) >= 2, 60, "two evaluations")
        pid = _uvicorn_pid(base)
        os.kill(pid, signal.SIGKILL)
        with pytest.raises(httpx.HTTPError):
            httpx.get(base + "/healthz", timeout=2)
        at_kill = _ended(ss, sid)
        assert ss.status(sid) == "running" and at_kill < BUDGET, (ss.status(sid), at_kill)
        # no API at all: the workers tell the finished cases and ask the next ones themselves
        _until(lambda: _ended(ss, sid) >= at_kill + 2, 60, "evaluations while the API is down")
        # and a worker pool process killed in the middle of a case: its task is redelivered, the case reruns
        victim = _kill_inside_a_case(ss, sid, workers)
    print(f"API killed after {at_kill} evaluations, pool process {victim[1]} killed in case {victim[0]}, "
          f"{time.monotonic() - t0:.1f} s")
    with live_uvicorn(env, tmp_path / "api-2.log") as base:
        done = _wait_done(base, sid)
        assert done["status"] == "succeeded", done
        print(f"succeeded after {time.monotonic() - t0:.1f} s")
        res = httpx.get(f"{base}/v1/studies/{sid}/result", timeout=30).json()
        o = res["optimization"]
        cases = dict(sorted(ss.cases(sid).items()))
        n = len(cases)
        # the same budget as without the kill: 12 search evaluations, then the front's re-evaluations
        assert sorted(cases) == list(range(n))
        search = [i for i, c in cases.items() if c["reevaluation_of"] is None]
        reev = [i for i, c in cases.items() if c["reevaluation_of"] is not None]
        assert search == list(range(BUDGET)) and 1 <= len(reev) <= 2, (search, reev)
        assert max(search) < min(reev)  # re-evaluation begins once every search evaluation is in
        assert all(cases[i]["n_rovers"] == 24 and cases[i]["params"]["mission"]["n_rovers"] == 24 for i in reev), \
            json.dumps([cases[i] for i in reev])
        assert all(cases[i]["n_rovers"] == 12 for i in search)
        # asynchronous ask/tell: never more than batch (2) in flight, and a candidate is asked as soon
        # as one ends while the other still runs (no lock-step generations)
        spans = [(c["sent_at"], c["ended_at"]) for c in cases.values()]
        t00 = spans[0][0]
        print("asked / ended [s]:", [(i, round(a - t00, 2), round(b - t00, 2)) for i, (a, b) in enumerate(spans)])
        assert max(sum(1 for a, b in spans if a <= t < b) for t, _ in spans) <= 2
        overlapping = sum(1 for j, (a, _) in enumerate(spans) if any(s0 < a < s1 for k, (s0, s1) in enumerate(spans)
                                                                     if k < j and cases[k]["reevaluation_of"] is None))
        assert overlapping >= BUDGET // 2, spans
        assert all(c["status"] == "succeeded" and c["params"]["seed"] == SEED for c in cases.values())  # common seed
        assert cases[victim[0]]["pid"] != victim[1]  # rerun by another (or the replacement) pool process
        assert done["progress"]["cases_total"] == n and done["progress"]["cases_succeeded"] == n
        assert o["budget"]["used_cases"] == BUDGET and o["budget"]["reevaluations"] == len(reev)
        assert [e["index"] for e in o["evaluations"]] == list(range(n))
        assert o["algorithm"] == "tpe" and o["seed"] == 11
        # the state in Redis *is* the optimiser: replaying the records gives the reported front
        spec = parse_spec(res["spec"])
        again = Optimizer.replay(spec, _history(cases)).result()
        assert [p["index"] for p in again["front"]] == [p["index"] for p in o["front"]]
        assert again["recommended"]["index"] == o["recommended"]["index"]
        front = o["front"]
        assert front and o["recommended"]["index"] in {p["index"] for p in front}
        assert o["recommended"]["why"] == "knee of the front"
        for p in front:
            for path in ("statistics.distance_km.avg", "statistics.max_speed_ms.avg"):
                lo, hi = p["intervals"][path]
                assert lo <= p["responses"][path] <= hi
        assert len(o["convergence"]) == BUDGET and all(c["hypervolume"] is not None for c in o["convergence"][-3:])
        # a worker's evaluation is the single-process simulation of the same parameters
        k = o["recommended"]["index"]
        rec = cases[k]
        stats = LocalSimulationModel(metrics=False).evaluate(rec["params"])["statistics"]
        assert rec["responses"]["statistics.distance_km.avg"] == stats["distance_km"]["avg"]
        assert res["table"][k]["responses"]["statistics.distance_km.avg"] == stats["distance_km"]["avg"]
        # downloads
        assert set(res["artifacts"]) == {"table.csv", "result.json", "pareto.png", "convergence.png", "scatter.png"}
        for name in ("pareto.png", "convergence.png"):
            png = httpx.get(res["artifacts"][name], timeout=60)
            assert png.status_code == 200 and png.content[:8] == PNG, (name, png.text[:300])
            assert png.headers["content-type"] == "image/png"
        table = httpx.get(res["artifacts"]["table.csv"], timeout=30)
        assert table.text == httpx.get(f"{base}/v1/studies/{sid}/result?format=csv", timeout=30).text
        rows = list(csv.DictReader(io.StringIO(table.text)))
        assert len(rows) == n and {r["on_front"] for r in rows} == {"True", "False"}
        assert [int(r["case"]) for r in rows if r["on_front"] == "True"] == sorted(p["index"] for p in front)
        assert {r["reevaluation_of"] for r in rows if int(r["case"]) in reev} == {str(cases[i]["reevaluation_of"]) for i in reev}
        full = json.loads(httpx.get(res["artifacts"]["result.json"], timeout=30).text)
        assert full["optimization"]["front"] == front
        assert httpx.get(f"{base}/v1/studies/{sid}/artifacts/sensitivity.png", timeout=30).status_code == 404
        # a front point's case: the parameters it ran (a POST /v1/runs body)
        case = httpx.get(f"{base}/v1/studies/{sid}/cases/{reev[0]}", timeout=30).json()
        assert case["parameters"]["mission"]["n_rovers"] == 24 and case["status"] == "succeeded"
        # `tumbleweed study` against this API: the front with intervals and the recommendation
        small = {**SPEC, "name": "cli", "base": {**SPEC["base"], "mission": {"n_rovers": 3, "duration_sols": 2}},
                 "design": {**SPEC["design"], "budget": {"cases": 4}, "batch": 4, "reevaluate_max": 1,
                            "reevaluate_rovers": 6}}
        out_dir = tmp_path / "cli-out"
        printed = _cli(small, tmp_path, capsys, "--url", base, "--out", str(out_dir))
        cli_res = json.loads((out_dir / "result.json").read_text())
        _check_printout(printed, cli_res["optimization"])
        assert (out_dir / "pareto.png").read_bytes()[:8] == PNG and (out_dir / "convergence.png").exists()


def _cli(spec: dict, tmp_path, capsys, *args) -> str:
    import argparse

    from service import study_cli

    path = tmp_path / f"{spec['name']}.json"
    path.write_text(json.dumps(spec))
    parser = argparse.ArgumentParser()
    study_cli.register(parser.add_subparsers())
    ns = parser.parse_args(["study", str(path), *args])
    capsys.readouterr()
    assert ns.func(ns) == 0
    text = capsys.readouterr().out
    print(text)
    return text


def _check_printout(text: str, o: dict) -> None:
    from service.study_cli import _num

    lines = text.splitlines()
    head = lines.index("Pareto front (* recommended):")
    rows = lines[head + 2: head + 2 + len(o["front"])]
    assert [int(r.split()[0]) for r in rows] == [p["index"] for p in o["front"]]
    path = "statistics.distance_km.avg"
    for r, p in zip(rows, o["front"]):
        lo, hi = p["intervals"][path]
        assert f"{_num(p['responses'][path])} [{_num(lo)}, {_num(hi)}]" in r, r
    rec = o["recommended"]
    star = next(r for r in rows if r.split()[1] == "*")
    assert int(star.split()[0]) == rec["index"]
    assert any(x.startswith(f"recommended: case {rec['index']}: rover.radius_m={_num(rec['factors']['rover.radius_m'])}")
               for x in lines), text
    assert f"({rec['why']})" in text


def test_study_cli_local_prints_the_front(tmp_path, capsys):
    small = {**SPEC, "name": "cli-local", "base": {**SPEC["base"], "mission": {"n_rovers": 3, "duration_sols": 2}},
             "design": {**SPEC["design"], "budget": {"cases": 4}, "batch": 2, "reevaluate_max": 1, "reevaluate_rovers": 6}}
    printed = _cli(small, tmp_path, capsys, "--local", "--out", str(tmp_path / "out"))
    o = json.loads((tmp_path / "out" / "result.json").read_text())["optimization"]
    _check_printout(printed, o)
    assert "optimisation (tpe): 5 evaluations (1 re-evaluations)" in printed or \
        "optimisation (tpe): 4 evaluations (0 re-evaluations)" in printed, printed


def test_identical_candidates_cancel_and_admission(client, worker_settings):
    ss = _store(worker_settings)
    # two possible designs, six evaluations: the repeats come from the study's run cache
    twins = {**SPEC, "name": "twins", "factors": [{"name": "rover.radius_m", "levels": [2.5, 4.0]}],
             "design": {**SPEC["design"], "budget": {"cases": 6}, "batch": 1, "reevaluate_max": 0,
                        "objectives": [{"path": "statistics.distance_km.avg", "sense": "maximize"}]}}
    r = client.post("/v1/studies", json=twins)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    t0 = time.monotonic()
    st = _until(lambda: (lambda s: s if s["status"] != "running" and s["status"] != "queued" else None)(
        client.get(f"/v1/studies/{sid}").json()), 90, "twins study")
    print(f"twins: {time.monotonic() - t0:.1f} s")
    assert st["status"] == "succeeded", st
    cases = dict(sorted(ss.cases(sid).items()))
    assert len(cases) == 6
    firsts = {}
    for i, c in sorted(cases.items()):
        key = json.dumps(c["params"], sort_keys=True)
        if key in firsts:
            assert c["deduplicated"] and c["duplicate_of"] == firsts[key]
            assert c["responses"] == cases[firsts[key]]["responses"]
            assert "worker" not in c  # never simulated
        else:
            firsts[key] = i
            assert not c["deduplicated"] and c["worker"]
    assert len(firsts) <= 2 and st["progress"]["cases_cached"] == 6 - len(firsts) >= 4
    res = client.get(f"/v1/studies/{sid}/result").json()
    assert res["optimization"]["recommended"]["why"] == "best feasible"
    assert res["optimization"]["recommended"]["factors"] == {"rover.radius_m": 4.0}  # bigger rolls farther

    # the run cache across studies: a case run in full answers an identical candidate of a later study
    k = next(i for i, c in cases.items() if c["factors"] == {"rover.radius_m": 4.0})
    run = client.post(f"/v1/studies/{sid}/cases/{k}/run")
    assert run.status_code == 202, run.text
    run_id = run.json()["id"]
    _until(lambda: client.get(f"/v1/runs/{run_id}").json()["status"] == "succeeded", 90, "the case run in full")
    again = {**twins, "name": "twins-again", "factors": [{"name": "rover.radius_m", "levels": [4.0]}],
             "design": {**twins["design"], "budget": {"cases": 2}}}
    r = client.post("/v1/studies", json=again)
    assert r.status_code == 202, r.text
    sid2 = r.json()["id"]
    st = _until(lambda: (lambda s: s if s["status"] not in ("running", "queued") else None)(
        client.get(f"/v1/studies/{sid2}").json()), 90, "twins-again study")
    assert st["status"] == "succeeded" and st["progress"]["cases_cached"] == 2, st
    c0, c1 = ss.case(sid2, 0), ss.case(sid2, 1)
    assert c0["run_id"] == run_id and c0["deduplicated"] and "worker" not in c0
    assert c0["responses"] == cases[k]["responses"]  # the full run's numbers are the batched case's, bit for bit
    assert c1["duplicate_of"] == 0 and c1["responses"] == c0["responses"]

    # cancel: at once, and nothing is asked or recorded afterwards
    slow = {**SPEC, "name": "to-cancel", "base": {**SPEC["base"], "mission": {"n_rovers": 6, "duration_sols": 8}},
            "design": {**SPEC["design"], "budget": {"cases": 40}}}
    r = client.post("/v1/studies", json=slow)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    _until(lambda: _ended(ss, sid) >= 1, 60, "first evaluation")
    c = client.delete(f"/v1/studies/{sid}")
    assert c.status_code == 202 and c.json()["status"] == "canceled"
    before = ss.cases(sid)
    time.sleep(3)
    after = ss.cases(sid)
    assert after == before and len(after) < 40
    assert client.get(f"/v1/studies/{sid}").json()["status"] == "canceled"

    # admission by cost: the budget (plus the re-evaluations) against max_study_rover_steps
    big = {**SPEC, "base": {**SPEC["base"], "mission": {"n_rovers": 100_000, "duration_sols": 300}},
           "design": {**SPEC["design"], "budget": {"cases": 5000}}}
    r = client.post("/v1/studies", json=big)
    assert r.status_code == 422, r.text
    p = r.json()
    assert p["type"].endswith("/run-too-large") and p["errors"][0]["field"] == "design.budget.cases", p
    assert p["errors"][0]["estimate"] > p["errors"][0]["limit"]
    steps = {**big, "design": {**big["design"], "budget": {"rover_steps": 1e15}}}
    p = client.post("/v1/studies", json=steps).json()
    assert p["errors"][0]["field"] == "design.budget.rover_steps", p
    # every problem of the design at once, each naming its field
    bad = {**SPEC, "design": {"type": "optimize", "objectives": [{"path": "statistics.distance_km.avg",
                                                                   "sense": "maximise"}],
                              "constraints": ["distance < 3"], "algorithm": "cma", "batch": 0}}
    r = client.post("/v1/studies", json=bad)
    assert r.status_code == 422, r.text
    fields = {e["field"] for e in r.json()["errors"]}
    assert {"design.objectives[0].sense", "design.constraints[0]", "design.budget", "design.algorithm",
            "design.batch"} <= fields, r.json()
