"""Shared fixtures. Test servers bind 127.0.0.1 on free ports; nothing sleeps and hopes."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# No live refit in the servers the tests start (they inherit this), unless a test asks for one
# with --refit-s: every server would otherwise fit the last minute every 10 s in a worker
# process of its own, minutes of CPU over the suite that no test but the refit's reads.
os.environ.setdefault("FINTWIN_REFIT_S", "0")


# The files that take longest, first (seconds of a whole run on a busy 2-core machine, measured
# with --durations): the test workers take whole files in this order (xdist's --dist loadfile
# with --no-loadscope-reorder, pyproject.toml), so the long ones start at once and the short
# ones fill in at the end. A file not listed runs after these, in its usual order.
LONG_FIRST = {
    "test_browser.py": 450,
    "test_browser_view.py": 350,
    "test_calibration_truths.py": 300,
    "test_e2e_serve.py": 200,
    "test_calibration.py": 220,
    "test_gait_lab.py": 180,
    "test_estimator_mujoco.py": 170,
    "test_calibration_fit.py": 130,
    "test_fuzz_api.py": 125,
    "test_small_faults.py": 110,
    "test_browser_bench.py": 75,
    "test_link_faults.py": 60,
    "test_estimator_mujoco_live.py": 56,
    "test_estimator_live.py": 40,
    "test_firmware.py": 35,
    "test_cli_sessions.py": 35,
}


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: -LONG_FIRST.get(item.path.name, 0))  # stable: a file's own order kept


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the model once, before any test measures a time (servers and CLI runs started by
    the tests then load it from numba's cache)."""
    import subprocess

    from app.link.sim.truth import ServoResponse, TruthFish, base_params
    from model import Gait
    from model.warmup import GROUPS, warm_up

    # on a fresh clone each part compiles for a minute or more: two at a time, one a core, then
    # this process loads them all from numba's cache; the test workers (xdist's, which start
    # after this in the controller) only load them
    if not hasattr(session.config, "workerinput"):
        procs = [
            subprocess.Popen(
                [sys.executable, "-c", f"from model.warmup import warm_up; warm_up({list(g)!r})"], cwd=ROOT
            )
            for g in GROUPS
        ]
        for p in procs:
            p.wait()
    warm_up()
    fish = TruthFish(base_params("parametric"), seed=0, noise=False, servo=ServoResponse())  # truth=parametric
    fish.schedule(Gait(), 0.0)
    fish.sense(0.02)


@pytest.fixture(scope="module")
def browser():
    """Headless Chromium (tests/browser.py: Debian's), one for each test module that asks."""
    sync_api = pytest.importorskip("playwright.sync_api")
    from browser import launch

    with sync_api.sync_playwright() as p:
        b = launch(p)
        yield b
        b.close()


@pytest.fixture
def tabs(browser, server):
    """Open dashboards (``tests/browser.py``'s ``Tab``) on the test module's own ``server``; each is
    closed at the end, and a page error or CSP violation in any fails the test."""
    from browser import Tab

    opened: list[Tab] = []

    def open_tab(**kw) -> Tab:
        tab = Tab(browser, server, **kw)
        opened.append(tab)
        return tab

    yield open_tab
    problems = {}
    for tab in opened:
        if tab.errors or tab.csp_violations():
            problems[tab.client_id] = tab.errors + tab.csp_violations()
        tab.close()
    assert not problems, f"page errors or CSP violations: {problems}"


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    d = tmp_path / "data"
    d.mkdir()
    return d
