"""Model speed and accuracy (issue: the fish model; the gait lab's batch). Run: python -m bench.model

Figures, each the median and range of several runs, against a naive reference (bench/naive.py:
a straight port, a Python loop over the elements, the same dt, elements and boundary handling):
- single trajectory: simulated seconds per wall second (a sample every step, and every 10 ms);
- live stepper: wall time to advance 10 ms of robot time (one IMU sample at 100 Hz);
- batch: fish-seconds per wall second for 1,000 gaits x 10 s, a sample every 10 ms (the
  members in SIMD lanes, both cores);
- accuracy: the defaults against a converged run (dt / 4, 64 elements, RK4).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from bench.common import rate, report, spread, times
from bench.naive import simulate_naive
from model import FishParams, Gait, Numerics, simulate, simulate_batch
from model.params import DEG
from model.stepper import Stepper


def gaits(n: int, seed: int = 0) -> list[Gait]:
    rng = np.random.default_rng(seed)
    return [
        Gait(
            freq_hz=float(rng.uniform(0.5, 1.5)),
            tr_pwr=float(rng.uniform(0.25, 0.4)),
            tr_rec=float(rng.uniform(0.4, 0.55)),
            gamma1_rad=float(rng.uniform(40, 90)) * DEG,
            scale_right=float(rng.uniform(0.5, 1.0)),
        )
        for _ in range(n)
    ]


def stepper_us(params: FishParams, backend: str, calls: int) -> float:
    s = Stepper(params, backend=backend)
    s.schedule(Gait(), 0.0)
    s.advance(0.01)
    t = time.perf_counter()
    for k in range(2, calls + 2):
        s.advance(k * 0.01)
    return (time.perf_counter() - t) / calls * 1e6


def variant_figures(p: FishParams, runs: int) -> dict[str, object]:
    simulate(Gait(), p, 1.0)  # compile (or load the cache) first
    simulate_batch(gaits(2), p, 0.1, sample_dt_s=0.01)
    batch_gaits = gaits(1000)
    converged = dataclasses.replace(p, numerics=Numerics(dt_s=2.5e-4, n_elements=64, method="rk4"))
    ref = simulate(Gait(), converged, 10.0).summary
    run = simulate(Gait(), p, 10.0).summary
    assert ref.mean_speed_m_s and run.mean_speed_m_s
    return {
        "single_sim_s_per_wall_s": rate(10.0, times(lambda: simulate(Gait(), p, 10.0), runs)),
        "single_sparse_sim_s_per_wall_s": rate(10.0, times(lambda: simulate(Gait(), p, 10.0, sample_dt_s=0.01), runs)),
        "single_numpy_sim_s_per_wall_s": rate(1.0, times(lambda: simulate(Gait(), p, 1.0, backend="numpy"), 1), 2),
        "stepper_us_per_10ms": spread([stepper_us(p, "numba", 3000) for _ in range(runs)], 2),
        "stepper_numpy_us_per_10ms": spread([stepper_us(p, "numpy", 50)], 0),
        "batch_fish_s_per_wall_s": rate(
            10_000, times(lambda: simulate_batch(batch_gaits, p, 10.0, sample_dt_s=0.01), runs, warmup=1)
        ),
        "batch_numpy_fish_s_per_wall_s": rate(
            100, times(lambda: simulate_batch(batch_gaits[:100], p, 1.0, sample_dt_s=0.01, backend="numpy"), 1), 1
        ),
        "error_vs_converged": {
            "mean_speed_pct": round(100 * (run.mean_speed_m_s / ref.mean_speed_m_s - 1), 4),
            "peak_thrust_pct": round(100 * (run.peak_thrust_N / ref.peak_thrust_N - 1), 4),
        },
    }


def main(runs: int = 5) -> None:
    figures: dict[str, object] = {v: variant_figures(FishParams.variant(v), runs) for v in ("paper", "extended")}
    p = FishParams()
    naive = times(lambda: simulate_naive(Gait(), p, 1.0), 3)
    figures["naive_reference_paper"] = {"single_sim_s_per_wall_s": rate(1.0, naive, 3)}
    report("model", figures)


if __name__ == "__main__":
    main()
