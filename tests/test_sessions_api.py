"""Sessions over HTTP and the websocket: record, read, export, tracks, replay."""

import csv
import io
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.config import Settings
from app.server import create_app
from app.session import tracker
from helpers import wait_for


@pytest.fixture(scope="module")
def app_and_session(tmp_path_factory):
    settings = Settings(link_url="sim://?seed=71&noise=0&truth=model", data_dir=tmp_path_factory.mktemp("d"), viser=False)
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", 15.0, what="the link")
        assert c.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
        r = c.post("/api/sessions", json={"name": "tank run", "notes": "first"})
        assert r.status_code == 201 and r.json()["state"] == "recording"
        sid = r.json()["id"]
        assert c.post("/api/sessions", json={"name": "again"}).status_code == 409
        time.sleep(2.0)
        assert c.put("/api/gait", json={"freq_hz": 0.8, "gamma1_deg": 70}).status_code == 200
        time.sleep(2.5)
        assert c.post("/api/replay", json={"session_id": sid}).status_code == 409      # still recording
        stopped = c.post(f"/api/sessions/{sid}/stop")
        assert stopped.status_code == 200 and stopped.json()["state"] == "done"
        assert c.post("/api/stop").status_code == 200
        yield c, sid


def test_list_and_get_with_marks(app_and_session):
    c, sid = app_and_session
    s = next(x for x in c.get("/api/sessions").json()["sessions"] if x["id"] == sid)
    assert s["name"] == "tank run" and 4.0 < s["duration_s"] < 6.0 and s["samples"] > 400
    assert [g["freq_hz"] for g in s["gaits"]] == [1.0, 0.8]
    info = c.get(f"/api/sessions/{sid}").json()
    assert info["link_url"].startswith("sim://") and info["hello"]["firmware"] == "fintwin-sim"
    gaits = [m for m in info["marks"] if m["kind"] == "gait"]
    assert len(gaits) == 1 and 2.0 < gaits[0]["sess_s"] < 3.5 and "0.8 Hz" in gaits[0]["label"]
    assert c.get("/api/sessions/999").status_code == 404


def test_patch_and_delete(app_and_session):
    c, sid = app_and_session
    assert c.patch(f"/api/sessions/{sid}", json={"notes": "2nd tank"}).json()["notes"] == "2nd tank"
    assert c.patch(f"/api/sessions/{sid}", json={"name": ""}).status_code == 422
    assert c.patch("/api/sessions/999", json={"name": "x"}).status_code == 404
    short = c.post("/api/sessions", json={"name": "short"}).json()["id"]
    assert c.delete(f"/api/sessions/{short}").status_code == 409                    # recording
    c.post(f"/api/sessions/{short}/stop")
    assert c.delete(f"/api/sessions/{short}").status_code == 204
    assert c.get(f"/api/sessions/{short}").status_code == 404
    assert c.delete(f"/api/sessions/{short}").status_code == 404


def test_data_window(app_and_session):
    c, sid = app_and_session
    d = c.get(f"/api/sessions/{sid}/data?max_points=100").json()
    assert len(d["t_s"]) <= 50 and set(d["channels"]) >= {"ax", "p_ax", "p_thrust", "gz"}
    raw = c.get(f"/api/sessions/{sid}/data?t0=1&t1=1.5&max_points=2000").json()
    assert raw["resolution"] == "raw" and raw["t_s"][0] >= 1.0 and raw["t_s"][-1] <= 1.5
    for bad in ("max_points=5", "t0=3&t1=1", "t0=nan"):
        assert c.get(f"/api/sessions/{sid}/data?{bad}").status_code == 422, bad


def test_exports(app_and_session):
    c, sid = app_and_session
    r = c.get(f"/api/sessions/{sid}/export?format=csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) > 400 and float(rows[-1]["session_s"]) > 4
    m = c.get(f"/api/sessions/{sid}/export?format=mcap")
    assert m.status_code == 200 and m.content[:8] == b"\x89MCAP0\r\n"
    comp = c.get(f"/api/sessions/{sid}/export?format=csv&table=comparison")
    assert comp.status_code == 200 and comp.text.startswith("segment,start_s")
    assert c.get(f"/api/sessions/{sid}/export?format=xls").status_code == 422
    assert c.get("/api/sessions/999/export?format=csv").status_code == 404


def test_compare_and_what_if(app_and_session):
    c, sid = app_and_session
    cmp = c.get(f"/api/sessions/{sid}/compare").json()
    # truth=model, noise=0: the recorded prediction is the measurement, to the wire's resolution
    assert cmp["overall"]["rmse"] < 0.002 and cmp["overall"]["correlation"] > 0.999
    assert len(cmp["segments"]) == 2 and cmp["folding"]["gait"]["freq_hz"] in (1.0, 0.8)
    same = c.post(f"/api/sessions/{sid}/whatif", json={"variant": "paper"}).json()
    assert same["overall"]["rmse"] < 0.002 and len(same["what_if"]["t_s"]) > 10
    other = c.post(f"/api/sessions/{sid}/whatif", json={"variant": "extended"}).json()
    assert other["model"]["what_if"] and other["overall"]["rmse"] > 5 * same["overall"]["rmse"]
    bad = c.post(f"/api/sessions/{sid}/whatif", json={"variant": "paper", "params": {"fin": {"span_m": -1}}})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "params", "fin", "span_m"]


def test_track_upload_and_bad_uploads(app_and_session):
    c, sid = app_and_session
    t = np.arange(0, 4, 1 / 30)
    good = tracker.synthetic_csv(t, 0.1 * t + 0.002 * np.sin(2 * np.pi * t), 0 * t).encode()
    r = c.post(f"/api/sessions/{sid}/tracks", files={"file": ("run.csv", good, "text/csv")}, data={"offset_s": "0.5"})
    assert r.status_code == 201 and r.json()["aligned_by"] == "given" and r.json()["offset_s"] == 0.5
    tid = r.json()["id"]
    pts = c.get(f"/api/sessions/{sid}/tracks/{tid}").json()["points"]
    assert pts["t_s"][0] == pytest.approx(0.5) and len(pts["a_forward_m_s2"]) == len(t)
    before = c.get(f"/api/sessions/{sid}").json()["tracks"]
    for body, status in ((b"\x00\x01binary", 415), (b"time,distance\n1,2\n", 422),
                         (b"t,x\n" + b"0.000001,1.000001\n" * 1_200_000, 413)):
        r = c.post(f"/api/sessions/{sid}/tracks", files={"file": ("bad.csv", body, "text/csv")})
        assert r.status_code == status and r.json()["detail"]["msg"]
    assert c.post("/api/sessions/999/tracks", files={"file": ("run.csv", good, "text/csv")}).status_code == 404
    assert c.get(f"/api/sessions/{sid}").json()["tracks"] == before
    assert "video_" in c.get(f"/api/sessions/{sid}/export?format=csv").text.splitlines()[0]


def replayed(c, seconds_max=20.0, stop_after=None):
    """Receive replayed samples over the websocket until the replay ends: (wall, t_s) pairs."""
    out = []
    with c.websocket_connect("/ws/live?client=replay-test") as ws:
        ws.receive_json()
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds_max:
            frame = ws.receive_json()
            for m in frame if isinstance(frame, list) else [frame]:
                if m["type"] == "sample":
                    assert m["source"] == "replay", "live samples are held back during a replay"
                    out.append((time.monotonic(), m["t_s"]))
                if m["type"] == "event" and m.get("kind") == "replay" and m.get("ended"):
                    return out
                if stop_after and len(out) >= stop_after:
                    return out
    return out


def test_replay_order_speed_and_nothing_sent_to_the_robot(app_and_session):
    c, sid = app_and_session
    def commands():                                # lines sent to the robot, keep-alive PINGs aside
        return {k: n for k, n in c.get("/api/link").json()["sent"].items() if k != "PING"}

    out0 = commands()
    durations = {}
    for speed in (1.0, 2.0):
        assert c.post("/api/replay", json={"session_id": sid, "speed": speed}).status_code == 200
        got = replayed(c)
        times = [t for _, t in got]
        assert times == sorted(times) and len(got) > 400
        durations[speed] = got[-1][0] - got[0][0]
    assert durations[2.0] / durations[1.0] == pytest.approx(0.5, rel=0.05)
    assert commands() == out0 and out0["GAIT"] == 2 and out0["STOP"] == 1
    assert c.get("/api/health").json()["mode"] == "replay"
    assert c.post("/api/replay/stop").status_code == 200
    assert c.get("/api/health").json()["mode"] == "live"


def test_replay_seek_pause_resume(app_and_session):
    c, sid = app_and_session
    c.post("/api/replay", json={"session_id": sid, "speed": 1.0})
    assert c.post("/api/replay/pause").json()["replay"]["playing"] is False
    assert c.post("/api/replay/seek", json={"t_s": 3.0}).json()["replay"]["position_s"] == pytest.approx(3.0)
    c.post("/api/replay/resume")
    got = replayed(c, stop_after=5)
    assert got[0][1] == pytest.approx(3.0, abs=0.05)
    assert c.post("/api/replay/speed", json={"speed": 30}).status_code == 422
    assert c.post("/api/replay", json={"session_id": 999}).status_code == 404
    c.post("/api/replay/stop")
    assert c.post("/api/replay/pause").status_code == 422          # nothing to pause
