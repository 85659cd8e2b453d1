"""``/ws/live``: the live stream, one JSON message per frame, or a JSON array of messages when
the server catches up with a backlog. ``app.stream`` defines every message; docs/api.md shows them.

Every connection is a view (``app.views``): its own hub subscription, its own sender, its own
id (the first message, ``hello``, gives it) and, when it asks, its own replay. A client that
stops reading only fills (and drops from) its own queue. A client that reconnects with
``?resume=ID&secret=SECRET`` (its hello's) within ``app.views.GRACE_S`` is the same viewer again:
its id, its control and its replay were kept meanwhile (a replay's state is sent again after the
hello). A page that closes says ``bye`` first: its viewer is closed at once (control released),
without a grace period. The server's protocol pings (uvicorn's, every 20 s) close a socket whose
client is gone.
Each message is encoded once for every client; a ``status`` gets that client's own counters
appended to the shared encoding.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app import __version__, stream

router = APIRouter()
log = logging.getLogger("fintwin.live")
BATCH = 64  # messages per frame at most
MAX_CLIENT_FRAME = 1024


@router.websocket("/ws/live")
async def live(ws: WebSocket) -> None:
    """Security (token, Origin, Host) is checked before this runs (``app.api.security``)."""
    await ws.accept()
    app = ws.app
    twin, views = app.state.twin, app.state.views
    q = ws.query_params
    resume = (q.get("resume") or "", q.get("secret") or "") if q.get("resume") else None
    view, resumed = views.open(q.get("client") or "", resume)
    connection = view.connection
    kicked = asyncio.Event()
    said_bye = asyncio.Event()
    view.kick = kicked.set
    sub = view.sub
    scene = app.state.scene
    hello = stream.Hello(
        client_id=view.id,
        client_secret=view.secret,
        version=__version__,
        stream_version=stream.STREAM_VERSION,
        viser_port=None if scene is None else scene.port,
        model=twin.model_info(),
        status=twin.status(),
    )
    await ws.send_text(hello.to_json())
    if resumed and view.player is not None and view.player.active:
        view.deliver(view.player.state(gap=True))  # where its replay is now
    twin.publish_status()

    async def sender() -> None:
        while True:
            batch = await sub.get_batch(BATCH)
            texts = []
            for msg in batch:
                if msg.type == "status":
                    texts.append(stream.status_for_client(msg.text, sub.drops, sub.event_drops, view.id))
                elif view.wants(msg):
                    texts.append(msg.text)
            if texts:
                await ws.send_text(texts[0] if len(texts) == 1 else "[" + ",".join(texts) + "]")

    async def receiver() -> None:
        pong = stream.Pong().to_json()
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            text = message.get("text")
            if text is None:  # a binary frame: not KeyError('text') in the log
                await ws.close(code=1003, reason="frames from clients are text")
                return
            if text == "ping":
                await ws.send_text(pong)
            elif text == "bye":  # the page is closing: no grace period to wait out
                said_bye.set()
                return
            elif len(text) > MAX_CLIENT_FRAME:
                await ws.close(code=1009, reason="frames from clients are at most 1 KB")
                return

    tasks = [asyncio.create_task(sender()), asyncio.create_task(receiver()), asyncio.create_task(kicked.wait())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        # Synchronous clean-up first: the server may be cancelling this handler right now.
        for t in tasks:
            t.cancel()
            t.add_done_callback(_quiet)
        # the viewer is away (its id, control and replay kept for its return), unless a newer
        # websocket of the same client serves it already
        if (
            views.leave(view, connection, gone=lambda: twin.release_control(view.id, "disconnected"))
            and said_bye.is_set()
        ):
            views.expire_now(view)
        if kicked.is_set():
            with contextlib.suppress(RuntimeError, OSError):
                await ws.close(code=4001, reason="this viewer was resumed by another connection")
        twin.publish_status()


def _quiet(task: asyncio.Task[Any]) -> None:
    """Collect a finished sender's or receiver's outcome (a disconnect is the normal end)."""
    if not task.cancelled():
        exc = task.exception()
        if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError | OSError):
            log.warning("websocket task failed: %r", exc)
