"""Helpers for driving fintwin from tests and benchmarks (both import them from here).

- :func:`fintwin` runs the command line; :class:`Serve` runs ``fintwin serve`` on free ports
  and parses the URLs it prints;
- :func:`wait_for` and :func:`until` poll a real condition with a deadline (never a sleep and
  a hope);
- :data:`IMU_WRITER` is a robot stand-in that writes ``$IMU`` lines into a pty, paced on its own
  clock, in a process of its own;
- :func:`launch` starts Debian's headless Chromium for Playwright;
- :func:`synthetic_sample` builds a ``sample`` message of known signals.
"""

from __future__ import annotations

import asyncio
import os
import queue
import re
import shutil
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app import stream

if TYPE_CHECKING:
    from model import FishParams
    from model.calibrate import Recording

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = os.environ.get("FINTWIN_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
]


def fintwin(*args: str, timeout: float = 120, check: bool = False, **kw: Any) -> subprocess.CompletedProcess[str]:
    """Run ``fintwin ARGS`` (as ``python -m app``) and capture its output."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT, env=env, **kw
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"fintwin {' '.join(args)} failed ({proc.returncode}): {proc.stderr}")
    return proc


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


async def until(condition: Callable[[], object], limit_s: float = 10.0, what: str = "condition") -> None:
    """Poll ``condition`` without blocking the event loop; fail with ``what`` after ``limit_s``."""
    deadline = time.monotonic() + limit_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {limit_s} s waiting for {what}")
        await asyncio.sleep(0.01)


def wait_for(
    condition: Callable[[], object], limit_s: float = 10.0, what: str = "condition", interval: float = 0.01
) -> object:
    """Poll ``condition`` until it returns something truthy; fail with ``what`` after ``limit_s``."""
    deadline = time.monotonic() + limit_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {limit_s} s waiting for {what}")
        time.sleep(interval)


class Serve:
    """``fintwin serve`` in a subprocess on free ports; the URLs it prints, parsed. ``timeout``
    is a deadline for a server that is stuck, not a measure: a fresh process imports numba and
    MuJoCo and warms its kernels, which on a machine whose cores are busy took over 60 s."""

    def __init__(self, *args: str, data_dir: Path, timeout: float = 180.0, port: int = 0) -> None:
        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--data", str(data_dir), *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=ROOT,
            env=env,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []

        def pump() -> None:
            assert self.proc.stdout is not None
            for line in self.proc.stdout:
                self.output.append(line)
                self.lines.put(line)

        threading.Thread(target=pump, daemon=True).start()
        self.url: str | None = None
        self.viser_url: str | None = None
        self.view3d_url: str | None = None
        deadline = time.monotonic() + timeout
        while self.url is None or ("--no-viser" not in args and self.viser_url is None):
            try:
                line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                self.stop()
                raise AssertionError("fintwin serve did not start:\n" + "".join(self.output)) from None
            if m := re.search(r"dashboard at (http://[\d.]+:\d+)/dashboard/", line):
                self.url = m.group(1)
            if m := re.search(r"3D view at (http://[\d.]+:\d+/viser)/ \(viser on ([\d.]+:\d+)", line):
                self.view3d_url = m.group(1)  # the 3D view as users reach it
                self.viser_url = "http://" + m.group(2)  # viser itself, on loopback
        self.port = int(self.url.rsplit(":", 1)[1])
        self.ws_url = self.url.replace("http://", "ws://") + "/ws/live"

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(2)
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> Serve:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def launch(playwright: Any) -> Any:
    """Debian's Chromium, headless, for Playwright (no browser download)."""
    return playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)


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


def synthetic_sample(
    t: float, meas_x: float, pred_x: float, robot_t0: float = 100.0, source: stream.Source = "live"
) -> stream.Sample:
    """A ``sample`` message of known signals at session time ``t`` (robot time ``robot_t0 + t``)."""
    ph = t % 1.0
    return stream.Sample(
        t_s=robot_t0 + t,
        source=source,
        phase=round(ph, 3),
        meas=stream.Meas(accel_m_s2=(meas_x, 0.01, 9.81), gyro_rad_s=(0.0, 0.0, 0.001)),
        pred=stream.Pred(
            accel_m_s2=(pred_x, 0.0, 9.81),
            gyro_rad_s=(0.0, 0.0, 0.0),
            thrust_N=0.2,
            speed_m_s=0.1 * t,
            u_m_s=0.1,
            v_m_s=0.0,
            r_rad_s=0.0,
            x_m=0.1 * t,
            y_m=0.0,
            heading_rad=0.0,
            phase=ph,
            quasi_static_accel_m_s2=0.1,
            fins_deg=[0, 45, -90, 0, -45, -90],
            fin_force_N=[[0.1, 0.01], [0.1, -0.01]],
        ),
    )


def truth_session(
    url: str,
    gaits: list[dict[str, Any]] | tuple[dict[str, Any], ...],
    seconds_per_gait: float = 15.0,
    seed: int = 0,
    rest_s: float = 0.5,
    record_from_s: float = 0.0,
    imu_hz: float = 100.0,
    truth: Any = None,
) -> tuple[Recording, FishParams]:
    """A calibration session on the simulated robot's truth (``sim://?truth=...`` options:
    ``truth=model`` or ``parametric``, ``truth.*`` parameters, ``noise``, ``servo_response``,
    ``imu_mount``) without a server: its body and sensors (``app.link.sim.truth``) swim ``gaits``
    in turn, ``seconds_per_gait`` each, after ``rest_s`` at rest, sensed at ``imu_hz`` from robot
    time ``record_from_s`` (later than the first gait: a session recorded mid-swim), levelled
    as a stored session is (``app.calibrate.recording``); ``truth`` (FishParams) replaces the
    URL's truth parameters (for what a URL cannot spell, a tuple). Returns the
    :class:`model.calibrate.Recording` and the truth's parameters. The fast way to many
    sessions of known truth; the server's own recording path is tested on top of it."""
    import dataclasses

    import numpy as np

    from app.link.sim.options import SimOptions
    from app.link.sim.truth import TruthFish
    from app.session import compare as cmp
    from model import Gait
    from model.calibrate import Recording
    from model.replay import Schedule

    opts = SimOptions.from_url(url)
    if truth is not None:
        opts = dataclasses.replace(opts, truth_params=truth)
    fish = TruthFish(opts.truth_params, seed, opts.noise, opts.servo, opts.misaligned)
    times, motions = [], []
    for k, g in enumerate(gaits):
        motion = Gait.from_degrees(**g)
        times.append(rest_s + k * seconds_per_gait)
        motions.append(motion)
        fish.schedule(motion, times[-1])
    end = rest_s + seconds_per_gait * len(gaits)
    t = np.arange(record_from_s, end, 1.0 / imu_hz)
    if record_from_s > 0:
        fish.catch_up(record_from_s)
    rows = np.array([(ti, *fish.sense(ti)) for ti in t])
    ends = [*times[1:], float(t[-1]) + 1e-6]
    segments = tuple((max(a, float(t[0])), b) for a, b in zip(times, ends, strict=True) if b > max(a, float(t[0])))
    rec = Recording(
        t_s=t,
        **cmp.levelled(rows),
        schedule=Schedule(tuple(times), tuple(motions)),
        segments=segments,
    )
    return rec, opts.truth_params
