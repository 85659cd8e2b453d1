"""``uvicorn app.main:app`` (settings from FINTWIN_* environment variables); ``fintwin serve``
is the usual way in. By hand, give uvicorn the websocket limit ``fintwin serve`` sets
(``--ws-max-size 1024``: a client's frame is refused before it is read whole); tokens are kept
out of its access log either way (``app.logs``). A setting that is wrong is one line on
stderr, naming its variable, and the process ends (no traceback)."""

import sys

from pydantic import ValidationError

from app.config import Settings
from app.server import create_app

try:
    settings = Settings()
except ValidationError as exc:
    e = exc.errors()[0]
    name = f"FINTWIN_{str(e['loc'][0]).upper()}" if e.get("loc") else "a FINTWIN_ variable"
    print(f"fintwin cannot start: {name}: {e['msg'].removeprefix('Value error, ')}", file=sys.stderr, flush=True)
    raise SystemExit(2) from None

app = create_app(settings)
