"""The fin's added mass is momentum-consistent, and the servos' lag is a delay of the fins: tests
from the physics (cycle means integrated exactly, segment by segment), not from numbers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model import DEG, FishParams, Gait, Options, simulate, simulate_batch
from model.hydro import gait_loads
from model.stepper import Stepper

EXTENDED = FishParams.variant("extended")
NO_FIN_AM = dataclasses.replace(EXTENDED, options=dataclasses.replace(EXTENDED.options, fin_added_mass=False))


def cycle_mean(f, gait: Gait, n: int = 48):
    """The mean of f(phase) over a cycle: Gauss-Legendre inside each stroke segment, where the
    motion is smooth, so the integral is exact to rounding."""
    edges = [0.0, *gait.boundaries(), 1.0]
    x, w = np.polynomial.legendre.leggauss(n)
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=False):
        if b > a:
            total = total + np.tensordot(0.5 * (b - a) * w, f(0.5 * (b - a) * x + 0.5 * (b + a)), axes=(0, 0))
    return total


gaits = st.builds(
    lambda f, pw, rec, g0, span, bp, br, sl, sr, plane: Gait(
        freq_hz=f,
        tr_pwr=pw,
        tr_rec=min(rec, 1 - pw),
        gamma0_rad=g0 * DEG,
        gamma1_rad=(g0 + span) * DEG,
        beta_pwr_rad=bp * DEG,
        beta_rec_rad=br * DEG,
        scale_left=sl,
        scale_right=sr,
        stroke_plane_rad=plane * DEG,
    ),
    st.floats(0.2, 1.5),
    st.floats(0.15, 0.6),
    st.floats(0.15, 0.6),
    st.floats(-30, 10),
    st.floats(10, 60),
    st.floats(40, 90),
    st.floats(-20, 20),
    st.floats(0.5, 1.0),
    st.floats(0.5, 1.0),
    st.floats(0, 90),
)
velocities = st.tuples(st.floats(0.0, 0.4), st.floats(-0.05, 0.05), st.floats(-0.3, 0.3))


def added_mass_loads(gait, phase, u, v, r):
    """The plate's acceleration reaction alone: the loads with it, less the loads without."""
    on, off = gait_loads(EXTENDED, gait, phase, u, v, r), gait_loads(NO_FIN_AM, gait, phase, u, v, r)
    return np.stack(
        [
            on.X_N - off.X_N,
            on.Y_N - off.Y_N,
            on.Z_N - off.Z_N,
            on.K_Nm - off.K_Nm,
            on.M_Nm - off.M_Nm,
            on.N_Nm - off.N_Nm,
        ],
        axis=-1,
    )


@settings(max_examples=40, deadline=None, derandomize=True)
@given(gait=gaits, vel=velocities)
def test_the_added_mass_force_and_moment_average_to_zero_over_any_cycle(gait, vel):
    mean = cycle_mean(lambda ph: added_mass_loads(gait, ph, *vel), gait)
    np.testing.assert_allclose(mean, 0.0, atol=1e-6)


def test_the_added_mass_acts_within_the_cycle():
    """Zero on average is not zero: the reaction is the thrust peak at a stroke's start and the
    drag peak at its end (the paper's measured troughs)."""
    peak = np.abs(added_mass_loads(Gait(), np.linspace(0, 1, 2001), 0.1, 0.0, 0.0)[:, 0]).max()
    assert peak > 0.05


@settings(max_examples=40, deadline=None, derandomize=True)
@given(gait=gaits, u=st.floats(0.0, 0.4), params=st.sampled_from(["paper", "extended"]))
def test_useful_power_never_exceeds_the_power_the_fins_put_into_the_water(gait, u, params):
    """Froude: thrust times speed, on average, is at most what the servos spend on the water."""
    p = FishParams.variant(params)

    def both(ph):
        loads = gait_loads(p, gait, ph, u)
        return np.stack([loads.X_N, loads.left.power_W + loads.right.power_W], axis=-1)

    thrust, power = cycle_mean(both, gait)
    assert thrust * u <= power + 1e-9


def test_the_default_gaits_froude_efficiency_is_a_rowing_fins():
    """At its own steady speed the default extended gait turns 10-30% of its power into thrust
    power (rowing fins in the literature: 0.1-0.3); the added mass that gave free thrust gave ~0.8."""
    u = simulate(Gait(), EXTENDED, 40.0).summary.mean_speed_m_s

    def both(ph):
        loads = gait_loads(EXTENDED, Gait(), ph, u)
        return np.stack([loads.X_N, loads.left.power_W + loads.right.power_W], axis=-1)

    thrust, power = cycle_mean(both, Gait())
    assert 0.1 <= thrust * u / power <= 0.3


# --- the servos' lag ------------------------------------------------------------------------------
def with_lag(params: FishParams, lag_s: float) -> FishParams:
    return dataclasses.replace(params, servos=dataclasses.replace(params.servos, lag_s=lag_s))


@pytest.mark.parametrize("variant", ["paper", "extended"])
def test_a_lag_delays_the_whole_run(variant):
    """From rest, the fins hold the gait's first pose for lag_s and then row: the run is the
    unlagged one, later by lag_s (exactly, for a lag of whole steps)."""
    base = FishParams.variant(variant)
    lag = 0.06
    a = simulate(Gait(), base, 3.0)
    b = simulate(Gait(), with_lag(base, lag), 3.0)
    shift = round(lag / base.numerics.dt_s)
    np.testing.assert_allclose(b.data[shift:, 2:], a.data[:-shift, 2:], atol=1e-9)
    assert np.all(b["u_m_s"][:shift] == 0.0) and np.all(b["gamma_left_rad"][:shift] == 0.0)


def test_a_lag_between_steps_is_exact_too():
    a = simulate(Gait(), EXTENDED, 2.0, sample_dt_s=0.01)
    b = simulate(Gait(), with_lag(EXTENDED, 0.0425), 2.0425, sample_dt_s=0.01)
    t = np.arange(0.5, 1.9, 0.01)
    # the position: smooth enough to interpolate between samples (the speed has kinks at the strokes)
    np.testing.assert_allclose(np.interp(t + 0.0425, b["t_s"], b["x_m"]), np.interp(t, a["t_s"], a["x_m"]), atol=2e-5)


def test_the_batch_and_the_stepper_lag_alike():
    lagged = with_lag(EXTENDED, 0.05)
    one = simulate(Gait(freq_hz=0.8), lagged, 2.0)
    batch = simulate_batch([Gait(), Gait(freq_hz=0.8)], [EXTENDED, lagged], 2.0)
    np.testing.assert_allclose(batch.trajectory(1).data, one.data, atol=1e-12)
    st_lag, st_late = Stepper(lagged), Stepper(EXTENDED)
    st_lag.schedule(Gait(freq_hz=0.8), 0.2)  # commanded at 0.2 s: the fins start at 0.25 s
    st_late.schedule(Gait(freq_hz=0.8), 0.25)
    for t in np.arange(0.01, 2.0, 0.01):
        a, b = st_lag.advance(t), st_late.advance(t)
        assert a["u_m_s"] == pytest.approx(b["u_m_s"], abs=1e-12)


def test_the_stepper_follows_the_reported_phase_behind_by_the_lag():
    """The robot reports the commanded phase; a lagged model's fins are lag_s behind it, and
    following that report never drags the model's phase back."""
    lagged = with_lag(EXTENDED, 0.1)
    st_ = Stepper(lagged)
    st_.schedule(Gait(), 0.0)
    for k in range(1, 300):
        t = k * 0.01
        st_.advance(t, phase=t % 1.0)
    assert st_.resyncs == 0
    assert st_.phase == pytest.approx((2.99 - 0.1) % 1.0, abs=2e-3)


def test_lag_is_a_model_parameter_with_a_range():
    from model import ParameterError

    assert FishParams.variant_with("paper", {"servos": {"lag_s": 0.04}}).servos.lag_s == 0.04
    with pytest.raises(ParameterError, match="lag_s"):
        FishParams.variant_with("paper", {"servos": {"lag_s": -0.1}})
    assert math.isclose(FishParams().servos.lag_s, 0.0)


def test_paper_has_no_fin_added_mass():
    assert not Options.paper().fin_added_mass and Options.extended().fin_added_mass
