"""The twin follows its robot, live (issue 20): every sample carries the estimator's state with
one standard deviation and its innovations; the status says whether the innovations are as
large as predicted; the estimate keeps its state across a STOP, a new gait and a profile
switch, starts afresh on a link change; a profile's fitted biases reach the live prediction.

In-process app on the structure-matched truth (``truth=model``: the model itself behind the
robot's bytes), so that "consistent" is what a correct twin must say."""

from __future__ import annotations

import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from helpers import wait_for

from app.config import Settings
from app.link.sim.protocol_sim import truth_state
from app.predictor import ESTIMATOR_READY
from app.server import create_app


@pytest.fixture
def client(tmp_path):
    settings = Settings(
        link_url="sim://?seed=61&truth=model",
        data_dir=tmp_path,
        viser=False,
        allowed_hosts=["testserver"],
        variant="paper",
    )
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        # the estimator's kernels compile in a thread of their own (a minute on a fresh install)
        wait_for(ESTIMATOR_READY.is_set, 600, what="the estimator's compiled kernels")
        yield c


def samples(c, seconds: float, want=lambda m: m["type"] == "sample", truth: bool = False):
    """The live samples over ``seconds`` of wall time (and the last status); with ``truth``,
    each sample gets the simulated truth's own surge beside it (the test-only channel)."""
    got, status = [], None
    target = c.app.state.twin.link.url.target
    with c.websocket_connect("/ws/live?client=est") as ws:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            raw = ws.receive_json()
            for m in raw if isinstance(raw, list) else [raw]:
                if want(m):
                    if truth:
                        m["truth_u_m_s"] = truth_state(target)["u_m_s"]
                    got.append(m)
                if m["type"] == "status":
                    status = m
    return got, status


def test_every_sample_carries_the_estimate_with_its_spread_and_the_status_its_consistency(client):
    assert client.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
    got, status = samples(client, 12.0, truth=True)
    est = [m["est"] for m in got if m.get("est")]
    assert len(est) > 500
    last = est[-1]
    for name in ("speed", "u", "v"):
        assert np.isfinite(last[f"{name}_m_s"]) and last[f"{name}_std_m_s"] > 0
    assert len(last["innovation"]) == 3 and all(s > 0 for s in last["innovation_std"])
    # the structure-matched robot: the estimate follows the truth within its spread (the
    # sensors' noise, bias and quantisation on) ...
    late = [m for m in got if m.get("est")][len(est) // 2 :]
    z = np.array([(m["est"]["u_m_s"] - m["truth_u_m_s"]) / m["est"]["u_std_m_s"] for m in late])
    assert np.mean(np.abs(z) < 3) > 0.8, np.percentile(np.abs(z), [50, 90])
    # ... and the innovations are no larger than predicted: the window's mean NIS at most its 3.
    # The default noise model expects the default robot's unmodelled forces (the MuJoCo fish's:
    # EstimatorNoise); on this robot, which is the model, it is cautious: measured 2.0 (the
    # exact-model filter, without them, gives 3: tests/test_estimator.py)
    c = status["fidelity"]["consistency"]
    assert c["samples"] > 100 and 1.5 < c["mean_nis"] < 3.6, c
    assert c["faults"] == []


def test_the_estimate_keeps_its_state_across_stop_a_new_gait_and_a_profile_switch(client):
    assert client.put("/api/gait", json={"freq_hz": 1.2}).status_code == 200
    before, _ = samples(client, 6.0)
    u_before = before[-1]["est"]["u_m_s"]
    assert u_before > 0.02  # it swims
    assert client.post("/api/stop").status_code == 200
    assert client.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
    assert client.put("/api/model", json={"variant": "extended"}).status_code == 200
    after, _ = samples(client, 1.0, truth=True)
    first = next(m for m in after if m.get("est"))
    # no restart from rest: the speed carries over (a restart would begin at 0), judged against
    # the truth's own surge then (a loaded machine lets more robot time pass between the calls,
    # and the fish slows meanwhile); its spread is widened again by the switch on purpose (a new
    # model's biases must be learnt anew)
    assert first["truth_u_m_s"] > 0.25 * u_before, "the fish still swims"
    assert first["est"]["u_m_s"] > 0.5 * first["truth_u_m_s"], (first["est"], first["truth_u_m_s"])


def test_a_link_change_starts_the_estimate_afresh(client):
    assert client.put("/api/gait", json={"freq_hz": 1.2}).status_code == 200
    before, _ = samples(client, 6.0)
    assert before[-1]["est"]["x_m"] > 0.1  # it swam some way
    assert client.put("/api/link", json={"url": "sim://?seed=62&truth=model"}).status_code == 200
    wait_for(lambda: client.get("/api/link").json()["state"] == "up", what="the new link")
    assert client.put("/api/gait", json={"freq_hz": 1.2}).status_code == 200
    got, _ = samples(client, 1.5)
    first = next(m for m in got if m.get("est"))
    assert abs(first["est"]["x_m"]) < 0.05  # a new robot: from its own start


def test_a_profiles_fitted_biases_reach_the_live_prediction(client):
    assert client.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
    plain, _ = samples(client, 4.0)
    fit = {
        "fitted": {
            "bias.accel_x_m_s2": {"value": 0.25, "ci95": [0.24, 0.26]},
            "bias.accel_y_m_s2": {"value": -0.1, "ci95": [-0.11, -0.09]},
            "bias.yaw_rate_rad_s": {"value": 0.0, "ci95": [-0.001, 0.001]},
        }
    }
    r = client.post(
        "/api/profiles", json={"fintwin_profile": 1, "name": "biased", "variant": "paper", "params": {}, "fit": fit}
    )
    assert r.status_code == 201, r.text
    assert client.put("/api/model", json={"profile": "biased"}).status_code == 200
    biased, _ = samples(client, 4.0)

    def offset(ms, k):
        return float(np.mean([m["pred"]["accel_m_s2"][k] - m["meas"]["accel_m_s2"][k] for m in ms if m.get("pred")]))

    assert offset(biased, 0) - offset(plain, 0) == pytest.approx(0.25, abs=0.03)
    assert offset(biased, 1) - offset(plain, 1) == pytest.approx(-0.1, abs=0.03)
    # a fit without a noise report leaves the estimator's measurement noise at the default
    assert client.app.state.twin.predictor.estimator.noise.accel_noise_m_s2 == 0.03


def test_a_profiles_measured_sensor_noise_reaches_the_estimator(client):
    """A fit's report carries each channel's sensor noise (``fit.noise``); a profile with it gives
    the live estimator that measurement noise (the quantiser's share taken out), and a switch
    away from it gives the defaults back."""
    noise = {
        ch: {"sigma": s, "sensor_noise": s, "residual_rms": 2 * s}
        for ch, s in (("accel_x", 0.06), ("accel_y", 0.06), ("yaw_rate", 0.004))
    }
    r = client.post(
        "/api/profiles",
        json={
            "fintwin_profile": 1,
            "name": "noisy",
            "variant": "paper",
            "params": {},
            "fit": {"fitted": {}, "noise": noise},
        },
    )
    assert r.status_code == 201, r.text
    assert client.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
    assert client.put("/api/model", json={"profile": "noisy"}).status_code == 200
    est = client.app.state.twin.predictor.estimator
    lsb = est.noise.accel_lsb_m_s2
    assert est.noise.accel_noise_m_s2 == pytest.approx(np.sqrt(0.06**2 - lsb**2 / 12), rel=1e-6)
    assert est.noise.gyro_noise_rad_s == pytest.approx(np.sqrt(0.004**2 - est.noise.gyro_lsb_rad_s**2 / 12), rel=1e-6)
    got, _ = samples(client, 2.0)
    assert any(m.get("est") for m in got)  # it runs on with it
    assert client.put("/api/model", json={"variant": "paper"}).status_code == 200
    assert client.app.state.twin.predictor.estimator.noise.accel_noise_m_s2 == 0.03


def test_a_server_told_not_to_estimate_streams_the_open_loop_prediction_alone(tmp_path):
    """``--no-estimator`` (``FINTWIN_ESTIMATOR=false``): for a slow host at a high IMU rate. The
    samples carry the prediction and no estimate, and the status no consistency verdict."""
    settings = Settings(
        link_url="sim://?seed=62&truth=model",
        data_dir=tmp_path,
        viser=False,
        allowed_hosts=["testserver"],
        estimator=False,
    )
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        assert c.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
        got, status = samples(c, 3.0)
    assert len(got) > 100
    assert all(m.get("pred") for m in got[-50:])  # the model predicts ...
    assert not [m for m in got if m.get("est")]  # ... and nothing estimates
    assert status["fidelity"]["consistency"] is None, status["fidelity"]
