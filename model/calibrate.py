"""Calibration: fit the model to a recorded session of its robot.

The session's commands are replayed through the model at the robot's own sample times
(:mod:`model.replay`) and chosen parameters are fitted by bounded least squares
(``scipy.optimize.least_squares``, trust region) to the measured forward and lateral
acceleration and yaw rate, each weighted by its noise, with the IMU's three biases always
estimated too. The last ``holdout`` fraction of every gait segment is never fitted: the
RMSE there says how well the fit predicts what it did not see.

The result says how sure it is: 95% intervals from the Jacobian at the solution (widened for
residuals that are not independent), the parameters' correlations, and warnings when the
session cannot tell a parameter (one gait only, a correlation above 0.95, an interval wider
than the value, a parameter that does not change the prediction, a value at its bound), and
what is left: a channel of which the fitted model explains less than half of the held-out
variation (the rest is the model's form, which no value of these parameters changes).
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

from model.errors import ParameterError
from model.params import FishParams
from model.replay import Schedule, predict
from model.simulate import State

CHANNELS = ("accel_x", "accel_y", "yaw_rate")
DEFAULT_PARAMS = ("fin.force_scale", "servos.lag_s", "body.drag_coefficient")
BIASES = ("bias.accel_x_m_s2", "bias.accel_y_m_s2", "bias.yaw_rate_rad_s")
NOISE_FLOOR = (2e-3, 2e-3, 2e-4)        # m/s^2, m/s^2, rad/s: the protocol's resolution, about
# Where the common parameters may go during a fit (physical ranges); others: a factor 20 around the start
BOUNDS = {"fin.force_scale": (0.02, 5.0), "servos.lag_s": (0.0, 0.5), "body.drag_coefficient": (0.0, 5.0),
          "body.lateral_drag_coefficient": (0.0, 10.0), "fin.chord_m": (0.005, 0.5), "fin.span_m": (0.01, 0.5),
          "body.mass_kg": (0.05, 50.0), "body.yaw_inertia_kg_m2": (1e-5, 1.0)}
STEP = {"servos.lag_s": 1e-3}           # finite-difference steps where the default (0.1%) is too small
_G = 9.81                               # m/s^2, as model.attitude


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
    (:meth:`as_measured`) and compares like with like."""

    t_s: np.ndarray
    meas: np.ndarray                                   # (n, 3)
    schedule: Schedule
    segments: tuple[tuple[float, float], ...]
    initial: State = field(default_factory=State)
    level_gain_per_s: float | None = None

    def __post_init__(self) -> None:
        if self.meas.shape != (len(self.t_s), 3):
            raise ValueError("meas must hold three channels per sample")

    def as_measured(self, pred: np.ndarray) -> np.ndarray:
        """A prediction (n, 3: forward and lateral acceleration, yaw rate) as this recording
        measured it: levelled as its ``meas`` were, when they were."""
        if self.level_gain_per_s is None:
            return pred
        return level_response(self.t_s, pred, np.all(np.isfinite(self.meas), axis=1), self.level_gain_per_s)


def level_response(t_s: np.ndarray, pred: np.ndarray, ok: np.ndarray, gain_per_s: float,
                   block: int = 64) -> np.ndarray:
    """What ``model.attitude.level_series`` makes of the model's IMU on a level hull (specific
    force ``pred[:, 0:2]`` and g on z, yaw rate ``pred[:, 2]``, the gyro's x and y zero), to
    first order in the tilt: the filter's estimated "up" e follows the measured specific force
    through a first-order low pass, e_n = (1 - k dt) R(-r dt) e_(n-1) + k dt a_n / |a_n| (from
    level at the first sample; no step across a gap, as the filter does), and levelling takes
    g e off the horizontal axes. Only the ``ok`` samples move it (the rest are the filter's
    skipped ones). Vectorised as a complex recurrence solved in blocks; within 1e-4 of the
    filter itself. (n, 3): the forward and lateral channels levelled, the yaw rate as it was."""
    p = np.array(pred, dtype=np.float64, copy=True)
    idx = np.flatnonzero(ok)
    n = len(idx)
    if n == 0:
        return p
    t, ax, ay, r = t_s[idx], p[idx, 0], p[idx, 1], p[idx, 2]
    bad = ~(np.isfinite(ax) & np.isfinite(ay) & np.isfinite(r))   # no prediction: it moves nothing, stays NaN
    ax, ay, r = np.where(bad, 0.0, ax), np.where(bad, 0.0, ay), np.where(bad, 0.0, r)
    dt = np.diff(t, prepend=t[0])
    step = (dt > 0) & (dt <= 1.0)
    step[0] = False
    alpha = np.where(step, np.minimum(gain_per_s * dt, 0.999), 0.0)
    drive = alpha * (ax + 1j * ay) / np.sqrt(ax * ax + ay * ay + _G * _G)
    decay = (1.0 - alpha) * np.exp(-1j * np.where(step, r * dt, 0.0))
    m = -(-n // block) * block
    flat_c = np.ones(m, dtype=complex)
    flat_b = np.zeros(m, dtype=complex)
    flat_c[:n], flat_b[:n] = decay, drive
    c, b = flat_c.reshape(-1, block), flat_b.reshape(-1, block)
    P = np.cumprod(c, axis=1)                          # |P| >= 0.001 ** 64 = 1e-192: no underflow
    local = P * np.cumsum(b / P, axis=1)               # each block from zero
    before = np.empty(len(c), dtype=complex)           # e at the end of the block before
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
    values: np.ndarray
    ci95: np.ndarray                                   # (k, 2)
    biases: np.ndarray
    biases_ci95: np.ndarray
    correlation: np.ndarray
    before: dict[str, dict[str, float | None]]
    after: dict[str, dict[str, float | None]]
    warnings: tuple[str, ...]
    params: FishParams                                 # the starting parameters with the fitted values
    elapsed_s: float
    iterations: int
    prediction: np.ndarray                             # (n, 3): the fitted model, biases included

    def report(self) -> dict[str, Any]:
        """As ``fintwin sessions fit --json`` prints it."""
        names = (*self.names, *BIASES)
        values = np.concatenate([self.values, self.biases])
        cis = np.concatenate([self.ci95, self.biases_ci95])
        fitted = {n: {"value": _num(v), "ci95": [_num(lo), _num(hi)]}
                  for n, v, (lo, hi) in zip(names, values, cis, strict=True)}
        corr = {a: {b: _num(self.correlation[i, j]) for j, b in enumerate(names) if j != i}
                for i, a in enumerate(names)}
        return {"fitted": fitted, "before": self.before, "after": self.after, "correlation": corr,
                "warnings": list(self.warnings), "elapsed_s": round(self.elapsed_s, 3), "iterations": self.iterations}


def _num(x: float) -> float | None:
    x = float(x)
    return round(x, 9) if math.isfinite(x) else None


def check_names(params: FishParams, names: Sequence[str]) -> list[str]:
    """The parameters to fit, refused with the reason if one does not exist or is no number."""
    out = []
    for name in names:
        name = name.strip()
        value = params.value(name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f"FishParams.{name}", value, "cannot be fitted: it is not a number")
        if name in out:
            raise ParameterError(f"FishParams.{name}", value, "is named twice")
        out.append(name)
    if not out:
        raise ParameterError("params", "", "name at least one parameter to fit")
    return out


def with_values(params: FishParams, names: Sequence[str], values: Sequence[float] | np.ndarray) -> FishParams:
    overrides: dict[str, dict[str, Any]] = {}
    for name, v in zip(names, values, strict=True):
        section, key = name.split(".", 1)
        overrides.setdefault(section, {})[key] = float(v)
    return params.with_overrides(overrides)


def noise(meas: np.ndarray) -> np.ndarray:
    """Each channel's noise: the robust spread of successive differences (white noise doubles
    in variance across a difference), floored at the sensors' resolution."""
    d = np.diff(meas, axis=0)
    mad = np.nanmedian(np.abs(d - np.nanmedian(d, axis=0)), axis=0)
    return np.maximum(1.4826 * mad / math.sqrt(2.0), NOISE_FLOOR)


def holdout_mask(t_s: np.ndarray, segments: Sequence[tuple[float, float]], fraction: float) -> np.ndarray:
    """True for the samples in the last ``fraction`` of each gait segment."""
    out = np.zeros(len(t_s), dtype=bool)
    for start, end in segments:
        cut = end - fraction * (end - start)
        out |= (t_s >= cut) & (t_s < end)
    return out


def rmse(pred: np.ndarray, meas: np.ndarray, mask: np.ndarray) -> dict[str, float | None]:
    out = {}
    for k, ch in enumerate(CHANNELS):
        ok = mask & np.isfinite(pred[:, k]) & np.isfinite(meas[:, k])
        out[ch] = None if ok.sum() < 2 else round(float(np.sqrt(np.mean((pred[ok, k] - meas[ok, k]) ** 2))), 9)
    return out


def fit(recording: Recording, start: FishParams, names: Sequence[str] = DEFAULT_PARAMS, holdout: float = 0.3,
        progress: Callable[[dict[str, Any]], None] | None = None, max_evaluations: int = 60) -> FitResult:
    """Fit ``names`` (dotted parameters of ``start``) and the IMU's biases to ``recording``."""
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
    sigma = noise(rec.meas[fitted])
    x0 = np.array([float(start.value(n)) for n in names])
    lo, hi = _bounds(names, x0)
    x0 = np.clip(x0, lo, hi)
    steps = np.array([STEP.get(n, 1e-3 * max(abs(v), 1e-2)) for n, v in zip(names, x0, strict=True)])
    k = len(names)
    cache: dict[bytes, np.ndarray] = {}
    evaluations = 0

    def run(xs: list[np.ndarray]) -> list[np.ndarray]:
        nonlocal evaluations
        todo = [x for x in xs if x.tobytes() not in cache]
        if todo:
            out = predict([with_values(start, names, x) for x in todo], rec.schedule, rec.t_s, rec.initial)
            for x, p in zip(todo, out, strict=True):
                cache[x.tobytes()] = rec.as_measured(p[:, :3])
            evaluations += len(todo)
        return [cache[x.tobytes()] for x in xs]

    def residuals(z: np.ndarray) -> np.ndarray:
        (p,) = run([z[:k]])
        r = (p[fitted] + z[k:] - rec.meas[fitted]) / sigma
        return np.nan_to_num(r, nan=0.0).ravel()

    def jacobian(z: np.ndarray) -> np.ndarray:
        x = z[:k]
        probes = []
        for i in range(k):
            xi = x.copy()
            h = steps[i] if x[i] + steps[i] <= hi[i] else -steps[i]
            xi[i] += h
            probes.append((xi, h))
        base, *moved = run([x] + [p for p, _ in probes])
        J = np.zeros((int(fitted.sum()) * 3, k + 3))
        for i, ((_, h), p) in enumerate(zip(probes, moved, strict=True)):
            J[:, i] = np.nan_to_num(((p[fitted] - base[fitted]) / h / sigma).ravel())
        for c in range(3):
            col = np.zeros((int(fitted.sum()), 3))
            col[:, c] = 1.0 / sigma[c]
            J[:, k + c] = col.ravel()
        if progress is not None:
            progress({"evaluations": evaluations, "cost": float(0.5 * np.sum(residuals(z) ** 2))})
        return J

    (p_start,) = run([x0])
    z0 = np.concatenate([x0, np.nanmean(rec.meas[fitted] - p_start[fitted], axis=0)])
    # a parameter that does not change the prediction (its extension off) stays where it is
    J0 = jacobian(z0)
    norms = np.linalg.norm(J0[:, :k], axis=0)
    live = norms > 1e-9 * max(norms.max(initial=0.0), 1e-300)
    free = np.r_[live, [True] * 3]

    def residuals_free(zf: np.ndarray) -> np.ndarray:
        z = z0.copy()
        z[free] = zf
        return residuals(z)

    def jacobian_free(zf: np.ndarray) -> np.ndarray:
        z = z0.copy()
        z[free] = zf
        return jacobian(z)[:, free]

    lo_z, hi_z = np.r_[lo, [-np.inf] * 3], np.r_[hi, [np.inf] * 3]
    sol = least_squares(residuals_free, z0[free], jac=jacobian_free, bounds=(lo_z[free], hi_z[free]), method="trf",
                        x_scale="jac", max_nfev=max_evaluations)
    zs = z0.copy()
    zs[free] = sol.x
    x, b = zs[:k], zs[k:]
    J = jacobian(zs)
    r = residuals(zs)
    cov = np.full((k + 3, k + 3), np.nan)
    cov[np.ix_(free, free)] = _covariance(J[:, free], r)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    se[~free] = np.inf
    ci = np.column_stack([zs - 1.96 * se, zs + 1.96 * se])
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(se, se)
    (p_after,) = run([x])
    after_pred = p_after + b
    report_before = {"fit": rmse(p_start, rec.meas, fitted), "holdout": rmse(p_start, rec.meas, held)}
    report_after = {"fit": rmse(after_pred, rec.meas, fitted), "holdout": rmse(after_pred, rec.meas, held)}
    warnings = _warnings(names, x, se[:k], corr[:k, :k], live, rec, lo, hi)
    warnings += _left(after_pred, rec.meas, held, sigma)
    return FitResult(names=tuple(names), values=x, ci95=ci[:k], biases=b, biases_ci95=ci[k:], correlation=corr,
                     before=report_before, after=report_after, warnings=tuple(warnings),
                     params=with_values(start, names, x), elapsed_s=time.perf_counter() - t0,
                     iterations=int(sol.nfev), prediction=after_pred)


def _bounds(names: Sequence[str], x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lo, hi = [], []
    for n, v in zip(names, x0, strict=True):
        if n in BOUNDS:
            a, b = BOUNDS[n]
        elif v > 0:
            a, b = v / 20.0, v * 20.0
        elif v < 0:
            a, b = v * 20.0, v / 20.0
        else:
            a, b = -1.0, 1.0
        lo.append(a)
        hi.append(b)
    return np.array(lo), np.array(hi)


def _covariance(J: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The parameters' covariance from the Jacobian at the solution, scaled by the residuals'
    variance and widened by their correlation in time (successive samples are not independent:
    a model error lasts), through the effective number of samples N (1 - rho) / (1 + rho)."""
    m, p = J.shape
    s2 = float(r @ r) / max(1, m - p)
    per = r.reshape(-1, 3)
    rhos = [np.corrcoef(per[:-1, c], per[1:, c])[0, 1] for c in range(3) if per[:, c].std() > 0]
    rho = float(np.clip(np.nan_to_num(np.mean(rhos)) if rhos else 0.0, 0.0, 0.99))
    return np.linalg.pinv(J.T @ J) * s2 * (1 + rho) / (1 - rho)


def _left(pred: np.ndarray, meas: np.ndarray, held: np.ndarray, sigma: np.ndarray) -> list[str]:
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
            out.append(f"what is left: {ch}: the fitted model explains {100 * max(explained, 0.0):.0f}% of the "
                       f"held-out variation (RMSE {err:.3g} against a spread of {spread:.3g}); the rest is not in "
                       "these parameters but in the model's form (docs/calibration.md)")
    return out


def _warnings(names, x, se, corr, live, rec: Recording, lo, hi) -> list[str]:
    out = []
    gaits = {dataclasses.astuple(g) for g in rec.schedule.gaits}
    if len(gaits) < 2:
        out.append("the session ran one gait only: its parameters are told apart by one motion; record two or three "
                   "different gaits for a fit that holds across gaits")
    for i, n in enumerate(names):
        if not live[i]:
            out.append(f"{n} does not change the prediction in this session (is the extension it belongs to switched "
                       "off, as body drag is in the paper variant?): it was not fitted; leave it out of --params")
        elif not math.isfinite(se[i]) or 1.96 * se[i] > abs(x[i]):
            out.append(f"{n} = {x[i]:.4g} +- {1.96 * se[i]:.2g}: the interval is wider than the value, the session "
                       "cannot tell it")
        tol = 1e-5 * (hi[i] - lo[i])         # the trust region keeps a bounded value just inside its bound
        at_lo, at_hi = x[i] <= lo[i] + tol, x[i] >= hi[i] - tol
        if live[i] and (at_lo or at_hi):
            edge = "lower" if at_lo else "upper"
            out.append(f"{n} = {x[i]:.4g} is at its {edge} bound ({lo[i]:.4g}-{hi[i]:.4g}): the fit would take it "
                       "further, so its interval is not its uncertainty; the model's form, not this parameter, is what "
                       "is off")
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if live[i] and live[j] and math.isfinite(corr[i, j]) and abs(corr[i, j]) > 0.95:
                out.append(f"{names[i]} and {names[j]} are correlated (r = {corr[i, j]:.2f}): the session cannot tell "
                           "them apart; record other gaits, or fit one of them")
    return out
