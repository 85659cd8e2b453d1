"""Sessions over HTTP and the websocket: record, read, export, tracks, replay."""

import contextlib
import csv
import io
import json
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from helpers import wait_for

from app.config import Settings
from app.server import create_app
from app.session import tracker


def recorded_s(c, sid):
    return c.get(f"/api/sessions/{sid}").json()["duration_s"]


@pytest.fixture(scope="module")
def app_and_session(tmp_path_factory):
    settings = Settings(
        link_url="sim://?seed=71&noise=0&truth=model",
        data_dir=tmp_path_factory.mktemp("d"),
        viser=False,
        allowed_hosts=["testserver"],
    )
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", 15.0, what="the link")
        assert c.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
        r = c.post("/api/sessions", json={"name": "tank run", "notes": "first"})
        assert r.status_code == 201 and r.json()["state"] == "recording"
        sid = r.json()["id"]
        assert c.post("/api/sessions", json={"name": "again"}).status_code == 409
        wait_for(lambda: recorded_s(c, sid) >= 2.0, 30.0, what="2 s of robot time recorded")
        assert c.put("/api/gait", json={"freq_hz": 0.8, "gamma1_deg": 70}).status_code == 200
        wait_for(lambda: recorded_s(c, sid) >= 4.5, 30.0, what="4.5 s of robot time recorded")
        with viewer(c) as (ws, client_id):
            r = c.post("/api/replay", json={"client_id": client_id, "session_id": sid}, headers=who(client_id))
            assert r.status_code == 409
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
    assert c.delete(f"/api/sessions/{short}").status_code == 409  # recording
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
    for body, status in (
        (b"\x00\x01binary", 415),
        (b"time,distance\n1,2\n", 422),
        (b"t,x\n" + b"0.000001,1.000001\n" * 1_200_000, 413),
    ):
        r = c.post(f"/api/sessions/{sid}/tracks", files={"file": ("bad.csv", body, "text/csv")})
        detail = r.json()["detail"]
        assert r.status_code == status and (detail[0]["msg"] if status == 422 else detail["msg"])
    assert c.post("/api/sessions/999/tracks", files={"file": ("run.csv", good, "text/csv")}).status_code == 404
    assert c.get(f"/api/sessions/{sid}").json()["tracks"] == before
    assert "video_" in c.get(f"/api/sessions/{sid}/export?format=csv").text.splitlines()[0]


@contextlib.contextmanager
def viewer(c, name="viewer"):
    """A websocket viewer: (the socket, its client id from hello); ``who(id)`` gives the headers
    that prove the id (its secret came in the same hello)."""
    with c.websocket_connect(f"/ws/live?client={name}") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello"
        SECRETS[hello["client_id"]] = hello["client_secret"]
        yield ws, hello["client_id"]
        ws.send_text("bye")  # a page that closes says so: no grace period to wait out


SECRETS: dict[str, str] = {}


def who(client_id):
    return {"X-Fintwin-Client": client_id, "X-Fintwin-Secret": SECRETS.get(client_id, "")}


def messages(ws, until, seconds_max=30.0):
    """Every message on ``ws`` until ``until(message)`` is true (then returned too)."""
    out = []
    deadline = time.monotonic() + seconds_max
    while time.monotonic() < deadline:
        frame = ws.receive_json()
        for m in frame if isinstance(frame, list) else [frame]:
            out.append((time.monotonic(), m))
            if until(m):
                return out
    raise AssertionError("the expected message did not come")


def ended(m):
    return m["type"] == "replay" and m["state"] == "ended"


def test_replay_is_a_view_of_one_client_and_sends_nothing_to_the_robot(app_and_session):
    c, sid = app_and_session

    def commands():  # lines sent to the robot, keep-alive PINGs aside
        return {k: n for k, n in c.get("/api/link").json()["sent"].items() if k != "PING"}

    out0 = commands()
    with viewer(c, "replayer") as (ws, me), viewer(c, "other") as (other, _):
        r = c.post("/api/replay", json={"client_id": me, "session_id": sid, "speed": 2.0}, headers=who(me))
        assert r.status_code == 200
        got = messages(ws, ended)
        start = next(i for i, (_, m) in enumerate(got) if m["type"] == "replay")
        samples = [(w, m) for w, m in got[start:] if m["type"] == "sample"]
        assert samples and all(m["source"] == "replay" for _, m in samples), "live samples wait while replaying"
        sess = [m["session_s"] for _, m in samples]
        assert sess == sorted(sess) and len(samples) > 400
        # t_s stays the robot's clock; session_s is the session's
        assert all(
            m["t_s"] - m["session_s"] == pytest.approx(samples[0][1]["t_s"] - samples[0][1]["session_s"], abs=1e-6)
            for _, m in samples
        )
        # played at twice the pace: the slope of session time against the wall, fitted over every sample
        wall = np.array([w for w, _ in samples])
        slope = np.polyfit(wall - wall[0], np.array(sess), 1)[0]
        assert slope == pytest.approx(2.0, rel=0.1)
        # the other viewer stayed live all along
        live = messages(other, lambda m: m["type"] == "sample")
        assert live[-1][1]["source"] == "live" and live[-1][1]["session_s"] is None
    assert commands() == out0 and out0["GAIT"] == 2 and out0["STOP"] == 1


def test_two_viewers_replay_different_sessions_at_once(app_and_session):
    c, sid = app_and_session
    short = c.post("/api/sessions", json={"name": "short"}).json()["id"]
    wait_for(lambda: recorded_s(c, short) >= 0.5, 30.0, what="a short session")
    c.post(f"/api/sessions/{short}/stop")
    with viewer(c, "a") as (wa, a), viewer(c, "b") as (wb, b):
        c.post("/api/replay", json={"client_id": a, "session_id": sid, "speed": 20.0}, headers=who(a))
        c.post("/api/replay", json={"client_id": b, "session_id": short, "speed": 20.0}, headers=who(b))
        ga, gb = messages(wa, ended), messages(wb, ended)
    first_a = next(m for _, m in ga if m["type"] == "replay")
    first_b = next(m for _, m in gb if m["type"] == "replay")
    assert first_a["session_id"] == sid and first_b["session_id"] == short
    assert all(m["type"] != "replay" or m["session_id"] == short for _, m in gb)
    c.delete(f"/api/sessions/{short}")


def test_replay_seek_pause_resume_and_refusals_that_change_nothing(app_and_session):
    c, sid = app_and_session
    with viewer(c) as (ws, me):
        c.post("/api/replay", json={"client_id": me, "session_id": sid, "speed": 1.0}, headers=who(me))
        assert (
            c.post("/api/replay/pause", json={"client_id": me}, headers=who(me)).json()["replay"]["state"] == "paused"
        )
        assert c.post("/api/replay/seek", json={"client_id": me, "t_s": 3.0}, headers=who(me)).json()["replay"][
            "position_s"
        ] == pytest.approx(3.0)
        c.post("/api/replay/resume", json={"client_id": me}, headers=who(me))
        messages(ws, lambda m: m["type"] == "replay" and m["state"] == "playing" and m["position_s"] >= 3.0)
        got = messages(ws, lambda m: m["type"] == "sample" and m["source"] == "replay")
        assert got[-1][1]["session_s"] == pytest.approx(3.0, abs=0.05)
        assert c.post("/api/replay/speed", json={"client_id": me, "speed": 30}, headers=who(me)).status_code == 422
        # a refused replay changes nothing: the one playing plays on
        for body in ({"session_id": 999}, {"session_id": sid, "start_s": 1e400}, {"session_id": sid, "speed": 0}):
            r = c.post(
                "/api/replay",
                content=json.dumps({"client_id": me, **body}).replace("Infinity", "1e400"),
                headers={"content-type": "application/json", **who(me)},
            )
            assert r.status_code in (404, 422), r.text
            assert c.get(f"/api/replay?client_id={me}", headers=who(me)).json()["replay"]["session_id"] == sid
        assert c.post("/api/replay", json={"client_id": "nobody-123456", "session_id": sid}).status_code == 403
        # another viewer's id, even with one's own secret, is not one's own
        stolen = {"X-Fintwin-Client": "nobody-123456", "X-Fintwin-Secret": SECRETS[me]}
        assert (
            c.post("/api/replay", json={"client_id": "nobody-123456", "session_id": sid}, headers=stolen).status_code
            == 403
        )
        assert c.delete(f"/api/sessions/{sid}").status_code == 409  # being replayed
        # seeks in a row while playing never trip over a read in progress
        for t in (0.5, 4.0, 1.0, 2.0, 0.0, 3.5):
            assert c.post("/api/replay/seek", json={"client_id": me, "t_s": t}, headers=who(me)).status_code == 200
        got = messages(ws, lambda m: m["type"] == "sample" and m["source"] == "replay" and m["session_s"] > 3.6)
        c.post("/api/replay/stop", json={"client_id": me}, headers=who(me))
        nothing = c.post("/api/replay/pause", json={"client_id": me}, headers=who(me))
        assert nothing.status_code == 409  # nothing to pause
    wait_for(lambda: c.app.state.views.replaying(sid) == [], 10.0, what="the viewers that said bye gone")


def test_annotations_live_and_in_replay_need_control_and_refuse_bad_input(app_and_session):
    """A note made live (by robot time) and one on a finished session (by session time): stored,
    listed in time order, in the session's marks, in the CSV and the MCAP (foxglove.Log); the
    refusals name what is wrong and change nothing."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    c, _ = app_and_session
    with viewer(c, "ana") as (ws, ana), viewer(c, "bob") as (_, bob):
        assert c.post("/api/control", json={"client_id": ana, "label": "Ana"}, headers=who(ana)).status_code == 200
        sid = c.post("/api/sessions", json={"name": "noted"}, headers=who(ana)).json()["id"]
        wait_for(lambda: recorded_s(c, sid) >= 1.0, 30.0, what="1 s recorded")
        path = f"/api/sessions/{sid}/annotations"
        # no control: refused, with the holder named
        for headers in ({}, who(bob)):
            r = c.post(path, json={"text": "not mine"}, headers=headers)
            assert r.status_code == 409 and "Ana" in r.json()["detail"]["msg"]
        now = c.post(path, json={"text": "  fin L2 touched the wall  "}, headers=who(ana))
        assert now.status_code == 201, now.text
        a = now.json()
        assert a["text"] == "fin L2 touched the wall" and a["author"] == "Ana" and a["sess_s"] > 0.5
        assert a["t_s"] is not None
        # a page's newest sample may be ahead of what the recorder has taken (it batches every 0.2 s)
        ahead = c.post(path, json={"text": "ahead", "t_s": a["t_s"] + 0.3}, headers=who(ana))
        assert ahead.status_code == 201 and ahead.json()["sess_s"] == pytest.approx(a["sess_s"] + 0.3, abs=0.25)
        assert c.delete(f"{path}/{ahead.json()['id']}", headers=who(ana)).status_code == 200
        back = c.post(path, json={"text": "half a second before", "t_s": a["t_s"] - 0.5}, headers=who(ana))
        assert back.status_code == 201 and back.json()["sess_s"] == pytest.approx(a["sess_s"] - 0.5, abs=1e-6)
        bad = [
            ({"text": ""}, "text"),
            ({"text": "   "}, "text"),
            ({"text": "x" * 501}, "text"),
            ({"text": "bell\x07"}, "text"),
            ({"text": "rtl\u202eevil"}, "text"),
            ('{"text": "\\ud800"}', "text"),
            ({"text": 5}, "text"),
            ({"text": "x", "session_s": -1}, "session_s"),
            ({"text": "x", "session_s": 1e6}, "session_s"),
            ({"text": "x", "t_s": a["t_s"] - 3600}, "t_s"),
            ({"text": "x", "t_s": a["t_s"] + 3600}, "t_s"),
            ({"text": "x", "t_s": a["t_s"], "session_s": 1.0}, "t_s"),
            ({"text": "x", "extra": 1}, "extra"),
            ({"text": "x", "session_s": "1"}, "session_s"),
        ]
        for body, field in bad:
            r = (
                c.post(path, content=body, headers={**who(ana), "Content-Type": "application/json"})
                if isinstance(body, str)
                else c.post(path, json=body, headers=who(ana))
            )
            assert r.status_code == 422, (body, r.text)
            detail = r.json()["detail"]
            assert detail[0]["loc"][-1] == field and detail[0]["msg"], (body, detail)
        missing = c.post("/api/sessions/999/annotations", json={"text": "x", "session_s": 0}, headers=who(ana))
        assert missing.status_code == 404
        # the other viewers are told, by an annotation event
        seen = messages(ws, lambda m: m["type"] == "event" and m.get("kind") == "annotation")
        assert seen[-1][1]["action"] == "added" and seen[-1][1]["session_id"] == sid
        c.post(f"/api/sessions/{sid}/stop", headers=who(ana))
        # on the finished session (a replay's position): by session time
        late = c.post(path, json={"text": "in replay", "session_s": 0.25}, headers=who(ana))
        assert late.status_code == 201 and late.json()["t_s"] is not None
        assert c.post(path, json={"text": "no time"}, headers=who(ana)).status_code == 422  # not recording
        listed = c.get(path).json()["annotations"]
        assert [x["text"] for x in listed] == ["in replay", "half a second before", "fin L2 touched the wall"]
        marks = [m for m in c.get(f"/api/sessions/{sid}").json()["marks"] if m["kind"] == "annotation"]
        assert [m["label"] for m in marks][-1] == "Ana: fin L2 touched the wall"
        # a delete needs control too, and says which note is unknown
        assert c.delete(f"{path}/{late.json()['id']}", headers=who(bob)).status_code == 409
        assert c.delete(f"{path}/{late.json()['id']}", headers=who(ana)).status_code == 200
        assert c.delete(f"{path}/{late.json()['id']}", headers=who(ana)).status_code == 404
        assert c.delete(f"{path}/{1 << 70}", headers=who(ana)).status_code == 422
        c.delete("/api/control", headers=who(ana))
    # in the CSV: the note on the first row at or after its time
    rows = list(csv.DictReader(io.StringIO(c.get(f"/api/sessions/{sid}/export?format=csv").text)))
    noted = [(float(r["session_s"]), r["annotation"]) for r in rows if r["annotation"]]
    assert [t for _, t in noted] == ["Ana: half a second before", "Ana: fin L2 touched the wall"]
    assert noted[1][0] == pytest.approx(a["sess_s"], abs=0.011)
    # in the MCAP: foxglove.Log on /annotations
    reader = make_reader(
        io.BytesIO(c.get(f"/api/sessions/{sid}/export?format=mcap").content), decoder_factories=[DecoderFactory()]
    )
    logs = [(s.name, m) for s, _, _, m in reader.iter_decoded_messages(topics=["/annotations"])]
    assert [n for n, _ in logs] == ["foxglove.Log"] * 2
    assert [m.message for _, m in logs] == ["half a second before", "fin L2 touched the wall"]
    assert logs[0][1].name == "Ana"


def test_runs_compared_side_by_side_with_a_what_if(app_and_session):
    c, sid = app_and_session
    runs = [
        {"session_id": sid, "event": "gait:0"},
        {"session_id": sid, "event": "gait:0", "what_if": {"variant": "extended"}},
    ]
    body = {"runs": runs, "align": "event", "channels": ["ax", "p_ax"], "t0": -1.5, "t1": 1.5, "max_points": 300}
    r = c.post("/api/compare/runs", json=body)
    assert r.status_code == 200, r.text
    out = r.json()
    rec, wi = out["runs"]
    assert rec["model"]["what_if"] is False and wi["model"]["what_if"] and "what-if: extended" in wi["label"]
    assert 2.0 < rec["event"]["sess_s"] < 3.5 and len(rec["series"]["x"]) <= 300
    assert rec["range"]["from"] >= -1.5 and rec["range"]["to"] <= 1.5 and rec["stats"]["ax"]["n"] > 250
    # the same measurement; another prediction
    assert wi["stats"]["ax"] == rec["stats"]["ax"] and wi["stats"]["p_ax"]["rms"] != rec["stats"]["p_ax"]["rms"]
    csv_rows = list(csv.DictReader(io.StringIO(c.post("/api/compare/runs?format=csv", json=body).text)))
    assert len(csv_rows) == 4 and float(csv_rows[0]["rms"]) == pytest.approx(rec["stats"]["ax"]["rms"])
    for bad, loc in (
        ({**body, "runs": runs * 4}, ["body", "runs"]),
        ({**body, "runs": [{"session_id": sid, "event": "gait:x"}]}, ["body", "runs", 0, "event"]),
        ({**body, "runs": [{"session_id": sid}]}, ["body", "runs", 0, "event"]),
        ({**body, "runs": [{"session_id": sid, "event": "gait:5"}]}, ["body", "runs", 0, "event"]),
        ({**body, "channels": ["p_extra"]}, ["body", "channels", 0]),
        ({**body, "t0": 2.0, "t1": 1.0}, ["body", "t1"]),
    ):
        r = c.post("/api/compare/runs", json=bad)
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == loc, (bad, r.text)
    assert c.post("/api/compare/runs", json={"runs": [{"session_id": 999}]}).status_code == 404
