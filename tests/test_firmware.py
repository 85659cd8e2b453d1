"""The robot's firmware, unchanged, in simavr, driven by fintwin's own link (firmware/)."""

import asyncio
import math
import re
import subprocess
import time

import numpy as np
import pytest
from chip import BUILD, FIRMWARE, Chip, build, needs_avr

from app.link.codec import frame
from app.link.link import CommandRejected, Link
from app.link.messages import Ack, Fin, Hello, Imu, Status
from model import DEG, Gait, Servo, Servos
from model.gait import kinematics

pytestmark = [needs_avr, pytest.mark.avr]


@pytest.fixture(scope="module")
def binaries():
    return build()


class Session:
    """A chip and a Link to it, run on a private event loop in a thread-free way."""

    def __init__(self, binaries, *flags, keepalive_s=0.4):
        self.chip = Chip(*binaries, *flags)
        self.got = []
        self.times = []
        self.loop = asyncio.new_event_loop()
        # simavr on busy cores may run slower than real time: ACK deadlines for a stuck chip only
        self.link = Link(
            f"serial://{self.chip.pty}?baud=57600",
            sink=self._sink,
            keepalive_s=keepalive_s,
            ack_timeout_s=5.0,
            stop_answer_s=5.0,
        )
        self.run(self.link.start(require_open=True))
        self.chip.go()

    def _sink(self, batch):
        now = time.monotonic()
        for m in batch:
            self.got.append(m)
            self.times.append(now)

    def run(self, coro):
        return self.loop.run_until_complete(coro)

    def wait(self, cond, timeout=10.0, what="condition"):
        async def poll():
            deadline = time.monotonic() + timeout
            while not cond():
                if time.monotonic() > deadline:
                    raise AssertionError(f"timed out waiting for {what}")
                await asyncio.sleep(0.01)

        self.run(poll())

    def robot_ms(self) -> int:
        """The robot's clock: the latest time stamp it sent (IMU or status), ms."""
        stamps = [m.t_ms for m in self.got[-50:] if isinstance(m, Imu | Status)]
        return max(stamps) if stamps else -1

    def run_for(self, seconds, timeout=60.0):
        """Wait until the robot's own clock has advanced by ``seconds`` (however busy this
        machine is, the firmware's time is what the test is about)."""
        self.wait(lambda: self.robot_ms() >= 0, timeout, "the robot's clock")
        start = self.robot_ms()
        self.wait(lambda: self.robot_ms() >= start + seconds * 1000, timeout, f"{seconds} s of robot time")

    def of(self, kind):
        return [m for m in self.got if isinstance(m, kind)]

    def close(self):
        self.run(self.link.stop())
        self.loop.close()
        self.chip.close()


@pytest.fixture
def robot(binaries):
    s = Session(binaries)
    yield s
    s.close()


def test_build_reports_the_budget():
    out = subprocess.run([str(FIRMWARE / "build.sh")], capture_output=True, text=True, check=True).stdout
    m = re.search(r"flash \d+ of \d+ bytes \((\d+)%\), static RAM \d+ of \d+ bytes \((\d+)%\)", out)
    assert m and int(m.group(1)) <= 75 and int(m.group(2)) <= 60
    assert (BUILD / "fintwin.hex").read_text().startswith(":")


def test_hello_imu_at_100_hz_and_every_checksum_right(robot):
    robot.wait(lambda: robot.of(Hello), what="HELLO")
    hello = robot.of(Hello)[0]
    assert (hello.firmware, hello.protocol, hello.imu_rate_hz) == ("fintwin-fw", 1, 100)
    robot.wait(lambda: len(robot.of(Imu)) >= 320, timeout=60, what="320 IMU lines")
    imus = robot.of(Imu)[20:]
    # the rate on the robot's own clock (the wall's depends on how busy this machine is)
    rate = (len(imus) - 1) / ((imus[-1].t_ms - imus[0].t_ms) / 1000)
    assert rate == pytest.approx(100, rel=0.02)
    assert all(b.t_ms - a.t_ms in (9, 10, 11) for a, b in zip(imus, imus[1:], strict=False))
    assert sum(robot.link.stats.rejected.values()) == 0  # every line's checksum is right
    assert [s.state for s in robot.of(Status)][-1] == "IDLE" and robot.of(Status)[-1].faults == 0


def test_a_gait_is_acked_and_the_phase_follows(robot):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    g = Gait(freq_hz=0.8, tr_pwr=0.35, tr_rec=0.45, gamma1_rad=70 * DEG)
    result = robot.run(robot.link.gait(g))
    t_eff = result.ack.t_ms
    robot.wait(lambda: robot.robot_ms() >= t_eff + 2500, 60, "2.5 s of the gait on the robot's clock")
    after = [m for m in robot.of(Imu) if m.t_ms >= t_eff]
    assert len(after) > 200
    for m in after:
        expected = ((m.t_ms - t_eff) * 800 // 1000) % 1000
        assert round(m.phase * 1000) == expected
    fins = [f for f in robot.of(Fin) if f.t_ms >= t_eff]
    assert fins and max(f.angles_rad[1] for f in fins) <= 70 * DEG + 1e-6


def pulse_angle_deg(width_us: int) -> float:
    return Servo().angle_deg(width_us)


def test_servo_pulses_follow_the_gait_within_one_degree_of_the_model(robot):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    g = Gait(freq_hz=1.0, tr_pwr=0.3, tr_rec=0.5, scale_right=0.6)
    t_eff = robot.run(robot.link.gait(g)).ack.t_ms
    robot.wait(lambda: robot.robot_ms() >= t_eff + 2500, 60, "2.5 s of the gait on the robot's clock")
    frames = [f for f in list(robot.chip.frames) if f[0] > t_eff + 25]
    assert len(frames) > 80
    worst = 0.0
    for t_start, widths in frames:
        rise = t_start
        for i, w in enumerate(widths):
            phase = ((rise - t_eff) * 1.0 / 1000.0) % 1.0
            side = "left" if i < 3 else "right"
            k = kinematics(g, phase, side)
            model = (k.theta1_rad, k.theta2_rad, k.theta3_rad)[i % 3] / DEG
            # near an instant feathering step the servo target may be a loop away from the model
            if abs(phase - 0.3) < 0.003 or phase > 0.997 or abs(phase - 0.9) < 0.003 or phase < 0.003:
                rise += w / 1000
                continue
            worst = max(worst, abs(pulse_angle_deg(w) - float(model)))
            rise += w / 1000
    assert worst <= 1.0


@pytest.mark.parametrize(
    "line, reason",
    [
        ("GAIT,41,1000,300,900,0,900,900,0,1000,1000,0", "range:tr_rec"),
        ("GAIT,42,2500,300,500,0,900,900,0,1000,1000,0", "speed:freq"),
        ("GAIT,43,1000,300,500,0,900,900,0,1500,1000,0", "limits:gamma1"),
        ("GAIT,44,50,300,500,0,900,900,0,1000,1000,0", "range:freq_hz"),
        ("GAIT,45,1000", "fields"),
        ("POSE,46,0,1000,0,0,0,0", "limits:L2"),
        ("PING,47,1", "fields"),
    ],
)
def test_err_for_a_bad_command(robot, line, reason):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    seq = int(line.split(",")[1])
    robot.run(robot.link.raw(frame(line)))
    robot.wait(lambda: any(isinstance(m, Ack) and m.seq == seq for m in robot.got), what="the ERR")
    ack = next(m for m in robot.got if isinstance(m, Ack) and m.seq == seq)
    assert not ack.ok and ack.reason == reason


def test_the_robot_refuses_what_a_looser_host_would_send(robot):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    loose = Servo(min_deg=-120, max_deg=120)
    robot.link.servos = Servos(left=(Servo(), loose, Servo()), right=(Servo(), loose, Servo()))
    with pytest.raises(CommandRejected) as err:
        robot.run(robot.link.gait(Gait(gamma0_rad=-60 * DEG, gamma1_rad=60 * DEG, scale_left=1.5, scale_right=1.5)))
    assert err.value.reason == "limits:gamma1"


def test_a_burst_of_50_commands_is_answered_without_a_lost_line(robot):
    robot.wait(lambda: len(robot.of(Imu)) > 20, what="IMU lines")
    burst = b"".join(frame(f"PING,{2000 + i}") for i in range(50))
    n_imu = len(robot.of(Imu))
    robot.run(robot.link.raw(burst))
    seqs = lambda: {m.seq for m in robot.got if isinstance(m, Ack) and m.ok and 2000 <= m.seq < 2050}  # noqa: E731
    robot.wait(lambda: len(seqs()) == 50, timeout=10, what="50 ACKs")
    n_status = len(robot.of(Status))
    robot.wait(
        lambda: len(robot.of(Imu)) > n_imu + 80 and len(robot.of(Status)) > n_status,
        timeout=30,
        what="the IMU stream and a status line after the burst",
    )
    assert [s.bad_lines for s in robot.of(Status)][-1] == 0
    assert sum(robot.link.stats.rejected.values()) == 0
    assert len(robot.of(Imu)) > n_imu + 80  # the IMU stream went on


def test_failsafe_after_one_and_a_half_seconds_of_silence(binaries):
    s = Session(binaries, keepalive_s=1e9)  # a host that never pings
    try:
        s.wait(lambda: s.of(Imu), what="IMU lines")
        t_ack = s.run(s.link.gait(Gait())).ack.t_ms
        # 1.5 s of the chip's time; simavr on busy cores runs slower than that in wall time: a
        # deadline for a stuck chip only (the timing itself is judged on the robot's clock below)
        s.wait(lambda: any(m.state == "FAILSAFE" for m in s.of(Status)), timeout=60, what="FAILSAFE")
        s.run_for(0.3)
        imus = [m for m in s.of(Imu) if m.t_ms >= t_ack]
        first_still = next(m for m in imus if m.phase is None)
        assert 1500 <= first_still.t_ms - t_ack <= 1520
        assert all(m.phase is not None for m in imus if m.t_ms < first_still.t_ms)
        last = list(s.chip.frames)[-1][1]
        assert last == [1500] * 6  # fins to neutral, feathered
    finally:
        s.close()


def test_sensor_values_come_out_in_si_units(robot):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    chip = robot.chip
    chip.adc(0, 1650 + 330)  # x: +1 g
    chip.adc(1, 1650 - 165)  # y: -0.5 g
    chip.adc(2, 1650)  # z: 0 g
    chip.adc(3, 2000)  # battery: 2 V after a 1:3 divider
    chip.gyro(100, -200, 1000)
    t0 = robot.robot_ms()
    robot.wait(
        lambda: any(st.t_ms > t0 + 20 for st in robot.of(Status)) and robot.robot_ms() > t0 + 50,
        60,
        "an IMU line and a status line sampled after the change",
    )
    m = robot.of(Imu)[-1]
    lsb = 3.3 / 1023 / 0.33 * 9.80665
    assert m.ax == pytest.approx(9.80665, abs=lsb) and m.ay == pytest.approx(-4.903, abs=lsb)
    assert m.az == pytest.approx(0.0, abs=lsb)
    gyro_lsb = 8.75e-3 * math.pi / 180
    assert (m.gx, m.gy, m.gz) == pytest.approx((100 * gyro_lsb, -200 * gyro_lsb, 1000 * gyro_lsb), abs=1.5e-4)
    assert robot.of(Status)[-1].battery_v == pytest.approx(6.0, abs=0.02)


def test_a_missing_gyro_is_reported_in_sta_not_a_hang(binaries):
    s = Session(binaries, "--no-gyro")
    try:
        s.wait(lambda: len(s.of(Status)) >= 2, timeout=10, what="STA lines")
        s.run_for(2.0)
        assert s.of(Status)[-1].faults & 1
        imus = s.of(Imu)
        rate = (len(imus) - 1) / ((imus[-1].t_ms - imus[0].t_ms) / 1000)
        assert rate == pytest.approx(100, rel=0.02)
        assert all((m.gx, m.gy, m.gz) == (0, 0, 0) for m in imus)
    finally:
        s.close()


def test_pose_and_stop(robot):
    robot.wait(lambda: robot.of(Imu), what="IMU lines")
    angles = (0.0, 30 * DEG, -45 * DEG, 0.0, -30 * DEG, -45 * DEG)
    robot.run(robot.link.pose(angles))
    robot.run_for(0.5)
    widths = list(robot.chip.frames)[-1][1]
    np.testing.assert_allclose([pulse_angle_deg(w) for w in widths], [a / DEG for a in angles], atol=0.2)
    robot.run(robot.link.stop_fins())
    robot.run_for(1.2)
    assert list(robot.chip.frames)[-1][1] == [1500] * 6 and robot.of(Status)[-1].state == "IDLE"
