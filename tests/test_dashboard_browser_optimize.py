"""The study page of an optimisation in a real headless chromium (fixtures of test_dashboard_browser.py:
live uvicorn, the conftest workers, real Redis): the Pareto and convergence plots render, the front
table lists the API's front with intervals and the recommendation, and its "compare" and "run in
full" actions open the runs. A screenshot goes to the test's tmp dir (and tests/artifacts/screenshots/)."""

from __future__ import annotations

import shutil

import httpx
import pytest

from test_dashboard_browser import KEYS, browser, live_app, login, shot, wait, wait_done  # noqa: F401 - fixtures

pytestmark = pytest.mark.timeout(300)

STUDY = {"name": "radius-mass-optimisation",
         "base": {"mission": {"n_rovers": 6, "duration_sols": 4}, "metrics": {"enabled": False}, "seed": 8},
         "factors": [{"name": "rover.radius_m", "range": [1.5, 4.5]}, {"name": "rover.mass_kg", "range": [8, 30]}],
         "design": {"type": "optimize",
                    "objectives": [{"path": "statistics.distance_km.avg", "sense": "maximize"},
                                   {"path": "statistics.max_speed_ms.avg", "sense": "minimize"}],
                    "constraints": ["statistics.moving_fraction.avg >= 0.2"],
                    "budget": {"cases": 10}, "batch": 3, "reevaluate_max": 2, "reevaluate_rovers": 12},
         "seed": 2}


def test_optimisation_page_plots_front_compare_and_run_in_full(live_app, browser, tmp_path):  # noqa: F811
    from selenium.webdriver.common.by import By

    from service.dashboard.data import fmt

    login(browser, live_app)
    hdr = {"X-API-Key": KEYS["alice"]}
    r = httpx.post(live_app + "/v1/studies", json=STUDY, headers=hdr, timeout=30)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    browser.get(f"{live_app}/ui/studies/{sid}")
    assert browser.find_element(By.ID, "study-name").text == "radius-mass-optimisation"
    problem = browser.find_element(By.ID, "opt-problem").text
    assert "maximize statistics.distance_km.avg [km]" in problem and "minimize statistics.max_speed_ms.avg" in problem
    assert "statistics.moving_fraction.avg >= 0.2" in problem and "10 evaluations" in problem
    badge = wait(browser, lambda d: d.find_element(By.ID, "study-status").get_attribute("data-status") == "succeeded"
                 and d.find_element(By.ID, "study-status"), timeout=180, what="optimisation succeeded")
    assert badge.text == "succeeded"
    o = httpx.get(f"{live_app}/v1/studies/{sid}/result", headers=hdr, timeout=30).json()["optimization"]
    # both plots render (drawn on their first request)
    imgs = {i.get_attribute("data-plot"): i for i in browser.find_elements(By.CSS_SELECTOR, ".opt-plots img")}
    assert set(imgs) == {"pareto.png", "convergence.png"}
    for name, img in imgs.items():
        wait(browser, lambda d, i=img: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 300", i),
             timeout=60, what=f"plot {name}")
    assert not browser.find_elements(By.CSS_SELECTOR, "#study-analysis")  # no DOE sensitivity section here
    # the front table: the API's front, each objective with its interval, the recommendation marked
    rows = browser.find_elements(By.CSS_SELECTOR, "#front-table tbody tr")
    assert [int(tr.get_attribute("data-case")) for tr in rows] == [p["index"] for p in o["front"]]
    heads = [th.text for th in browser.find_elements(By.CSS_SELECTOR, "#front-table thead th")]
    assert heads == ["case", "rover.radius_m [m]", "rover.mass_kg [kg]", "maximize statistics.distance_km.avg [km]",
                     "minimize statistics.max_speed_ms.avg [m/s]", "rovers", "run in full", "compare"]
    for tr, p in zip(rows, o["front"]):
        cells = [td.text for td in tr.find_elements(By.TAG_NAME, "td")]
        lo, hi = p["intervals"]["statistics.distance_km.avg"]
        assert cells[3] == f"{fmt(p['responses']['statistics.distance_km.avg'])} [{fmt(lo)}, {fmt(hi)}]", cells
        assert cells[5] == ("12" if p["reevaluated"] else "6"), cells
    rec = browser.find_element(By.CSS_SELECTOR, "#front-table tr.recommended")
    assert int(rec.get_attribute("data-case")) == o["recommended"]["index"]
    assert "recommended" in rec.text
    assert browser.find_element(By.ID, "recommended").get_attribute("data-case") == str(o["recommended"]["index"])
    path = shot(browser, "14-optimize-study")
    mine = tmp_path / "optimize-study.png"
    shutil.copy(path, mine)
    print("screenshot:", mine, path)
    assert mine.stat().st_size > 20_000
    # compare two front points: each runs in full, then the compare page opens with both runs
    assert len(rows) >= 2, o["front"]
    boxes = browser.find_elements(By.CSS_SELECTOR, "#front-table [data-compare-case]")
    btn = browser.find_element(By.ID, "front-compare")
    assert not btn.is_enabled()
    boxes[0].click()
    boxes[1].click()
    assert btn.is_enabled()
    btn.click()
    wait(browser, lambda d: "/ui/compare?ids=" in d.current_url, timeout=60, what="compare page")
    ids = browser.current_url.split("ids=", 1)[1].split("&")[0].split(",")
    assert len(ids) == 2
    # a re-evaluated point runs as its re-evaluation (more rovers: the numbers the front reports)
    run_of = {p["index"]: next((e["index"] for e in o["evaluations"] if e["reevaluation_of"] == p["index"]), p["index"])
              if p["reevaluated"] else p["index"] for p in o["front"]}
    labels = [httpx.get(f"{live_app}/v1/runs/{i}", headers=hdr, timeout=30).json()["labels"] for i in ids]
    assert labels == [{"study": sid, "study_case": str(run_of[p["index"]])} for p in o["front"][:2]]
    assert any(p["reevaluated"] for p in o["front"]), o["front"]
    shot(browser, "15-optimize-compare")
    # back on the study page the compared points link their runs; "run in full" of another one opens its run
    browser.get(f"{live_app}/ui/studies/{sid}")
    first = o["front"][0]["index"]
    wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, f'#front-table tr[data-case="{first}"] a[href="/ui/runs/{ids[0]}"]'),
         what="front row links its run")
    wait_done(live_app, ids[0])
    run = httpx.get(f"{live_app}/v1/runs/{ids[0]}/result", headers=hdr, timeout=30).json()
    want = o["front"][0]["responses"]["statistics.distance_km.avg"]
    assert run["statistics"]["distance_km"]["avg"] == want  # the full run reproduces the front's number
    more = browser.find_elements(By.CSS_SELECTOR, "#front-table [data-run-case]")
    assert len(more) == len(o["front"]) - 2
    if more:
        case = more[0].find_element(By.XPATH, "./ancestor::td").get_attribute("data-run-of")
        more[0].click()
        wait(browser, lambda d: "/ui/runs/" in d.current_url, what="the point's run page")
        run = httpx.get(browser.current_url.replace("/ui/runs/", "/v1/runs/"), headers=hdr, timeout=30).json()
        assert run["labels"] == {"study": sid, "study_case": case}
