"""The wire protocol, byte by byte: round trips, any split, fuzz, clock wrap, CSV."""

import math
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.link.codec import MAX_LINE_BYTES, Decoder, EncodeError, checksum, decode_all, encode, frame
from app.link.csvcodec import CsvDecoder, CsvFormat, CsvFormatError
from app.link.messages import (
    Ack,
    BadCommand,
    Fin,
    GaitCommand,
    Hello,
    HelloRequest,
    Imu,
    PingCommand,
    PoseCommand,
    Status,
    StopCommand,
)
from model import Gait

DECI = math.pi / 1800

u32 = st.integers(0, 2**32 - 1)
seq = st.integers(0, 65535)
i16 = st.integers(-30000, 30000)
deci = st.integers(-900, 900)
token = st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-:.", min_size=1, max_size=20)

imus = st.builds(
    lambda t, ph, a, g: Imu(t, t / 1000, None if ph < 0 else ph / 1000, *(x / 1000 for x in a), *(x * 1e-4 for x in g)),
    u32,
    st.integers(-1, 999),
    st.tuples(i16, i16, i16),
    st.tuples(i16, i16, i16),
)
fins = st.builds(lambda t, c, a: Fin(t, t / 1000, c, tuple(x * DECI for x in a)), u32, u32, st.tuples(*[deci] * 6))
stas = st.builds(
    lambda t, s, mv, b, f: Status(t, t / 1000, s, mv / 1000 if mv else None, b, f),
    u32,
    st.sampled_from(["IDLE", "RUN", "POSE", "FAILSAFE"]),
    st.integers(0, 65535),
    u32,
    st.integers(0, 3),
)
acks = st.one_of(
    st.builds(lambda s, t: Ack(s, True, t, t / 1000, ""), seq, u32),
    st.builds(lambda s, t, r: Ack(s, False, t, t / 1000, r), seq, u32, token),
)
hellos = st.builds(Hello, token, st.integers(0, 999), st.integers(1, 10000))
gaits = st.builds(
    lambda s, f, p, r, g0, g1, bp, br, sl, sr, pl: GaitCommand(
        s,
        Gait(
            freq_hz=f / 1000,
            tr_pwr=p / 1000,
            tr_rec=r / 1000,
            gamma0_rad=g0 * DECI,
            gamma1_rad=g1 * DECI,
            beta_pwr_rad=bp * DECI,
            beta_rec_rad=br * DECI,
            scale_left=sl / 1000,
            scale_right=sr / 1000,
            stroke_plane_rad=pl * DECI,
        ),
    ),
    seq,
    st.integers(1, 5000),
    st.integers(1, 500),
    st.integers(1, 500),
    deci,
    deci,
    deci,
    deci,
    st.integers(0, 2000),
    st.integers(0, 2000),
    deci,
)
poses = st.builds(lambda s, a: PoseCommand(s, tuple(x * DECI for x in a)), seq, st.tuples(*[deci] * 6))
messages = st.one_of(
    imus,
    fins,
    stas,
    acks,
    hellos,
    gaits,
    poses,
    st.builds(StopCommand, seq),
    st.builds(PingCommand, seq),
    st.just(HelloRequest()),
)


def same(a, b, with_clock: bool = True) -> bool:
    """Equal messages, floats to 1e-12. ``t_s`` (the unwrapped clock) depends on the stream's
    history; ``with_clock=False`` compares t_ms alone."""
    if type(a) is not type(b):
        return False
    if isinstance(a, GaitCommand):
        return a.seq == b.seq and all(
            math.isclose(x, y, abs_tol=1e-12)
            for x, y in zip(a.gait.__dict__.values(), b.gait.__dict__.values(), strict=True)
        )
    for name, x, y in zip(a._fields, a, b, strict=True):
        if name == "t_s" and not with_clock:
            continue
        if isinstance(x, float) or isinstance(y, float):
            if not (x is None and y is None) and not math.isclose(x, y, rel_tol=1e-12, abs_tol=1e-12):
                return False
        elif isinstance(x, tuple):
            if not all(math.isclose(p, q, abs_tol=1e-12) for p, q in zip(x, y, strict=True)):
                return False
        elif x != y:
            return False
    return True


@settings(max_examples=500)
@given(messages)
def test_every_message_round_trips(m):
    line = encode(m)
    assert len(line) <= MAX_LINE_BYTES and line.startswith(b"$") and line.endswith(b"\r\n")
    out, dec = decode_all(line)
    assert len(out) == 1 and same(out[0], m), (m, out)
    assert encode(out[0]) == line
    assert sum(dec.rejected.values()) == 0


def test_checksum_is_the_xor_between_dollar_and_star():
    assert frame("PING,1") == b"$PING,1*%02X\r\n" % (ord("P") ^ ord("I") ^ ord("N") ^ ord("G") ^ ord(",") ^ ord("1"))
    assert checksum(b"") == 0 and checksum(b"A") == 0x41
    assert frame("IMU,1000,-1,0,0,9810,0,0,0") == b"$IMU,1000,-1,0,0,9810,0,0,0*7C\r\n"


@given(st.binary(max_size=200))
def test_checksum_folds_like_a_plain_xor(payload):
    acc = 0
    for b in payload:
        acc ^= b
    assert checksum(payload) == acc


STREAM = b"".join(
    encode(m)
    for m in [
        Hello("fw", 1, 100),
        Imu(10, 0.01, 0.25, 0.1, -0.2, 9.81, 0.001, 0, -0.5),
        Status(1000, 1.0, "RUN", 7.9, 2),
        Ack(4, False, 1000, 1.0, "range:tr_rec"),
        Fin(1100, 1.1, 3, (0, 0.5, -1.5, 0, -0.5, -1.5)),
    ]
)


@pytest.mark.parametrize("split", range(len(STREAM) + 1))
def test_chunks_split_at_every_byte_offset(split):
    whole, _ = decode_all(STREAM)
    d = Decoder()
    parts = d.feed(STREAM[:split]) + d.feed(STREAM[split:])
    assert parts == whole and len(whole) == 5


def test_byte_by_byte():
    d = Decoder()
    out = [m for i in range(len(STREAM)) for m in d.feed(STREAM[i : i + 1])]
    assert out == decode_all(STREAM)[0]


@pytest.mark.parametrize(
    "line, reason",
    [
        (b"$PING,1*00\r\n", "checksum"),
        (b"$PING,1*0\r\n", "checksum"),
        (b"$PING,1*zz\r\n", "checksum"),
        (frame("PONG,1"), "unknown_type"),
        (frame("IMU,1,2,3"), "bad_field"),
        (frame("IMU,1,1000,0,0,0,0,0,0"), "bad_field"),  # phase beyond 999
        (frame("IMU,-5,0,0,0,0,0,0,0"), "bad_field"),
        (frame("STA,1,SWIMMING,0,0"), "bad_field"),
        (frame("ACK,1,MAYBE,5"), "bad_field"),
        (frame("PING,x"), "bad_field"),
        (b"$IMU,1,2,3\r\n", "truncated"),  # no '*HH'
        (b"IMU,1,2,3*44\r\n", "truncated"),  # no '$'
        (frame("HELLO," + "x" * 90 + ",1,100"), "too_long"),
    ],
)
def test_each_rejected_line_is_counted_by_reason(line, reason):
    out, d = decode_all(line + encode(PingCommand(9)))
    assert out == [PingCommand(9)]
    assert d.rejected[reason] == 1 and sum(d.rejected.values()) == 1


def test_sta_without_the_faults_field_is_read_as_no_faults():
    out, d = decode_all(frame("STA,1000,RUN,7900,2"))
    assert out[0].faults == 0 and out[0].bad_lines == 2 and sum(d.rejected.values()) == 0


def test_a_line_cut_by_a_new_dollar_resynchronises_there():
    out, d = decode_all(b"$IMU,1,2,3" + encode(PingCommand(2)))
    assert out == [PingCommand(2)] and d.rejected["truncated"] == 1


def test_an_endless_line_is_dropped_without_growing_the_buffer():
    d = Decoder()
    for _ in range(100):
        assert d.feed(b"$" + b"9" * 500) == []
    assert len(d._buf) <= MAX_LINE_BYTES
    assert d.feed(b"\r\n" + encode(PingCommand(3))) == [PingCommand(3)]
    assert d.rejected["too_long"] >= 1


def test_commands_with_bad_values_become_bad_commands_the_robot_answers():
    out, _ = decode_all(frame("GAIT,5,1000,600,600,0,900,900,0,1000,1000,0") + frame("GAIT,6,1") + frame("STOP,7,8"))
    assert out == [
        BadCommand(5, "GAIT", "range:tr_rec"),
        BadCommand(6, "GAIT", "fields"),
        BadCommand(7, "STOP", "fields"),
    ]


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_fuzz_finds_every_valid_line_and_no_false_one(data):
    rng = random.Random(data.draw(st.integers(0, 2**32)))
    valid = [data.draw(messages) for _ in range(data.draw(st.integers(1, 25)))]
    stream = bytearray()
    for m in valid:
        for _ in range(rng.randrange(3)):
            kind = rng.randrange(5)
            if kind == 0:  # noise without a '$'
                stream += bytes(rng.choice(b"ABC,*\r\n0123456789#@~\x00\xff") for _ in range(rng.randrange(1, 40)))
            elif kind == 1:  # a truncated line
                good = encode(data.draw(messages))
                stream += good[: rng.randrange(1, len(good) - 2)]
            elif kind == 2:  # a corrupted checksum
                good = bytearray(encode(data.draw(messages)))
                good[-3] = ord("G")
                stream += good
            elif kind == 3:  # a corrupted payload byte
                good = bytearray(encode(data.draw(messages)))
                i = rng.randrange(1, len(good) - 5)
                good[i] = ord("~") if good[i] != ord("~") else ord("!")
                stream += good
            else:  # an over-long line with a right checksum
                stream += frame("HELLO," + "z" * rng.randrange(91, 200) + ",1,100")
        stream += b"\r\n" if rng.random() < 0.3 else b""
        stream += encode(m)
    d = Decoder()
    out = []
    i = 0
    while i < len(stream):
        n = rng.randrange(1, 64)
        out += d.feed(bytes(stream[i : i + n]))
        i += n
    assert len(out) == len(valid)
    assert all(same(a, b, with_clock=False) for a, b in zip(out, valid, strict=True))


def test_robot_clock_unwraps_across_uint32_and_resets_on_reboot():
    d = Decoder()
    lines = [frame(f"IMU,{t},-1,0,0,9810,0,0,0") for t in (2**32 - 20, 2**32 - 10, 0, 10)]
    out = [m for line in lines for m in d.feed(line)]
    assert [round(m.t_s, 3) for m in out] == [4294967.276, 4294967.286, 4294967.296, 4294967.306]
    ack = d.feed(frame("ACK,1,OK,30"))[0]  # a future time named by the robot: same epoch
    assert ack.t_s == pytest.approx(4294967.326)
    reboot = d.feed(frame("IMU,5,-1,0,0,9810,0,0,0"))[0]
    assert reboot.t_s == pytest.approx(0.005)


def test_encoding_refuses_values_the_wire_cannot_carry():
    with pytest.raises(EncodeError):
        encode(Ack(1, False, 0, 0.0, "has,comma"))
    with pytest.raises(EncodeError):
        encode(PoseCommand(1, (0, 0, 0, 0, 0)))
    with pytest.raises(EncodeError):
        encode(Imu(-1, 0, None, 0, 0, 0, 0, 0, 0))


def test_csv_reader_with_columns_and_units():
    fmt = CsvFormat(("t_ms", "ax", "ay", "az", "gx", "gy", "gz"), accel="g", gyro="dps")
    d = CsvDecoder(fmt)
    out = d.feed(b"time,ax,ay,az,gx,gy,gz\r\n1000,0.1,0,1,0,0,90\r\n1010,0.2,")
    out += d.feed(b"0,1,0,0,-90\nhello world\n1020,1,2\n")
    assert len(out) == 2
    assert out[0].t_s == 1.0 and out[0].ax == pytest.approx(0.980665) and out[0].az == pytest.approx(9.80665)
    assert out[0].gz == pytest.approx(math.pi / 2) and out[1].gz == pytest.approx(-math.pi / 2)
    assert out[0].phase is None
    assert d.rejected["unknown_type"] == 2 and d.rejected["bad_field"] == 1


def test_csv_without_a_time_column_spaces_samples_at_the_rate():
    d = CsvDecoder(CsvFormat(("ax", "_", "gz"), rate_hz=50))
    out = d.feed(b"1,99,2\n3,99,4\n")
    assert [m.t_s for m in out] == [0.0, 0.02] and out[1].ax == 3.0 and out[1].gz == 4.0


@pytest.mark.parametrize(
    "cols, error",
    [("t_ms,speed", "unknown column"), ("t_ms", "at least one sensor"), ("t_ms,t_s,ax", "one time column")],
)
def test_csv_format_errors_say_what_to_write(cols, error):
    with pytest.raises(CsvFormatError, match=error):
        CsvFormat(tuple(cols.split(",")))
