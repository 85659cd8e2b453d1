"""The simulated robot's parametric truth (``truth=parametric``; the MuJoCo truth, the default, is
tests/test_sim_mujoco.py's): set from its URL, and not the model (its servos respond as real
ones do, its IMU is mounted misaligned), unless it is asked to be exactly the model. These tests
name ``truth=parametric``: they check its exact parameters."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.link.sim.options import SimOptionError, SimOptions
from app.link.sim.truth import MISALIGNMENT_DEG, ServoFish, ServoResponse, TruthFish
from model import FishParams, Gait
from model.stepper import Stepper


def test_the_truth_takes_its_parameters_from_the_url_by_the_same_names_as_set():
    o = SimOptions.from_url(
        "sim://?truth=model&truth.fin.force_scale=0.6&truth.servos.lag_s=0.06"
        "&truth.body.drag_coefficient=0.9&truth.options.body_drag=true"
    )
    p = o.truth_params
    assert p.fin.force_scale == 0.6 and p.servos.lag_s == 0.06 and p.body.drag_coefficient == 0.9
    assert p.options.body_drag and not p.options.fin_added_mass  # on top of truth=model
    d = SimOptions.from_url("sim://?truth=parametric&truth.fin.force_scale=0.5").truth_params
    assert d.fin.force_scale == 0.5 and d.options.fin_added_mass and d.servos.lag_s == 0.04  # on parametric


@pytest.mark.parametrize(
    "url, says",
    [
        ("sim://?truth.fin.force_scale=-1", "truth.fin.force_scale"),
        ("sim://?truth.fin.colour=red", "is not a field of Fin"),
        ("sim://?truth.servos.lag_s=abc", "must be a number"),
        ("sim://?truth.tail=1", "SECTION.FIELD"),
        ("sim://?truth=parametric&servo_rate_dps=1", "servo_rate_dps=1 must be within"),
        ("sim://?truth=default&servo_response=1", "applies to truth=parametric or truth=model"),
    ],
)
def test_a_bad_truth_is_refused_with_the_reason(url, says):
    with pytest.raises(SimOptionError, match=says):
        SimOptions.from_url(url)


def test_truth_model_is_exactly_the_model():
    o = SimOptions.from_url("sim://?truth=model")
    assert o.truth_params == FishParams() and o.servo is None and not o.misaligned
    truth, model = TruthFish(o.truth_params, 1, False), Stepper(FishParams())
    truth.schedule(Gait(), 0.1)
    model.schedule(Gait(), 0.1)
    for t in np.arange(0.01, 2.0, 0.01):
        assert truth.sense(t)[0] == model.advance(t).accel_m_s2[0]


def test_the_parametric_truth_has_real_servos_and_a_misaligned_imu():
    o = SimOptions.from_url("sim://?truth=parametric")
    assert o.servo == ServoResponse() and o.misaligned
    assert SimOptions.from_url("sim://?truth=parametric&servo_response=0&imu_mount=0").servo is None


def test_real_servos_lag_and_never_turn_faster_than_their_limit():
    servo = ServoResponse(hz=6.0, zeta=0.8, rate_dps=300.0)
    fish = ServoFish(FishParams(), servo)
    fish.schedule(Gait(), 0.0)
    sweep, rates, times = [], [], []
    for t in np.arange(0.001, 3.0, 0.001):
        fish.advance(t)
        sweep.append(fish._srv[1, 0])
        rates.append(fish._srv[1, 1])
        times.append(t)
    rates = np.abs(rates)
    assert rates.max() <= math.radians(300.0) + 1e-9  # the rate limit holds ...
    assert rates.max() > 0.99 * math.radians(300.0)  # ... and binds for this gait
    # the last cycle against the command (90 deg at 2.3 s): the servo stops at its travel, and later
    sweep, times = np.array(sweep), np.array(times)
    last = times >= 2.0
    assert sweep[last].max() <= math.radians(90.0) + 1e-12
    reached = times[last][np.argmax(sweep[last] > 0.95 * math.radians(90.0))]
    assert reached - 2.3 > 0.01


def test_a_misaligned_imu_reads_gravity_on_its_own_axes():
    o = SimOptions.from_url("sim://?truth=parametric&noise=0&servo_response=0")
    fish = TruthFish(o.truth_params, 1, False, None, misaligned=True)
    ax, ay, az, gx, gy, gz = fish.sense(0.5)  # at rest
    expected = Rotation.from_euler("xyz", MISALIGNMENT_DEG, degrees=True).inv().apply([0, 0, 9.81])
    np.testing.assert_allclose((ax, ay, az), expected, atol=1e-9)
    assert abs(ax) > 0.2  # gravity leaks into forward acceleration
