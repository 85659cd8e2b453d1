"""The lab's bench in a real browser (Debian's headless Chromium, real server): a note made
live with the key `n` is in the session's list, on every chart in replay, in the CSV and in
the MCAP (foxglove.Log); two sessions are overlaid in the compare panel, aligned on a gait
change. Every wait polls a condition with a deadline, on the robot's clock where it can."""

from __future__ import annotations

import csv
import io

import httpx
import pytest
from browser import Tab, needs_chromium
from test_browser import serve

from app.testing import wait_for

pytestmark = [pytest.mark.browser, needs_chromium]
playwright_api = pytest.importorskip("playwright.sync_api")


def recorded_s(c: httpx.Client, sid: int) -> float:
    return c.get(f"/api/sessions/{sid}").json()["duration_s"]


def record_with_change(url: str, name: str, change_s: float, total_s: float) -> int:
    """A session whose gait changes (1 Hz -> 0.6 Hz) after ``change_s`` of robot time."""
    with httpx.Client(base_url=url, timeout=20) as c:
        c.put("/api/gait", json={"freq_hz": 1.0}).raise_for_status()
        sid = c.post("/api/sessions", json={"name": name}).raise_for_status().json()["id"]
        wait_for(lambda: recorded_s(c, sid) >= change_s, 60.0, what=f"{change_s} s recorded")
        c.put("/api/gait", json={"freq_hz": 0.6}).raise_for_status()
        wait_for(lambda: recorded_s(c, sid) >= total_s, 60.0, what=f"{total_s} s recorded")
        c.post(f"/api/sessions/{sid}/stop").raise_for_status()
    return sid


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with serve(tmp_path_factory, "sim://?seed=43") as s:
        s.sessions = {
            "early": record_with_change(s.url, "early change", 1.5, 4.5),
            "late": record_with_change(s.url, "late change", 3.5, 6.0),
        }
        yield s


@pytest.fixture
def tab(browser, server):
    t = Tab(browser, server, name="Ana")
    yield t
    problems = t.errors + t.csp_violations()
    t.close()
    assert not problems, f"page errors or CSP violations: {problems}"


def test_a_note_made_live_is_listed_on_every_chart_in_replay_and_in_the_exports(tab, server):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    tab.page.fill("#session-name", "noted live")
    tab.page.click("#record")
    tab.wait("() => document.getElementById('notes-title').textContent.includes('(recording)')")
    tab.wait("() => /, [0-9]{3,} samples/.test(document.getElementById('recording').textContent)", 30)
    robot_t = tab.js("() => fintwinStats.lastSample.t_s")
    tab.page.locator("body").press("n")
    tab.page.wait_for_selector("#note-text")
    tab.page.fill("#note-text", "fin <b>L2</b> touched the wall")
    tab.page.click("dialog button[type=submit]")
    tab.shows("#note-list li", "Ana: fin <b>L2</b> touched the wall")
    assert tab.js("() => document.querySelectorAll('#note-list b').length") == 0  # text, never markup
    sid = tab.js("() => +document.getElementById('notes-title').textContent.match(/session ([0-9]+)/)[1]")
    tab.page.click("#record")  # stop recording
    tab.wait("() => !document.getElementById('record').classList.contains('recording')")
    with httpx.Client(base_url=server.url, timeout=30) as c:
        (note,) = c.get(f"/api/sessions/{sid}/annotations").json()["annotations"]
        assert note["author"] == "Ana" and robot_t - 0.5 <= note["t_s"] <= robot_t + 0.5
        rows = list(csv.DictReader(io.StringIO(c.get(f"/api/sessions/{sid}/export?format=csv").text)))
        assert [r["annotation"] for r in rows if r["annotation"]] == ["Ana: fin <b>L2</b> touched the wall"]
        reader = make_reader(
            io.BytesIO(c.get(f"/api/sessions/{sid}/export?format=mcap").content), decoder_factories=[DecoderFactory()]
        )
        logs = [(s.name, m.message) for s, _, _, m in reader.iter_decoded_messages(topics=["/annotations"])]
        assert logs == [("foxglove.Log", "fin <b>L2</b> touched the wall")]
        names = {
            ch.topic: reader.get_summary().schemas[ch.schema_id].name for ch in reader.get_summary().channels.values()
        }
        assert names["/tf"] == "foxglove.FrameTransform" and names["/scene"] == "foxglove.SceneUpdate"
    # in replay: listed, a click seeks there, and every chart draws it
    tab.wait("(id) => !!document.querySelector(`#session-list li[data-id='${id}'] button.replay`)", arg=sid)
    tab.page.click(f"#session-list li[data-id='{sid}'] button.replay")
    tab.wait("() => document.getElementById('notes-title').textContent.includes('(replayed)')")
    tab.page.click("#note-list .note-seek")
    charts = ["chart-fins", "chart-ax", "chart-ay", "chart-gz", "chart-thrust", "chart-speed", "chart-heading"]
    tab.wait(
        """([ids, t]) => ids.every(id => { const l = document.getElementById(id).layout;
                  return l && (l.shapes || []).some(s => Math.abs(s.x0 - t) < 1e-3); })""",
        30,
        [charts, note["t_s"]],
    )
    tab.page.click("#live-back")
    tab.wait("() => document.getElementById('timeline').hidden")


def test_two_sessions_overlaid_and_aligned_on_a_gait_change(tab, server):
    early, late = server.sessions["early"], server.sessions["late"]
    tab.page.click("button.drawer-open[data-tab=compare]")
    tab.page.click("#runs-box > summary")
    for sid in (early, late):
        tab.wait("(id) => !!document.querySelector(`#runs-pick input[value='${id}']`)", arg=sid)
        tab.page.check(f"#runs-pick input[value='{sid}']")
    tab.page.select_option("#runs-align", "event")
    tab.page.select_option("#runs-event", "gait:0")
    tab.page.fill("#runs-t0", "0.2")
    tab.page.fill("#runs-t1", "1.8")
    tab.page.click("#runs-go")
    tab.wait("() => window.fintwinRuns && fintwinRuns.runs.length === 2", 60)
    runs = tab.js("() => fintwinRuns.runs")
    at = [r["event"]["sess_s"] for r in runs]
    assert at[1] - at[0] > 1.0, at  # the changes came at different session times
    for r, sid in zip(runs, (early, late), strict=True):
        assert r["session_id"] == sid and "0.6 Hz" in r["event"]["label"]
        gait_x = [m["x"] for m in r["marks"] if m["kind"] == "gait"]
        assert min(abs(x) for x in gait_x) < 1e-6  # the change is at 0 on the shared axis
        assert r["range"]["from"] >= 0.2 and r["range"]["to"] <= 1.8 and r["stats"]["ax"]["n"] > 100
    # both drawn, one trace each, over the shared axis; the folded cycles; one table row each
    traces = tab.js("() => document.getElementById('runs-time').data.map(t => [t.name, Math.min(...t.x)])")
    assert [t[0] for t in traces] == [r["label"] for r in runs]
    assert traces[0][1] == pytest.approx(-at[0], abs=0.05) and traces[1][1] == pytest.approx(-at[1], abs=0.05)
    assert tab.js("() => document.querySelectorAll('#runs-stats tbody tr').length") == 2
    assert tab.js("() => document.getElementById('runs-fold').data.length") >= 2
    # and each run's predicted path in the range, top down
    paths = tab.js("() => document.getElementById('runs-path').data.map(t => t.x.length)")
    assert len(paths) == 2 and min(paths) > 10


def test_an_exact_value_typed_into_a_slider_and_a_chart_as_png(tab, server):
    tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
    tab.wait("() => !!document.querySelector('output[for=g-freq_hz]')")
    step = float(tab.js("() => document.getElementById('g-freq_hz').step"))
    tab.page.dblclick("output[for=g-freq_hz]")
    tab.page.fill("#exact-value", "9")
    tab.page.click("dialog button[type=submit]")
    tab.shows(".dialog-error", "outside")  # refused, with the reason
    value = round(round(0.85 / step) * step, 6)
    tab.page.fill("#exact-value", str(value))
    tab.page.click("dialog button[type=submit]")
    tab.wait("(v) => Math.abs(+document.getElementById('g-freq_hz').value - v) < 1e-9", arg=value)
    tab.wait(
        "() => !document.getElementById('gait-pending').hidden || "
        "document.getElementById('gait-msg').textContent.startsWith('acked')"
    )
    # any chart as a PNG (the modebar's camera), under the page's CSP
    png = tab.js("() => Plotly.toImage(document.getElementById('chart-ax'), {format: 'png', width: 400, height: 300})")
    assert png.startswith("data:image/png;base64,") and len(png) > 2000
    titles = tab.js("() => [...document.querySelectorAll('#chart-ax .modebar-btn')].map(b => b.dataset.title || '')")
    assert any("png" in t.lower() for t in titles), titles
