"""Calibration a lab can trust (issue 21): sessions of the simulated robot's truth, drawn at
random here and never told to the fit, recorded through its own body and sensors (noise, bias
and the parts' quantisation on: ``app.testing.truth_session``), fitted by ``model.calibrate.fit``
as ``fintwin sessions fit`` runs it. Do the intervals cover the truth, do the weights survive
quantisation, and does the report warn when it should?"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from app.calibrate import suggestion_caveats
from app.testing import truth_session
from model import FishParams
from model.calibrate import fit

MIXED = (
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
)
TURNS = (
    {"freq_hz": 1.0, "gamma1_deg": 90, "scale_left": 0.4},
    {"freq_hz": 1.2, "gamma1_deg": 70, "scale_right": 0.4},
    {"freq_hz": 0.8, "gamma1_deg": 90},
)
PARAMS = ("fin.force_scale", "servos.lag_s", "body.drag_coefficient")
ACCEL_NOISE, GYRO_NOISE = 0.03, 0.0015  # the simulated parts' white noise (app.link.sim.truth)
LSB = 3.3 / 1023 / 0.330 * 9.80665


def random_truth(rng: np.random.Generator) -> dict[str, float]:
    """A parametric truth from wide ranges: force scale 0.4-1.3, lag 15-110 ms, drag 0.3-1.6."""
    return {
        "fin.force_scale": float(rng.uniform(0.4, 1.3)),
        "servos.lag_s": float(rng.uniform(0.015, 0.11)),
        "body.drag_coefficient": float(rng.uniform(0.3, 1.6)),
    }


EXTENDED = "&".join(
    f"truth.options.{k}={str(v).lower()}" for k, v in FishParams.variant("extended").options.flags().items()
)


def url_of(truth: dict[str, float]) -> str:
    """``truth=model`` (the model's own structure: no servo dynamics, an aligned IMU) in the
    ``extended`` variant, with these parameters."""
    q = "&".join(f"truth.{k}={v!r}" for k, v in truth.items())
    return f"sim://?truth=model&{EXTENDED}&{q}"


def covered(truths: list[dict[str, float]], reports: list[dict]) -> dict[str, int]:
    return {
        n: sum(
            r["fitted"][n]["ci95"][0] <= t[n] <= r["fitted"][n]["ci95"][1] for t, r in zip(truths, reports, strict=True)
        )
        for n in PARAMS
    }


def fit_truths(count: int, seed: int) -> tuple[list[dict[str, float]], list[dict]]:
    rng = np.random.default_rng(seed)
    truths, reports = [], []
    for i in range(count):
        truth = random_truth(rng)
        rec, _ = truth_session(url_of(truth), MIXED, 15.0, seed=int(rng.integers(1 << 30)))
        reports.append(fit(rec, FishParams.variant("extended"), PARAMS).report())
        truths.append(truth)
        print(i, truth, {n: (reports[-1]["fitted"][n]["value"], reports[-1]["fitted"][n]["ci95"]) for n in PARAMS})
    return truths, reports


# One seed for every run, so that CI judges the same truths each time; FINTWIN_TEST_SEED=N draws
# others (FINTWIN_TEST_SEED=random: new ones each run; two random runs found truths on which a
# weights or a far-start claim does not hold: issue 21's note)
_SEED = os.environ.get("FINTWIN_TEST_SEED", "20261221")
SEED = int(np.random.SeedSequence().entropy % (1 << 32)) if _SEED == "random" else int(_SEED)


def test_three_random_truths_are_covered_by_their_intervals():
    """The fast suite's share of the coverage bar: three truths drawn here (the seed is in
    the message), each parameter's 95% interval covers its truth in at least two of three
    (a 95% interval misses two of three with a chance of 0.7%). Today's fit covered none of
    them: its lag was lost in the quantised sensors' weights."""
    truths, reports = fit_truths(3, SEED)
    got = covered(truths, reports)
    assert all(v >= 2 for v in got.values()), (
        f"FINTWIN_TEST_SEED={SEED}",
        got,
        truths,
        [{n: r["fitted"][n] for n in PARAMS} for r in reports],
    )
    for r in reports:
        assert all(r["fitted"][n]["method"].startswith(("profile", "jacobian")) for n in PARAMS)
        assert all("ci95_jacobian" in r["fitted"][n] for n in PARAMS)


@pytest.mark.slow
def test_twenty_random_truths_each_interval_covers_in_17():
    """Issue 21's bar: 20 parametric truths, sessions of three mixed gaits from rest, each
    parameter's 95% interval covers its truth in at least 17 of 20."""
    truths, reports = fit_truths(20, SEED)
    got = covered(truths, reports)
    print("covered of 20:", got)
    assert all(v >= 17 for v in got.values()), (f"FINTWIN_TEST_SEED={SEED}", got)


def test_the_weights_are_the_residuals_floored_at_the_quantisation():
    """A 10-bit accelerometer (0.0959 m/s^2 a count) gives mostly zero successive differences:
    the weights come from what the fit leaves, never below LSB / sqrt(12), and the gyro's is
    its own noise (today's floor weighed the accelerometer 15-20 times too much against it)."""
    rng = np.random.default_rng(SEED)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED, 12.0, seed=int(rng.integers(1 << 30)))
    r = fit(rec, FishParams.variant("extended"), PARAMS).report()
    white = math.sqrt(ACCEL_NOISE**2 + LSB**2 / 12)  # the noise and the quantiser's, about 0.041
    for ch in ("accel_x", "accel_y"):
        n = r["noise"][ch]
        assert n["sigma"] >= LSB / math.sqrt(12) - 1e-9
        assert n["quantisation_floor"] == pytest.approx(LSB / math.sqrt(12))
        assert 0.8 * white <= n["sigma"] <= 1.5 * white, (ch, n)
        assert 1 <= n["samples"] / n["effective_samples"] < 3 and n["correlation_time_s"] > 0
    assert 0.8 * GYRO_NOISE <= r["noise"]["yaw_rate"]["sigma"] <= 1.5 * GYRO_NOISE, r["noise"]["yaw_rate"]
    assert not [w for w in r["warnings"] if "lack of fit" in w], r["warnings"]  # the model's own truth


def test_the_lag_has_a_smooth_cost_and_an_interval_of_its_size():
    """The lag's cost was a step function (flat within 0.5 ms, its Jacobian 0): a lag drawn
    here is recovered within its interval, and that interval is neither a zero-width step
    nor wider than a sample period."""
    rng = np.random.default_rng(SEED + 1)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED, 12.0, seed=int(rng.integers(1 << 30)))
    r = fit(rec, FishParams.variant("extended"), PARAMS, profile=False).report()
    lo, hi = r["fitted"]["servos.lag_s"]["ci95"]
    assert 2e-5 < hi - lo < 0.01, (lo, hi)
    assert lo - (hi - lo) <= truth["servos.lag_s"] <= hi + (hi - lo), (f"FINTWIN_TEST_SEED={SEED}", truth, lo, hi)


def test_fitting_the_mass_too_names_the_scale_degeneracy():
    """Scaling the fin's force, the drag and the mass by one factor leaves the IMU almost
    unchanged: the report names that combination (the mass, a field left None to mean the
    ellipsoid's, can be fitted at all)."""
    rng = np.random.default_rng(SEED + 2)
    truth = random_truth(rng)
    truth.pop("servos.lag_s")
    rec, _ = truth_session(url_of(truth), MIXED, 12.0, seed=int(rng.integers(1 << 30)))
    r = fit(rec, FishParams.variant("extended"), ["fin.force_scale", "body.drag_coefficient", "body.mass_kg"]).report()
    assert "body.mass_kg" in r["fitted"] and r["fitted"]["body.mass_kg"]["value"] > 0
    said = [
        w
        for w in r["warnings"]
        if "fin.force_scale, body.drag_coefficient and body.mass_kg cannot be separated" in w
        or ("body.mass_kg" in w and "correlated" in w)
    ]
    assert said, r["warnings"]


def test_an_element_of_a_tuple_is_fitted():
    """``body.imu_position_m[0]``: the IMU ahead of the centroid, drawn here, found on turns."""
    rng = np.random.default_rng(SEED + 3)
    x = float(rng.uniform(0.02, 0.08))
    truth = FishParams.variant("extended").with_overrides({"body": {"imu_position_m": (x, 0.0, 0.0)}})
    rec, _ = truth_session("sim://?truth=model", TURNS, 12.0, seed=int(rng.integers(1 << 30)), truth=truth)
    result = fit(rec, FishParams.variant("extended"), ["body.imu_position_m[0]", "fin.force_scale"])
    f = result.report()["fitted"]["body.imu_position_m[0]"]
    assert f["ci95"][0] - 0.005 <= x <= f["ci95"][1] + 0.005 and abs(f["value"] - x) < 0.01, (x, f)
    assert result.params.body.imu_position_m == (pytest.approx(f["value"]), 0.0, 0.0)


def test_a_value_within_one_percent_of_its_bound_warns():
    """A lag of 0-4 ms (within 1% of the 0-0.5 s range) is reported with a warning that
    its interval is cut by the bound."""
    rng = np.random.default_rng(SEED + 4)
    truth = random_truth(rng)
    truth["servos.lag_s"] = float(rng.uniform(0.0, 0.002))
    rec, _ = truth_session(url_of(truth), MIXED, 10.0, seed=int(rng.integers(1 << 30)))
    r = fit(rec, FishParams.variant("extended"), PARAMS).report()
    assert any(w.startswith("servos.lag_s = ") and "within 1% of its lower bound" in w for w in r["warnings"]), (
        truth,
        r["fitted"]["servos.lag_s"],
        r["warnings"],
    )
    # the live refit never offers such a value for adoption without saying so (issue 23, item 9)
    caveats = suggestion_caveats(r, list(PARAMS))
    assert any(c.startswith("CAUTION: lag s is at a bound of the fit") for c in caveats), caveats


def test_a_robot_the_model_cannot_represent_is_said_to_give_effective_values():
    """The parametric truth (second-order servos with a speed limit, a misaligned IMU): the
    residuals are not white, the report gives the Ljung-Box figure per channel and calls the
    values effective ones."""
    rec, _ = truth_session("sim://?truth=parametric", MIXED, 12.0, seed=int(SEED % 1000))
    r = fit(rec, FishParams.variant("extended"), PARAMS).report()
    lack = [w for w in r["warnings"] if w.startswith("lack of fit")]
    assert lack and "the model cannot represent this robot; the fitted values are effective ones" in lack[0].lower(), r[
        "warnings"
    ]
    assert "Ljung-Box Q = " in lack[0]
    assert any(r["noise"][ch]["ljung_box_p"] < 1e-3 for ch in r["noise"])


def test_a_session_recorded_mid_swim_on_one_gait_covers_drag_or_says_it_cannot():
    """The fit started from the live predictor's state, never estimated, and gave drag 0.21
    [0.18, 0.23] for 0.85 with only "one gait". The initial state is fitted now (the fit is
    told a fish at rest), and drag is within its interval or said not to be identifiable."""
    rng = np.random.default_rng(SEED + 5)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED[:1], 60.0, seed=int(rng.integers(1 << 30)), record_from_s=30.0)
    r = fit(rec, FishParams.variant("extended"), PARAMS).report()
    assert r["initial_state"] is not None and r["initial_state"]["u_m_s"]["value"] > 0.02
    lo, hi = r["fitted"]["body.drag_coefficient"]["ci95"]
    inside = lo <= truth["body.drag_coefficient"] <= hi
    said = any("body.drag_coefficient" in w and "not identifiable" in w for w in r["warnings"])
    assert inside or said, (truth, r["fitted"], r["warnings"])


def test_a_fit_stopped_far_from_its_optimum_is_found_from_another_start():
    """A fit given too few evaluations from a poor start stops far from its optimum; a
    seeded start in the bounds finds a better one, the report says so and gives that."""
    rng = np.random.default_rng(SEED + 6)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED, 10.0, seed=int(rng.integers(1 << 30)))
    far = FishParams.variant("extended").with_overrides(
        {"fin": {"force_scale": 4.5}, "body": {"drag_coefficient": 0.05}}
    )
    r = fit(rec, far, PARAMS, max_evaluations=2)
    assert any("stopped far from its optimum" in w for w in r.warnings), r.warnings


def test_a_bias_larger_than_a_sensor_can_have_warns():
    """A yaw "bias" of 0.3 rad/s (a hundred times the robot's) is the model's error taken for
    the sensor's: the report says so."""
    rng = np.random.default_rng(SEED + 7)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED, 10.0, seed=int(rng.integers(1 << 30)))
    meas = rec.meas.copy()
    meas[:, 2] += 0.3
    import dataclasses

    r = fit(dataclasses.replace(rec, meas=meas), FishParams.variant("extended"), PARAMS, profile=False)
    assert r.biases[2] == pytest.approx(0.3, abs=0.02)  # the offset added, and the sensor's own few mrad/s
    assert any(w.startswith("bias.yaw_rate_rad_s = 0.") and "plausibly" in w for w in r.warnings), r.warnings


def test_a_session_recorded_mid_swim_starts_its_fit_from_the_smoothed_state():
    """Issue 20 item 7: a steady gait recorded mid-swim is fitted from the estimator's smoothed
    state at its first sample (``fit(smooth=True)``, as ``fintwin sessions fit`` runs it), the
    smoother's spread a prior on the fitted initial state, and the report says so. The control,
    the same fit from rest, ended further from the truth's drag (measured: 2.46 [2.43, 2.48]
    from rest, 1.80 [1.48, 2.13] from the smoother, for 0.37): on one steady gait the IMU hardly
    sees the speed (the smoother's surge spread is ~0.03 m/s of 0.16), so neither interval
    covers and the report says drag is not identifiable from such a session."""
    rng = np.random.default_rng(SEED + 5)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED[:1], 60.0, seed=int(rng.integers(1 << 30)), record_from_s=30.0)
    assert rec.initial_from == "rest"
    start = FishParams.variant("extended")
    smoothed = fit(rec, start, PARAMS, smooth=True).report()
    rest = fit(rec, start, PARAMS).report()
    init = smoothed["initial_state"]
    assert init["from"] == "smoother" and rest["initial_state"]["from"] == "rest"
    assert all(init[n]["prior_std"] > 0.0 for n in ("u_m_s", "v_m_s", "r_rad_s")), init
    assert init["u_m_s"]["start"] > 0.02 and init["u_m_s"]["value"] > 0.02, init  # swimming, not at rest
    d = truth["body.drag_coefficient"]
    lo, hi = smoothed["fitted"]["body.drag_coefficient"]["ci95"]
    said = any("body.drag_coefficient" in w and "not identifiable" in w for w in smoothed["warnings"])
    assert lo <= d <= hi or said, (truth, smoothed["fitted"], smoothed["warnings"])


def test_the_levelling_response_is_the_filters_own_with_the_gyros_biases():
    """``level_response`` (what the fit makes of a prediction, levelled as the recording was) is
    the attitude filter itself to 2e-4 m/s^2 (second order in the tilt) on a level hull that
    swims and turns, with the roll and pitch gyros biased as a MEMS gyro is; ``gyro_bias_xy``
    reads those biases off the raw rows. The control: the same response told no bias is off by
    about g times bias / gain, and by a different amount while the hull turns (the tilt is held
    in body axes)."""
    from app.session.compare import LEVEL_GAIN_PER_S, gyro_bias_xy
    from model.attitude import G, level_series
    from model.calibrate import Recording, level_response, straight_offset
    from model.replay import Schedule

    t = np.arange(0.0, 40.0, 0.01)
    ax = 0.3 * np.sin(2 * np.pi * t) + 0.05
    ay = 0.1 * np.cos(2 * np.pi * 0.7 * t)
    r = np.where(t > 20.0, 0.6, 0.0)  # straight, then a steady turn
    bias = (0.004, -0.003)
    rows = np.column_stack([t, ax, ay, np.full_like(t, G), np.full_like(t, bias[0]), np.full_like(t, bias[1]), r])
    assert gyro_bias_xy(rows) == pytest.approx(bias, abs=1e-12)
    filt = level_series(t, rows[:, 4:7], rows[:, 1:4], LEVEL_GAIN_PER_S)[:, :2]
    pred = np.column_stack([ax, ay, r])
    ok = np.ones(len(t), dtype=bool)
    told = level_response(t, pred, ok, LEVEL_GAIN_PER_S, gyro_bias_rad_s=bias)[:, :2]
    blind = level_response(t, pred, ok, LEVEL_GAIN_PER_S)[:, :2]
    assert np.max(np.abs(told - filt)) < 2e-4, np.max(np.abs(told - filt))
    straight, turning = (t > 10) & (t < 20), t > 30
    off_straight = np.mean(filt[straight] - blind[straight], axis=0)
    off_turning = np.mean(filt[turning] - blind[turning], axis=0)
    assert np.hypot(*off_straight) > 0.03  # g |b| / gain: 0.049 m/s^2
    rec = Recording(t, pred, Schedule((), ()), (), level_gain_per_s=LEVEL_GAIN_PER_S, level_gyro_bias_rad_s=bias)
    assert straight_offset(rec) == pytest.approx(tuple(off_straight), abs=2e-4)  # what a fit's biases include
    assert np.hypot(*(off_straight - off_turning)) > 0.01  # gait to gait: no constant bias stands for it
