"""Check a running fintwin container from outside, as a user of the README's docker command would.

    python .ci/container_check.py http://127.0.0.1:8000 change-me

``.ci/container`` runs this against the image it built and started (its entry point, the sim
robot, the README's token). It checks, over real sockets: the health route; that the API wants
the token; the dashboard page; the live websocket (HELLO, then samples); a gait PUT acked by the
robot, and that ack on the websocket; the 3D view's page at /viser/ and viser's own first frame
through the app's port. Every wait has a deadline that only a stuck server misses. Any failed
check: a line saying which, and exit status 1.

It needs httpx and websockets only (no fintwin, no pytest: it runs before, and apart from, the
test suite), so ``.ci/container`` gives it a small virtual environment of its own.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from collections.abc import Callable
from typing import Any

import httpx
import websockets

START_DEADLINE_S = 600  # a fresh container compiles the live prediction first (about 60 s here)


class CheckFailed(Exception):
    pass


def check(ok: bool, what: str) -> None:
    if not ok:
        raise CheckFailed(what)
    print(f"ok: {what}", flush=True)


def wait_for(probe: Callable[[], Any], what: str, deadline_s: float) -> Any:
    """Poll ``probe`` until it returns something true; a connection refused counts as not yet."""
    end = time.monotonic() + deadline_s
    last: object = None
    while time.monotonic() < end:
        try:
            got = probe()
            if got:
                return got
            last = got
        except httpx.TransportError as exc:
            last = exc
        time.sleep(0.5)
    raise CheckFailed(f"{what}: not within {deadline_s:.0f} s (last: {last!r})")


def frames(raw: str | bytes) -> list[dict[str, Any]]:
    d = json.loads(raw)
    return d if isinstance(d, list) else [d]


async def live_stream(ws_url: str, origin: str, api: httpx.Client) -> None:
    """HELLO first, then samples; a gait PUT while it listens is acked, and the ack is streamed."""
    async with websockets.connect(ws_url, origin=websockets.Origin(origin), max_size=None, open_timeout=30) as ws:
        first = frames(await asyncio.wait_for(ws.recv(), 30))
        check(first[0]["type"] == "hello", "the websocket's first message is the robot's HELLO")
        seen: list[dict[str, Any]] = []
        end = time.monotonic() + 30
        while sum(m["type"] == "sample" for m in seen) < 50 and time.monotonic() < end:
            seen += frames(await asyncio.wait_for(ws.recv(), 10))
        check(sum(m["type"] == "sample" for m in seen) >= 50, "the websocket streams samples")

        r = await asyncio.to_thread(api.put, "/api/gait", json={"freq_hz": 1.0, "gamma1_deg": 60})
        check(r.status_code == 200, f"PUT /api/gait answers 200 (got {r.status_code}: {r.text[:200]})")
        ack = r.json()
        check(
            ack["seq"] > 0 and ack["t_effective_s"] > 0 and ack["gait"]["freq_hz"] == 1.0,
            f"the gait is acked by the robot (seq {ack['seq']}, effective at {ack['t_effective_s']} s)",
        )
        end = time.monotonic() + 30
        while time.monotonic() < end:
            for m in frames(await asyncio.wait_for(ws.recv(), 10)):
                if m["type"] == "event" and m.get("kind") == "ack" and m.get("seq") == ack["seq"]:
                    check(m["command"] == "GAIT", "the ack is on the websocket")
                    return
        raise CheckFailed("the gait's ack never came on the websocket")


async def viser_first_frame(url: str, origin: str) -> bytes | str:
    async with websockets.connect(
        url, origin=websockets.Origin(origin), subprotocols=[websockets.Subprotocol("viser-v1.1.1")], open_timeout=30
    ) as ws:
        return await asyncio.wait_for(ws.recv(), 30)


def main(base_url: str, token: str) -> None:
    base_url = base_url.rstrip("/")
    ws_base = "ws" + base_url.removeprefix("http")
    plain = httpx.Client(base_url=base_url, timeout=30)
    api = httpx.Client(base_url=base_url, timeout=30, headers={"Authorization": f"Bearer {token}"})

    health = wait_for(
        lambda: plain.get("/api/health").status_code == 200 and plain.get("/api/health").json(),
        "GET /api/health answers",
        START_DEADLINE_S,
    )
    check(health["status"] == "ok", f"the server is up (fintwin {health['version']})")
    check(plain.get("/api/link").status_code == 401, "the API refuses a request without the token (401)")
    check(api.get("/api/link").status_code == 200, "the API answers with the token")
    wait_for(lambda: api.get("/api/link").json()["state"] == "up", "the sim robot's link comes up", START_DEADLINE_S)
    print("ok: the sim robot's link is up", flush=True)

    page = plain.get("/dashboard/")
    check(page.status_code == 200 and "text/html" in page.headers["content-type"], "the dashboard page is served")
    fields = api.get("/api/gait/fields")
    check(fields.status_code == 200 and len(fields.json()["fields"]) > 0, "the API serves the gait's fields")

    asyncio.run(live_stream(f"{ws_base}/ws/live?client=container-check&token={token}", base_url, api))

    view = plain.get("/viser/")
    check(view.status_code == 200 and '<div id="root">' in view.text, "the 3D view's page is served at /viser/")
    frame = asyncio.run(viser_first_frame(f"{ws_base}/viser/view/container-check?token={token}", base_url))
    check(isinstance(frame, bytes) and len(frame) > 0, "viser's scene answers through the app's port")
    check(api.post("/api/stop").status_code == 200, "STOP is acked")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    try:
        main(sys.argv[1], sys.argv[2])
    except (
        CheckFailed,
        httpx.HTTPError,
        websockets.WebSocketException,
        OSError,
        TimeoutError,
        KeyError,
        ValueError,
    ) as exc:
        print(f"FAILED: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        sys.exit(1)
    print("the container passed every check", flush=True)
