"""The simulated robot: firmware, truth fish and UART, advanced by events in robot time.

:meth:`SimRobot.advance` runs every event up to a time in order: host lines arriving, the
firmware's timers (a pending gait's cycle boundary, the failsafe), and the periodic IMU, FIN
and STA lines. Lines leave through a :class:`Uart` at the baud rate's pace, and pass a
"radio" that can corrupt them or lose them in a drop-out window.
"""

from __future__ import annotations

import heapq
import math
import random
from collections import deque
from typing import Any

from app.link.codec import Decoder, encode
from app.link.messages import Fin, Imu, Message, Status
from app.link.sim.firmware import Firmware
from app.link.sim.mujoco_truth import Knobs, MujocoFish
from app.link.sim.options import SimOptions
from app.link.sim.truth import TruthFish
from model import FishParams


def make_truth(opts: SimOptions, noise: bool | None = None) -> TruthFish | MujocoFish:
    """The truth the options ask for (``truth=mujoco``, ``parametric`` or ``model``)."""
    noise = opts.noise if noise is None else noise
    if opts.truth == "mujoco":
        return MujocoFish(opts.truth_params, opts.seed, noise, opts.knobs or Knobs(), opts.misaligned)
    return TruthFish(opts.truth_params, opts.seed, noise, opts.servo, opts.misaligned)


class Uart:
    """A transmitter that sends one byte every 10 / baud seconds (8N1), in order."""

    def __init__(self, baud: int) -> None:
        self.byte_s = 10.0 / baud
        self.lines: deque[list[Any]] = deque()  # [start_s, data, bytes already taken]
        self.free_at = 0.0

    def push(self, data: bytes, t: float) -> None:
        start = max(t, self.free_at)
        self.lines.append([start, data, 0])
        self.free_at = start + len(data) * self.byte_s

    def ready(self, t: float) -> int:
        n = 0
        for start, data, taken in self.lines:
            done = min(len(data), int((t - start) / self.byte_s + 1e-9)) if t >= start else 0
            n += max(0, done - taken)
            if done < len(data):
                break
        return n

    def pop(self, t: float, size: int) -> bytes:
        out = bytearray()
        while self.lines and len(out) < size:
            entry = self.lines[0]
            start, data, taken = entry
            done = min(len(data), int((t - start) / self.byte_s + 1e-9)) if t >= start else 0
            take = min(done, taken + size - len(out))
            out += data[taken:take]
            entry[2] = take
            if take >= len(data):
                self.lines.popleft()
            if take < len(data):
                break
        return bytes(out)

    def next_line_time(self) -> float | None:
        """When the line now being sent has its last byte out (readers wake per line, as a
        Bluetooth serial port delivers bursts, not bytes)."""
        if not self.lines:
            return None
        start, data, _ = self.lines[0]
        return float(start + len(data) * self.byte_s)

    def clear(self, t: float) -> None:
        self.lines.clear()
        self.free_at = t


class SimRobot:
    def __init__(self, opts: SimOptions) -> None:
        self.opts = opts
        self.fw = Firmware(FishParams().servos, int(round(opts.imu_hz)))
        self.truth = make_truth(opts)
        self.decoder = Decoder()
        self.uart = Uart(opts.baud)
        self.rng = random.Random(opts.seed * 7919 + 1)  # noqa: S311 - simulated line noise, seeded
        self.t = 0.0
        self._next = {"imu": 0, "fin": 0, "sta": 0}
        self._inbox: list[tuple[float, int, bytes]] = []
        self._serial = 0
        self.lines_sent = 0
        self.lines_corrupted = 0
        self.lines_lost = 0
        self.emit(self.fw.hello(), 0.0)

    # --- the radio ---------------------------------------------------------------------------
    def emit(self, msg: Message, t: float) -> None:
        line = encode(msg)
        if self.opts.in_dropout(t):
            self.lines_lost += 1
            return
        if self.opts.corrupt and self.rng.random() < self.opts.corrupt:
            line = self._corrupt(line)
            self.lines_corrupted += 1
        self.lines_sent += 1
        self.uart.push(line, t)

    def _corrupt(self, line: bytes) -> bytes:
        b = bytearray(line)
        i = self.rng.randrange(1, len(b) - 2)  # never the '$' or the line end
        mode = self.rng.randrange(4)
        if mode == 0:
            b[i] ^= self.rng.randrange(1, 128) or 1
            if b[i] in (ord("\n"), ord("$")):
                b[i] = ord("#")
        elif mode == 1:
            del b[i]
        elif mode == 2:
            del b[i:]  # the tail and its line end are lost
        else:
            b.insert(i, self.rng.choice(b"#@!~09AZ"))
        return bytes(b)

    def receive(self, data: bytes, t: float) -> None:
        """Bytes from the host written at ``t``; they arrive when the UART has carried them."""
        self._serial += 1
        heapq.heappush(self._inbox, (t + len(data) * self.uart.byte_s, self._serial, data))

    # --- events ------------------------------------------------------------------------------
    def _due(self, name: str, rate: float) -> float:
        return self._next[name] / rate

    def next_event(self) -> float:
        times = [self._due("imu", self.opts.imu_hz), self._due("sta", self.opts.sta_hz)]
        if self.fw.state == "RUN":
            times.append(self._due("fin", self.opts.fin_hz))
        timer = self.fw.next_timer_ms()
        if timer is not None:
            times.append(timer / 1000.0)
        if self._inbox:
            times.append(self._inbox[0][0])
        return max(self.t, min(times))

    def advance(self, t_target: float) -> None:
        """Run every event up to robot time ``t_target``."""
        while True:
            t = self.next_event()
            if t > t_target:
                break
            self.t = t
            self._step(t)
        self.t = max(self.t, t_target)

    def _step(self, t: float) -> None:
        t_ms = int(math.floor(t * 1000 + 1e-6))
        if self._inbox and self._inbox[0][0] <= t:
            _, _, data = heapq.heappop(self._inbox)
            if self.opts.in_dropout(t):
                return
            for msg in self.decoder.feed(data):
                for reply in self.fw.handle(msg, t_ms):
                    self.emit(reply, t)
            self._follow_firmware()
            return
        timer = self.fw.next_timer_ms()
        if timer is not None and timer <= t_ms:
            self.fw.tick(t_ms)
            self._follow_firmware()
        if self._due("imu", self.opts.imu_hz) <= t:
            self._next["imu"] += 1
            self._imu(t, t_ms)
        if self.fw.state == "RUN" and self._due("fin", self.opts.fin_hz) <= t:
            self._next["fin"] += 1
            self.emit(Fin(t_ms, t, self.fw.cycle(t_ms), self.fw.joint_angles_rad(t_ms)), t)
        elif self.fw.state != "RUN":
            self._next["fin"] = max(self._next["fin"], int(math.ceil(t * self.opts.fin_hz)))
        if self._due("sta", self.opts.sta_hz) <= t:
            self._next["sta"] += 1
            bad = sum(self.decoder.rejected.values())
            self.emit(Status(t_ms, t, self.fw.state, self.battery_v(t), bad), t)

    def _imu(self, t: float, t_ms: int) -> None:
        ax, ay, az, gx, gy, gz = self.truth.sense(t)
        pm = self.fw.phase_pm(t_ms)
        self.emit(Imu(t_ms, t, None if pm < 0 else pm / 1000, ax, ay, az, gx, gy, gz), t)

    def _follow_firmware(self) -> None:
        for t_ms, motion in self.fw.changes:
            self.truth.schedule(motion, t_ms / 1000.0)
        self.fw.changes.clear()

    def truth_state(self) -> dict[str, float]:
        """The truth's own state at the robot's time: pose (``x_m``, ``y_m``, ``z_m``,
        ``psi_rad``, ``roll_rad``, ``pitch_rad``) and body velocities (``u_m_s``, ``v_m_s``,
        ``w_m_s``, ``p_rad_s``, ``q_rad_s``, ``r_rad_s``). For tests and benches only (reach it
        with ``protocol_sim.robot_for(url)``); the predictor never reads it."""
        self.truth.catch_up(self.t)
        return self.truth.truth_state()

    def battery_v(self, t: float) -> float:
        return max(6.6, 8.2 - t / 7200.0)

    # --- a host that was away -----------------------------------------------------------------
    def catch_up(self, t: float) -> None:
        """Jump to ``t`` while no host listens: timers and physics run, no lines are sent."""
        while True:
            timer = self.fw.next_timer_ms()
            if timer is None or timer / 1000.0 > t:
                break
            self.fw.tick(timer)
            self._follow_firmware()
        self.truth.catch_up(t)
        self.t = max(self.t, t)
        for name, rate in (("imu", self.opts.imu_hz), ("fin", self.opts.fin_hz), ("sta", self.opts.sta_hz)):
            self._next[name] = max(self._next[name], int(math.ceil(self.t * rate - 1e-9)))
        self._inbox.clear()
        self.uart.clear(self.t)
        self.decoder.reset()
