"""``fintwin serve`` as a user runs it: a subprocess on free ports, real sockets."""

import asyncio
import json
import socket
import threading
import time

import httpx
import pytest
import websockets
import websockets.sync.client
from helpers import Serve, fintwin, free_port, wait_for


def frames(raw):
    d = json.loads(raw)
    return d if isinstance(d, list) else [d]


async def collect(ws_url, seconds, client="e2e", before_closing=None):
    out = []
    async with websockets.connect(f"{ws_url}?client={client}", max_size=None, open_timeout=60) as ws:
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            raw = await asyncio.wait_for(ws.recv(), 5)
            now = time.monotonic()
            out += [(now, m) for m in frames(raw)]
        if before_closing is not None:
            await asyncio.to_thread(before_closing)
    return out


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Serve(
        "--link", "sim://?seed=31&noise=0&truth=model", "--no-viser", data_dir=tmp_path_factory.mktemp("data")
    ) as s:
        yield s


def robot_t(api):
    return api.get("/api/link").json()["robot_t_s"] or 0.0


def no_gap(samples, rate_hz):
    """Every sample the robot sent arrived: counted on the robot's own clock."""
    t = [m["t_s"] for m in samples]
    return len(t) == round((t[-1] - t[0]) * rate_hz) + 1


def test_samples_arrive_at_the_robots_rate(server):
    got = asyncio.run(collect(server.ws_url, 3.0))
    samples = [(w, m) for w, m in got if m["type"] == "sample"]
    assert got[0][1]["type"] == "hello"
    assert no_gap([m for _, m in samples], 100) and len(samples) > 100
    # robot clock against the wall: it never falls behind. Judged so that only a stuck server fails
    # (one that stops forwarding falls the whole 3 s behind); a loaded machine's scheduler moved
    # it by 0.65 s once, with another test process beside it
    lag = [w - m["t_s"] for w, m in samples]
    assert max(lag) - min(lag) < 2.0


def test_a_gait_is_acked_and_the_predicted_thrust_follows_it(server):
    api = httpx.Client(base_url=server.url, timeout=10)
    r = api.put("/api/gait", json={"freq_hz": 1.0, "gamma1_deg": 90})
    assert r.status_code == 200 and r.json()["t_effective_s"] > 0
    wait_for(lambda: robot_t(api) > r.json()["t_effective_s"], what="the gait to begin")
    big = max(
        m["pred"]["thrust_N"]
        for _, m in asyncio.run(collect(server.ws_url, 2.2))
        if m["type"] == "sample" and m["pred"]
    )
    r = api.put("/api/gait", json={"gamma1_deg": 40})
    wait_for(lambda: robot_t(api) > r.json()["t_effective_s"], what="the new gait to begin")
    small = max(
        m["pred"]["thrust_N"]
        for _, m in asyncio.run(collect(server.ws_url, 2.2))
        if m["type"] == "sample" and m["pred"]
    )
    assert big > 0.1 and small < 0.5 * big


def test_a_422_sends_no_byte(server):
    api = httpx.Client(base_url=server.url, timeout=10)
    assert api.post("/api/stop").status_code == 200
    before = api.get("/api/link").json()["sent"].get("GAIT", 0)
    for body in (
        {"freq_hz": 9},
        {"tr_pwr": 0.7, "tr_rec": 0.7},
        {"gamma1_deg": 120},
        {"gamma1_deg": 90, "scale_right": 1.7},
        {"freq_hz": 2.5, "gamma1_deg": 90},
    ):
        r = api.put("/api/gait", json=body)
        assert r.status_code == 422, (body, r.text)
    # commands go out one at a time, in order: once this STOP is acked, nothing refused is queued
    assert api.post("/api/stop").status_code == 200
    assert api.get("/api/link").json()["sent"].get("GAIT", 0) == before


def test_control_is_exclusive_and_stop_needs_none(server):
    api = httpx.Client(base_url=server.url, timeout=10)
    ids = {}
    for name in ("owner", "other"):
        me = api.post("/api/clients", json={"label": name}).json()
        ids[name] = {"X-Fintwin-Client": me["client_id"], "X-Fintwin-Secret": me["client_secret"]}
    owner, other = ids["owner"], ids["other"]
    assert api.post("/api/control", json={"client_id": owner["X-Fintwin-Client"]}, headers=owner).status_code == 200
    assert api.put("/api/gait", json={"freq_hz": 0.9}, headers=other).status_code == 409
    assert api.post("/api/stop", headers=other).status_code == 200
    assert api.put("/api/gait", json={"freq_hz": 0.9}, headers=owner).status_code == 200
    api.delete("/api/control", headers=owner)


def test_a_stopped_client_with_a_small_buffer_does_not_slow_a_healthy_one(tmp_path):
    """Judged against a control in the same run: the robot time a healthy client receives per
    second, first alone (the control), then while a client that never reads has filled its
    socket's buffers and its own queue (its drops counted by the server). A server held up by
    the stalled client would give the healthy one almost nothing in the second window; a busy
    machine slows both windows alike. At 1 kHz the kernel's buffers (about 6 MB on loopback)
    fill in about 9 s."""
    with Serve("--link", "sim://?seed=32&imu=1000&baud=921600", "--no-viser", data_dir=tmp_path) as s:
        api = httpx.Client(base_url=s.url, timeout=30)
        got: list[tuple[float, dict]] = []
        done = threading.Event()
        failed: list[BaseException] = []

        def healthy():
            try:
                with websockets.sync.client.connect(
                    s.ws_url + "?client=healthy", max_size=None, open_timeout=120
                ) as ws:
                    while not done.is_set():
                        raw = ws.recv(timeout=60)
                        now = time.monotonic()
                        got.extend((now, m) for m in frames(raw) if m["type"] == "sample")
            except BaseException as exc:  # said by the waits below, not lost with the thread
                failed.append(exc)

        def reading(condition):
            def check():
                assert not failed, f"the healthy client failed: {failed[0]!r}"
                return condition()

            return check

        def subscribers():
            return {
                x["name"].split(":")[1].rsplit("-", 1)[0]: x
                for x in api.get("/api/clients").json()["subscribers"]
                if x["name"].startswith("ws:")
            }

        def received(t0: float, t1: float) -> float:
            """Robot seconds the healthy client received per second of wall time within [t0, t1]."""
            t = [m["t_s"] for w, m in got if t0 <= w <= t1]
            return (t[-1] - t[0]) / (t1 - t0)

        reader = threading.Thread(target=healthy, daemon=True)
        reader.start()
        wait_for(reading(lambda: len(got) > 1000), 180, what="the healthy client's first second")
        a0 = got[0][0]
        wait_for(reading(lambda: time.monotonic() - a0 >= 8.0), 30, what="the control window")
        a1 = time.monotonic()
        sock = socket.create_connection(("127.0.0.1", s.port))
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled = websockets.sync.client.connect(
            s.ws_url + "?client=stalled", sock=sock, max_size=None, open_timeout=60
        )
        wait_for(
            reading(lambda: subscribers()["stalled"]["drops"] > 0), 180, what="the stalled client's queue to overflow"
        )
        b0 = time.monotonic()
        wait_for(reading(lambda: time.monotonic() - b0 >= 8.0), 30, what="the judged window")
        b1 = time.monotonic()
        subs = subscribers()
        done.set()
        reader.join(60)
        sock.close()
        _ = stalled
    control, judged = received(a0, a1), received(b0, b1)
    print(f"robot s per wall s: {control:.2f} alone, {judged:.2f} beside a stalled client")
    assert no_gap([m for _, m in got], 1000)  # the healthy client lost nothing ...
    assert judged >= 0.5 * control, (judged, control)  # ... and kept its pace
    assert subs["healthy"]["drops"] == 0
    assert subs["stalled"]["drops"] > 0  # the stalled one only filled its own queue


def test_a_taken_port_is_a_clear_error(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        out = fintwin("serve", "--port", str(port), "--data", str(tmp_path), timeout=60)
    assert out.returncode == 1 and f"port {port} on 127.0.0.1 is taken" in out.stderr


def test_a_public_host_needs_a_token(tmp_path):
    out = fintwin("serve", "--host", "0.0.0.0", "--data", str(tmp_path), timeout=60)
    assert out.returncode == 2 and "set a token" in out.stderr and len(out.stderr.strip().splitlines()) == 1


def two_free_ports():
    """Two free ports in a row (p, p + 1)."""
    for _ in range(50):
        p = free_port()
        with socket.socket() as a:
            try:
                a.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
            return p
    raise AssertionError("no two free ports in a row")


def test_the_3d_views_fallback_never_takes_the_http_port(tmp_path):
    """Another fintwin holds the 3D view's port P; this one asks for HTTP on P + 1: the 3D view
    moves past both, and the server starts."""
    p = two_free_ports()
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", p))
        busy.listen()
        with Serve("--link", "sim://?seed=35", "--viser-port", str(p), data_dir=tmp_path, port=p + 1) as s:
            assert s.port == p + 1
            viser_port = int(s.viser_url.rsplit(":", 1)[1])
            assert viser_port not in (p, p + 1)
            assert httpx.get(s.url + "/api/health", timeout=10).status_code == 200


def test_a_taken_viser_port_moves_and_the_urls_say_where(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        with Serve("--link", "sim://?seed=33", "--viser-port", str(taken), data_dir=tmp_path) as s:
            assert f"(port {taken} was taken)" in "".join(s.output)
            viser_port = int(s.viser_url.rsplit(":", 1)[1])
            assert viser_port != taken
            with websockets.sync.client.connect(s.ws_url, max_size=None) as ws:
                hello = json.loads(ws.recv())
            assert hello["viser_port"] == viser_port
            assert httpx.get(s.viser_url + "/", timeout=10).status_code == 200


def test_token_on_a_served_app(tmp_path):
    token = "abc123-token"
    with Serve("--link", "sim://?seed=34", "--no-viser", "--token", token, data_dir=tmp_path) as s:
        assert f"#token={token}" in "".join(s.output)
        assert httpx.get(s.url + "/api/link").status_code == 401
        assert httpx.get(s.url + "/api/link", headers={"Authorization": f"Bearer {token}"}).status_code == 200
        with pytest.raises(websockets.exceptions.InvalidStatus):
            with websockets.sync.client.connect(s.ws_url) as ws:
                ws.recv()
        with websockets.sync.client.connect(s.ws_url, additional_headers={"X-Fintwin-Token": token}) as ws:
            assert json.loads(ws.recv())["type"] == "hello"


def test_every_connection_to_the_http_port_sends_without_nagle():
    """The port ``fintwin serve`` binds is a TCP socket by name, so asyncio turns Nagle off on
    every connection it accepts: with Nagle on, a small stream message sent while the last one
    waits for the peer's delayed ACK was held for 20-50 ms."""
    from app.cli.serve import bind

    async def main():
        seen = asyncio.get_running_loop().create_future()

        async def accepted(reader, writer):
            seen.set_result(writer.get_extra_info("socket").getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY))
            writer.close()

        sock = bind("127.0.0.1", 0)
        server = await asyncio.start_server(accepted, sock=sock)
        async with server:
            _, writer = await asyncio.open_connection("127.0.0.1", sock.getsockname()[1])
            nodelay = await asyncio.wait_for(seen, 10)
            writer.close()
        return nodelay

    assert asyncio.run(main()) == 1
