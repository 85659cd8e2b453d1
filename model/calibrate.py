"""Calibration: fit the model to a recorded session of its robot.

The session's commands are replayed through the model at the robot's own sample times
(:mod:`model.replay`) and chosen parameters are fitted by bounded least squares
(``scipy.optimize.least_squares``, trust region) to the measured forward and lateral
acceleration and yaw rate, with the IMU's three biases, the levelled channels' settling
transients and (a session begun mid-swim) the initial surge, sway and yaw rate as nuisance
parameters. The weights are iteratively re-estimated from what the fit leaves (each channel's
residual RMS, floored at the quantisation's LSB / sqrt(12), and its correlation time: the
effective number of samples). The lag's derivative is taken in continuous time (d pred / d
lag = -d pred / dt), not by a finite difference that sees the samples as steps. The last
``holdout`` fraction of every gait segment is never fitted: the RMSE there says how well the
fit predicts what it did not see.

The result says how sure it is: 95% intervals from the profile of the cost (a rise of 3.84)
and from the Jacobian, each side the wider, with the method that gave each; the parameters'
correlations; and warnings: a value at or within 1% of its bound, a pair (|r| > 0.95) or a
combination (the force, drag and mass scale) the session cannot separate, a lack of fit (the
residuals not white at the sensors' noise: Ljung-Box per channel; the values are then
effective ones), a fit that stopped far from its optimum (seeded starts found better), a bias
beyond a sensor's, a steady session, an interval wider than the value, a parameter that does
not change the prediction, and what is left (a channel of which the fitted model explains
less than half of the held-out variation). docs/calibration.md says what each means.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import chi2

from model._typing import BoolArray, FloatArray
from model.body import body_constants
from model.errors import ParameterError
from model.estimator import ACCEL_LSB_M_S2, GYRO_LSB_RAD_S, Estimator, EstimatorNoise
from model.params import FishParams, Gait
from model.replay import Schedule, predict
from model.simulate import State

CHANNELS = ("accel_x", "accel_y", "yaw_rate")
DEFAULT_PARAMS = ("fin.force_scale", "servos.lag_s", "body.drag_coefficient")
BIASES = ("bias.accel_x_m_s2", "bias.accel_y_m_s2", "bias.yaw_rate_rad_s")
LSB = (ACCEL_LSB_M_S2, ACCEL_LSB_M_S2, GYRO_LSB_RAD_S)  # m/s^2, m/s^2, rad/s: one count of each channel
QUANTISATION_FLOOR = tuple(q / math.sqrt(12.0) for q in LSB)  # a quantiser's own noise, uniform over a count
NOISE_FLOOR = QUANTISATION_FLOOR  # the name the fit's callers knew
Z95 = 1.959964  # the normal's two-sided 95% point
CHI2_95 = 3.841459  # chi-square, one degree of freedom, 95%: a profile interval's rise
IRLS_PASSES = 3  # reweighting rounds at most (each stops when the weights move < 10%)
MULTI_STARTS = 6  # seeded starts that check the optimum
MULTI_START_STEPS = 6  # evaluations a seeded start is followed for
OPTIMUM_SLACK = 10.0  # a seeded start must beat the fit by this much (and 1%) to count
PROFILE_ROUNDS = 1
TRIMMED_5 = 0.7594  # E[x^2 | |x| < 1.96 s] / s^2 for a normal x
LB_LAGS = 20  # Ljung-Box over 20 lags (0.2 s at 100 Hz)
LACK_TAU = 8.0  # a correlation time above 8 samples is a material one
LACK_RATIO = 1.25  # a residual RMS 25% above the sensor's own noise is a model's error
DEGENERATE_EIGEN = 0.05  # a correlation matrix's eigenvalue below this: a combination not told apart
BIAS_PLAUSIBLE = (1.5, 1.5, 0.175)  # m/s^2, m/s^2, rad/s: ADXL335's 150 mg and L3G4200D's 10 dps zero offsets
SCALE_FAMILY = {
    "fin.force_scale",
    "body.drag_coefficient",
    "body.lateral_drag_coefficient",
    "body.mass_kg",
    "body.yaw_inertia_kg_m2",
}
# Where the common parameters may go during a fit (physical ranges); others: a factor 20 around the start
BOUNDS = {
    "fin.force_scale": (0.02, 5.0),
    "servos.lag_s": (0.0, 0.5),
    "body.drag_coefficient": (0.0, 5.0),
    "body.lateral_drag_coefficient": (0.0, 10.0),
    "fin.chord_m": (0.005, 0.5),
    "fin.span_m": (0.01, 0.5),
    "body.mass_kg": (0.05, 50.0),
    "body.yaw_inertia_kg_m2": (1e-5, 1.0),
}
STEP = {"servos.lag_s": 1e-3}  # finite-difference steps where the default (0.1%) is too small
_G = 9.81  # m/s^2, as model.attitude


class FitError(ValueError):
    """A session or a request that cannot be fitted; the message says why and what to do."""


@dataclass(frozen=True)
class Recording:
    """What a fit needs of a session: the IMU's samples (robot time, forward and lateral
    acceleration, yaw rate), the commands as the robot ran them, and the gait segments (robot
    times) whose ends are held out.

    ``level_gain_per_s``: the forward and lateral channels of ``meas`` were levelled with the
    IMU's own attitude (``model.attitude.level_series``, a complementary filter of this gain;
    None: they are the raw readings). The filter takes a little of the real horizontal
    acceleration for tilt (its low-passed share, about gain / (2 pi f) of a beat at f), so the
    fit passes the prediction through the same filter's response on a level hull
    (:meth:`as_measured`) and compares like with like.

    ``level_gyro_bias_rad_s``: the roll and pitch gyros' biases (x, y) as the recording shows them
    (``app.session.compare.gyro_bias_xy``: their mean rates, which a hull that neither capsizes
    nor somersaults averages to zero). The filter integrates them into a steady tilt of about
    bias / gain, which levelling turns into an offset of g times it on the levelled channels; the
    offset turns with the yaw rate (the tilt is held in body axes), so it differs from gait to
    gait, and a constant accelerometer bias cannot stand for it (on the model's own truth,
    without it: a "lack of fit" and residuals correlated over 0.5 s). The response includes it."""

    t_s: FloatArray
    meas: FloatArray  # (n, 3)
    schedule: Schedule
    segments: tuple[tuple[float, float], ...]
    initial: State = field(default_factory=State)
    level_gain_per_s: float | None = None
    level_gyro_bias_rad_s: tuple[float, float] = (0.0, 0.0)
    # where ``initial`` came from: "rest" (nothing known), "recording" (as recorded: the live
    # predictor's state), "smoother" (:func:`smoothed_start`, which sets ``initial_std`` too: the
    # smoothed surge, sway and yaw rate's standard deviations, the fit's prior on them)
    initial_from: str = "rest"
    initial_std: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.meas.shape != (len(self.t_s), 3):
            raise ValueError("meas must hold three channels per sample")
        if self.initial_std is not None and not all(math.isfinite(s) and s > 0.0 for s in self.initial_std):
            raise ValueError("initial_std must be three standard deviations > 0")

    def as_measured(self, pred: FloatArray) -> FloatArray:
        """A prediction (n, 3: forward and lateral acceleration, yaw rate) as this recording
        measured it: levelled as its ``meas`` were, when they were."""
        if self.level_gain_per_s is None:
            return pred
        ok = np.all(np.isfinite(self.meas), axis=1)
        return level_response(self.t_s, pred, ok, self.level_gain_per_s, gyro_bias_rad_s=self.level_gyro_bias_rad_s)


def straight_offset(rec: Recording) -> tuple[float, float]:
    """The offset (m/s^2, forward and lateral) that the roll and pitch gyros' biases put on the
    levelled channels of ``rec`` on a straight swim (r = 0): the filter's steady tilt
    e = i b (1 - k dt) / k (:func:`level_response`'s recurrence at rest), of which levelling
    takes g e. Zero for a recording that was not levelled."""
    if rec.level_gain_per_s is None or len(rec.t_s) < 2:
        return (0.0, 0.0)
    k = rec.level_gain_per_s
    dt = float(np.median(np.diff(rec.t_s)))
    e = 1j * complex(*rec.level_gyro_bias_rad_s) * (1.0 - min(k * dt, 0.999)) / k
    return (float(-_G * e.real), float(-_G * e.imag))


def level_response(
    t_s: FloatArray,
    pred: FloatArray,
    ok: BoolArray,
    gain_per_s: float,
    block: int = 64,
    gyro_bias_rad_s: tuple[float, float] = (0.0, 0.0),
) -> FloatArray:
    """What ``model.attitude.level_series`` makes of the model's IMU on a level hull (specific
    force ``pred[:, 0:2]`` and g on z, yaw rate ``pred[:, 2]``, the gyro's x and y zero), to
    first order in the tilt: the filter's estimated "up" e (complex: x + i y, body axes) follows
    the measured specific force through a first-order low pass,
    e_n = (1 - k dt) (R(-r dt) e_(n-1) + i b dt) + k dt a_n / |a_n| (from level at the first
    sample; no step across a gap, as the filter does), where b = b_x + i b_y are the roll and
    pitch gyros' biases (``gyro_bias_rad_s``: the gyro turns the body, and so "up" in body axes,
    by -omega x up), and levelling takes g e off the horizontal axes. Only the ``ok`` samples
    move it (the rest are the filter's skipped ones). Vectorised as a complex recurrence solved
    in blocks; within 1e-4 of the filter itself (2e-4 with the gyros' biases' tilt: second
    order in the tilt; tests/test_calibration_fit.py). (n, 3): the forward and lateral channels
    levelled, the yaw rate as it was."""
    p = np.array(pred, dtype=np.float64, copy=True)
    idx = np.flatnonzero(ok)
    n = len(idx)
    if n == 0:
        return p
    t, ax, ay, r = t_s[idx], p[idx, 0], p[idx, 1], p[idx, 2]
    bad = ~(np.isfinite(ax) & np.isfinite(ay) & np.isfinite(r))  # no prediction: it moves nothing, stays NaN
    ax, ay, r = np.where(bad, 0.0, ax), np.where(bad, 0.0, ay), np.where(bad, 0.0, r)
    dt = np.diff(t, prepend=t[0])
    step = (dt > 0) & (dt <= 1.0)
    step[0] = False
    alpha = np.where(step, np.minimum(gain_per_s * dt, 0.999), 0.0)
    drive = alpha * (ax + 1j * ay) / np.sqrt(ax * ax + ay * ay + _G * _G)
    bias = complex(*gyro_bias_rad_s)
    if bias:
        drive = drive + np.where(step, (1.0 - alpha) * 1j * bias * dt, 0.0)
    decay = (1.0 - alpha) * np.exp(-1j * np.where(step, r * dt, 0.0))
    m = -(-n // block) * block
    flat_c = np.ones(m, dtype=complex)
    flat_b = np.zeros(m, dtype=complex)
    flat_c[:n], flat_b[:n] = decay, drive
    c, b = flat_c.reshape(-1, block), flat_b.reshape(-1, block)
    P = np.cumprod(c, axis=1)  # |P| >= 0.001 ** 64 = 1e-192: no underflow
    local = P * np.cumsum(b / P, axis=1)  # each block from zero
    before = np.empty(len(c), dtype=complex)  # e at the end of the block before
    e = 0j
    for j in range(len(c)):
        before[j] = e
        e = local[j, -1] + P[j, -1] * e
    up = (local + P * before[:, None]).ravel()[:n]
    p[idx, 0] = np.where(bad, np.nan, ax - _G * up.real)
    p[idx, 1] = np.where(bad, np.nan, ay - _G * up.imag)
    return p


@dataclass(frozen=True)
class FitResult:
    names: tuple[str, ...]
    values: FloatArray
    ci95: FloatArray  # (k, 2)
    biases: FloatArray
    biases_ci95: FloatArray
    correlation: FloatArray
    before: dict[str, dict[str, float | None]]
    after: dict[str, dict[str, float | None]]
    warnings: tuple[str, ...]
    params: FishParams  # the starting parameters with the fitted values
    elapsed_s: float
    iterations: int
    prediction: FloatArray  # (n, 3): the fitted model, biases included
    ci95_methods: tuple[str, ...] = ()  # per parameter: "profile", "profile (to the bound)", "jacobian"
    ci95_jacobian: FloatArray | None = None  # (k, 2): the Jacobian's intervals, for comparison
    noise: dict[str, dict[str, Any]] = field(default_factory=dict)  # per channel: weights and whiteness
    initial: dict[str, Any] | None = None  # the fitted initial state (a recording begun mid-swim) and its source
    cost: float = float("nan")  # the weighted cost at the solution

    def report(self) -> dict[str, Any]:
        """As ``fintwin sessions fit --json`` prints it. Each fitted value has its 95% interval
        and the method that gave it (``method``); the parameters' also the Jacobian's interval."""
        names = (*self.names, *BIASES)
        values = np.concatenate([self.values, self.biases])
        cis = np.concatenate([self.ci95, self.biases_ci95])
        methods = (*(self.ci95_methods or ("jacobian",) * len(self.names)), *("jacobian (linear)",) * 3)
        fitted: dict[str, dict[str, Any]] = {
            n: {"value": _num(v), "ci95": [_num(lo), _num(hi)], "method": how}
            for n, v, (lo, hi), how in zip(names, values, cis, methods, strict=True)
        }
        if self.ci95_jacobian is not None:
            for n, (lo, hi) in zip(self.names, self.ci95_jacobian, strict=True):
                fitted[n]["ci95_jacobian"] = [_num(lo), _num(hi)]
        corr = {
            a: {b: _num(self.correlation[i, j]) for j, b in enumerate(names) if j != i} for i, a in enumerate(names)
        }
        noise_report = {
            ch: {key: (_num(v) if isinstance(v, float) else v) for key, v in d.items()} for ch, d in self.noise.items()
        }
        return {
            "fitted": fitted,
            "before": self.before,
            "after": self.after,
            "correlation": corr,
            "noise": noise_report,
            "initial_state": self.initial,
            "warnings": list(self.warnings),
            "elapsed_s": round(self.elapsed_s, 3),
            "iterations": self.iterations,
        }


def _num(x: float) -> float | None:
    x = float(x)
    return round(x, 9) if math.isfinite(x) else None


# --- parameters: dotted names, an index into a tuple, a None that means "derived" ------------------
_DERIVED: dict[str, Callable[[FishParams], float]] = {
    "body.mass_kg": lambda p: body_constants(p).mass_kg,
    "body.yaw_inertia_kg_m2": lambda p: body_constants(p).yaw_inertia_kg_m2,
    "body.nose_x_m": lambda p: p.body.x1_m,
    "body.tail_x_m": lambda p: p.body.x2_m,
}


def _split(name: str) -> tuple[str, int | None]:
    """``body.imu_position_m[0]`` -> (``body.imu_position_m``, 0); ``fin.chord_m`` -> (it, None)."""
    if name.endswith("]") and "[" in name:
        base, index = name[:-1].split("[", 1)
        if not index.isdigit():
            raise ParameterError(f"FishParams.{name}", None, "an index is a whole number: imu_position_m[0]")
        return base, int(index)
    return name, None


def param_value(params: FishParams, name: str) -> float:
    """The value a fit starts ``name`` from: the field's own, one element of a tuple
    (``body.imu_position_m[0]``), or for a field left None the value the model derives
    (``body.mass_kg``: the neutrally buoyant ellipsoid's). ParameterError when it is no number."""
    base, index = _split(name)
    value = params.value(base)
    if index is not None:
        if not isinstance(value, tuple) or index >= len(value):
            raise ParameterError(
                f"FishParams.{name}",
                value,
                "cannot be fitted: it is not an element of a tuple"
                + (f" of {len(value)}" if isinstance(value, tuple) else ""),
            )
        value = value[index]
    elif value is None and base in _DERIVED:
        value = _DERIVED[base](params)
    elif isinstance(value, tuple):
        raise ParameterError(f"FishParams.{name}", value, f"cannot be fitted whole: name one element, {name}[0]")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"FishParams.{name}", value, "cannot be fitted: it is not a number")
    return float(value)


def check_names(params: FishParams, names: Sequence[str]) -> list[str]:
    """The parameters to fit, refused with the reason if one does not exist or is no number."""
    out = []
    for name in names:
        name = name.strip()
        value = param_value(params, name)
        if name in out:
            raise ParameterError(f"FishParams.{name}", value, "is named twice")
        out.append(name)
    if not out:
        raise ParameterError("params", "", "name at least one parameter to fit")
    return out


def with_values(params: FishParams, names: Sequence[str], values: Sequence[float] | FloatArray) -> FishParams:
    overrides: dict[str, dict[str, Any]] = {}
    for name, v in zip(names, values, strict=True):
        base, index = _split(name)
        section, key = base.split(".", 1)
        if index is None:
            overrides.setdefault(section, {})[key] = float(v)
        else:
            now = list(overrides.get(section, {}).get(key, params.value(base)))
            now[index] = float(v)
            overrides.setdefault(section, {})[key] = tuple(now)
    return params.with_overrides(overrides)


# --- the noise: the sensors' own, and what the fit leaves --------------------------------------------
def noise(meas: FloatArray) -> FloatArray:
    """Each channel's white noise before any fit: the spread of second differences (white noise
    of variance s^2 gives 6 s^2 there; a beat of a few hertz at 100 Hz adds almost nothing; the
    largest 5% left out, which takes a normal's mean square to ``TRIMMED_5`` of itself),
    floored at the quantisation's own noise, LSB / sqrt(12) (a 10-bit accelerometer's 0.0959
    m/s^2 per count gives 0.028 m/s^2: a robust spread of differences would see zero there)."""
    out = []
    for c in range(meas.shape[1]):
        x = meas[:, c]
        d2 = np.sort(np.diff(x[np.isfinite(x)], n=2) ** 2)
        keep = d2[: int(0.95 * len(d2))]  # the largest 5% off: a stroke's end is a step, not noise
        s = math.sqrt(float(np.mean(keep)) / (6.0 * TRIMMED_5)) if len(keep) > 2 else 0.0
        out.append(max(s, QUANTISATION_FLOOR[c]))
    return np.array(out)


def correlation_time(e: FloatArray) -> float:
    """The integrated autocorrelation time of a residual series, in samples (1: white):
    tau = 1 + 2 sum_k rho_k, summed over lags k < 5 tau (Sokal's window), at most n / 20.
    N samples hold N / tau independent ones' worth of information."""
    x = e[np.isfinite(e)]
    n = len(x)
    if n < 40 or x.std() == 0:
        return 1.0
    x = x - x.mean()
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    rho = acf / acf[0]
    tau = 1.0
    for k in range(1, n // 20):
        tau += 2.0 * rho[k]
        if k >= 5.0 * tau:
            break
    return float(min(max(tau, 1.0), n / 20.0))


def ljung_box(e: FloatArray, lags: int = LB_LAGS) -> tuple[float, float]:
    """Ljung-Box's Q = n (n + 2) sum_k rho_k^2 / (n - k) over ``lags`` lags and its p-value
    (chi-square with ``lags`` degrees of freedom): small when the series is not white."""
    x = e[np.isfinite(e)]
    n = len(x)
    if n <= lags + 2 or x.std() == 0:
        return 0.0, 1.0
    x = x - x.mean()
    d = float(x @ x)
    rho = np.array([float(x[:-k] @ x[k:]) / d for k in range(1, lags + 1)])
    q = float(n * (n + 2) * np.sum(rho**2 / (n - np.arange(1, lags + 1))))
    return q, float(chi2.sf(q, lags))


def holdout_mask(t_s: FloatArray, segments: Sequence[tuple[float, float]], fraction: float) -> BoolArray:
    """True for the samples in the last ``fraction`` of each gait segment."""
    out = np.zeros(len(t_s), dtype=bool)
    for start, end in segments:
        cut = end - fraction * (end - start)
        out |= (t_s >= cut) & (t_s < end)
    return out


def rmse(pred: FloatArray, meas: FloatArray, mask: BoolArray) -> dict[str, float | None]:
    out = {}
    for k, ch in enumerate(CHANNELS):
        ok = mask & np.isfinite(pred[:, k]) & np.isfinite(meas[:, k])
        out[ch] = None if ok.sum() < 2 else round(float(np.sqrt(np.mean((pred[ok, k] - meas[ok, k]) ** 2))), 9)
    return out


def swimming_at_start(rec: Recording) -> bool:
    """Whether the recording begins while the fish swims (a gait commanded before its first
    sample, or a moving initial state): its initial state is then unknown and is fitted."""
    s = rec.schedule
    before = [m for t, m in zip(s.times_s, s.motions, strict=True) if t < rec.t_s[0]]
    return bool(before and isinstance(before[-1], Gait)) or bool(np.any(rec.initial.as_array()[:3] != 0.0))


SMOOTH_SPAN_S = 20.0  # the recording's first seconds smoothed for its initial state
SMOOTH_MIN_STD = (0.005, 0.001, 0.002)  # m/s, m/s, rad/s: the prior never narrower than this


def gait_phase(schedule: Schedule, t_s: float) -> float | None:
    """The phase the robot reports at ``t_s`` (a cycle fraction) as the replay has it: a gait
    begins at phase 0 when it is commanded; None while a hold runs or before any motion."""
    j = int(np.searchsorted(np.asarray(schedule.times_s), t_s, side="right")) - 1
    motion = schedule.motions[j] if j >= 0 else None
    if not isinstance(motion, Gait):
        return None
    return float(((t_s - schedule.times_s[j]) * motion.freq_hz) % 1.0)


def smoothed_start(
    rec: Recording, params: FishParams, noise: EstimatorNoise | None = None, span_s: float = SMOOTH_SPAN_S
) -> Recording:
    """``rec`` with its initial state estimated: the estimator (``model.estimator``, on
    ``params``, from ``rec.initial`` with its initial spread) run forward over the first
    ``span_s`` of the samples, with the gait's phase as the replay has it, and smoothed back
    (the unscented RTS smoother); the smoothed surge, sway and yaw rate at the first sample
    become ``initial`` and their standard deviations (floored at ``SMOOTH_MIN_STD``)
    ``initial_std``, which the fit takes as a prior on the initial state it fits. A recording
    that begins at rest is returned as it is; so is one the estimator cannot follow (too few
    samples, a filter that diverged: ``initial_from`` then says what it is)."""
    if not swimming_at_start(rec):
        return rec
    ok = np.all(np.isfinite(rec.meas), axis=1) & (rec.t_s <= rec.t_s[0] + span_s)
    idx = np.flatnonzero(ok)
    if len(idx) < 20:
        return rec
    t0 = float(rec.t_s[idx[0]])
    est = Estimator(params, noise or EstimatorNoise(), t_s=t0, initial=rec.initial, record=True)
    for ts, motion in zip(rec.schedule.times_s, rec.schedule.motions, strict=True):
        est.schedule(motion, ts)
    est.predict_to(t0, gait_phase(rec.schedule, t0))  # the phase lock alone: the fins where the robot's are
    for k in idx[1:]:
        tk = float(rec.t_s[k])
        ax, ay, gz = map(float, rec.meas[k])  # the fit's three channels
        est.update_imu(tk, ax, ay, gz, phase=gait_phase(rec.schedule, tk))
    if est.diverged or not est.history:
        return rec
    sm = est.smooth()
    mean, std = sm.mean[0, :3], np.maximum(sm.std[0, :3], SMOOTH_MIN_STD)
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(std))):
        return rec
    a = rec.initial.as_array()
    a[:3] = mean
    return dataclasses.replace(
        rec,
        initial=State(*map(float, a)),
        initial_from="smoother",
        initial_std=(float(std[0]), float(std[1]), float(std[2])),
    )


class _Problem:
    """The fit's model runs and residuals. The vector z holds the fitted parameters (k), the
    initial surge, sway and yaw rate when they are fitted (0 or 3), and the three biases.

    The lag's derivative is taken in continuous time: the model is the same at every time
    (its fish at rest, or its initial state fitted, before the first command), so moving every
    command ``dL`` later moves the prediction ``dL`` later, and d pred / d lag = -d pred / dt,
    the prediction's own time derivative (central differences between its samples). A finite
    difference of the lag would instead see the stroke's ends (where the fins' acceleration
    jumps) cross a sample, and the integrator's steps move, as steps of the cost: flat within a
    fraction of a millisecond and jumping outside, a derivative that is zero or huge."""

    def __init__(
        self, rec: Recording, start: FishParams, names: Sequence[str], fitted: BoolArray, fit_initial: bool
    ) -> None:
        self.rec, self.start, self.names, self.fitted = rec, start, list(names), fitted
        self.k = len(names)
        self.m = 3 if fit_initial else 0
        # levelled channels: the attitude filter starts level at the first sample and settles on
        # the gyro's and accelerometer's biases with its own time constant, so each levelled
        # channel's bias has a transient a e^(-gain (t - t0)) of its own (two more linear terms)
        self.l = 2 if rec.level_gain_per_s else 0
        gain = rec.level_gain_per_s or 0.0
        self.settle = np.exp(-gain * (rec.t_s - rec.t_s[0])) if self.l else np.zeros(len(rec.t_s))
        self.lag_index = self.names.index("servos.lag_s") if "servos.lag_s" in self.names else None
        dt = np.diff(rec.t_s)
        self.period = float(np.median(dt)) if len(dt) else 0.01
        self.cache: dict[bytes, FloatArray] = {}
        self.evaluations = 0
        self.scale = np.ones(3)  # each channel's sigma * sqrt(tau): the weights
        # the smoother's estimate of the initial state, a prior on the fitted one (3 more residuals)
        self.prior = None
        if self.m and rec.initial_std is not None:
            self.prior = (rec.initial.as_array()[:3], np.asarray(rec.initial_std, dtype=float))

    def initial(self, z: FloatArray) -> State:
        if not self.m:
            return self.rec.initial
        a = self.rec.initial.as_array()
        a[:3] = z[self.k : self.k + 3]
        return State(*map(float, a))

    def run(self, zs: list[FloatArray]) -> list[FloatArray]:
        """The prediction (n, 3) as measured, biases not added, for each z (its model part)."""
        keys = [z[: self.k + self.m].tobytes() for z in zs]
        todo = {key: z for key, z in zip(keys, zs, strict=True) if key not in self.cache}
        if todo:
            params = [with_values(self.start, self.names, z[: self.k]) for z in todo.values()]
            initials = [self.initial(z) for z in todo.values()]
            out = predict(params, self.rec.schedule, self.rec.t_s, initials)
            for key, p in zip(todo, out, strict=True):
                self.cache[key] = self.rec.as_measured(p[:, :3])
            self.evaluations += len(todo)
        return [self.cache[key] for key in keys]

    def errors(self, z: FloatArray, pred: FloatArray | None = None) -> FloatArray:
        """(fitted samples, 3): prediction + bias - measurement."""
        p = self.run([z])[0] if pred is None else pred
        return p[self.fitted] + self.offset(z, self.fitted) - self.rec.meas[self.fitted]

    def offset(self, z: FloatArray, rows: BoolArray | slice = slice(None)) -> FloatArray:
        """(rows, 3): the biases, with the levelled channels' transients."""
        out = np.tile(z[-3:], (len(self.settle[rows]), 1))
        if self.l:
            a = z[self.k + self.m : self.k + self.m + 2]
            out[:, :2] += np.outer(self.settle[rows], a)
        return out

    def residuals(self, z: FloatArray, pred: FloatArray | None = None) -> FloatArray:
        """The weighted residuals: the fitted samples', then the prior's on the initial state."""
        r = np.nan_to_num(self.errors(z, pred) / self.scale, nan=0.0).ravel()
        if self.prior is None:
            return r
        mu, sd = self.prior
        with_prior: FloatArray = np.r_[r, (z[self.k : self.k + 3] - mu) / sd]
        return with_prior

    def cost(self, z: FloatArray) -> float:
        r = self.residuals(z)
        return float(r @ r)

    def jacobian(self, z: FloatArray, steps: FloatArray, hi: FloatArray) -> FloatArray:
        km = self.k + self.m
        probes, hs, cols = [z], [], []
        for i in range(km):
            if i == self.lag_index:
                continue
            zi = z.copy()
            h = steps[i] if z[i] + steps[i] <= hi[i] else -steps[i]
            zi[i] += h
            probes.append(zi)
            hs.append(h)
            cols.append(i)
        base, *moved = self.run(probes)
        n = int(self.fitted.sum())
        J = np.zeros((n * 3, km + self.l + 3))
        for i, h, p in zip(cols, hs, moved, strict=True):
            J[:, i] = np.nan_to_num(((p[self.fitted] - base[self.fitted]) / h / self.scale).ravel())
        if self.lag_index is not None:  # in continuous time: -d pred / dt
            rate = np.gradient(base, self.rec.t_s, axis=0)
            J[:, self.lag_index] = np.nan_to_num((-rate[self.fitted] / self.scale).ravel())
        for c in range(self.l):
            col = np.zeros((n, 3))
            col[:, c] = self.settle[self.fitted] / self.scale[c]
            J[:, km + c] = col.ravel()
        for c in range(3):
            col = np.zeros((n, 3))
            col[:, c] = 1.0 / self.scale[c]
            J[:, km + self.l + c] = col.ravel()
        if self.prior is not None:
            J = np.vstack([J, np.zeros((3, J.shape[1]))])
            J[-3:, self.k : self.k + 3] = np.diag(1.0 / self.prior[1])
        return J


def fit(
    recording: Recording,
    start: FishParams,
    names: Sequence[str] = DEFAULT_PARAMS,
    holdout: float = 0.3,
    progress: Callable[[dict[str, Any]], None] | None = None,
    max_evaluations: int = 60,
    profile: bool = True,
    starts: int = MULTI_STARTS,
    smooth: bool = False,
) -> FitResult:
    """Fit ``names`` (dotted parameters of ``start``), the IMU's biases and (for a recording
    that begins mid-swim) the initial state to ``recording``.

    Iteratively reweighted: a first fit weighs each channel by the sensors' own noise
    (:func:`noise`), the next by what the first left (each channel's residual RMS, floored at
    LSB / sqrt(12), and its correlation time: weight 1 / (sigma^2 tau)). Then a few seeded
    starts check the optimum, the Jacobian gives intervals and correlations, and a profile of
    the cost gives each parameter's 95% interval (``profile=False``: the Jacobian's only).

    ``smooth``: a recording begun mid-swim whose initial state is not the smoother's yet has it
    estimated first (:func:`smoothed_start`) on the model of a quick fit from ``recording.initial``
    (the Jacobian's, no seeded starts: the lag and the force scale it finds put the estimator's
    fins where the robot's are, which the start's often do not); the fit then starts from the
    smoothed state, with its spread as a prior."""
    t0 = time.perf_counter()
    names = check_names(start, names)
    if not 0.0 <= holdout < 1.0:
        raise FitError(f"holdout must be within 0-0.9, the share of each gait segment kept back (is {holdout:g})")
    rec = recording
    if len(rec.t_s) < 20:
        raise FitError("the session has too few IMU samples to fit (record at least a few seconds of a gait)")
    if not rec.schedule.gaits or not rec.segments:
        raise FitError("no gait ran in this session: record one while a gait runs")
    held = holdout_mask(rec.t_s, rec.segments, holdout)
    fitted = ~held & np.all(np.isfinite(rec.meas), axis=1)
    if fitted.sum() < 20:
        raise FitError("after the holdout too few samples are left to fit: lower --holdout or record longer")
    fit_initial = swimming_at_start(rec)
    if smooth and fit_initial and rec.initial_from != "smoother":
        if progress is not None:
            progress({"evaluations": 0, "stage": "estimating the initial state"})
        quick = fit(rec, start, names, holdout, max_evaluations=max(2, max_evaluations // 2), profile=False, starts=0)
        rec = smoothed_start(rec, quick.params)
    prob = _Problem(rec, start, names, fitted, fit_initial)
    k, m, lv = prob.k, prob.m, prob.l
    sensor = noise(rec.meas[fitted])
    prob.scale = sensor.copy()
    x0 = np.array([param_value(start, n) for n in names])
    lo, hi = _bounds(names, x0)
    x0 = np.clip(x0, lo, hi)
    steps = np.array([STEP.get(n, 1e-3 * max(abs(v), 1e-2)) for n, v in zip(names, x0, strict=True)] + [1e-3] * m)
    lo_z = np.r_[lo, [-2.0, -1.0, -5.0][:m], [-np.inf] * (lv + 3)]
    hi_z = np.r_[hi, [2.0, 1.0, 5.0][:m], [np.inf] * (lv + 3)]

    def report(stage: str) -> None:
        if progress is not None:
            progress({"evaluations": prob.evaluations, "stage": stage})

    init0 = rec.initial.as_array()[:3][:m]
    (p_start,) = prob.run([np.r_[x0, init0, np.zeros(lv + 3)]])
    z0 = np.r_[x0, init0, np.zeros(lv), np.nanmean(rec.meas[fitted] - p_start[fitted], axis=0)]
    # a parameter that does not change the prediction (its extension off) stays where it is
    J0 = prob.jacobian(z0, steps, hi_z)
    norms = np.linalg.norm(J0[:, :k], axis=0)
    live = norms > 1e-9 * max(norms.max(initial=0.0), 1e-300)
    free = np.r_[live, [True] * (m + lv + 3)]

    def solve(z_from: FloatArray, budget: int) -> tuple[FloatArray, int]:
        def res(zf: FloatArray) -> FloatArray:
            z = z_from.copy()
            z[free] = zf
            return prob.residuals(z)

        def jac(zf: FloatArray) -> FloatArray:
            z = z_from.copy()
            z[free] = zf
            if progress is not None:
                progress({"evaluations": prob.evaluations, "cost": 0.5 * prob.cost(z)})
            return prob.jacobian(z, steps, hi_z)[:, free]

        a, b = lo_z[free], hi_z[free]
        with np.errstate(invalid="ignore"):
            inside = np.clip(
                z_from[free],
                np.where(np.isfinite(a), a + 1e-12 * (1 + np.abs(a)), a),
                np.where(np.isfinite(b), b - 1e-12 * (1 + np.abs(b)), b),
            )
        sol = least_squares(
            res, inside, jac=jac, bounds=(lo_z[free], hi_z[free]), method="trf", x_scale="jac", max_nfev=budget
        )
        z = z_from.copy()
        z[free] = sol.x
        return z, int(sol.nfev)

    # 1: iteratively reweighted (the sensors' noise, then what each fit leaves)
    zs, nfev = solve(z0, max_evaluations)
    taus = np.ones(3)
    sigma = sensor
    for _ in range(IRLS_PASSES):
        e = prob.errors(zs)
        sigma = np.maximum(np.sqrt(np.nanmean(e * e, axis=0)), QUANTISATION_FLOOR)
        taus = np.array([correlation_time(e[:, c]) for c in range(3)])
        new = sigma * np.sqrt(taus)
        changed = float(np.max(np.abs(np.log(new / prob.scale))))
        prob.scale = new
        if changed < 0.1:
            break
        zs, n_more = solve(zs, max(2, max_evaluations // 3))
        nfev += n_more
    report("checking the optimum from other starts")
    # 2: a few seeded starts in the bounds: one that begins better than the fit ended means the
    # fit stopped far from its optimum; the fit goes on from there and says so
    best = prob.cost(zs)
    warnings: list[str] = []
    if starts > 0:
        seeds = _seeds(lo, hi, x0, live, starts)
        trial = [np.r_[s, zs[k:]] for s in seeds]
        preds = prob.run(trial)
        costs = []
        for z, p in zip(trial, preds, strict=True):
            z[-3:] = 0.0
            z[-3:] = np.nanmean(rec.meas[fitted] - p[fitted] - prob.offset(z, fitted), axis=0)
            costs.append(prob.cost(z))
        # a seed that begins better is followed; when the fit leaves more than the sensors'
        # noise (a better optimum could exist), the best seed is followed too, a few steps each
        poor = bool(np.any(sigma > LACK_RATIO * sensor))
        order = [int(j) for j in np.argsort(costs)]
        follow = [j for j in order if costs[j] < best - max(OPTIMUM_SLACK, 0.01 * best)][:1]
        follow += [j for j in order[:1] if poor and j not in follow]
        first, found = best, None
        for j in follow[:2]:
            z_alt, n_more = solve(trial[j], MULTI_START_STEPS)
            nfev += n_more
            alt = prob.cost(z_alt)
            if alt < best - max(OPTIMUM_SLACK, 0.01 * best):
                zs, best, found = z_alt, alt, trial[j][:k]
        if found is not None:
            # reweighted once more from there, and followed to its end
            e = prob.errors(zs)
            sigma = np.maximum(np.sqrt(np.nanmean(e * e, axis=0)), QUANTISATION_FLOOR)
            taus = np.array([correlation_time(e[:, c]) for c in range(3)])
            prob.scale = sigma * np.sqrt(taus)
            zs, n_more = solve(zs, max_evaluations)
            nfev += n_more
            ratio = float(np.sqrt(first / max(best, 1e-300)))
            best = prob.cost(zs)
            warnings.append(
                f"the fit from the start stopped far from its optimum: from a seeded start ({_fmt(names, found)}) "
                f"the fit found residuals {ratio:.3g} times smaller (in RMS, at the first fit's weights); the values "
                "reported are from there. The cost has more than one valley in these bounds, or the fit ran out of "
                "evaluations: fit fewer parameters, or start nearer"
            )
    # 3: the Jacobian's intervals and correlations at the solution, the weights as fitted
    report("intervals")
    J = prob.jacobian(zs, steps, hi_z)
    nz = len(zs)
    cov = np.full((nz, nz), np.nan)
    cov[np.ix_(free, free)] = np.linalg.pinv(J[:, free].T @ J[:, free])
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se[~free] = np.inf
    ci_jac = np.column_stack([zs - Z95 * se, zs + Z95 * se])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    ci = ci_jac.copy()
    methods = ["jacobian" if live[i] else "not fitted" for i in range(k)]
    if profile and live.any():
        report("profile intervals")
        ci[:k], methods = _profile(prob, zs, J, cov, free, live, lo, hi, lo_z, hi_z, best, methods, ci_jac[:k])
    x = zs[:k]
    # the biases as the live predictor adds them: the levelled channels' offset on a straight
    # swim, the gyros' tilt's share (which the fit modelled apart, turn by turn) put back in
    straight = np.r_[straight_offset(rec), 0.0]
    b = zs[-3:] + straight
    (p_after,) = prob.run([zs])
    after_pred = p_after + prob.offset(zs)
    report_before = {
        "fit": rmse(p_start + z0[-3:], rec.meas, fitted),
        "holdout": rmse(p_start + z0[-3:], rec.meas, held),
    }
    report_after = {"fit": rmse(after_pred, rec.meas, fitted), "holdout": rmse(after_pred, rec.meas, held)}
    e = prob.errors(zs)
    diagnostics = {}
    for c, ch in enumerate(CHANNELS):
        q, pval = ljung_box(e[:, c])
        n_c = int(np.isfinite(e[:, c]).sum())
        rms = float(np.sqrt(np.nanmean(e[:, c] ** 2)))
        diagnostics[ch] = {
            "sigma": float(sigma[c]),
            "residual_rms": rms,
            "sensor_noise": float(sensor[c]),
            "quantisation_floor": float(QUANTISATION_FLOOR[c]),
            "correlation_time_s": float(taus[c] * prob.period),
            "effective_samples": float(n_c / taus[c]),
            "samples": n_c,
            "ljung_box_q": q,
            "ljung_box_lags": LB_LAGS,
            "ljung_box_p": pval,
            "noise_ratio": float(sigma[c] / sensor[c]),
        }
    warnings += _warnings(names, x, se[:k], corr, live, rec, lo, hi, k, m, ci[:k])
    warnings += implausible_biases([float(v) for v in b])
    warnings += _lack_of_fit(diagnostics)
    warnings += _left(after_pred, rec.meas, held, sensor)  # against the sensors' noise, not the fit's
    initial: dict[str, Any] | None = None
    if m:
        sd0 = rec.initial_std if rec.initial_std is not None else (None, None, None)
        initial = {"from": rec.initial_from}
        for n, v, (a, c_), s0, sd in zip(
            ("u_m_s", "v_m_s", "r_rad_s"), zs[k : k + 3], ci_jac[k : k + 3], init0, sd0, strict=True
        ):
            initial[n] = {"value": float(v), "ci95": [float(a), float(c_)], "start": float(s0), "prior_std": sd}
    return FitResult(
        names=tuple(names),
        values=x,
        ci95=ci[:k],
        biases=b,
        biases_ci95=ci_jac[-3:] + straight[:, None],
        correlation=_without(corr, k),
        before=report_before,
        after=report_after,
        warnings=tuple(warnings),
        params=with_values(start, names, x),
        elapsed_s=time.perf_counter() - t0,
        iterations=nfev,
        prediction=after_pred,
        ci95_methods=tuple(methods),
        ci95_jacobian=ci_jac[:k],
        noise=diagnostics,
        initial=initial,
        cost=best,
    )


def max_model_runs(k: int, max_evaluations: int = 60) -> int:
    """An upper bound of the model runs a fit of ``k`` parameters makes (its progress's "at
    most"): every least-squares evaluation costs a run and a Jacobian (at most k + 3 more runs:
    the parameters and the initial state); the first fit, the reweighting rounds, two seeded
    starts followed and one followed to its end; the seeds, the profile, the start's runs."""
    per = 1 + k + 3
    solves = 2 * max_evaluations + IRLS_PASSES * max(2, max_evaluations // 3) + 2 * MULTI_START_STEPS + 3
    return per * solves + MULTI_STARTS + 2 * PROFILE_ROUNDS * 2 * k + 1


def _without(corr: FloatArray, k: int) -> FloatArray:
    """The correlations of the parameters and the biases (the initial state's and the
    levelling's transients left out)."""
    keep = np.r_[np.arange(k), np.arange(len(corr) - 3, len(corr))]
    kept: FloatArray = corr[np.ix_(keep, keep)]
    return kept


def _fmt(names: Sequence[str], x: FloatArray) -> str:
    return ", ".join(f"{n} {v:.4g}" for n, v in zip(names, x, strict=True))


def _seeds(lo: FloatArray, hi: FloatArray, x0: FloatArray, live: BoolArray, n: int) -> list[FloatArray]:
    """``n`` seeded points in the bounds (log-uniform where both bounds are positive), the
    parameters that do not change the prediction kept at the start."""
    rng = np.random.default_rng(20261221)
    out = []
    for _ in range(n):
        u = rng.random(len(lo))
        pos = (lo > 0) & (hi > 0)
        x = np.where(
            pos,
            np.exp(
                np.log(np.where(pos, lo, 1.0)) + u * (np.log(np.where(pos, hi, 1.0)) - np.log(np.where(pos, lo, 1.0)))
            ),
            lo + u * (hi - lo),
        )
        out.append(np.where(live, x, x0))
    return out


def _profile(
    prob: _Problem,
    zs: FloatArray,
    J: FloatArray,
    cov: FloatArray,
    free: BoolArray,
    live: BoolArray,
    lo: FloatArray,
    hi: FloatArray,
    lo_z: FloatArray,
    hi_z: FloatArray,
    best: float,
    methods: list[str],
    ci_jac: FloatArray,
) -> tuple[FloatArray, list[str]]:
    """Each live parameter's 95% interval from the profile of the (weighted) cost: the values
    of it at which the cost, minimised over everything else, rises by 3.84 (chi-square, one
    degree of freedom) above its minimum. Everything else follows by Gauss-Newton steps with
    the Jacobian at the solution; the crossing is found by rescaling the step as a quadratic
    profile would need (``PROFILE_ROUNDS`` rounds, every parameter and side in one batch of
    model runs). A
    side whose bound comes first ends there."""
    k = prob.k
    ci = np.array(ci_jac, dtype=float)  # a parameter not fitted keeps its (infinite) interval
    todo = [(i, s) for i in range(k) if live[i] for s in (-1.0, 1.0)]
    d = {}
    for i, s in todo:
        sd = math.sqrt(max(cov[i, i], 0.0)) if math.isfinite(cov[i, i]) else 0.0
        d[(i, s)] = s * max(Z95 * sd, 1e-9 * (hi[i] - lo[i]))
    capped: dict[tuple[int, float], bool] = {}
    idx = np.flatnonzero(free)
    Jf = J[:, free]
    rise: dict[tuple[int, float], float] = {}
    for _round in range(PROFILE_ROUNDS):
        points = []
        for i, s in todo:
            target = min(max(zs[i] + d[(i, s)], lo[i]), hi[i])
            capped[(i, s)] = target in (lo[i], hi[i])
            delta = target - zs[i]
            col = int(np.flatnonzero(idx == i)[0])
            z = zs.copy()
            z[i] = target
            beta = cov[idx, i] / cov[i, i] if cov[i, i] > 0 else np.zeros(len(idx))
            z[idx] = np.clip(z[idx] + beta * delta, lo_z[idx], hi_z[idx])  # the others as the linear fit moves
            z[i] = target
            points.append((z, col))
        preds = prob.run([z for z, _ in points])
        for (z, col), p in zip(points, preds, strict=True):  # one Gauss-Newton step for the others
            r = prob.residuals(z, p)
            others = [c for c in range(len(idx)) if c != col]
            step = np.linalg.lstsq(Jf[:, others], -r, rcond=None)[0]
            z[idx[others]] = np.clip(z[idx[others]] + step, lo_z[idx[others]], hi_z[idx[others]])
        costs = [prob.cost(z) for z, _ in points]
        for (i, s), c in zip(todo, costs, strict=True):
            delta = min(max(zs[i] + d[(i, s)], lo[i]), hi[i]) - zs[i]
            rise[(i, s)] = c - best
            if c - best <= 0.0:
                d[(i, s)] = delta * 3.0
            else:
                d[(i, s)] = delta * min(max(math.sqrt(CHI2_95 / (c - best)), 1 / 3), 3.0)
    out_methods = list(methods)
    for i in range(k):
        if not live[i]:
            continue
        sd = math.sqrt(max(cov[i, i], 0.0)) if math.isfinite(cov[i, i]) else math.inf
        jac = (max(zs[i] - Z95 * sd, lo[i]), min(zs[i] + Z95 * sd, hi[i]))
        prof = [min(max(zs[i] + d[(i, s)], lo[i]), hi[i]) for s in (-1.0, 1.0)]
        # each side the wider of the profile's and the Jacobian's: the profile's Gauss-Newton
        # steps can only overstate the cost, so a profile side narrower than the Jacobian's is
        # not trusted alone
        from_profile = (prof[0] <= jac[0], prof[1] >= jac[1])
        ci[i] = (min(prof[0], jac[0]), max(prof[1], jac[1]))
        to_bound = any(capped.get((i, s)) and rise[(i, s)] < CHI2_95 for s in (-1.0, 1.0))
        how = (
            "profile"
            if all(from_profile)
            else "jacobian"
            if not any(from_profile)
            else "profile or jacobian, each side the wider"
        )
        out_methods[i] = how + (" (to the bound)" if to_bound else "")
    return ci, out_methods


def _bounds(names: Sequence[str], x0: FloatArray) -> tuple[FloatArray, FloatArray]:
    lo, hi = [], []
    for n, v in zip(names, x0, strict=True):
        if n in BOUNDS:
            a, b = BOUNDS[n]
        elif n.startswith("body.imu_position_m["):
            a, b = -0.2, 0.2
        elif v > 0:
            a, b = v / 20.0, v * 20.0
        elif v < 0:
            a, b = v * 20.0, v / 20.0
        else:
            a, b = -1.0, 1.0
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def _lack_of_fit(diagnostics: dict[str, dict[str, Any]]) -> list[str]:
    """The residuals are not white at the fitted noise: per channel, Ljung-Box's test over
    ``LB_LAGS`` lags (p below 0.001, and the correlation material: a correlation time above
    ``LACK_TAU`` samples), or the residuals' RMS above the sensors' own white noise by more than
    ``LACK_RATIO``; never for residuals below the quantisation's own noise (a noise-free
    session fitted to its rounding errors). One warning names each such channel with its
    figures."""
    bad = []
    for ch, d in diagnostics.items():
        tau = d["samples"] / max(d["effective_samples"], 1e-9)
        correlated = d["ljung_box_p"] < 1e-3 and tau > LACK_TAU
        resolved = d["residual_rms"] > d["quantisation_floor"]  # below a count, no sensor tells it from zero
        if resolved and (correlated or d["noise_ratio"] > LACK_RATIO):
            bad.append(
                f"{ch} (Ljung-Box Q = {d['ljung_box_q']:.4g} over {d['ljung_box_lags']} lags, p = "
                f"{d['ljung_box_p']:.2g}; correlation time {1000 * d['correlation_time_s']:.0f} ms; "
                f"residual RMS {d['sigma']:.3g} against the sensor's noise {d['sensor_noise']:.3g})"
            )
    if not bad:
        return []
    return [
        "lack of fit: the residuals are not white at the sensors' noise in "
        + "; ".join(bad)
        + ". The model cannot represent this robot; the fitted values are effective ones (the values that make "
        "this model track this robot best, not measurements of its parts), and their intervals are widened "
        'for the residuals\' correlation time (docs/calibration.md, "Warnings, and what to do about each")'
    ]


def _left(pred: FloatArray, meas: FloatArray, held: BoolArray, sigma: FloatArray) -> list[str]:
    """What the fitted model leaves: per channel whose held-out variance is at least twice the
    noise's, a note when the fit explains less than half of the variance above the noise
    (the held-out R^2 with the noise taken out: 1 - (MSE - noise^2) / (variance - noise^2))."""
    out = []
    for c, ch in enumerate(CHANNELS):
        ok = held & np.isfinite(pred[:, c]) & np.isfinite(meas[:, c])
        if ok.sum() < 20:
            continue
        spread, s2 = float(np.std(meas[ok, c])), float(sigma[c]) ** 2
        if spread**2 < 2.0 * s2:
            continue
        err = float(np.sqrt(np.mean((pred[ok, c] - meas[ok, c]) ** 2)))
        explained = 1.0 - max(err**2 - s2, 0.0) / (spread**2 - s2)
        if explained < 0.5:
            out.append(
                f"what is left: {ch}: the fitted model explains {100 * max(explained, 0.0):.0f}% of the "
                f"held-out variation (RMSE {err:.3g} against a spread of {spread:.3g}); the rest is not in "
                "these parameters but in the model's form (docs/calibration.md)"
            )
    return out


def near_bound(x: float, lo: float, hi: float) -> str | None:
    """ "lower" or "upper" when ``x`` is at or within 1% of that bound (1% of the bound's own
    size, or of the range for a bound at zero), else None."""

    def tol(b: float) -> float:
        return 0.01 * (abs(b) if b != 0.0 else hi - lo)

    if x <= lo + tol(lo):
        return "lower"
    if x >= hi - tol(hi):
        return "upper"
    return None


def _warnings(
    names: Sequence[str],
    x: FloatArray,
    se: FloatArray,
    corr: FloatArray,
    live: BoolArray,
    rec: Recording,
    lo: FloatArray,
    hi: FloatArray,
    k: int,
    m: int,
    ci: FloatArray,
) -> list[str]:
    out = []
    gaits = {dataclasses.astuple(g) for g in rec.schedule.gaits}
    if len(gaits) < 2:
        out.append(
            "the session ran one gait only: its parameters are told apart by one motion; record two or three "
            "different gaits for a fit that holds across gaits"
        )
    for i, n in enumerate(names):
        if not live[i]:
            out.append(
                f"{n} does not change the prediction in this session (is the extension it belongs to switched "
                "off, as body drag is in the paper variant?): it was not fitted; leave it out of --params"
            )
            continue
        half = max(x[i] - ci[i, 0], ci[i, 1] - x[i])
        if not math.isfinite(se[i]) or not math.isfinite(half) or half > abs(x[i]):
            out.append(
                f"{n} = {x[i]:.4g} +- {half:.2g}: the interval is wider than the value, the session "
                "cannot tell it (it is not identifiable from this session)"
            )
        edge = near_bound(float(x[i]), float(lo[i]), float(hi[i]))
        if edge is not None:
            out.append(
                f"{n} = {x[i]:.4g} is at or within 1% of its {edge} bound ({lo[i]:.4g}-{hi[i]:.4g}): either "
                "the truth is there or the fit would take it further (the model's form, not this parameter, "
                "is then what is off); its interval is cut by the bound, not its uncertainty: do not adopt "
                "it without checking"
            )
    steady = [n for i, n in enumerate(names) if live[i] and n in SCALE_FAMILY]
    if steady and not _changes_speed(rec):
        out.append(
            f"{', '.join(steady)}: the session holds no change of gait (one gait, recorded after it began): "
            "at a steady gait only the ratio of the fin's force to the drag shows, so these are not "
            "identifiable from it, whatever their intervals say; record a start from rest or a change of gait"
        )
    out += _degenerate(names, x, corr, live, k, m)
    return out


def _changes_speed(rec: Recording) -> bool:
    """Whether a motion begins within the recording (a start, a change of gait, a stop)."""
    t0, t1 = float(rec.t_s[0]), float(rec.t_s[-1])
    return any(t0 <= t < t1 for t in rec.schedule.times_s)


def implausible_biases(biases: Sequence[float]) -> list[str]:
    """A fitted bias beyond what the parts can have (``BIAS_PLAUSIBLE``: the datasheets'
    worst zero offsets) is the model's error taken for the sensor's: a warning each."""
    out = []
    for name, b, limit in zip(BIASES, biases, BIAS_PLAUSIBLE, strict=True):
        if math.isfinite(b) and abs(b) > limit:
            out.append(
                f"{name} = {b:.3g} is larger than a sensor's bias can plausibly be (at most "
                f"{limit:g}, the part's worst zero offset): the bias absorbs what the model gets wrong (a "
                "start that swims otherwise, a missing effect); do not read it as the sensor's, and try "
                "another start (extended)"
            )
    return out


def _degenerate(names: Sequence[str], x: FloatArray, corr: FloatArray, live: BoolArray, k: int, m: int) -> list[str]:
    """Combinations the session cannot separate: each small eigenvalue (below 0.05, as a pair
    with |r| > 0.95 has) of the live parameters' correlation matrix, naming the parameters that
    make up its direction; the scale degeneracy (fin force, drag, mass and inertia scaled by
    one factor leave the IMU unchanged) said as such."""
    idx = [i for i in range(k) if live[i]]
    if len(idx) < 2:
        return []
    c = corr[np.ix_(idx, idx)]
    if not np.all(np.isfinite(c)):
        return []
    w, v = np.linalg.eigh(c)
    out = []
    for j in range(len(w)):
        if w[j] >= DEGENERATE_EIGEN:
            continue
        load = v[:, j]
        part = [idx[a] for a in range(len(idx)) if abs(load[a]) >= 0.25]
        if len(part) < 2:
            continue
        if len(part) == 2:
            a, b = part
            out.append(
                f"{names[a]} and {names[b]} are correlated (r = {corr[a, b]:.2f}): the session cannot tell "
                "them apart, they are not identifiable separately from it; record other gaits (a start from "
                "rest, a turn), or fit one of them"
            )
            continue
        listed = ", ".join(names[a] for a in part[:-1]) + " and " + names[part[-1]]
        scale = set(names[a] for a in part) <= SCALE_FAMILY
        why = (
            " (scaling them by one factor leaves the IMU's output almost unchanged: the fin's force, the drag and "
            "the mass and inertia it moves)"
            if scale
            else ""
        )
        out.append(
            f"{listed} cannot be separated by this session{why}: only a combination of them is determined, "
            f"they are not identifiable separately (smallest eigenvalue of their correlations {w[j]:.3g}); fix "
            "one of them (the mass, weighed) and fit the others"
        )
    return out
