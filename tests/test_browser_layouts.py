"""Issue 23 item 6, "plots a researcher asks for": the field picker and saved layouts, in Chromium
against a real server with the simulated robot; and that the picker offers every number a
Sample carries (static/js/fields.js against the generated static/js/stream-types.js)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import httpx
import pytest
from browser import Tab, needs_chromium
from test_browser import serve

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ["chart-fins", "chart-ax", "chart-ay", "chart-gz", "chart-thrust", "chart-speed", "chart-heading"]

NINE = ["ax", "ay", "az", "gx", "gy", "gz", "phase", "p_ax", "p_ay"]  # one more than a chart takes
# the charts shown, in the grid's order, with their fields
SHOWN = """() => [...document.querySelectorAll('#grid .cell:not([hidden]) .chart')]
  .map(c => [c.id, c.dataset.fields || ''])"""
# how many points with a value the trace of this name has on that chart (-1: no such trace)
POINTS = """([id, name]) => { const el = document.getElementById(id);
  const t = el && el.data ? el.data.find(t => t.name === name) : null;
  return t ? t.y.filter(v => v !== null).length : -1; }"""


def test_the_picker_offers_every_number_a_sample_carries():
    types = (ROOT / "static" / "js" / "stream-types.js").read_text(encoding="utf-8")
    fields = (ROOT / "static" / "js" / "fields.js").read_text(encoding="utf-8")
    paths = set(re.findall(r'"((?:meas|pred|est)\.\w+(?:\[\d\])*|phase)"', fields))
    missing = []
    for typedef, prefix in (("Meas", "meas"), ("Pred", "pred"), ("Est", "est")):
        block = re.search(r"@typedef \{Object\} " + typedef + r"\n(.*?)\*/", types, re.S)
        assert block, typedef
        for kind, name in re.findall(r"@property \{([^}]*)\} (\w+)", block.group(1)):
            if kind == "number":
                ok = f"{prefix}.{name}" in paths
            else:
                assert "Array" in kind, (typedef, name, kind)
                ok = any(p.startswith(f"{prefix}.{name}[") for p in paths)
            if not ok:
                missing.append(f"{prefix}.{name}")
    assert "phase" in paths
    assert not missing, f"static/js/fields.js lacks {missing}"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with serve(tmp_path_factory, "sim://?seed=6") as s:
        httpx.put(
            s.url + "/api/gait", json={"freq_hz": 1.0}, timeout=20
        ).raise_for_status()  # a prediction, an estimate
        yield s


def ready(tab: Tab) -> None:
    tab.wait("() => window.fintwinStats && fintwinStats.hello !== null && fintwinStats.samples > 20", 60)


def tick(tab: Tab, title: str, ids: list[str]) -> None:
    """In the open field picker, tick these fields and apply."""
    dlg = tab.page.locator("dialog[open]")
    dlg.get_by_text(title).wait_for()
    for f in ids:
        dlg.locator(f"input[name=field][value='{f}']").check()
    dlg.get_by_role("button", name="apply").click()
    tab.wait("() => !document.querySelector('dialog[open]')")


@pytest.mark.browser
@needs_chromium
def test_a_field_added_is_drawn_saved_and_restored_after_a_reload(tabs, server):
    tab = tabs()
    assert tab.js(SHOWN) == [[c, ""] for c in DEFAULT]
    # a new chart of two fields, and a field added to a built-in chart
    tab.page.click("#chart-add")
    tick(tab, "A new chart", ["az", "e_u"])
    tab.page.click("#chart-ax + .chart-tools button.chart-fields")
    tick(tab, "Fields added to", ["p_qs"])
    tab.page.select_option("#window", "30")
    assert tab.js(SHOWN) == [[c, "p_qs" if c == "chart-ax" else ""] for c in DEFAULT] + [["chart-custom-1", "az e_u"]]
    # drawn with data, in the same rounds as the others
    for chart, name in (
        ("chart-custom-1", "IMU a_z"),
        ("chart-custom-1", "est. u"),
        ("chart-ax", "model X/m_b (m/s²)"),
    ):
        tab.wait("(a) => (" + POINTS + ")(a) > 20", 30, [chart, name])
    tab.wait("() => (fintwinStats.byChart['chart-custom-1'] || {draws: 0}).draws > 2")
    # saved under a name
    tab.page.select_option("#layout", label="save as…")
    dlg = tab.page.locator("dialog[open]")
    dlg.locator("input[name=value]").fill("wide u")
    dlg.get_by_role("button", name="save").click()
    tab.wait("() => document.getElementById('layout').value === 'wide u'")
    # ... and restored after a reload
    tab.page.reload()
    ready(tab)
    assert tab.js("() => document.getElementById('layout').value") == "wide u"
    assert tab.js("() => document.getElementById('window').value") == "30"
    assert tab.js(SHOWN) == [[c, "p_qs" if c == "chart-ax" else ""] for c in DEFAULT] + [["chart-custom-1", "az e_u"]]
    tab.wait("(a) => (" + POINTS + ")(a) > 20", 30, ["chart-custom-1", "est. u"])
    # the default again: the added chart goes, the field added too (the saved layout stays)
    tab.page.select_option("#layout", "")
    tab.wait("(want) => JSON.stringify((" + SHOWN + ")()) === JSON.stringify(want)", 10, [[c, ""] for c in DEFAULT])
    assert tab.js("() => document.getElementById('window').value") == "10"
    assert "wide u" in tab.js("() => localStorage.getItem('fintwin-layouts')")


@pytest.mark.browser
@needs_chromium
def test_a_corrupt_stored_layout_falls_back_to_the_default_without_an_error(tabs, server):
    tab = tabs()
    errors: list[str] = []
    tab.page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    hostile = (
        '{"evil": {"v": 1, "window": 10, "charts": [{"chart": "__proto__", "fields": ["constructor"]}]},'
        ' "<img src=x onerror=alert(1)>": {"v": 1, "window": 1e309, "charts": null}}'
    )
    tab.js(
        "(s) => { localStorage.setItem('fintwin-layouts', s); localStorage.setItem('fintwin-layout', 'evil'); }",
        hostile,
    )
    tab.page.reload()
    ready(tab)
    assert tab.js(SHOWN) == [[c, ""] for c in DEFAULT]
    assert tab.js("() => document.getElementById('layout').value") == ""
    # no bad name listed: the default, "save as…" and "delete…" (disabled)
    assert tab.js("() => [...document.getElementById('layout').options].map(o => o.text)") == [
        "layout: default",
        "save as…",
        "delete…",
    ]
    tab.shows("#notices", "could not be read")
    tab.wait("() => fintwinStats.draws > 7")
    # more of what storage may hold, read by the page's own module: nothing of it is taken
    bad = [
        "not json {",
        '"a string"',
        "null",
        "[]",
        '{"x": {"v": 2, "window": 10, "charts": []}}',
        '{"x": {"v": 1, "window": 10, "charts": [{"chart": "custom", "fields": []}]}}',
        '{"x": {"v": 1, "window": 10, "charts": [{"chart": "ax", "fields": ["nope"]}]}}',
        '{"x": {"v": 1, "window": 10, "charts": [{"chart": "ax", "fields": []}, {"chart": "ax", "fields": []}]}}',
        json.dumps({"x": {"v": 1, "window": 10, "charts": [{"chart": "custom", "fields": NINE}]}}),
        '{"": {"v": 1, "window": 10, "charts": []}, "default": {"v": 1, "window": 10, "charts": []}}',
        '{"a\\u0000b": {"v": 1, "window": 10, "charts": []}}',
    ]
    got = tab.js(
        """async (bad) => { const { readLayouts } = await import('/static/js/layouts.js');
             return bad.map(s => { localStorage.setItem('fintwin-layouts', s); const r = readLayouts();
                                   return [r.layouts.size, r.bad]; }); }""",
        bad,
    )
    assert got == [[0, True]] * len(bad)
    assert not errors, errors
    assert not tab.errors, tab.errors
