"""Blade-element loads: exact limits, the paper's eqs 21-27 as special cases, signs, symmetry."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model import DEG, Fin, FishParams, Gait, Numerics, Options
from model.hydro import fin_loads, gait_loads
from model.servos import fin_axes
from model.study import stroke_study

RHO, C, S = 1000.0, 0.05, 0.09


def root_at_pivot(n_elements=8, quadrature="gauss", **opts):
    """L = S: the plate starts at the pivot (the exact limit of docs/model.md)."""
    return FishParams(
        fin=Fin(pivot_to_tip_m=S),
        options=Options(**opts),
        numerics=Numerics(n_elements=n_elements, quadrature=quadrature),
    )


def power(params, omega, u=0.0, gamma=0.0):
    """Both fins in the power stroke (beta = 90 deg) at sweep gamma turning at omega."""
    left = fin_loads(params, "left", 0.0, gamma, -90 * DEG, omega, u)
    right = fin_loads(params, "right", 0.0, -gamma, -90 * DEG, -omega, u)
    return left, right


def test_exact_limit_normal_force_on_a_plate_rowing_from_rest():
    # u = 0, gamma = 0, beta = 90, L = S: alpha = 90 deg everywhere, Cn = 1.1,
    # X = rho 1.1 c omega^2 S^3 / 3 for the two fins (docs/model.md)
    omega = 5.0
    left, right = power(root_at_pivot(), omega)
    X = left.force_N[0] + right.force_N[0]
    assert X == pytest.approx(RHO * 1.1 * C * omega**2 * S**3 / 3, rel=1e-12)
    assert left.force_N[1] + right.force_N[1] == pytest.approx(0.0, abs=1e-15)


def test_exact_limit_chordwise_friction_in_the_recovery_from_rest():
    # beta = 0, gamma = 0, u = 0, L = S: only chordwise Blasius friction, v_c = -omega s:
    # X = -2 * 1/2 rho c 1.328 sqrt(nu) omega^1.5 S^2 / 2 (a drag)
    omega, nu = 4.0, 1e-6
    params = root_at_pivot()
    left = fin_loads(params, "left", 0.0, 0.0, 0.0, -omega)
    right = fin_loads(params, "right", 0.0, 0.0, 0.0, omega)
    X = left.force_N[0] + right.force_N[0]
    assert X == pytest.approx(-RHO * C * 1.328 * math.sqrt(nu) * omega**1.5 * S**2 / 2, rel=1e-12)
    assert left.normal_N == pytest.approx(0.0, abs=1e-18)


@pytest.mark.parametrize("n", [4, 8, 16, 32])
def test_midpoint_elements_converge_to_the_exact_limit_at_second_order(n):
    omega = 5.0
    exact = RHO * 1.1 * C * omega**2 * S**3 / 3
    X = sum(f.force_N[0] for f in power(root_at_pivot(n, "midpoint"), omega))
    # midpoint rule on s^2: relative error exactly 1 / (4 n^2)
    assert (exact - X) / exact == pytest.approx(1.0 / (4 * n * n), rel=1e-9)


@pytest.mark.parametrize("speed", [0.0, 0.05, 0.1, 0.2])
@pytest.mark.parametrize("gamma_deg", [0.0, 20.0, 45.0, 70.0, 89.0])
def test_power_stroke_is_eq_21(speed, gamma_deg):
    p, g = FishParams(), gamma_deg * DEG
    left, right = power(p, 5.0, speed, g)
    Fn, Fs = left.normal_N, abs(left.spanwise_N)
    assert left.force_N[0] == pytest.approx(Fn * math.cos(g) - Fs * math.sin(g), rel=1e-12, abs=1e-15)
    # lateral: the force on each fin points outward, sigma (Fn sin g + Fs cos g), and the two
    # cancel (eq 22 corrected; the paper's -sigma is the force on the water)
    assert left.force_N[1] == pytest.approx(Fn * math.sin(g) + Fs * math.cos(g), rel=1e-12, abs=1e-15)
    assert right.force_N[1] == pytest.approx(-left.force_N[1], rel=1e-12, abs=1e-15)
    assert right.force_N[0] == pytest.approx(left.force_N[0], rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("speed", [0.05, 0.1, 0.2])
@pytest.mark.parametrize("gamma_deg", [10.0, 45.0, 80.0])
def test_recovery_stroke_is_eq_24_with_the_sign_slip_fixed(speed, gamma_deg):
    p, g = FishParams(), gamma_deg * DEG
    left = fin_loads(p, "left", 0.0, g, 0.0, -3.0, speed)
    Fc, Fs = abs(left.chordwise_N), abs(left.spanwise_N)
    assert left.force_N[0] == pytest.approx(-(Fc * math.cos(g) + Fs * math.sin(g)), rel=1e-12)
    assert left.force_N[0] < 0


@pytest.mark.parametrize("gamma_deg", [-60.0, -20.0, 20.0, 60.0])
def test_spanwise_friction_is_always_a_drag(gamma_deg):
    # a plate held still (omega = 0) edge-on to the flow at any sweep: only friction acts
    p, g = FishParams(options=Options(idle_blade_elements=True)), gamma_deg * DEG
    left = fin_loads(p, "left", 0.0, g, 0.0, 0.0, 0.2, stroking=False)
    Fs = abs(left.spanwise_N)
    es, _, _ = fin_axes(1.0, 0.0, g, 0.0)
    assert -left.spanwise_N * es[0] == pytest.approx(-Fs * abs(math.sin(g)), rel=1e-12)


def test_mirror_symmetric_fins_give_no_lateral_force_and_no_yaw():
    p = FishParams()
    phases = np.linspace(0, 1, 101)
    for speed in (0.0, 0.1):
        loads = gait_loads(p, Gait(), phases, speed)
        assert np.max(np.abs(loads.Y_N)) < 1e-12
        assert np.max(np.abs(loads.N_Nm)) < 1e-12


def test_right_fin_thrust_turns_the_fish_left():
    # eq 23's sign: a fin at y = sigma d pushing forward turns the fish away from its own side
    p = FishParams()
    _, right = power(p, 5.0)
    assert right.force_N[0] > 0 and right.moment_Nm[2] > 0
    left, _ = power(p, 5.0)
    assert left.moment_Nm[2] < 0


def test_idles_carry_no_force_in_paper_and_blade_elements_when_extended():
    p = FishParams()
    idle = 0.35  # between tr_pwr = 0.3 and the recovery's start
    assert gait_loads(p, Gait(), idle, 0.15).X_N == 0.0
    ext = FishParams(options=Options(idle_blade_elements=True))
    assert gait_loads(ext, Gait(), idle, 0.15).X_N < 0  # the held fin meets the flow: drag


def test_plate_normal_and_chord_follow_the_frames():
    # n = sin(b) e_p + cos(b) z; c_hat = cos(b) e_p - sin(b) z, e_p = (-cos g, -sigma sin g, 0)
    for sigma in (1.0, -1.0):
        for g in (0.0, 0.4, 1.2):
            for b in (0.0, 0.5, math.pi / 2):
                es, n, c = fin_axes(sigma, 0.0, sigma * g, -b)
                ep = np.array([-math.cos(g), -sigma * math.sin(g), 0.0])
                z = np.array([0.0, 0.0, 1.0])
                np.testing.assert_allclose(es, [-math.sin(g), sigma * math.cos(g), 0.0], atol=1e-12)
                np.testing.assert_allclose(n, math.sin(b) * ep + math.cos(b) * z, atol=1e-12)
                np.testing.assert_allclose(c, math.cos(b) * ep - math.sin(b) * z, atol=1e-12)


def test_study_reproduces_the_papers_trends():
    tab = stroke_study(FishParams(), Gait(), "power", (0.0, 0.1, 0.2)).columns
    at = lambda v, g: tab["alpha_deg"][(tab["speed_m_s"] == v) & (np.isclose(tab["gamma_deg"], g))][0]  # noqa
    assert at(0.1, 0.0) == pytest.approx(90.0)  # alpha = 90 at gamma = 0
    assert at(0.2, 40.0) < at(0.2, 10.0) < 90.0  # and falls as gamma grows (Fig. 2a)
    assert at(0.2, 40.0) < at(0.1, 40.0)  # more at higher speed
    fx0 = tab["Fx_N"][(tab["speed_m_s"] == 0.0) & (tab["gamma_deg"] == 0.0)][0]
    fx2 = tab["Fx_N"][(tab["speed_m_s"] == 0.2) & (tab["gamma_deg"] == 0.0)][0]
    assert fx0 > fx2 > 0  # thrust falls with swimming speed
    rec = stroke_study(FishParams(), Gait(), "recovery", (0.1,)).columns
    assert np.all(rec["Fx_N"] <= 0)  # the recovery only costs


angle = st.floats(-math.pi / 2, math.pi / 2, allow_nan=False)
speed = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    th1=angle,
    th2=angle,
    th3=angle,
    rate=st.floats(-20, 20),
    u=speed,
    v=speed,
    r=st.floats(-5, 5),
    smooth_cn=st.booleans(),
    side=st.sampled_from(["left", "right"]),
)
def test_loads_are_finite_for_any_orientation_and_motion(th1, th2, th3, rate, u, v, r, smooth_cn, side):
    p = FishParams(options=Options(smooth_cn=smooth_cn, chord_friction=True, fin_added_mass=True))
    f = fin_loads(p, side, th1, th2, th3, rate, u, v, r, theta2_ddot_rad_s2=rate * 3)
    assert np.all(np.isfinite(f.force_N)) and np.all(np.isfinite(f.moment_Nm))


def test_zero_velocity_and_the_cn_discontinuity_give_no_nan():
    p = FishParams()
    still = fin_loads(p, "left", 0.0, 0.3, -0.5, 0.0, 0.0)
    assert np.all(still.force_N == 0.0)
    # |v_n| = sqrt(v_s^2 + v_c^2) exactly: alpha = pi/4 on every element (both Cn branches meet)
    g = math.pi / 4
    f = fin_loads(p, "left", 0.0, g, -math.pi / 2, 0.0, 0.3)
    assert np.all(np.isfinite(f.force_N))
