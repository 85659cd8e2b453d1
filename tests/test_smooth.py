"""A session with a video track, smoothed (issue 20 item 2): the estimator forward over the IMU
with the track's positions as fixes, the RTS smoother backwards. On the default simulated robot
(the MuJoCo fish), from outside: a real session recorded through the app, a track made of the
truth's own positions (the test-only channel) at 30 frames a second with 3 mm of noise, as a
camera gives it, imported through the API, and the smoothed path judged against it."""

from __future__ import annotations

import csv
import io
import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient
from helpers import wait_for

from app.config import Settings
from app.link.sim.protocol_sim import truth_state
from app.predictor import ESTIMATOR_READY
from app.server import create_app
from app.session import tracker

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def session_with_track(tmp_path_factory):
    settings = Settings(
        link_url="sim://?seed=41",
        data_dir=tmp_path_factory.mktemp("smooth"),
        viser=False,
        allowed_hosts=["testserver"],
        variant="extended",
    )
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        wait_for(ESTIMATOR_READY.is_set, 600, what="the estimator's compiled kernels")
        target = c.app.state.twin.link.url.target
        sid = c.post("/api/sessions", json={"name": "tracked"}).json()["id"]
        assert c.put("/api/gait", json={"freq_hz": 1.0, "scale_left": 0.8}).status_code == 200
        seen: dict[float, tuple[float, float]] = {}
        done = threading.Event()

        def watch() -> None:  # the truth's position at each instant it reaches
            while not done.wait(0.005):  # a sample every 5 ms until the recording ends
                s = truth_state(target)
                seen[round(s["t_s"], 3)] = (s["x_m"], s["y_m"])

        th = threading.Thread(target=watch, daemon=True)
        th.start()
        wait_for(lambda: c.get(f"/api/sessions/{sid}").json()["duration_s"] >= 12.0, 120, what="12 s recorded")
        done.set()
        th.join()
        c.post(f"/api/sessions/{sid}/stop").raise_for_status()
        rows = list(csv.DictReader(io.StringIO(c.get(f"/api/sessions/{sid}/export?format=csv").text)))
        shift = float(rows[0]["session_s"]) - float(rows[0]["t_s"])  # session time - robot time
        ts = np.array(sorted(seen))
        xy = np.array([seen[t] for t in ts])
        frames = np.arange(ts[0] + 0.5, ts[-1] - 0.5, 1 / 30)  # a 30 fps camera on the robot's clock
        rng = np.random.default_rng(5)
        x = np.interp(frames, ts, xy[:, 0]) + rng.normal(0, 0.003, frames.size)
        y = np.interp(frames, ts, xy[:, 1]) + rng.normal(0, 0.003, frames.size)
        body = tracker.synthetic_csv(frames, x, y).encode()
        r = c.post(
            f"/api/sessions/{sid}/tracks",
            files={"file": ("video.csv", body, "text/csv")},
            data={"offset_s": str(shift)},
        )
        assert r.status_code == 201, r.text
        yield c, sid, r.json()["id"], (frames + shift, np.interp(frames, ts, xy[:, 0]), np.interp(frames, ts, xy[:, 1]))


def test_the_smoothed_path_is_within_two_centimetres_of_the_track(session_with_track):
    c, sid, tid, (t, x, y) = session_with_track
    r = c.get(f"/api/sessions/{sid}/smoothed", params={"sigma_m": 0.003})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["track"]["id"] == tid and out["fixes"] > 250
    p = out["points"]
    rms_track = out["track"]["rms_m"]
    ex = np.interp(t, p["t_s"], p["x_m"]) - x
    ey = np.interp(t, p["t_s"], p["y_m"]) - y
    rms_truth = float(np.sqrt(np.mean(ex**2 + ey**2)))
    print(f"smoothed path: {rms_track * 100:.2f} cm RMS from the track, {rms_truth * 100:.2f} cm from the truth")
    assert rms_track <= 0.02 and rms_truth <= 0.02
    # every value carries its spread; the track bounds the position's
    assert max(p["x_std_m"][len(p["x_std_m"]) // 2 :]) < 0.01
    assert all(s > 0 for s in p["speed_std_m_s"])


def test_smoothing_refuses_what_it_cannot_do(session_with_track):
    c, sid, tid, _ = session_with_track
    assert c.get(f"/api/sessions/{sid}/smoothed", params={"track": tid + 50}).status_code == 422
    assert c.get("/api/sessions/999/smoothed").status_code == 404
    assert c.get(f"/api/sessions/{sid}/smoothed", params={"sigma_m": 0}).status_code == 422
    r = c.get(f"/api/sessions/{sid}/smoothed", params={"from_s": 1e6, "to_s": 1e6 + 1})
    assert r.status_code == 422 and "fewer than 10" in str(r.json()), r.json()
