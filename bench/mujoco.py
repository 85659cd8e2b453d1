"""The MuJoCo truth's speed (issue 19: at least 20x real time at 1 ms steps on one core). Run:
python -m bench.mujoco

- the truth alone (``MujocoFish``): the default gait, sensed at 100 Hz as the robot senses it,
  10 s of robot time per run: robot seconds per wall second (target >= 20);
- the whole simulated robot (``SimRobot``: firmware, truth, IMU/FIN/STA lines encoded and paced
  at the baud, a host's pings decoded), as a ``realtime=0`` test drives it;
- the same robot with ``truth=parametric`` (the truth before, for comparison);
- the MJCF's compile time (the robot says HELLO after it).

Each figure is the median and range of several runs on one core (the process is pinned to one
where it can be).
"""

from __future__ import annotations

import os

from app.link.codec import Decoder, encode
from app.link.messages import GaitCommand, PingCommand
from app.link.sim.mujoco_truth import MujocoFish, base_params
from app.link.sim.options import SimOptions
from app.link.sim.robot import SimRobot
from bench.common import rate, report, spread, times
from model import Gait

ROBOT_S = 10.0
PARAMETRIC = "sim://?seed=1&realtime=0&truth=parametric"


def truth_alone() -> None:
    fish = MujocoFish(base_params(), seed=1, noise=True)
    fish.schedule(Gait(), 0.0)
    k = 1
    while k * 0.01 <= ROBOT_S + 1e-9:
        fish.sense(k * 0.01)
        k += 1


def whole_robot(url: str = "sim://?seed=1&realtime=0") -> None:
    robot = SimRobot(SimOptions.from_url(url))
    dec = Decoder()
    robot.receive(encode(GaitCommand(1, Gait())), 0.0)
    t, seq = 0.0, 1
    while t < ROBOT_S:
        t += 0.05
        robot.advance(t)
        dec.feed(robot.uart.pop(t, 1 << 30))
        if round(t / 0.05) % 8 == 0:
            seq += 1
            robot.receive(encode(PingCommand(seq)), t)


def compile_s() -> None:
    MujocoFish(base_params(), seed=1, noise=True).sense(0.01)


def main(runs: int = 5) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    figures: dict[str, object] = {
        "truth_x_real_time": rate(ROBOT_S, times(truth_alone, runs, warmup=1), 1),
        "robot_x_real_time": rate(ROBOT_S, times(whole_robot, runs, warmup=1), 1),
        "robot_parametric_x_real_time": rate(ROBOT_S, times(lambda: whole_robot(PARAMETRIC), runs, warmup=1), 1),
        "compile_ms": spread([1000 * s for s in times(compile_s, runs)], 1),
    }
    figures["one_core"] = hasattr(os, "sched_setaffinity")
    report("mujoco", figures)


if __name__ == "__main__":
    main()
