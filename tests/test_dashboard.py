"""Dashboard pages and team keys through the ASGI app on real Redis (no browser, no workers).

The browser tests against the live app are in test_dashboard_browser.py.
"""

from __future__ import annotations

import csv
import io
import json
import re
import uuid

import pytest
from conftest import _cleanup, make_client

from service.dashboard import data

KEYS = "alice:alice-key-1,bob:bob-key-2"
SMALL = {"mission": {"n_rovers": 2, "duration_sols": 0.2}}


@pytest.fixture()
def teams(api_settings):
    s = {**api_settings, "key_prefix": api_settings["key_prefix"] + "-ui"}
    with make_client(s, api_keys=KEYS, api_key="legacy-key") as c:
        yield c
    _cleanup(s["redis_url"], s["key_prefix"], s["queue"])


def test_named_keys_set_the_owner(teams):
    a = teams.post("/v1/runs", json={**SMALL, "seed": 1}, headers={"X-API-Key": "alice-key-1"})
    b = teams.post("/v1/runs", json={**SMALL, "seed": 2}, headers={"X-API-Key": "bob-key-2"})
    legacy = teams.post("/v1/runs", json={**SMALL, "seed": 3}, headers={"X-API-Key": "legacy-key"})
    assert a.status_code == b.status_code == legacy.status_code == 202
    st = teams.app.state.store
    assert st.get(a.json()["id"])["owner"] == "alice"
    assert st.get(b.json()["id"])["owner"] == "bob"
    assert st.get(legacy.json()["id"])["owner"].startswith("key-")  # the single api_key keeps working
    assert teams.get("/v1/runs", headers={"X-API-Key": "carol"}).status_code == 401

    # owner filter and facets on the run list (key from the cookie the login page sets)
    teams.cookies.set("tw_api_key", "bob-key-2")
    page = teams.get("/ui", params={"owner": "alice"})
    assert page.status_code == 200 and "signed in as <b>bob</b>" in page.text
    assert a.json()["id"] in page.text and b.json()["id"] not in page.text
    rows = teams.get("/ui/fragments/runs", params={"owner": "bob"})
    assert b.json()["id"] in rows.text and a.json()["id"] not in rows.text and rows.headers["x-active-runs"] == "1"


def test_pages_need_the_key(teams):
    teams.cookies.clear()
    r = teams.get("/ui/runs/" + "a" * 32, follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"].startswith("/ui/login?next=%2Fui%2Fruns%2F")
    assert teams.get("/ui/login").status_code == 200
    frag = teams.get("/ui/fragments/runs")
    assert frag.status_code == 401 and frag.headers["content-type"].startswith("application/problem+json")
    assert teams.get("/ui/whoami", headers={"X-API-Key": "alice-key-1"}).json() == {"owner": "alice"}
    assert teams.get("/ui/static/dashboard.js").status_code == 200  # static files are public
    assert teams.get("/ui/login", params={"next": "https://evil.example/"}).text.count('data-next="/ui"') == 1


def test_queued_run_page_clone_form_and_problem_pages(teams):
    teams.cookies.set("tw_api_key", "alice-key-1")
    run = teams.post("/v1/runs", json={"mission": {"n_rovers": 5, "duration_sols": 0.3}, "rover": {"mass_kg": 31.5},
                                       "seed": 99}, headers={"X-API-Key": "alice-key-1"}).json()
    page = teams.get(f"/ui/runs/{run['id']}")
    assert page.status_code == 200
    assert 'data-status="queued"' in page.text and "data-refresh-url" in page.text
    assert "Provenance" in page.text and "canonical parameters sha256" in page.text
    form = teams.get(f"/ui/runs/{run['id']}/clone")
    assert form.status_code == 200 and 'data-param="rover.mass_kg"' in form.text and 'value="31.5"' in form.text
    params = teams.get(f"/ui/runs/{run['id']}/parameters.json").json()
    assert params["rover"]["mass_kg"] == 31.5 and params["seed"] == 99
    missing = teams.get("/ui/runs/" + "b" * 32)
    assert missing.status_code == 404 and "Run not found" in missing.text and 'id="problem"' in missing.text
    one = teams.get("/ui/compare", params={"ids": run["id"]})
    assert one.status_code == 422 and "two or more runs" in one.text
    assert teams.get(f"/ui/runs/{run['id']}/result.json").status_code == 409
    assert teams.get("/openapi.json").json()["paths"].keys().isdisjoint({"/ui", "/ui/runs/{run_id}"})


def test_named_keys_setting_is_validated():
    from service.core.config import Settings

    assert Settings(api_keys="a:k1, b.c:k2").named_keys == {"k1": "a", "k2": "b.c"}
    for bad in ("nokey", "a:", "bad name:k", "anonymous:k", "a:k,b:k"):
        with pytest.raises(ValueError):
            Settings(api_keys=bad)


def test_study_filter_lists_the_runs_of_a_study(teams):
    from service.studies import StudyStore

    st = teams.app.state.store
    a = teams.post("/v1/runs", json={**SMALL, "seed": 71}, headers={"X-API-Key": "alice-key-1"}).json()["id"]
    b = teams.post("/v1/runs", json={**SMALL, "seed": 72}, headers={"X-API-Key": "alice-key-1"}).json()["id"]
    ss = StudyStore(st.r, st.p, st.ttl)
    sid, _ = ss.create("alice", {"design": "list"}, 1)
    ss.set_case(sid, 0, {"status": "submitted", "run_id": a})
    teams.cookies.set("tw_api_key", "alice-key-1")
    page = teams.get("/ui", params={"study": sid})
    assert page.status_code == 200 and f'data-study="{sid}"' in page.text
    rows = teams.get("/ui/fragments/runs", params={"study": sid}).text
    assert a in rows and b not in rows
    assert sid[:8] in teams.get(f"/ui/runs/{a}").text


# ---------------------------------------------------------------- run page, compare, run list (issue 17)

def test_wilson_interval_matches_published_values():
    # Newcombe (1998), Stat. Med. 17:857, table I, method 3 (Wilson score, no continuity correction)
    for (k, n), (lo, hi) in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                             (0, 10): (0.0, 0.2775), (5, 10): (0.2366, 0.7634), (10, 10): (0.7225, 1.0)}.items():
        got = data.wilson_interval(k, n)
        assert got == pytest.approx((lo, hi), abs=5e-5), (k, n, got)
    assert data.wilson_interval(0, 0) == (0.0, 1.0)  # no trials: uninformative, still within [0, 1]
    assert data.wilson_interval(3, 3)[1] == 1.0 and data.wilson_interval(0, 3)[0] == 0.0
    lo90, hi90 = data.wilson_interval(5, 10, z=1.645)
    assert 0.2366 < lo90 < 0.5 < hi90 < 0.7634  # a 90 % interval is narrower
    with pytest.raises(ValueError):
        data.wilson_interval(11, 10)


def test_units_come_from_one_lookup():
    u = data.unit_for
    assert (u("statistics.distance_km"), u("rover.radius_m"), u("metrics.power.margin_w")) == ("km", "m", "W")
    assert u("metrics.power.energy_generated_wh_per_sol") == "Wh/sol"  # rates: <num>_per_<den>
    assert u("metrics.telemetry.data_per_km_bits") == "bit/km" and u("metrics.telemetry.backlog_mb") == "MB"
    assert u("statistics.fraction_of_rovers_that_moved") == "fraction" and u("metrics.network.n_snapshots") == "count"
    assert u("metrics.network.summary.lambda2") == "-"  # dimensionless, shown as "1"
    assert data.unit_text("-") == "1" and data.unit_text("") == "—" and data.unit_text("km^2") == "km²"
    # numbers for people: 10 432 km (thin-space thousands), fractions as per cent in the headlines
    assert data.fmt_n(10432.3) == "10\u2009432" and data.fmt_n(0.76721) == "0.7672" and data.fmt_n(3e9) == "3.000e+09"
    assert data.fmt_q(0.8333, "fraction") == "83.3 %" and data.fmt_q(3.3e-4, "fraction") == "0.033 %"


def test_delta_is_relative_only_where_meaningful():
    d = data.delta(204.3, 541.97, "km")
    assert d["text"] == "+337.7 km" and d["rel_text"] == "+165 %" and d["rel"] == pytest.approx(337.67 / 204.3)
    assert data.delta(100, 50)["rel_text"] == "-50 %" and data.delta(100, 50)["text"] == "-50"
    # a baseline ~0 against the value: absolute difference only (this was "+184181 %")
    tiny = data.delta(1e-6, 1.84, "km")
    assert tiny["rel"] is None and tiny["rel_text"] is None and tiny["text"] == "+1.84 km"
    assert data.delta(0.0, 5.0)["rel"] is None
    assert data.delta(2.0, 50.0)["rel_text"] == "×25"  # a factor, not "+2400 %"
    assert data.delta(-1.0, 1.0, "W")["rel"] is None  # across zero: no relative change
    assert data.delta(3.0, 3.0 + 4e-16)["abs"] == 0  # rounding noise is no change
    assert data.delta(1.0, 1.00000001)["rel_text"] == "<0.01 %"
    assert data.delta("a", 1.0) is None and data.delta(None, 1.0) is None


def _result(distance: float, moved: float, n: int, neg: int = 0, rover_sols: int = 8) -> dict:
    """A result shaped as the workers write it (statistics of table 10, power metrics)."""
    s = {"avg": distance, "std": distance, "min": 0.0, "max": 3 * distance, "n": n,
         "ci95_low": distance - 1.2 * distance, "ci95_high": distance * 2.2}  # a normal interval below 0
    return {"statistics": {"distance_km": s, "fraction_of_rovers_that_moved": moved, "total_distance_km": distance * n,
                           "moving_fraction": {"avg": 0.05, "std": 0.1, "min": 0.0, "max": 0.2, "n": n,
                                               "ci95_low": -0.05, "ci95_high": 0.15},
                           "definitions": {"distance_km": "path length [km]"}},
            "metrics": {"enabled": True, "n_rovers": n,
                        "power": {"rover_sols": rover_sols, "negative_margin_count": neg,
                                  "negative_margin_fraction": neg / rover_sols, "negative_margin_ci95_low": -0.1,
                                  "negative_margin_ci95_high": 0.3, "peak_power_w": 80.0,
                                  "per_rover": {"min_margin_wh": [10.0, 20.0, 30.0, 40.0]},
                                  "by_sol": {"sol": [0, 1], "mean_margin_wh": [None, 3.0]}},
                        "timing_s": {"power": 0.1}},
            "provenance": {"seed": 1}, "wall_time_s": 0.5, "rover_steps": 100}


def _succeeded(st, owner: str, params: dict, result: dict) -> str:
    """A finished run record in the real store (the path a worker's aggregation takes)."""
    rid = st.create(owner=owner, params=params, chunks=[(0, result["metrics"]["n_rovers"])],
                    dedup_key=uuid.uuid4().hex, rover_sols_total=1.0)
    assert st.transition(rid, "running") and st.transition(rid, "succeeded", result=result)
    return rid


def _params(radius: float, n: int, seed: int) -> dict:
    return {"rover": {"radius_m": radius, "mass_kg": 20.0}, "mission": {"n_rovers": n}, "seed": seed}


def test_run_page_headlines_sections_units_and_bounded_intervals(teams):
    st = teams.app.state.store
    rid = _succeeded(st, "alice", _params(2.5, 4, 1), _result(10.0, 0.25, 4, neg=0))
    teams.cookies.set("tw_api_key", "alice-key-1")
    html = teams.get(f"/ui/runs/{rid}").text
    # headline numbers first, then the sections in order
    order = [html.index(x) for x in ('id="headlines"', 'id="sec-statistics"', 'id="sec-power"', 'id="sec-timing"',
                                     'id="parameters"', 'id="provenance"')]
    assert order == sorted(order)
    heads = html[html.index('id="headlines"'):html.index('id="toc"')]
    assert "mean distance" in heads and "<b>10</b>" in heads and ">km<" in heads and "25 %" in heads
    # the fraction of rovers that moved: Wilson from 1 of 4, not a value in the n column
    row = re.search(r'<tr data-metric="statistics.fraction_of_rovers_that_moved".*?</tr>', html, re.DOTALL).group(0)
    lo, hi = data.wilson_interval(1, 4)
    assert 'data-ci="wilson"' in row and f"[{data.fmt(lo)}, {data.fmt(hi)}]" in row and "1/4" in row
    # a scalar is a value with its unit
    tot = re.search(r'<tr data-metric="statistics.total_distance_km".*?</tr>', html, re.DOTALL).group(0)
    assert "<b>40</b>" in tot and ">km<" in tot and 'data-kind="scalar"' in tot
    # no negative bound for a distance (every sample >= 0) nor for a fraction
    for name in ("statistics.distance_km", "statistics.moving_fraction", "metrics.power.negative_margin_fraction"):
        r = re.search(rf'<tr data-metric="{re.escape(name)}".*?</tr>', html, re.DOTALL).group(0)
        ci = re.search(r'class="num ci"[^>]*>\[([^,]+), ([^\]]+)\]', r)
        assert ci and float(ci.group(1)) >= 0 and float(ci.group(2)) <= (1 if "fraction" in name else 1e9), (name, r)
    neg = re.search(r'<tr data-metric="metrics.power.negative_margin_fraction".*?</tr>', html, re.DOTALL).group(0)
    assert f"[0, {data.fmt(data.wilson_interval(0, 8)[1])}]" in neg and "0/8" in neg
    # per-rover lists summarised, by-sol series not dumped (named, with the JSON download)
    pr = re.search(r'<tr data-metric="metrics.power.per_rover.min_margin_wh".*?</tr>', html, re.DOTALL).group(0)
    assert "<b>25</b>" in pr and "10 – 40" in pr and "[10.0, 20.0" not in html
    assert "metrics.power.by_sol" in html and f"/ui/runs/{rid}/result.json" in html
    assert html.count('data-metric="metrics.power.negative_margin_ci95_low"') == 0  # folded into the Wilson row
    assert 'id="archive-btn"' in html and 'id="purge-btn"' in html  # alice owns it
    teams.cookies.set("tw_api_key", "bob-key-2")
    other = teams.get(f"/ui/runs/{rid}").text
    assert 'id="archive-btn"' not in other and 'id="purge-btn"' not in other  # bob may only read it


def test_compare_baseline_deltas_and_csv(teams):
    st = teams.app.state.store
    a = _succeeded(st, "alice", _params(2.5, 4, 1), _result(10.0, 0.25, 4))
    b = _succeeded(st, "alice", _params(4.0, 4, 1), _result(30.0, 0.75, 4))
    c = _succeeded(st, "bob", _params(4.0, 8, 2), _result(1e-7, 0.0, 8))
    teams.cookies.set("tw_api_key", "alice-key-1")
    page = teams.get("/ui/compare", params={"ids": f"{a},{b},{c}", "baseline": b[:8]})
    assert page.status_code == 200
    html = page.text
    assert re.search(rf'<option value="{b}" selected>', html)
    row = re.search(r'<tr data-stat="statistics.distance_km".*?</tr>', html, re.DOTALL).group(0)
    assert "Δ -20 km" in row and "(-66.7 %)" in row  # a against b
    assert "Δ -30 km" in row and "(-100 %)" in row
    # against a baseline ~0 (c: 1e-7 km) a relative change means nothing: the difference in km only
    row = re.search(r'<tr data-stat="statistics.distance_km".*?</tr>',
                    teams.get("/ui/compare", params={"ids": f"{a},{b},{c}", "baseline": c}).text, re.DOTALL).group(0)
    assert "Δ +10 km</span></div>" in row and "Δ +30 km</span></div>" in row and "%" not in row
    assert html.count('class="plot" src="/ui/runs/') == 0 and html.count("no map (succeeded)") == 3  # no map files here
    assert teams.get("/ui/compare", params={"ids": f"{a},{b}", "baseline": "0" * 8}).status_code == 422

    r = teams.get("/ui/compare.csv", params={"ids": f"{a},{b},{c}", "baseline": b})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    head = list(rows[0].keys())
    assert head[:6] == ["section", "quantity", "unit", a, b, c]
    assert head[6:] == [f"delta {a[:8]} - {b[:8]}", f"rel {a[:8]} - {b[:8]}", f"delta {c[:8]} - {b[:8]}",
                        f"rel {c[:8]} - {b[:8]}"]
    by = {x["quantity"]: x for x in rows}
    d = by["statistics.distance_km"]
    assert d["unit"] == "km" and float(d[a]) == 10.0 and float(d[b]) == 30.0
    assert float(d[f"delta {a[:8]} - {b[:8]}"]) == -20.0 and float(d[f"rel {a[:8]} - {b[:8]}"]) == pytest.approx(-2 / 3)
    assert float(d[f"rel {c[:8]} - {b[:8]}"]) == pytest.approx(-1.0)
    back = {x["quantity"]: x for x in csv.DictReader(io.StringIO(
        teams.get("/ui/compare.csv", params={"ids": f"{a},{b},{c}", "baseline": c}).text))}["statistics.distance_km"]
    assert float(back[f"delta {a[:8]} - {c[:8]}"]) == pytest.approx(10.0)
    assert back[f"rel {a[:8]} - {c[:8]}"] == ""  # against a baseline ~0: not meaningful, left empty
    assert by["rover.radius_m"]["section"] == "parameters" and by["rover.radius_m"]["unit"] == "m"
    assert by["statistics.fraction_of_rovers_that_moved"]["unit"] == "fraction"
    assert "rover.mass_kg" not in by  # equal parameters are not repeated
    assert teams.get("/ui/compare.csv", params={"ids": a}).status_code == 422
    # a run without a result yet compares too: empty cells, no deltas, no map
    q = teams.post("/v1/runs", json={**SMALL, "seed": 77}, headers={"X-API-Key": "alice-key-1"}).json()["id"]
    mixed = teams.get("/ui/compare", params={"ids": f"{a},{q}"})
    assert mixed.status_code == 200 and "no map (queued)" in mixed.text
    rows = list(csv.DictReader(io.StringIO(teams.get("/ui/compare.csv", params={"ids": f"{a},{q}"}).text)))
    dist = next(x for x in rows if x["quantity"] == "statistics.distance_km")
    assert float(dist[a]) == 10.0 and dist[q] == "" and dist[f"delta {q[:8]} - {a[:8]}"] == ""


def _order(html: str, ids: list[str]) -> list[str]:
    return [m for m in re.findall(r'<tr data-run="([0-9a-f]{32})"', html) if m in ids]


def test_run_list_sorts_and_shows_design_and_metric_columns(teams):
    st = teams.app.state.store
    ids = [_succeeded(st, "alice", _params(r, n, 7), _result(dist, moved, n))
           for r, n, dist, moved in ((2.5, 4, 5.0, 0.5), (4.0, 8, 50.0, 1.0), (3.0, 4, 20.0, 0.25))]
    teams.cookies.set("tw_api_key", "alice-key-1")
    frag = teams.get("/ui/fragments/runs", params={"label": ""}).text
    # the parameters that differ between the listed runs are columns, with their units
    assert 'data-sort="p:rover.radius_m"' in frag and "radius_m [m]" in frag and 'data-sort="p:mission.n_rovers"' in frag
    assert 'data-sort="p:rover.mass_kg"' not in frag  # the same for all: no column
    assert _order(teams.get("/ui/fragments/runs", params={"sort": "distance_km"}).text, ids) == [ids[1], ids[2], ids[0]]
    assert _order(teams.get("/ui/fragments/runs", params={"sort": "distance_km", "dir": "asc"}).text, ids) == \
        [ids[0], ids[2], ids[1]]
    assert _order(teams.get("/ui/fragments/runs", params={"sort": "p:rover.radius_m"}).text, ids) == [ids[0], ids[2], ids[1]]
    assert _order(teams.get("/ui/fragments/runs", params={"sort": "fraction_moved"}).text, ids) == [ids[1], ids[0], ids[2]]
    assert _order(teams.get("/ui/fragments/runs", params={"sort": "created"}).text, ids) == ids[::-1]  # newest first
    assert teams.get("/ui/fragments/runs", params={"sort": "bogus"}).status_code == 422
    page = teams.get("/ui", params={"sort": "distance_km"}).text
    assert 'aria-sort="descending"' in page and "sort=distance_km&amp;dir=asc" in page  # a second click reverses
    row = re.search(rf'<tr data-run="{ids[1]}".*?</tr>', page, re.DOTALL).group(0)
    assert 'data-col="distance_km">50<' in row and "100 %" in row  # key-metric columns


def test_sort_rows_puts_missing_values_last():
    rows = [{"status": s, "created_at": t, "metrics": {"distance_km": d}, "_flat": {}}
            for s, t, d in (("succeeded", 1, 3.0), ("running", 2, None), ("failed", 3, 1.0))]
    for desc in (True, False):
        assert data.sort_rows(rows, "distance_km", desc)[-1]["status"] == "running"
    assert [r["status"] for r in data.sort_rows(rows, "status")] == ["running", "failed", "succeeded"]


def test_archive_is_owner_only_and_hides_the_run(api_settings):
    s = {**api_settings, "key_prefix": api_settings["key_prefix"] + "-arch"}
    with make_client(s, api_keys=KEYS + ",root:root-key", admin_owners="root") as c:
        st = c.app.state.store
        mine = _succeeded(st, "alice", _params(2.5, 4, 1), _result(1.0, 1.0, 4))
        bobs = _succeeded(st, "bob", _params(3.0, 4, 1), _result(2.0, 1.0, 4))
        alice, bob, root = ({"X-API-Key": k} for k in ("alice-key-1", "bob-key-2", "root-key"))
        assert c.put(f"/v1/runs/{mine}/archive", headers=bob).status_code == 403  # a reader may not
        assert c.delete(f"/v1/runs/{mine}/archive", headers=bob).status_code == 403
        assert c.post(f"/v1/runs/{mine}/purge", headers=bob).status_code == 403
        assert c.put(f"/v1/runs/{mine}/archive").status_code == 401
        assert c.put(f"/v1/runs/{'c' * 32}/archive", headers=alice).status_code == 404
        r = c.put(f"/v1/runs/{mine}/archive", headers=alice)
        assert r.status_code == 200 and r.json()["id"] == mine and st.archived(mine)
        assert c.put(f"/v1/runs/{bobs}/archive", headers=root).status_code == 200  # an admin may
        c.cookies.set("tw_api_key", "alice-key-1")
        assert _order(c.get("/ui/fragments/runs").text, [mine, bobs]) == []  # hidden by default
        assert _order(c.get("/ui/fragments/runs", params={"archived": "show"}).text, [mine, bobs]) == [bobs, mine]
        only = c.get("/ui/fragments/runs", params={"archived": "only"}).text
        assert 'data-archived="true"' in only and "unarchive" in only
        # buttons only on the runs alice may change
        assert re.search(rf'<tr data-run="{mine}".*?data-purge="{mine}"', only, re.DOTALL)
        bob_row = re.search(rf'<tr data-run="{bobs}".*?</tr>', only, re.DOTALL).group(0)
        assert "data-purge=" not in bob_row and "data-archive=" not in bob_row
        assert c.delete(f"/v1/runs/{mine}/archive", headers=alice).status_code == 200 and not st.archived(mine)
        assert _order(c.get("/ui/fragments/runs").text, [mine, bobs]) == [mine]
        assert st.get(mine)["result"]["statistics"]["distance_km"]["avg"] == 1.0  # archiving changes nothing else
        assert json.loads(c.get(f"/ui/runs/{mine}/result.json").text)["id"] == mine
    _cleanup(s["redis_url"], s["key_prefix"], s["queue"])


def test_partial_statistics_of_a_running_run_have_units_and_no_negative_bound(teams):
    from service._sim_adapter import PARTIAL_QUANTITIES

    teams.cookies.set("tw_api_key", "alice-key-1")
    rid = teams.post("/v1/runs", json={**SMALL, "seed": 5}, headers={"X-API-Key": "alice-key-1"}).json()["id"]
    st = teams.app.state.store
    # one chunk finished: (n, mean, M2) per quantity as a worker stores it; a wide spread over 2 rovers
    # puts the normal interval's lower end below 0
    st.put_summary(rid, 0, {q: [2, 1.0, 8.0] for q in PARTIAL_QUANTITIES})
    frag = teams.get(f"/ui/fragments/runs/{rid}/status").text
    row = re.search(r'<tr data-metric="distance_km".*?</tr>', frag, re.DOTALL).group(0)
    assert ">km<" in row and "<b>1</b>" in row
    assert re.search(r'class="num ci"[^>]*>\[0, ', row), row  # clipped at 0: a distance is never negative
    assert ">m/s<" in re.search(r'<tr data-metric="max_speed_ms".*?</tr>', frag, re.DOTALL).group(0)


def test_many_differing_parameters_stay_within_three_columns(teams):
    st = teams.app.state.store
    p = [{"rover": {"radius_m": r, "mass_kg": m, "drag_coefficient": cd}, "mission": {"n_rovers": 4},
          "numerics": {"dt_s": dt}, "guidance": {"day_end_h": h}, "seed": 3}
         for r, m, cd, dt, h in ((2.5, 20.0, 1.3, 2.0, 18.0), (3.0, 25.0, 1.1, 5.0, 17.0))]
    ids = [_succeeded(st, "alice", q, _result(5.0, 1.0, 4)) for q in p]
    teams.cookies.set("tw_api_key", "alice-key-1")
    frag = teams.get("/ui/fragments/runs").text
    # schema order, three columns; the further differing parameters go into the "more" cell
    assert re.findall(r'data-sort="p:([\w.]+)"', frag) == ["rover.mass_kg", "rover.radius_m", "rover.drag_coefficient"]
    row = re.search(rf'<tr data-run="{ids[1]}".*?</tr>', frag, re.DOTALL).group(0)
    # the fourth and fifth (numerics.dt_s, guidance.day_end_h) in the compact "more" cell, all in its tooltip
    assert 'title="numerics.dt_s = 5; guidance.day_end_h = 17">dt_s=5 +1</span>' in row
