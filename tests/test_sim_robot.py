"""The simulated robot behaves as the firmware does (docs/protocol.md), and as a real link would."""

import asyncio
import time

import pytest
from helpers import until

from app.link.codec import Decoder, encode, frame
from app.link.link import Link, LinkEvent
from app.link.messages import Ack, Fin, GaitCommand, Imu, PingCommand, PoseCommand, Status, StopCommand
from app.link.sim.options import SimOptionError, SimOptions
from app.link.sim.robot import SimRobot
from app.link.sim.truth import ACCEL_LSB_M_S2
from model import DEG, Gait

GAIT_A = Gait()
GAIT_B = Gait(freq_hz=0.8, tr_pwr=0.4, tr_rec=0.4, gamma1_rad=60 * DEG)


class Bench:
    """A SimRobot driven directly, in robot time, with no host pinging unless told."""

    def __init__(self, url="sim://?noise=0&seed=1") -> None:
        self.robot = SimRobot(SimOptions.from_url(url))
        self.dec = Decoder()
        self.got = []

    def run_to(self, t):
        self.robot.advance(t)
        self.got += self.dec.feed(self.robot.uart.pop(t + 1.0, 1 << 30))

    def send(self, msg, t):
        self.run_to(t)
        self.robot.receive(encode(msg), t)

    def of(self, kind):
        return [m for m in self.got if isinstance(m, kind)]


def test_hello_at_boot_then_idle_lines_at_their_rates():
    b = Bench()
    b.run_to(2.0)
    assert b.got[0].firmware == "fintwin-sim" and b.got[0].imu_rate_hz == 100
    imus = b.of(Imu)
    assert len(imus) == 201 and all(m.phase is None for m in imus)
    assert [s.t_ms for s in b.of(Status)] == [0, 1000, 2000] and b.of(Fin) == []


def test_a_new_gait_takes_effect_at_the_next_cycle_boundary():
    b = Bench()
    b.send(GaitCommand(1, GAIT_A), 0.5)
    for t in (0.9, 1.3, 1.7, 2.1):
        b.send(PingCommand(int(t * 10)), t)
    start = next(a for a in b.of(Ack) if a.seq == 1)
    b.send(GaitCommand(2, GAIT_B), 2.3)
    for t in (2.7, 3.1, 3.5):
        b.send(PingCommand(int(t * 10)), t)
    b.run_to(3.6)
    ack = next(a for a in b.of(Ack) if a.seq == 2)
    t0 = start.t_ms
    assert ack.ok and ack.t_ms == t0 + 2000  # the cycle boundary after 2.3 s
    running = [m for m in b.of(Imu) if m.phase is not None]
    before = [m for m in running if m.t_ms < ack.t_ms]
    after = [m for m in running if m.t_ms >= ack.t_ms]
    # gait A (1 Hz) to the end of its cycle, then gait B (0.8 Hz) from its phase 0
    assert all(round(m.phase * 1000) == (m.t_ms - t0) % 1000 for m in before)
    assert all(round(m.phase * 1000) == (m.t_ms - ack.t_ms) * 800 // 1000 % 1000 for m in after)
    assert before[-1].phase > 0.98 and after[0].phase < 0.01
    fins = [f for f in b.of(Fin) if f.t_ms >= t0 + 2000]
    assert max(f.angles_rad[1] for f in fins) <= 60 * DEG + 1e-9  # gait B's sweep
    assert max(f.angles_rad[1] for f in b.of(Fin) if f.t_ms < t0 + 2000) > 80 * DEG


def test_failsafe_after_one_and_a_half_seconds_without_a_host_line():
    b = Bench()
    b.send(GaitCommand(1, GAIT_A), 0.1)
    b.run_to(1.55)
    assert b.robot.fw.state == "RUN"
    b.run_to(1.7)
    assert b.robot.fw.state == "FAILSAFE"
    b.run_to(3.0)
    assert [s.state for s in b.of(Status)][-1] == "FAILSAFE"
    after = [m for m in b.of(Imu) if m.t_ms > 1700]
    assert after and all(m.phase is None for m in after)
    assert b.robot.fw.joint_angles_rad(2000) == (0.0,) * 6  # fins to neutral, feathered


def test_pings_keep_the_gait_running():
    b = Bench()
    b.send(GaitCommand(1, GAIT_A), 0.1)
    for k in range(1, 12):
        b.send(PingCommand(k + 1), 0.1 + 0.45 * k)
    b.run_to(5.0)
    assert b.robot.fw.state == "RUN" and all(a.ok for a in b.of(Ack))


@pytest.mark.parametrize(
    "line, reason",
    [
        (frame("GAIT,3,1000,300,900,0,900,900,0,1000,1000,0"), "range:tr_rec"),
        (frame("GAIT,3,9000,300,500,0,900,900,0,1000,1000,0"), "range:freq_hz"),
        (frame("GAIT,3,2500,300,500,0,900,900,0,1000,1000,0"), "speed:freq"),
        (frame("GAIT,3,1000,300,500,0,900,900,0,1500,1000,0"), "limits:gamma1"),
        (frame("GAIT,3,1000"), "fields"),
        (frame("POSE,3,0,1000,0,0,0,0"), "limits:L2"),
        (frame("PING,3,4"), "fields"),
    ],
)
def test_bad_commands_get_err_with_a_reason(line, reason):
    b = Bench()
    b.run_to(0.2)
    b.robot.receive(line, 0.2)
    b.run_to(0.3)
    ack = b.of(Ack)[-1]
    assert (ack.seq, ack.ok, ack.reason) == (3, False, reason)
    assert b.robot.fw.state == "IDLE"


def test_pose_and_stop():
    b = Bench()
    pose = (0.0, 30 * DEG, -45 * DEG, 0.0, -30 * DEG, -45 * DEG)
    b.send(PoseCommand(1, pose), 0.2)
    b.run_to(1.2)
    assert b.robot.fw.state == "POSE" and b.robot.fw.joint_angles_rad(1000) == pytest.approx(pose, abs=1e-12)
    b.send(StopCommand(2), 1.3)
    b.run_to(2.1)
    assert b.robot.fw.state == "IDLE" and [s.state for s in b.of(Status)][-1] == "IDLE"


def test_sensors_are_exact_without_noise_and_quantised_with_it():
    clean, noisy = Bench("sim://?noise=0&imu_mount=0"), Bench("sim://?noise=1&seed=3&imu_mount=0")
    for b in (clean, noisy):
        b.run_to(1.0)
    assert all(m.az == pytest.approx(9.81) and m.ax == 0 for m in clean.of(Imu))
    az = [m.az for m in noisy.of(Imu)]
    assert len(set(az)) > 1 and abs(sum(az) / len(az) - 9.81) < 0.3
    # every reading sits on the ADC's grid (up to the protocol's mm/s^2)
    assert all(abs(a / ACCEL_LSB_M_S2 - round(a / ACCEL_LSB_M_S2)) < 0.01 for a in az)


def test_the_truth_fish_differs_from_the_model():
    model, truth = Bench("sim://?noise=0&truth=model"), Bench("sim://?noise=0")
    for b in (model, truth):
        b.send(GaitCommand(1, GAIT_A), 0.0)
        for k in range(1, 10):
            b.send(PingCommand(k + 1), 0.4 * k)
        b.run_to(3.0)
    peak = lambda b: max(m.ax for m in b.of(Imu))  # noqa: E731
    assert peak(model) != pytest.approx(peak(truth), rel=0.05)


def test_corrupted_lines_are_caught_and_the_rest_decode():
    b = Bench("sim://?noise=0&imu_mount=0&corrupt=0.1&seed=5")
    b.run_to(20.0)
    rejected = sum(b.dec.rejected.values())
    assert 0.5 * 0.1 * b.robot.lines_sent < rejected <= 1.2 * b.robot.lines_corrupted + 5
    assert all(m.az == pytest.approx(9.81) for m in b.of(Imu))  # no false line got through


def test_option_errors_are_clear():
    for url, says in [
        ("sim://?imu=0", "imu=0"),
        ("sim://?noise=maybe", "noise"),
        ("sim://?dropout=5", "start:duration"),
        ("sim://?colour=red", "no option 'colour'"),
    ]:
        with pytest.raises(SimOptionError, match=says):
            SimOptions.from_url(url)


@pytest.mark.parametrize("url, rate", [("sim://?seed=21", 100.0), ("sim://?seed=22&imu=200&baud=115200", 200.0)])
def test_imu_rate_within_two_percent_and_in_real_time(url, rate):
    """The rate on the robot's own clock is the one asked for; that clock keeps up with the wall
    (loosely: this machine may be busy) and the link never carries more than the baud."""
    got: list[tuple[float, Imu]] = []

    def sink(batch):
        now = time.monotonic()
        got.extend((now, m) for m in batch if isinstance(m, Imu))

    async def scenario():
        link = Link(url, sink=sink)
        await link.start(require_open=True)
        await until(lambda: len(got) > 10, what="IMU lines")
        await link.gait(Gait())
        n0 = len(got)
        await until(lambda: len(got) >= n0 + 3 * rate, 30, "three seconds of IMU lines")
        status = link.status()
        await link.stop()
        return got[n0:], status

    lines, status = asyncio.run(scenario())
    robot_s = lines[-1][1].t_s - lines[0][1].t_s
    assert (len(lines) - 1) / robot_s == pytest.approx(rate, rel=0.02)
    assert robot_s / (lines[-1][0] - lines[0][0]) == pytest.approx(1.0, rel=0.25)
    assert status["baud_share"] <= 1.0 and status["bytes_per_s"] <= status["baud"] / 10


def test_bytes_are_paced_at_the_baud():
    async def scenario():
        link = Link("sim://?seed=23&imu=1000&baud=9600", sink=lambda b: None)  # more than 9600 baud carries
        await link.start(require_open=True)
        await until(lambda: link.status()["bytes_per_s"] > 0.5 * 960, 30, "the link to fill")
        await asyncio.sleep(1.0)  # a second at the baud: the pacing is what is measured
        st = link.status()
        await link.stop()
        return st

    st = asyncio.run(scenario())
    assert 0.5 * 960 < st["bytes_per_s"] <= 960 * 1.03


def test_a_dropout_takes_the_link_down_and_it_comes_back_with_a_gap():
    got = []

    async def scenario():
        link = Link("sim://?seed=24&realtime=0&dropout=2:1.5", sink=got.extend)
        await link.start(require_open=True)
        await until(
            lambda: link.states.count("up") >= 2 and sum(isinstance(m, Imu) and m.t_s > 4 for m in got) > 10,
            what="the link back after the drop-out",
        )
        await link.stop()
        return link

    link = asyncio.run(scenario())
    assert link.states[:4] == ["connecting", "up", "down", "up"]
    times = [m.t_s for m in got if isinstance(m, Imu)]
    gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
    assert 1.5 <= max(gaps) <= 1.6  # the window, and the bytes in flight when it began
    assert any(isinstance(e, LinkEvent) and e.state == "down" and "drop" in e.detail for e in got)


def test_reopening_reconnects_to_the_same_robot():
    async def scenario():
        out = []
        for _ in range(2):
            got = []
            link = Link("sim://?seed=25&realtime=0", sink=got.extend)
            await link.start(require_open=True)
            await until(lambda: sum(isinstance(m, Imu) for m in got) > 50, what="IMU lines")
            await link.stop()
            out.append([m.t_s for m in got if isinstance(m, Imu)])
        return out

    first, second = asyncio.run(scenario())
    assert second[0] > first[-1]  # the robot's clock went on: it is the same robot
