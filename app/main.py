"""``uvicorn app.main:app`` (settings from FINTWIN_* environment variables); ``fintwin serve``
is the usual way in. By hand, give uvicorn the websocket limit ``fintwin serve`` sets
(``--ws-max-size 1024``: a client's frame is refused before it is read whole); tokens are kept
out of its access log either way (``app.logs``)."""

from app.server import create_app

app = create_app()
