"""mission.precision through the service (real API, real Redis, real Celery worker processes): a run
grows by rounds of chunks until the 95 % interval of the response is that narrow (or max_rovers),
and its result is the fixed-size run of the final rover count, bit for bit."""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
import redis
from conftest import make_client, wait_status

from service.store import json_safe

# short exponential lifetimes: the shared time axis grows with the rover count, so the rounds'
# chunks have different axes (the padding path); first batch 6 (chunks of 4 rovers with the test settings)
BASE = {"mission": {"n_rovers": 6, "lifetime": {"model": "exponential", "mean_sols": 0.3}},
        "numerics": {"dt_s": 60.0}, "seed": 11}


def _body(seed: int = 11, metrics: bool = False, **precision) -> dict:
    return {**BASE, "seed": seed, "mission": {**BASE["mission"], "precision": precision},
            "metrics": {"enabled": metrics}}


def _in_process(body: dict):
    from sim_core.params import from_dict
    from sim_core.precision import simulate_to_precision

    return simulate_to_precision(from_dict(body))


def _stats(res) -> dict:
    from sim_core.metrics import swarm_statistics

    return json.loads(json.dumps(json_safe(swarm_statistics(res))))


def _rec(settings: dict, run_id: str) -> dict:
    r = redis.Redis.from_url(settings["redis_url"], decode_responses=True)
    return r.hgetall(f"{settings['key_prefix']}:run:{run_id}")


def test_precision_run_reaches_the_target_and_equals_fixed_runs(client, worker_settings):
    from sim_core.montecarlo import simulate
    from sim_core.params import from_dict
    from sim_core.precision import with_n_rovers

    target = 0.5
    body = _body(metrics=True, response="distance_km", ci_halfwidth_rel=target, max_rovers=400)
    want_res, want_rep = _in_process(body)
    assert len(want_rep.batches) >= 3  # the first batch is not enough: at least two extensions
    r = client.post("/v1/runs", json=body)
    assert r.status_code == 202, r.text
    run_id = r.json()["id"]
    assert r.json()["progress"]["rovers_total"] == 6
    # duplicate deliveries from the start: every first-round chunk twice more and aggregations
    # hammered while the run grows; none may add a round twice or aggregate twice
    from service.worker import celery_app

    q = worker_settings["queue"]
    for i in range(2):
        for _ in range(2):
            celery_app.send_task("tumbleweed.run_chunk", args=[run_id, i], queue=q)
    stop = threading.Event()

    def hammer() -> None:
        while not stop.wait(0.05):
            for _ in range(3):  # a burst: three pool processes decide at once
                celery_app.send_task("tumbleweed.aggregate", args=[run_id], queue=q)
            n = len(json.loads(_rec(worker_settings, run_id).get("chunks", "[]")))
            if n:
                celery_app.send_task("tumbleweed.run_chunk", args=[run_id, n - 1], queue=q)

    th = threading.Thread(target=hammer, daemon=True)
    th.start()
    seen = []
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 90:
            s = client.get(f"/v1/runs/{run_id}").json()
            seen.append(s)
            if s["status"] in ("succeeded", "failed", "canceled"):
                break
            time.sleep(0.05)
    finally:
        stop.set()
        th.join()
    assert s["status"] == "succeeded", s["error"]
    # the status says the rover count is adaptive, and rovers_total grew with the rounds
    assert all(x["precision"]["adaptive"] and x["precision"]["target_rel"] == target for x in seen)
    totals = [x["progress"]["rovers_total"] for x in seen]
    assert totals == sorted(totals) and len(set(totals)) >= 2 and totals[-1] == want_rep.n_rovers
    assert s["precision"]["rovers_total_final"] and s["precision"]["batches"] == list(want_rep.batches)

    out = client.get(f"/v1/runs/{run_id}/result").json()
    rep = out["precision"]
    # the same rule as in process: the same rounds, the same interval, bit for bit
    assert rep == json.loads(json.dumps(json_safe(want_rep.to_dict())))
    assert rep["reached"] and rep["achieved_rel"] <= target and rep["n_rovers"] == rep["batches"][-1]
    n = rep["n_rovers"]
    assert out["parameters"]["mission"]["n_rovers"] == n and out["statistics"]["distance_km"]["n"] == n
    # the interval really is that narrow (from the statistics) and the round before was not
    d = out["statistics"]["distance_km"]
    assert (d["ci95_high"] - d["ci95_low"]) / 2 / abs(d["avg"]) <= target
    assert math.isclose((d["ci95_high"] - d["ci95_low"]) / 2, rep["halfwidth"], rel_tol=1e-12)
    fixed = simulate(with_n_rovers(from_dict(body), n))
    x = fixed.distance_m[: rep["batches"][-2]] / 1e3
    assert 1.96 * np.std(x, ddof=1) / math.sqrt(x.size) / abs(x.mean()) > target
    # exactly one extension per round and one aggregation, whatever the duplicates did
    rec = _rec(worker_settings, run_id)
    assert int(rec["extensions"]) == len(rep["batches"]) - 1 and rec["aggregations"] == "1"
    chunks = json.loads(rec["chunks"])
    assert [a for a, _ in chunks] == [0] + [b for _, b in chunks[:-1]] and chunks[-1][1] == n
    # the first batch as a fixed run of 6 plans it (chunks of 4); later ones in the chunk size planned
    # for max_rovers (400 rovers in at most max_chunks = 32 chunks: 13)
    assert chunks[:2] == [[0, 4], [4, 6]] and rec["precision_chunk_rovers"] == "13"
    assert max(b - a for a, b in chunks[2:]) == 13
    # identical to one in-process fixed-size run of the final rover count ...
    assert out["statistics"] == _stats(fixed) == _stats(want_res)
    # ... and to a service run of that n_rovers (no precision target)
    fbody = {**body, "mission": {**body["mission"], "n_rovers": n, "precision": {}}}
    f = client.post("/v1/runs", json=fbody).json()
    assert not f["deduplicated"]  # the precision option is part of the dedup key
    assert wait_status(client, f["id"], timeout=60)["status"] == "succeeded"
    fout = client.get(f"/v1/runs/{f['id']}/result").json()
    assert fout["precision"] is None and fout["statistics"] == out["statistics"]
    got, want = dict(out["metrics"]), dict(fout["metrics"])
    got.pop("timing_s"), want.pop("timing_s")
    assert got == want and "coverage" in got  # mission metrics too (chunk partials of every round)
    pa, pb = dict(out["parameters"]["mission"]), dict(fout["parameters"]["mission"])
    assert pa.pop("precision")["ci_halfwidth_rel"] == target and pb.pop("precision")["ci_halfwidth_rel"] is None
    assert pa == pb
    # the same body again: deduplicated onto the precision run
    again = client.post("/v1/runs", json=body).json()
    assert again["deduplicated"] and again["id"] == run_id


def test_max_rovers_cap_reports_not_reached(client, worker_settings):
    body = _body(seed=5, response="distance_km", ci_halfwidth_rel=0.1, max_rovers=30)
    _, want_rep = _in_process(body)
    assert not want_rep.reached and want_rep.n_rovers == 30
    run_id = client.post("/v1/runs", json=body).json()["id"]
    s = wait_status(client, run_id, timeout=60)
    assert s["status"] == "succeeded", s["error"]
    out = client.get(f"/v1/runs/{run_id}/result").json()
    rep = out["precision"]
    assert rep["reached"] is False and rep["n_rovers"] == 30 and rep["batches"] == list(want_rep.batches)
    assert rep["achieved_rel"] > 0.1 and out["statistics"]["distance_km"]["n"] == 30
    assert s["progress"]["rovers_total"] == 30 and s["progress"]["fraction"] == 1.0


def test_cancel_mid_extension(client, worker_settings):
    body = {"mission": {"n_rovers": 4, "duration_sols": 10, "lifetime": {"model": "exponential", "mean_sols": 10},
                        "precision": {"response": "distance_km", "ci_halfwidth_rel": 0.001, "max_rovers": 400}},
            "metrics": {"enabled": False}, "seed": 4242}
    run_id = client.post("/v1/runs", json=body).json()["id"]
    t0 = time.monotonic()
    while True:
        s = client.get(f"/v1/runs/{run_id}").json()
        if len(s["precision"]["batches"]) >= 2 and s["progress"]["fraction"] < 1:
            break
        assert time.monotonic() - t0 < 60 and s["status"] in ("queued", "running"), s
        time.sleep(0.05)
    assert s["progress"]["rovers_total"] > 4  # extended
    d = client.delete(f"/v1/runs/{run_id}")
    assert d.status_code == 202
    s = wait_status(client, run_id, timeout=20)
    assert s["status"] == "canceled"
    n_chunks = len(json.loads(_rec(worker_settings, run_id)["chunks"]))
    r = redis.Redis.from_url(worker_settings["redis_url"])
    t0 = time.monotonic()
    while r.llen(worker_settings["queue"]) and time.monotonic() - t0 < 30:
        time.sleep(0.2)
    time.sleep(1.0)
    rec = _rec(worker_settings, run_id)
    assert len(json.loads(rec["chunks"])) == n_chunks and "precision_report" not in rec  # no round after the cancel
    assert client.get(f"/v1/runs/{run_id}").json()["status"] == "canceled"
    assert client.get(f"/v1/runs/{run_id}/result").status_code == 409


def test_admission_at_max_rovers_and_the_extension_compare_and_set(api_settings):
    """No worker here: admission at POST, and the store's append of a round (exactly one of two
    callers deciding the same round wins; the reaper re-dispatches lost extension chunks)."""
    from service.core.config import Settings
    from service.reaper import reap_once
    from service.store import RunStore

    tag = str(int(time.time() * 1000) % 10**9)
    own = {**api_settings, "key_prefix": api_settings["key_prefix"] + "-prec" + tag,
           "queue": api_settings["queue"] + "-prec" + tag, "dispatch_grace_s": 0.3}
    s = Settings(**own)
    st = RunStore(s.redis_url, s.key_prefix, s.run_ttl_s)
    r = redis.Redis.from_url(s.redis_url)
    with make_client(own, reaper_in_api=False) as c:
        # max_rovers below the first batch; the worst case (max_rovers) over the rover-sol cap
        p = c.post("/v1/runs", json=_body(ci_halfwidth_rel=0.1, max_rovers=3)).json()
        assert p["status"] == 422 and p["errors"][0]["field"] == "mission.precision.max_rovers"
        big = {"mission": {"n_rovers": 10, "duration_sols": 20,
                           "precision": {"ci_halfwidth_rel": 0.1, "max_rovers": 1_000_000}}}
        p = c.post("/v1/runs", json=big).json()
        assert p["status"] == 422 and p["errors"][0]["field"] == "mission.precision.max_rovers", p
        fixed = c.post("/v1/runs", json={**big, "mission": {**big["mission"], "precision": {}}})
        assert fixed.status_code == 202
        assert r.llen(s.queue) == 3  # the fixed run's chunks only
        c.delete(f"/v1/runs/{fixed.json()['id']}")

        run_id = c.post("/v1/runs", json=_body(ci_halfwidth_rel=0.2, max_rovers=50)).json()["id"]
        rec = st.get(run_id)
        assert rec["chunks"] == [[0, 4], [4, 6]] and rec["precision_batches"] == [6]
        assert c.get(f"/v1/runs/{run_id}").json()["precision"]["rovers_total_final"] is False
        grown = {**rec["params"], "mission": {**rec["params"]["mission"], "n_rovers": 14}}
        new = [*rec["chunks"], [6, 10], [10, 14]]
        results = []
        ths = [threading.Thread(target=lambda: results.append(
            st.extend_run(run_id, 2, new, grown, [6, 14], 4.2, {"n_rovers": 6}))) for _ in range(4)]
        for t in ths:
            t.start()
        for t in ths:
            t.join()
        assert sorted(results) == [False, False, False, True]  # one round appended, once
        assert st.extend_run(run_id, 4, [*new, [14, 18]], grown, [6, 14, 18], 5.0, {})  # the next round
        rec = st.get(run_id)
        assert rec["chunks"] == [*new, [14, 18]] and rec["precision_batches"] == [6, 14, 18]
        assert rec["params"]["mission"]["n_rovers"] == 14 and rec["extensions"] == "2"
        status = c.get(f"/v1/runs/{run_id}").json()
        assert status["progress"]["rovers_total"] == 18 and status["progress"]["chunks_total"] == 5
        # the extension chunks' messages are lost: the reaper dispatches them like any chunk
        r.delete(s.queue)
        time.sleep(0.4)
        assert reap_once(st, c.app.state.queue, s)["redispatched"] == 5
        assert r.llen(s.queue) == 5
        # no round once the run has its report or is canceled
        st.record_precision(run_id, {"response": "distance_km", "target_rel": 0.05, "achieved_rel": 0.04, "mean": 10.0,
                                     "halfwidth": 0.4, "n_rovers": 18, "batches": [6, 14, 18], "reached": True})
        assert not st.extend_run(run_id, 5, [*rec["chunks"], [18, 22]], grown, [6, 14, 18, 22], 6.0, {})
        assert c.delete(f"/v1/runs/{run_id}").json()["precision"]["report"]["n_rovers"] == 18
    r.delete(s.queue)
