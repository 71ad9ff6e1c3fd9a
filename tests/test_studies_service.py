"""Trade studies through the HTTP API on real Celery workers and Redis (fixtures of tests/conftest.py)."""

from __future__ import annotations

import csv
import json
import io
import time


BASE = {"mission": {"n_rovers": 3, "duration_sols": 1}, "seed": 1}
FACTORIAL = {"name": "radius-mass", "base": BASE,
             "factors": [{"name": "rover.radius_m", "levels": [2.5, 4.0]}, {"name": "rover.mass_kg", "levels": [10, 20]}],
             "design": {"type": "full_factorial"},
             "responses": ["statistics.distance_km.avg", {"name": "vmax", "path": "statistics.max_speed_ms.max"}],
             "seed": 3}


def _problem(resp, status):
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith("application/problem+json")
    return resp.json()


def _wait(client, location, timeout=90):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        s = client.get(location, params={"wait_s": 5}).json()  # long poll: answers at the end
        if s["status"] in ("succeeded", "failed", "canceled"):
            return s
    raise TimeoutError(s)


def _local(params):
    from sim_core.studies import LocalSimulationModel

    return LocalSimulationModel().evaluate(params)["statistics"]


def test_study_end_to_end_on_workers(client, worker_settings):
    """execution: runs: every case a full run through POST /v1/runs (run cache shared with hand-made runs)."""
    r = client.post("/v1/studies", json={**FACTORIAL, "execution": "runs"})
    assert r.status_code == 202, r.text
    st = r.json()
    assert r.headers["location"] == f"/v1/studies/{st['id']}"
    assert st["progress"]["cases_total"] == 4 and st["design"]["n_cases"] == 4
    _problem(client.get(f"/v1/studies/{st['id']}/result"), 409)
    done = _wait(client, r.headers["location"])
    assert done["status"] == "succeeded", done
    assert done["progress"] == {"fraction": 1.0, "cases_total": 4, "cases_pending": 0, "cases_in_flight": 0,
                                "cases_succeeded": 4, "cases_failed": 0, "cases_cached": 0}
    res = client.get(f"/v1/studies/{st['id']}/result").json()
    rows = res["table"]
    assert [(x["factors"]["rover.radius_m"], x["factors"]["rover.mass_kg"]) for x in rows] == [
        (2.5, 10), (2.5, 20), (4.0, 10), (4.0, 20)]
    assert all(x["status"] == "succeeded" and x["seed"] == 1 for x in rows)
    # the responses are the runs' statistics, equal to a single-process simulation of the case
    expect = _local({**BASE, "rover": {"radius_m": 4.0, "mass_kg": 10}})
    assert rows[2]["responses"] == {"statistics.distance_km.avg": expect["distance_km"]["avg"],
                                    "vmax": expect["max_speed_ms"]["max"]}
    run = client.get(f"/v1/runs/{rows[2]['run_id']}/result").json()
    assert run["parameters"]["rover"]["radius_m"] == 4.0 and run["parameters"]["mission"]["n_rovers"] == 3
    # bigger and lighter rovers roll farther: the main effects say so
    eff = res["effects"]["statistics.distance_km.avg"]
    assert eff["rover.radius_m"]["swing"] > 0 and eff["rover.mass_kg"]["swing"] < 0
    assert res["sobol"] is None and res["morris"] is None and res["failed_cases"] == []
    text = client.get(f"/v1/studies/{st['id']}/result", params={"format": "csv"})
    assert text.headers["content-type"].startswith("text/csv")
    table = list(csv.DictReader(io.StringIO(text.text)))
    assert len(table) == 4 and float(table[2]["vmax"]) == expect["max_speed_ms"]["max"]
    art = client.get(res["artifacts"]["table.csv"])
    assert art.status_code == 200 and art.text == text.text
    for name in ("sensitivity.png", "tornado.png", "scatter.png"):
        png = client.get(res["artifacts"][name])
        assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n", (name, png.text[:500])

    # second study: two cases identical to the first study's (run cache), one out of bounds, one new
    second = {"base": BASE, "execution": "runs",
              "factors": [{"name": "rover.radius_m", "levels": [2.5]}, {"name": "rover.mass_kg", "levels": [10]},
                          {"name": "guidance.stop_at_night", "levels": [True]},
                          {"name": "guidance.day_end_h", "levels": [5.0]}],
              "design": {"type": "list", "cases": [{"rover.radius_m": 2.5, "rover.mass_kg": 10},
                                                   # each value in bounds, together invalid: fails at its run
                                                   {"rover.radius_m": 3.0, "rover.mass_kg": 10,
                                                    "guidance.stop_at_night": True, "guidance.day_end_h": 5.0},
                                                   {"rover.radius_m": 4.0, "rover.mass_kg": 20},
                                                   {"rover.radius_m": 3.0, "rover.mass_kg": 15}]},
              "responses": ["statistics.distance_km.avg"]}
    r2 = client.post("/v1/studies", json=second)
    assert r2.status_code == 202, r2.text
    done2 = _wait(client, r2.headers["location"])
    assert done2["status"] == "succeeded", done2  # a failed case does not abort the study
    assert done2["status_text"] == "succeeded, 1 of 4 cases failed"
    p = done2["progress"]
    assert (p["cases_succeeded"], p["cases_failed"], p["cases_cached"]) == (3, 1, 2)
    res2 = client.get(f"/v1/studies/{done2['id']}/result").json()
    t2 = res2["table"]
    assert t2[0]["run_id"] == rows[0]["run_id"] and t2[0]["deduplicated"]
    assert t2[2]["run_id"] == rows[3]["run_id"] and t2[2]["deduplicated"]
    assert t2[0]["responses"] == {"statistics.distance_km.avg": rows[0]["responses"]["statistics.distance_km.avg"]}
    assert not t2[3]["deduplicated"] and t2[3]["status"] == "succeeded"
    fail = res2["failed_cases"]
    assert [f["case"] for f in fail] == [1] and t2[1]["status"] == "failed" and t2[1]["run_id"] is None
    assert fail[0]["error"]["status"] == 422 and "guidance.day_end_h" in [e["field"] for e in fail[0]["error"]["errors"]]
    listing = client.get("/v1/studies", params={"limit": 2}).json()
    assert [i["id"] for i in listing["items"]] == [done2["id"], st["id"]]


def test_study_validation_and_errors(api, api_settings):
    p = _problem(api.post("/v1/studies", json={**FACTORIAL, "factors": [{"name": "rover.colour", "levels": [1]}]}), 422)
    assert p["errors"][0]["field"] == "factors[0].name"
    p = _problem(api.post("/v1/studies", json={**FACTORIAL, "design": {"type": "sobol", "samples": 100}}), 422)
    assert p["errors"][0]["field"] == "design.samples"
    p = _problem(api.post("/v1/studies", json={**FACTORIAL, "base": {"rover": {"mass_kg": -1}}}), 422)
    assert any(e["field"].endswith("rover.mass_kg") for e in p["errors"])
    _problem(api.post("/v1/studies", json={**FACTORIAL, "design": {"type": "nope"}}), 422)
    # out-of-bounds factor values are refused at POST, every problem at once, each naming its field
    p = _problem(api.post("/v1/studies", json={**FACTORIAL, "factors": [
        {"name": "rover.radius_m", "range": [2, 300]}, {"name": "rover.mass_kg", "levels": [0, 10]}],
        "design": {"type": "latin_hypercube", "samples": 4}}), 422)
    assert [e["field"] for e in p["errors"]] == ["factors[0].range", "factors[1].levels[0]"]
    assert "rover.radius_m" in p["detail"] and "rover.mass_kg" in p["detail"]
    _problem(api.get("/v1/studies/" + "0" * 32), 404)
    _problem(api.get("/v1/studies/" + "0" * 32 + "/result"), 404)
    _problem(api.get("/v1/studies/" + "0" * 32 + "/artifacts/table.csv"), 404)
    # no worker consumes this queue: the study stays queued; DELETE cancels it
    r = api.post("/v1/studies", json=FACTORIAL)
    assert r.status_code == 202 and r.json()["status"] == "queued"
    _problem(api.get(r.headers["location"] + "/result"), 409)
    d = api.delete(r.headers["location"])
    assert d.status_code == 202 and d.json()["status"] == "canceled"
    assert api.delete(r.headers["location"]).status_code == 200


def test_study_api_key(api_settings):
    from conftest import make_client

    with make_client(api_settings, api_key="k") as c:
        _problem(c.post("/v1/studies", json=FACTORIAL), 401)
        assert c.post("/v1/studies", json=FACTORIAL, headers={"X-API-Key": "k"}).status_code == 202


def test_study_cli_against_the_live_api(worker_settings, workers, tmp_path):
    """`tumbleweed study STUDY.yaml --url ... --out DIR` against a real uvicorn + the conftest workers."""
    import json
    import subprocess
    import sys

    import yaml

    from conftest import ROOT, live_uvicorn, service_env

    env = service_env(**worker_settings, warm_environment="false")
    with live_uvicorn(env, tmp_path / "uvicorn.log") as base:
        spec = tmp_path / "study.yaml"
        spec.write_text(yaml.safe_dump({**FACTORIAL, "name": "cli-study", "seed": 5}))
        r = subprocess.run([sys.executable, "-m", "sim_core.cli", "study", str(spec), "--url", base, "--out",
                            str(tmp_path / "out")], env=env, cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert r.returncode == 0, r.stderr
        res = json.loads((tmp_path / "out" / "result.json").read_text())
        assert len(res["table"]) == 4 and not res["failed_cases"]
        rows = list(csv.DictReader(io.StringIO((tmp_path / "out" / "table.csv").read_text())))
        assert len(rows) == 4 and {r["rover.radius_m"] for r in rows} == {"2.5", "4.0"}
        bad = tmp_path / "bad.yaml"
        bad.write_text(yaml.safe_dump({**FACTORIAL, "design": {"type": "no-such-design"}}))
        r = subprocess.run([sys.executable, "-m", "sim_core.cli", "study", str(bad), "--url", base], env=env,
                           cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert r.returncode == 2 and "design" in r.stderr


def test_batched_study_on_workers(client, worker_settings):
    """Default execution: cases batched into worker tasks; responses equal to an in-process
    simulation of each case; failed cases and the Monte Carlo noise reported honestly."""
    spec = {"name": "batched", "base": BASE,
            "factors": [{"name": "rover.radius_m", "levels": [2.5, 4.0]}, {"name": "rover.mass_kg", "levels": [10, 20]},
                        {"name": "guidance.day_end_h", "levels": [5.0, 18.0]}],
            "design": {"type": "full_factorial"}, "batch_cases": 3,
            "responses": ["statistics.distance_km.avg"]}
    spec["base"] = {**BASE, "guidance": {"stop_at_night": True}}  # day_end_h 5 < day_start 8: those cases fail
    r = client.post("/v1/studies", json=spec)
    assert r.status_code == 202, r.text
    done = _wait(client, r.headers["location"])
    assert done["status"] == "succeeded" and done["design"]["execution"] == "batched"
    assert done["status_text"] == "succeeded, 4 of 8 cases failed"
    assert done["progress"]["cases_succeeded"] == 4 and done["progress"]["cases_failed"] == 4
    res = client.get(f"/v1/studies/{done['id']}/result").json()
    rows = res["table"]
    for row in rows:
        f = row["factors"]
        if f["guidance.day_end_h"] == 5.0:
            assert row["status"] == "failed" and row["error"]["status"] == 422
            assert row["error"]["errors"][0]["field"] == "guidance.day_end_h"
            continue
        expect = _local({**spec["base"], "rover": {"radius_m": f["rover.radius_m"], "mass_kg": f["rover.mass_kg"]},
                         "guidance": {"stop_at_night": True, "day_end_h": 18.0}})
        assert row["status"] == "succeeded" and row["run_id"] is None and row["n_rovers"] == 3
        assert row["responses"]["statistics.distance_km.avg"] == expect["distance_km"]["avg"]
        se = (expect["distance_km"]["ci95_high"] - expect["distance_km"]["ci95_low"]) / (2 * 1.96)
        assert abs(row["stderr"]["statistics.distance_km.avg"] - se) < 1e-12
    noise = res["noise"]["statistics.distance_km.avg"]
    assert noise["known"] and noise["cases"] == 4 and noise["dof"] == 3 and 0 <= noise["p_value"] <= 1
    assert noise["differences_exceed_noise"] == (noise["p_value"] < 0.05)


def test_batched_study_cases_at_a_chosen_precision(client, worker_settings):
    target = 0.3
    spec = {"base": {"mission": {"n_rovers": 4, "duration_sols": 0.5,
                                 "precision": {"response": "distance_km", "ci_halfwidth_rel": target, "max_rovers": 2000}},
                     "metrics": {"enabled": False}, "seed": 2},
            "factors": [{"name": "rover.radius_m", "levels": [2.0, 4.0]}], "design": {"type": "full_factorial"},
            "responses": ["statistics.distance_km.avg"]}
    r = client.post("/v1/studies", json=spec)
    assert r.status_code == 202, r.text
    done = _wait(client, r.headers["location"])
    assert done["status"] == "succeeded", done
    rows = client.get(f"/v1/studies/{done['id']}/result").json()["table"]
    for row in rows:
        n = row["n_rovers"]
        mean, se = row["responses"]["statistics.distance_km.avg"], row["stderr"]["statistics.distance_km.avg"]
        assert n > 4 and 1.96 * se / mean <= target  # the interval really is that narrow
        # identical to a fixed-size run of the final rover count
        fixed = _local({**spec["base"], "mission": {**spec["base"]["mission"], "n_rovers": n, "precision": {}},
                        "rover": {"radius_m": row["factors"]["rover.radius_m"]}})
        assert mean == fixed["distance_km"]["avg"]
    # a batched case run in full: an ordinary run of the case's parameters at its final rover count
    sid, row = done["id"], rows[1]
    case = client.get(f"/v1/studies/{sid}/cases/1").json()
    assert case["factors"] == row["factors"] and case["parameters"]["rover"]["radius_m"] == row["factors"]["rover.radius_m"]
    assert case["status"] == "succeeded" and case["run_id"] is None and case["precision"]["n_rovers"] == row["n_rovers"]
    r = client.post(case["links"]["run_in_full"])
    assert r.status_code == 202, r.text
    run = _wait(client, r.headers["location"])
    assert run["status"] == "succeeded" and run["labels"] == {"study": sid, "study_case": "1"}
    result = client.get(f"/v1/runs/{run['id']}/result").json()
    assert result["parameters"]["mission"]["n_rovers"] == row["n_rovers"]
    assert result["statistics"]["distance_km"]["avg"] == row["responses"]["statistics.distance_km.avg"]
    again = client.post(case["links"]["run_in_full"])
    assert again.status_code == 200 and again.json()["id"] == run["id"]
    assert client.get(f"/v1/studies/{sid}/cases/1").json()["links"]["run"].endswith(f"/v1/runs/{run['id']}")
    assert _problem(client.get(f"/v1/studies/{sid}/cases/2"), 404)["detail"].endswith("not 2")


def test_cancel_right_after_submission_stays_canceled(api, api_settings):
    """Issue 16: the driver's first tick must not turn a study canceled meanwhile back to running."""
    import redis

    from service import studies as S

    r = api.post("/v1/studies", json=FACTORIAL)
    sid = r.json()["id"]
    assert api.delete(r.headers["location"]).json()["status"] == "canceled"
    ss = S.StudyStore(redis.Redis.from_url(api_settings["redis_url"], decode_responses=True),
                      api_settings["key_prefix"], 3600)
    assert not ss.start(sid)  # the transition the tick makes is refused
    assert S.advance(ss, lambda owner: None, sid) == "done"
    assert ss.get(sid)["status"] == "canceled" and api.get(r.headers["location"]).json()["status"] == "canceled"


def test_study_long_poll_waits_for_the_end_or_the_deadline(api):
    r = api.post("/v1/studies", json=FACTORIAL)
    loc = r.headers["location"]
    t = time.monotonic()
    s = api.get(loc, params={"wait_s": 0.6}).json()  # no worker drives it here: waits the full time
    assert s["status"] in ("queued", "running") and 0.55 <= time.monotonic() - t < 5
    assert api.delete(loc).json()["status"] == "canceled"
    t = time.monotonic()
    assert api.get(loc, params={"wait_s": 30}).json()["status"] == "canceled"
    assert time.monotonic() - t < 2  # an ended study answers at once
    p = _problem(api.get(loc, params={"wait_s": 61}), 422)
    assert "wait_s" in json.dumps(p)
