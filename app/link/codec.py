"""The wire protocol (docs/protocol.md), bytes <-> messages. Pure: no I/O, no clock.

A line is ``$TYPE,field,...*HH\\r\\n``: HH is the XOR of every byte between ``$`` and ``*``
as two hex digits, and the whole line is at most 96 bytes. Numbers are integers in the
protocol's units (mm/s^2, 1e-4 rad/s, 0.1 deg, mHz, per mille); :func:`encode` rounds SI
values to them and :class:`Decoder` turns them back into SI.

The decoder takes byte chunks split anywhere. It drops and counts, by reason, every line it
cannot use: ``checksum`` (bad or missing digits, or a mismatch), ``too_long`` (over 96 bytes),
``unknown_type``, ``bad_field`` (wrong count, not an integer, out of range) and ``truncated``
(a line whose end or start was lost: a ``$`` before the previous line ended, or a line with
no ``$``). It resynchronises at the next ``$`` and never raises.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from app.link.messages import (
    STATES,
    Ack,
    BadCommand,
    Fin,
    GaitCommand,
    Hello,
    HelloRequest,
    Imu,
    Message,
    PingCommand,
    PoseCommand,
    Status,
    StopCommand,
    robot_state,
)
from model import Gait, ParameterError

MAX_LINE_BYTES = 96
REASONS = ("checksum", "too_long", "unknown_type", "bad_field", "truncated")
SEQ_MODULO = 65536
U32 = 1 << 32
MM = 1e-3  # mm/s^2 -> m/s^2
GYRO = 1e-4  # 1e-4 rad/s -> rad/s
DECIDEG = math.pi / 1800.0  # 0.1 deg -> rad
TOKEN_FORBIDDEN = frozenset(b",*$\r\n")

_HEX = {f"{i:02X}".encode(): i for i in range(256)} | {f"{i:02x}".encode(): i for i in range(256)}


def checksum(payload: bytes) -> int:
    """XOR of the bytes of ``payload`` (what lies between ``$`` and ``*``)."""
    n = int.from_bytes(payload, "little")
    width = len(payload)
    while width > 1:  # fold the integer's halves together
        half = (width + 1) // 2
        n = (n >> (8 * half)) ^ (n & ((1 << (8 * half)) - 1))
        width = half
    return n


def frame(payload: str | bytes) -> bytes:
    """``$payload*HH\\r\\n`` with the checksum added."""
    body = payload.encode("ascii") if isinstance(payload, str) else payload
    return b"$%s*%02X\r\n" % (body, checksum(body))


class EncodeError(ValueError):
    """A message that cannot be written as a protocol line (a value out of the wire's range)."""


def _token(text: str, what: str) -> str:
    raw = text.encode("ascii", "replace")
    if not raw or any(b in TOKEN_FORBIDDEN for b in raw):
        raise EncodeError(f"{what} {text!r} must be a non-empty token without , * $ or line ends")
    return text


def _int(x: float, lo: int, hi: int, what: str) -> int:
    if not math.isfinite(x):
        raise EncodeError(f"{what} must be finite")
    n = int(round(x))
    if not lo <= n <= hi:
        raise EncodeError(f"{what} = {n} is outside the wire's range [{lo}, {hi}]")
    return n


def _deci(rad: float, what: str) -> int:
    return _int(rad / DECIDEG, -1800, 1800, what)


def encode(message: Message) -> bytes:
    """One protocol line, checksum and line end included. Raises EncodeError."""
    m = message
    if isinstance(m, Imu):
        phase = -1 if m.phase is None else min(999, _int(m.phase * 1000, 0, 1000, "phase"))
        p = "IMU,%d,%d,%d,%d,%d,%d,%d,%d" % (
            _int(m.t_ms, 0, U32 - 1, "t_ms"),
            phase,
            _int(m.ax / MM, -(1 << 31), (1 << 31) - 1, "ax"),
            _int(m.ay / MM, -(1 << 31), (1 << 31) - 1, "ay"),
            _int(m.az / MM, -(1 << 31), (1 << 31) - 1, "az"),
            _int(m.gx / GYRO, -(1 << 31), (1 << 31) - 1, "gx"),
            _int(m.gy / GYRO, -(1 << 31), (1 << 31) - 1, "gy"),
            _int(m.gz / GYRO, -(1 << 31), (1 << 31) - 1, "gz"),
        )
    elif isinstance(m, Fin):
        p = "FIN,%d,%d,%s" % (
            _int(m.t_ms, 0, U32 - 1, "t_ms"),
            _int(m.cycle, 0, U32 - 1, "cycle"),
            ",".join(str(_deci(a, "angle")) for a in _six(m.angles_rad)),
        )
    elif isinstance(m, Status):
        if m.state not in STATES:
            raise EncodeError(f"state {m.state!r} must be one of {', '.join(STATES)}")
        mv = 0 if m.battery_v is None else _int(m.battery_v * 1000, 0, 65535, "battery")
        p = "STA,%d,%s,%d,%d,%d" % (
            _int(m.t_ms, 0, U32 - 1, "t_ms"),
            m.state,
            mv,
            _int(m.bad_lines, 0, U32 - 1, "bad_lines"),
            _int(m.faults, 0, 255, "faults"),
        )
    elif isinstance(m, Ack):
        head = "ACK,%d,%s,%d" % (
            _int(m.seq, 0, SEQ_MODULO - 1, "seq"),
            "OK" if m.ok else "ERR",
            _int(m.t_ms, 0, U32 - 1, "t_ms"),
        )
        p = head if m.ok else f"{head},{_token(m.reason, 'reason')}"
    elif isinstance(m, Hello):
        p = "HELLO,%s,%d,%d" % (
            _token(m.firmware, "firmware"),
            _int(m.protocol, 0, 999, "protocol"),
            _int(m.imu_rate_hz, 1, 10000, "imu_rate_hz"),
        )
    elif isinstance(m, GaitCommand):
        p = "GAIT,%d,%s" % (_int(m.seq, 0, SEQ_MODULO - 1, "seq"), _gait_text(gait_fields(m.gait)))
    elif isinstance(m, PoseCommand):
        p = "POSE,%d,%s" % (
            _int(m.seq, 0, SEQ_MODULO - 1, "seq"),
            ",".join(str(_deci(a, "angle")) for a in _six(m.angles_rad)),
        )
    elif isinstance(m, StopCommand):
        p = "STOP,%d" % _int(m.seq, 0, SEQ_MODULO - 1, "seq")
    elif isinstance(m, PingCommand):
        p = "PING,%d" % _int(m.seq, 0, SEQ_MODULO - 1, "seq")
    elif isinstance(m, HelloRequest):
        p = "HELLO"
    else:
        raise EncodeError(f"not a protocol message: {m!r}")
    return frame(p)


def gait_fields(g: Gait) -> tuple[int, ...]:
    """A GAIT line's ten numbers after its sequence number, in the wire's units (mHz, per
    mille, 0.1 deg). EncodeError if one is outside the wire's range."""
    return (
        _int(g.freq_hz * 1000, 1, 99999, "freq"),
        _int(g.tr_pwr * 1000, 0, 1000, "tr_pwr"),
        _int(g.tr_rec * 1000, 0, 1000, "tr_rec"),
        _deci(g.gamma0_rad, "gamma0"),
        _deci(g.gamma1_rad, "gamma1"),
        _deci(g.beta_pwr_rad, "beta_pwr"),
        _deci(g.beta_rec_rad, "beta_rec"),
        _int(g.scale_left * 1000, 0, 9999, "scale_left"),
        _int(g.scale_right * 1000, 0, 9999, "scale_right"),
        _deci(g.stroke_plane_rad, "stroke_plane"),
    )


def gait_of_fields(n: tuple[int, ...] | list[int]) -> Gait:
    """The gait a GAIT line's ten numbers (:func:`gait_fields`) stand for, in SI: the robot's
    reading of them. ParameterError if they make no gait."""
    return Gait(
        freq_hz=n[0] * 1e-3,
        tr_pwr=n[1] * 1e-3,
        tr_rec=n[2] * 1e-3,
        gamma0_rad=n[3] * DECIDEG,
        gamma1_rad=n[4] * DECIDEG,
        beta_pwr_rad=n[5] * DECIDEG,
        beta_rec_rad=n[6] * DECIDEG,
        scale_left=n[7] * 1e-3,
        scale_right=n[8] * 1e-3,
        stroke_plane_rad=n[9] * DECIDEG,
    )


def _gait_text(fields: tuple[int, ...]) -> str:
    return ",".join(str(n) for n in fields)


@dataclass(frozen=True)
class WireGait:
    """A gait rounded to the wire's units once (:func:`to_wire`): ``gait`` as the robot will
    read it, ``text`` its GAIT line's fields, written as they are (:meth:`line`). The link's
    ``wire_gait`` makes one after its check against the servos; ``Link.gait`` sends it without
    checking or encoding it again."""

    gait: Gait
    text: str

    def line(self, seq: int) -> bytes:
        """The whole GAIT line with sequence number ``seq``."""
        return frame("GAIT,%d,%s" % (_int(seq, 0, SEQ_MODULO - 1, "seq"), self.text))


def to_wire(gait: Gait) -> WireGait:
    """The gait as the robot receives it: rounded to the wire's units (mHz, per mille, 0.1 deg),
    with its line's fields. EncodeError if it cannot be written, or rounds to a gait the robot
    must refuse."""
    fields = gait_fields(gait)
    try:
        wire = gait_of_fields(fields)
    except ParameterError as exc:
        raise EncodeError(f"the gait rounds to one the robot refuses (range:{_field_name(exc)})") from None
    return WireGait(wire, _gait_text(fields))


def _field_name(exc: ParameterError) -> str:
    return exc.field.rsplit(".", 1)[-1].removesuffix("_rad")


def _six(angles: Sequence[float]) -> tuple[float, ...]:
    if len(angles) != 6:
        raise EncodeError("six servo angles are needed (L1 L2 L3 R1 R2 R3)")
    return tuple(angles)


# --- decoding ------------------------------------------------------------------------------
def _ranged(raw: bytes, lo: int, hi: int) -> int:
    n = int(raw)
    if not lo <= n <= hi:
        raise ValueError
    return n


def _angles(fields: list[bytes], start: int) -> tuple[float, ...]:
    return tuple(_ranged(f, -1800, 1800) * DECIDEG for f in fields[start : start + 6])


class Decoder:
    """Bytes in, messages out; one per stream (it keeps the partial line and the clock)."""

    def __init__(self) -> None:
        self.valid: dict[str, int] = {}
        self.rejected: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.bytes_in = 0
        self._buf = b""
        self._overflow = False
        self._last_raw = -1
        self._offset = 0
        self._parsers: dict[bytes, Callable[[list[bytes]], Message]] = {
            b"IMU": self._imu,
            b"FIN": self._fin,
            b"STA": self._sta,
            b"ACK": self._ack,
            b"HELLO": self._hello,
            b"GAIT": self._gait,
            b"POSE": self._pose,
            b"STOP": self._stop,
            b"PING": self._ping,
        }

    # -- the stream
    def feed(self, data: bytes) -> list[Message]:
        """Decode ``data`` (a chunk split anywhere); return the complete valid messages in it."""
        out: list[Message] = []
        self.bytes_in += len(data)
        if self._overflow:
            data = self._skip_overflow(data)
        buf = self._buf + data if self._buf else data
        start = 0
        find = buf.find
        line = self._line
        while True:
            nl = find(b"\n", start)
            if nl < 0:
                break
            line(buf[start:nl], out)
            start = nl + 1
        rest = buf[start:] if start else buf
        if len(rest) > MAX_LINE_BYTES:
            rest = self._trim_unterminated(rest)
        self._buf = rest
        return out

    def _skip_overflow(self, data: bytes) -> bytes:
        """Drop the rest of an over-long line: up to its end, or to a new ``$``."""
        nl, dollar = data.find(b"\n"), data.find(b"$")
        if dollar >= 0 and (nl < 0 or dollar < nl):
            self._overflow = False
            return data[dollar:]
        if nl >= 0:
            self._overflow = False
            return data[nl + 1 :]
        return b""

    def _trim_unterminated(self, rest: bytes) -> bytes:
        d = rest.rfind(b"$")
        if d > 0:
            self.rejected["truncated"] += rest.count(b"$", 0, d) or 1
            rest = rest[d:]
        if len(rest) > MAX_LINE_BYTES:
            self.rejected["too_long"] += 1
            self._overflow = True
            return b""
        return rest

    def _line(self, raw: bytes, out: list[Message]) -> None:
        if raw.endswith(b"\r"):
            raw = raw[:-1]
        if not raw:
            return
        d = raw.rfind(b"$")
        rejected = self.rejected
        if d < 0:
            rejected["truncated"] += 1
            return
        if d > 0:
            rejected["truncated"] += raw.count(b"$", 0, d)
            raw = raw[d:]
        if len(raw) + 2 > MAX_LINE_BYTES:
            rejected["too_long"] += 1
            return
        star = raw.rfind(b"*")
        if star < 0:
            rejected["truncated"] += 1
            return
        payload = raw[1:star]
        want = _HEX.get(raw[star + 1 :])
        if want is None or want != checksum(payload):
            rejected["checksum"] += 1
            return
        fields = payload.split(b",")
        parser = self._parsers.get(fields[0])
        if parser is None:
            rejected["unknown_type"] += 1
            return
        try:
            message = parser(fields)
        except (ValueError, IndexError):
            rejected["bad_field"] += 1
            return
        kind = fields[0].decode()
        self.valid[kind] = self.valid.get(kind, 0) + 1
        out.append(message)

    # -- the robot's clock
    def _clock(self, t_ms: int) -> float:
        """Unwrap the robot's uint32 millisecond clock; a small step back is a reboot."""
        last = self._last_raw
        if t_ms < last:
            if last - t_ms > U32 // 2:
                self._offset += U32
            else:
                self._offset = 0
        self._last_raw = t_ms
        return (t_ms + self._offset) / 1000

    def _peek_clock(self, t_ms: int) -> float:
        """A time the robot names but has not reached yet (an ACK's): unwrap, keep no state."""
        offset = self._offset
        if self._last_raw >= 0 and t_ms < self._last_raw and self._last_raw - t_ms > U32 // 2:
            offset += U32
        return (t_ms + offset) / 1000

    # -- one parser per type; ValueError or IndexError means "bad field"
    def _imu(self, f: list[bytes]) -> Imu:
        if len(f) != 9:
            raise ValueError
        t = int(f[1])
        if not 0 <= t < U32:
            raise ValueError
        ph = int(f[2])
        if not -1 <= ph <= 999:
            raise ValueError
        # dividing (not multiplying by 1e-3) keeps the shortest decimal: 34 -> 0.034, not 0.034000000000000002
        return Imu(
            t,
            self._clock(t),
            None if ph < 0 else ph / 1000,
            int(f[3]) / 1000,
            int(f[4]) / 1000,
            int(f[5]) / 1000,
            int(f[6]) / 10000,
            int(f[7]) / 10000,
            int(f[8]) / 10000,
        )

    def _fin(self, f: list[bytes]) -> Fin:
        if len(f) != 9:
            raise ValueError
        t = _ranged(f[1], 0, U32 - 1)
        return Fin(t, self._clock(t), _ranged(f[2], 0, U32 - 1), _angles(f, 3))

    def _sta(self, f: list[bytes]) -> Status:
        if len(f) not in (5, 6):  # the sixth field, faults, is optional
            raise ValueError
        state = robot_state(f[2].decode("ascii"))
        t = _ranged(f[1], 0, U32 - 1)
        mv = _ranged(f[3], 0, 65535)
        faults = _ranged(f[5], 0, 255) if len(f) == 6 else 0
        return Status(t, self._clock(t), state, mv / 1000 if mv else None, _ranged(f[4], 0, U32 - 1), faults)

    def _ack(self, f: list[bytes]) -> Ack:
        seq = _ranged(f[1], 0, SEQ_MODULO - 1)
        t = _ranged(f[3], 0, U32 - 1)
        if f[2] == b"OK" and len(f) == 4:
            return Ack(seq, True, t, self._peek_clock(t), "")
        if f[2] == b"ERR" and len(f) == 5 and f[4]:
            return Ack(seq, False, t, self._peek_clock(t), f[4].decode("ascii", "replace"))
        raise ValueError

    def _hello(self, f: list[bytes]) -> Hello | HelloRequest:
        if len(f) == 1:
            return HelloRequest()
        if len(f) != 4 or not f[1]:
            raise ValueError
        return Hello(f[1].decode("ascii", "replace"), _ranged(f[2], 0, 999), _ranged(f[3], 1, 10000))

    # Commands: a line whose sequence number cannot be read is a bad field (no one to answer);
    # one whose other fields are wrong becomes a BadCommand, which the robot answers with ERR.
    def _gait(self, f: list[bytes]) -> GaitCommand | BadCommand:
        seq = _ranged(f[1], 0, SEQ_MODULO - 1)
        try:
            if len(f) != 12:
                raise ValueError
            n = [int(x) for x in f[2:]]
        except ValueError:
            return BadCommand(seq, "GAIT", "fields")
        try:
            g = gait_of_fields(n)
        except ParameterError as exc:
            return BadCommand(seq, "GAIT", "range:" + _field_name(exc))
        return GaitCommand(seq, g)

    def _pose(self, f: list[bytes]) -> PoseCommand | BadCommand:
        seq = _ranged(f[1], 0, SEQ_MODULO - 1)
        try:
            if len(f) != 8:
                raise ValueError
            return PoseCommand(seq, _angles(f, 2))
        except ValueError:
            return BadCommand(seq, "POSE", "fields")

    def _stop(self, f: list[bytes]) -> StopCommand | BadCommand:
        seq = _ranged(f[1], 0, SEQ_MODULO - 1)
        return StopCommand(seq) if len(f) == 2 else BadCommand(seq, "STOP", "fields")

    def _ping(self, f: list[bytes]) -> PingCommand | BadCommand:
        seq = _ranged(f[1], 0, SEQ_MODULO - 1)
        return PingCommand(seq) if len(f) == 2 else BadCommand(seq, "PING", "fields")

    def reset(self) -> None:
        """Forget the partial line and the clock (a new connection)."""
        self._buf = b""
        self._overflow = False
        self._last_raw = -1
        self._offset = 0


def decode_all(data: bytes) -> tuple[list[Message], Decoder]:
    """Decode a whole byte string at once (a convenience for tests and tools)."""
    d = Decoder()
    return d.feed(data), d
