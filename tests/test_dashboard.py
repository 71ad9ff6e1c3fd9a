"""Dashboard pages and team keys through the ASGI app on real Redis (no browser, no workers).

The browser tests against the live app are in test_dashboard_browser.py.
"""

from __future__ import annotations

import pytest

from conftest import _cleanup, make_client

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
