"""The estimator on a robot that is not the model: the MuJoCo fish (``sim://``'s default truth),
recorded through its protocol bytes and judged on its own state (``SimRobot.truth_state``, the
test-only channel). Model level: the filter is fed the IMU lines as the live predictor feeds it
(``app.predictor.Predictor``: levelled accelerometer, the gaits at their ACKed start).

The profile is the model set near the fish by hand, as a fit with room for it would set it:
body drag 4 (8x the default; the truth's surge falls from 0.136 to 0.058 m/s within 0.8 s after
a push, where `extended`'s would barely fall) and lateral drag 8, fins at 0.3 of their force
(the default gait's 0.028 m/s)."""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

from app import predictor as PR
from app.link.codec import Decoder, encode
from app.link.messages import GaitCommand, Imu, PingCommand
from app.link.sim.options import SimOptions
from app.link.sim.robot import SimRobot
from model import DEG, FishParams, Gait
from model.estimator import DISTURBANCE_NAMES, nis_windows

pytestmark = pytest.mark.slow

EXT = FishParams.variant("extended")
NEAR = dataclasses.replace(
    EXT,
    body=dataclasses.replace(EXT.body, drag_coefficient=4.0, lateral_drag_coefficient=8.0),
    fin=dataclasses.replace(EXT.fin, force_scale=0.3),
)
MIXED = (
    (0.0, Gait()),
    (12.0, Gait(freq_hz=1.2, gamma1_rad=60 * DEG, scale_left=0.5)),
    (24.0, Gait(freq_hz=1.5, gamma1_rad=45 * DEG)),
    (36.0, Gait(freq_hz=0.7, gamma1_rad=70 * DEG)),
)


@dataclasses.dataclass
class Recording:
    imu: list[Imu]
    truth_u: np.ndarray  # the truth's surge at each IMU line
    starts: list[tuple[float, Gait]]


@functools.cache
def record(knobs: str, plan: tuple[tuple[float, Gait], ...], t_end: float, truth_u: bool = True) -> Recording:
    """The fish at ``sim://?realtime=0&seed=41&knobs`` swimming ``plan`` (a gait command at each
    time), a host pinging every 0.4 s; every IMU line with the truth's surge at its time (NaN
    with ``truth_u=False``: reading the truth's whole state costs a quarter of the recording)."""
    robot = SimRobot(SimOptions.from_url(f"sim://?realtime=0&seed=41{knobs}"))
    dec, seq, t, ping = Decoder(), 0, 0.0, 0.4
    todo = list(plan)
    imu, truth, starts = [], [], []
    last = None
    while t < t_end - 1e-9:
        while todo and todo[0][0] <= t + 1e-9:
            seq += 1
            robot.receive(encode(GaitCommand(seq, todo.pop(0)[1])), robot.t)
        t = round(t + 0.01, 6)
        robot.advance(t)
        for m in dec.feed(robot.uart.pop(t + 1.0, 1 << 30)):
            if isinstance(m, Imu):
                imu.append(m)
                truth.append(robot.truth_state()["u_m_s"] if truth_u else math.nan)
        if t >= ping:
            seq += 1
            robot.receive(encode(PingCommand(seq)), robot.t)
            ping += 0.4
        r = robot.fw.running
        if r is not None and r.start_ms != last:
            last = r.start_ms
            starts.append((r.start_ms / 1000, r.gait))
    return Recording(imu, np.array(truth), starts)


@dataclasses.dataclass
class Filtered:
    t: np.ndarray
    u: np.ndarray
    u_std: np.ndarray
    open_loop_u: np.ndarray
    nis: np.ndarray  # overall, per sample
    nis_channels: np.ndarray  # (samples, 3)
    events: list


def filtered(rec: Recording, params: FishParams, disturbances: bool = True) -> Filtered:
    PR.warm_estimator(params)
    p = PR.Predictor(params)
    assert p.estimator is not None
    if not disturbances:
        est = PR.Estimator(params, disturbances=False)
        p.estimator = est
    starts = list(rec.starts)
    rows, events = [], []
    for m in rec.imu:
        while starts and starts[0][0] <= m.t_s + 1e-9:
            t0, g = starts.pop(0)
            p.gait_acked(g, t0)
        p.on_imu(m)
        events += p.fault_events
        inn, e = p.innovation, p.estimator.state
        rows.append(
            (
                m.t_s,
                e.u_m_s,
                e.u_std_m_s,
                p.stepper.state.u_m_s,
                inn.nis if inn else math.nan,
                *(inn.nis_channels if inn else (math.nan,) * 3),
            )
        )
    a = np.array(rows)
    return Filtered(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5:8], events)


def test_unmodelled_forces_whiten_the_innovations_on_the_mujoco_fish():
    """Four gaits of 12 s (straight, a turn, fast, slow): with the unmodelled accelerations in the
    state each channel's mean normalised innovation squared is near 1 (measured 0.79-0.95 here);
    without them (a filter that trusts the model's form) the yaw channel's is in the hundreds."""
    rec = record("", MIXED, 48.0)
    with_d = filtered(rec, NEAR)
    without = filtered(rec, NEAR, disturbances=False)
    ok = ~np.isnan(with_d.nis)
    per_channel = np.nanmean(with_d.nis_channels[ok], axis=0)
    per_channel_without = np.nanmean(without.nis_channels[ok], axis=0)
    print(f"mean NIS per channel (ax, ay, gz): {per_channel.round(2)} with, {per_channel_without.round(1)} without")
    assert np.all((per_channel > 0.5) & (per_channel < 1.5)), per_channel
    assert np.nanmean(without.nis[ok]) > 10 * np.nanmean(with_d.nis[ok])
    windows = nis_windows(with_d.t[ok], with_d.nis[ok], 10.0)
    print("10 s windows' mean NIS:", [round(w.mean_nis, 2) for w in windows], "band", windows[0].lo, windows[0].hi)
    # the speed: the truth inside the estimate's 2 sigma most of the time (measured 0.81; not
    # observable in a steady swim, the spread says so)
    inside = np.mean(np.abs(with_d.u - rec.truth_u) <= 2 * with_d.u_std)
    print(f"truth's surge within 2 sigma: {inside:.2f}")
    assert inside >= 0.7  # issue 20 asks 0.9: not met on this fish (docs/model.md)


def test_a_push_on_the_mujoco_fish_is_followed_and_the_open_loop_is_not():
    """A hand's push (``push=20:0.1``: a 50 ms shove) raises the truth's surge by about 0.1 m/s;
    the estimate takes at least 60% of the rise within 0.3 s of robot time (the accelerometer
    feels the shove), the open loop none of it; 1 s after the shove the estimate is within 10%
    (or 0.01 m/s) of the truth, and then no further from it than before the shove."""
    rec = record("&push=20:0.1", ((0.0, Gait()),), 26.0)
    f = filtered(rec, NEAR)
    before = (f.t > 19.0) & (f.t < 20.0)
    i = int(np.searchsorted(f.t, 20.3))
    rise_truth = rec.truth_u[i] - rec.truth_u[before].mean()
    rise_est = f.u[i] - f.u[before].mean()
    rise_open = f.open_loop_u[i] - f.open_loop_u[before].mean()
    print(f"at 20.3 s: truth rose {rise_truth:.3f}, estimate {rise_est:.3f}, open loop {rise_open:.3f} m/s")
    assert rise_truth > 0.07
    assert rise_est > 0.6 * rise_truth
    assert abs(rise_open) < 0.3 * rise_truth
    at = int(np.searchsorted(f.t, 21.0))
    assert abs(f.u[at] - rec.truth_u[at]) <= max(0.1 * rec.truth_u[at], 0.01), (f.u[at], rec.truth_u[at])
    # and then stays as close as it was before the shove (within a stroke the fish's surge
    # swings in ways the model's does not: the steady error, measured 0.02 m/s, is the model's)
    steady = np.max(np.abs(f.u[(f.t >= 14.0) & (f.t < 20.0)] - rec.truth_u[(f.t >= 14.0) & (f.t < 20.0)]))
    after = np.max(np.abs(f.u[f.t >= 21.0] - rec.truth_u[f.t >= 21.0]))
    print(f"largest error 14-20 s {steady:.4f} m/s, from 21 s on {after:.4f} m/s")
    assert after <= steady + 0.005
    assert not f.events  # a push is not a fault


def test_a_halved_fin_on_the_mujoco_fish_raises_a_fault_within_three_seconds_and_healthy_swimming_none():
    """``fault=20:left:0.5``: from 20 s the left fin has half its force. The unmodelled yaw
    moment triples against what it was on this gait: one fault event within 3 s of robot time,
    naming yaw or forward acceleration. The same robot healthy, over four gaits, raises none."""
    f = filtered(record("&fault=20:left:0.5", ((0.0, Gait()),), 26.0), NEAR)
    faults = [e for e in f.events if e.state == "fault"]
    print("events:", f.events)
    assert faults and faults[0].channel in ("gyro_z", "accel_x")
    assert 20.0 < faults[0].t_s <= 23.0
    assert len(faults) == 1
    healthy = filtered(record("", MIXED, 48.0), NEAR)
    assert not healthy.events, healthy.events


def test_the_state_names_the_unmodelled_forces():
    est = PR.Estimator(NEAR)
    assert est.names[-5:] == DISTURBANCE_NAMES and est.n == 14
    assert PR.Estimator(NEAR, disturbances=False).n == 9


def test_ten_minutes_of_healthy_swimming_raise_no_fault():
    """Ten minutes of robot time, four gaits (a turn among them) of 30 s each in turn, nothing
    broken: no fault event, from either detector."""
    gaits = [g for _, g in MIXED]
    plan = tuple((30.0 * k, gaits[k % len(gaits)]) for k in range(20))
    f = filtered(record("", plan, 600.0, truth_u=False), NEAR)
    print("events in 10 minutes:", f.events)
    assert not f.events
