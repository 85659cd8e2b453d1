"""The estimator's speed (issue 20). Run: python -m bench.estimator

Figures, each the median and range of several runs: wall time per IMU update (propagate the
19 sigma points through the model in SIMD lanes, then correct), at 100 Hz and at 1 kHz of
robot time, on the default gait, for the `extended` and `paper` variants; the same with the
force scale in the state (21 points); and a position fix. Target: at most 100 us per update
at 1 kHz (10% of one core). Beside them, in the same sitting, the live stepper's wall time per
10 ms (bench/model.py's figure): one fish, one call, the yardstick of a shared machine's load.
"""

from __future__ import annotations

import time

import numpy as np

from bench.common import report, spread
from bench.model import stepper_us
from model import FishParams, Gait, simulate
from model.estimator import Estimator


def update_us(params: FishParams, rate_hz: float, seconds: float, force_scale: bool = False) -> float:
    dt = 1.0 / rate_hz
    truth = simulate(Gait(), params, seconds + 1.0, sample_dt_s=dt)
    imu = np.stack([truth["imu_ax_m_s2"], truth["imu_ay_m_s2"], truth["imu_gz_rad_s"]], axis=1)
    imu = imu + np.random.default_rng(0).normal(0.0, [0.03, 0.03, 0.0015], imu.shape)
    t, ph = truth["t_s"], truth["phase"]
    est = Estimator(params, estimate_force_scale=force_scale)
    est.schedule(Gait(), 0.0)
    warm = int(round(1.0 * rate_hz))
    for k in range(1, warm):
        est.update_imu(t[k], *imu[k], phase=ph[k])
    start = time.perf_counter()
    n = 0
    for k in range(warm, len(t)):
        est.update_imu(float(t[k]), float(imu[k, 0]), float(imu[k, 1]), float(imu[k, 2]), phase=float(ph[k]))
        n += 1
    return (time.perf_counter() - start) / n * 1e6


def fix_us(params: FishParams, calls: int = 2000) -> float:
    est = Estimator(params)
    est.schedule(Gait(), 0.0)
    est.predict_to(1.0)
    start = time.perf_counter()
    for _ in range(calls):
        est.update_position(0.1, 0.0, 0.005)
    return (time.perf_counter() - start) / calls * 1e6


def main(runs: int = 5) -> None:
    update_us(FishParams.variant("extended"), 100.0, 1.0)  # compile (or load the cache) first
    figures: dict[str, object] = {}
    for v in ("extended", "paper"):
        p = FishParams.variant(v)
        figures[v] = {
            "update_us_100hz": spread([update_us(p, 100.0, 10.0) for _ in range(runs)], 1),
            "update_us_1khz": spread([update_us(p, 1000.0, 3.0) for _ in range(runs)], 1),
        }
    p = FishParams.variant("extended")
    figures["extended_with_force_scale"] = {
        "update_us_100hz": spread([update_us(p, 100.0, 10.0, True) for _ in range(runs)], 1),
        "update_us_1khz": spread([update_us(p, 1000.0, 3.0, True) for _ in range(runs)], 1),
    }
    figures["position_fix_us"] = spread([fix_us(p) for _ in range(runs)], 1)
    figures["stepper_us_per_10ms_extended"] = spread([stepper_us(p, "numba", 3000) for _ in range(runs)], 2)
    report("estimator", figures)


if __name__ == "__main__":
    main()
