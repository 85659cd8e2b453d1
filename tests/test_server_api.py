"""The app in-process: HTTP routes, the websocket stream, validation, control, tokens."""

import time
import zlib

import pytest
from fastapi.testclient import TestClient
from helpers import wait_for
from starlette.websockets import WebSocketDisconnect

from app.config import Settings
from app.link.sim.protocol_sim import robot_for
from app.server import create_app

URL = "sim://?seed={seed}&noise=0&truth=model"


def make(tmp_path, seed, **kw):
    """The app in-process; its test client's host name (testserver) is allowed like a lab's own name."""
    settings = Settings(
        link_url=URL.format(seed=seed), data_dir=tmp_path, viser=False, allowed_hosts=["testserver"], **kw
    )
    return TestClient(create_app(settings))


def robot(client):
    return robot_for(client.app.state.twin.link.url.target)


def gaits_received(client):
    return robot(client).decoder.valid.get("GAIT", 0)


def nothing_sent_since(client, gaits_before):
    """True once a STOP sent now is acked and the robot saw no GAIT line before it: the link
    sends in order, so a refused gait that had gone out would have arrived first."""
    assert client.post("/api/stop").status_code == 200
    return gaits_received(client) == gaits_before


@pytest.fixture
def client(tmp_path, request):
    seed = 100 + zlib.crc32(request.node.name.encode()) % 100000  # fixed per test, different across tests
    with make(tmp_path, seed) as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        yield c


def test_health_link_and_ports(client):
    assert client.get("/api/health").json()["status"] == "ok"
    link = client.get("/api/link").json()
    assert link["kind"] == "sim" and link["robot"]["firmware"] == "fintwin-sim"
    assert "sim://" in client.get("/api/ports").json()["simulated"]
    assert "/api/gait" in client.get("/openapi.json").json()["paths"]


def test_put_gait_answers_after_the_ack_with_the_effective_time(client):
    r = client.put("/api/gait", json={"freq_hz": 0.8, "gamma1_deg": 70})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["gait"]["freq_hz"] == 0.8 and body["gait"]["gamma1_deg"] == 70 and body["gait"]["tr_pwr"] == 0.3
    assert body["t_effective_s"] > 0 and body["rtt_ms"] > 0
    g = client.get("/api/gait").json()
    assert g["gait"]["freq_hz"] == 0.8 and g["t_effective_s"] == body["t_effective_s"]
    # a second gait while the first runs takes effect at the next cycle boundary
    r2 = client.put("/api/gait", json={"freq_hz": 1.0}).json()
    cycles = (r2["t_effective_s"] - body["t_effective_s"]) * 0.8
    assert cycles == pytest.approx(round(cycles), abs=0.002)


def test_a_gait_is_checked_and_encoded_once_on_its_way_to_the_wire(client, monkeypatch):
    """One PUT /api/gait: the servos' check runs once, the gait is turned into the wire's
    numbers once (the line is written as made then) and read back into a gait once on the host
    (its rounding) and once by the robot; the model predicts exactly what the robot runs."""
    from app.link import codec, link

    calls = {"check": 0, "encode": 0, "read": 0}

    def counted(name, real):
        def wrapper(*args, **kw):
            calls[name] += 1
            return real(*args, **kw)

        return wrapper

    monkeypatch.setattr(link, "check_gait", counted("check", link.check_gait))
    monkeypatch.setattr(codec, "gait_fields", counted("encode", codec.gait_fields))
    monkeypatch.setattr(codec, "gait_of_fields", counted("read", codec.gait_of_fields))
    predictor = client.app.state.twin.predictor
    predicted = []
    monkeypatch.setattr(
        predictor, "gait_acked", lambda g, t, real=predictor.gait_acked: (predicted.append(g), real(g, t))
    )
    before = gaits_received(client)
    r = client.put("/api/gait", json={"freq_hz": 0.8123, "gamma1_deg": 70.04, "tr_pwr": 0.3333})
    assert r.status_code == 200, r.text
    assert gaits_received(client) == before + 1
    assert calls == {"check": 1, "encode": 1, "read": 2}
    fw = robot(client).fw
    ran = (fw.pending[0] if fw.pending is not None else fw.running).gait
    assert predicted == [ran] and ran.freq_hz == pytest.approx(0.812, abs=1e-12)
    assert r.json()["gait"]["gamma1_deg"] == pytest.approx(70.0) and r.json()["gait"]["tr_pwr"] == pytest.approx(0.333)


@pytest.mark.parametrize(
    "body, fields",
    [
        ({"freq_hz": 0}, [["body", "freq_hz"]]),
        (
            {"freq_hz": -1, "tr_pwr": 2, "gamma1_deg": 200},
            [["body", "freq_hz"], ["body", "tr_pwr"], ["body", "gamma1_deg"]],
        ),
        ({"tr_pwr": 0.6, "tr_rec": 0.6}, [["body", "tr_rec"]]),
        ({"freq_hz": 2.5}, [["body", "freq_hz"]]),
        ({"scale_left": 1.5}, [["body", "scale_left"]]),
        ({"colour": "red"}, [["body", "colour"]]),
        ({"freq_hz": "fast"}, [["body", "freq_hz"]]),
    ],
)
def test_invalid_gaits_are_422_naming_each_field_and_send_no_byte(client, body, fields):
    before = gaits_received(client)
    r = client.put("/api/gait", json=body)
    assert r.status_code == 422
    assert sorted(e["loc"] for e in r.json()["detail"]) == sorted(fields)
    assert nothing_sent_since(client, before)


def test_a_refused_value_is_named_in_the_apis_own_units(client):
    """Radians never leak into a _deg field: the model's error comes back in degrees."""
    r = client.put("/api/gait", json={"gamma0_deg": 0, "gamma1_deg": 90, "tr_pwr": 0.1})
    assert r.status_code == 422
    err = r.json()["detail"][0]
    assert err["loc"] == ["body", "freq_hz"] and "deg/s" in err["msg"]
    r = client.put("/api/gait", json={"gamma1_deg": 95})
    assert r.json()["detail"][0]["loc"] == ["body", "gamma1_deg"] and "90" in r.json()["detail"][0]["msg"]


def test_pose_and_stop(client):
    r = client.post("/api/pose", json={"angles_deg": [0, 30, -45, 0, -30, -45]})
    assert r.status_code == 200, r.text
    wait_for(lambda: robot(client).fw.state == "POSE", what="the pose")
    bad = client.post("/api/pose", json={"angles_deg": [0, 120, 0, 0, 0, 0]})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "angles_deg", 1]
    assert client.post("/api/pose", json={"angles_deg": [0, 0, 0]}).status_code == 422
    assert client.post("/api/stop").status_code == 200
    wait_for(lambda: robot(client).fw.state == "IDLE", what="the stop")


def register(client, label):
    """A script's identity over HTTP (POST /api/clients): its id and the headers that prove it."""
    r = client.post("/api/clients", json={"label": label})
    assert r.status_code == 201, r.text
    me = r.json()
    return me["client_id"], {"X-Fintwin-Client": me["client_id"], "X-Fintwin-Secret": me["client_secret"]}


def test_control_is_exclusive_and_stop_works_for_everyone(client):
    alice, a = register(client, "alice")
    bob, b = register(client, "bob")
    assert client.post("/api/control", json={"client_id": alice, "label": "Alice"}, headers=a).status_code == 200
    assert client.put("/api/gait", json={"freq_hz": 0.9}, headers=a).status_code == 200
    r = client.put("/api/gait", json={"freq_hz": 0.7}, headers=b)
    assert r.status_code == 409 and r.json()["detail"]["holder"]["label"] == "Alice"
    assert client.put("/api/gait", json={"freq_hz": 0.7}).status_code == 409  # a script, too
    taken = client.post("/api/control", json={"client_id": bob}, headers=b)
    assert taken.status_code == 409 and "Alice" in taken.json()["detail"]["msg"]
    assert client.post("/api/stop", headers=b).status_code == 200
    assert client.post("/api/control", json={"client_id": bob, "force": True}, headers=b).status_code == 200
    assert client.put("/api/gait", json={"freq_hz": 0.7}, headers=a).status_code == 409
    assert client.get("/api/control").json()["holder"]["client_id"] == bob


def test_the_holder_cannot_be_impersonated(client):
    """Issue 18, item 2: the holder's id is public (GET /api/control); with it alone, or with
    another client's secret, nothing is allowed (403), and STOP still is."""
    alice, a = register(client, "alice")
    mallory, m = register(client, "mallory")
    assert client.post("/api/control", json={"client_id": alice, "label": "Alice"}, headers=a).status_code == 200
    public = client.get("/api/control").json()["holder"]["client_id"]
    assert public == alice
    for headers in (
        {"X-Fintwin-Client": public},
        {"X-Fintwin-Client": public, "X-Fintwin-Secret": "guess"},
        {"X-Fintwin-Client": public, "X-Fintwin-Secret": m["X-Fintwin-Secret"]},
    ):
        assert client.put("/api/gait", json={"freq_hz": 0.9}, headers=headers).status_code == 403
        assert client.put("/api/link", json={"url": "sim://"}, headers=headers).status_code == 403
        assert client.delete("/api/control", headers=headers).status_code == 403
    # naming someone else in a body, with one's own proof: 403 too
    assert client.post("/api/control", json={"client_id": alice, "force": True}, headers=m).status_code == 403
    assert client.post("/api/control", json={"client_id": alice, "force": True}).status_code == 403
    assert client.get("/api/control").json()["holder"]["client_id"] == alice
    assert client.post("/api/stop", headers={"X-Fintwin-Client": public}).status_code == 200  # never refused
    assert client.post("/api/stop").status_code == 200


def test_a_viewer_cannot_replay_into_another_viewers_stream(client):
    with client.websocket_connect("/ws/live?client=victim") as ws:
        victim = ws.receive_json()
        assert "client_secret" in victim and victim["client_secret"] not in client.get("/api/control").text
        attacker, h = register(client, "attacker")
        r = client.post("/api/replay", json={"client_id": victim["client_id"], "session_id": 1}, headers=h)
        assert r.status_code == 403
        assert client.post("/api/replay", json={"client_id": victim["client_id"], "session_id": 1}).status_code == 403


def test_model_get_and_put(client):
    m = client.get("/api/model").json()
    assert m["variant"] == "paper" and m["params"]["fin"]["span_m"] == 0.09
    r = client.put("/api/model", json={"variant": "extended", "params": {"fin": {"force_scale": 0.8}}})
    assert r.status_code == 200 and r.json()["variant"] == "extended"
    assert r.json()["params"]["fin"]["force_scale"] == 0.8
    bad = client.put("/api/model", json={"variant": "paper", "params": {"fin": {"span_m": -1}}})
    assert client.get("/api/model").json()["params"]["fin"]["force_scale"] == 0.8  # nothing changed
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "params", "fin", "span_m"]
    assert client.put("/api/model", json={"variant": "fancy"}).status_code == 422
    assert client.get("/api/model").json()["params"]["fin"]["force_scale"] == 0.8


def test_put_link_switches_and_refuses_bad_urls(client):
    assert client.put("/api/link", json={"url": "bluetooth"}).status_code == 422
    r = client.put("/api/link", json={"url": URL.format(seed=4242)})
    assert r.status_code == 200
    wait_for(
        lambda: (
            client.get("/api/link").json()["url"].endswith("4242&noise=0&truth=model")
            and client.get("/api/link").json()["state"] == "up"
        ),
        what="the new link",
    )


def test_websocket_streams_samples_fins_and_status(client):
    client.put("/api/gait", json={"freq_hz": 1.0})
    with client.websocket_connect("/ws/live?client=viewer") as ws:
        hello = ws.receive_json()
        assert hello["type"] == "hello" and hello["client_id"].startswith("viewer-")
        assert hello["model"]["variant"] == "paper" and hello["stream_version"] == 2
        kinds, samples = set(), []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 2.5:
            frame = ws.receive_json()
            for m in frame if isinstance(frame, list) else [frame]:
                kinds.add(m["type"])
                if m["type"] == "sample":
                    samples.append(m)
                if m["type"] == "status":
                    assert "drops" in m and m["link"]["state"] == "up"
    assert {"sample", "fins", "status"} <= kinds
    s = samples[-1]
    assert s["source"] == "live" and len(s["meas"]["accel_m_s2"]) == 3 and len(s["meas"]["gyro_rad_s"]) == 3
    for key in ("accel_m_s2", "gyro_rad_s", "thrust_N", "speed_m_s", "x_m", "y_m", "heading_rad", "phase"):
        assert key in s["pred"]
    rate = (len(samples) - 1) / (samples[-1]["t_s"] - samples[0]["t_s"])
    assert rate == pytest.approx(100, rel=0.03)
    # truth=model, noise=0: the prediction is the robot, to the protocol's resolution
    assert abs(s["pred"]["accel_m_s2"][0] - s["meas"]["accel_m_s2"][0]) < 0.002


def test_predicted_thrust_follows_the_new_gait(client):
    def peak_thrust(seconds):
        peak = 0.0
        with client.websocket_connect("/ws/live") as ws:
            ws.receive_json()
            t0 = time.monotonic()
            while time.monotonic() - t0 < seconds:
                frame = ws.receive_json()
                for m in frame if isinstance(frame, list) else [frame]:
                    if m["type"] == "sample" and m["pred"]:
                        peak = max(peak, m["pred"]["thrust_N"])
        return peak

    client.put("/api/gait", json={"freq_hz": 1.0, "gamma1_deg": 90})
    big = peak_thrust(2.5)
    t_eff = client.put("/api/gait", json={"freq_hz": 1.0, "gamma1_deg": 45}).json()["t_effective_s"]
    # the new gait starts at the next cycle boundary: wait for it on the robot's own clock
    wait_for(lambda: (client.get("/api/link").json()["robot_t_s"] or 0) > t_eff, what="the new gait")
    small = peak_thrust(2.5)
    assert big > 0.1 and small < 0.5 * big


def test_token_guards_commands_and_websockets(tmp_path):
    token = "s3cret-token"
    with make(tmp_path, 777, token=token) as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/link").status_code == 401
        assert c.post("/api/stop").status_code == 401
        assert c.get("/api/link", headers={"Authorization": "Bearer wrong-token"}).status_code == 401
        for way in (
            {"headers": {"Authorization": f"Bearer {token}"}},
            {"headers": {"X-Fintwin-Token": token}},
            {"params": {"token": token}},
        ):
            assert c.get("/api/link", **way).status_code == 200, way
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/ws/live") as ws:
                ws.receive_json()
        # the websocket takes the token in the same places as HTTP
        with c.websocket_connect(f"/ws/live?token={token}") as ws:
            assert ws.receive_json()["type"] == "hello"
        for header in ({"Authorization": f"Bearer {token}"}, {"X-Fintwin-Token": token}):
            with c.websocket_connect("/ws/live", headers=header) as ws:
                assert ws.receive_json()["type"] == "hello"


def test_the_dashboard_and_plotly_are_served(client):
    page = client.get("/dashboard/")
    assert page.status_code == 200 and "/vendor/plotly.min.js" in page.text
    js = client.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000
    assert client.get("/vendor/plotly.min.js", headers={"If-None-Match": js.headers["etag"]}).status_code == 304
    assert client.get("/static/js/main.js").status_code == 200
    assert client.get("/").status_code == 200


def test_a_profile_saved_or_deleted_is_told_to_every_viewer(client):
    with client.websocket_connect("/ws/live?client=viewer") as ws:
        assert ws.receive_json()["type"] == "hello"
        profile = {"fintwin_profile": 1, "name": "tank-c", "params": {}}
        assert client.post("/api/profiles", json=profile).status_code == 201
        assert client.delete("/api/profiles/tank-c").status_code == 204
        assert client.delete("/api/profiles/tank-c").status_code == 404  # gone: nothing more is told
        told = []
        t0 = time.monotonic()
        while len(told) < 2 and time.monotonic() - t0 < 10:
            frame = ws.receive_json()
            told += [
                (m["action"], m["name"])
                for m in (frame if isinstance(frame, list) else [frame])
                if m["type"] == "event" and m["kind"] == "profiles"
            ]
    assert told == [("saved", "tank-c"), ("deleted", "tank-c")]


def test_the_servos_limits_cannot_be_widened_over_the_network(client):
    """Issue 18, item 4: PUT /api/model with wider servos was accepted and the next pose
    wrote $POSE,1,1700 to the robot. Widening is 403 and changes nothing; narrowing holds."""
    wide = [{"min_deg": -170, "max_deg": 170, "max_speed_deg_s": 1000}] * 3
    before = client.get("/api/model").json()
    r = client.put("/api/model", json={"variant": "paper", "params": {"servos": {"left": wide, "right": wide}}})
    assert r.status_code == 403, r.text
    assert "cannot be widened" in r.json()["detail"]["msg"] and "L1.max_deg 170 > 90" in r.json()["detail"]["widened"]
    assert client.get("/api/model").json() == before
    poses = robot(client).decoder.valid.get("POSE", 0)
    r = client.post("/api/pose", json={"angles_deg": [170, 0, 0, 0, 0, 0]})
    assert r.status_code == 422 and robot(client).decoder.valid.get("POSE", 0) == poses
    # a faster servo alone is a widening too; a narrower one is allowed and then enforced
    fast = [{"max_speed_deg_s": 601}, {}, {}]
    assert client.put("/api/model", json={"params": {"servos": {"left": fast}}}).status_code == 403
    narrow = [{"min_deg": -45, "max_deg": 45}] * 3
    r = client.put("/api/model", json={"params": {"servos": {"left": narrow, "right": narrow}}})
    assert r.status_code == 200, r.text
    assert client.post("/api/pose", json={"angles_deg": [60, 0, 0, 0, 0, 0]}).status_code == 422
    assert client.post("/api/pose", json={"angles_deg": [40, 0, 0, 0, 0, 0]}).status_code == 200
    assert robot(client).decoder.valid.get("POSE", 0) == poses + 1


def test_a_stored_profile_with_wider_servos_is_refused_when_chosen(client):
    wide = [{"min_deg": -120, "max_deg": 120}] * 3
    r = client.post(
        "/api/profiles",
        json={
            "fintwin_profile": 1,
            "name": "loose",
            "variant": "paper",
            "params": {"servos": {"left": wide, "right": wide}},
        },
    )
    assert r.status_code == 201, r.text
    r = client.put("/api/model", json={"profile": "loose"})
    assert r.status_code == 403 and "L2.min_deg -120 < -90" in r.json()["detail"]["widened"]
