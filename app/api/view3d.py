"""The 3D view through the app's own port, behind the same front door.

viser always listens on loopback only (``127.0.0.1``); nobody on the network reaches it
directly. The dashboard frames ``/viser/`` (viser's own client, the single page its package
ships) and that page's websocket, ``/viser/view/ID``, is passed through here to viser's
``/view/ID`` (``app.view3d`` reads the path to know whose replay to draw). Both pass
``app.api.security`` first: the websocket needs the token (``?token=``), a Host and an Origin
of this server's. The page itself is viser's public client code, so, like ``/static/``, it
needs no token; only the dashboard's own pages may frame it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from functools import cache
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi import Path as PathParam
from fastapi.responses import Response

router = APIRouter(include_in_schema=False)
log = logging.getLogger("fintwin.view3d")
MAX_FRAME = 50 * 1024 * 1024  # viser's own limit on one message
ViewId = Annotated[str, PathParam(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.:-]+$")]


@cache
def client_page() -> bytes:
    """viser's client: one HTML page with its scripts inlined (``viser/client/build``)."""
    import viser

    return (Path(viser.__file__).parent / "client" / "build" / "index.html").read_bytes()


@router.get("/viser/")
async def viser_page(request: Request) -> Response:
    if request.app.state.scene is None:
        raise HTTPException(404, detail={"msg": "no 3D view on this server (--no-viser)"})
    return Response(client_page(), media_type="text/html; charset=utf-8")


@router.websocket("/viser/view/{view_id}")
async def viser_socket(ws: WebSocket, view_id: ViewId) -> None:
    """Pass one viser client's websocket through to viser, frame for frame, both ways."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed
    from websockets.typing import Subprotocol

    scene = ws.app.state.scene
    if scene is None or scene.port is None:
        await ws.close(code=1011, reason="no 3D view on this server")
        return
    asked = [Subprotocol(p) for p in ws.scope.get("subprotocols", []) if p.startswith("viser-v")][:4]
    try:
        upstream = await connect(
            f"ws://127.0.0.1:{scene.port}/view/{view_id}",
            subprotocols=asked or None,
            max_size=MAX_FRAME,
            compression=None,
            open_timeout=5,
        )
    except (OSError, TimeoutError, ConnectionClosed) as exc:
        log.warning("3D view: viser did not answer: %r", exc)
        await ws.close(code=1011, reason="the 3D view is not answering")
        return
    await ws.accept(subprotocol=upstream.subprotocol)

    async def down() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await ws.send_bytes(message)
            else:
                await ws.send_text(message)

    async def up() -> None:
        while True:
            message = await ws.receive()
            if message["type"] == "websocket.disconnect":
                return
            if message.get("bytes") is not None:
                await upstream.send(message["bytes"])
            elif message.get("text") is not None:
                await upstream.send(message["text"])

    tasks = [asyncio.create_task(down()), asyncio.create_task(up())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            with contextlib.suppress(BaseException):
                await t
        await upstream.close()
        with contextlib.suppress(RuntimeError, OSError):
            await ws.close()
