"""What the benchmarks share: the machine and the date they print, and timing over several runs
(the median and the spread: these machines are shared and noisy). The helpers that drive
fintwin (a served app, a pty robot, Chromium) are ``app.testing``'s, as the tests use them."""

from __future__ import annotations

import datetime
import json
import os
import platform
import time
from collections.abc import Callable


def machine() -> dict[str, object]:
    cpu = "unknown"
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "date": datetime.date.today().isoformat()}


def best_of(fn: Callable[[], object], repeat: int = 5) -> float:
    """Smallest wall time of ``repeat`` calls, in seconds (the least disturbed run)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def report(name: str, figures: dict[str, object]) -> None:
    print(json.dumps({"benchmark": name, "machine": machine(), **figures}, indent=2))
