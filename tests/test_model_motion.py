"""Trajectories: symmetry, turning, rest, coasting, convergence, batch == singles, backends."""

import dataclasses
import math

import numpy as np
import pytest

from model import DEG, FishParams, Gait, Numerics, Options, ParameterError, State, simulate, simulate_batch
from model.pack import block_size
from model.stepper import Hold, Stepper


def with_numerics(params, **kw):
    return dataclasses.replace(params, numerics=Numerics(**kw))


@pytest.mark.parametrize("variant", ["paper", "extended"])
def test_mirror_symmetric_gait_swims_straight(variant):
    traj = simulate(Gait(), FishParams.variant(variant), 5.0)
    assert np.max(np.abs(traj["y_m"])) < 1e-12
    assert np.max(np.abs(traj["psi_rad"])) < 1e-12
    assert np.max(np.abs(traj["Y_N"])) < 1e-12 and np.max(np.abs(traj["N_Nm"])) < 1e-12
    assert traj["x_m"][-1] > 0.3 and traj.summary.mean_speed_m_s > 0.05


def test_one_fin_scaled_down_turns_toward_its_side():
    # the right fin rows less: the left fin's thrust turns the fish to the right (psi < 0)
    traj = simulate(Gait(scale_right=0.4), FishParams.variant("extended"), 6.0)
    assert traj["psi_rad"][-1] < -0.1
    assert traj["y_m"][-1] < 0
    mirror = simulate(Gait(scale_left=0.4), FishParams.variant("extended"), 6.0)
    assert mirror["psi_rad"][-1] == pytest.approx(-traj["psi_rad"][-1], rel=1e-9)


@pytest.mark.parametrize("variant", ["paper", "extended"])
def test_a_fish_at_rest_with_still_fins_stays_at_rest(variant):
    s = Stepper(FishParams.variant(variant))
    s.schedule(Hold((0.0, 0.3, -0.4, 0.0, -0.3, -0.4)), 0.0)
    for k in range(1, 200):
        p = s.advance(k * 0.01)
    assert s.state == State()
    assert p.accel_m_s2 == (0.0, 0.0, 9.81) and p.gyro_rad_s == (0.0, 0.0, 0.0)


def test_a_coasting_fish_with_drag_slows_monotonically():
    s = Stepper(FishParams.variant("extended"), state=State(u_m_s=0.3))
    speeds = [s.advance(k * 0.02)["u_m_s"] for k in range(1, 400)]
    assert all(b < a for a, b in zip(speeds, speeds[1:], strict=False))
    assert speeds[-1] > 0 and speeds[-1] < 0.3 * 0.5


def test_paper_variant_coasts_on_the_fins_friction_only():
    # no body drag in `paper`, and zero fin force when still: a coasting fish keeps its speed
    s = Stepper(FishParams(), state=State(u_m_s=0.2))
    assert s.advance(5.0)["u_m_s"] == pytest.approx(0.2, rel=1e-12)


def test_a_turning_gait_of_the_paper_model_ends_in_one_of_two_motions_by_its_start():
    # docs/model.md: without body drag the paper's fish keeps a memory of how it began
    gait = Gait(freq_hz=1.0, gamma1_rad=60 * DEG, scale_left=0.5)
    spin = simulate(gait, FishParams(), 60.0, sample_dt_s=0.01)
    swim = simulate(gait, FishParams(), 60.0, sample_dt_s=0.01, initial=State(u_m_s=0.22, r_rad_s=0.47))
    last = slice(-500, None)  # the last 5 s: five beats
    assert abs(np.mean(spin["u_m_s"][last])) < 0.02 and np.mean(spin["r_rad_s"][last]) == pytest.approx(0.43, abs=0.02)
    assert np.mean(swim["u_m_s"][last]) == pytest.approx(0.11, abs=0.02) and abs(np.mean(swim["r_rad_s"][last])) < 0.02
    # with body drag the same two starts end in the same motion
    ends = [
        simulate(gait, FishParams.variant("extended"), 60.0, sample_dt_s=0.01, initial=s)["u_m_s"][last].mean()
        for s in (State(), State(u_m_s=0.22, r_rad_s=0.47))
    ]
    assert ends[0] == pytest.approx(ends[1], abs=1e-3)


def extended_smooth_cn() -> FishParams:
    p = FishParams.variant("extended")
    return dataclasses.replace(p, options=dataclasses.replace(p.options, smooth_cn=True))


@pytest.mark.parametrize(
    ("params", "ratio"),
    [(FishParams.variant("paper"), 12), (extended_smooth_cn(), 12), (FishParams.variant("extended"), 2)],
    ids=["paper", "extended-smooth-cn", "extended"],
)
def test_time_step_converges_at_second_order(params, ratio):
    # 4 ms -> 1 ms: 16 for second order (phase boundaries are exact). But the paper's normal-
    # force law jumps at 45 degrees of attack (eq 18), a jump in the state, which fixed steps
    # cross at first order whatever the method (RK4 too): `extended`, which keeps that law and
    # whose fins cross it under load, converges at about 1.4 here (2.7 over 4x), and at second
    # order with the smooth law; `paper`'s fins on this gait converge at second order all the same
    ref = simulate(Gait(), with_numerics(params, dt_s=1e-4, method="rk4"), 3.0)
    errs = []
    for dt in (4e-3, 2e-3, 1e-3):
        t = simulate(Gait(), with_numerics(params, dt_s=dt), 3.0)
        errs.append(abs(t["u_m_s"][-1] - ref["u_m_s"][-1]))
    assert errs[2] < errs[1] < errs[0]
    assert errs[0] / errs[2] > ratio


@pytest.mark.parametrize("variant", ["paper", "extended"])
def test_defaults_match_a_converged_run_within_one_percent(variant):
    base = FishParams.variant(variant)
    ref = simulate(Gait(), with_numerics(base, dt_s=2.5e-4, n_elements=64, method="rk4"), 10.0).summary
    run = simulate(Gait(), base, 10.0).summary
    assert run.mean_speed_m_s == pytest.approx(ref.mean_speed_m_s, rel=0.01)
    assert run.peak_thrust_N == pytest.approx(ref.peak_thrust_N, rel=0.01)


@pytest.mark.parametrize("variant", ["paper", "extended"])
def test_elements_converge(variant):
    # Gauss-Legendre on the span; the integrand has kinks (|v_n| v_n, eq 18's jump), so the
    # convergence is not monotone, but 8 elements are within 0.1% and 64 within 0.01%.
    base = FishParams.variant(variant)
    speed = {n: simulate(Gait(), with_numerics(base, n_elements=n), 4.0)["u_m_s"][-1] for n in (4, 8, 64, 256)}
    err = {n: abs(speed[n] / speed[256] - 1) for n in (4, 8, 64)}
    assert err[4] < 2e-3 and err[8] < 1e-3 and err[64] < 1e-4 and err[64] < err[4]


def gait_set():
    return [
        Gait(),
        Gait(freq_hz=0.7, tr_pwr=0.4, tr_rec=0.4),
        Gait(scale_right=0.5),
        Gait(gamma0_rad=-10 * DEG, gamma1_rad=70 * DEG, beta_rec_rad=10 * DEG),
        Gait(tr_pwr=0.5, tr_rec=0.5),
        Gait(stroke_plane_rad=math.pi / 2, beta_pwr_rad=45 * DEG),
    ]


@pytest.mark.parametrize("sample_dt_s", [0.01, None])
@pytest.mark.parametrize("method", ["rk2", "rk4", "euler"])
def test_batch_equals_singles(method, sample_dt_s):
    # the batch runs in blocks of lanes and reuses the kinematics of a step's last stage and a
    # sample's poses; a single run does neither: to the last bit the same, servo lag or not
    gaits = gait_set() * 3
    params = [
        with_numerics(FishParams.variant("paper" if i % 2 else "extended"), method=method).with_overrides(
            {"servos": {"lag_s": 0.05 * (i % 3 == 0)}}
        )
        for i in range(len(gaits))
    ]
    assert block_size(len(gaits)) > 1  # (the lanes are in play, however many threads)
    batch = simulate_batch(gaits, params, 3.0, sample_dt_s=sample_dt_s)
    for i, (g, p) in enumerate(zip(gaits, params, strict=True)):
        single = simulate(g, p, 3.0, sample_dt_s=sample_dt_s)
        np.testing.assert_array_equal(batch.data[i], single.data)
        assert batch.summaries[i] == single.summary


def test_numpy_and_numba_give_the_same_numbers():
    gaits = gait_set()
    params = [FishParams.variant("paper" if i % 2 else "extended") for i in range(len(gaits))]
    fast = simulate_batch(gaits, params, 2.0, sample_dt_s=0.01, backend="numba")
    slow = simulate_batch(gaits, params, 2.0, sample_dt_s=0.01, backend="numpy")
    np.testing.assert_allclose(fast.data, slow.data, rtol=1e-9, atol=1e-12)


def test_stepper_in_10_ms_steps_equals_simulate():
    g, p = Gait(scale_right=0.7), FishParams.variant("extended")
    traj = simulate(g, p, 2.0, sample_dt_s=0.01)
    s = Stepper(p)
    s.schedule(g, 0.0)
    rows = [s.predict().row] + [s.advance(k * 0.01).row for k in range(1, 201)]
    np.testing.assert_allclose(np.array(rows), traj.data, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(("dt_s", "sample_dt_s"), [(2.5e-3, 1e-3), (1e-3, 2.5e-3), (2.5e-3, 0.01), (4e-3, 0.01)])
def test_samples_fall_exactly_their_interval_apart_whatever_the_step(dt_s, sample_dt_s):
    # the step shrinks to divide the interval (a 1 ms series is not sampled every 2.5 ms) and
    # the run is the one the live stepper makes in those intervals
    p = with_numerics(FishParams.variant("extended"), dt_s=dt_s)
    g = Gait(scale_right=0.7)
    traj = simulate(g, p, 0.5, sample_dt_s=sample_dt_s)
    n = round(0.5 / sample_dt_s)
    np.testing.assert_allclose(traj["t_s"], np.arange(n + 1) * sample_dt_s, rtol=0, atol=1e-12)
    s = Stepper(p)
    s.schedule(g, 0.0)
    rows = [s.predict().row] + [s.advance(k * sample_dt_s).row for k in range(1, n + 1)]
    np.testing.assert_allclose(np.array(rows), traj.data, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("bad", [0.0, -0.01, math.nan, math.inf])
def test_a_sample_interval_that_is_no_time_is_refused(bad):
    with pytest.raises(ParameterError, match="sample_dt_s"):
        simulate(Gait(), FishParams(), 1.0, sample_dt_s=bad)


def test_stepper_changes_gait_at_the_scheduled_time_and_phase_zero():
    s = Stepper(FishParams())
    s.schedule(Gait(), 0.0)
    s.advance(1.50)
    fast = Gait(freq_hz=1.5, tr_pwr=0.4, tr_rec=0.4)
    s.schedule(fast, 2.0)  # the robot acked it for its next cycle boundary, t = 2 s
    s.advance(1.99)
    assert s.motion == Gait()
    s.advance(2.01)
    assert s.motion == fast
    assert s.phase == pytest.approx(0.01 * 1.5, abs=1e-9)


def test_stepper_aligns_to_the_reported_phase():
    s = Stepper(FishParams())
    s.schedule(Gait(), 0.0)
    s.advance(0.5, phase=0.5)
    assert s.resyncs == 0
    s.advance(0.6, phase=0.7)  # the robot is 0.1 of a cycle ahead: take its phase
    assert s.phase == pytest.approx(0.7) and s.resyncs == 1
    s.advance(0.61, phase=0.7105)  # within the reporting resolution: keep the model's
    assert s.resyncs == 1


def test_stepper_restarts_when_the_robot_clock_goes_back():
    s = Stepper(FishParams())
    s.schedule(Gait(), 0.0)
    s.advance(3.0)
    assert s.state.u_m_s > 0
    s.advance(0.5)
    assert s.t_s == 0.5 and s.state.u_m_s == 0.0


def test_imu_model_reads_gravity_and_the_turn():
    g = Gait(scale_right=0.5)
    traj = simulate(g, FishParams.variant("extended"), 4.0)
    np.testing.assert_allclose(traj["imu_az_m_s2"], 9.81)
    np.testing.assert_allclose(traj["imu_gz_rad_s"], traj["r_rad_s"])
    # IMU at the CG: f_x = du/dt - v r, f_y = dv/dt + u r
    np.testing.assert_allclose(traj["imu_ax_m_s2"], traj["du_dt_m_s2"] - traj["v_m_s"] * traj["r_rad_s"], atol=1e-15)
    np.testing.assert_allclose(traj["imu_ay_m_s2"], traj["dv_dt_m_s2"] + traj["u_m_s"] * traj["r_rad_s"], atol=1e-15)


def test_eq_28_is_reported_beside_the_dynamic_acceleration():
    traj = simulate(Gait(), FishParams(), 2.0)
    m_b = 1000 * math.pi / 6 * 0.245 * 0.096**2
    np.testing.assert_allclose(traj["quasi_static_accel_m_s2"], traj["X_N"] / m_b)
    # the dynamic du/dt includes the added mass (here eq 5's 2 m_b): three times smaller at rest
    assert traj["du_dt_m_s2"][0] == pytest.approx(traj["X_N"][0] / (3 * m_b))


def test_fin_added_mass_adds_the_acceleration_reaction():
    smooth = Options(smooth_stroke=True)
    with_am = Options(smooth_stroke=True, fin_added_mass=True)
    a = simulate(Gait(), FishParams(options=smooth), 3.0)
    b = simulate(Gait(), FishParams(options=with_am), 3.0)
    # the plate's acceleration reaction: a thrust peak at the stroke's start and a drag peak at its end
    assert b["X_N"].max() > a["X_N"].max() and b["X_N"].min() < a["X_N"].min() - 0.05
    assert np.all(np.isfinite(b.data))


def test_summary_has_the_cli_fields():
    s = simulate(Gait(), FishParams(), 3.0).summary.to_dict()
    for key in (
        "mean_speed_m_s",
        "final_speed_m_s",
        "peak_thrust_N",
        "peak_accel_m_s2",
        "final_x_m",
        "final_y_m",
        "final_heading_deg",
        "variant",
    ):
        assert key in s
    assert s["variant"] == "paper" and s["cycles"] == 3
    assert simulate(Gait(), FishParams(), 0.5).summary.mean_speed_m_s is None


def test_the_compiled_kernels_are_cached_by_everything_they_are_made_of():
    # numba keys its cache on a function's own file: an edit of _layout.py (the slots) or of
    # backend.py (the injected helpers) alone would run stale machine code, in the kernels and
    # in the simulated robot's truth, which calls them
    numba = pytest.importorskip("numba")
    import hashlib
    from pathlib import Path

    import app.link.sim.truth as truth
    from model import backend

    if "CACHE_LOCATOR_CLASSES" not in vars(numba.core.config):
        pytest.skip("this numba has no NUMBA_CACHE_LOCATOR_CLASSES")
    before = numba.core.config.CACHE_LOCATOR_CLASSES
    K = backend.kernels("numba")
    assert numba.core.config.CACHE_LOCATOR_CLASSES == before  # put back
    here = Path(backend.__file__)
    parts = [here.with_name(f"{part}.py") for part in ("_kernels_physics", "_kernels_stepping", "_kernels_drivers")]
    own = [f for f in vars(K).values() if hasattr(f, "_cache") and Path(f.py_func.__code__.co_filename) in parts]
    assert {Path(f.py_func.__code__.co_filename) for f in own} == set(parts)  # each part's kernels, cached
    assert len(own) > 20

    def digest(*files):
        return hashlib.sha256(b"".join(Path(f).read_bytes() for f in files)).digest()

    made_of = [*parts, *(here.with_name(n) for n in ("_layout.py", "_kernel_env.py", "backend.py"))]
    assert {f._cache._impl.locator.get_source_stamp() for f in own} == {digest(*made_of)}
    assert truth._drive._cache._impl.locator.get_source_stamp() == digest(*made_of, truth.__file__)
