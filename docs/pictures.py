"""Make the README's picture of the dashboard, docs/dashboard.png (run by hand, not by a test):

    python docs/pictures.py [--out docs/dashboard.png] [--dark]

It starts ``fintwin serve`` on free ports with the simulated robot, runs a gait, records a
short session and opens its comparison, then photographs the page at 1440x900 in Debian's
headless Chromium once the 3D view has connected and drawn.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.testing import Serve, free_port, launch  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "dashboard.png")
    ap.add_argument("--dark", action="store_true", help="the dark theme")
    args = ap.parse_args(argv)
    from playwright.sync_api import sync_playwright

    with (
        tempfile.TemporaryDirectory() as data,
        Serve(
            "--link", "sim://?seed=7", "--viser-port", str(free_port()), "--refit-s", "0", data_dir=Path(data)
        ) as server,
        sync_playwright() as p,
    ):
        api = httpx.Client(base_url=server.url, timeout=20)
        api.put("/api/gait", json={"freq_hz": 1.0}).raise_for_status()
        sid = api.post("/api/sessions", json={"name": "tank run, 1 Hz rowing"}).raise_for_status().json()["id"]
        time.sleep(6)  # the recording's length
        api.post(f"/api/sessions/{sid}/stop").raise_for_status()
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1440, "height": 900}, color_scheme="dark" if args.dark else "light")
        logs: list[str] = []
        page.on("console", lambda m: logs.append(m.text))
        page.add_init_script("localStorage.setItem('fintwin-name', 'lab bench')")
        page.goto(server.url + "/dashboard/")
        page.wait_for_function(
            "() => document.getElementById('control').textContent.includes('you have control')", timeout=30000
        )
        deadline = time.monotonic() + 30
        while not any("Connected!" in line for line in logs):
            if time.monotonic() > deadline:
                raise SystemExit("the 3D view did not connect")
            page.wait_for_timeout(200)
        page.click(f"#session-list li[data-id='{sid}'] button:has-text('compare')")
        page.wait_for_selector("#compare-time .legend", timeout=20000)
        page.wait_for_timeout(4000)  # the 3D view compiles and draws; the charts fill
        # headless Chromium renders WebGL in software and viser says so: not for the picture
        notice = page.frame_locator("#viser").locator(".mantine-Notification-root .mantine-CloseButton-root")
        if notice.count():
            notice.first.click()
            page.wait_for_timeout(500)
        # the 3D view's own panel folds to its title bar, so the fish shows in the small cell
        title = page.frame_locator("#viser").get_by_text("Connected", exact=True)
        if title.count():
            title.first.click()
            page.wait_for_timeout(800)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out))
        print(f"wrote {args.out} ({page.evaluate('() => Math.round(fintwinStats.fps)')} fps while photographed)")
        browser.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
