"""Compile every compiled entry point of the model now (or load it from numba's cache), with
tiny inputs, so that the first real call does not pay for it. ``python -m model.warmup``
prints the seconds it took: about a minute on a fresh install, a second once cached."""

from __future__ import annotations

import time

import numpy as np


def warm_up() -> float:
    from model import FishParams, Gait, simulate, simulate_batch
    from model.lab import evaluate
    from model.replay import Schedule, predict
    from model.stepper import Stepper

    t0 = time.perf_counter()
    for variant in ("paper", "extended"):
        p = FishParams.variant(variant)
        simulate(Gait(), p, 0.01)
        simulate_batch([Gait(), Gait(freq_hz=1.5)], p, 0.01, sample_dt_s=0.005)
        s = Stepper(p)
        s.schedule(Gait(), 0.0)
        s.advance(0.02)
        predict([p, p], Schedule(times_s=(0.0,), motions=(Gait(),)), np.array([0.0, 0.01]))
    evaluate([Gait(freq_hz=4.0)], FishParams(), None)
    return time.perf_counter() - t0


if __name__ == "__main__":
    print(f"model compiled in {warm_up():.1f} s")
