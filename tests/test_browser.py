"""The dashboard in a real browser (Debian's headless Chromium) against real servers on free
ports: it loads clean under its CSP; replay is one tab's view while another stays live and
keeps control; the gait panel follows the robot; control is handed over and the loser told;
a drop-out shows in the banner and as a gap in every chart; no chart title meets its legend;
markup in a session's name stays text; a refused value marks its slider; Esc is STOP; and with
the 3D view and the compare panel open the charts keep to their drawing budget and the page
keeps drawing.

Every wait polls a condition with a deadline (a function, not a string: the page's CSP
forbids the eval Playwright would use for a string). To keep this machine's two cores for the
tests that need them, pages that do not test the 3D view get a stand-in for its iframe.
"""

from __future__ import annotations

import re
import statistics
import time
import urllib.parse

import httpx
import pytest
from browser import Tab, needs_chromium

from app.testing import Serve, free_port, wait_for

pytestmark = [pytest.mark.browser, needs_chromium]
playwright_api = pytest.importorskip("playwright.sync_api")

MARKUP = """<img src=x onerror="fetch('/api/stop',{method:'POST'})">"""


# --- fixtures and helpers ------------------------------------------------------------------------
def serve(tmp_path_factory, link: str) -> Serve:
    return Serve(
        "--link", link, "--viser-port", str(free_port()), "--refit-s", "0", data_dir=tmp_path_factory.mktemp("data")
    )


def record(url: str, name: str, seconds: float) -> int:
    """A session of the live stream (a gait running), through the API, while nobody holds control."""
    with httpx.Client(base_url=url, timeout=20) as c:
        c.put("/api/gait", json={"freq_hz": 1.0}).raise_for_status()
        sid = c.post("/api/sessions", json={"name": name, "notes": name}).raise_for_status().json()["id"]
        # the recording's own length, on the robot's clock (the session's duration)
        wait_for(
            lambda: c.get(f"/api/sessions/{sid}").json()["duration_s"] >= seconds,
            60 + 10 * seconds,
            what=f"{seconds} s recorded",
        )
        c.post(f"/api/sessions/{sid}/stop").raise_for_status()
    return sid


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with serve(tmp_path_factory, "sim://?seed=41") as s:
        s.sessions = {"plain": record(s.url, "a plain run", 5.0), "markup": record(s.url, MARKUP, 1.5)}
        yield s


def set_slider(tab: Tab, field: str, value: float) -> None:
    tab.js(
        """([f, v]) => { const s = document.getElementById('g-' + f); s.value = v;
                             s.dispatchEvent(new Event('input', {bubbles: true})); }""",
        [field, value],
    )


def stop_count(url: str) -> int:
    return httpx.get(url + "/api/link", timeout=10).json().get("sent", {}).get("STOP", 0)


# --- the tests -------------------------------------------------------------------------------------
def test_the_page_loads_clean_under_its_csp(tabs, server):
    tab = tabs(with_3d=True)
    tab.wait("() => document.getElementById('link-pill').textContent === 'link: up'")
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    tab.wait("() => fintwinStats.draws > 10")
    deadline = time.monotonic() + 30
    while not any("Connected!" in line for line in tab.logs):  # the 3D view's own console line
        assert time.monotonic() < deadline, "the 3D view did not connect:\n" + "\n".join(tab.logs[-20:])
        tab.page.wait_for_timeout(200)
    src = urllib.parse.unquote(tab.js("() => document.getElementById('viser').src"))
    assert src.startswith(server.url + "/viser/?websocket=ws://")  # through this server's own port
    assert f"/viser/view/{tab.client_id}" in src  # ... to this viewer's own 3D view
    assert tab.csp_violations() == []
    assert tab.errors == []


def test_replay_is_one_tabs_view_while_the_other_stays_live_and_keeps_control(tabs, server):
    live = tabs(name="Ada")
    live.wait("() => document.getElementById('control').textContent.includes('you have control')")
    other = tabs(name="Bo")
    other.wait("() => document.getElementById('control').textContent.includes('Ada')")
    sid = server.sessions["plain"]
    other.page.click(f"#session-list li[data-id='{sid}'] button.replay")
    other.wait(
        "() => !document.getElementById('timeline').hidden && document.body.classList.contains('replaying')"
        " && fintwinStats.lastSample && fintwinStats.lastSample.source === 'replay'"
    )
    other.page.select_option("#replay-speed", "0.25")
    other.wait(
        "() => document.getElementById('replay-speed').value === '0.25' && fintwinStats.lastSample.source === 'replay'"
    )
    # the timeline is the replay's: pause (before the 5 s session ends on a slow machine), play
    other.page.click("#replay-play")
    other.wait("() => document.getElementById('replay-name').textContent.includes('paused')")
    # the replaying tab: its live controls locked, one way back
    assert other.js("() => document.getElementById('gait-fields').disabled")
    assert other.js(
        "() => document.getElementById('model-select').disabled && "
        "document.getElementById('link-connect').disabled && document.getElementById('record').disabled"
    )
    assert other.page.is_visible("#gait-section .lock-note") and other.page.is_visible("#live-back")
    other.wait("() => document.getElementById('chart-ax').data[0].x.length > 0")  # drawn on the next frame
    # the live tab: live samples, its sliders enabled, and it still commands the robot
    n = live.js("() => fintwinStats.samples")
    live.wait(f"() => fintwinStats.samples > {n + 50} && fintwinStats.lastSample.source === 'live'")
    assert not live.js("() => document.getElementById('gait-fields').disabled")
    assert not live.js("() => document.body.classList.contains('replaying')") and live.page.is_hidden("#timeline")
    set_slider(live, "freq_hz", 0.9)
    live.wait("() => document.getElementById('gait-msg').textContent.startsWith('acked')")
    assert httpx.get(server.url + "/api/gait", timeout=10).json()["gait"]["freq_hz"] == 0.9
    # paused all along; it plays on, then back to live
    assert other.js("() => document.getElementById('replay-name').textContent.includes('paused')")
    other.page.click("#replay-play")
    other.wait("() => !document.getElementById('replay-name').textContent.includes('paused')")
    assert other.js("() => [...document.getElementById('replay-speed').options].map(o => +o.value)") == [
        0.1,
        0.25,
        0.5,
        1,
        2,
        5,
        10,
        20,
    ]
    other.page.click("#live-back")
    other.wait(
        "() => document.getElementById('timeline').hidden && !document.body.classList.contains('replaying')"
        " && fintwinStats.lastSample.source === 'live'"
    )


def test_a_gait_sent_by_anyone_shows_in_every_tab(tabs, server):
    a = tabs()
    a.wait("() => document.getElementById('control').textContent.includes('you have control')")
    b = tabs()
    r = httpx.put(server.url + "/api/gait", json={"freq_hz": 0.73, "gamma1_deg": 70}, headers=a.proof, timeout=10)
    assert r.status_code == 200, r.text
    for tab in (a, b):
        tab.wait(
            "() => +document.getElementById('g-freq_hz').value === 0.73 && "
            "+document.getElementById('g-gamma1_deg').value === 70"
        )
        assert "0.73" in tab.page.inner_text("[data-field=freq_hz] output")
        assert not tab.js("() => document.querySelector('[data-field=freq_hz]').classList.contains('pending')")


def test_taking_control_asks_first_and_the_tab_that_lost_it_is_told(tabs, server):
    a = tabs(name="Ada")
    a.wait("() => document.getElementById('control').textContent.includes('you have control')")
    b = tabs(name="Bea")
    b.wait("() => document.getElementById('control').textContent.includes('control: Ada')")
    assert b.js("() => document.getElementById('gait-fields').disabled")  # without control
    assert not b.js("() => document.getElementById('stop').disabled")  # STOP: everyone
    b.page.click("#take-control")
    b.page.wait_for_selector("dialog[open]")
    assert "Ada" in b.page.inner_text("dialog[open]")
    b.page.click("dialog[open] button[type=submit]")
    b.wait("() => document.getElementById('control').textContent.includes('you have control (Bea)')")
    a.shows("#notices .notice", "Bea took control from you")
    a.shows("#control", "Bea")
    assert a.js("() => document.getElementById('gait-fields').disabled")
    b.page.click("#release-control")
    b.wait("() => document.getElementById('control').textContent.includes('control: free')")


def test_a_profile_saved_anywhere_shows_in_every_tab_and_the_holder_of_control_can_delete_it(tabs, server):
    a = tabs(name="Ada")
    a.wait("() => document.getElementById('control').textContent.includes('you have control')")
    b = tabs(name="Bea")
    b.wait("() => document.getElementById('control').textContent.includes('control: Ada')")
    r = httpx.post(
        server.url + "/api/profiles",
        json={"fintwin_profile": 1, "name": "tank-b", "params": {}},
        headers=a.proof,
        timeout=10,
    )
    assert r.status_code == 201, r.text
    has = "() => [...document.getElementById('profile-pick').options].some(o => o.value === 'tank-b')"
    for tab in (a, b):  # a script saved it: both tabs hear of it
        tab.wait(has)
    b.wait("() => document.getElementById('profile-delete').disabled")  # without control
    r = httpx.put(server.url + "/api/model", json={"profile": "tank-b"}, headers=a.proof, timeout=30)
    assert r.status_code == 200, r.text
    a.shows("#model-state", "model: tank-b")
    a.page.click(".drawer-open[data-tab=calibrate]")
    a.page.select_option("#profile-pick", "tank-b")
    a.page.click("#profile-delete")
    a.page.wait_for_selector("dialog[open]")
    assert "tank-b" in a.page.inner_text("dialog[open]") and "It predicts now" in a.page.inner_text("dialog[open]")
    a.page.click("dialog[open] button[type=submit]")
    a.shows("#fit-msg", "profile tank-b deleted")
    assert "tank-b" not in [p["name"] for p in httpx.get(server.url + "/api/profiles", timeout=10).json()["profiles"]]
    for tab in (a, b):
        tab.wait(f"() => !({has.removeprefix('() => ')})")
    a.wait("() => document.getElementById('profile-delete').disabled")  # nothing left to delete
    a.shows("#event-log", "profile “tank-b” deleted")
    # the model box still says what predicts: the deleted profile's parameters, named as such
    for tab in (a, b):
        tab.wait(
            "() => { const o = document.getElementById('model-select').selectedOptions;"
            " return o.length > 0 && o[0].text.includes('tank-b (deleted; still predicts)'); }"
        )
    httpx.put(server.url + "/api/model", json={"variant": "paper"}, headers=a.proof, timeout=30)


def test_a_fit_from_the_calibrate_panel_reports_plots_and_saves_a_profile_whose_deletion_it_shows(tabs, server):
    a = tabs(name="Ada")
    a.wait("() => document.getElementById('control').textContent.includes('you have control')")
    a.page.click(".drawer-open[data-tab=calibrate]")
    a.page.select_option("#fit-session", str(server.sessions["plain"]))
    for name in ("servos.lag_s", "body.drag_coefficient"):  # one parameter: a quick fit
        a.page.uncheck(f"#fit-form input[value='{name}']")
    a.js("""() => { window.fitTexts = []; new MutationObserver(() => fitTexts.push(
              document.getElementById('fit-status').textContent)).observe(document.getElementById('fit-status'),
              {childList: true, characterData: true, subtree: true}); }""")
    a.page.click("#fit-start")
    a.wait("() => document.getElementById('fit-status').textContent.startsWith('done in')", 120)
    # its progress in words: the stage, then "12 model evaluations (at most 247), 3 s so far", never a raw cost
    texts = [t for t in a.js("() => fitTexts") if t.startswith("fitting: ")]
    assert texts and not any("cost" in t for t in texts), texts
    assert all(
        re.match(
            r"fitting: (starting|reading the session|the first model run|compiling |compiled|"
            r"\d+ model evaluations \(at most \d+\))",
            t,
        )
        for t in texts
    ), texts
    a.shows("#fit-report caption", "fitted (from")
    assert "fin.force_scale" in a.page.inner_text("#fit-report table")
    # issue 23: the default start is the better variant for the session, never the session's own model
    assert (
        a.js("() => document.querySelector('#fit-from option[value=\"\"]').textContent")
        == "the better variant for the session"
    )
    caption = a.page.inner_text("#fit-report caption")
    assert caption.startswith(("fitted (from paper", "fitted (from extended")), caption
    # every interval says which method gave it (issue 21)
    methods = a.js(
        "() => [...document.querySelectorAll('#fit-report table:first-of-type tbody tr')]"
        ".map(r => r.cells[4].textContent)"
    )
    assert methods and all(m.startswith(("profile", "jacobian")) for m in methods), methods
    for plot in ("fit-residual", "fit-fold"):  # before and after, over the session and one beat
        a.wait(f"() => (document.getElementById('{plot}').data || []).length >= 2", 60)
    a.page.click("#fit-report-action button")
    a.page.wait_for_selector("dialog[open]")
    a.page.fill("dialog[open] input[name=value]", "panel-fit")
    a.page.click("dialog[open] button[type=submit]")
    saved = (
        "() => { const row = document.getElementById('fit-report-action');"
        " return row.textContent === 'saved as profile panel-fit' && row.querySelector('button') === null; }"
    )
    a.wait(saved)
    a.wait("() => [...document.getElementById('profile-pick').options].some(o => o.value === 'panel-fit')")
    assert a.js(saved)  # the list that names it changes nothing
    r = httpx.delete(server.url + "/api/profiles/panel-fit", headers=a.proof, timeout=10)
    assert r.status_code == 204, r.text
    # the report no longer claims a profile that is gone, and offers to save it again
    a.wait(
        "() => { const row = document.getElementById('fit-report-action');"
        " return row.textContent.startsWith('was saved as profile panel-fit, since deleted')"
        " && row.querySelector('button') !== null; }"
    )


@pytest.mark.parametrize("size", [(1280, 720), (1920, 1080)])
def test_no_chart_title_meets_its_legend_and_the_panels_cover_nothing(tabs, server, size):
    tab = tabs(viewport={"width": size[0], "height": size[1]})
    tab.page.click(".drawer-open[data-tab=compare]")
    tab.page.click("#compare-run")
    tab.page.wait_for_selector("#compare-fold .legend")
    tab.wait(
        "() => ['chart-fins', 'chart-ax', 'chart-ay', 'chart-gz', 'chart-thrust']"
        ".every(id => document.querySelector('#' + id + ' .legend'))"
    )
    boxes = tab.js("""() => [...document.querySelectorAll('.js-plotly-plot')].filter(p => p.offsetParent).map(p => {
        const r = n => { const b = n.getBoundingClientRect(); return [b.left, b.top, b.right, b.bottom]; };
        const all = s => [...p.querySelectorAll(s)].map(r);
        return {id: p.id, titles: all('.gtitle'), legends: all('.legend')};
      })""")
    assert len(boxes) >= 7, boxes

    def meet(a, b):
        return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]

    for plot in boxes:
        assert plot["titles"] and plot["legends"], plot
        for t in plot["titles"]:
            for g in plot["legends"]:
                assert not meet(t, g), f"{plot['id']}: title {t} meets legend {g}"
    view, drawer = tab.box("#view3d"), tab.box("#drawer")
    assert not meet(view, drawer) and view[3] - view[1] > 100
    assert tab.js("() => document.documentElement.scrollWidth <= innerWidth")


def test_markup_in_a_session_name_is_text_and_runs_nothing(tabs, server):
    stops = stop_count(server.url)
    tab = tabs()
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    sid = server.sessions["markup"]
    item = f"#session-list li[data-id='{sid}']"
    tab.page.wait_for_selector(item)
    assert tab.page.inner_text(f"{item} .name") == f"{sid}. {MARKUP}"
    assert tab.js("() => document.querySelectorAll('#session-list img, #compare img, #event-log img').length") == 0
    # everywhere else it is shown: the comparison, the replay's timeline, its dialog, the events log
    tab.page.click(f"{item} button:has-text('compare')")
    tab.wait("(m) => document.getElementById('compare-metrics').textContent.includes(m)", arg=MARKUP)
    httpx.patch(
        f"{server.url}/api/sessions/{sid}", json={"notes": MARKUP}, headers=tab.proof, timeout=10
    ).raise_for_status()
    tab.wait("(m) => document.getElementById('event-log').textContent.includes(m)", arg=MARKUP)
    tab.page.click(f"{item} button.replay")
    tab.wait("(m) => document.getElementById('replay-name').textContent.includes(m)", arg=MARKUP)
    tab.page.click("#live-back")
    tab.wait("() => document.getElementById('timeline').hidden")
    assert tab.js("() => document.querySelectorAll('img').length") == 0
    assert stop_count(server.url) == stops, "the markup ran: a STOP reached the robot"


def test_a_refused_value_marks_the_slider_the_server_names(tabs, server):
    tab = tabs()
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    before = httpx.get(server.url + "/api/gait", timeout=10).json()["gait"]
    set_slider(tab, "freq_hz", 3)  # the servos cannot turn that fast: 422 on freq_hz
    tab.wait("() => document.querySelector('[data-field=freq_hz]').classList.contains('bad')")
    assert "refused" in tab.page.inner_text("#gait-msg") and "deg/s" in tab.page.inner_text("#gait-msg")
    assert "deg/s" in tab.js("() => document.querySelector('[data-field=freq_hz]').dataset.error")
    # the slider shows what the robot runs again, not the refused value
    tab.wait("(v) => +document.getElementById('g-freq_hz').value === v", arg=before["freq_hz"])
    set_slider(tab, "tr_pwr", 0.9)  # 0.9 + 0.5 > 1: the server names tr_rec
    tab.wait("() => document.querySelector('[data-field=tr_rec]').classList.contains('bad')")
    assert not tab.js("() => document.querySelector('[data-field=freq_hz]').classList.contains('bad')")
    assert httpx.get(server.url + "/api/gait", timeout=10).json()["gait"] == before
    tooltip = tab.js("() => document.querySelector('[data-field=freq_hz]').title")
    assert "Hz" in tooltip and "(0, 5]" in tooltip


def test_esc_is_stop_and_closes_a_dialog_first(tabs, server):
    tab = tabs()
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    stops = stop_count(server.url)
    tab.page.click(f"#session-list li[data-id='{server.sessions['plain']}'] button[aria-label^='rename']")
    tab.page.wait_for_selector("dialog[open]")
    tab.page.keyboard.press("Escape")  # the dialog's: it closes, nothing is sent
    tab.wait("() => !document.querySelector('dialog[open]')")
    tab.page.focus("#session-name")  # Esc is STOP even while typing
    tab.page.keyboard.press("Escape")
    tab.wait("() => document.getElementById('stop-state').textContent.startsWith('STOP acked')")
    assert stop_count(server.url) == stops + 1


def test_the_gait_lab_loads_a_cell_as_a_pending_edit(tabs, server):
    if httpx.get(server.url + "/api/lab/metrics", timeout=10).status_code == 404:
        pytest.xfail("lab API not merged yet")
    tab = tabs()
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    acked = httpx.get(server.url + "/api/gait", timeout=10).json()["gait"]
    tab.page.click(".drawer-open[data-tab=lab]")
    tab.wait("() => document.getElementById('lab-metric').options.length > 0")
    tab.page.click("#lab-compute")
    tab.page.wait_for_selector("#lab-map .heatmaplayer", timeout=120000)  # a job, polled: n of N as it goes
    assert "computed with" in tab.page.inner_text("#lab-note")
    assert tab.js("() => document.getElementById('lab-cancel').hidden")
    box = tab.page.locator("#lab-map .nsewdrag").first.bounding_box()
    tab.page.mouse.click(box["x"] + box["width"] * 0.3, box["y"] + box["height"] * 0.3)
    tab.wait("() => !document.getElementById('gait-pending').hidden")
    assert tab.js("() => document.querySelectorAll('#gait-fields .slider.pending').length") >= 1
    assert httpx.get(server.url + "/api/gait", timeout=10).json()["gait"] == acked  # nothing sent yet
    tab.page.click("#gait-apply")
    tab.wait("() => document.getElementById('gait-msg').textContent.startsWith('acked')")


def test_the_optimiser_shows_n_of_n_with_the_time_left_and_can_be_cancelled(tabs, server):
    tab = tabs()
    tab.page.click(".drawer-open[data-tab=lab]")
    tab.wait("() => document.getElementById('lab-metric').options.length > 0")
    tab.page.click("#opt-run")
    # "searching: 12 of 40 generations, about 8 s left" (a job on the server, polled)
    tab.wait(
        "() => /searching: \\d+ of 40 generations, about \\d+ (s|min) left/"
        ".test(document.getElementById('lab-msg').textContent)",
        120,
    )
    assert not tab.js("() => document.getElementById('opt-cancel').hidden")
    tab.page.click("#opt-cancel")
    tab.shows("#lab-msg", "searching: cancelled", 30)
    assert tab.js("() => document.getElementById('opt-cancel').hidden")
    assert not tab.js("() => document.getElementById('opt-run').disabled")
    # the worker was given back: the same tab computes a map at once
    tab.page.fill("#lab-x-n", "8")
    tab.page.fill("#lab-y-n", "8")
    tab.page.click("#lab-compute")
    tab.page.wait_for_selector("#lab-map .heatmaplayer", timeout=120000)


CONTROL_FPS = """() => new Promise(done => {
    let n = 0; const t0 = performance.now();
    const frame = () => { n++; if (performance.now() - t0 < 5000) requestAnimationFrame(frame);
                          else done(n * 1000 / (performance.now() - t0)); };
    requestAnimationFrame(frame); })"""


def control_fps(browser, server, size, windows: int = 1) -> list[float]:
    """The frame rates of the 3D view alone (viser's own page, no dashboard) at ``size`` (the
    cell's), over ``windows`` windows of 5 s one after another, on this machine now: the control
    the dashboard's frame rate is judged against."""
    page = browser.new_page(viewport={"width": size[0], "height": size[1]})
    try:
        page.goto(server.viser_url)
        page.wait_for_selector("canvas", timeout=30000)
        page.wait_for_timeout(3000)  # its shaders compile
        return [page.evaluate(CONTROL_FPS) for _ in range(windows)]
    finally:
        page.close()


def test_the_charts_keep_to_their_budget_with_the_3d_view_and_the_compare_panel(browser, tabs, server):
    """Over 10 s of steady state at 1280x720, after the 3D view connected: the charts' drawing
    keeps to its budget (board.js: a share of the page's time, smaller when frames run late) and
    they keep drawing, and the page keeps a frame rate a user can work with, judged against a
    control in the same test: viser's own page alone at the size of the dashboard's 3D cell,
    measured right after over two windows of 5 s (in software WebGL both follow the host's load:
    medians of 22-25 fps on a quiet hour and 5-16 on a busy one, with the same code; the lower
    window is the control, since the other test worker's load comes and goes). The 15 fps target
    is judged by ``python -m bench.server`` (docs/benchmarks.md)."""
    size = (1280, 720)
    tab = tabs(with_3d=True, viewport={"width": size[0], "height": size[1]})
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    httpx.put(server.url + "/api/gait", json={"freq_hz": 1.0}, headers=tab.proof, timeout=10).raise_for_status()
    deadline = time.monotonic() + 30
    while not any("Connected!" in line for line in tab.logs):
        assert time.monotonic() < deadline, "the 3D view did not connect"
        tab.page.wait_for_timeout(200)
    tab.page.click(".drawer-open[data-tab=compare]")
    tab.page.click("#compare-run")
    tab.page.wait_for_selector("#compare-time .legend")
    tab.page.wait_for_timeout(5000)  # the 3D view's shaders compile: not steady yet
    fps = []
    draws0, ms0 = tab.js("() => [fintwinStats.draws, fintwinStats.drawMs]")
    for _ in range(10):
        tab.page.wait_for_timeout(1000)
        fps.append(tab.js("() => fintwinStats.fps"))
    draws1, ms1 = tab.js("() => [fintwinStats.draws, fintwinStats.drawMs]")
    print(
        f"fps at {size[0]}x{size[1]} with the 3D view and the compare panel: median {statistics.median(fps):.1f}, "
        f"min {min(fps):.1f}: {[round(f, 1) for f in fps]}; chart draws {(draws1 - draws0) / 10:.1f}/s, "
        f"{(ms1 - ms0) / 10:.0f} ms/s of script"
    )
    # board.js: a draw's script time counts DRAW_COST = 2.5 times against a budget that accrues
    # with the page's time, wholly while frames come within 40 ms, DRAW_SHARE = 1/4 of it while
    # they run late: so the charts' script is at most 40% of the time, and 10% when late, give or
    # take what the budget carries into the window (up to 60 ms) and one round's overshoot (the
    # charts are drawn in rounds, all of them in one frame: issue 23 item 3)
    round_ms = tab.js("() => fintwinStats.maxRoundMs")
    carry_ms_per_s = max(30, (60 / 2.5 + round_ms) / 10)
    script_ms_per_s, draws_per_s = (ms1 - ms0) / 10, (draws1 - draws0) / 10
    assert script_ms_per_s <= 1000 / 2.5 + carry_ms_per_s, (script_ms_per_s, fps)
    if max(fps) < 20:  # late throughout
        assert script_ms_per_s <= 1000 * 0.25 / 2.5 + carry_ms_per_s, (script_ms_per_s, fps)
    assert draws_per_s >= 1, (draws_per_s, fps)  # the charts are not starved (7 a round)
    left, top, right, bottom = tab.box("#viser")
    tab.close()
    windows = control_fps(browser, server, (round(right - left), round(bottom - top)), windows=2)
    control = min(windows)
    print(
        f"the 3D view alone at {right - left:.0f}x{bottom - top:.0f}: {[round(w, 1) for w in windows]} fps; "
        f"the dashboard's median {statistics.median(fps):.1f} is {statistics.median(fps) / control:.2f} of the lower"
    )
    # the charts may take 40% of the page's time (above), and the dashboard's page composites 17
    # times the control's pixels in software (1280x720 against the cell's 319x165): it keeps a
    # quarter of the 3D view's own frame rate (0.32 in CI's busiest run; about 1 on a quiet
    # machine; a page that froze draws about none, and one that drew its charts unbudgeted
    # fails the budget's assertions above)
    assert statistics.median(fps) >= control / 4, (fps, windows)
