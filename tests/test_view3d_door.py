"""The 3D view behind the same door as the dashboard (issue 18, item 5): viser listens on
loopback only, whatever ``--host`` says, and the network reaches it through the app's port at
``/viser/``, where the token, Host and Origin rules hold. From outside, on a real server."""

from __future__ import annotations

import asyncio
import sys

import httpx
import pytest
import websockets
from helpers import Serve
from websockets.exceptions import WebSocketException

TOKEN = "door-test-token"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Serve(
        "--link",
        "sim://?truth=model&seed=41",
        "--token",
        TOKEN,
        "--viser-port",
        "0",
        data_dir=tmp_path_factory.mktemp("door"),
    ) as s:
        yield s


def listening_on(port: int) -> set[str]:
    """The local addresses a TCP port listens on (Linux's /proc/net/tcp)."""
    out = set()
    for line in open("/proc/net/tcp").read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            out.add(".".join(str(int(addr[i : i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp")
def test_viser_listens_on_loopback_only(server):
    port = int(server.viser_url.rsplit(":", 1)[1])
    assert listening_on(port) == {"127.0.0.1"}


def test_the_page_is_framed_by_the_dashboard_only(server):
    r = httpx.get(server.view3d_url + "/", timeout=10)
    assert r.status_code == 200 and '<div id="root">' in r.text
    assert r.headers["x-frame-options"] == "SAMEORIGIN"
    assert r.headers["content-security-policy"] == "frame-ancestors 'self'"
    dash = httpx.get(server.url + "/dashboard/", timeout=10).headers["content-security-policy"]
    assert "frame-src 'self'" in dash and "frame-ancestors 'none'" in dash


async def first_frame(url: str, **kw) -> bytes | str:
    async with websockets.connect(url, subprotocols=["viser-v1.1.1"], open_timeout=10, **kw) as ws:
        return await asyncio.wait_for(ws.recv(), 10)


def test_the_scene_needs_the_token_and_an_origin_of_this_server(server):
    ws_url = server.url.replace("http://", "ws://") + "/viser/view/probe-1"
    with pytest.raises(WebSocketException):
        asyncio.run(first_frame(ws_url))  # no token
    with pytest.raises(WebSocketException):
        asyncio.run(first_frame(ws_url + f"?token={TOKEN}", origin="http://evil.example"))
    frame = asyncio.run(first_frame(ws_url + f"?token={TOKEN}", origin=server.url))
    assert isinstance(frame, bytes) and len(frame) > 0  # viser's own first message


def test_an_odd_view_id_is_refused_before_viser(server):
    ws_url = server.url.replace("http://", "ws://") + "/viser/view/" + "x" * 200 + f"?token={TOKEN}"
    with pytest.raises(WebSocketException):
        asyncio.run(first_frame(ws_url, origin=server.url))
