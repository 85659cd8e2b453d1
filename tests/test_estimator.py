"""The estimator (model/estimator.py) against a truth that is the model itself with other
parameters, a push or a fault, sensed with white noise, a bias and the parts' quantisation
drawn here. Model level: no app, no clock but the robot's."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import pytest

from model import DEG, FishParams, Gait, State, simulate
from model import _layout as L
from model.estimator import (
    ACCEL_LSB_M_S2,
    GYRO_LSB_RAD_S,
    Estimator,
    EstimatorNoise,
    FaultDetector,
    Innovation,
    nis_band,
    nis_windows,
)
from model.stepper import Hold, Stepper

EXT = FishParams.variant("extended")
DT = 0.01
# the truth here is the model with constant biases: the filter for it (the default noise model
# is the default robot's, whose levelled accelerometer's offset moves with the gait)
EXACT = EstimatorNoise(accel_bias_walk_m2_s5=1e-6)


def with_force_scale(p: FishParams, k: float) -> FishParams:
    return dataclasses.replace(p, fin=dataclasses.replace(p.fin, force_scale=k))


@dataclass
class Segment:
    """The truth swims ``motion`` for ``duration_s`` with ``params``; ``push_m_s`` is added to
    its surge at the segment's start (a hand)."""

    motion: Gait | Hold
    duration_s: float
    params: FishParams = EXT
    push_m_s: float = 0.0
    new_motion: bool = True  # False: the same gait goes on (a push or a fault mid-gait)


@dataclass
class Run:
    t: np.ndarray
    phase: np.ndarray  # NaN while the robot runs no gait
    truth: np.ndarray  # (samples, channels) of the model's OUT_NAMES
    imu: np.ndarray  # (samples, 3): ax, ay, gz as sensed
    switches: list[tuple[float, Gait | Hold]]

    def col(self, name: str) -> np.ndarray:
        return self.truth[:, L.OUT[name]]


def with_kicks(segments: list[Segment], every_s: float, noise: EstimatorNoise, seed: int) -> list[Segment]:
    """The segments cut every ``every_s``, the surge kicked at each cut by the velocity that the
    filter's unmodelled surge force would give over that time (N(0, q_u every_s)): a truth drawn
    from the filter's own process model, as a consistency test needs (the model alone has no
    process noise, and a filter with q_u > 0 is then cautious)."""
    rng = np.random.default_rng(seed)
    out = []
    for seg in segments:
        n = max(1, int(round(seg.duration_s / every_s)))
        for i in range(n):
            d = seg.duration_s / n
            kick = float(rng.normal(0.0, math.sqrt(noise.surge_accel_m2_s3 * every_s))) if i or out else 0.0
            out.append(
                Segment(
                    seg.motion,
                    d,
                    seg.params,
                    seg.push_m_s + kick if i == 0 else kick,
                    seg.new_motion if i == 0 else False,
                )
            )
    return out


def truth_run(
    segments: list[Segment],
    seed: int = 1,
    accel_bias=(0.0, 0.0),
    gyro_bias=0.0,
    noise: EstimatorNoise | None = None,
    dt: float = DT,
) -> Run:
    """The truth through its segments, sampled every ``dt``; at a boundary where a new motion
    begins the new segment's first sample is kept (the robot reports the new gait's phase 0
    there, and the stepper predicts with the new motion), else the previous one's last."""
    noise = noise or EstimatorNoise()
    rows, switches = [], []
    state, phase, t0 = State(), 0.0, 0.0
    for seg in segments:
        if seg.new_motion:
            switches.append((t0, seg.motion))
            phase = 0.0
        if seg.push_m_s:
            state = dataclasses.replace(state, u_m_s=state.u_m_s + seg.push_m_s)
        if isinstance(seg.motion, Gait):
            tr = simulate(seg.motion, seg.params, seg.duration_s, sample_dt_s=dt, initial=state, initial_phase=phase)
            data = tr.data.copy()
            phase = float(data[-1, L.OUT["phase"]])
        else:
            s = Stepper(seg.params, state=state)
            s.schedule(seg.motion, 0.0)
            n = int(round(seg.duration_s / dt))
            data = np.array([s.advance(k * dt).row if k else s.predict().row for k in range(n + 1)])
            data[:, L.OUT["phase"]] = np.nan
        data[:, 0] += t0
        if rows and seg.new_motion:
            rows[-1] = rows[-1][:-1]
        rows.append(data if not rows or seg.new_motion else data[1:])
        state = State(*(float(data[-1, L.OUT[n]]) for n in L.STATE_NAMES))
        t0 = float(data[-1, 0])
    truth = np.concatenate(rows)
    rng = np.random.default_rng(seed)
    clean = truth[:, [L.O_IMU_AX, L.O_IMU_AY, L.O_IMU_GZ]]
    imu = clean + np.array([accel_bias[0], accel_bias[1], gyro_bias])
    imu[:, :2] += rng.normal(0.0, noise.accel_noise_m_s2, (len(truth), 2))
    imu[:, 2] += rng.normal(0.0, noise.gyro_noise_rad_s, len(truth))
    imu[:, :2] = np.round(imu[:, :2] / ACCEL_LSB_M_S2) * ACCEL_LSB_M_S2
    imu[:, 2] = np.round(imu[:, 2] / GYRO_LSB_RAD_S) * GYRO_LSB_RAD_S
    phase_col = truth[:, L.OUT["phase"]]
    return Run(truth[:, 0], phase_col, truth, imu, switches)


@dataclass
class Filtered:
    est: np.ndarray  # (samples, n) means
    std: np.ndarray
    speed: np.ndarray
    speed_std: np.ndarray
    open_loop_u: np.ndarray
    innovations: list[Innovation]
    estimator: Estimator


def run_filter(
    run: Run,
    params: FishParams = EXT,
    noise: EstimatorNoise | None = None,
    *,
    fixes: tuple[float, float] | None = None,
    seed: int = 7,
    **kw,
) -> Filtered:
    """The estimator (and the open-loop stepper beside it) through the run's IMU samples;
    ``fixes``: position fixes every ``fixes[0]`` s with ``fixes[1]`` m of noise."""
    est = Estimator(params, noise or EXACT, **{"disturbances": False, **kw})  # the truth is the model: none unmodelled
    open_loop = Stepper(params)
    rng = np.random.default_rng(seed)
    pending = list(run.switches)
    next_fix = fixes[0] if fixes else math.inf
    means, stds, speed, speed_std, ol, inns = [], [], [], [], [], []
    for k, t in enumerate(run.t):
        while pending and pending[0][0] <= t:
            t_sw, motion = pending.pop(0)
            est.schedule(motion, t_sw)
            open_loop.schedule(motion, t_sw)
        ph = None if math.isnan(run.phase[k]) else float(run.phase[k])
        while fixes and next_fix <= t + 1e-12:
            i = min(int(round(next_fix / DT)), len(run.t) - 1)
            # the truth's position at the fix's time (interpolated between samples)
            xi = np.interp(next_fix, run.t, run.col("x_m"))
            yi = np.interp(next_fix, run.t, run.col("y_m"))
            del i
            est.predict_to(next_fix)
            est.update_position(xi + rng.normal(0, fixes[1]), yi + rng.normal(0, fixes[1]), fixes[1])
            next_fix += fixes[0]
        if k == 0:
            est.predict_to(t, ph)
            inn = None
        else:
            inn = est.update_imu(t, *run.imu[k], phase=ph)
            inns.append(inn)
        ol.append(open_loop.advance(t, ph)["u_m_s"])
        e = est.state
        means.append(est.mean)
        stds.append(est.std)
        speed.append(e.speed_m_s)
        speed_std.append(e.speed_std_m_s)
    return Filtered(np.array(means), np.array(stds), np.array(speed), np.array(speed_std), np.array(ol), inns, est)


def tolerance(u: np.ndarray) -> np.ndarray:
    return np.maximum(0.1 * np.abs(u), 0.01)


# ------------------------------------------------------------------------------------------
def test_a_push_is_followed_within_a_second_and_the_open_loop_is_not():
    gait = Gait()
    run = truth_run(
        [Segment(gait, 15.0), Segment(gait, 8.0, push_m_s=0.1, new_motion=False)],
        accel_bias=(0.03, -0.02),
        gyro_bias=0.002,
    )
    f = run_filter(run)
    u = run.col("u_m_s")
    i_push = int(np.searchsorted(run.t, 15.0 + 1e-9))
    err = np.abs(f.est[:, 0] - u)
    after = run.t >= 16.0
    recovered = np.flatnonzero(err[i_push:] <= tolerance(u[i_push:]))
    # the first instant from which it stays within the tolerance
    bad = np.flatnonzero(err[i_push:] > tolerance(u[i_push:]))
    t_in = run.t[i_push + bad[-1] + 1] - 15.0 if bad.size else 0.0
    assert recovered.size
    assert np.all(err[after] <= tolerance(u[after])), f"estimated surge within tolerance after {t_in:.2f} s"
    ol_err = np.abs(f.open_loop_u - u)
    assert ol_err[int(np.searchsorted(run.t, 16.0))] > tolerance(u)[int(np.searchsorted(run.t, 16.0))]
    print(
        f"push: within 10% / 0.01 m/s after {t_in:.2f} s; open loop off by "
        f"{ol_err[int(np.searchsorted(run.t, 16.0))]:.3f} m/s at 1 s"
    )


def test_biases_in_the_truth_are_estimated():
    bias = (0.08, -0.05, 0.004)
    run = truth_run(
        [Segment(Gait(), 20.0), Segment(Gait(scale_right=0.6), 20.0)], accel_bias=bias[:2], gyro_bias=bias[2], seed=3
    )
    f = run_filter(run)
    end = f.est[-1, 6:9]
    sd = f.std[-1, 6:9]
    start_sd = EstimatorNoise().initial_std(9, disturbances=False)[6:9]
    assert np.all(np.abs(end - bias) <= 3 * sd + 1e-12), (end, sd)
    assert np.all(np.abs(end - bias) < [0.01, 0.01, 0.0005])
    assert np.all(sd < 0.1 * start_sd)
    print(f"biases {end} +- {sd} (truth {bias})")


MIXED = [
    Gait(),
    Gait(scale_right=0.6),
    Gait(freq_hz=1.3, gamma1_rad=60 * DEG),
    Gait(scale_left=0.7),
    Gait(freq_hz=0.8, tr_pwr=0.35),
]


def mixed_run(minutes: float, seed: int, params: FishParams = EXT, kicks_s: float | None = None) -> Run:
    segs, t, i = [], 0.0, 0
    rng = np.random.default_rng(seed)
    while t < minutes * 60 - 1e-9:
        d = float(rng.uniform(15.0, 30.0))
        d = min(d, minutes * 60 - t)
        segs.append(Segment(MIXED[i % len(MIXED)], d, params))
        t += d
        i += 1
    if kicks_s:
        segs = with_kicks(segs, kicks_s, EstimatorNoise(), seed)
    return truth_run(segs, seed=seed, accel_bias=(0.04, -0.03), gyro_bias=0.003)


def consistency(run: Run) -> tuple[float, float, np.ndarray, list[float], Filtered]:
    f = run_filter(run)
    t = np.array([x.t_s for x in f.innovations])
    nis = np.array([x.nis for x in f.innovations])
    windows = nis_windows(t, nis, 10.0, dof=3)
    inside = float(np.mean([w.inside for w in windows]))
    truth_speed = np.hypot(run.col("u_m_s"), run.col("v_m_s"))
    settled = run.t >= 5.0
    cover = float(np.mean(np.abs(f.speed - truth_speed)[settled] <= 2 * f.speed_std[settled]))
    per_channel = np.array([x.nis_channels for x in f.innovations]).mean(axis=0)
    return inside, cover, per_channel, [round(w.mean_nis, 2) for w in windows], f


def test_consistency_over_three_minutes_of_mixed_gaits():
    # the truth swims with the unmodelled surge force the filter assumes (kicks every 0.5 s)
    inside, cover, per_channel, means, f = consistency(mixed_run(3.0, seed=11, kicks_s=0.5))
    print(
        f"NIS inside its 95% band in {inside:.0%} of {len(means)} windows; speed within 2 sigma "
        f"{cover:.1%} of the time; mean NIS per channel {per_channel.round(3)}; {means}"
    )
    assert inside >= 0.9
    assert cover >= 0.9
    det = FaultDetector()
    assert [e for x in f.innovations for e in det.consume(x)] == []


def test_on_the_model_itself_the_filter_is_cautious():
    # no unmodelled force at all: the speed is inside its band nearly always, the NIS a little low
    inside, cover, per_channel, means, _ = consistency(mixed_run(3.0, seed=11))
    print(
        f"(no kicks) NIS inside its 95% band in {inside:.0%} of {len(means)} windows; speed within 2 sigma "
        f"{cover:.1%} of the time; mean NIS per channel {per_channel.round(3)}; {means}"
    )
    assert cover >= 0.95 and inside >= 0.8
    assert 0.97 < per_channel[0] < 1.03 and 0.97 < per_channel[1] < 1.03 and 0.85 < per_channel[2] < 1.0


def test_nis_band_is_chi_square():
    lo, hi = nis_band(1000, 3)
    assert lo < 3 < hi and hi - lo == pytest.approx(2 * 1.96 * math.sqrt(6000) / 1000, rel=0.02)


def fault_run(seconds: float, t_fault: float | None, seed: int = 5) -> Run:
    if t_fault is None:
        return truth_run([Segment(Gait(), seconds)], seed=seed, accel_bias=(0.02, 0.01), gyro_bias=-0.001)
    return truth_run(
        [Segment(Gait(), t_fault), Segment(Gait(), seconds - t_fault, with_force_scale(EXT, 0.5), new_motion=False)],
        seed=seed,
        accel_bias=(0.02, 0.01),
        gyro_bias=-0.001,
    )


def test_a_fin_that_pushes_half_as_hard_raises_one_fault_within_three_seconds():
    run = fault_run(40.0, 25.0)
    f = run_filter(run)
    det = FaultDetector()
    events = [e for x in f.innovations for e in det.consume(x)]
    faults = [e for e in events if e.kind == "fault"]
    assert faults and faults[0].t_s >= 25.0, events
    delay = faults[0].t_s - 25.0
    assert delay <= 3.0, events
    assert faults[0].channel in ("accel_x", "gyro_z") and faults[0].causes
    assert len([e for e in faults if e.channel == faults[0].channel]) == 1
    print(f"fault on {faults[0].channel} {delay:.2f} s after the force halved; events {events}")


@pytest.mark.slow
def test_no_fault_in_ten_minutes_of_healthy_swimming():
    run = mixed_run(10.0, seed=21)
    f = run_filter(run)
    det = FaultDetector()
    events = [e for x in f.innovations for e in det.consume(x)]
    assert events == []


def test_the_fault_detector_holds_and_clears():
    det = FaultDetector(window_s=0.0, hold_s=2.0)
    ev = []
    for k in range(500):
        t = k * 0.01
        z = 6.0 if 1.0 <= t < 4.0 else 0.5
        ev += det.consume_values(t, {"accel_x": z, "accel_y": 0.1, "gyro_z": -0.3})
    assert [(e.kind, e.channel) for e in ev] == [("fault", "accel_x")]
    assert ev[0].t_s == pytest.approx(3.0, abs=0.011)
    for k in range(500, 800):
        ev += det.consume_values(k * 0.01, {"accel_x": 0.5})
    assert [(e.kind, e.channel) for e in ev] == [("fault", "accel_x"), ("clear", "accel_x")]
    assert ev[1].t_s == pytest.approx(6.0, abs=0.011)


def test_position_fixes_and_the_smoother_give_the_path_within_two_centimetres():
    run = truth_run(
        [Segment(Gait(), 10.0), Segment(Gait(scale_right=0.6), 10.0)], accel_bias=(0.03, -0.02), gyro_bias=0.002, seed=9
    )
    f = run_filter(run, fixes=(1 / 30, 0.005), record=True)
    sm = f.estimator.smooth()
    x_true = np.interp(sm.t_s, run.t, run.col("x_m"))
    y_true = np.interp(sm.t_s, run.t, run.col("y_m"))
    rms = math.sqrt(np.mean((sm["x_m"] - x_true) ** 2 + (sm["y_m"] - y_true) ** 2))
    rms_filter = math.sqrt(np.mean((f.est[:, 3] - run.col("x_m")) ** 2 + (f.est[:, 4] - run.col("y_m")) ** 2))
    u_true = np.interp(sm.t_s, run.t, run.col("u_m_s"))
    u_rms = math.sqrt(np.mean((sm["u_m_s"] - u_true) ** 2))
    print(
        f"path RMS smoothed {rms * 1000:.1f} mm, filtered {rms_filter * 1000:.1f} mm; surge RMS smoothed "
        f"{u_rms * 1000:.1f} mm/s"
    )
    assert rms < 0.02 and rms <= rms_filter
    # without fixes X, Y and psi are not observable from the IMU: their variance only grows
    g = run_filter(run)
    assert g.std[-1, 3] > 1.2 * g.std[500, 3] and g.std[-1, 5] > g.std[500, 5] and g.std[-1, 3] > 5 * f.std[-1, 3]


def test_state_is_kept_across_a_stop_a_new_gait_and_a_profile_switch():
    est = Estimator(EXT, disturbances=False)
    est.schedule(Gait(), 0.0)
    est.predict_to(5.0, 0.0)
    before = est.state
    est.schedule(Hold.neutral(), 5.0)
    est.predict_to(5.01)
    assert est.state.u_m_s == pytest.approx(before.u_m_s, abs=0.005)
    est.set_params(with_force_scale(EXT, 0.8))
    assert est.params.fin.force_scale == 0.8
    est.schedule(Gait(freq_hz=1.2), 5.02)
    est.predict_to(5.03, 0.0)
    assert est.state.u_m_s == pytest.approx(before.u_m_s, abs=0.03) and est.state.u_m_s > 0.05
    assert est.state.x_m == pytest.approx(before.x_m, abs=0.01)
    est.predict_to(1.0)  # the robot's clock ran backwards: a reboot restarts the filter
    assert est.state.u_m_s == 0.0 and est.resets == 1


def test_the_lanes_step_the_model_as_the_stepper_does():
    # with no noise the sigma points' mean is the stepper's own trajectory to rounding
    est = Estimator(
        EXT,
        EstimatorNoise(
            initial_speed_m_s=1e-9,
            initial_sway_m_s=1e-9,
            initial_yaw_rate_rad_s=1e-9,
            initial_position_m=1e-9,
            initial_heading_rad=1e-9,
            initial_accel_bias_m_s2=1e-9,
            initial_gyro_bias_rad_s=1e-9,
            surge_accel_m2_s3=0.0,
            sway_accel_m2_s3=0.0,
            yaw_accel_rad2_s3=0.0,
            pose_m2_s=0.0,
            heading_rad2_s=0.0,
            accel_bias_walk_m2_s5=0.0,
            gyro_bias_walk_rad2_s3=0.0,
        ),
        disturbances=False,
    )
    s = Stepper(EXT)
    g = Gait(scale_right=0.7)
    for m in (est, s):
        m.schedule(g, 0.1)
    for k in range(1, 301):
        t = k * 0.01
        est.predict_to(t)
        s.advance(t)
    np.testing.assert_allclose(est.mean[:6], s.state.as_array(), rtol=1e-6, atol=1e-9)


def test_a_force_scale_state_tracks_a_weaker_fin():
    run = truth_run([Segment(Gait(), 30.0, with_force_scale(EXT, 0.8))], seed=4)
    u = run.col("u_m_s")
    f = run_filter(run, estimate_force_scale=True)
    k = f.est[-1, 9] * EXT.fin.force_scale
    assert abs(k - 0.8) < 3 * f.std[-1, 9] + 0.02
    fixed = run_filter(run)
    last = run.t >= 20.0
    err = np.abs(f.est[last, 0] - u[last]).max()
    err_fixed = np.abs(fixed.est[last, 0] - u[last]).max()
    print(
        f"force scale {k:.3f} +- {f.std[-1, 9]:.3f} (truth 0.8); surge error {err:.4f} m/s, "
        f"{err_fixed:.4f} without the force scale in the state"
    )
    assert err < tolerance(u[last]).min() < err_fixed


def settle_time(run: Run, est_u: np.ndarray, t_from: float) -> float:
    """From ``t_from``, the time after which the estimated surge stays within 10% (or 0.01 m/s)."""
    u = run.col("u_m_s")
    i0 = int(np.searchsorted(run.t, t_from - 1e-9))
    bad = np.flatnonzero(np.abs(est_u[i0:] - u[i0:]) > tolerance(u[i0:]))
    return 0.0 if not bad.size else float(run.t[i0 + bad[-1] + 1] - t_from) if i0 + bad[-1] + 1 < len(u) else math.inf


def profile_switch(run: Run, biases) -> tuple[float, float]:
    est = Estimator(FishParams(), EXACT, disturbances=False)  # `paper`: no body drag, a faster fish
    ol = Stepper(FishParams())
    est.schedule(Gait(), 0.0)
    ol.schedule(Gait(), 0.0)
    est_u, ol_u = [], []
    for k, t in enumerate(run.t):
        if t >= 15.0 and est.params is not EXT:
            # a fitted profile: its model and (if given) the biases the fit measured
            est.set_params(EXT, biases=biases, biases_std=(0.005, 0.005, 0.0005))
            ol.set_params(EXT)
        ph = float(run.phase[k])
        if k:
            est.update_imu(t, *run.imu[k], phase=ph)
        est_u.append(est.state.u_m_s)
        ol_u.append(ol.advance(t, ph)["u_m_s"])
    u = run.col("u_m_s")
    i1 = int(np.searchsorted(run.t, 16.0))
    return settle_time(run, np.array(est_u), 15.0), abs(ol_u[i1] - u[i1])


def test_a_profile_switch_from_paper_to_a_fitted_profile_is_followed_within_a_second():
    run = truth_run([Segment(Gait(), 30.0)], seed=6, accel_bias=(0.02, 0.01))
    t_in, ol_off = profile_switch(run, (0.023, 0.008, 0.0))
    t_no_bias, _ = profile_switch(run, None)
    print(
        f"profile switch: within 10% after {t_in:.2f} s with the profile's biases, {t_no_bias:.2f} s "
        f"without; open loop off by {ol_off:.3f} m/s at 1 s"
    )
    assert t_in <= 1.0 and ol_off > 0.013
    assert t_no_bias <= 6.0  # `paper` explained the IMU with a wrong bias: unlearnt in seconds, not kept


def test_a_stop_and_a_new_gait_keep_what_was_learnt():
    truth = with_force_scale(EXT, 0.8)  # the fins push less than the model says
    run = truth_run(
        [
            Segment(Gait(), 30.0, truth),
            Segment(Hold.neutral(), 2.0, truth),
            Segment(Gait(scale_right=0.7), 10.0, truth),
        ],
        seed=8,
        accel_bias=(0.03, 0.02),
    )
    f = run_filter(run, estimate_force_scale=True)
    t_in = settle_time(run, f.est[:, 0], 32.0)
    u = run.col("u_m_s")
    i1 = int(np.searchsorted(run.t, 33.0))
    new = run.t >= 33.0
    print(
        f"STOP then a new gait: within 10% after {t_in:.2f} s of the new gait (force scale "
        f"{f.est[i1, 9]:.3f}); the open loop up to {np.abs(f.open_loop_u - u)[new].max():.3f} m/s off"
    )
    assert t_in <= 1.0


def test_numpy_and_numba_give_the_same_estimate():
    run = truth_run([Segment(Gait(scale_left=0.8), 0.6)], seed=2, accel_bias=(0.01, 0.0))
    out = []
    for backend in ("numba", "numpy"):
        est = Estimator(EXT, backend=backend, estimate_force_scale=True, disturbances=False)
        est.schedule(run.switches[0][1], 0.0)
        inns = [est.update_imu(t, *run.imu[k], phase=float(run.phase[k])) for k, t in enumerate(run.t) if k]
        out.append((est.mean, est.covariance, [i.nis for i in inns]))
    np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out[0][1], out[1][1], rtol=1e-7, atol=1e-15)
    np.testing.assert_allclose(out[0][2], out[1][2], rtol=1e-7)


def test_a_sample_it_cannot_explain_restarts_it_instead_of_poisoning_it():
    est = Estimator(EXT, disturbances=False)
    est.schedule(Gait(), 0.0)
    est.update_imu(0.01, 0.0, 0.0, 0.0, phase=0.01)
    inn = est.update_imu(0.02, math.nan, 0.0, 0.0, phase=0.02)
    assert not math.isfinite(inn.nis) and est.diverged == 1 and np.all(np.isfinite(est.mean))
    assert math.isfinite(est.update_imu(0.03, 0.1, 0.0, 0.0, phase=0.03).nis)
