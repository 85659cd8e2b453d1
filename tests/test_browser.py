"""The dashboard in a real browser: it loads, its charts move, a slider reaches the robot,
STOP works, and the 3D view connects."""

import time
from pathlib import Path

import httpx
import pytest
from browser import launch, needs_chromium
from helpers import ROOT, Serve

pytestmark = [pytest.mark.browser, needs_chromium]
playwright_api = pytest.importorskip("playwright.sync_api")


@pytest.fixture(scope="module")
def page_and_server(tmp_path_factory):
    with Serve("--link", "sim://?seed=41", data_dir=tmp_path_factory.mktemp("data")) as server:
        with playwright_api.sync_playwright() as p:
            browser = launch(p)
            page = browser.new_page(viewport={"width": 1440, "height": 900})
            logs = []
            page.on("console", lambda m: logs.append(m.text))
            page.on("pageerror", lambda e: logs.append(f"pageerror: {e}"))
            page.goto(server.url + "/dashboard/")
            yield page, server, logs
            browser.close()


def test_the_dashboard_loads_and_takes_control(page_and_server):
    page, server, logs = page_and_server
    page.wait_for_function("document.querySelector('#link-pill').textContent.includes('up')", timeout=20000)
    page.wait_for_function("document.querySelector('#control').textContent.includes('you have control')", timeout=10000)
    assert not [line for line in logs if line.startswith("pageerror")]


def test_the_charts_move(page_and_server):
    page, _, _ = page_and_server
    n = lambda: page.evaluate("document.getElementById('chart-ax').data[0].x.length")  # noqa: E731
    page.wait_for_function("fintwinStats.samples > 100", timeout=20000)
    first, draws = n(), page.evaluate("fintwinStats.draws")
    # polled, not slept on: while the 3D view compiles its shaders (software WebGL) the page
    # can stall for over a second
    page.wait_for_function(f"document.getElementById('chart-ax').data[0].x.length > {first} "
                           f"&& fintwinStats.draws > {draws}", timeout=10000)
    assert n() > first and page.evaluate("fintwinStats.draws") > draws


def test_a_slider_change_reaches_the_robot(page_and_server):
    page, server, _ = page_and_server
    page.evaluate("""() => { const s = document.getElementById('g-freq_hz'); s.value = 0.8;
                             s.dispatchEvent(new Event('input')); }""")
    page.wait_for_function("document.getElementById('ack').textContent.includes('acked')", timeout=10000)
    gait = httpx.get(server.url + "/api/gait", timeout=10).json()
    assert gait["gait"]["freq_hz"] == 0.8
    page.wait_for_function("fintwinStats.lastSample && fintwinStats.lastSample.pred !== null", timeout=10000)


def test_a_refused_value_is_shown_with_its_reason(page_and_server):
    page, server, _ = page_and_server
    set_slider = "([id, v]) => { const s = document.getElementById(id); s.value = v; s.dispatchEvent(new Event('input')); }"
    page.evaluate(set_slider, ["g-tr_pwr", 0.9])                 # 0.9 + 0.5 > 1
    page.wait_for_function("document.getElementById('ack').textContent.includes('refused')", timeout=10000)
    assert "tr_rec" in page.inner_text("#ack")
    assert page.evaluate("document.querySelector('[data-field=tr_rec]').classList.contains('bad')")
    assert httpx.get(server.url + "/api/gait", timeout=10).json()["gait"]["tr_pwr"] == 0.3
    page.evaluate(set_slider, ["g-tr_pwr", 0.3])
    page.wait_for_function("document.getElementById('ack').textContent.includes('acked')", timeout=10000)


def test_the_3d_view_connects(page_and_server):
    page, _, logs = page_and_server
    deadline = time.monotonic() + 30
    while not any("Connected!" in line for line in logs):
        assert time.monotonic() < deadline, "the viser view did not connect:\n" + "\n".join(logs[-20:])
        page.wait_for_timeout(200)
    page.wait_for_timeout(3000)      # let the scene draw a few frames for the picture
    # headless Chromium renders WebGL in software and viser says so; not a picture for the docs
    notice = page.frame_locator("#viser").locator(".mantine-Notification-root .mantine-CloseButton-root")
    if notice.count():
        notice.first.click()
        page.wait_for_timeout(500)
    docs = Path(ROOT) / "docs"
    page.screenshot(path=str(docs / "dashboard.png"))
    assert page.evaluate("fintwinStats.fps") > 3        # a sanity bound; docs/benchmarks.md has the figure


def test_stop_works(page_and_server):
    page, server, _ = page_and_server
    page.click("#stop")
    page.wait_for_function("document.getElementById('ack').textContent.includes('STOP acked')", timeout=10000)
    deadline = time.monotonic() + 10
    while httpx.get(server.url + "/api/gait", timeout=10).json().get("robot_state") != "IDLE":
        assert time.monotonic() < deadline, "the robot did not stop"
        time.sleep(0.2)


def test_record_replay_and_compare_from_the_dashboard(page_and_server):
    page, server, logs = page_and_server
    page.evaluate("""() => { const s = document.getElementById('g-freq_hz'); s.value = 1; s.dispatchEvent(new Event('input')); }""")
    page.fill("#session-name", "from the dashboard")
    page.click("#record")
    page.wait_for_function("document.getElementById('recording').textContent.includes('recording')", timeout=10000)
    page.wait_for_timeout(3000)
    page.click("#record")
    page.wait_for_function("document.getElementById('session-list').textContent.includes('from the dashboard')",
                           timeout=10000)
    try:                                               # the stop ended the recording
        page.wait_for_selector("#session-list li button[title=replay]", timeout=10000)
    except playwright_api.TimeoutError:
        raise AssertionError("the session did not stop: " + page.inner_text("#recording")
                             + "\n" + page.inner_html("#session-list")) from None
    page.click("#session-list li button[title=replay]")
    page.wait_for_function("!document.getElementById('timeline').hidden && "
                           "fintwinStats.lastSample && fintwinStats.lastSample.source === 'replay'", timeout=10000)
    assert page.inner_text("#mode") == "replay"
    page.click("#session-list li button[title^=compare]")
    page.wait_for_selector("#fold .main-svg", timeout=10000)
    assert "RMSE" in page.inner_text("#compare")
    page.click("#replay-stop")
    page.wait_for_function("document.getElementById('timeline').hidden && fintwinStats.lastSample.source === 'live'",
                           timeout=10000)
    assert not [line for line in logs if line.startswith("pageerror")]
