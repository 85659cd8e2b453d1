"""A fake robot on a pseudo-terminal: a real serial device for the link to open.

It sits behind a stable path (a symlink), so that it can go away (the pty's master closes:
the host's reads fail, as when a Bluetooth link drops) and come back at the same path on a
new pty. It starts sending only once the host has opened the port (the host's first line,
the link's $HELLO, opens the gate: pyserial flushes input on open). It answers every command
with $ACK (or stays silent when told to), and keeps every byte the host wrote.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty
from pathlib import Path

from app.link.codec import Decoder, encode
from app.link.messages import Ack, BadCommand, GaitCommand, Hello, HelloRequest, Imu, PoseCommand, StopCommand


class PtyRobot:
    def __init__(self, directory: Path, imu_hz: float = 100.0) -> None:
        self.path = directory / "robot-port"
        self.imu_hz = imu_hz
        self.received = bytearray()
        self.host_lines: list[tuple[float, object]] = []
        self.answer = True
        self.ack_delay_s = 0.0
        self.t_ms = 0
        self.running = False
        self._master: int | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._gate = threading.Event()
        self._lock = threading.Lock()

    def start(self) -> None:
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        name = os.ttyname(slave)
        self._slave = slave          # held open: with no slave open, reading the master fails (EIO)
        tmp = self.path.with_suffix(".tmp")
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(name, tmp)
        os.replace(tmp, self.path)
        self._master = master
        self._stop.clear()
        self._gate.clear()
        self._threads = [threading.Thread(target=self._send_loop, daemon=True),
                         threading.Thread(target=self._recv_loop, daemon=True)]
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        """The port goes away: the master closes and the host's next read fails."""
        self._stop.set()
        for t in self._threads:
            t.join(2)
        with self._lock:
            if self._master is not None:
                os.close(self._master)
                os.close(self._slave)
                self._master = None

    def _write(self, data: bytes) -> None:
        with self._lock:
            if self._master is not None:
                try:
                    os.write(self._master, data)
                except OSError:
                    pass

    def _send_loop(self) -> None:
        period = 1.0 / self.imu_hz
        self._gate.wait()
        next_t = time.monotonic()
        while not self._stop.is_set():
            self.t_ms += int(round(period * 1000))
            phase = (self.t_ms % 1000) / 1000 if self.running else None
            self._write(encode(Imu(self.t_ms, 0.0, phase, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0)))
            next_t += period
            self._stop.wait(max(0.0, next_t - time.monotonic()))

    def _recv_loop(self) -> None:
        dec = Decoder()
        master = self._master
        while not self._stop.is_set():
            r, _, _ = select.select([master], [], [], 0.05)
            if not r:
                continue
            try:
                data = os.read(master, 4096)
            except OSError:
                return
            self.received += data
            for m in dec.feed(data):
                self.host_lines.append((time.monotonic(), m))
                if isinstance(m, HelloRequest):
                    self._write(encode(Hello("pty-fake", 1, int(self.imu_hz))))
                    self._gate.set()
                elif self.answer and hasattr(m, "seq"):
                    if isinstance(m, GaitCommand):
                        self.running = True
                    elif isinstance(m, (StopCommand, PoseCommand)):
                        self.running = False
                    ok = not isinstance(m, BadCommand)
                    ack = encode(Ack(m.seq, ok, self.t_ms, 0.0, "" if ok else m.reason))
                    if self.ack_delay_s:
                        threading.Timer(self.ack_delay_s, self._write, (ack,)).start()
                    else:
                        self._write(ack)
