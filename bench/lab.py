"""The gait lab's speed (issue: the gait lab). Run: python -m bench.lab [--sweep-points N] [--runs N]

- a 32x32 and a 64x64 gait map (frequency x sweep end, every gait to its periodic steady
  state, warm started from the coarse grid), as model.lab.evaluate_points computes it for
  POST /api/lab/map: wall time, median and range of several runs, and the simulated time the
  gaits needed to settle;
- the warm start: cycles a 32x32 map needs warm started and from rest;
- accuracy: the steady-state speed of random gaits against a plain ``simulate`` of 120 s
  (the mean over its last cycle), relative error, median and worst;
- the optimiser (max speed at 1 Hz over sweep end and power stroke): wall time, evaluations;
- a sweep of 100,000 gaits (three axes) with ``fintwin sweep`` on the local engine, on a Dask
  LocalCluster of 1 worker and of 2 workers (single-threaded processes): points per second.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import report, spread, times
from model import FishParams, Gait
from model.lab import Axis, evaluate, evaluate_points, points


def gait_map(side: int, runs: int) -> dict[str, object]:
    pts = points([Axis("gamma1_deg", 30, 90, side), Axis("freq_hz", 0.5, 2.0, side)], Gait(), FishParams())
    table = evaluate_points(pts, shape=(side, side))
    ts = times(lambda: evaluate_points(pts, shape=(side, side)), runs)
    settle = table.columns["steady_after_s"]
    return {
        "wall_s": spread(ts, 3),
        "gaits": len(pts),
        "steady_share": round(float(table.steady.mean()), 4),
        "settle_s_mean": round(float(np.nanmean(settle)), 2),
        "fish_s_per_wall_s": round(float(np.nansum(settle)) / statistics.median(ts)),
    }


def warm_start(side: int = 32) -> dict[str, object]:
    pts = points([Axis("gamma1_deg", 30, 90, side), Axis("freq_hz", 0.5, 2.0, side)], Gait(), FishParams())
    warm = evaluate_points(pts, shape=(side, side))
    cold = evaluate_points(pts, shape=(side, side), warm=False)
    diff = np.abs(warm.columns["speed_m_s"] / cold.columns["speed_m_s"] - 1)
    cycles_warm, cycles_cold = float(np.nansum(warm.columns["cycles"])), float(np.nansum(cold.columns["cycles"]))
    return {
        "cycles_warm": int(cycles_warm),
        "cycles_cold": int(cycles_cold),
        "saved": round(1 - cycles_warm / cycles_cold, 3),
        "speed_warm_vs_cold_rel_max": float(f"{np.nanmax(diff):.2e}"),
    }


def accuracy(n: int, seed: int = 11) -> dict[str, object]:
    from model import simulate_batch

    rng = np.random.default_rng(seed)
    out: dict[str, object] = {"gaits": n, "reference": "simulate 120 s, mean speed over its last cycle"}
    for variant in ("paper", "extended"):
        params = FishParams.variant(variant)
        gaits = [
            Gait.from_degrees(
                freq_hz=float(rng.uniform(0.5, 1.5)),
                gamma1_deg=float(rng.uniform(40, 90)),
                tr_pwr=float(rng.uniform(0.2, 0.45)),
                scale_right=float(rng.uniform(0.6, 1.0)),
            )
            for _ in range(n)
        ]
        table = evaluate(gaits, params)
        batch = simulate_batch(gaits, params, 120.0, sample_dt_s=1.0)  # the mean comes from its accumulators
        ref = np.array([m.mean_speed_m_s for m in batch.summaries], dtype=float)
        rel = np.abs(table.columns["speed_m_s"] / ref - 1)
        out[variant] = {
            "rel_err_median": float(f"{np.median(rel):.2e}"),
            "rel_err_max": float(f"{rel.max():.2e}"),
            "steady_share": round(float(table.steady.mean()), 3),
        }
    return out


def optimiser(runs: int) -> dict[str, object]:
    from app.lab import optimize

    def run() -> dict:
        return optimize(
            "max-speed",
            {"freq_hz": 1.0},
            {"gamma1_deg": [30, 90], "tr_pwr": [0.2, 0.5]},
            Gait().to_degrees(),
            FishParams(),
            1,
            {"variant": "paper"},
        )

    out = run()
    ts = times(run, runs)
    return {
        "wall_s": spread(ts, 2),
        "evaluations": out["evaluations"],
        "speed_m_s": round(out["metrics"]["speed_m_s"], 4),
        "grid_best_speed_m_s": round(out["grid_best"]["metrics"]["speed_m_s"], 4),
    }


def sweep_engines(points_wanted: int, runs: int) -> dict[str, object]:
    from app.sweep import make_spec, sweep

    n3 = max(2, round((points_wanted / 40) ** 0.5))
    axes = ["freq_hz=0.5:2:40", f"gamma1_deg=30:90:{n3}", f"tr_pwr=0.2:0.45:{n3}"]
    spec = make_spec(axes, Gait(), FishParams(), "paper", yes=True)
    out: dict[str, object] = {"points": spec.size, "axes": axes, "chunks": len(spec.chunks())}
    tables = {}
    for label, engine, workers in (
        ("local", "local", None),
        ("dask_1_worker", "dask", 1),
        ("dask_2_workers", "dask", 2),
    ):
        rates = []
        for _ in range(runs):
            folder = Path(tempfile.mkdtemp())
            target = folder / "sweep.csv"
            t = time.perf_counter()
            sweep(spec, target, engine=engine, workers=workers)
            rates.append(spec.size / (time.perf_counter() - t))
            tables[label] = target.read_text()
        out[f"{label}_points_per_s"] = spread(rates, 0)
    out["dask_2_over_1"] = round(
        out["dask_2_workers_points_per_s"]["median"]  # type: ignore[index]
        / out["dask_1_worker_points_per_s"]["median"],
        3,
    )  # type: ignore[index]
    out["dask_2_over_local"] = round(
        out["dask_2_workers_points_per_s"]["median"]  # type: ignore[index]
        / out["local_points_per_s"]["median"],
        3,
    )  # type: ignore[index]
    out["same_table_on_every_engine"] = len(set(tables.values())) == 1
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--sweep-points", type=int, default=100_000)
    ap.add_argument("--sweep-runs", type=int, default=2)
    ap.add_argument("--accuracy-gaits", type=int, default=200)
    args = ap.parse_args()
    evaluate([Gait()], FishParams())  # compile (or load the cache) first
    figures: dict[str, object] = {
        "map_32x32": gait_map(32, args.runs),
        "map_64x64": gait_map(64, args.runs),
        "warm_start": warm_start(),
        "accuracy": accuracy(args.accuracy_gaits),
        "optimiser": optimiser(max(1, args.runs // 2)),
    }
    if args.sweep_points > 0:
        figures["sweep"] = sweep_engines(args.sweep_points, args.sweep_runs)
    report("lab", figures)


if __name__ == "__main__":
    main()
