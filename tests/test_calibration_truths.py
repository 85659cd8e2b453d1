"""Calibration on robots the model is not: the default simulated robot (the MuJoCo fish), the
parametric truth (the servos' own response, a misaligned IMU) and the live refit, each on a
server of its own (apart from tests/test_calibration.py so that the test workers share them)."""

from __future__ import annotations

import json
import time

import httpx
import pytest
import websockets.sync.client
from helpers import Serve
from test_calibration import fit_cli, record


def test_on_the_default_robot_a_fit_halves_the_error_it_did_not_see(tmp_path):
    """With the servos' own response and a misaligned IMU, which the model cannot represent."""
    # truth=parametric: a fit of the model halves its error there and the fitted model explains it
    # (on the MuJoCo truth, the default, the halving is met by a fit that predicts almost nothing:
    # the next test, and docs/calibration.md)
    with Serve(
        "--link", "sim://?realtime=0&seed=22&truth=parametric", "--no-viser", "--refit-s", "0", data_dir=tmp_path
    ) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        sid = record(api)
    r = fit_cli(tmp_path, sid, "--from", "extended")
    b, a = r["before"]["holdout"], r["after"]["holdout"]
    assert a["accel_x"] <= b["accel_x"] / 2 and a["yaw_rate"] < b["yaw_rate"]


MIXED = (
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},  # bench/mujoco_session.py's
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
    {"freq_hz": 0.8, "gamma1_deg": 90, "scale_right": 0.5},
    {"freq_hz": 1.5, "gamma1_deg": 45},
    {"freq_hz": 0.5, "gamma1_deg": 90},
    {"freq_hz": 1.0, "gamma1_deg": 80, "tr_pwr": 0.4, "tr_rec": 0.4},
    {"freq_hz": 1.0, "gamma1_deg": 90, "scale_left": 0.0},
)


@pytest.mark.slow
def test_on_the_mujoco_truth_a_fit_halves_the_error_and_says_what_is_left(tmp_path):
    """Issue 19's bar on the default robot (the MuJoCo truth, which rolls and pitches), with
    issue 21's honesty: 80 s of eight gaits (10 s each), a fit of force scale, lag and drag from
    ``extended`` on the levelled accelerometer halves the held-out forward RMSE and cuts the
    yaw rate's by at least a third; and the report says what it is worth: a lack of fit on
    both channels (the values are effective ones), what is left of each, and the force scale
    or the drag at its bound (the gain comes from predicting much less of what the model over-predicts,
    not from the model's form fitting; docs/calibration.md). The yaw rate's halving of issue
    19 came from weighing that channel by the gyro's noise, 40 times below what the model
    leaves there: weighed by its residual (issue 21), the fit shares its error between the
    channels."""
    with Serve("--link", "sim://?realtime=0&seed=41", "--no-viser", "--refit-s", "0", data_dir=tmp_path) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        sid = record(api, 10.0, MIXED, "mixed gaits")
    r = fit_cli(tmp_path, sid, "--from", "extended")
    b, a = r["before"]["holdout"], r["after"]["holdout"]
    assert a["accel_x"] <= b["accel_x"] / 2 and a["yaw_rate"] <= b["yaw_rate"] * 2 / 3, (b, a)
    lack = [w for w in r["warnings"] if w.startswith("lack of fit")]
    assert lack and "accel_x (Ljung-Box" in lack[0] and "yaw_rate (Ljung-Box" in lack[0], r["warnings"]
    assert "the fitted values are effective ones" in lack[0]
    left = [w for w in r["warnings"] if w.startswith("what is left: ")]
    assert any("accel_x" in w for w in left) and any("yaw_rate" in w for w in left), r["warnings"]
    at_bound = [
        w for w in r["warnings"] if w.startswith(("fin.force_scale = ", "body.drag_coefficient = ")) and "bound" in w
    ]
    assert at_bound, r["warnings"]


def test_the_live_refit_offers_a_better_model_and_one_click_adopts_it(tmp_path):
    with Serve(
        "--link",
        "sim://?realtime=0&seed=23",
        "--no-viser",
        "--variant",
        "extended",
        "--refit-s",
        "2",
        data_dir=tmp_path,
    ) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        api.put("/api/gait", json={"freq_hz": 1.0})
        with websockets.sync.client.connect(s.ws_url, max_size=None) as ws:
            json.loads(ws.recv())
            offer = None
            deadline = time.monotonic() + 180
            while offer is None and time.monotonic() < deadline:
                frame = json.loads(ws.recv())
                offer = next(
                    (m for m in (frame if isinstance(frame, list) else [frame]) if m["type"] == "suggestion"), None
                )
        assert offer is not None, "no suggestion came"
        assert "would cut the RMSE by" in offer["text"] and offer["improvement"] >= 0.1
        assert offer["based_on"] == "extended" and "fin.force_scale" in offer["values"]
        m = api.post(f"/api/suggestions/{offer['suggestion_id']}/adopt", json={"name": "live-1"}).json()
        assert m["profile"] == "live-1"
        assert api.get("/api/profiles/live-1").json()["source"]["live"] is True
        assert api.post("/api/suggestions/sug-nope/adopt", json={"name": "x"}).status_code == 404
