"""The web view in headless Chromium: a real server and SITL fleet, the mission flown via the page.

Chromium is Debian's ``chromium`` with its ``chromedriver`` (``.ci/run`` installs both); the
driver path is given explicitly so Selenium downloads nothing (``SWARMLINK_CHROMIUM`` and
``SWARMLINK_CHROMEDRIVER`` name others). Without them the tests skip, and under CI they fail.
Screenshots (start, mid-flight, end) and the frame-time figures go to
``$SWARMLINK_SCREENSHOTS`` (default: a pytest temp dir).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import suppress
from pathlib import Path
from typing import Any

import httpx
import pytest

import missions
from tests.e2e.conftest import Stack, free_port

CHROMIUM = os.environ.get("SWARMLINK_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("SWARMLINK_CHROMEDRIVER", "/usr/bin/chromedriver")
EXAMPLE = Path(missions.__file__).parent / "examples" / "waypoints_6x20.json"
FLAGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1400,1000",
]

pytestmark = pytest.mark.slow


def _require_browser() -> None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    if not missing:
        return
    message = f"{missing} not installed (apt-get install chromium chromium-driver)"
    if os.environ.get("CI"):
        pytest.fail(message)
    pytest.skip(message)


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Path:
    where = os.environ.get("SWARMLINK_SCREENSHOTS")
    path = Path(where) if where else tmp_path_factory.mktemp("screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def live_stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    """One server and a 6-vehicle fleet at 10x for every test here (none changes the fleet)."""
    s = Stack(tmp_path_factory.mktemp("web"), vehicles=6, speedup=10.0)
    s.start()
    try:
        with s.client(10) as client:
            s.wait_ready(client)
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="module")
def page_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[int]:
    """The mission server alone (no fleet); yields its HTTP port."""
    tmp = tmp_path_factory.mktemp("page")
    port = free_port(socket.SOCK_STREAM)
    cmd = [sys.executable, "-m", "server", "serve", "--port", str(port)]
    cmd += ["--mavlink", f"udpin:127.0.0.1:{free_port()}", "--data-dir", str(tmp)]
    with (tmp / "server.log").open("w") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            assert proc.poll() is None, (tmp / "server.log").read_text()
            with suppress(httpx.HTTPError):
                if httpx.get(f"http://127.0.0.1:{port}/api/v1/health").status_code == 200:
                    break
            time.sleep(0.2)
        else:
            raise AssertionError("server not up in 30 s: " + (tmp / "server.log").read_text())
        yield port
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)  # generous: the machine may be loaded
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    _require_browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="swarmlink-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in [*FLAGS, f"--user-data-dir={profile}"]:
        options.add_argument(flag)
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_script_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def wait(driver: Any, check: Callable[[Any], Any], timeout_s: float, what: str) -> Any:
    """Poll ``check`` until it is truthy (bounded); the failure names what was awaited."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.support.ui import WebDriverWait

    waiter = WebDriverWait(
        driver, timeout_s, poll_frequency=0.2, ignored_exceptions=[StaleElementReferenceException]
    )
    return waiter.until(check, message=f"timed out after {timeout_s} s waiting for {what}")


def text(driver: Any, element_id: str) -> str:
    return str(driver.find_element("id", element_id).text)


def open_page(driver: Any, port: int, query: str = "") -> None:
    driver.get(f"http://127.0.0.1:{port}/{query}")
    wait(driver, lambda d: d.execute_script("return window.swarmView?.ready"), 20, "page ready")


def paste(driver: Any, mission: dict[str, Any]) -> None:
    """What a paste does: the text lands in the box and an input event fires."""
    driver.execute_script(
        "const t = document.getElementById('mission-json'); t.value = arguments[0];"
        "t.dispatchEvent(new Event('input'));",
        json.dumps(mission, indent=2),
    )


def texts(driver: Any, selector: str, attribute: str | None = None) -> list[str]:
    """Text (or an attribute) of every match, read in one script: the page rebuilds its rows
    and buttons on every stream event, so element handles would go stale."""
    script = (
        "return [...document.querySelectorAll(arguments[0])]"
        ".map((e) => (arguments[1] ? e.getAttribute(arguments[1]) : e.textContent));"
    )
    return list(driver.execute_script(script, selector, attribute))


def markers(driver: Any) -> dict[int, tuple[float, float]]:
    return {m["id"]: (m["x"], m["y"]) for m in driver.execute_script("return swarmView.markers()")}


def frame_times(driver: Any, port: int, vehicles: int, waypoints: int) -> dict[str, Any]:
    """``measureFrames`` on the synthetic scene: work, draw and interval stats [ms]."""
    open_page(driver, port, f"?synthetic={vehicles}x{waypoints}")
    wait(driver, lambda d: len(markers(d)) == vehicles, 10, f"{vehicles} markers")
    assert driver.execute_script("return swarmView.targets()") == waypoints
    result: dict[str, Any] = driver.execute_async_script(
        "swarmView.measureFrames(300).then(arguments[arguments.length - 1])"
    )
    assert result["frames"] == 300
    return result


def test_map_frame_time_at_50_vehicles_500_waypoints(
    browser: Any, page_server: int, shots: Path
) -> None:
    """Every frame moves all vehicles, rebuilds the scene and redraws the map.

    It runs first, against a server with no fleet, so no simulator shares the CPU;
    the small scene is the baseline measured in the same run. How fast the frames
    are is a measurement (written to frame-time.json and printed), not the verdict:
    on a loaded machine any millisecond bound fails for reasons outside the page.
    """
    results = {
        "6x20": frame_times(browser, page_server, 6, 20),
        "50x500": frame_times(browser, page_server, 50, 500),
    }
    (shots / "frame-time.json").write_text(json.dumps(results, indent=2))
    print("frame time:", json.dumps(results))
    for scene, figures in results.items():
        for stat in ("work_ms", "draw_ms", "interval_ms"):
            values = figures[stat]
            assert 0.0 <= values["median"] <= values["p95"] <= values["max"], (scene, stat)


def test_near_miss_incidents_show_on_the_map_and_in_the_mission_panel(
    browser: Any, page_server: int, shots: Path
) -> None:
    """The synthetic 20-vehicle scene carries two incidents (see synthetic.js)."""
    open_page(browser, page_server, "?synthetic=20x40")
    wait(browser, lambda d: len(markers(d)) == 20, 10, "20 markers")
    assert browser.execute_script("return swarmView.incidents()") == 2
    assert text(browser, "m-incidents") == "2 (closer than 1.5 m)"
    assert "near" in browser.find_element("id", "m-incidents").get_attribute("class")
    items = texts(browser, "#m-incident-list li")
    assert len(items) == 2 and "v11 ↔ v12" in items[0] and "1.20 m" in items[0]
    browser.save_screenshot(str(shots / "web-view-incidents.png"))


def test_example_mission_flown_from_the_page(browser: Any, live_stack: Stack, shots: Path) -> None:
    open_page(browser, live_stack.http_port, f"#token={live_stack.token}")  # as up prints it
    assert "token" not in browser.current_url, "the token is taken out of the address bar"
    wait(browser, lambda d: len(markers(d)) == 6, 20, "six vehicle markers")
    assert texts(browser, "#fleet tbody tr", "data-id") == [str(k) for k in range(1, 7)]
    assert text(browser, "link-state") == "live"
    browser.save_screenshot(str(shots / "web-view-start.png"))

    paste(browser, json.loads(EXAMPLE.read_text()))
    wait(browser, lambda d: d.find_elements("css selector", "#allocator option"), 10, "allocators")
    browser.find_element("id", "plan-btn").click()
    wait(browser, lambda d: "makespan" in text(d, "plan-metrics"), 20, "plan metrics")
    assert browser.execute_script("return swarmView.targets()") == 20
    assert browser.execute_script("return swarmView.routes()") >= 1
    browser.find_element("id", "fly-btn").click()
    wait(browser, lambda d: text(d, "m-state") == "running", 20, "mission running on the page")

    before = markers(browser)
    wait(
        browser,
        lambda d: any(math.dist(before[k], p) > 2.0 for k, p in markers(d).items()),
        60,
        "a marker to move 2 m",
    )
    wait(
        browser,
        lambda d: d.execute_script("return swarmView.taskCounts().done") >= 8,
        90,
        "8 tasks done on the map",
    )
    browser.save_screenshot(str(shots / "web-view-mid.png"))
    assert int(text(browser, "m-progress").split("/")[0]) >= 8

    wait(browser, lambda d: text(d, "m-state") in ("completed", "failed"), 120, "mission end")
    assert text(browser, "m-state") == "completed", live_stack.logs()
    assert text(browser, "m-progress") == "20 / 20"
    assert browser.execute_script("return swarmView.taskCounts()")["done"] == 20
    wait(browser, lambda d: "completed" in text(d, "m-events"), 10, "completed event in the log")
    browser.save_screenshot(str(shots / "web-view-end.png"))
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors


def test_rejected_submission_shows_the_servers_error(browser: Any, live_stack: Stack) -> None:
    open_page(browser, live_stack.http_port, f"#token={live_stack.token}")
    with live_stack.client(10) as client:
        stored = len(client.get("/missions").json())
        mission = json.loads(EXAMPLE.read_text())
        mission["vehicles"][2]["cruise_speed_mps"] = -1
        paste(browser, mission)
        browser.find_element("id", "plan-btn").click()
        wait(browser, lambda d: text(d, "submit-error"), 10, "the plan error")
        error = text(browser, "submit-error")
        assert "vehicles › 2 › cruise_speed_mps" in error and "greater than 0" in error
        assert browser.find_element("id", "fly-btn").get_attribute("disabled")

        mission = json.loads(EXAMPLE.read_text())  # plannable, but outside the flight area
        mission["waypoints"][0] = [5000.0, 0.0, 10.0]
        paste(browser, mission)
        browser.find_element("id", "plan-btn").click()
        wait(browser, lambda d: d.find_element("id", "fly-btn").is_enabled(), 20, "a plan")
        browser.find_element("id", "fly-btn").click()
        wait(browser, lambda d: text(d, "submit-error"), 10, "the flight area error")
        assert "targets › 0 › position" in text(browser, "submit-error")
        assert "outside" in text(browser, "submit-error")
        assert len(client.get("/missions").json()) == stored


GUARD = """
// Stand in for a server that wants a token and offers pause: answer 401 to any API call
// without an Authorization header, and add a pause path to the OpenAPI schema.
const realFetch = window.fetch.bind(window);
window.fetch = async (url, options = {}) => {
  const auth = (options.headers || {}).Authorization;
  if (String(url).includes("api/v1/") && auth !== "Bearer s3cret") {
    return new Response('{"detail": "token required"}', { status: 401 });
  }
  const reply = await realFetch(url, options);
  if (!String(url).endsWith("openapi.json")) return reply;
  const schema = await reply.json();
  schema.paths["/api/v1/missions/{mission_id}/pause"] = { post: {} };
  return new Response(JSON.stringify(schema), { status: 200 });
};
"""


def test_token_asked_on_401_and_offered_actions_shown(browser: Any, live_stack: Stack) -> None:
    script = browser.execute_cdp_cmd("Page.addScriptToEvaluateOnNewDocument", {"source": GUARD})
    try:
        browser.get(f"http://127.0.0.1:{live_stack.http_port}/")
        wait(browser, lambda d: d.find_element("id", "token-dialog").is_displayed(), 10, "prompt")
        browser.find_element("id", "token-input").send_keys("s3cret")
        browser.find_element("css selector", "#token-dialog button").click()
        wait(browser, lambda d: d.execute_script("return swarmView.ready"), 10, "page ready")
        assert (
            browser.execute_script("return sessionStorage.getItem('swarmlink.token')") == "s3cret"
        )
        assert browser.execute_script("return localStorage.length") == 0
        wait(browser, lambda d: len(markers(d)) == 6, 10, "the fleet from the live stream")
        assert text(browser, "link-state") == "live"
        assert texts(browser, "#m-actions button") == ["pause", "resume", "abort"]
    finally:
        browser.execute_cdp_cmd("Page.removeScriptToEvaluateOnNewDocument", script)
        browser.execute_script("sessionStorage.clear()")
