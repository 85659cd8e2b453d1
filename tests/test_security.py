"""Nothing gets in, nothing crashes, nothing is lost: every probe of the security issue, from
outside (HTTP and websockets through the real app, real sockets for the transports)."""

from __future__ import annotations

import asyncio
import json
import socket
import threading
import time

import pytest
from fastapi.testclient import TestClient
from helpers import until, wait_for
from starlette.websockets import WebSocketDisconnect

from app.config import Settings
from app.link.link import Link
from app.link.messages import Hello
from app.server import create_app
from app.session import tracker

SIM = "sim://?seed=91&noise=0&truth=model"


def make(tmp_path, base_url="http://127.0.0.1", **kw):
    settings = Settings(link_url=kw.pop("link_url", SIM), data_dir=tmp_path, viser=False, **kw)
    return TestClient(create_app(settings), base_url=base_url)


@pytest.fixture(scope="module")
def c(tmp_path_factory):
    with make(tmp_path_factory.mktemp("d")) as client:
        wait_for(lambda: client.get("/api/link").json()["state"] == "up", what="the link")
        yield client


def raw(c, method, path, text, **headers):
    return c.request(method, path, content=text, headers={"content-type": "application/json", **headers})


# --- Host and Origin ---------------------------------------------------------------------------
def test_a_foreign_host_is_refused_before_anything_happens(c):
    """DNS rebinding: a page on attacker.example that resolves to 127.0.0.1 sends Host: attacker.example."""
    before = c.get("/api/link").json()["sent"].get("GAIT", 0)
    for method, path in (("PUT", "/api/gait"), ("GET", "/api/link"), ("POST", "/api/stop"), ("GET", "/dashboard/")):
        r = c.request(
            method, path, json={"freq_hz": 1} if method == "PUT" else None, headers={"Host": "attacker.example"}
        )
        assert r.status_code == 400 and "not this server's name" in r.json()["detail"]["msg"], (method, path)
    assert c.get("/api/link").json()["sent"].get("GAIT", 0) == before
    for host in ("127.0.0.1:8000", "localhost", "[::1]:8000"):
        assert c.get("/api/health", headers={"Host": host}).status_code == 200, host


def test_a_foreign_origin_cannot_change_anything(c):
    for origin in ("http://evil.example", "null", "http://127.0.0.1.evil.example", "file://"):
        for method, path in (
            ("POST", "/api/stop"),
            ("PUT", "/api/gait"),
            ("POST", "/api/sessions"),
            ("DELETE", "/api/control"),
        ):
            r = c.request(method, path, json={} if method != "DELETE" else None, headers={"Origin": origin})
            assert r.status_code == 403 and "may not change" in r.json()["detail"]["msg"], (origin, path)
        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("ws://127.0.0.1/ws/live", headers={"Origin": origin}) as ws:
                ws.receive_json()
    # reading from another page is no change (and CORS keeps its answers from that page anyway)
    assert c.get("/api/health", headers={"Origin": "http://evil.example"}).status_code == 200
    # the dashboard's own origin, and scripts without one, may
    assert c.post("/api/stop", headers={"Origin": "http://127.0.0.1"}).status_code == 200
    assert c.post("/api/stop").status_code == 200


def test_names_given_with_allow_host_are_answered(tmp_path):
    with make(tmp_path, base_url="http://fish.lab.example", allowed_hosts=["fish.lab.example"]) as c:
        assert c.get("/api/health").status_code == 200
        assert c.post("/api/stop", headers={"Origin": "http://fish.lab.example"}).status_code in (200, 503)
        assert c.get("/api/health", headers={"Host": "other.example"}).status_code == 400


# --- who may connect: the token rule lives in the settings ---------------------------------------
def test_a_bind_beyond_loopback_needs_a_token_however_the_app_is_made():
    with pytest.raises(ValueError, match="set a token"):
        Settings(host="0.0.0.0")
    with pytest.raises(ValueError, match="set a token"):
        Settings(host="192.0.2.7")
    assert Settings(host="0.0.0.0", token="a-long-token").needs_token


def test_without_a_token_other_machines_are_refused(tmp_path):
    """uvicorn app.main:app --host 0.0.0.0 binds everywhere with the default (loopback) settings:
    a peer from another machine is refused, whatever uvicorn was told."""
    app = create_app(Settings(data_dir=tmp_path, viser=False, link_url=SIM))
    with TestClient(app, base_url="http://127.0.0.1", client=("203.0.113.9", 51000)) as remote:
        for method, path in (
            ("GET", "/api/link"),
            ("GET", "/api/health"),
            ("GET", "/dashboard/"),
            ("POST", "/api/stop"),
        ):
            r = remote.request(method, path)
            assert r.status_code == 403 and "this machine only" in r.json()["detail"]["msg"], path
        with pytest.raises(WebSocketDisconnect):
            with remote.websocket_connect("ws://127.0.0.1/ws/live") as ws:
                ws.receive_json()
    with TestClient(app, base_url="http://127.0.0.1", client=("127.0.0.1", 51000)) as local:
        assert local.get("/api/health").status_code == 200


def test_a_served_token_guards_other_machines_too(tmp_path):
    token = "lab-token-123"
    app = create_app(Settings(data_dir=tmp_path, viser=False, link_url=SIM, host="0.0.0.0", token=token))
    with TestClient(app, base_url="http://192.0.2.7:8000", client=("203.0.113.9", 51000)) as remote:
        assert remote.get("/api/link").status_code == 401
        assert remote.get("/api/link", headers={"X-Fintwin-Token": token}).status_code == 200
        # bound to every address: an address of the machine is its name, a DNS name is not
        assert remote.get("/api/link", headers={"X-Fintwin-Token": token, "Host": "evil.example"}).status_code == 400


# --- bounded bodies, short answers ---------------------------------------------------------------
def test_bodies_over_the_limit_are_413_without_being_read(c):
    big = json.dumps({"name": "x" * (2 << 20)})
    r = raw(c, "POST", "/api/sessions", big)
    assert r.status_code == 413 and "over" in r.json()["detail"]["msg"]

    def chunks():  # no Content-Length: counted as it streams in
        for _ in range(40):
            yield b" " * 65536

    r = c.post("/api/sessions", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_a_422_quotes_a_short_excerpt_not_the_input(c):
    body = json.dumps({"freq_hz": "x" * 900_000})
    r = raw(c, "PUT", "/api/gait", body)
    assert r.status_code == 422 and len(r.content) < 2000
    assert r.json()["detail"][0]["loc"] == ["body", "freq_hz"]


@pytest.mark.parametrize(
    "body, loc",
    [
        ('{"freq_hz": true}', ["body", "freq_hz"]),
        ('{"freq_hz": "1.0"}', ["body", "freq_hz"]),
        ('{"freq_hz": NaN}', ["body", "freq_hz"]),
        ('{"gamma1_deg": Infinity}', ["body", "gamma1_deg"]),
        ('{"gamma1_deg": 1e400}', ["body", "gamma1_deg"]),
        ('{"tr_pwr": -Infinity}', ["body", "tr_pwr"]),
    ],
)
def test_numbers_are_strict_and_finite_and_never_reach_the_robot(c, body, loc):
    before = c.get("/api/link").json()["sent"].get("GAIT", 0)
    r = raw(c, "PUT", "/api/gait", body)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == loc
    assert c.post("/api/stop").status_code == 200
    assert c.get("/api/link").json()["sent"].get("GAIT", 0) == before


@pytest.mark.parametrize(
    "method, path, body",
    [
        ("PUT", "/api/model", '{"variant": "paper", "params": {"fin": {"force_scale": NaN}}}'),
        ("PUT", "/api/model", '{"variant": "paper", "params": {"numerics": {"quadrature": "gauss\\ud800"}}}'),
        ("POST", "/api/sessions", '{"name": "\\ud800"}'),
        ("POST", "/api/sessions", '{"name": 5}'),
        ("PUT", "/api/link", '{"url": "sim://\\udfff"}'),
        ("POST", "/api/control", '{"client_id": "x", "label": "\\ud800"}'),
        ("POST", "/api/replay", '{"client_id": "x-1", "session_id": 1, "speed": NaN}'),
        ("POST", "/api/replay", '{"client_id": "x-1", "session_id": 1, "start_s": 1e400}'),
        ("POST", "/api/replay/seek", '{"client_id": "x-1", "t_s": Infinity}'),
        ("POST", "/api/replay/speed", '{"client_id": "x-1", "speed": true}'),
    ],
)
def test_bad_values_anywhere_are_422(c, method, path, body):
    r = raw(c, method, path, body)
    assert r.status_code == 422, r.text
    assert isinstance(r.json()["detail"], list) and r.json()["detail"][0]["msg"]


@pytest.mark.parametrize(
    "method, path",
    [
        ("GET", "/api/sessions/{id}"),
        ("PATCH", "/api/sessions/{id}"),
        ("DELETE", "/api/sessions/{id}"),
        ("GET", "/api/sessions/{id}/data"),
        ("GET", "/api/sessions/{id}/export"),
        ("GET", "/api/sessions/{id}/compare"),
        ("POST", "/api/sessions/{id}/whatif"),
        ("POST", "/api/sessions/{id}/stop"),
        ("GET", "/api/sessions/{id}/tracks/1"),
        ("POST", "/api/sessions/{id}/tracks"),
    ],
)
def test_session_ids_out_of_range_are_404(c, method, path):
    for sid in (2**63, 2**64 + 5, 10**30, -1, 0):
        kw = {}
        if method in ("PATCH", "POST") and not path.endswith("tracks"):
            kw["json"] = {} if not path.endswith("stop") else None
        if path.endswith("tracks"):
            kw["files"] = {"file": ("t.csv", b"t,x\n0,0\n", "text/csv")}
        r = c.request(method, path.format(id=sid), **kw)
        assert r.status_code == 404, (sid, r.status_code, r.text)


def test_what_if_on_a_session_without_samples_is_409(c):
    store = c.app.state.store  # a session that ended before its first sample
    sid = store.create("empty", "", "sim://", None, {"variant": "paper", "flags": {}, "params": {}})
    store.finish(sid)
    r = c.post(f"/api/sessions/{sid}/whatif", json={"variant": "extended"})
    assert r.status_code == 409 and "no samples" in r.json()["detail"]["msg"]


# --- link URLs from the network --------------------------------------------------------------------
@pytest.mark.parametrize(
    "url",
    [
        "spy:///dev/null?file={tmp}/spied",
        "serial:///etc/passwd",
        "/etc/passwd",
        "serial://{tmp}",
        "hwgrep://.*",
        "alt:///dev/ttyS0?class=PosixPollSerial",
        "loop://",
        "socket://203.0.113.9:22",
        "rfc2217://example.org:2217",
        "socket://127.0.0.1:9?logging=debug",
        "/dev/tty",
        "/dev/pts/0",
        "bogus://x",
    ],
)
def test_link_urls_off_the_list_are_refused_before_anything_opens(c, tmp_path, url):
    url = url.format(tmp=tmp_path)
    was = c.get("/api/link").json()["url"]
    r = c.put("/api/link", json={"url": url})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "url"], r.text
    assert not (tmp_path / "spied").exists()
    assert c.get("/api/link").json()["url"] == was


def test_the_refusal_never_says_whether_a_path_exists(c, tmp_path):
    (tmp_path / "there").write_text("x")
    a = c.put("/api/link", json={"url": f"serial://{tmp_path}/there"}).json()["detail"][0]["msg"]
    b = c.put("/api/link", json={"url": f"serial://{tmp_path}/not-there"}).json()["detail"][0]["msg"]
    assert a.replace("not-there", "there") == b.replace("not-there", "there")


def test_a_socket_to_a_host_the_operator_allowed_is_accepted(tmp_path):
    with make(tmp_path, link_hosts=["robot.lab.example"]) as c:
        r = c.put("/api/link", json={"url": "socket://robot.lab.example:5000"})
        assert r.status_code == 200 and r.json()["url"] == "socket://robot.lab.example:5000"
        c.put("/api/link", json={"url": None})


def test_the_command_line_link_is_trusted(tmp_path):
    """--link takes any URL (the operator is trusted): loop:// is refused from the network only."""
    with make(tmp_path, link_url="loop://") as c:
        assert c.get("/api/link").json()["url"] == "loop://"


# --- uploads ---------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def session_id(c):
    sid = c.post("/api/sessions", json={"name": "for tracks"}).json()["id"]
    wait_for(lambda: c.get(f"/api/sessions/{sid}").json()["duration_s"] >= 1.0, 30.0, what="a second recorded")
    c.post(f"/api/sessions/{sid}/stop")
    return sid


def test_a_tiny_track_that_asks_for_a_huge_grid_is_refused_at_once(c, session_id):
    data = b"mass A\nt,x,y\n" + b"".join(b"%g,%g,0\n" % (t, t) for t in (0, 1e-6, 2e-6, 3e-6, 4e-6, 5e-6, 1.0))
    assert len(data) < 150
    t0 = time.monotonic()
    r = c.post(f"/api/sessions/{session_id}/tracks", files={"file": ("tiny.csv", data, "text/csv")})
    assert r.status_code == 422 and "frame" in r.json()["detail"][0]["msg"]
    assert time.monotonic() - t0 < 10


@pytest.mark.parametrize("row", [b"3,nan,0", b"3,inf,0", b"3,1e308,0", b"inf,1,0"])
def test_a_track_with_non_finite_values_is_refused(c, session_id, row):
    rows = [b"%d,%g,0" % (k, 0.1 * k) for k in range(10)]
    rows[3] = row
    r = c.post(
        f"/api/sessions/{session_id}/tracks", files={"file": ("bad.csv", b"t,x,y\n" + b"\n".join(rows), "text/csv")}
    )
    assert r.status_code == 422 and r.json()["detail"][0]["msg"]


def test_uploads_at_once_never_block_the_server(c, session_id):
    """Six uploads of a 100,000-point track at once: each answered (imported, or busy: try
    again), and the server answers others all the while."""
    import numpy as np

    t = np.arange(0, 100_000) / 1000.0
    data = tracker.synthetic_csv(t, 0.1 * t, 0 * t).encode()
    results: list[int] = []

    def upload():
        r = c.post(
            f"/api/sessions/{session_id}/tracks", files={"file": ("big.csv", data, "text/csv")}, data={"offset_s": "0"}
        )
        results.append((r.status_code, r.text[:200]))

    threads = [threading.Thread(target=upload) for _ in range(6)]
    for th in threads:
        th.start()
    worst = 0.0
    while any(th.is_alive() for th in threads):
        t0 = time.monotonic()
        assert c.get("/api/health").status_code == 200
        worst = max(worst, time.monotonic() - t0)
    for th in threads:
        th.join()
    codes = [code for code, _ in results]
    assert set(codes) <= {201, 429} and 201 in codes, results  # 429: your own job runs (Retry-After)
    assert worst < 1.0, f"the server took {worst:.2f} s to answer while uploads ran"


# --- transports ------------------------------------------------------------------------------------
def test_a_socket_link_keeps_the_bytes_sent_at_connect():
    """A robot that greets at once (its HELLO in the first bytes): pyserial's socket:// flushed them."""
    from app.link.codec import encode

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]

    def robot():
        conn, _ = server.accept()
        conn.sendall(encode(Hello("greeter", 1, 100)))
        conn.recv(100)
        time.sleep(0.5)
        conn.close()

    th = threading.Thread(target=robot, daemon=True)
    th.start()

    async def scenario():
        got = []
        link = Link(f"socket://127.0.0.1:{port}", sink=got.extend)
        await link.start(require_open=True)
        await until(lambda: any(isinstance(m, Hello) for m in got), what="the robot's HELLO")
        await link.stop()
        return link

    link = asyncio.run(scenario())
    server.close()
    assert link.hello is not None and link.hello.firmware == "greeter"


def test_last_error_clears_when_the_link_recovers():
    async def scenario():
        link = Link("sim://?seed=93&realtime=0&dropout=1:1", sink=lambda batch: None)
        await link.start()
        await until(lambda: "down" in link.states, 20, what="the drop-out")
        await until(lambda: link.state == "up" and link.states[-1] == "up", 20, what="the link back")
        status = link.status()
        await link.stop()
        return link.states, status

    states, status = asyncio.run(scenario())
    assert "down" in states and status["last_error"] == ""


# --- the dashboard's page ----------------------------------------------------------------------
def test_the_dashboard_forbids_inline_script_and_framing(c):
    r = c.get("/dashboard/")
    csp = r.headers["content-security-policy"]
    assert "script-src 'self'" in csp and "'unsafe-inline'" not in csp.split("script-src")[1].split(";")[0]
    assert "frame-ancestors 'none'" in csp and r.headers["x-frame-options"] == "DENY"
    assert r.headers["x-content-type-options"] == "nosniff"
    assert "<script>" not in r.text  # every script is a file of this server
