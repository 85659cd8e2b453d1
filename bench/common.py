"""What the benchmarks share: the machine and the date they print, and timing over several runs
(the median and the spread: these machines are shared and noisy). The helpers that drive
fintwin (a served app, a pty robot, Chromium) are ``app.testing``'s, as the tests use them."""

from __future__ import annotations

import datetime
import json
import os
import platform
import statistics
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
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "date": datetime.date.today().isoformat(),
    }


def times(fn: Callable[[], object], runs: int = 5, warmup: int = 0) -> list[float]:
    """Wall time of each of ``runs`` calls, in seconds, after ``warmup`` calls not timed (a
    process's first call that writes hundreds of MB pays for the machine's first touch of
    that memory: here up to 1 s for 376 MB, against 0.07 s every later time)."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def spread(values: list[float], digits: int = 3) -> dict[str, object]:
    """The median and the range of several runs (never the best one alone: a figure that does
    not hold on the next run is not a figure)."""
    v = sorted(values)
    return {
        "median": round(statistics.median(v), digits),
        "min": round(v[0], digits),
        "max": round(v[-1], digits),
        "runs": len(v),
    }


def rate(work: float, seconds: list[float], digits: int = 0) -> dict[str, object]:
    """``work`` per second over several timed runs: median and range."""
    return spread([work / s for s in seconds], digits)


def report(name: str, figures: dict[str, object]) -> None:
    print(json.dumps({"benchmark": name, "machine": machine(), **figures}, indent=2))
