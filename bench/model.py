"""Model speed and accuracy (issue: the fish model). Run: python -m bench.model

Figures, in one run, against a naive reference (bench/naive.py: a straight port, a Python
loop over the elements, the same dt, elements and boundary handling):
- single trajectory: simulated seconds per wall second;
- live stepper: wall time to advance 10 ms of robot time (one IMU sample at 100 Hz);
- batch: fish-seconds per wall second for 1,000 gaits x 10 s;
- accuracy: the defaults against a converged run (dt / 4, 64 elements, RK4).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from bench.common import best_of, report
from bench.naive import simulate_naive
from model import FishParams, Gait, Numerics, simulate, simulate_batch
from model.params import DEG
from model.stepper import Stepper


def gaits(n: int, seed: int = 0) -> list[Gait]:
    rng = np.random.default_rng(seed)
    return [Gait(freq_hz=float(rng.uniform(0.5, 1.5)), tr_pwr=float(rng.uniform(0.25, 0.4)),
                 tr_rec=float(rng.uniform(0.4, 0.55)), gamma1_rad=float(rng.uniform(40, 90)) * DEG,
                 scale_right=float(rng.uniform(0.5, 1.0))) for _ in range(n)]


def stepper_us(params: FishParams, backend: str, calls: int) -> float:
    s = Stepper(params, backend=backend)
    s.schedule(Gait(), 0.0)
    s.advance(0.01)
    t = time.perf_counter()
    for k in range(2, calls + 2):
        s.advance(k * 0.01)
    return (time.perf_counter() - t) / calls * 1e6


def main() -> None:
    figures: dict[str, object] = {}
    for variant in ("paper", "extended"):
        p = FishParams.variant(variant)
        simulate(Gait(), p, 1.0)                       # compile (or load the cache) first
        simulate_batch(gaits(2), p, 0.1, sample_dt_s=0.01)
        single = best_of(lambda: simulate(Gait(), p, 10.0), 5)
        single_np = best_of(lambda: simulate(Gait(), p, 1.0, backend="numpy"), 1)
        step = min(stepper_us(p, "numba", 3000) for _ in range(3))
        step_np = stepper_us(p, "numpy", 50)
        batch_gaits = gaits(1000)
        batch = best_of(lambda: simulate_batch(batch_gaits, p, 10.0, sample_dt_s=0.01), 3)
        batch_np = best_of(lambda: simulate_batch(batch_gaits[:100], p, 1.0, sample_dt_s=0.01, backend="numpy"), 1)
        converged = dataclasses.replace(p, numerics=Numerics(dt_s=2.5e-4, n_elements=64, method="rk4"))
        ref = simulate(Gait(), converged, 10.0).summary
        run = simulate(Gait(), p, 10.0).summary
        figures[variant] = {
            "single_sim_s_per_wall_s": round(10.0 / single, 1),
            "single_numpy_sim_s_per_wall_s": round(1.0 / single_np, 2),
            "stepper_us_per_10ms": round(step, 2),
            "stepper_x_real_time": round(10_000 / step, 0),
            "stepper_numpy_us_per_10ms": round(step_np, 0),
            "batch_fish_s_per_wall_s": round(10_000 / batch, 0),
            "batch_wall_s_1000x10s": round(batch, 2),
            "batch_numpy_fish_s_per_wall_s": round(100 / batch_np, 1),
            "error_vs_converged": {
                "mean_speed_pct": round(100 * (run.mean_speed_m_s / ref.mean_speed_m_s - 1), 4),
                "peak_thrust_pct": round(100 * (run.peak_thrust_N / ref.peak_thrust_N - 1), 4),
            },
        }
    p = FishParams()
    t = time.perf_counter()
    simulate_naive(Gait(), p, 1.0)
    naive = time.perf_counter() - t
    figures["naive_reference_paper"] = {
        "single_sim_s_per_wall_s": round(1.0 / naive, 3),
        "stepper_us_per_10ms": round(naive / 100 * 1e6, 0),
        "batch_fish_s_per_wall_s": round(1.0 / naive, 3),
    }
    paper = figures["paper"]
    figures["speedup_vs_naive"] = {
        "single": round(paper["single_sim_s_per_wall_s"] * naive, 0),
        "stepper": round(naive / 100 * 1e6 / paper["stepper_us_per_10ms"], 0),
        "batch": round(paper["batch_fish_s_per_wall_s"] * naive, 0),
    }
    report("model", figures)


if __name__ == "__main__":
    main()
