"""What the benchmarks share: the machine and the date they print, best-of timing, and the
robot stand-in that writes IMU lines into a pty."""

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


# A robot stand-in, run as ``python -c IMU_WRITER fd rate_hz seconds [sent.json]``: writes
# checksummed $IMU lines (robot time in ms, so sample k is at k / rate_hz) into the pty's
# master ``fd`` at ``rate_hz``; with a path, logs (k, monotonic_ns) of each write there.
IMU_WRITER = r"""
import json, os, sys, time
fd, rate, seconds = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
out = sys.argv[4] if len(sys.argv) > 4 else None
period_ms = 1000.0 / rate
sent = []
t0 = time.monotonic(); k = 0
while True:
    now = time.monotonic()
    if now - t0 > seconds: break
    due = int((now - t0) * rate)
    while k < due:
        k += 1
        body = b"IMU,%d,-1,123,-456,9810,12,-34,5678" % int(round(k * period_ms))
        x = 0
        for b in body: x ^= b
        os.write(fd, b"$" + body + b"*%02X\r\n" % x)
        if out: sent.append((k, time.monotonic_ns()))
    time.sleep(0.0002)
if out: json.dump(sent, open(out, "w"))
"""
