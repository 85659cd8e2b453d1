"""Live server speed. Run: python -m bench.server [--runs 5] [--dashboard-runs 3] [--estimator-pairs]

- latency from a line written into a pty to its receipt by each websocket client, p50/p99,
  at 100 Hz and 1 kHz with 1 and 10 clients (target p99 <= 5 ms at 1 kHz with 10 clients),
  and the writer's own longest pause between two lines (it only sleeps and writes: a pause
  far beyond its period means the whole machine stalled, and shows where a maximum came from);
  the writer, the server and the clients are three processes, timed on one monotonic clock;
  each of ``--runs`` runs (default 5, in a row) gives its p50, p99 and maximum, reported as
  the median and range over the runs, with whether every run met the targets (p99 <= 5 ms,
  max <= 20 ms at 100 Hz and 1 kHz with 10 clients);
- server CPU at 100 Hz (sim://) with one dashboard open in headless Chromium, 3D view included
  (target <= 25% of a core), and that dashboard's frames per second.
"""

from __future__ import annotations

import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
import tty
from pathlib import Path

from app.testing import IMU_WRITER, Serve, launch
from bench.common import report, spread

ROOT = Path(__file__).resolve().parents[1]

# The measuring processes (clients, writer) run without the cyclic garbage collector: a full
# collection of their growing logs would add its own pause to the figures of the server.
CLIENTS = r"""
import gc; gc.disable()
import asyncio, json, re, sys, time, websockets
url, n, seconds, out = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
pat = re.compile(rb'"type":"sample","t_s":([0-9.]+)')
estimated = [0] * n  # samples that carried the estimator's estimate (est not null)
async def client(i, log):
    async with websockets.connect(f"{url}?client=bench{i}", max_size=None, compression=None) as ws:
        log.append(("ready", i))
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            raw = await ws.recv(decode=False)
            now = time.monotonic_ns()
            for m in pat.finditer(raw):
                log.append((float(m.group(1)), now))
            estimated[i] += raw.count(b'"est":{')
async def main():
    logs = [[] for _ in range(n)]
    await asyncio.gather(*(client(i, logs[i]) for i in range(n)))
    json.dump({"logs": [[x for x in log if x[0] != "ready"] for log in logs], "estimated": estimated}, open(out, "w"))
asyncio.run(main())
"""


def percentile(xs: list[float], p: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(round(p / 100 * (len(xs) - 1))))]


def latency_run(rate: float, clients: int, seconds: float = 10.0, extra: tuple[str, ...] = ()) -> dict[str, float]:
    master, slave = os.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    tmp = Path(tempfile.mkdtemp())
    with Serve("--link", f"serial://{os.ttyname(slave)}?baud=921600", "--no-viser", *extra, data_dir=tmp) as server:
        time.sleep(1.0)
        cl = subprocess.Popen(
            [sys.executable, "-c", CLIENTS, server.ws_url, str(clients), str(seconds + 2), str(tmp / "recv.json")]
        )
        time.sleep(1.0)
        writer = "import gc; gc.disable()\n" + IMU_WRITER
        wr = subprocess.Popen(
            [sys.executable, "-c", writer, str(master), str(rate), str(seconds), str(tmp / "sent.json")],
            pass_fds=(master,),
        )
        wr.wait()
        cl.wait()
    os.close(master)
    os.close(slave)
    sent_log = json.load(open(tmp / "sent.json"))
    sent = {k: t for k, t in sent_log}
    period_ms = 1000.0 / rate
    # the robot stand-in's own longest pause between two lines: it only sleeps and writes, so a
    # pause far beyond its period is the machine's (every process stalled), not the server's
    writer_gap_ms, writer_gap_k = max(((b[1] - a[1]) / 1e6, a[0]) for a, b in itertools.pairwise(sent_log))
    lat = []
    lost = 0
    worst = (0.0, 0)  # (latency, sample) over every client
    recv = json.load(open(tmp / "recv.json"))
    for log in recv["logs"]:
        got = {int(round(t_s * 1000 / period_ms)): t for t_s, t in log}
        warm = [k for k in sent if k > rate]  # skip the first second
        lost += sum(1 for k in warm if k not in got)
        lat += [(got[k] - sent[k]) / 1e6 for k in warm if k in got]
        worst = max([worst] + [(got[k] - sent[k], k) for k in warm if k in got])
    return {
        "p50_ms": round(percentile(lat, 50), 3),
        "p99_ms": round(percentile(lat, 99), 3),
        "max_ms": round(max(lat), 3),
        "samples": len(lat),
        "lost": lost,
        "worst_at_s": round(worst[1] * period_ms / 1000, 3),
        "writer_pause_ms": round(writer_gap_ms, 1),
        "writer_pause_at_s": round(writer_gap_k * period_ms / 1000, 3),
        # the share of the samples received that carried the estimator's estimate: the latency
        # is the server's with the estimator updating on every sample (issue 20)
        "estimated_share": round(sum(recv["estimated"]) / max(1, sum(len(log) for log in recv["logs"])), 3),
    }


def latency_row(runs: list[dict[str, float]], *more: str) -> dict[str, object]:
    """A row of the report: each figure's median and range over the runs, the samples lost, the runs."""
    return {
        **{k: spread([r[k] for r in runs], 3) for k in ("p50_ms", "p99_ms", "max_ms", *more)},
        "lost": sum(r["lost"] for r in runs),
        "per_run": runs,
    }


def proc_cpu_s(pid: int) -> float:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def dashboard_run(seconds: float = 20.0) -> dict[str, float]:
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp())
    with Serve("--link", "sim://?seed=51", data_dir=tmp) as server, sync_playwright() as p:
        browser = launch(p)
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        logs: list[str] = []
        page.on("console", lambda m: logs.append(m.text))
        t_load = time.monotonic()
        page.goto(server.url + "/dashboard/")
        page.wait_for_function(
            "() => document.querySelector('#control').textContent.includes('you have control')", timeout=30000
        )
        while not any("Connected!" in line for line in logs):
            page.wait_for_timeout(100)
        connected_s = time.monotonic() - t_load
        page.evaluate("""() => fetch('/api/gait', {method: 'PUT', headers: {'content-type': 'application/json',
                         'X-Fintwin-Client': sessionStorage.getItem('fintwin-client'),
                         'X-Fintwin-Secret': sessionStorage.getItem('fintwin-secret')}, body: '{"freq_hz": 1}'})""")
        startup = []
        for _ in range(6):  # the 3D view's first renders: shaders compile
            page.wait_for_timeout(1000)
            startup.append(round(page.evaluate("() => fintwinStats.fps"), 1))
        c0, t0 = proc_cpu_s(server.proc.pid), time.monotonic()
        fps = []
        while time.monotonic() - t0 < seconds:
            page.wait_for_timeout(1000)
            fps.append(round(page.evaluate("() => fintwinStats.fps"), 1))
        c1, t1 = proc_cpu_s(server.proc.pid), time.monotonic()
        samples = page.evaluate("() => fintwinStats.samples")
        browser.close()
    return {
        "server_cpu_share": round((c1 - c0) / (t1 - t0), 4),
        "dashboard_fps_median": statistics.median(fps),
        "dashboard_fps_min": min(fps),
        "fps_series": fps,
        "startup_fps_series": startup,
        "viser_connected_after_s": round(connected_s, 1),
        "samples_seen": samples,
    }


def main() -> None:
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="latency runs in a row (default 5)")
    ap.add_argument("--dashboard-runs", type=int, default=3, help="dashboard runs (default 3; 0: none)")
    ap.add_argument(
        "--estimator-pairs",
        action="store_true",
        help="only 1 kHz with 10 clients, --runs runs each with the estimator on and off, in turn",
    )
    args = ap.parse_args()
    figures: dict[str, object] = {}
    if args.estimator_pairs:  # what the estimator costs the live path, on this machine now
        on, off = [], []
        for _ in range(args.runs):
            on.append(latency_run(1000, 10))
            off.append(latency_run(1000, 10, extra=("--no-estimator",)))
        for name, runs in (("estimator_on", on), ("estimator_off", off)):
            figures[f"latency_1000hz_10_clients_{name}"] = latency_row(runs, "writer_pause_ms")
        report("server", figures)
        return
    met = True
    for rate in (100, 1000):
        for clients in (1, 10):
            runs = [latency_run(rate, clients) for _ in range(args.runs)]
            figures[f"latency_{rate}hz_{clients}_clients"] = latency_row(runs)
            print(
                json.dumps({f"latency_{rate}hz_{clients}_clients": figures[f"latency_{rate}hz_{clients}_clients"]}),
                file=sys.stderr,
                flush=True,
            )
            if clients == 10:
                met = met and all(r["p99_ms"] <= 5 and r["max_ms"] <= 20 and r["lost"] == 0 for r in runs)
    figures["latency_targets_met_in_every_run"] = met
    if args.dashboard_runs:
        dash = [dashboard_run() for _ in range(args.dashboard_runs)]
        figures["dashboard_100hz"] = {
            "server_cpu_share": spread([d["server_cpu_share"] for d in dash], 4),
            "fps_median": spread([d["dashboard_fps_median"] for d in dash], 1),
            "fps_min": spread([d["dashboard_fps_min"] for d in dash], 1),
            "per_run": dash,
        }
    report("server", figures)


if __name__ == "__main__":
    main()
