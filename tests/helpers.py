"""Small helpers for tests: running the CLI, free ports, waiting on real conditions."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fintwin(*args: str, timeout: float = 120, check: bool = False, **kw) -> subprocess.CompletedProcess:
    """Run ``fintwin ARGS`` (as ``python -m app``) and capture its output."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT, env=env, **kw)
    if check and proc.returncode != 0:
        raise AssertionError(f"fintwin {' '.join(args)} failed ({proc.returncode}): {proc.stderr}")
    return proc


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def until(condition: Callable[[], object], timeout: float = 10.0, what: str = "condition") -> None:
    """``wait_for`` for a coroutine: poll without blocking the event loop."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(0.01)


def wait_for(condition: Callable[[], object], timeout: float = 10.0, what: str = "condition",
             interval: float = 0.01) -> object:
    """Poll ``condition`` until it returns something truthy; fail with ``what`` after ``timeout``."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


class Serve:
    """``fintwin serve`` in a subprocess on free ports; the URLs it prints, parsed."""

    def __init__(self, *args: str, data_dir: Path, timeout: float = 60.0, port: int = 0) -> None:
        import queue
        import re
        import threading

        env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", "serve", "--port", str(port), "--data", str(data_dir), *args],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT, env=env)
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []

        def pump() -> None:
            for line in self.proc.stdout:
                self.output.append(line)
                self.lines.put(line)

        threading.Thread(target=pump, daemon=True).start()
        self.url = self.viser_url = None
        deadline = time.monotonic() + timeout
        while self.url is None or ("--no-viser" not in args and self.viser_url is None):
            try:
                line = self.lines.get(timeout=max(0.1, deadline - time.monotonic()))
            except queue.Empty:
                self.stop()
                raise AssertionError("fintwin serve did not start:\n" + "".join(self.output))
            if m := re.search(r"dashboard at (http://[\d.]+:\d+)/dashboard/", line):
                self.url = m.group(1)
            if m := re.search(r"3D view at (http://[\d.]+:\d+)/", line):
                self.viser_url = m.group(1)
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

    def __enter__(self) -> "Serve":
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
