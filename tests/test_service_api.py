"""The REST API on real Redis without workers: validation, problem details, auth, caps, idempotency, dedup."""

from __future__ import annotations

import json
import time

import pytest
import redis
from conftest import make_client

SMALL = {"mission": {"n_rovers": 3, "duration_sols": 0.5}, "seed": 11}


def _queued(api_settings) -> tuple[int, int]:
    r = redis.Redis.from_url(api_settings["redis_url"])
    return r.llen(api_settings["queue"]), r.zcard(f"{api_settings['key_prefix']}:runs")


def _is_problem(resp, status: int) -> dict:
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith("application/problem+json")
    body = resp.json()
    assert body["status"] == status and body["title"] and "detail" in body
    return body


@pytest.mark.parametrize("body,field", [
    ({"rover": {"mass_kg": -1}}, "rover.mass_kg"),
    ({"rover": {"mass_kg": "20"}}, "rover.mass_kg"),
    ({"rover": {"mass_kg": 1e9}}, "rover.mass_kg"),
    ({"rover": {"colour": "red"}}, "rover.colour"),
    ({"mission": {"n_rovers": 2.5}}, "mission.n_rovers"),
    ({"mission": {"lifetime": {"model": "gamma"}}}, "mission.lifetime.model"),
    ({"mission": {"spawn": {"model": "points"}}}, "mission.spawn.points"),  # sim_core's cross-field rule
    ({"mission": {"spawn": {"model": "points", "points": [[95, 0]]}}}, "mission.spawn.points[0].lat_deg"),
    ({"numerics": {"dt_s": 0}}, "numerics.dt_s"),
    ({"environment": {"terrain": "/etc/passwd"}}, "environment.terrain"),  # only offered terrains
    ({"mission": {"n_rovers": 100000, "duration_sols": 80}}, "mission.n_rovers"),  # rover-sol cap
    ([1, 2], "body"),
])
def test_bad_input_is_422_naming_the_field_and_queues_nothing(api, api_settings, body, field):
    before = _queued(api_settings)
    p = _is_problem(api.post("/v1/runs", json=body), 422)
    assert field in [e["field"] for e in p["errors"]], p
    assert _queued(api_settings) == before


def test_malformed_json_is_400_problem(api, api_settings):
    before = _queued(api_settings)
    _is_problem(api.post("/v1/runs", content=b'{"rover": {', headers={"content-type": "application/json"}), 400)
    _is_problem(api.post("/v1/runs", content=b"\xff\xfe", headers={"content-type": "application/json"}), 400)
    assert _queued(api_settings) == before


def test_submit_202_location_and_status_contract(api, api_settings):
    r = api.post("/v1/runs", json={"mission": {"n_rovers": 9, "duration_sols": 0.5}, "seed": 1})
    assert r.status_code == 202 and r.headers["retry-after"].isdigit()
    body = r.json()
    assert r.headers["location"] == f"/v1/runs/{body['id']}"
    assert body["status"] == "queued" and body["error"] is None and body["progress"]["fraction"] == 0.0
    assert body["progress"]["chunks_total"] == 3 and body["progress"]["rovers_total"] == 9
    s = api.get(r.headers["location"]).json()
    assert s["id"] == body["id"] and s["status"] == "queued" and s["target_status"] == "succeeded"
    assert redis.Redis.from_url(api_settings["redis_url"]).llen(api_settings["queue"]) >= 3  # one task per chunk
    _is_problem(api.get(f"/v1/runs/{body['id']}/result"), 409)
    _is_problem(api.get(f"/v1/runs/{body['id']}/artifacts/map"), 409)
    _is_problem(api.get("/v1/runs/" + "0" * 32), 404)


def test_dedup_returns_the_existing_run(api):
    a = api.post("/v1/runs", json={"mission": {"n_rovers": 2, "duration_sols": 0.25}, "seed": 5}).json()
    # the same canonical parameters spelled out differently (explicit defaults) -> the same run
    b = api.post("/v1/runs", json={"mission": {"n_rovers": 2, "duration_sols": 0.25, "lifetime": {"model": "fixed"}},
                                   "rover": {"mass_kg": 20}, "seed": 5})
    assert b.status_code == 202 and b.json()["id"] == a["id"] and b.json()["deduplicated"] is True
    c = api.post("/v1/runs", json={"mission": {"n_rovers": 2, "duration_sols": 0.25}, "seed": 6}).json()
    assert c["id"] != a["id"] and c["deduplicated"] is False
    # a canceled run is not reused
    assert api.delete(f"/v1/runs/{a['id']}").json()["status"] == "canceled"
    d = api.post("/v1/runs", json={"mission": {"n_rovers": 2, "duration_sols": 0.25}, "seed": 5}).json()
    assert d["id"] != a["id"] and not d["deduplicated"]


def test_idempotency_key(api, api_settings):
    body = {"mission": {"n_rovers": 2, "duration_sols": 0.3}, "seed": 77}
    a = api.post("/v1/runs", json=body, headers={"Idempotency-Key": "k-1"})
    n = _queued(api_settings)
    b = api.post("/v1/runs", json=body, headers={"Idempotency-Key": "k-1"})
    assert a.status_code == b.status_code == 202 and a.json()["id"] == b.json()["id"]
    assert b.headers["location"] == a.headers["location"] and _queued(api_settings) == n
    _is_problem(api.post("/v1/runs", json={**body, "seed": 78}, headers={"Idempotency-Key": "k-1"}), 422)


def test_cancel_queued_run_keeps_record(api):
    run = api.post("/v1/runs", json={"mission": {"n_rovers": 2, "duration_sols": 0.2}, "seed": 901}).json()
    r = api.delete(f"/v1/runs/{run['id']}")
    assert r.status_code == 202 and r.json()["status"] == "canceled" and r.json()["target_status"] == "canceled"
    again = api.delete(f"/v1/runs/{run['id']}")
    assert again.status_code == 200 and again.json()["status"] == "canceled"
    assert api.get(f"/v1/runs/{run['id']}").json()["cancel_requested"] is True  # cancel, not forget
    _is_problem(api.delete("/v1/runs/" + "f" * 32), 404)


def test_list_paging(api):
    ids = [api.post("/v1/runs", json={"mission": {"n_rovers": 1, "duration_sols": 0.1}, "seed": 1000 + i}).json()["id"]
           for i in range(5)]
    page = api.get("/v1/runs", params={"limit": 2}).json()
    assert page["limit"] == 2 and len(page["items"]) == 2 and page["total"] >= 5 and page["next"]
    assert [i["id"] for i in page["items"]] == ids[::-1][:2]  # newest first
    page2 = api.get(page["next"]).json()
    assert [i["id"] for i in page2["items"]] == ids[::-1][2:4]
    _is_problem(api.get("/v1/runs", params={"limit": 0}), 422)


def test_environments(api):
    items = api.get("/v1/environments").json()["items"]
    ids = {i["id"] for i in items}
    assert {"mars:builtin:reference", "mars:builtin:reference-dust-storm", "uniform"} <= ids


def test_api_key(api_settings):
    with make_client(api_settings, api_key="s3cret") as c:
        assert c.get("/healthz").status_code == 200  # health needs no key
        p = _is_problem(c.get("/v1/runs"), 401)
        assert p["type"].endswith("unauthorized")
        assert "WWW-Authenticate" in c.get("/v1/runs").headers
        _is_problem(c.get("/v1/runs", headers={"X-API-Key": "wrong"}), 401)
        _is_problem(c.post("/v1/runs", json=SMALL, headers={"X-API-Key": "s3cret-but-longer"}), 401)
        assert c.get("/v1/runs", headers={"X-API-Key": "s3cret"}).status_code == 200
        assert c.get("/v1/environments", headers={"X-API-Key": "s3cret"}).status_code == 200


def test_body_size_cap_content_length_and_chunked(api_settings):
    with make_client(api_settings, max_body_bytes=2000) as c:
        before = _queued(api_settings)
        huge = json.dumps({"mission": {"spawn": {"model": "points", "points": [[1.0, 2.0]] * 500}}}).encode()
        _is_problem(c.post("/v1/runs", content=huge, headers={"content-type": "application/json"}), 413)

        def chunks():  # no Content-Length: Transfer-Encoding chunked
            for i in range(0, len(huge), 256):
                yield huge[i:i + 256]

        _is_problem(c.post("/v1/runs", content=chunks(), headers={"content-type": "application/json"}), 413)
        assert _queued(api_settings) == before
        assert c.post("/v1/runs", json={"mission": {"n_rovers": 1, "duration_sols": 0.1}, "seed": 4242}).status_code == 202


def test_active_runs_cap_per_key(api_settings):
    import uuid

    s = {**api_settings, "key_prefix": api_settings["key_prefix"] + "-cap"}
    with make_client(s, max_active_runs_per_key=2) as c:
        for i in range(2):
            assert c.post("/v1/runs", json={"mission": {"n_rovers": 1, "duration_sols": 0.1},
                                            "seed": int(uuid.uuid4().int % 10**9)}).status_code == 202
        r = c.post("/v1/runs", json={"mission": {"n_rovers": 1, "duration_sols": 0.1}, "seed": 3})
        _is_problem(r, 429)
        assert int(r.headers["retry-after"]) > 0


def test_unknown_route_and_method_are_problems(api):
    _is_problem(api.get("/v1/nothing"), 404)
    _is_problem(api.put("/v1/runs"), 405)


def test_readyz_503_when_redis_is_down(api_settings):
    from conftest import free_port

    port = free_port()
    with make_client(api_settings, redis_url=f"redis://127.0.0.1:{port}/0") as c:
        assert c.get("/healthz").status_code == 200
        r = c.get("/readyz")
        p = _is_problem(r, 503)
        assert "redis" in p["detail"].lower() and str(port) not in r.text and "127.0.0.1" not in r.text
        assert int(r.headers["retry-after"]) > 0


def test_labels_are_stored_and_outside_the_dedup_key(api):
    client = api
    body = {"mission": {"n_rovers": 2, "duration_sols": 1}, "seed": 4242, "labels": {"variant": "B", "team": "power"}}
    r = client.post("/v1/runs", json=body)
    assert r.status_code == 202, r.text
    st = client.get(r.headers["Location"]).json()
    assert st["labels"] == {"variant": "B", "team": "power"}
    again = client.post("/v1/runs", json={**body, "labels": {"variant": "C"}})
    assert again.json()["id"] == r.json()["id"] and again.json()["deduplicated"]  # labels are not parameters
    bad = client.post("/v1/runs", json={**body, "labels": {"bad key!": "x"}})
    assert bad.status_code == 422 and bad.headers["content-type"].startswith("application/problem+json")


def test_long_poll_waits_for_the_end_or_the_deadline(api):
    run_id = api.post("/v1/runs", json={"mission": {"n_rovers": 3, "duration_sols": 0.5}, "seed": 77}).json()["id"]
    t = time.monotonic()
    s = api.get(f"/v1/runs/{run_id}", params={"wait_s": 0.6}).json()  # nobody runs it: waits the full time
    assert s["status"] == "queued" and 0.55 <= time.monotonic() - t < 5
    api.delete(f"/v1/runs/{run_id}")
    t = time.monotonic()
    assert api.get(f"/v1/runs/{run_id}", params={"wait_s": 30}).json()["status"] == "canceled"
    assert time.monotonic() - t < 2  # an ended run answers at once
    p = _is_problem(api.get(f"/v1/runs/{run_id}", params={"wait_s": -1}), 422)
    assert "wait_s" in json.dumps(p)


# ---------------------------------------------------------------- typed result (metrics, parameters)

def _every_family_metrics() -> tuple[dict, dict]:
    """(parameters, mission_metrics) of a small synthetic swarm with every family on: targets, a relay
    in range, three sols (complete sols for the power budget), per-rover values on."""
    import dataclasses

    import numpy as np

    from service.store import json_safe
    from sim_core.metrics.config import NetworkConfig, ReachabilityConfig
    from sim_core.metrics.mission import mission_metrics, synthetic_result
    from sim_core.params import from_dict, to_dict

    rng = np.random.default_rng(3)
    n, m = 6, 3 * 148
    lat = np.cumsum(rng.normal(0, 0.01, (n, m)), axis=1) + rng.uniform(-2, 2, (n, 1))
    lon = np.cumsum(rng.normal(0.005, 0.01, (n, m)), axis=1) + rng.uniform(-2, 2, (n, 1))
    lat[2, 150:] = np.nan  # an early end of life: NaN-derived nulls in the output
    p = from_dict({"mission": {"n_rovers": n}})
    p = dataclasses.replace(p, metrics=dataclasses.replace(
        p.metrics, reachability=ReachabilityConfig(targets=((0.0, 0.0, 50.0), (1.0, 1.5, 20.0))),
        network=NetworkConfig(comm_range_km=100.0, relays=((0.0, 0.0),))))
    out = json.loads(json.dumps(json_safe(mission_metrics(synthetic_result(np.arange(m) * 600.0, lat, lon, p)))))
    assert out["telemetry"]["relay_link"] and out["reachability"]["targets"] and out["power"]["by_sol"]["n"]
    return to_dict(p), out


def _succeed(api_settings, run_id: str, metrics: dict) -> None:
    """Finish a queued run in the real store as the aggregation task does (no worker consumes this queue)."""
    from service.store import RunStore

    st = RunStore(api_settings["redis_url"], prefix=api_settings["key_prefix"])
    stats = {"distance_km": {"avg": 1.0, "max": 2.0, "min": 0.5, "std": 0.1, "ci95_low": 0.9, "ci95_high": 1.1, "n": 3}}
    assert st.transition(run_id, "running")
    assert st.transition(run_id, "succeeded", result={"statistics": stats, "metrics": metrics,
                                                      "provenance": {"seed": 11}, "wall_time_s": 0.5})


def test_result_metrics_and_parameters_validate_and_round_trip(api, api_settings):
    from service.models import Metrics, ResultParameters

    params, metrics = _every_family_metrics()
    assert Metrics.model_validate(metrics).model_dump(mode="json") == metrics  # every key typed, none invented
    assert ResultParameters.model_validate(params).model_dump(mode="json") == params

    run_id = api.post("/v1/runs", json={"mission": {"n_rovers": 3, "duration_sols": 0.5}, "seed": 9911}).json()["id"]
    _succeed(api_settings, run_id, metrics)
    r = api.get(f"/v1/runs/{run_id}/result")
    assert r.status_code == 200, r.text  # response validation of a real, every-family output
    body = r.json()
    assert body["metrics"] == metrics
    assert body["parameters"]["mission"]["n_rovers"] == 3 and body["parameters"]["seed"] == 9911
    assert body["parameters"]["metrics"]["power"]["panel_area_m2"] == 2.0  # canonical: defaults filled in


def test_result_of_an_older_or_reduced_record_still_validates(api, api_settings):
    from service.store import RunStore

    run_id = api.post("/v1/runs", json={"mission": {"n_rovers": 3, "duration_sols": 0.5}, "seed": 9912}).json()["id"]
    st = RunStore(api_settings["redis_url"], prefix=api_settings["key_prefix"])
    rec = st.get(run_id)
    # a record written by another code version: a parameter section and metric keys this one lacks,
    # a family missing; a fraction out of its documented bounds would also be returned as stored
    params = {**rec["params"], "retired_section": {"knob": 1}}
    params["rover"] = {k: v for k, v in params["rover"].items() if k != "rolling_friction"}
    old = st.create(owner=rec["owner"], params=params, chunks=rec["chunks"], dedup_key="", rover_sols_total=1.0)
    metrics = {"enabled": True, "n_rovers": 3, "power": {"margin_w": {"n": 2, "avg": 1.5, "median": 1.4},
                                                          "future_metric_wh": [1, None]},
               "timing_s": {"power": 0.1}}
    _succeed(api_settings, old, metrics)
    r = api.get(f"/v1/runs/{old}/result")
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["metrics"] == metrics  # unknown keys kept, absent families absent (not null)
    assert body["parameters"]["retired_section"] == {"knob": 1}
    assert "rolling_friction" not in body["parameters"]["rover"]  # not invented from today's defaults
    disabled = api.post("/v1/runs", json={"mission": {"n_rovers": 3, "duration_sols": 0.5}, "seed": 9913,
                                          "metrics": {"enabled": False}}).json()["id"]
    _succeed(api_settings, disabled, {})
    assert api.get(f"/v1/runs/{disabled}/result").json()["metrics"] == {}


def test_openapi_documents_every_metric_and_parameter_with_its_unit(api):
    from sim_core.metrics import METRICS

    spec = api.app.openapi()
    schemas = spec["components"]["schemas"]

    def resolve(s):
        s = next((x for x in s.get("anyOf", [s]) if x.get("type") != "null"), s)
        return schemas[s["$ref"].rsplit("/", 1)[1]] if "$ref" in s else s

    def field(root: str, path: str) -> dict:
        node = schemas[root]
        for part in path.split("."):
            node = resolve(node)
            if node.get("type") == "array":
                node = resolve(node["items"])
            node = node["properties"][part.removesuffix("[]")]
        return node

    result = schemas["RunResult"]["properties"]
    assert resolve(result["metrics"]) is schemas["Metrics"]
    assert field("Metrics", "power.margin_w")["description"].endswith("[W]")
    assert field("Metrics", "power.margin_w.ci95_low")["description"].endswith("[W]")
    assert field("Metrics", "power.margin_w.n")["description"].endswith("[-]")
    assert field("Metrics", "coverage.global_fraction")["description"].endswith("[-]")
    assert field("Metrics", "coverage.region.fraction")["description"].endswith("[-]")
    assert field("Metrics", "reachability.targets.first_arrival_sols.median")["description"].endswith("[sol]")
    assert field("Metrics", "telemetry.per_rover_summary.generated_bits.avg")["description"].endswith("[bit]")
    by_sol = field("Metrics", "power.by_sol.mean_margin_wh")
    assert by_sol["description"].endswith("[Wh]") and resolve(by_sol)["items"]["anyOf"][0]["type"] == "number"
    for path, info in METRICS.items():  # every catalogue entry is a documented field
        assert field("Metrics", path)["description"].endswith(f"[{info.unit}]"), path
    # parameters: the request's fields, units and bounds, as a response schema
    assert resolve(result["parameters"])["title"] == "ResultParameters"
    mass = field("ResultParameters", "rover.mass_kg")
    assert mass["description"].endswith("[kg]") and mass["exclusiveMinimum"] == 0
    assert field("ResultParameters", "metrics.power.orientation")["enum"] == ["sphere", "tumbling_flat", "horizontal"]
