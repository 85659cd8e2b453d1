"""Shared fixtures. Test servers bind 127.0.0.1 on free ports; nothing sleeps and hopes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def pytest_sessionstart(session: pytest.Session) -> None:
    """Compile the model once, before any test measures a time (servers and CLI runs started by
    the tests then load it from numba's cache)."""
    import subprocess

    from app.link.sim.truth import ServoResponse, TruthFish, base_params
    from model import Gait
    from model.warmup import warm_up

    # on a fresh clone each part compiles for a minute or more: two at a time, one a core, then
    # this process loads them all from numba's cache
    groups = (("stepper", "lab"), ("estimator", "fit"))
    procs = [subprocess.Popen([sys.executable, "-c", f"from model.warmup import warm_up; warm_up({list(g)!r})"],
                              cwd=ROOT) for g in groups]
    for p in procs:
        p.wait()
    warm_up()
    fish = TruthFish(base_params("parametric"), seed=0, noise=False, servo=ServoResponse())   # truth=parametric
    fish.schedule(Gait(), 0.0)
    fish.sense(0.02)


@pytest.fixture
def data_dir(tmp_path: Path) -> Path:
    d = tmp_path / "data"
    d.mkdir()
    return d
