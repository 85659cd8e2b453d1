"""Issue 23 items 1-3 and the refusals of item 9, in Chromium against real servers:

- a page whose main thread is blocked for 6 s keeps its socket, its control and its replay (the
  page's silence check counts only time it was awake; the server's pings decide); a tab cut off
  the network for 6 s comes back as the same viewer, with its control and its replay;
- every chart shows the same robot-time range at every animation frame, live, in replay and
  on a page slowed four times (it draws fewer points then, never another range);
- a refusal names the slider that moved and the value refused, and goes when its cause does
  (the link back up);
- the 3D view shows the fish after minutes of turning gaits (robot time accelerated), with
  viser's panel folded and its notices hidden in the dashboard's cell, the path drawn from above
  beside it, and the dashboard's dark theme reaching it.

Every wait polls a condition with a deadline, on the robot's or the page's own clock.
"""

from __future__ import annotations

import io
import time

import httpx
import pytest
from browser import Tab, needs_chromium
from test_browser import record, serve, set_slider

from app.testing import free_port

pytestmark = [pytest.mark.browser, needs_chromium]
playwright_api = pytest.importorskip("playwright.sync_api")

CHARTS = ["chart-fins", "chart-ax", "chart-ay", "chart-gz", "chart-thrust", "chart-speed", "chart-heading"]


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with serve(tmp_path_factory, "sim://?seed=23") as s:
        s.sessions = {"plain": record(s.url, "a plain run", 6.0)}
        yield s


def has_control(tab: Tab, name: str) -> None:
    tab.wait("(n) => document.getElementById('control').textContent.includes('you have control (' + n + ')')", arg=name)


def replaying_beside(tabs, server) -> tuple[Tab, Tab]:
    """Ana holds control and replays the plain session slowly (6 s of session: a minute of
    replay); Bo watches live and sees that Ana has control."""
    ana = tabs(name="Ana")
    has_control(ana, "Ana")
    bo = tabs(name="Bo")
    bo.wait("() => document.getElementById('control').textContent.includes('control: Ana')")
    ana.page.click(f"#session-list li[data-id='{server.sessions['plain']}'] button.replay")
    ana.wait("() => document.body.classList.contains('replaying') && fintwinStats.lastSample.source === 'replay'")
    ana.page.select_option("#replay-speed", "0.1")  # 6 s of session: a minute of replay
    ana.wait("() => document.getElementById('replay-speed').value === '0.1'")
    return ana, bo


def still_its_own_replay(ana: Tab) -> None:
    """Ana's replay is still hers and obeys her (pause, then back to live), and no notice says
    her viewer was lost."""
    ana.page.click("#replay-play")
    ana.wait("() => document.getElementById('replay-name').textContent.includes('paused')")
    assert not [t for t in ana.page.locator("#notices").all_inner_texts() if "no viewer" in t]
    ana.page.click("#live-back")
    ana.wait("() => !document.body.classList.contains('replaying') && fintwinStats.lastSample.source === 'live'")


# --- item 2: a busy page --------------------------------------------------------------------------
def test_a_page_blocked_for_6_s_keeps_its_socket_its_control_and_its_replay(tabs, server):
    ana, bo = replaying_beside(tabs, server)
    me, links = ana.client_id, ana.js("() => ({...fintwinLinks})")
    blocked_ms = ana.js(
        "() => { const t = performance.now(); while (performance.now() - t < 6000) {} return performance.now() - t; }"
    )
    assert blocked_ms >= 6000
    # awake again: the replay moves on (its own session time: 0.3 s more), on the same socket
    at = ana.js("() => fintwinStats.lastSample.session_s")
    ana.wait(
        "(at) => fintwinStats.lastSample.source === 'replay' && fintwinStats.lastSample.session_s > at + 0.3", 30, at
    )
    # and some more of the page's own ticks (its silence check runs every 2 s)
    n = ana.js("() => fintwinStats.messages")
    ana.wait("(n) => fintwinStats.messages > n + 100", 30, n)
    assert ana.js("() => ({...fintwinLinks})") == links, "the page closed or reopened its socket"
    assert ana.client_id == me
    has_control(ana, "Ana")
    assert "control: Ana" in bo.page.inner_text("#control")
    assert bo.js("() => document.getElementById('gait-fields').disabled")
    # its replay is still its own and obeys it
    still_its_own_replay(ana)


def test_a_tab_cut_off_the_network_comes_back_as_itself_with_its_control_and_its_replay(tabs, server):
    """A tab whose network goes for 6 s (Chromium's own offline mode: nothing in or out) loses
    its socket, and when the network is back it reconnects as the same viewer within the
    server's grace period: the same id, told it resumed, still holding control, its replay
    still its own and obeying it; the other tab never got control meanwhile."""
    ana, bo = replaying_beside(tabs, server)
    me, opened = ana.client_id, ana.js("() => fintwinLinks.opened")
    ana.page.context.set_offline(True)
    try:
        ana.wait("() => document.body.classList.contains('offline') || !!document.querySelector('#banner .lost')", 30)
        ana.page.wait_for_timeout(6000)  # the cut's length: what is tested is what follows it
        assert "control: Ana" in bo.page.inner_text("#control")  # nobody took it meanwhile
    finally:
        ana.page.context.set_offline(False)
    ana.wait("(n) => fintwinLinks.opened > n && fintwinLinks.resumed > 0 && fintwinStats.hello", 60, opened)
    assert ana.client_id == me
    has_control(ana, "Ana")
    assert "control: Ana" in bo.page.inner_text("#control")
    at = ana.js("() => fintwinStats.lastSample.session_s")
    ana.wait(
        "(at) => fintwinStats.lastSample.source === 'replay' && fintwinStats.lastSample.session_s > at + 0.2", 30, at
    )
    still_its_own_replay(ana)


# --- item 3: one clock ----------------------------------------------------------------------------
SAMPLE_RANGES = """([ids, rounds, least, most]) => new Promise(done => {
  const log = [];
  const r0 = fintwinStats.rounds, f0 = fintwinStats.frames, t0 = performance.now();
  const tick = () => {
    log.push(ids.filter(id => document.getElementById(id).offsetParent).map(id => {
      const l = document.getElementById(id).layout;
      return l && l.xaxis && l.xaxis.range ? l.xaxis.range.map(Number) : null;
    }));
    const more = log.length < least || fintwinStats.rounds < r0 + rounds;
    if (performance.now() - t0 < most && more) requestAnimationFrame(tick);
    else done({log, detail: fintwinStats.detail, rounds: fintwinStats.rounds - r0,
               fps: 1000 * (fintwinStats.frames - f0) / (performance.now() - t0)});
  };
  requestAnimationFrame(tick);
})"""


def ranges_agree(tab: Tab, rounds: int = 4) -> dict:
    """Sample every visible chart's x range at every animation frame until the charts were drawn
    ``rounds`` times more (at least 60 frames, at most 3 minutes: on a machine whose cores are all
    busy a round of seven charts took 1.2 s of script, and the budget spaces them out so): at each
    frame they show one range, and it moved meanwhile (the check is not empty)."""
    got = tab.js(SAMPLE_RANGES, [CHARTS, rounds, 60, 180000])
    log = got["log"]
    assert all(len(f) == len(CHARTS) for f in log), "a chart is hidden"
    bad = [
        (i, f)
        for i, f in enumerate(log)
        if any(r is None or abs(r[0] - f[0][0]) > 1e-9 or abs(r[1] - f[0][1]) > 1e-9 for r in f)
    ]
    assert not bad, f"{len(bad)} of {len(log)} frames show different time ranges, e.g. frame {bad[0][0]}: {bad[0][1]}"
    assert got["rounds"] >= rounds and len({tuple(f[0]) for f in log}) >= rounds, got["rounds"]
    by = tab.js("() => fintwinStats.byChart")
    print(
        f"{len(log)} frames, {got['rounds']} rounds, {got['fps']:.1f} fps, detail {got['detail']:.2f}; ms per draw "
        + ", ".join(f"{k.removeprefix('chart-')} {v['ms'] / max(1, v['draws']):.0f}" for k, v in by.items())
    )
    return got


def test_every_chart_shows_the_same_time_range_at_every_frame_live_in_replay_and_slowed(tabs, server):
    tab = tabs()
    tab.wait("() => fintwinStats.rounds > 2")
    ranges_agree(tab)
    tab.page.click(f"#session-list li[data-id='{server.sessions['plain']}'] button.replay")
    tab.wait("() => document.body.classList.contains('replaying') && fintwinStats.lastSample.source === 'replay'")
    tab.page.select_option("#replay-speed", "0.1")  # 6 s of session: a minute of replay
    tab.wait("() => document.getElementById('replay-speed').value === '0.1'")
    ranges_agree(tab, 3)
    tab.page.click("#live-back")
    tab.wait("() => !document.body.classList.contains('replaying') && fintwinStats.lastSample.source === 'live'", 30)
    # four times slower: still one range. (On a loaded machine frames ran late and the charts drew
    # fewer points, detail 0.30; on a quiet one even 25x keeps up, so fewer points is printed, not
    # asserted)
    cdp = tab.context.new_cdp_session(tab.page)
    try:
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": 4})
        ranges_agree(tab, 3)
        print("detail at 4x slower:", tab.js("() => fintwinStats.detail"))
    finally:
        cdp.send("Emulation.setCPUThrottlingRate", {"rate": 1})


# --- item 9: refusals -----------------------------------------------------------------------------
def test_a_refusal_names_the_slider_and_the_value_and_goes_when_its_cause_does(tabs, server):
    tab = tabs()
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    me = tab.proof
    httpx.put(server.url + "/api/gait", json={"freq_hz": 1.0}, headers=me, timeout=10).raise_for_status()
    tab.wait("() => +document.getElementById('g-freq_hz').value === 1")
    set_slider(tab, "freq_hz", 3)  # too fast for the servos: refused, named
    tab.wait("() => document.getElementById('gait-msg').textContent.startsWith('refused')")
    msg = tab.page.inner_text("#gait-msg")
    assert msg.startswith("refused frequency 3.00 Hz: ") and "deg/s" in msg and "the robot runs 1.00 Hz" in msg, msg
    assert tab.js("() => document.querySelector('[data-field=freq_hz]').dataset.refused") == "3"
    # the link goes down: a change is refused for that, and the refusal goes when it is back
    url = httpx.get(server.url + "/api/link", timeout=10).json()["url"]
    httpx.put(server.url + "/api/link", json={"url": None}, headers=me, timeout=10).raise_for_status()
    try:
        tab.wait("() => document.getElementById('link-pill').textContent !== 'link: up'")
        set_slider(tab, "gamma1_deg", 60)
        tab.wait("() => document.getElementById('gait-msg').textContent.startsWith('refused sweep end 60°')")
        assert tab.js("() => document.querySelector('[data-field=gamma1_deg]').classList.contains('refused')")
        assert not tab.js("() => document.querySelector('[data-field=freq_hz]').classList.contains('refused')")
    finally:
        httpx.put(server.url + "/api/link", json={"url": url}, headers=me, timeout=10).raise_for_status()
    tab.wait("() => document.getElementById('link-pill').textContent === 'link: up'", 30)
    tab.wait(
        "() => !document.getElementById('gait-msg').textContent.startsWith('refused') && "
        "!document.querySelector('#gait-fields .slider.refused')"
    )


# --- item 1: the 3D view --------------------------------------------------------------------------
def fish_pixels(png: bytes) -> int:
    """Pixels of the fish's blue body (70, 140, 220 at 85% over the floor, lit): blue well above
    red and green. The floor and the trail are grey, the panel's fold bar and notices are not blue."""
    from PIL import Image

    im = Image.open(io.BytesIO(png)).convert("RGB")
    return sum(1 for r, g, b in im.getdata() if b > 140 and b - r > 70 and b - g > 25)


def shot_3d(tab: Tab) -> bytes:
    """The 3D view's part of the cell, as the page draws it (a busy page with software WebGL may
    take tens of seconds to give a frame)."""
    x0, y0, x1, y1 = tab.box("#viser")
    return tab.page.screenshot(clip={"x": x0, "y": y0, "width": x1 - x0, "height": y1 - y0}, timeout=180000)


def wait_3d(tab: Tab, timeout_s: float = 60) -> None:
    deadline = time.monotonic() + timeout_s
    while not any("Connected!" in line for line in tab.logs):
        assert time.monotonic() < deadline, "the 3D view did not connect:\n" + "\n".join(tab.logs[-20:])
        tab.page.wait_for_timeout(200)


@pytest.mark.timeout(1500)  # 10 minutes of robot time, at what a busy machine gives (2-6 times real time)
def test_the_3d_view_shows_the_fish_after_minutes_of_turning_with_its_panel_folded(browser, tmp_path_factory):
    from app.testing import Serve

    # the IMU at 25 Hz: the robot's time runs 14x the wall's on a quiet machine (8x at 100 Hz),
    # and the fish and its camera do not depend on how often the IMU reports
    with Serve(
        "--link",
        "sim://?seed=29&realtime=0&imu=25",
        "--viser-port",
        str(free_port()),
        "--refit-s",
        "0",
        data_dir=tmp_path_factory.mktemp("data"),
    ) as srv:
        tab = Tab(browser, srv, with_3d=True)
        try:
            tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
            wait_3d(tab)
            tab.wait("() => document.getElementById('view3d').dataset.panel === 'folded'", 30)
            frame = tab.page.frame_locator("#viser")
            sheet = (
                "() => { const d = document.getElementById('viser').contentDocument; "
                "const s = [...d.querySelectorAll('.mantine-Paper-root')]"
                ".find(n => n.style.position === 'fixed'); "
                "return s ? s.getBoundingClientRect().height : 0; }"
            )
            try:
                tab.wait(f"() => ({sheet})() < 80", 30)  # folded (it slides shut in 0.3 s)
            except AssertionError:
                raise AssertionError(f"viser's panel is open in the cell ({tab.js(sheet):.0f} px high)") from None
            assert (
                frame.get_by_text("Software WebGL rendering detected").count() == 0
                or not frame.get_by_text("Software WebGL rendering detected").first.is_visible()
            )
            # turning gaits, one side then the other, for 10 minutes of the robot's time
            me = tab.proof
            gaits = [
                {"freq_hz": 1.0, "gamma1_deg": 70, "scale_left": 0.3, "scale_right": 1.0},
                {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 1.0, "scale_right": 0.4},
                {"freq_hz": 0.8, "gamma1_deg": 70, "scale_left": 1.0, "scale_right": 1.0},
            ]
            start = tab.js("() => fintwinStats.lastSample.t_s")
            k = 0
            wall0 = time.monotonic()
            while True:
                r = httpx.put(srv.url + "/api/gait", json=gaits[k % len(gaits)], headers=tab.proof, timeout=20)
                assert r.status_code == 200, (r.text, tab.js("() => ({...fintwinLinks})"), me, tab.proof)
                k += 1
                target = start + 60 * k
                tab.wait("(t) => fintwinStats.lastSample && fintwinStats.lastSample.t_s > t", 300, target)
                print(f"robot t +{target - start:.0f} s at wall +{time.monotonic() - wall0:.0f} s", flush=True)
                if target - start >= 600:
                    break
            print(f"10 min of robot time in {time.monotonic() - wall0:.0f} s of wall time, {k} gaits")
            tab.wait("() => +(document.getElementById('track2d').dataset.points || 0) > 20")
            # the fish is drawn: poll a few screenshots (the view updates 20 times a second)
            deadline = time.monotonic() + 30
            while True:
                png = shot_3d(tab)
                n = fish_pixels(png)
                if n >= 40:
                    break
                if time.monotonic() >= deadline:  # the evidence, for whoever reads the failure
                    shots = tmp_path_factory.mktemp("shots")
                    (shots / "view3d.png").write_bytes(png)
                    tab.page.screenshot(path=str(shots / "page.png"))
                    raise AssertionError(f"the fish is not in the 3D view ({n} fish-blue pixels): {shots}")
                tab.page.wait_for_timeout(500)
            assert tab.errors == [] and tab.csp_violations() == [], tab.errors + tab.csp_violations()
        finally:
            tab.close()


def test_the_dark_theme_reaches_the_3d_view(tabs, server):
    tab = tabs(with_3d=True, color_scheme="dark")
    wait_3d(tab)
    assert "darkMode" in tab.js("() => document.getElementById('viser').src")
    tab.wait("() => document.getElementById('view3d').dataset.panel === 'folded'", 30)
    from PIL import Image

    im = Image.open(io.BytesIO(shot_3d(tab))).convert("L")
    w, h = im.size
    top = im.crop((0, 0, w, h // 3))  # sky, above the floor
    mean = sum(top.getdata()) / (top.size[0] * top.size[1])
    assert mean < 90, f"the 3D view is light in the dark theme (mean grey {mean:.0f})"
