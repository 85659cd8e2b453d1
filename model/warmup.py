"""Compile every compiled entry point of the model now (or load it from numba's cache), with
tiny inputs, so that the first real call does not pay for it (issue 23: "a fresh install that
is ready"). ``python -m model.warmup`` prints the seconds each part took: minutes on a fresh
install of a busy 2-core machine, a second once cached.

numba keeps the machine code in its cache beside the source (``__pycache__``), which every later
process loads in a fraction of a second. The parts (``PARTS``) are what the live twin, the gait
lab and the fit run: a part's tiny input takes the same compiled path as the real work. The
test suite runs them once before its workers start (``tests/conftest.py``); ``fintwin serve``
runs them at its first start as a low-priority background job no time limit stops; a map, an
optimisation or a fit runs its own part first and its time limit counts from there
(``app.jobs``, ``CLOCK_RESTART``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

PARTS = {
    "stepper": "the live stepper and simulate",
    "estimator": "the estimator's lanes",
    "lab": "the gait lab's batch",
    "fit": "the fit's replay",
}
# The parts in two groups of about the same compile time (143 + 15 s and 60 + 105 s on a cold
# cache of a 2-core AMD EPYC), one a core: how the test suite and .ci/run compile them.
GROUPS = (("stepper", "estimator"), ("lab", "fit"))


def _stepper() -> None:
    from model import FishParams, Gait, simulate, simulate_batch
    from model.params import BUILT_IN_VARIANTS
    from model.stepper import Stepper

    for variant in BUILT_IN_VARIANTS:
        p = FishParams.variant(variant)
        simulate(Gait(), p, 0.01)
        simulate_batch([Gait(), Gait(freq_hz=1.5)], p, 0.01, sample_dt_s=0.005)
        s = Stepper(p)
        s.schedule(Gait(), 0.0)
        s.advance(0.02)


def _estimator() -> None:
    from model import FishParams, Gait
    from model.estimator import Estimator
    from model.params import Options

    for disturbances in (True, False):
        e = Estimator(FishParams(options=Options.extended()), disturbances=disturbances)
        e.schedule(Gait(), 0.0)
        e.update_imu(0.01, 0.0, 0.0, 0.0, phase=0.01)
        e.update_imu(0.02, 0.0, 0.0, 0.0, phase=0.02)
        e.update_position(0.0, 0.0, 0.01)


def _lab() -> None:
    from model import FishParams, Gait
    from model.lab import Axis, evaluate, evaluate_points, points
    from model.params import Options

    evaluate([Gait(freq_hz=4.0)], FishParams(), None)
    evaluate_points(points([Axis("freq_hz", 1.0, 1.2, 2)], Gait(), FishParams(options=Options.extended())), shape=(2,))


def _fit() -> None:
    from model import FishParams, Gait
    from model.params import BUILT_IN_VARIANTS
    from model.replay import Schedule, predict

    for variant in BUILT_IN_VARIANTS:
        p = FishParams.variant(variant)
        predict([p, p], Schedule(times_s=(0.0,), motions=(Gait(),)), np.array([0.0, 0.01]))


RUN: dict[str, Callable[[], None]] = {"stepper": _stepper, "estimator": _estimator, "lab": _lab, "fit": _fit}


def warm_up(parts: Iterable[str] = tuple(PARTS), progress: Callable[[dict[str, Any]], None] | None = None) -> float:
    """Compile ``parts`` (names of ``PARTS``); the seconds it took. ``progress`` gets
    ``{"done": n, "of": N, "stage": ..., "clock": "compiling"}`` before each part and
    ``"clock": "restart"`` at the end (``app.jobs``: a job's time limit counts from there)."""
    names = list(parts)
    for name in names:
        if name not in RUN:
            raise ValueError(f"no part {name!r} to compile: {', '.join(PARTS)}")
    t0 = time.perf_counter()
    for k, name in enumerate(names):
        if progress is not None:
            progress(
                {
                    "done": k,
                    "of": len(names),
                    "stage": f"compiling {PARTS[name]} (once after an install)",
                    "clock": "compiling",
                }
            )
        RUN[name]()
    if progress is not None:
        progress({"done": len(names), "of": len(names), "stage": "compiled", "clock": "restart"})
    return time.perf_counter() - t0


def warm_up_job(progress: Callable[[Any], None] | None = None) -> float:
    """:func:`warm_up` of every part, as a worker job (``app.jobs``)."""
    return warm_up(progress=progress)


if __name__ == "__main__":
    for part in PARTS:
        print(f"{PARTS[part]}: {warm_up([part]):.1f} s", flush=True)
