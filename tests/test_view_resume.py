"""Issue 23 item 2, the server's half: a viewer whose websocket closes is away, not gone. A
websocket that opens again with its id and secret (``/ws/live?resume=ID&secret=S``) within the
grace period is the same viewer: its id, its control and its replay are still there, and nobody
else took control meanwhile. Without the secret, or after the grace period, it is a new viewer
and its control was released (the others told by a control event)."""

import json

import pytest
from fastapi.testclient import TestClient
from helpers import wait_for

from app.config import Settings
from app.server import create_app


@pytest.fixture
def client(tmp_path):
    settings = Settings(
        link_url="sim://?seed=77&noise=0&truth=model",
        data_dir=tmp_path,
        viser=False,
        allowed_hosts=["testserver"],
        refit_s=0,
    )
    with TestClient(create_app(settings)) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        yield c


def hello(ws) -> dict:
    m = ws.receive_json()
    assert m["type"] == "hello", m
    return m


def proof(h: dict) -> dict[str, str]:
    return {"X-Fintwin-Client": h["client_id"], "X-Fintwin-Secret": h["client_secret"]}


def until_message(ws, check, what: str, limit: int = 5000):
    """Read the stream until a message (or one of an array) satisfies ``check``."""
    for _ in range(limit):
        d = json.loads(ws.receive_text())
        for m in d if isinstance(d, list) else [d]:
            if check(m):
                return m
    raise AssertionError(f"no {what} in {limit} frames")


def a_session(client) -> int:
    client.put("/api/gait", json={"freq_hz": 1.0}).raise_for_status()
    sid = client.post("/api/sessions", json={"name": "resume"}).raise_for_status().json()["id"]
    wait_for(lambda: client.get(f"/api/sessions/{sid}").json().get("samples", 0) > 150, 20, "samples recorded")
    client.post(f"/api/sessions/{sid}/stop").raise_for_status()
    return sid


def test_a_viewer_that_comes_back_with_its_secret_keeps_its_id_control_and_replay(client):
    sid = a_session(client)
    with client.websocket_connect("/ws/live?client=ana") as ws:
        ana = hello(ws)
        me = proof(ana)
        assert (
            client.post("/api/control", json={"client_id": ana["client_id"], "label": "Ana"}, headers=me).status_code
            == 200
        )
        r = client.post(
            "/api/replay", json={"client_id": ana["client_id"], "session_id": sid, "speed": 0.5}, headers=me
        )
        assert r.status_code == 200, r.text
    # the socket is closed: Ana is away, and keeps control; another viewer is refused it
    with client.websocket_connect("/ws/live?client=bo") as other:
        bo = hello(other)
        assert bo["status"]["control"]["holder"]["client_id"] == ana["client_id"]
        assert client.post("/api/control", json={"client_id": bo["client_id"]}, headers=proof(bo)).status_code == 409
    # without the secret (or with another's) the id is not Ana's
    with client.websocket_connect(f"/ws/live?resume={ana['client_id']}&secret=guess") as ws:
        assert hello(ws)["client_id"] != ana["client_id"]
    with client.websocket_connect(f"/ws/live?resume={ana['client_id']}&secret={ana['client_secret']}") as ws:
        back = hello(ws)
        assert back["client_id"] == ana["client_id"] and back["client_secret"] == ana["client_secret"]
        assert back["status"]["control"]["holder"]["client_id"] == ana["client_id"]
        # its replay is still its own: its state comes again after the hello, and it obeys
        state = until_message(ws, lambda m: m["type"] == "replay", "replay state")
        assert state["session_id"] == sid and state["state"] in ("playing", "ended"), state
        until_message(ws, lambda m: m["type"] == "sample" and m["source"] == "replay", "replayed sample")
        r = client.post("/api/replay/pause", json={"client_id": ana["client_id"]}, headers=me)
        assert r.status_code == 200, r.text
        assert client.put("/api/gait", json={"freq_hz": 0.9}, headers=me).status_code == 200  # control works


def test_a_second_socket_that_resumes_closes_the_first_and_serves_the_viewer(client):
    with client.websocket_connect("/ws/live") as first:
        h = hello(first)
        with client.websocket_connect(f"/ws/live?resume={h['client_id']}&secret={h['client_secret']}") as second:
            assert hello(second)["client_id"] == h["client_id"]
            closed = None
            for _ in range(5000):  # the first one is told, after what was on its way
                m = first.receive()
                if m["type"] == "websocket.close":
                    closed = m
                    break
            assert closed is not None and closed["code"] == 4001, closed
            until_message(second, lambda m: m["type"] == "status", "status on the second socket")


def test_a_viewer_away_longer_than_the_grace_period_is_gone_and_its_control_released(client):
    client.app.state.views.grace_s = 0.5
    with client.websocket_connect("/ws/live?client=ana") as ws:
        ana = hello(ws)
        assert (
            client.post(
                "/api/control", json={"client_id": ana["client_id"], "label": "Ana"}, headers=proof(ana)
            ).status_code
            == 200
        )
    with client.websocket_connect("/ws/live?client=bo") as other:
        hello(other)
        event = until_message(other, lambda m: m["type"] == "event" and m["kind"] == "control", "control event")
        assert event["holder"] is None and event["previous"]["client_id"] == ana["client_id"], event
        assert event["detail"] == "disconnected"
        wait_for(lambda: client.get("/api/control").json()["holder"] is None, 10.0, what="control released")
    with client.websocket_connect(f"/ws/live?resume={ana['client_id']}&secret={ana['client_secret']}") as ws:
        assert hello(ws)["client_id"] != ana["client_id"]  # a new viewer: the old one is gone
    assert client.put("/api/gait", json={"freq_hz": 0.9}, headers=proof(ana)).status_code == 403


def test_a_page_that_says_bye_is_gone_at_once_and_its_control_free(client):
    with client.websocket_connect("/ws/live?client=ana") as ws:
        ana = hello(ws)
        assert (
            client.post(
                "/api/control", json={"client_id": ana["client_id"], "label": "Ana"}, headers=proof(ana)
            ).status_code
            == 200
        )
        ws.send_text("bye")  # what the dashboard sends when its tab closes (pagehide)
    # well inside the 30 s a lost connection would keep it
    wait_for(lambda: client.get("/api/control").json()["holder"] is None, 5.0, what="control freed after bye")
    with client.websocket_connect(f"/ws/live?resume={ana['client_id']}&secret={ana['client_secret']}") as ws:
        assert hello(ws)["client_id"] != ana["client_id"]
