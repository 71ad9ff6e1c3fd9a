"""Run page sections, compare (baseline, CSV, maps side by side) and the run list (sorting, archive,
delete) in a real headless chromium against the live app (fixtures and helpers of
test_dashboard_browser.py: live uvicorn, the conftest worker processes, real Redis). Screenshots:
tests/artifacts/screenshots/2*-*.png (TUMBLEWEED_SCREENSHOT_DIR overrides)."""

from __future__ import annotations

import csv
import io
import time

import httpx
import pytest
from test_dashboard_browser import (  # noqa: F401 - fixtures
    KEYS,
    SHOTS,
    browser,
    live_app,
    login,
    shot,
    submit,
    wait,
    wait_done,
)

pytestmark = pytest.mark.timeout(240)


def fresh(fn, tries: int = 50):
    """``fn()`` again when the live refresh (every 2 s) replaced an element between finding and using
    it: a StaleElementReferenceException is the page moving on, not a failure."""
    from selenium.common.exceptions import StaleElementReferenceException

    for k in range(tries):
        try:
            return fn()
        except StaleElementReferenceException:
            if k == tries - 1:
                raise
            time.sleep(0.1)


def click(browser, css: str) -> None:
    from selenium.webdriver.common.by import By

    fresh(lambda: browser.find_element(By.CSS_SELECTOR, css).click())

# small runs (a few seconds on the 3 pool processes) with every metric family: landing-site spawn
# (50 x 20 km ellipse at 0 N 0 E) with a reachability target there (some rovers reach it), and two design
# variables that differ between the runs: radius and n_rovers
BASE = {"mission": {"n_rovers": 4, "duration_sols": 2.0, "spawn": {"model": "landing_site"}}, "seed": 21,
        "metrics": {"reachability": {"targets": [[0.0, 0.0, 40.0]]}}}
RUNS = {"a": ("alice", {**BASE, "rover": {"radius_m": 2.5}}),
        "b": ("alice", {**BASE, "rover": {"radius_m": 4.0}}),
        "c": ("bob", {**BASE, "rover": {"radius_m": 2.5}, "mission": {**BASE["mission"], "n_rovers": 3}})}
_ids: dict[str, str] = {}


def _runs(base: str) -> dict[str, str]:
    if not _ids:
        t0 = time.monotonic()
        _ids.update({k: submit(base, body, who) for k, (who, body) in RUNS.items()})
        for i in _ids.values():
            wait_done(base, i)
        print(f"3 runs done in {time.monotonic() - t0:.1f} s")
    return _ids


def _fit_window(drv) -> None:
    h = drv.execute_script("return Math.min(9000, document.documentElement.scrollHeight)")
    drv.set_window_size(1400, max(1000, h))


def _no_overflow(drv) -> None:
    w = drv.execute_script("return [document.documentElement.scrollWidth, document.documentElement.clientWidth]")
    assert w[0] <= w[1] + 1, f"page wider than the window: {w}"


def test_run_page_headlines_sections_and_wilson_intervals(live_app, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    ids = _runs(live_app)
    login(browser, live_app)
    browser.get(f"{live_app}/ui/runs/{ids['a']}")
    heads = wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, "#headlines .headline"), what="headlines")
    caps = [h.find_element(By.CLASS_NAME, "cap").text for h in heads]
    assert caps[:3] == ["mean distance", "mean lifetime", "rovers that moved"], caps
    assert "km" in heads[0].text and "95 %" in heads[0].text and "Wilson" in heads[2].text
    # the headline numbers come before the first section, and only that section is open
    assert heads[0].location["y"] < browser.find_element(By.ID, "sec-statistics").location["y"]
    secs = browser.find_elements(By.CSS_SELECTOR, "details.section[data-section]")
    assert [s.get_attribute("data-section") for s in secs] == ["statistics", "coverage", "reachability", "network",
                                                                "power", "telemetry", "timing"]
    assert [s.get_attribute("open") is not None for s in secs] == [True] + [False] * 6
    shot(browser, "20-run-page")
    browser.find_element(By.ID, "expand-all").click()
    wait(browser, lambda d: all(s.get_attribute("open") is not None
                                for s in d.find_elements(By.CSS_SELECTOR, "details.section")), what="all open")
    _no_overflow(browser)
    for s in secs:  # no empty section; every quantity has its unit cell
        rows = s.find_elements(By.CSS_SELECTOR, "table.metrics tbody tr")
        assert rows, s.get_attribute("id")
        for r in rows:
            if r.get_attribute("data-kind") in ("interval", "scalar"):
                assert r.find_element(By.CSS_SELECTOR, "td.unit").text.strip(), r.get_attribute("data-metric")
    # fractions: Wilson from the count, bounds within [0, 1]; no negative bound anywhere
    wil = browser.find_elements(By.CSS_SELECTOR, 'tr[data-ci="wilson"]')
    assert {r.get_attribute("data-metric") for r in wil} >= {"statistics.fraction_of_rovers_that_moved",
                                                             "metrics.power.negative_margin_fraction",
                                                             "metrics.reachability.targets[0].fraction"}
    for r in browser.find_elements(By.CSS_SELECTOR, "table.metrics td.ci"):
        text = r.text.split(" Wilson")[0]
        if text.startswith("["):
            lo, hi = (float(x.replace("\u2009", "")) for x in text.strip("[]").split(","))  # thin-space thousands
            assert lo >= 0 or "margin" in r.find_element(By.XPATH, "..").get_attribute("data-metric"), text
            if "fraction" in r.find_element(By.XPATH, "..").get_attribute("data-metric"):
                assert 0 <= lo <= hi <= 1, text
    # per-rover values are summarised, not listed
    assert "per_rover.min_margin_wh" in browser.find_element(By.ID, "sec-power").text
    assert "metrics.power.by_sol" in browser.find_element(By.ID, "sec-power").text  # named, in result.json
    for p in browser.find_elements(By.CSS_SELECTOR, "#plots img"):  # lazy: load them for the screenshot
        browser.execute_script("arguments[0].scrollIntoView()", p)
        wait(browser, lambda d, p=p: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", p),
             what=f"plot {p.get_attribute('id')}")
    prov = browser.find_element(By.ID, "provenance").text
    assert "terrain sha256" in prov and "seed" in prov
    _fit_window(browser)
    for s in browser.find_elements(By.CSS_SELECTOR, "details.section"):
        assert s.screenshot(str(SHOTS / f"21-run-{s.get_attribute('id')}.png"))
    browser.set_window_size(1400, 1000)


def test_compare_with_a_chosen_baseline_csv_and_maps(live_app, browser):  # noqa: F811
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import Select

    ids = _runs(live_app)
    browser.get(f"{live_app}/ui/compare?ids={ids['a']},{ids['b']},{ids['c']}")
    assert "(baseline)" in browser.find_element(By.CSS_SELECTOR, "#compare-runs th:nth-child(2)").text
    Select(browser.find_element(By.ID, "baseline-select")).select_by_value(ids["b"])
    wait(browser, lambda d: f"baseline={ids['b']}" in d.current_url, what="baseline reload")
    assert "(baseline)" in browser.find_element(By.CSS_SELECTOR, "#compare-runs th:nth-child(3)").text
    row = browser.find_element(By.CSS_SELECTOR, '#compare-stats tr[data-stat="statistics.distance_km"]')
    cells = row.find_elements(By.TAG_NAME, "td")
    assert cells[0].text == "km" and "Δ" in cells[1].text and "Δ" not in cells[2].text  # b is the baseline
    # the maps side by side: one row, each about a third of the width
    imgs = browser.find_elements(By.CSS_SELECTOR, "#compare-maps img")
    assert len(imgs) == 3
    for i in imgs:
        wait(browser, lambda d, i=i: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 200", i),
             what="map loaded")
    tops = {round(i.location["y"]) for i in imgs}
    width = browser.find_element(By.ID, "compare-maps").size["width"]
    assert len(tops) == 1 and all(i.size["width"] < width / 2.5 for i in imgs), (tops, [i.size for i in imgs])
    _no_overflow(browser)
    href = browser.find_element(By.ID, "compare-csv").get_attribute("href")
    assert f"baseline={ids['b']}" in href
    r = httpx.get(href, headers={"X-API-Key": KEYS["alice"]}, timeout=30)
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    table = list(csv.DictReader(io.StringIO(r.text)))
    dist = next(x for x in table if x["quantity"] == "statistics.distance_km")
    assert dist["unit"] == "km"
    assert float(dist[f"delta {ids['a'][:8]} - {ids['b'][:8]}"]) == pytest.approx(float(dist[ids["a"]]) - float(dist[ids["b"]]))
    assert {x["quantity"] for x in table if x["section"] == "parameters"} == {"rover.radius_m", "mission.n_rovers"}
    shot(browser, "22-compare-baseline")


def test_run_list_sorts_archives_and_deletes(live_app, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    ids = _runs(live_app)
    browser.get(f"{live_app}/ui")

    def mine() -> list[str]:
        return fresh(lambda: [r.get_attribute("data-run") for r in
                              browser.find_elements(By.CSS_SELECTOR, "#run-rows tr[data-run]")
                              if r.get_attribute("data-run") in ids.values()])

    def dist(run_id: str) -> float:
        return fresh(lambda: float(browser.find_element(
            By.CSS_SELECTOR, f'tr[data-run="{run_id}"] td[data-col="distance_km"]').text.replace("\u2009", "")))

    wait(browser, lambda d: len(mine()) == 3, what="the three runs")
    heads = fresh(lambda: [th.text for th in browser.find_elements(By.CSS_SELECTOR, "#runs thead th")])
    assert "radius_m [m]" in " ".join(heads) and "distance [km]" in " ".join(heads) and "moved" in heads, heads
    click(browser, 'th[data-sort="distance_km"] a')
    wait(browser, lambda d: "sort=distance_km" in d.current_url, what="sorted by distance")
    assert fresh(lambda: browser.find_element(By.CSS_SELECTOR, 'th[data-sort="distance_km"]')
                 .get_attribute("aria-sort")) == "descending"
    assert [dist(i) for i in mine()] == sorted((dist(i) for i in mine()), reverse=True)
    click(browser, 'th[data-sort="distance_km"] a')
    wait(browser, lambda d: "dir=asc" in d.current_url, what="ascending")
    assert [dist(i) for i in mine()] == sorted(dist(i) for i in mine())
    browser.execute_script("window.__sorted = 1")  # the live refresh must keep the order (no reload)
    n0 = int(browser.find_element(By.ID, "run-table").get_attribute("data-refresh-count") or 0)
    wait(browser, lambda d: int(d.find_element(By.ID, "run-table").get_attribute("data-refresh-count") or 0) > n0,
         timeout=10, what="a refresh")
    assert [dist(i) for i in mine()] == sorted(dist(i) for i in mine())
    assert browser.execute_script("return window.__sorted") == 1
    # bob's run: alice only reads it
    bob = browser.find_element(By.CSS_SELECTOR, f'tr[data-run="{ids["c"]}"]')
    assert not bob.find_elements(By.CSS_SELECTOR, "[data-archive], [data-purge]")
    assert httpx.put(f"{live_app}/v1/runs/{ids['c']}/archive", headers={"X-API-Key": KEYS["alice"]}).status_code == 403
    shot(browser, "23-run-list-sorted")

    # archive a: gone from the default list, back with the filter
    click(browser, f'tr[data-run="{ids["a"]}"] [data-archive]')
    wait(browser, lambda d: ids["a"] not in mine() and len(mine()) == 2, what="archived run hidden")
    browser.get(f"{live_app}/ui?archived=only")
    row = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, f'tr[data-run="{ids["a"]}"]'), what="archived list")
    assert "archived" in row.text and mine() == [ids["a"]]
    shot(browser, "24-run-list-archived")
    row.find_element(By.CSS_SELECTOR, "[data-archive]").click()  # unarchive
    wait(browser, lambda d: not mine(), what="unarchived")

    # delete b: a dismissed confirmation changes nothing, an accepted one deletes it
    browser.get(f"{live_app}/ui")
    wait(browser, lambda d: len(mine()) == 3, what="list again")
    click(browser, f'tr[data-run="{ids["b"]}"] [data-purge]')
    alert = wait(browser, lambda d: d.switch_to.alert, what="confirm")
    assert "cannot be undone" in alert.text
    alert.dismiss()
    assert ids["b"] in mine()
    click(browser, f'tr[data-run="{ids["b"]}"] [data-purge]')
    wait(browser, lambda d: d.switch_to.alert, what="confirm").accept()
    wait(browser, lambda d: ids["b"] not in mine() and len(mine()) == 2, what="deleted")
    assert httpx.get(f"{live_app}/v1/runs/{ids['b']}", headers={"X-API-Key": KEYS["alice"]}).status_code == 404
    shot(browser, "25-run-list-after-delete")


def test_run_page_archive_button_and_read_only_viewer(live_app, browser):  # noqa: F811
    from selenium.webdriver.common.by import By

    ids = _runs(live_app)
    browser.get(f"{live_app}/ui/runs/{ids['a']}")
    btn = wait(browser, lambda d: d.find_element(By.ID, "archive-btn"), what="archive button")
    assert btn.text == "Archive"
    btn.click()
    wait(browser, lambda d: d.find_elements(By.ID, "archived-badge"), what="archived badge")
    assert browser.find_element(By.ID, "archive-btn").text == "Unarchive"
    browser.find_element(By.ID, "archive-btn").click()
    wait(browser, lambda d: not d.find_elements(By.ID, "archived-badge"), what="unarchived")
    # bob reads alice's run: no archive / delete buttons (and the API would answer 403)
    browser.execute_script(f"document.cookie = 'tw_api_key={KEYS['bob']}; path=/; SameSite=Strict'")
    browser.get(f"{live_app}/ui/runs/{ids['a']}")
    wait(browser, lambda d: "bob" in d.find_element(By.ID, "whoami").text, what="signed in as bob")
    assert not browser.find_elements(By.ID, "archive-btn") and not browser.find_elements(By.ID, "purge-btn")
    assert browser.find_element(By.ID, "clone-link").is_displayed()  # reading and cloning stay open
    shot(browser, "26-run-page-read-only")
    r = httpx.post(f"{live_app}/v1/runs/{ids['a']}/purge", headers={"X-API-Key": KEYS["bob"]}, timeout=30)
    assert r.status_code == 403 and r.json()["title"] == "Not the owner"
    browser.execute_script(f"document.cookie = 'tw_api_key={KEYS['alice']}; path=/; SameSite=Strict'")
