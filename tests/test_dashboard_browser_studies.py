"""The study page and the offline API docs in a real headless chromium (the fixtures and helpers of
test_dashboard_browser.py: live uvicorn, the conftest workers, real Redis). Screenshots go to
tests/artifacts/screenshots/ (10-*, 11-*, 12-*)."""

from __future__ import annotations

import time

import httpx
import pytest

from test_dashboard_browser import KEYS, browser, live_app, login, shot, wait  # noqa: F401 - fixtures

pytestmark = pytest.mark.timeout(300)

STUDY = {"name": "radius-mass-screening",
         "base": {"mission": {"n_rovers": 4, "duration_sols": 1.0}, "metrics": {"enabled": False}, "seed": 8,
                  "guidance": {"stop_at_night": True}},
         "factors": [{"name": "rover.radius_m", "levels": [2.0, 3.0, 4.0]}, {"name": "rover.mass_kg", "levels": [10, 25]},
                     {"name": "guidance.day_end_h", "levels": [5.0, 18.0]}],
         "design": {"type": "full_factorial"}, "batch_cases": 2,
         "responses": ["statistics.distance_km.avg", {"name": "vmax", "path": "statistics.max_speed_ms.max"}]}


def test_study_page_progress_table_sorting_and_plots(live_app, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    login(browser, live_app)
    r = httpx.post(live_app + "/v1/studies", json=STUDY, headers={"X-API-Key": KEYS["alice"]}, timeout=30)
    assert r.status_code == 202, r.text
    sid = r.json()["id"]
    browser.get(f"{live_app}/ui/studies/{sid}")
    assert browser.find_element(By.ID, "study-name").text == "radius-mass-screening"
    first = browser.find_element(By.ID, "study-status").text
    # the page follows the study live and reloads itself when it ends
    badge = wait(browser, lambda d: d.find_element(By.ID, "study-status").get_attribute("data-status") == "succeeded"
                 and d.find_element(By.ID, "study-status"), timeout=180, what="study succeeded")
    print("status first seen:", first, "-> final:", badge.text)
    # day_end_h 5 < day_start 8 with night stops: half the cases fail and the status says so
    assert badge.text == "succeeded, 6 of 12 cases failed"
    assert "s-partial" in badge.get_attribute("class").split()
    heads = [th.text for th in browser.find_elements(By.CSS_SELECTOR, "#case-table thead th")]
    assert heads[:6] == ["case", "rover.radius_m [m]", "rover.mass_kg [kg]", "guidance.day_end_h [h]",
                         "statistics.distance_km.avg [km]", "vmax [m/s]"]
    for img in browser.find_elements(By.CSS_SELECTOR, ".study-plots img"):
        wait(browser, lambda d, i=img: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 300", i),
             what=f"plot {img.get_attribute('src')}")
    assert len(browser.find_elements(By.CSS_SELECTOR, ".study-plots img")) == 3
    shot(browser, "10-study-page")

    def column(k):
        return [tr.find_elements(By.TAG_NAME, "td")[k].text for tr in browser.find_elements(By.CSS_SELECTOR, "#case-table tbody tr")]

    th = browser.find_element(By.CSS_SELECTOR, '#case-table th[data-col="4"]')
    th.click()
    th.click()  # second click: descending
    assert th.get_attribute("aria-sort") == "descending"
    vals = column(4)
    nums = [float(v.split()[0]) for v in vals if v not in ("—", "")]
    assert len(nums) == 6 and nums == sorted(nums, reverse=True), vals
    assert vals[6:] == ["—"] * 6  # failed cases (no value) sort last
    status = column(heads.index("status"))
    assert status[:6] == ["succeeded"] * 6
    assert all(x == "failed guidance.day_end_h: must be after guidance.day_start_h (8.0 h)" for x in status[6:]), status
    shot(browser, "11-study-sorted")
    browser.find_element(By.CSS_SELECTOR, '#case-table th[data-col="0"]').click()
    assert column(0) == [str(i) for i in range(12)]
    # the run list lists the study by name with the honest status; its link opens the page
    browser.get(f"{live_app}/ui")
    link = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, f'tr[data-study="{sid}"] a.study-link'), what="study row")
    assert link.text == "radius-mass-screening"
    assert "6 of 12 cases failed" in browser.find_element(By.CSS_SELECTOR, f'tr[data-study="{sid}"] .badge').text
    link.click()
    wait(browser, lambda d: d.current_url.endswith(f"/ui/studies/{sid}"), what="study page from the list")
    # a batched case run in full: the button posts it and opens its run page; the table then links the run
    btn = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, '#case-table tr[data-status="succeeded"] [data-run-case]'),
               what="run-in-full button")
    case = btn.find_element(By.XPATH, "./ancestor::tr").get_attribute("data-case")
    btn.click()
    wait(browser, lambda d: "/ui/runs/" in d.current_url, what="the case's run page")
    run_id = browser.current_url.rstrip("/").split("/")[-1]
    run = httpx.get(f"{live_app}/v1/runs/{run_id}", headers={"X-API-Key": KEYS["alice"]}, timeout=30).json()
    assert run["labels"] == {"study": sid, "study_case": case}
    browser.get(f"{live_app}/ui/studies/{sid}")
    wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, f'#case-table tr[data-case="{case}"] a[href="/ui/runs/{run_id}"]'),
         what="the case links its run")
    assert len(browser.find_elements(By.CSS_SELECTOR, "#case-table [data-run-case]")) == 5  # the other succeeded cases
    shot(browser, "13-study-case-run-link")
    # in the run list the case's run shows the case's factor values
    browser.get(f"{live_app}/ui")
    cell = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, f'tr[data-run="{run_id}"] td.factors'), what="factors cell")
    row = next(x for x in httpx.get(f"{live_app}/v1/studies/{sid}/result", headers={"X-API-Key": KEYS["alice"]},
                                    timeout=30).json()["table"] if str(x["case"]) == case)
    assert f"radius_m={row['factors']['rover.radius_m']:g}" in cell.text, cell.text


def test_docs_and_redoc_render_from_packaged_assets(live_app, browser):  # noqa: F811
    """/docs and /redoc render with every resource from the service itself (no CDN reachable here)."""
    from selenium.webdriver.common.by import By

    for path, ready, name in (("/docs", ".swagger-ui .info .title", "12-docs"),
                              ("/redoc", ".menu-content li", "12-redoc")):
        browser.get(live_app + path)
        el = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, ready), timeout=60, what=f"{path} rendered")
        time.sleep(0.5)
        # scripts, styles and the OpenAPI document all come from the service (Redoc's footer logo
        # is an <img> on cdn.redoc.ly: it fails to load offline and nothing else depends on it)
        urls = browser.execute_script("return performance.getEntriesByType('resource')"
                                      ".filter(e => e.initiatorType !== 'img').map(e => e.name)")
        assert urls and all(u.startswith(live_app) for u in urls), urls
        assert any(u.endswith("/openapi.json") for u in urls), urls
        text = browser.find_element(By.TAG_NAME, "body").text
        assert "Tumbleweed viewpoint service" in text and el.is_displayed()
        shot(browser, name)
