"""Calibration speed. Run: python -m bench.calibration [--runs 5]

Records two sessions of 60 s of robot time over three gaits on the simulated robot (as fast as
it can run, ``realtime=0``): one whose truth is the model with a force scale of 0.6 and a 60 ms
servo lag, no noise; one on the parametric truth (unmodelled servo dynamics and IMU mount, noise;
the default before the MuJoCo truth: ``python -m bench.mujoco_session`` fits that one).
Then fits each (``app.calibrate.fit_session``, what ``fintwin sessions fit`` and
``POST /api/sessions/{id}/fit`` run) for the default three parameters plus the IMU's biases:
wall time of each fit, the median and range of several runs (target <= 10 s), the fitted
values and the held-out RMSE of the forward acceleration before and after.

``--truth-only``: no server; a 60 s session of three gaits on a random parametric truth
(``app.testing.truth_session``: the simulated robot's body and sensors, noise on), fitted by
``model.calibrate.fit`` with its profile intervals and without (what they cost), after one
warm fit; then the coverage of each parameter's 95% interval over ``--truths`` truths drawn at
random (``tests/test_calibration_fit.py``'s ranges and session).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import httpx

from app.calibrate import fit_session
from app.testing import Serve, wait_for
from bench.common import report, spread, times

GAITS = (
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
)
ROBOTS = {
    "model_force_0.6_lag_60ms": (
        "sim://?truth=model&noise=0&truth.fin.force_scale=0.6&truth.servos.lag_s=0.06&realtime=0&seed=21",
        "paper",
    ),
    "parametric_truth": ("sim://?realtime=0&seed=22&truth=parametric", "extended"),
}


def record(data: Path, url: str, seconds_per_gait: float = 20.0) -> int:
    with Serve("--link", url, "--no-viser", "--refit-s", "0", data_dir=data) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        sid = int(api.post("/api/sessions", json={"name": "three gaits, 60 s"}).json()["id"])
        for k, g in enumerate(GAITS, start=1):
            api.put("/api/gait", json=g).raise_for_status()
            wait_for(
                lambda k=k: api.get(f"/api/sessions/{sid}").json()["duration_s"] >= k * seconds_per_gait,
                300,
                what=f"gait {k} recorded",
            )
        api.post(f"/api/sessions/{sid}/stop").raise_for_status()
    return sid


def truth_only(runs: int, truths: int, seed: int) -> dict[str, object]:
    import numpy as np

    from app.testing import truth_session
    from model import FishParams
    from model.calibrate import fit
    from tests.test_calibration_fit import MIXED, PARAMS, covered, fit_truths, random_truth, url_of

    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    rec, _ = truth_session(url_of(truth), MIXED, 20.0, seed=seed)
    start = FishParams.variant("extended")
    fit(rec, start, PARAMS)  # warm: compiled, caches touched
    with_profile = times(lambda: fit(rec, start, PARAMS), runs)
    jacobian_only = times(lambda: fit(rec, start, PARAMS, profile=False), runs)
    out: dict[str, object] = {
        "session_s": round(float(rec.t_s[-1] - rec.t_s[0]), 2),
        "truth": truth,
        "fit_wall_s_with_profile": spread(with_profile, 2),
        "fit_wall_s_jacobian_only": spread(jacobian_only, 2),
    }
    if truths:
        ts, reports = fit_truths(truths, seed + 1)
        out["coverage"] = {"truths": truths, "covered": covered(ts, reports), "seed": seed + 1, "params": list(PARAMS)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--truth-only", action="store_true", help="no server: fit times and coverage on truth sessions")
    ap.add_argument("--truths", type=int, default=20, help="with --truth-only: truths for the coverage (0: none)")
    ap.add_argument("--seed", type=int, default=21)
    args = ap.parse_args()
    if args.truth_only:
        report("calibration_truth", truth_only(args.runs, args.truths, args.seed))
        return
    figures: dict[str, object] = {}
    for name, (url, start) in ROBOTS.items():
        data = Path(tempfile.mkdtemp())
        sid = record(data, url)
        out = fit_session(data, sid, start=start)
        ts = times(lambda data=data, sid=sid, start=start: fit_session(data, sid, start=start), args.runs)
        figures[name] = {
            "start": start,
            "fit_wall_s": spread(ts, 2),
            "fitted": {k: round(v["value"], 4) for k, v in out["fitted"].items()},
            "holdout_rmse_accel_x_before": out["before"]["holdout"]["accel_x"],
            "holdout_rmse_accel_x_after": out["after"]["holdout"]["accel_x"],
            "holdout_rmse_yaw_rate_before": out["before"]["holdout"]["yaw_rate"],
            "holdout_rmse_yaw_rate_after": out["after"]["holdout"]["yaw_rate"],
        }
    report("calibration", figures)


if __name__ == "__main__":
    main()
