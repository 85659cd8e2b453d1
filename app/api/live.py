"""``/ws/live``: the live (or replayed) stream, one JSON message per frame, or a JSON array of
messages when the server catches up with a backlog. docs/api.md shows each type.

Every connection has its own hub subscription and its own sender: a client that stops
reading only fills (and drops from) its own queue. ``status`` messages carry that client's
own drop count.
"""

from __future__ import annotations

import asyncio
import json
import logging
import secrets

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from app import __version__
from app.api.deps import websocket_token_ok

router = APIRouter()
log = logging.getLogger("fintwin.live")
QUEUE = 2000          # messages waiting per client (20 s of samples at 100 Hz)
BATCH = 64            # messages per frame at most


@router.websocket("/ws/live")
async def live(ws: WebSocket) -> None:
    if not websocket_token_ok(ws):
        await ws.close(code=1008, reason="a token is required: ?token=...")
        return
    await ws.accept()
    app = ws.app
    twin, hub = app.state.twin, app.state.hub
    client = (ws.query_params.get("client") or "")[:64] or "anon-" + secrets.token_hex(4)
    sub = hub.subscribe(f"ws:{client}", maxsize=QUEUE)
    scene = getattr(app.state, "scene", None)
    await ws.send_text(json.dumps({
        "type": "hello", "client_id": client, "version": __version__,
        "viser_port": None if scene is None else scene.port,
        "model": twin.model_info(), "status": twin.status()}))
    twin.publish_status()

    async def sender() -> None:
        while True:
            batch = await sub.get_batch(BATCH)
            texts = []
            for msg in batch:
                if msg.type == "status":
                    texts.append(json.dumps({**msg.data, "drops": sub.drops, "event_drops": sub.event_drops,
                                             "client_id": client}))
                elif twin.mode == "replay" and msg.data.get("source") == "live" and msg.type in ("sample", "fins"):
                    continue          # while a session plays back, the live stream waits
                else:
                    texts.append(msg.text)
            if not texts:
                continue
            await ws.send_text(texts[0] if len(texts) == 1 else "[" + ",".join(texts) + "]")

    async def receiver() -> None:
        while True:
            text = await ws.receive_text()
            if text == "ping":
                await ws.send_text('{"type":"pong"}')

    tasks = [asyncio.create_task(sender()), asyncio.create_task(receiver())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        # Synchronous clean-up first: the server may be cancelling this handler right now.
        sub.close()
        if twin.control.release(client):
            twin.event("control", holder=None, detail=f"{client} disconnected")
        twin.publish_status()
        for t in tasks:
            t.cancel()
            t.add_done_callback(_quiet)


def _quiet(task: asyncio.Task) -> None:
    """Collect a finished sender's or receiver's outcome (a disconnect is the normal end)."""
    if not task.cancelled():
        exc = task.exception()
        if exc is not None and not isinstance(exc, WebSocketDisconnect | RuntimeError | OSError):
            log.warning("websocket task failed: %r", exc)
