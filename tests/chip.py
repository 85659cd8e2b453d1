"""The robot's firmware running in simavr (firmware/sim/harness), for tests and benchmarks."""

from __future__ import annotations

import os
import shutil
import subprocess
import threading
from collections import deque
from pathlib import Path

import pytest
from helpers import ROOT

FIRMWARE = ROOT / "firmware"
BUILD = FIRMWARE / "build"
APT = "apt-get install gcc-avr avr-libc arduino-core-avr libsimavr-dev simavr"


def toolchain_missing() -> str | None:
    if not shutil.which("avr-gcc"):
        return "avr-gcc"
    if not Path("/usr/share/arduino/hardware/arduino/avr/cores/arduino").is_dir():
        return "arduino-core-avr"
    if not Path("/usr/include/simavr/sim_avr.h").exists():
        return "libsimavr-dev"
    return None


# In CI (CI=true) a missing toolchain is a failure, not a skip: .ci/run installs it.
needs_avr = pytest.mark.skipif(
    toolchain_missing() is not None and os.environ.get("CI") != "true",
    reason=f"the AVR toolchain is not installed ({toolchain_missing()} missing: {APT})",
)


def build() -> tuple[Path, Path]:
    for script in (FIRMWARE / "build.sh", FIRMWARE / "sim" / "build.sh"):
        done = subprocess.run([str(script)], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{script} failed:\n{done.stdout}\n{done.stderr}")
    return BUILD / "fintwin.elf", BUILD / "harness"


class Chip:
    """One simulated ATmega328P running the firmware; its UART on a pty."""

    def __init__(self, elf: Path, harness: Path, *flags: str) -> None:
        self.proc = subprocess.Popen(
            [str(harness), str(elf), *flags],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            bufsize=1,
        )
        self.frames: deque[tuple[float, list[int]]] = deque(maxlen=100_000)
        self.pty: str | None = None
        ready = threading.Event()

        def read() -> None:
            for line in self.proc.stdout:
                if line.startswith("PTY "):
                    self.pty = line.split()[1]
                    ready.set()
                elif line.startswith("SERVO "):
                    parts = line.split()
                    self.frames.append((float(parts[1]), [int(x) for x in parts[2:]]))
            ready.set()

        threading.Thread(target=read, daemon=True).start()
        if not ready.wait(20) or self.pty is None:
            self.close()
            raise RuntimeError("the harness did not start")

    def send(self, line: str) -> None:
        self.proc.stdin.write(line + "\n")
        self.proc.stdin.flush()

    def go(self) -> None:
        self.send("go")

    def adc(self, channel: int, millivolts: int) -> None:
        self.send(f"adc {channel} {millivolts}")

    def gyro(self, x: int, y: int, z: int) -> None:
        self.send(f"gyro {x} {y} {z}")

    def close(self) -> None:
        if self.proc.poll() is None:
            try:
                self.send("quit")
                self.proc.wait(5)
            except (BrokenPipeError, subprocess.TimeoutExpired, OSError):
                self.proc.kill()
                self.proc.wait(5)

    def __enter__(self) -> Chip:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
