"""The typed messages of the wire protocol (docs/protocol.md), in SI units.

Robot to host: :class:`Hello`, :class:`Imu`, :class:`Fin`, :class:`Status`, :class:`Ack`.
Host to robot: :class:`GaitCommand`, :class:`PoseCommand`, :class:`StopCommand`,
:class:`PingCommand`, :class:`HelloRequest`. They are NamedTuples (immutable, cheap to make:
the decoder makes 100 to 10,000 a second). Times: ``t_ms`` is the robot's raw uint32 clock,
``t_s`` the same clock unwrapped across its wrap, in seconds.
"""

from __future__ import annotations

from typing import Literal, NamedTuple, cast, get_args

from model import Gait

RobotState = Literal["IDLE", "RUN", "POSE", "FAILSAFE"]  # what the robot reports ($STA)
LinkState = Literal["connecting", "up", "stale", "down", "stopped"]  # the host's link (app.link.link)
STATES: tuple[str, ...] = get_args(RobotState)


def robot_state(text: str) -> RobotState:
    """``text`` as a robot state; ValueError if it is none of ``STATES``."""
    for s in get_args(RobotState):
        if text == s:
            return cast(RobotState, s)
    raise ValueError(f"{text!r} is not a robot state ({', '.join(STATES)})")


FAULTS = {1: "gyro not answering", 2: "accelerometer at a rail"}
FAILSAFE_MS = 1500  # the firmware's silence before FAILSAFE (firmware/fintwin/config.h)


class Hello(NamedTuple):
    firmware: str
    protocol: int
    imu_rate_hz: int


class Imu(NamedTuple):
    t_ms: int
    t_s: float
    phase: float | None  # cycle fraction in [0, 1); None when no gait runs
    ax: float  # m/s^2, body axes: x forward, y left, z up
    ay: float
    az: float
    gx: float  # rad/s
    gy: float
    gz: float

    @property
    def accel_m_s2(self) -> tuple[float, float, float]:
        return (self.ax, self.ay, self.az)

    @property
    def gyro_rad_s(self) -> tuple[float, float, float]:
        return (self.gx, self.gy, self.gz)


class Fin(NamedTuple):
    t_ms: int
    t_s: float
    cycle: int
    angles_rad: tuple[float, ...]  # L1 L2 L3 R1 R2 R3, as commanded


class Status(NamedTuple):
    t_ms: int
    t_s: float
    state: RobotState  # checked by the decoder
    battery_v: float | None  # None when the robot does not know
    bad_lines: int  # lines the robot could not read, since boot
    faults: int = 0  # bit mask: 1 the gyro does not answer, 2 the accelerometer reads a rail


class Ack(NamedTuple):
    seq: int
    ok: bool
    t_ms: int
    t_s: float  # when the command takes effect (a gait: the next cycle boundary)
    reason: str  # "" when ok


class GaitCommand(NamedTuple):
    seq: int
    gait: Gait


class PoseCommand(NamedTuple):
    seq: int
    angles_rad: tuple[float, ...]


class StopCommand(NamedTuple):
    seq: int


class PingCommand(NamedTuple):
    seq: int


class HelloRequest(NamedTuple):
    pass


class BadCommand(NamedTuple):
    """A well-formed command line (checksum good, sequence number readable) whose values the
    robot must refuse: it answers ``$ACK,seq,ERR,t,reason``."""

    seq: int
    kind: str  # "GAIT", "POSE", ...
    reason: str  # a token: "fields", "range:tr_rec", ...


RobotMessage = Hello | Imu | Fin | Status | Ack
Command = GaitCommand | PoseCommand | StopCommand | PingCommand | HelloRequest | BadCommand
Message = RobotMessage | Command

KIND = {
    Hello: "HELLO",
    Imu: "IMU",
    Fin: "FIN",
    Status: "STA",
    Ack: "ACK",
    GaitCommand: "GAIT",
    PoseCommand: "POSE",
    StopCommand: "STOP",
    PingCommand: "PING",
    HelloRequest: "HELLO",
    BadCommand: "BAD",
}


def kind(message: Message) -> str:
    """The line type of a message: "IMU", "GAIT", ..."""
    return KIND[type(message)]
