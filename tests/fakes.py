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
        self.fault: str | None = None  # "line": cut its next line in half; "write": the host's
        self.cut = threading.Event()  # ... next line after 3 bytes; then set(), silent until stop()
        self._master: int | None = None
        self._threads: list[threading.Thread] = []
        self._stop = threading.Event()
        self._gate = threading.Event()
        self._lock = threading.Lock()

    def start(self) -> None:
        self.cut.clear()
        self.fault = None
        master, slave = os.openpty()
        tty.setraw(master)
        tty.setraw(slave)
        name = os.ttyname(slave)
        self._slave = slave  # held open: with no slave open, reading the master fails (EIO)
        tmp = self.path.with_suffix(".tmp")
        if tmp.is_symlink():
            tmp.unlink()
        os.symlink(name, tmp)
        os.replace(tmp, self.path)
        self._master = master
        self._stop.clear()
        self._gate.clear()
        self._threads = [
            threading.Thread(target=self._send_loop, daemon=True),
            threading.Thread(target=self._recv_loop, daemon=True),
        ]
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
            line = encode(Imu(self.t_ms, 0.0, phase, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0))
            if self.cut.is_set():
                line = b""
            elif self.fault == "line":
                line, self.fault = line[: len(line) // 2], None
                self.cut.set()
            self._write(line)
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
                data = os.read(master, 3 if self.fault == "write" else 4096)
            except OSError:
                return
            self.received += data
            if self.fault == "write":
                self.fault = None
                self.cut.set()
                return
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


class TcpRobot:
    """A robot behind a TCP socket (``socket://``), as an HC-05 bridged over the network looks:
    HELLO on each connection, IMU at 100 Hz, an ACK for each command. On demand it drops the
    connection (a reset, as a radio that vanishes) at a chosen point of the traffic:

    - ``"line"``: in the middle of one of its own lines (half an IMU line, then the reset);
    - ``"read"``: at once, while the host waits in a read;
    - ``"write"``: when the host's next line has begun to arrive (its first bytes read, the
      rest cut off), so the host is cut in the middle of writing a command;

    then it stays away for ``away_s`` (every connection reset at once), and comes back.
    """

    def __init__(self, imu_hz: float = 100.0) -> None:
        import socket

        self.imu_hz = imu_hz
        self.server = socket.socket()
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(4)
        self.server.settimeout(0.05)
        self.url = f"socket://127.0.0.1:{self.server.getsockname()[1]}"
        self.host_lines: list[tuple[float, object]] = []
        self.connections = 0
        self.t_ms = 0
        self.fault: str | None = None
        self.away_until = 0.0
        self.away_s = 0.3
        self.cut = threading.Event()  # set when a fault has cut the connection
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def start(self) -> TcpRobot:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.server.close()

    def drop(self, mode: str, away_s: float = 0.3) -> None:
        assert mode in ("line", "read", "write")
        self.cut.clear()
        self.away_s = away_s
        self.fault = mode

    @staticmethod
    def _reset(conn) -> None:
        import socket
        import struct

        try:
            conn.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
            conn.close()
        except OSError:
            pass

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if time.monotonic() < self.away_until:
                self._reset(conn)
                continue
            self.connections += 1
            self._talk(conn)

    def _cut(self, conn) -> None:
        self._reset(conn)
        self.fault = None
        self.away_until = time.monotonic() + self.away_s
        self.cut.set()

    def _talk(self, conn) -> None:
        conn.setblocking(False)
        dec = Decoder()
        period = 1.0 / self.imu_hz
        next_t = time.monotonic()
        try:
            conn.sendall(encode(Hello("tcp-fake", 1, int(self.imu_hz))))
            while not self._stop.is_set():
                if self.fault == "read":
                    return self._cut(conn)
                now = time.monotonic()
                if now >= next_t:
                    self.t_ms += int(round(period * 1000))
                    line = encode(Imu(self.t_ms, 0.0, None, 0.0, 0.0, 9.81, 0.0, 0.0, 0.0))
                    if self.fault == "line":
                        conn.sendall(line[: len(line) // 2])
                        return self._cut(conn)
                    conn.sendall(line)
                    next_t += period
                r, _, _ = select.select([conn], [], [], max(0.0, min(0.01, next_t - time.monotonic())))
                if not r:
                    continue
                data = conn.recv(3 if self.fault == "write" else 4096)
                if not data:
                    return self._reset(conn)
                if self.fault == "write":
                    return self._cut(conn)
                for m in dec.feed(data):
                    self.host_lines.append((time.monotonic(), m))
                    if hasattr(m, "seq") and not isinstance(m, BadCommand):
                        conn.sendall(encode(Ack(m.seq, True, self.t_ms, 0.0, "")))
        except OSError:
            self._reset(conn)
