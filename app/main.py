"""``uvicorn app.main:app`` (settings from FINTWIN_* environment variables); ``fintwin serve``
is the usual way in."""

from app.server import create_app

app = create_app()
