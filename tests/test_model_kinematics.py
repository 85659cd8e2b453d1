"""Gait kinematics (eq 27), the [Ry Rz Ry] joint, calibration, and property tests over gaits."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from model import DEG, FishParams, Gait, Options, simulate
from model.gait import kinematics, kinematics_at, phase_at
from model.servos import (
    angles_from_pulses_rad,
    fin_pose_from_joint_angles,
    gait_joint_angles,
    joint_angles_from_orientation,
    orientation,
    pulses_us,
)


def test_rowing_schedule_of_eq_27():
    g = Gait()  # power 0-0.3, idle 0.3-0.4, recovery 0.4-0.9, idle 0.9-1.0
    k = kinematics(g, np.array([0.0, 0.15, 0.3, 0.35, 0.4, 0.65, 0.9, 0.95]))
    np.testing.assert_allclose(k.gamma_rad / DEG, [0, 45, 90, 90, 90, 45, 0, 0], atol=1e-9)
    np.testing.assert_allclose(k.beta_rad / DEG, [90, 90, 0, 0, 0, 0, 90, 90], atol=1e-9)
    omega_pwr = math.pi / 2 / 0.3
    np.testing.assert_allclose(k.gamma_dot_rad_s, [omega_pwr, omega_pwr, 0, 0, -math.pi, -math.pi, 0, 0])
    assert list(k.segment) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert list(k.stroking) == [True, True, False, False, True, True, False, False]


def test_smooth_profile_is_continuous_in_velocity():
    p = FishParams(options=Options(smooth_stroke=True))
    ph = np.array([0.0, 0.3 - 1e-9, 0.3 + 1e-9, 0.4 - 1e-9, 0.4 + 1e-9])
    k = kinematics(Gait(), ph, params=p)
    np.testing.assert_allclose(k.gamma_dot_rad_s, 0.0, atol=1e-6)
    mid = kinematics(Gait(), 0.35, params=p)
    assert 0 < mid.beta_rad / DEG < 90 and mid.beta_dot_rad_s < 0  # feathering over the idle


def test_per_fin_scale_and_time():
    g = Gait(scale_right=0.5)
    right = kinematics_at(g, 0.3, "right")
    assert right.gamma_rad == pytest.approx(45 * DEG)
    assert right.theta2_rad == pytest.approx(-45 * DEG) and right.theta3_rad == pytest.approx(0.0)
    assert phase_at(g, 2.25) == pytest.approx(0.25)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_joint_angles_orientation_round_trip(a, b, c):
    if abs(b) < 1e-3:
        b = 1e-3
    back = joint_angles_from_orientation(orientation(a, b, c))
    np.testing.assert_allclose(back, (a, b, c), atol=1e-9)


def test_gimbal_lock_at_gamma_zero_needs_the_stroke_plane():
    R = orientation(0.4, 0.0, -0.9)
    assert joint_angles_from_orientation(R, stroke_plane_rad=0.4) == pytest.approx((0.4, 0.0, -0.9))
    a, b, c = joint_angles_from_orientation(R)
    assert a + c == pytest.approx(-0.5) and b == 0.0


def test_orientation_is_scipys_intrinsic_yzy():
    R = orientation(0.3, 0.5, -0.7).as_matrix()
    ry = lambda t: Rotation.from_rotvec([0, t, 0]).as_matrix()  # noqa: E731
    rz = lambda t: Rotation.from_rotvec([0, 0, t]).as_matrix()  # noqa: E731
    np.testing.assert_allclose(R, ry(0.3) @ rz(0.5) @ ry(-0.7), atol=1e-12)


@pytest.mark.parametrize("sigma", [1.0, -1.0])
def test_servo_angles_to_fin_pose_and_back(sigma):
    for gamma, beta, plane in ((0.3, 1.2, 0.0), (1.0, 0.0, math.pi / 2)):
        th = gait_joint_angles(sigma, gamma, beta, plane)
        assert fin_pose_from_joint_angles(sigma, *th) == pytest.approx((gamma, beta, plane))


def test_pulse_calibration_round_trip():
    servos = FishParams().servos
    angles = [0.0, 45 * DEG, -90 * DEG, 0.0, -45 * DEG, 90 * DEG]
    pulses = pulses_us(servos, angles)
    assert pulses == pytest.approx([1500, 1750, 1000, 1500, 1250, 2000])
    assert angles_from_pulses_rad(servos, pulses) == pytest.approx(angles)


gaits = st.builds(
    Gait,
    freq_hz=st.floats(0.2, 1.2),
    tr_pwr=st.floats(0.2, 0.5),
    tr_rec=st.floats(0.3, 0.5),
    gamma0_rad=st.floats(-20 * DEG, 10 * DEG),
    gamma1_rad=st.floats(20 * DEG, 80 * DEG),
    beta_pwr_rad=st.floats(0, 90 * DEG),
    beta_rec_rad=st.floats(0, 90 * DEG),
    scale_left=st.floats(0, 1),
    scale_right=st.floats(0, 1),
    stroke_plane_rad=st.floats(0, 90 * DEG),
)


@settings(max_examples=60, deadline=None)
@given(gait=gaits, variant=st.sampled_from(["paper", "extended"]))
def test_any_gait_gives_finite_forces_and_motion(gait, variant):
    traj = simulate(gait, FishParams.variant(variant), 2.0, sample_dt_s=0.005)
    assert np.all(np.isfinite(traj.data))
    assert abs(traj.summary.final_speed_m_s) < 2.0
