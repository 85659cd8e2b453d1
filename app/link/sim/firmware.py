"""The robot firmware's behaviour (docs/protocol.md), in integer milliseconds as the ATmega runs it.

This is the Python statement of what ``firmware/fintwin/`` does: HELLO, ACK/ERR with a
reason for every command, a new gait at the next cycle boundary (phase-continuous), POSE,
STOP, and FAILSAFE (fins to neutral, feathered) after 1.5 s without a valid host line while a
gait runs. The gait phase is exact integer arithmetic: milli-cycles since the gait began =
(t_ms - start_ms) * f_mHz // 1000, so the phase never drifts from the model's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.link.messages import (
    FAILSAFE_MS,
    Ack,
    BadCommand,
    GaitCommand,
    Hello,
    HelloRequest,
    Message,
    PingCommand,
    PoseCommand,
    RobotState,
    StopCommand,
)
from model import FishParams, Gait, ParameterError, Servos
from model.gait import kinematics
from model.servos import check_gait, check_pose
from model.stepper import Hold, Motion

PROTOCOL_VERSION = 1


_PROFILE = FishParams()  # the stroke profile the firmware runs: the paper's (constant rate, instant feathering)


def gait_angles_rad(gait: Gait, start_ms: int, t_ms: np.ndarray) -> np.ndarray:
    """The firmware's gait generator: the six servo angles (columns L1 L2 L3 R1 R2 R3) it
    commands at the integer milliseconds ``t_ms`` of a gait that began at ``start_ms``, with its
    integer phase arithmetic. The MuJoCo truth feeds its servos from this too."""
    f_mhz = int(round(gait.freq_hz * 1000))
    phase = ((np.asarray(t_ms, dtype=np.int64) - start_ms) * f_mhz % 1_000_000) / 1_000_000
    left, right = (kinematics(gait, phase, side, _PROFILE) for side in ("left", "right"))
    return np.stack(
        [left.theta1_rad, left.theta2_rad, left.theta3_rad, right.theta1_rad, right.theta2_rad, right.theta3_rad],
        axis=-1,
    )


@dataclass
class Running:
    gait: Gait
    f_mhz: int
    start_ms: int


class Firmware:
    """Protocol state machine. Feed it commands with :meth:`handle` and the clock with
    :meth:`tick`; it answers with messages and says which motion the fins follow."""

    def __init__(self, servos: Servos, imu_rate_hz: int, name: str = "fintwin-sim") -> None:
        self.servos = servos
        self.name = name
        self.imu_rate_hz = imu_rate_hz
        self.state: RobotState = "IDLE"
        self.running: Running | None = None
        self.pending: tuple[Running, int] | None = None  # (gait, t_effective_ms)
        self.pose = Hold.neutral()
        self.last_host_ms = 0
        self.changes: list[tuple[int, Motion]] = []  # motions for the fins, with their times

    def hello(self) -> Hello:
        return Hello(self.name, PROTOCOL_VERSION, self.imu_rate_hz)

    # --- the gait clock --------------------------------------------------------------------
    def milli_cycles(self, t_ms: int) -> int:
        r = self.running
        return 0 if r is None else (t_ms - r.start_ms) * r.f_mhz // 1000

    def phase_pm(self, t_ms: int) -> int:
        """Gait phase in per mille (-1 when no gait runs), as the $IMU line carries it."""
        return self.milli_cycles(t_ms) % 1000 if self.state == "RUN" else -1

    def cycle(self, t_ms: int) -> int:
        return self.milli_cycles(t_ms) // 1000 if self.state == "RUN" else 0

    def next_boundary_ms(self, t_ms: int) -> int:
        """The first cycle boundary after ``t_ms`` of the running gait (``t_ms`` if none runs)."""
        r = self.running
        if r is None or self.state != "RUN":
            return t_ms
        k = self.milli_cycles(t_ms) // 1000 + 1
        return r.start_ms + -(-k * 1_000_000 // r.f_mhz)

    def joint_angles_rad(self, t_ms: int) -> tuple[float, ...]:
        """The six servo angles commanded at ``t_ms`` (L1 L2 L3 R1 R2 R3)."""
        if self.state == "RUN" and self.running is not None:
            r = self.running
            return tuple(float(a) for a in gait_angles_rad(r.gait, r.start_ms, np.array([t_ms]))[0])
        return self.pose.joint_angles_rad

    # --- commands ------------------------------------------------------------------------
    def handle(self, msg: Message, t_ms: int) -> list[Message]:
        """A valid line from the host at ``t_ms``: the replies to send."""
        self.last_host_ms = t_ms
        if isinstance(msg, HelloRequest):
            return [self.hello()]
        if isinstance(msg, BadCommand):
            return [Ack(msg.seq, False, t_ms, 0.0, msg.reason)]
        if isinstance(msg, PingCommand):
            return [Ack(msg.seq, True, t_ms, 0.0, "")]
        if isinstance(msg, StopCommand):
            self._hold(Hold.neutral(), t_ms, "IDLE")
            return [Ack(msg.seq, True, t_ms, 0.0, "")]
        if isinstance(msg, PoseCommand):
            try:
                check_pose(msg.angles_rad, self.servos)
            except ParameterError as exc:
                return [Ack(msg.seq, False, t_ms, 0.0, "limits:" + exc.field.rsplit(".", 1)[-1])]
            self._hold(Hold(tuple(msg.angles_rad)), t_ms, "POSE")
            return [Ack(msg.seq, True, t_ms, 0.0, "")]
        if isinstance(msg, GaitCommand):
            try:
                check_gait(msg.gait, self.servos)
            except ParameterError as exc:
                short = exc.field.rsplit(".", 1)[-1].removesuffix("_rad").removesuffix("_hz")
                if short.startswith("scale_"):  # the firmware names the sweep's end (docs/protocol.md)
                    short = "gamma1"
                return [Ack(msg.seq, False, t_ms, 0.0, ("speed:" if short == "freq" else "limits:") + short)]
            t_eff = self.next_boundary_ms(t_ms)
            run = Running(msg.gait, int(round(msg.gait.freq_hz * 1000)), t_eff)
            if t_eff <= t_ms:
                self._start(run, t_ms)
            else:
                self.pending = (run, t_eff)
            return [Ack(msg.seq, True, t_eff, 0.0, "")]
        return []

    def _hold(self, pose: Hold, t_ms: int, state: RobotState) -> None:
        self.state = state
        self.running = None
        self.pending = None
        self.pose = pose
        self.changes.append((t_ms, pose))

    def _start(self, run: Running, t_ms: int) -> None:
        self.state = "RUN"
        self.running = run
        self.pending = None
        self.last_host_ms = max(self.last_host_ms, t_ms)
        self.changes.append((run.start_ms, run.gait))

    # --- time ----------------------------------------------------------------------------
    def next_timer_ms(self) -> int | None:
        """When :meth:`tick` next has something to do (a pending gait, the failsafe)."""
        times = []
        if self.pending is not None:
            times.append(self.pending[1])
        if self.state == "RUN":
            times.append(self.last_host_ms + FAILSAFE_MS + 1)
        return min(times) if times else None

    def tick(self, t_ms: int) -> None:
        if self.pending is not None and self.pending[1] <= t_ms:
            self._start(self.pending[0], self.pending[1])
        if self.state == "RUN" and t_ms - self.last_host_ms > FAILSAFE_MS:
            self._hold(Hold.neutral(), t_ms, "FAILSAFE")
