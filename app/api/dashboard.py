"""The dashboard page and its assets: static/ from this package, plotly.js from the plotly
package (``plotly.offline.get_plotlyjs()``): no CDN, no copy of third-party code in the repo."""

from __future__ import annotations

import asyncio
import functools
import hashlib
from importlib import resources
from pathlib import Path

from fastapi import APIRouter, Request
from fastapi.responses import FileResponse, RedirectResponse, Response

router = APIRouter(include_in_schema=False)


def static_dir() -> Path:
    """The dashboard's files: the ``static`` package (installed) or the checkout's static/."""
    here = Path(__file__).resolve().parents[2] / "static"
    if (here / "index.html").is_file():
        return here
    return Path(str(resources.files("static")))


@functools.cache
def plotly_js() -> tuple[bytes, str]:
    from plotly.offline import get_plotlyjs

    body = get_plotlyjs().encode("utf-8")
    return body, hashlib.sha256(body).hexdigest()[:16]


@router.get("/")
async def index() -> RedirectResponse:
    return RedirectResponse("/dashboard/")


@router.get("/dashboard/")
async def dashboard() -> FileResponse:
    return FileResponse(static_dir() / "index.html", headers={"Cache-Control": "no-cache"})


@router.get("/vendor/plotly.min.js")
async def plotly(request: Request) -> Response:
    body, etag = await asyncio.to_thread(plotly_js)  # read from the plotly wheel once, off the loop
    if request.headers.get("if-none-match") == etag:
        return Response(status_code=304)
    return Response(
        body, media_type="application/javascript", headers={"ETag": etag, "Cache-Control": "public, max-age=86400"}
    )
