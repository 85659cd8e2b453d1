"""The MuJoCo truth (``truth=mujoco``, the default of ``sim://``), from outside: a robot made
from its URL, commanded in the protocol's bytes, read through its IMU lines, and judged on the
truth's own state (``SimRobot.truth_state``, the test-only channel)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from app.link.codec import Decoder, encode
from app.link.messages import GaitCommand, Imu, PingCommand, StopCommand
from app.link.sim.options import SimOptionError, SimOptions
from app.link.sim.robot import SimRobot
from model import FishParams, Gait
from model.stepper import Stepper


class Robot:
    """A SimRobot driven in robot time; a host that pings every 0.4 s while a gait runs."""

    def __init__(self, url: str) -> None:
        self.robot = SimRobot(SimOptions.from_url(url))
        self.dec = Decoder()
        self.imu: list[Imu] = []
        self.seq = 0

    def run_to(self, t: float, keep_alive: bool = True) -> None:
        while self.robot.t < t - 1e-9:
            step = min(t, self.robot.t + 0.4)
            self.robot.advance(step)
            self.imu += [m for m in self.dec.feed(self.robot.uart.pop(step + 1.0, 1 << 30)) if isinstance(m, Imu)]
            if keep_alive:
                self.send(PingCommand(self.seq + 1))

    def send(self, msg) -> None:
        self.seq += 1
        self.robot.receive(encode(msg), self.robot.t)

    def gait(self, gait: Gait) -> None:
        self.send(GaitCommand(self.seq + 1, gait))

    def state(self) -> dict[str, float]:
        return self.robot.truth_state()


def rms(x) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def test_the_default_truth_is_mujoco_and_its_mjcf_is_made_from_the_parameters():
    o = SimOptions.from_url("sim://")
    assert o.truth == "mujoco" and SimOptions.from_url("sim://?truth=default").truth == "mujoco"
    fish = SimRobot(SimOptions.from_url("sim://?truth.body.length_m=0.3&truth.fin.span_m=0.08")).truth
    assert 'size="0.15 0.048 0.048"' in fish.xml and 'size="0.025 0.04 0.001"' in fish.xml
    assert fish.describe()["variant"] == "mujoco"


def test_the_truth_is_not_the_model():
    """On the default gait the truth's forward acceleration differs from `extended`'s (default
    parameters) by much more than the noise floor: a robot that is the model, read through the
    same noisy IMU (its bias included)."""
    diffs = {}
    for kind in ("mujoco", "model"):
        r = Robot(f"sim://?truth={kind}&seed=7&imu_mount=0")  # the IMU aligned: physics alone
        r.gait(Gait())
        r.run_to(12.0)
        start = r.robot.fw.running.start_ms / 1000
        model = Stepper(FishParams.variant("extended") if kind == "mujoco" else r.robot.opts.truth_params)
        model.schedule(Gait(), start)
        lines = [m for m in r.imu if m.t_s >= 4.0]
        pred = np.array([model.advance(m.t_s).accel_m_s2[0] for m in lines])
        diffs[kind] = rms(np.array([m.ax for m in lines]) - pred)
    floor = diffs["model"]
    print(f"forward acceleration vs extended: RMS {diffs['mujoco']:.3f} m/s^2, noise floor {floor:.3f} m/s^2")
    assert 0.02 < floor < 0.1
    assert diffs["mujoco"] > 2 * floor


def test_the_left_fin_alone_rolls_the_fish_and_it_rights_itself_after_a_stop():
    r = Robot("sim://?seed=2&noise=0&imu_mount=0")
    r.gait(Gait(scale_right=0.0))
    rolls = []
    while r.robot.t < 6.0:
        r.run_to(r.robot.t + 0.05)
        rolls.append(r.state()["roll_rad"])
    gx = [m.gx for m in r.imu if m.t_s > 1.0]
    print(f"left fin alone: max |roll| {max(map(abs, rolls)):.3f} rad, max |gyro x| {max(map(abs, gx)):.3f} rad/s")
    assert max(map(abs, rolls)) > 0.03  # it rolls ...
    assert max(map(abs, gx)) > 0.2  # ... and the gyro's x reads it
    r.send(StopCommand(r.seq + 1))
    r.run_to(11.0, keep_alive=False)
    s = r.state()
    late = [m.gx for m in r.imu if m.t_s > 10.0]
    print(f"5 s after STOP: roll {s['roll_rad']:.5f} rad, |gyro x| <= {max(map(abs, late)):.5f} rad/s")
    assert abs(s["roll_rad"]) < 0.005 and max(map(abs, late)) < 0.01  # upright again
    assert r.robot.fw.state == "IDLE"


def test_it_steps_many_times_faster_than_real_time():
    """The robot's clock against the wall, with IMU lines and a gait (the bench, bench/mujoco.py,
    asks 20x on one core; this machine may be busy)."""
    r = Robot("sim://?seed=3&realtime=0")
    r.gait(Gait())
    r.run_to(0.5)
    t0 = time.perf_counter()
    r.run_to(10.5)
    ratio = 10.0 / (time.perf_counter() - t0)
    print(f"{ratio:.1f}x real time")
    assert ratio >= 5


@pytest.mark.parametrize(
    "query, says",
    [
        ("truth=fish", "must be one of mujoco, parametric, model"),
        ("fin_flex=0", "fin_flex=0 must be within"),
        ("fin_flex=abc", "must be a number"),
        ("asym=0.9", "asym=0.9 must be within -0.5-0.5"),
        ("tether=-1", "tether=-1 must be within"),
        ("wall=0.01", "wall=0.01 must be within"),
        ("wall=0.15", "wall=0.15 must clear the fish at its start: more than 0.158 m"),
        ("fault=5:left", "write T:SIDE:FACTOR"),
        ("fault=5:middle:0.5", "SIDE left or right"),
        ("fault=5:left:2", "0 <= FACTOR <= 1"),
        ("fault=-1:left:0.5", "T >= 0"),
        ("fault=5:left:0.5:1", "write T:SIDE:FACTOR"),
        ("push=5", "write T:DV"),
        ("push=5:3", "-1 <= DV <= 1"),
        ("push=nan:0.1", "T >= 0"),
        ("truth=parametric&fin_flex=1", "fin_flex applies to truth=mujoco only"),
        ("truth=model&push=1:0.1", "push applies to truth=mujoco only"),
        ("servo_hz=5", "servo_hz applies to truth=parametric or truth=model"),
        ("truth.fin.chord_m=0", "truth.fin.chord_m"),
        ("truth.fin.chord_m=1e-9", "the MuJoCo truth cannot be made of these parameters: .*mass and inertia"),
    ],
)
def test_bad_options_are_refused_with_the_reason(query, says):
    with pytest.raises(SimOptionError, match=says):
        SimOptions.from_url("sim://?" + query)


def test_the_knobs_are_read():
    k = SimOptions.from_url(
        "sim://?fin_flex=0.05&asym=-0.1&tether=2&wall=0.5&fault=9:right:0.25,3:left:0.5&push=1:0.1,2:-0.2"
    ).knobs
    assert k is not None and (k.fin_flex_nm_rad, k.asym, k.tether_ns_m, k.wall_m) == (0.05, -0.1, 2.0, 0.5)
    assert k.faults == ((3.0, "left", 0.5), (9.0, "right", 0.25)) and k.pushes == ((1.0, 0.1), (2.0, -0.2))
    assert SimOptions.from_url("sim://?truth=parametric").knobs is None


def test_a_push_changes_the_surge_velocity_by_what_it_says():
    """``push=2:0.1`` is a hand's 50 ms shove: the surge rises by about 0.1 m/s over it (the
    water's drag takes a little), and the accelerometer feels it, as it feels a real push (a
    velocity set directly would be invisible to it); then the water slows the fish."""
    r = Robot("sim://?seed=4&noise=0&imu_mount=0&imu=1000&baud=921600&push=2:0.1")
    r.run_to(1.99)
    before = r.state()
    r.run_to(2.06)
    after = r.state()
    assert abs(before["u_m_s"]) < 1e-9
    assert 0.085 < after["u_m_s"] - before["u_m_s"] < 0.101
    shove = [m.ax for m in r.imu if 2.0 < m.t_s <= 2.05]
    assert len(shove) >= 40 and min(shove) > 1.0  # about 0.1 m/s over 50 ms: 2 m/s^2
    r.run_to(4.0)
    assert 0 < r.state()["u_m_s"] < 0.1 and r.state()["x_m"] > 0.05  # the water slows it


def test_a_fin_that_loses_force_turns_the_fish_toward_its_side():
    """From 3 s the left fin has half its force: the right fin's thrust turns the fish left
    (docs/model.md: a fin pushing forward turns the fish away from its own side)."""
    faulty, healthy = Robot("sim://?seed=5&noise=0&fault=3:left:0.5"), Robot("sim://?seed=5&noise=0")
    for r in (faulty, healthy):
        r.gait(Gait())
        r.run_to(3.0)
    assert faulty.state() == healthy.state()  # the same fish until then
    assert abs(faulty.state()["psi_rad"]) < 1e-9
    for r in (faulty, healthy):
        r.run_to(10.0)
    f, h = faulty.state(), healthy.state()
    assert f["psi_rad"] > 0.05 and abs(h["psi_rad"]) < 1e-6
    assert math.hypot(f["x_m"], f["y_m"]) < h["x_m"]


def test_a_wall_stops_the_fish_and_a_tether_slows_it():
    far = {}
    for q in ("", "wall=0.25", "tether=2", "fin_flex=0.02", "asym=0.3"):
        r = Robot("sim://?seed=6&noise=0" + (q and "&" + q))
        r.gait(Gait())
        r.run_to(14.0)
        far[q] = r.state()
    free = far[""]["x_m"]
    assert free > 0.3
    assert far["wall=0.25"]["x_m"] < 0.25 - 0.245 / 2 + 0.01  # the nose at the wall
    assert far["tether=2"]["x_m"] < 0.7 * free
    assert far["fin_flex=0.02"]["x_m"] != pytest.approx(free, rel=0.05)
    assert abs(far["asym=0.3"]["psi_rad"]) > 0.05  # lopsided fins turn it


def test_a_test_reaches_the_truth_behind_an_opened_port():
    """The test-only channel: the robot behind a ``sim://`` URL that a port opened, and its truth's
    state on the robot's clock (the port's bytes carry only what the firmware sends)."""
    import serial

    from app.link.sim.protocol_sim import robot_for
    from app.link.transport import register_sim

    register_sim()
    url = "sim://?seed=9&realtime=0&noise=0&push=0.2:0.05"
    port = serial.serial_for_url(url, timeout=0)
    try:
        data = b"".join(port.read(4096) for _ in range(20))
    finally:
        port.close()
    assert data.startswith(b"$HELLO,")
    robot = robot_for(url)
    assert robot is not None and robot.t >= 0.5
    s = robot.truth_state()
    assert s["t_s"] == pytest.approx(robot.t, abs=1e-3)
    assert 0.02 < s["u_m_s"] < 0.05 and s["x_m"] > 0  # pushed at 0.2 s, slowed by the water since
    assert {"x_m", "y_m", "z_m", "psi_rad", "roll_rad", "pitch_rad", "v_m_s", "w_m_s", "p_rad_s", "q_rad_s"} <= set(s)
