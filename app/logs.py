"""Tokens never reach a log, however the server was started.

The dashboard's websocket carries its token in the URL (``/ws/live?token=T``: a browser cannot
set headers on a websocket), and ``uvicorn app.main:app`` logs every request's path with its
query. :func:`redact_tokens` (called by ``create_app``) makes every log record of the process,
from any logger, with any handler, say ``token=***`` instead: it wraps the record factory, so a
record is cleaned when it is made, before any filter, handler or formatter sees it. The
server's own token, when one is set, is hidden wherever it appears; so is a ``Bearer`` value.
"""

from __future__ import annotations

import logging
import re
from typing import Any

PATTERNS = [
    re.compile(r"((?:^|[?&;#\s/\"'])(?:token|client_secret|secret)=)[^&#\s\"']+", re.IGNORECASE),
    re.compile(r"(\bbearer\s+)[^\s\"',]+", re.IGNORECASE),
    re.compile(r"((?:x-fintwin-token|x-fintwin-secret)[\"']?\s*[:=,]\s*[\"']?)[^\s\"',)]+", re.IGNORECASE),
]
HIDDEN = "***"
MIN_SECRET = 6  # a shorter token is not searched for as text (it would hide words)
_secrets: set[str] = set()
_installed = False


def redact(text: str) -> str:
    for pattern in PATTERNS:
        text = pattern.sub(lambda m: m.group(1) + HIDDEN, text)
    for secret in _secrets:
        text = text.replace(secret, HIDDEN)
    return text


def _clean(value: Any) -> Any:
    if isinstance(value, str):
        return redact(value)
    if value is None or isinstance(value, int | float | bool):
        return value
    text = str(value)  # an URL object, a scope, an exception: cleaned only if it tells
    cleaned = redact(text)
    return value if cleaned == text else cleaned


def clean_record(record: logging.LogRecord) -> logging.LogRecord:
    if isinstance(record.msg, str):
        record.msg = redact(record.msg)
    if isinstance(record.args, tuple):
        record.args = tuple(_clean(a) for a in record.args)
    elif isinstance(record.args, dict):
        record.args = {k: _clean(v) for k, v in record.args.items()}
    return record


def redact_tokens(token: str | None = None) -> None:
    """Clean every log record made from now on; hide ``token`` itself too. Idempotent."""
    global _installed
    if token and len(token) >= MIN_SECRET:
        _secrets.add(token)
    if _installed:
        return
    _installed = True
    previous = logging.getLogRecordFactory()

    def factory(*args: Any, **kw: Any) -> logging.LogRecord:
        return clean_record(previous(*args, **kw))

    logging.setLogRecordFactory(factory)
