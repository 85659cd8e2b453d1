"""The dashboard on servers of their own (a link that drops, a server that goes and comes back,
a robot whose fin fails), apart from tests/test_browser.py's shared server so that the test
workers run the two files side by side."""

from __future__ import annotations

import httpx
import pytest
from browser import Tab, needs_chromium
from helpers import wait_for
from test_browser import serve

from app.testing import Serve, free_port

pytestmark = [pytest.mark.browser, needs_chromium]


def test_a_dropout_shows_in_the_banner_and_as_a_gap_in_every_chart(browser, tmp_path_factory):
    with serve(tmp_path_factory, "sim://?seed=5") as s:
        tab = Tab(browser, s)
        try:
            tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
            me = tab.proof
            # a fresh robot whose link drops at 3 s of its time for 2.5 s; a gait so that fins flow
            httpx.put(
                s.url + "/api/link", json={"url": "sim://?seed=5&dropout=3:2.5"}, headers=me, timeout=10
            ).raise_for_status()
            wait_for(lambda: httpx.get(s.url + "/api/link", timeout=10).json()["state"] == "up", 10, "the new link")
            httpx.put(s.url + "/api/gait", json={"freq_hz": 1.0}, headers=me, timeout=10).raise_for_status()
            tab.shows("#banner .banner-line", "link down")
            tab.wait("() => document.body.classList.contains('data-stale')")
            assert "phase" not in tab.page.inner_text("#gait-state")  # no frozen "RUN · phase 0.98"
            tab.wait(
                "() => document.getElementById('link-pill').textContent === 'link: up' && "
                "!document.body.classList.contains('data-stale')",
                timeout_s=20,
            )
            tab.wait("() => fintwinStats.draws > 0")
            charts = ["chart-fins", "chart-ax", "chart-ay", "chart-gz", "chart-thrust"]
            tab.wait(
                """(ids) => ids.every(id => { const d = document.getElementById(id).data;
                          return d && d.length && d.every(t => t.y.some(v => v === null)); })""",
                arg=charts,
            )
            # one robot-time range for every chart, the fins chart included (every frame, since
            # issue 23: tests/test_browser_view.py samples it; here, once the link is back)
            tab.wait(
                """(ids) => { const ends = ids.map(id => +document.getElementById(id).layout.xaxis.range[1]);
                                   return Math.max(...ends) - Math.min(...ends) < 0.5 && Math.min(...ends) > 5.5; }""",
                arg=charts,
            )
            assert not [line for line in tab.logs if "Refused to" in line]
            assert not tab.errors
        finally:
            tab.close()


def test_a_lost_server_greys_everything_and_the_page_reconnects(browser, tmp_path_factory):
    port, viser_port = free_port(), free_port()
    data = tmp_path_factory.mktemp("data")
    args = ("--link", "sim://?seed=6", "--viser-port", str(viser_port), "--refit-s", "0")
    first = Serve(*args, data_dir=data, port=port)
    tab = Tab(browser, first)
    try:
        tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
        old_id = tab.client_id
        first.stop()
        tab.wait(
            "() => document.body.classList.contains('offline') && "
            "document.getElementById('banner').textContent.includes('server lost')"
        )
        assert tab.js(
            "() => document.getElementById('gait-fields').disabled && "
            "document.getElementById('record').disabled && document.getElementById('link-connect').disabled"
        )
        assert not tab.js("() => document.getElementById('stop').disabled")
        with Serve(*args, data_dir=data, port=port):
            tab.wait(
                "(old) => !document.body.classList.contains('offline') && fintwinStats.hello.client_id !== old"
                " && document.getElementById('banner').textContent === ''",
                arg=old_id,
                timeout_s=30,
            )
            tab.wait(
                "() => document.getElementById('control').textContent.includes('you have control') && "
                "!document.getElementById('gait-fields').disabled"
            )
        assert not tab.errors
    finally:
        first.stop()
        tab.close()


def test_the_estimate_shows_its_band_its_consistency_and_a_fault_as_an_event_row(browser, tmp_path_factory):
    """Issue 20 item 6, on a server of its own whose simulated robot loses its left fin's force
    (the MuJoCo truth's ``fault=T:left:0``, docs/simulator.md): the header names the verdict of
    the estimator's innovations with the mean NIS and its band; the speed and heading charts draw
    the estimate's ±2σ band (their ``data-band-points``); and the fault the server raises
    (a channel beyond 4σ for 2 s of robot time) is a row in the events log that names the channel,
    its level and the likely causes."""
    with Serve(
        "--link",
        "sim://?seed=43&fault=40:left:0",
        "--no-viser",
        "--refit-s",
        "0",
        data_dir=tmp_path_factory.mktemp("data"),
    ) as srv:
        # the gait first, while nobody holds control (a page takes seconds to open on a busy machine)
        acked = httpx.put(srv.url + "/api/gait", json={"freq_hz": 1.0}, timeout=30)
        acked.raise_for_status()
        assert acked.json()["t_effective_s"] < 28.0, "the gait began too late for the fault at 40 s"
        tab = Tab(browser, srv)
        try:
            tab.wait("() => document.getElementById('control').textContent.includes('you have control')")
            tab.wait(
                "() => /^(consistent|model mismatch|overconfident noise) · NIS [\\d.e+]+ \\[[\\d.]+-[\\d.]+\\]/"
                ".test(document.getElementById('consistency').textContent)",
                30,
            )
            box = tab.js(
                "() => { const n = document.getElementById('consistency'); "
                "return {verdict: n.dataset.verdict, cls: n.className, title: n.title}; }"
            )
            assert box["verdict"] and ("ok" in box["cls"] or "warn" in box["cls"] or "bad" in box["cls"]), box
            assert "chi-square" in box["title"], box
            tab.wait(
                "() => ['chart-speed', 'chart-heading'].every(id => "
                "+(document.getElementById(id).dataset.bandPoints || 0) > 10)",
                30,
            )
            tab.page.click(".drawer-open[data-tab=events]")
            # the fin fails at 40 s of robot time: a gait's usual unmodelled force is learnt from 10 s
            # after the gait began (it began within the page's first seconds: checked below)
            tab.wait(
                "() => [...document.querySelectorAll('#event-log li[data-kind=fault]')]"
                ".some(li => li.classList.contains('bad'))",
                90,
            )
            row = tab.js(
                "() => [...document.querySelectorAll('#event-log li[data-kind=fault]')]"
                ".find(li => li.classList.contains('bad')).textContent"
            )
            assert "fault: " in row and "Likely: " in row, row
            assert "σ RMS, beyond 4σ for 2 s" in row or "x its usual on this gait for 2 s" in row, row
            assert any(f"({ch})" in row for ch in ("accel_x", "accel_y", "gyro_z")), row
            assert tab.errors == [] and tab.csp_violations() == [], tab.errors + tab.csp_violations()
        finally:
            tab.close()
