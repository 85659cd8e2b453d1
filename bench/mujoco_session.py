"""A lab-like dataset: the standard calibration session on the MuJoCo truth, and what a fit of the
model makes of it (docs/calibration.md, "On the MuJoCo truth"). Run:
python -m bench.mujoco_session [--data DIR] [--seed 41] [--url sim://...]

Records ``SESSION`` (eight gaits of 16 s each, 128 s of robot time, as fast as the robot runs:
``realtime=0``) through ``fintwin serve`` into DIR (a temporary folder by default), then fits
it from ``extended`` with the default parameters (``model.calibrate.fit`` as
``fintwin sessions fit`` runs it: on the levelled accelerometer, the prediction through the
same filter's response) and prints the report: the fitted values with their 95% intervals,
each channel's held-out RMSE before and after, its warnings (what is left), and per gait the
forward and yaw RMSE before and after on that gait's samples. The session stays in DIR:
``fintwin sessions --data DIR fit ID`` fits it again with other parameters.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import httpx
import numpy as np

from app.calibrate import recording, report_of, start_params
from app.profiles import Profiles
from app.session.store import Store
from app.testing import Serve, wait_for
from bench.common import report
from model.calibrate import DEFAULT_PARAMS, fit
from model.replay import predict

SECONDS_PER_GAIT = 16.0
SESSION = (  # the standard session: forward, slow, fast, turns both ways
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
    {"freq_hz": 0.8, "gamma1_deg": 90, "scale_right": 0.5},
    {"freq_hz": 1.5, "gamma1_deg": 45},
    {"freq_hz": 0.5, "gamma1_deg": 90},
    {"freq_hz": 1.0, "gamma1_deg": 80, "tr_pwr": 0.4, "tr_rec": 0.4},
    {"freq_hz": 1.0, "gamma1_deg": 90, "scale_left": 0.0},
)
URL = "sim://?realtime=0&seed=41"


def record(data: Path, url: str = URL) -> int:
    """The standard session on the robot at ``url``; its id in ``data``."""
    with Serve("--link", url, "--no-viser", "--refit-s", "0", data_dir=data) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        sid = int(api.post("/api/sessions", json={"name": "standard calibration session"}).json()["id"])
        for k, g in enumerate(SESSION, start=1):
            api.put("/api/gait", json=g).raise_for_status()
            wait_for(
                lambda k=k: api.get(f"/api/sessions/{sid}").json()["duration_s"] >= k * SECONDS_PER_GAIT,
                600,
                what=f"gait {k} recorded",
            )
        api.post(f"/api/sessions/{sid}/stop").raise_for_status()
    return sid


def fitted(data: Path, sid: int) -> dict[str, object]:
    """Fit the session from ``extended`` (the default parameters and IMU biases, 30% of each
    gait held out) and judge the model before and after on each gait's samples after its first
    2 s."""
    store = Store.open(data)
    rec = recording(store, sid)
    params0, name = start_params(store, sid, "extended", Profiles(data))
    result = fit(rec, params0, list(DEFAULT_PARAMS), 0.3)
    out = report_of(result, sid, name, 0.3)
    before = rec.as_measured(predict([params0], rec.schedule, rec.t_s, rec.initial)[0][:, :3])
    t = rec.t_s
    gaits = []
    for (ts, te), g in zip(rec.segments, SESSION, strict=False):
        m = (t >= ts + 2.0) & (t < te)

        def err(pred: np.ndarray, col: int, m: np.ndarray = m) -> float:
            return round(float(np.sqrt(np.mean((rec.meas[m, col] - pred[m, col]) ** 2))), 4)

        gaits.append(
            {
                "gait": g,
                "accel_x_before": err(before, 0),
                "accel_x_after": err(result.prediction, 0),
                "yaw_rate_before": err(before, 2),
                "yaw_rate_after": err(result.prediction, 2),
            }
        )
    return {
        "fitted": {k: {"value": v["value"], "ci95": v["ci95"]} for k, v in out["fitted"].items()},
        "holdout_before": out["before"]["holdout"],
        "holdout_after": out["after"]["holdout"],
        "warnings": out["warnings"],
        "elapsed_s": out["elapsed_s"],
        "per_gait": gaits,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--url", default=URL)
    args = ap.parse_args()
    data = args.data or Path(tempfile.mkdtemp())
    data.mkdir(parents=True, exist_ok=True)
    sid = record(data, args.url)
    report(
        "mujoco_session",
        {
            "url": args.url,
            "data": str(data),
            "session_id": sid,
            "seconds": SECONDS_PER_GAIT * len(SESSION),
            **fitted(data, sid),
        },
    )


if __name__ == "__main__":
    main()
