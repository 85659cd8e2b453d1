"""Make the pictures of docs/gait-lab.md and docs/calibration.md (run by hand, not by a test):

    python docs/figures.py [--only lab|calibration]

- docs/gait-lab-map.png: the dashboard's gait lab with a 32x32 map of speed over frequency and
  sweep end (the robot's gait starred, the gaits the servos cannot run crossed out);
- docs/gait-lab-optimize.png: the same panel after "find the best gait" at 1 Hz;
- docs/gait-lab-fin-span.png: a fin design study from ``fintwin sweep`` (speed and power
  against the fin's span at three frequencies), drawn with plotly.js from the plotly wheel.

- docs/calibration.png: the dashboard's calibrate panel after a fit of a recorded session
  (the simulated robot's default truth: fins that push 75%, servos 40 ms late, a body drag,
  a misaligned IMU), its report and its plots.

Each starts ``fintwin serve`` on free ports with the simulated robot and photographs Debian's
headless Chromium.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.testing import Serve, fintwin, free_port, launch, wait_for  # noqa: E402


def panel_pictures(page, server) -> None:
    page.goto(server.url + "/dashboard/")
    page.wait_for_function(
        "() => document.getElementById('control').textContent.includes('you have control')", timeout=30000
    )
    page.click("button.drawer-open[data-tab='lab']")
    page.wait_for_selector("#lab:not([hidden])")
    page.click("#lab-compute")
    page.wait_for_function(
        "() => !document.getElementById('lab-spinner') || document.getElementById('lab-spinner').hidden", timeout=120000
    )
    page.wait_for_selector("#lab-map .main-svg", timeout=60000)
    page.wait_for_timeout(1500)
    page.locator("#drawer").screenshot(path=str(ROOT / "docs" / "gait-lab-map.png"))
    page.select_option("#opt-objective", "max-speed")
    page.click("#opt-run")
    page.wait_for_selector("#opt-summary table", timeout=300000)
    page.wait_for_timeout(500)
    page.locator("#drawer").screenshot(path=str(ROOT / "docs" / "gait-lab-optimize.png"))


FIN_SPAN_PAGE = """<!doctype html><html><head><meta charset="utf-8">
<script src="%(plotly)s"></script></head><body style="margin:0;font-family:sans-serif">
<div id="p" style="width:900px;height:420px"></div>
<script>
const rows = %(rows)s;
const freqs = [...new Set(rows.map(r => r.freq_hz))];
const traces = [];
freqs.forEach((f, i) => {
  const rs = rows.filter(r => r.freq_hz === f);
  traces.push({x: rs.map(r => 1000 * r["fin.span_m"]), y: rs.map(r => r.speed_m_s), name: `speed, ${+f.toFixed(2)} Hz`,
               mode: "lines+markers", line: {color: ["#1f77b4", "#2ca02c", "#d62728"][i]}});
  traces.push({x: rs.map(r => 1000 * r["fin.span_m"]), y: rs.map(r => 1000 * r.power_W),
               name: `power, ${+f.toFixed(2)} Hz`, yaxis: "y2", mode: "lines",
               line: {dash: "dot", color: ["#1f77b4", "#2ca02c", "#d62728"][i]}});
});
Plotly.newPlot("p", traces, {title: {text: "A fin design study: the span, with the tip 100 mm from the pivot (paper)"},
  xaxis: {title: {text: "fin span (mm)"}}, yaxis: {title: {text: "speed at steady state (m/s)"}},
  yaxis2: {title: {text: "fin power (mW)"}, overlaying: "y", side: "right"},
  legend: {orientation: "h", y: -0.2}, margin: {l: 60, r: 60, t: 40, b: 90}}, {staticPlot: true});
</script></body></html>"""


def fin_span_picture(browser, server, work: Path) -> None:
    out = work / "span.csv"
    fintwin(
        "sweep",
        "--vary",
        "freq_hz=0.8:1.6:3",
        "--vary",
        "fin.span_m=0.03:0.1:15",
        "--out",
        str(out),
        "--metrics",
        "speed_m_s,power_W",
        check=True,
        timeout=600,
    )
    import csv

    rows = [
        {k: (float(v) if k not in ("steady", "feasible", "why") else v) for k, v in r.items()}
        for r in csv.DictReader(out.open())
    ]
    page = browser.new_page(viewport={"width": 900, "height": 420})
    page.set_content(FIN_SPAN_PAGE % {"plotly": server.url + "/vendor/plotly.min.js", "rows": json.dumps(rows)})
    page.wait_for_selector("#p .main-svg")
    page.locator("#p").screenshot(path=str(ROOT / "docs" / "gait-lab-fin-span.png"))
    page.close()


GAITS = (
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
)


def calibration_picture(p) -> None:
    with (
        tempfile.TemporaryDirectory() as data,
        Serve("--link", "sim://?seed=3&realtime=0", "--no-viser", "--refit-s", "0", data_dir=Path(data)) as server,
    ):
        api = httpx.Client(base_url=server.url, timeout=60)
        sid = api.post("/api/sessions", json={"name": "three gaits, default truth"}).json()["id"]
        for k, g in enumerate(GAITS, start=1):
            api.put("/api/gait", json=g).raise_for_status()
            wait_for(lambda k=k: api.get(f"/api/sessions/{sid}").json()["duration_s"] >= 16 * k, 180, what=f"gait {k}")
        api.post(f"/api/sessions/{sid}/stop").raise_for_status()
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1280, "height": 900})
        page.goto(server.url + "/dashboard/")
        page.wait_for_function(
            "() => document.getElementById('control').textContent.includes('you have control')", timeout=30000
        )
        page.click("button.drawer-open[data-tab='calibrate']")
        page.wait_for_selector("#calibrate:not([hidden])")
        page.select_option("#fit-session", str(sid))
        page.select_option("#fit-from", "extended")
        page.click("#fit-start")
        page.wait_for_selector("#fit-report table", timeout=300000)
        page.wait_for_selector("#fit-residual .main-svg", timeout=60000)
        page.wait_for_timeout(1500)
        page.locator("#drawer").screenshot(path=str(ROOT / "docs" / "calibration.png"))
        browser.close()


def main() -> int:
    import argparse

    from playwright.sync_api import sync_playwright

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", choices=("lab", "calibration"), default=None)
    args = ap.parse_args()
    with sync_playwright() as p:
        if args.only in (None, "lab"):
            with (
                tempfile.TemporaryDirectory() as data,
                Serve(
                    "--link", "sim://?seed=7", "--viser-port", str(free_port()), "--refit-s", "0", data_dir=Path(data)
                ) as server,
            ):
                httpx.Client(base_url=server.url, timeout=20).put("/api/gait", json={"freq_hz": 1.0}).raise_for_status()
                browser = launch(p)
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                panel_pictures(page, server)
                fin_span_picture(browser, server, Path(data))
                browser.close()
            print("wrote docs/gait-lab-map.png, docs/gait-lab-optimize.png, docs/gait-lab-fin-span.png")
        if args.only in (None, "calibration"):
            calibration_picture(p)
            print("wrote docs/calibration.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
