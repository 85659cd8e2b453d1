"""Calibration from outside: record sessions on a simulated robot whose truth the test sets,
fit them with the CLI and the API, keep profiles, predict with them, and take the live
refit's suggestion."""

from __future__ import annotations

import json
import time

import httpx
import pytest
import websockets.sync.client
from helpers import Serve, fintwin, wait_for

from model import Gait

CLEAN = "sim://?truth=model&noise=0&truth.fin.force_scale=0.6&truth.servos.lag_s=0.06&realtime=0&seed=21"
GAITS = (
    {"freq_hz": 1.0, "gamma1_deg": 90},
    {"freq_hz": 0.7, "gamma1_deg": 70},
    {"freq_hz": 1.2, "gamma1_deg": 60, "scale_left": 0.5},
)
STEADY = Gait.from_degrees(freq_hz=1.0, gamma1_deg=90).to_degrees()  # every field: nothing kept from before


def record(api: httpx.Client, seconds_per_gait: float = 16.0, gaits=GAITS, name: str = "three gaits") -> int:
    """A session of the robot swimming ``gaits`` in turn, ``seconds_per_gait`` of robot time each."""
    sid = api.post("/api/sessions", json={"name": name}).json()["id"]
    for k, g in enumerate(gaits, start=1):
        assert api.put("/api/gait", json=g).status_code == 200
        wait_for(
            lambda: api.get(f"/api/sessions/{sid}").json()["duration_s"] >= k * seconds_per_gait,
            120,
            what=f"gait {k} recorded",
        )
    assert api.post(f"/api/sessions/{sid}/stop").status_code == 200
    return sid


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    data = tmp_path_factory.mktemp("clean")
    with Serve("--link", CLEAN, "--no-viser", "--refit-s", "0", data_dir=data) as s:
        api = httpx.Client(base_url=s.url, timeout=60)
        sid = record(api)
        yield s, api, sid, data


def fit_cli(data, sid, *args):
    out = fintwin("sessions", "--data", str(data), "fit", str(sid), "--json", *args, timeout=300)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_a_fit_recovers_the_truth_it_was_not_told(clean):
    """Done when: force scale within 5%, lag within 10 ms, held-out forward RMSE down five-fold."""
    _, _, sid, data = clean
    r = fit_cli(data, sid, "--from", "paper", "--params", "fin.force_scale,servos.lag_s")
    f = r["fitted"]
    assert f["fin.force_scale"]["value"] == pytest.approx(0.6, rel=0.05)
    assert f["servos.lag_s"]["value"] == pytest.approx(0.06, abs=0.01)
    lo, hi = f["fin.force_scale"]["ci95"]
    assert lo < f["fin.force_scale"]["value"] < hi
    assert r["after"]["holdout"]["accel_x"] <= r["before"]["holdout"]["accel_x"] / 5
    assert set(r["after"]["fit"]) == {"accel_x", "accel_y", "yaw_rate"} and r["profile"] is None
    assert {"bias.accel_x_m_s2", "bias.accel_y_m_s2", "bias.yaw_rate_rad_s"} <= set(f)
    assert not r["warnings"] and r["elapsed_s"] < 30


def test_what_the_session_cannot_tell_is_said(clean):
    _, _, sid, data = clean
    r = fit_cli(data, sid, "--from", "paper")  # body drag: off in paper
    assert any("body.drag_coefficient does not change the prediction" in w for w in r["warnings"])
    assert r["fitted"]["body.drag_coefficient"]["ci95"] == [None, None]


def test_the_default_start_is_the_better_variant_for_the_session(clean):
    """Issue 23: the default "from" was the session's own model, which could be far off. Now it
    is whichever variant predicts the session better: on this truth (the paper model with
    another force scale and lag) that is paper, and the fit from it recovers the truth."""
    _, _, sid, data = clean
    r = fit_cli(data, sid, "--params", "fin.force_scale,servos.lag_s")
    assert r["from"] == "paper", r["from"]
    assert r["fitted"]["fin.force_scale"]["value"] == pytest.approx(0.6, rel=0.05)


@pytest.mark.parametrize(
    "args, says",
    [
        (["--params", "fin.colour"], "--params: fin.colour: is not a model parameter"),
        (["--params", "options.body_drag"], "not a number"),
        (["--holdout", "1.5"], "holdout must be within 0-0.9"),
        (["--from", "no-such-profile"], "no profile 'no-such-profile'"),
    ],
)
def test_bad_requests_are_refused_with_one_line(clean, args, says):
    _, _, sid, data = clean
    out = fintwin("sessions", "--data", str(data), "fit", str(sid), *args, timeout=120)
    assert out.returncode != 0 and says in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def swim(api: httpx.Client, gait: dict, settle_s: float) -> float:
    """Send ``gait`` (again, if it runs: it goes on unchanged) and return the robot time by
    which both the robot and the model have swum it ``settle_s``."""
    r = api.put("/api/gait", json=gait)
    assert r.status_code == 200, r.text
    return r.json()["t_effective_s"] + settle_s


def test_a_session_without_a_gait_or_samples_cannot_be_fitted(clean):
    s, api, _, data = clean
    api.post("/api/stop")
    idle = api.post("/api/sessions", json={"name": "idle"}).json()["id"]
    wait_for(lambda: api.get(f"/api/sessions/{idle}").json()["duration_s"] >= 1.0, 60, what="an idle second")
    api.post(f"/api/sessions/{idle}/stop")
    swim(api, GAITS[-1], 0)  # leave the robot swimming (the fixture's last gait)
    out = fintwin("sessions", "--data", str(data), "fit", str(idle), timeout=120)
    assert out.returncode == 1 and "no gait ran in session" in out.stderr
    r = api.post(f"/api/sessions/{idle}/fit", json={})
    assert r.status_code == 409 and "no gait" in r.json()["detail"]["msg"]
    r = api.post("/api/sessions/1/fit", json={"params": ["fin.force_scale", "fin.nope"]})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "params", 1]
    r = api.post("/api/sessions/1/fit", json={"params": ["body.imu_position_m[7]"]})  # a tuple has three
    assert r.status_code == 422 and "not an element of a tuple of 3" in r.json()["detail"][0]["msg"], r.text
    r = api.post("/api/sessions/1/fit", json={"params": ["body.imu_position_m"]})
    assert r.status_code == 422 and "name one element" in r.json()["detail"][0]["msg"], r.text


def test_a_fit_through_the_api_reports_on_the_stream_and_saves_a_profile(clean):
    s, api, sid, data = clean
    # The switch to the profile below keeps the paper model's state, so the test first brings
    # the robot to a known one, whatever the tests before it left: two minutes of robot time on
    # a whole, symmetric gait. At that gait's periodic steady state the paper model and the
    # truth swim alike (the force scale scales thrust and drag together), and the paper model
    # forgets a different start only over a minute of swimming (eq 5's added mass is large).
    # Not a half-sent gait: it would keep the fields of whatever ran before, and a turning gait
    # of the paper model can end in either of two motions (spinning in place, or swimming on).
    settled_at = swim(api, STEADY, 120)
    with websockets.sync.client.connect(s.ws_url, max_size=None) as ws:
        json.loads(ws.recv())
        r = api.post(
            f"/api/sessions/{sid}/fit",
            json={"from": "paper", "params": ["fin.force_scale", "servos.lag_s"], "save": "tank-a"},
        )
        assert r.status_code == 202 and r.json()["job"]["state"] == "running"
        assert api.post(f"/api/sessions/{sid}/fit", json={}).status_code == 409  # one at a time
        seen = []
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            frame = json.loads(ws.recv())
            for m in frame if isinstance(frame, list) else [frame]:
                if m["type"] == "fit":
                    seen.append(m)
            if seen and seen[-1]["state"] != "running":
                break
    assert seen[-1]["state"] == "done", seen[-1]
    assert any(m["progress"] for m in seen[:-1])
    report = seen[-1]["report"]
    assert report["profile"] == "tank-a"
    assert report["fitted"]["fin.force_scale"]["value"] == pytest.approx(0.6, rel=0.05)
    assert api.get(f"/api/sessions/{sid}/fit").json()["job"]["state"] == "done"
    prof = api.get("/api/profiles/tank-a").json()
    assert prof["source"]["session_id"] == sid and prof["params"]["fin"]["force_scale"] == pytest.approx(0.6, rel=0.05)
    # predict with it, while the robot swims: the next session says so
    wait_for(
        lambda: (api.get("/api/link").json()["robot_t_s"] or 0.0) >= settled_at,
        120,
        what="two minutes of robot time on the steady gait",
    )
    m = api.put("/api/model", json={"profile": "tank-a"}).json()
    assert m["profile"] == "tank-a" and m["params"]["servos"]["lag_s"] == pytest.approx(0.06, abs=0.01)
    # the state at the switch is the paper model's: let what differs die away for 10 s of robot
    # time before judging how the profile tracks
    t_switch = api.get("/api/link").json()["robot_t_s"] or 0.0
    wait_for(
        lambda: (api.get("/api/link").json()["robot_t_s"] or 0.0) >= t_switch + 10,
        120,
        what="10 s of robot time with the profile",
    )
    again = api.post("/api/sessions", json={"name": "with the profile"}).json()["id"]
    wait_for(lambda: api.get(f"/api/sessions/{again}").json()["duration_s"] >= 8, 60, what="a session")
    api.post(f"/api/sessions/{again}/stop")
    info = api.get(f"/api/sessions/{again}").json()
    assert info["model"]["profile"] == "tank-a" and info["model"]["params"]["fin"]["force_scale"] < 0.65
    # the calibrated twin tracks the robot better than the paper's model did
    now = api.get(f"/api/sessions/{again}/compare").json()["channels"]["accel_x"]["overall"]
    then = api.get(f"/api/sessions/{sid}/compare").json()["channels"]["accel_x"]["overall"]
    print(f"forward acceleration RMSE: the paper's model {then['rmse']:.4g}, the profile {now['rmse']:.4g} m/s^2")
    assert now["rmse"] < then["rmse"] / 2
    api.put("/api/model", json={"variant": "paper"})


def test_a_fit_can_be_cancelled(clean):
    s, api, sid, _ = clean
    r = api.post(f"/api/sessions/{sid}/fit", json={"from": "extended"})
    assert r.status_code == 202
    assert api.delete(f"/api/sessions/{sid}/fit").status_code == 200
    wait_for(lambda: api.get(f"/api/sessions/{sid}/fit").json()["job"]["state"] == "cancelled", 30, what="the cancel")
    assert api.delete(f"/api/sessions/{sid}/fit").status_code == 404


def test_profiles_from_the_command_line(clean, tmp_path):
    _, _, sid, data = clean
    # both parameters the truth differs in: the force scale fitted alone, with the paper's lag,
    # absorbs the lag's error and lands anywhere in 0.55-0.59 (by how long each gait ran)
    fit = fit_cli(data, sid, "--from", "paper", "--params", "fin.force_scale,servos.lag_s", "--save", "cli-profile")
    listed = fintwin("profiles", "--data", str(data), "list", "--json", check=True)
    assert "cli-profile" in [p["name"] for p in json.loads(listed.stdout)]
    shown = json.loads(fintwin("profiles", "--data", str(data), "show", "cli-profile", check=True).stdout)
    assert shown["fit"]["fitted"] == fit["fitted"]
    assert shown["params"]["fin"]["force_scale"] == pytest.approx(0.6, rel=0.05)
    path = tmp_path / "p.json"
    fintwin("profiles", "--data", str(data), "export", "cli-profile", str(path), check=True)
    fintwin("profiles", "--data", str(data), "delete", "cli-profile", check=True)
    fintwin("profiles", "--data", str(data), "import", str(path), check=True)
    bad = json.loads(path.read_text())
    bad["params"]["fin"]["span_m"] = -0.1
    path.write_text(json.dumps(bad))
    out = fintwin("profiles", "--data", str(data), "import", str(path), "--name", "broken")
    assert out.returncode == 1 and "params.fin.span_m" in out.stderr
    out = fintwin("serve", "--data", str(data), "--profile", "nope", "--no-viser", "--port", "0", timeout=60)
    assert out.returncode == 1 and "--profile nope: name: no profile 'nope'" in out.stderr


def test_a_bad_profile_changes_nothing(clean):
    _, api, _, _ = clean
    before = api.get("/api/model").json()
    r = api.post("/api/profiles", json={"fintwin_profile": 1, "name": "bad", "params": {"fin": {"chord_m": 0}}})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "params", "fin", "chord_m"]
    assert api.put("/api/model", json={"profile": "bad"}).status_code == 404
    assert api.put("/api/model", json={"profile": "../../etc/passwd"}).status_code == 422
    assert api.get("/api/model").json() == before
