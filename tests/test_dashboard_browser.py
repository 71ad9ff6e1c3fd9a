"""The dashboard in a real headless browser (Debian's chromium + chromedriver, via selenium) against
the live app: a uvicorn subprocess on loopback, the real Celery worker processes of conftest and the
real Redis. Screenshots of every page go to tests/artifacts/screenshots/ (override with
TUMBLEWEED_SCREENSHOT_DIR).

Needs ``apt-get install -y chromium chromium-driver``: without them the tests fail (they do not skip).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

import httpx
import pytest

from conftest import ROOT, live_uvicorn, service_env

pytestmark = pytest.mark.timeout(240)

KEYS = {"alice": "alice-ui-key", "bob": "bob-ui-key"}
SHOTS = Path(os.environ.get("TUMBLEWEED_SCREENSHOT_DIR", ROOT / "tests" / "artifacts" / "screenshots"))
CHROMIUM = os.environ.get("TUMBLEWEED_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("TUMBLEWEED_CHROMEDRIVER", "/usr/bin/chromedriver")
# long enough (several seconds on 3 pool processes) to watch progress; chunk_rovers=4, batch_rovers=1
SLOW = {"mission": {"n_rovers": 12, "duration_sols": 300, "lifetime": {"model": "fixed", "mean_sols": 300}},
        "numerics": {"dt_s": 2.0, "output_interval_s": 7200.0}, "seed": 4711}
_state: dict[str, str] = {}


@pytest.fixture(scope="module")
def live_app(worker_settings, workers, tmp_path_factory):
    """``uvicorn service.main:app`` on a free loopback port, on the workers' Redis prefix and queue."""
    env = service_env(**worker_settings, api_keys=",".join(f"{n}:{k}" for n, k in KEYS.items()),
                      warm_environment="false")
    with live_uvicorn(env, tmp_path_factory.mktemp("uvicorn") / "uvicorn.log") as base:
        yield base


@pytest.fixture(scope="module")
def browser():
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (os.path.exists(p) or shutil.which(p))]
    if missing:
        pytest.fail(f"the dashboard browser tests need Debian's chromium and chromedriver ({', '.join(missing)} "
                    "missing): apt-get install -y chromium chromium-driver")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="tw-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
              "--disable-background-networking", "--disable-component-update", "--disable-sync",
              "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1400,1000"):
        opts.add_argument(a)
    drv = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
    drv.set_page_load_timeout(30)
    SHOTS.mkdir(parents=True, exist_ok=True)
    try:
        yield drv
    finally:
        drv.quit()
        shutil.rmtree(profile, ignore_errors=True)


def shot(drv, name: str) -> Path:
    """Full-page screenshot (the window is stretched to the page height first)."""
    h = drv.execute_script("return Math.min(6000, document.documentElement.scrollHeight)")
    drv.set_window_size(1400, max(1000, h))
    path = SHOTS / f"{name}.png"
    assert drv.save_screenshot(str(path)), path
    drv.set_window_size(1400, 1000)
    return path


def wait(drv, cond, timeout: float = 30, what: str = "condition"):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        try:
            v = cond(drv)
        except Exception:  # noqa: BLE001 - element not there yet, stale after a refresh
            v = None
        if v:
            return v
        time.sleep(0.1)
    shot(drv, f"timeout-{what.replace(' ', '-')}")
    raise AssertionError(f"timed out after {timeout} s waiting for {what}; page: {drv.current_url}")


def submit(base: str, body: dict, who: str = "alice") -> str:
    r = httpx.post(base + "/v1/runs", json=body, headers={"X-API-Key": KEYS[who]}, timeout=30)
    assert r.status_code == 202, r.text
    return r.json()["id"]


def settled(drv, what: str = "the live page's last reload"):
    """Wait until the page has stopped refreshing itself. A live run or study page reloads once
    when its run ends; a reload that races a ``drv.get`` can win, and the browser stays put."""
    from selenium.webdriver.common.by import By

    wait(drv, lambda d: not d.find_elements(By.CSS_SELECTOR, "[data-reload-on-terminal]"), what=what)


def wait_done(base: str, run_id: str, timeout: float = 120) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        s = httpx.get(f"{base}/v1/runs/{run_id}", headers={"X-API-Key": KEYS["alice"]}, timeout=30).json()
        if s["status"] in ("succeeded", "failed", "canceled"):
            assert s["status"] == "succeeded", s
            return s
        time.sleep(0.2)
    raise TimeoutError(run_id)


def login(drv, base: str, who: str = "alice") -> None:
    from selenium.webdriver.common.by import By

    drv.get(base + "/ui")  # no key yet: redirected to the login page
    wait(drv, lambda d: "/ui/login" in d.current_url, what="login redirect")
    drv.find_element(By.ID, "api-key").send_keys("wrong-key")
    drv.find_element(By.CSS_SELECTOR, "#login-form button").click()
    err = wait(drv, lambda d: d.find_element(By.ID, "login-error").is_displayed()
               and d.find_element(By.ID, "login-error"), what="login problem")
    assert "401" in err.text and "Unauthorized" in err.text
    shot(drv, "00-login-problem")
    box = drv.find_element(By.ID, "api-key")
    box.clear()
    box.send_keys(KEYS[who])
    drv.find_element(By.CSS_SELECTOR, "#login-form button").click()
    wait(drv, lambda d: d.current_url.rstrip("/").endswith("/ui") and d.find_element(By.ID, "whoami"), what="run list")
    assert who in drv.find_element(By.ID, "whoami").text


def test_run_list_updates_while_a_run_progresses(live_app, browser):
    from selenium.webdriver.common.by import By

    login(browser, live_app)
    browser.execute_script("window.__noReload = 1")
    run_id = submit(live_app, SLOW)
    _state["base"] = run_id
    row = f'tr[data-run="{run_id}"]'
    seen: list[tuple[str, str]] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120:
        try:
            status = browser.find_element(By.CSS_SELECTOR, f"{row} .badge").get_attribute("data-status")
            pct = browser.find_element(By.CSS_SELECTOR, f"{row} .pct").text
        except Exception:  # noqa: BLE001 - not in the list yet, or replaced mid-read
            time.sleep(0.1)
            continue
        if not seen or seen[-1] != (status, pct):
            seen.append((status, pct))
            if status == "running" and len([s for s in seen if s[0] == "running"]) == 1:
                shot(browser, "01-run-list-running")
        if status in ("succeeded", "failed", "canceled"):
            break
        time.sleep(0.1)
    print("run list states seen:", seen, f"in {time.monotonic() - t0:.1f} s")
    assert seen and seen[-1] == ("succeeded", "100 %"), seen
    assert browser.execute_script("return window.__noReload") == 1, "the page was reloaded instead of updated"
    assert any(s != "succeeded" for s, _ in seen), f"never saw the run before it finished: {seen}"
    assert len(seen) >= 3, f"the list did not update while the run progressed: {seen}"
    assert browser.find_element(By.CSS_SELECTOR, f"{row} td:nth-child(5)").text == "alice"
    shot(browser, "02-run-list")


def _finished(base: str) -> str:
    run_id = _state.get("base") or submit(base, SLOW)
    _state["base"] = run_id
    wait_done(base, run_id)
    return run_id


def test_run_page_shows_map_plots_and_provenance(live_app, browser):
    from selenium.webdriver.common.by import By

    run_id = _finished(live_app)
    if "/ui" not in browser.current_url:
        login(browser, live_app)
    browser.get(f"{live_app}/ui/runs/{run_id}")
    img = wait(browser, lambda d: d.find_element(By.ID, "map"), what="map image")
    wait(browser, lambda d: d.execute_script("const i = arguments[0]; return i.complete && i.naturalWidth > 200", img),
         what="map loaded")
    for p in browser.find_elements(By.CSS_SELECTOR, "#plots img"):
        browser.execute_script("arguments[0].scrollIntoView()", p)  # loading=lazy: below the fold they wait
        wait(browser, lambda d, p=p: d.execute_script("return arguments[0].complete && arguments[0].naturalWidth > 0", p),
             what=f"plot {p.get_attribute('id')}")
    assert {p.get_attribute("id") for p in browser.find_elements(By.CSS_SELECTOR, "#plots img")} >= {
        "plot-distributions", "plot-coverage", "plot-coverage_map"}
    stats = browser.find_element(By.ID, "statistics").text
    assert "distance_km" in stats and "95 % interval" in stats and "km" in stats
    browser.find_element(By.CSS_SELECTOR, "#provenance > summary").click()  # a closed section: open it
    prov = browser.find_element(By.ID, "provenance").text
    assert "terrain sha256" in prov and "@localhost" in prov and "seed" in prov  # worker host names are shown
    links = {a.text for a in browser.find_elements(By.CSS_SELECTOR, "#downloads a")}
    assert {"map.png", "trajectories.nc", "stats.json", "parameters.json", "result.json"} <= links
    shot(browser, "03-run-page")


def test_clone_with_change_and_compare_highlights_it(live_app, browser):
    from selenium.webdriver.common.by import By

    base = _finished(live_app)
    browser.get(f"{live_app}/ui/runs/{base}/clone")
    mass = wait(browser, lambda d: d.find_element(By.ID, "f-rover.mass_kg"), what="clone form")
    assert mass.get_attribute("value") == "20.0"
    mass.clear()
    mass.send_keys("12.5")
    shot(browser, "04-clone-form")
    browser.find_element(By.ID, "submit-run").click()
    wait(browser, lambda d: "/ui/runs/" in d.current_url and base not in d.current_url, what="new run page")
    clone = browser.current_url.split("/ui/runs/")[1].split("?")[0]
    wait_done(live_app, clone)
    settled(browser)  # the clone's page reloads when it ends: let it, before going elsewhere
    browser.get(f"{live_app}/ui/compare?ids={base}&ids={clone}")
    row = wait(browser, lambda d: d.find_element(By.CSS_SELECTOR, '#compare-params tr[data-param="rover.mass_kg"]'),
               what="compare table")
    assert "differs" in row.get_attribute("class").split() and row.is_displayed()
    cell = row.find_element(By.TAG_NAME, "td")  # highlighted: the differing row's cells have a background
    assert cell.value_of_css_property("background-color") not in ("rgba(0, 0, 0, 0)", "transparent", "rgb(255, 255, 255)")
    same = browser.find_element(By.CSS_SELECTOR, '#compare-params tr[data-param="rover.radius_m"]')
    assert "differs" not in same.get_attribute("class").split() and not same.is_displayed()  # only differences shown
    assert [r.get_attribute("data-param") for r in browser.find_elements(By.CSS_SELECTOR, "#compare-params tr.differs")] \
        == ["rover.mass_kg"]
    deltas = browser.find_element(By.ID, "compare-stats").text
    assert "Δ" in deltas and "distance_km" in deltas
    shot(browser, "05-compare")


def test_bad_form_value_shows_the_field_error(live_app, browser):
    from selenium.webdriver.common.by import By

    base = _finished(live_app)
    browser.get(f"{live_app}/ui/runs/{base}/clone")
    url = browser.current_url
    n = wait(browser, lambda d: d.find_element(By.ID, "f-mission.n_rovers"), what="clone form")
    n.clear()
    n.send_keys("2.5")
    dt = browser.find_element(By.ID, "f-numerics.dt_s")
    dt.clear()
    dt.send_keys("-1")
    browser.find_element(By.ID, "submit-run").click()
    err = wait(browser, lambda d: d.find_element(By.ID, "err-numerics.dt_s").text and
               d.find_element(By.ID, "err-numerics.dt_s"), what="field error")
    assert "greater than or equal to 0.001" in err.text, err.text  # the bound of numerics.dt_s
    assert err.is_displayed()
    n_err = browser.find_element(By.ID, "err-mission.n_rovers").text
    assert n_err and "integer" in n_err, n_err
    banner = browser.find_element(By.ID, "form-problem")
    assert banner.is_displayed() and "422" in banner.text and "Invalid parameters" in banner.text
    assert "invalid" in browser.find_element(By.CSS_SELECTOR, '[data-field="numerics.dt_s"]').get_attribute("class")
    assert browser.current_url == url  # nothing was submitted
    shot(browser, "06-form-field-error")
