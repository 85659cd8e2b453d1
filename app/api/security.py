"""The server's front door: one ASGI middleware for every HTTP request and websocket.

In order, before the app sees a request:

1. **Peer.** Without a token the server is this machine's only (the settings refuse a
   token-less bind beyond loopback, and this refuses any non-loopback peer, however uvicorn
   was started): 403.
2. **Host.** The Host header names this server (the bound address, localhost, an address of
   the machine when bound to all, or a name given with ``--allow-host``): else 400, which
   defeats DNS rebinding.
3. **Origin.** A state-changing request (anything but GET, HEAD, OPTIONS) or a websocket
   that carries an Origin must come from this server's own origin (or an allowed one): else
   403, so another web page in the user's browser cannot command the robot.
4. **Token.** With a token configured, every ``/api`` route but ``/api/health`` and every
   websocket carries it, in the same places on both: ``Authorization: Bearer T``,
   ``X-Fintwin-Token: T`` or ``?token=T``: else 401.
5. **Size.** A body over its limit (JSON, or an uploaded file) is refused with 413, from its
   Content-Length or as it streams in, before the app reads it whole.

Between 3 and 4, **canonical paths**: a path with an empty, ``.`` or ``..`` segment, a
backslash, an encoded slash (``%2f``, ``%5c``) or NUL, or a file's path with a trailing slash,
is 404: every page has one address (``/static/index.html/`` once served the dashboard bare).

Every answer, whatever its path or status, carries ``nosniff``, no-referrer,
``X-Frame-Options: DENY`` and a Content-Security-Policy with ``frame-ancestors 'none'``: no
page of this server may be framed by another (clickjacking the STOP or gait buttons). Every
HTML answer but the API's own docs carries the dashboard's whole policy (scripts from this
server only, no inline script).
"""

from __future__ import annotations

import hmac
import ipaddress
import json
import re
import urllib.parse
from collections.abc import Awaitable, Callable
from typing import Any

from app.config import Settings, is_loopback

Scope = dict[str, Any]
Receive = Callable[[], Awaitable[dict[str, Any]]]
Send = Callable[[dict[str, Any]], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
PUBLIC_PREFIXES = ("/dashboard/", "/static/", "/vendor/", "/docs", "/redoc", "/openapi.json")
PUBLIC_PATHS = frozenset({"/", "/api/health", "/favicon.ico", "/viser/"})  # /viser/: viser's client page
UPLOAD_PATHS_SUFFIX = ("/tracks",)
FILE_PREFIXES = ("/static/", "/vendor/")  # files: never a trailing slash
DOCS_PREFIXES = ("/docs", "/redoc")  # FastAPI's pages: their own scripts (a CDN, inline)
NOT_FRAMED = "frame-ancestors 'none'"
# Paths the dashboard itself frames (a 3D view proxied on this port would be one): framed by
# this server's own pages only (frame-ancestors 'self', X-Frame-Options: SAMEORIGIN).
SELF_FRAMED_PREFIXES: tuple[str, ...] = ("/viser/",)


UNRESERVED_ESCAPE = re.compile(rb"%(?:[46][1-9a-f]|[57][0-9a]|3[0-9]|2[de]|5f|7e)")  # %41 for A, %2e for .


def canonical(path: str, raw_path: bytes | None) -> bool:
    """One address per page: no empty, ``.`` or ``..`` segment, no backslash or NUL, no encoded
    slash, no escaped letter, digit or ``-._~`` (``index%2ehtml``), and no trailing slash after
    a file's name."""
    if not path.startswith("/") or "\\" in path or "\x00" in path:
        return False
    raw = (raw_path or b"").lower()
    if b"%2f" in raw or b"%5c" in raw or b"%00" in raw or UNRESERVED_ESCAPE.search(raw):
        return False
    segments = path[1:].split("/")
    inner = segments[:-1] if not path.startswith(FILE_PREFIXES) else segments
    if any(seg in ("", ".", "..") for seg in inner) or segments[-1] in (".", ".."):
        return False
    return True


def host_name(host_header: str) -> str | None:
    """The name in a Host header (``name:port``, ``[v6]:port``), lower case; None if malformed."""
    text = host_header.strip().lower()
    if not text or any(c in text for c in "/@\\ "):
        return None
    parts = urllib.parse.urlsplit("//" + text)
    try:
        _ = parts.port  # a port that is not a number: malformed
    except ValueError:
        return None
    return parts.hostname


def _is_ip(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
        return True
    except ValueError:
        return False


class Security:
    def __init__(self, app: ASGIApp, settings: Settings, frame_origin: Callable[[str], str | None]) -> None:
        self.app = app
        self.settings = settings
        self.frame_origin = frame_origin  # the 3D view's origin for a host name (for the CSP)
        bound = settings.host.strip().lower().strip("[]")
        self.names = {"localhost", "127.0.0.1", "::1"} | {h.lower() for h in settings.allowed_hosts}
        if not settings.wildcard:
            self.names.add(bound)
        self.token = settings.token.encode() if settings.token else None

    # --- the rules ------------------------------------------------------------------------------
    def host_ok(self, name: str | None) -> bool:
        if name is None:
            return False
        name = name.strip("[]")
        return name in self.names or (self.settings.wildcard and _is_ip(name))

    def origin_ok(self, origin: str, host_header: str) -> bool:
        parts = urllib.parse.urlsplit(origin.strip())
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False  # "null", file://, chrome-extension://
        if parts.netloc.lower() == host_header.strip().lower():
            return True  # same origin
        return parts.hostname is not None and parts.hostname in {h.lower() for h in self.settings.allowed_hosts}

    def token_ok(self, headers: dict[str, str], query: dict[str, list[str]]) -> bool:
        if self.token is None:
            return True
        auth = headers.get("authorization", "")
        bearer = auth[7:].strip() if auth.lower().startswith("bearer ") else ""
        given = bearer or headers.get("x-fintwin-token") or next(iter(query.get("token", [])), "")
        return bool(given) and hmac.compare_digest(given.encode("utf-8", "replace"), self.token)

    @staticmethod
    def needs_token(path: str) -> bool:
        return path not in PUBLIC_PATHS and not path.startswith(PUBLIC_PREFIXES)

    def body_limit(self, path: str, headers: dict[str, str]) -> int:
        if headers.get("content-type", "").startswith("multipart/") or path.endswith(UPLOAD_PATHS_SUFFIX):
            return self.settings.max_upload_bytes
        return self.settings.max_body_bytes

    def check(self, scope: Scope, headers: dict[str, str]) -> tuple[int, str] | None:
        """(status, reason) to refuse with, or None to let the request in."""
        client = scope.get("client")
        peer = client[0] if client else ""
        if self.token is None and _is_ip(peer.strip("[]")) and not is_loopback(peer):
            return 403, (
                "this server answers this machine only: start it with --host ADDRESS --token SECRET "
                "to serve other machines"
            )
        host = headers.get("host", "")
        if not self.host_ok(host_name(host)):
            return 400, (
                f"Host {host[:80]!r} is not this server's name: use its address, or start it with --allow-host NAME"
            )
        method = scope.get("method", "GET")
        origin = headers.get("origin")
        if (
            origin is not None
            and (scope["type"] == "websocket" or method not in SAFE_METHODS)
            and not self.origin_ok(origin, host)
        ):
            return 403, f"requests from the web page {origin[:80]!r} may not change this server"
        path = scope.get("path", "")
        if path != "/" and not canonical(path, scope.get("raw_path")):
            return 404, "not found: this is not the canonical address of a page"
        if self.needs_token(path):
            query = urllib.parse.parse_qs(scope.get("query_string", b"").decode("latin-1"))
            if not self.token_ok(headers, query):
                return 401, "a token is required: send Authorization: Bearer <token>, X-Fintwin-Token or ?token="
        if scope["type"] == "http":
            length = headers.get("content-length")
            limit = self.body_limit(path, headers)
            if length is not None:
                if not length.isdigit():
                    return 400, "Content-Length is not a number"
                if int(length) > limit:
                    return 413, f"the request body is over {limit} bytes"
        return None

    # --- ASGI -----------------------------------------------------------------------------------
    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        refused = self.check(scope, headers)
        if refused is not None:
            status, reason = refused
            if scope["type"] == "websocket":
                await send({"type": "websocket.close", "code": 1008, "reason": reason[:120]})
            else:
                await _answer(send, status, reason)
            return
        if scope["type"] == "websocket":
            await self.app(scope, receive, send)
            return
        await self._http(scope, receive, send, self.body_limit(scope.get("path", ""), headers))

    async def _http(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        """Count the body as it streams in: past ``limit`` answer 413 at once and tell the app the
        client left (it stops reading, and whatever it answers is dropped)."""
        received = 0
        started = refused = False

        async def counted() -> dict[str, Any]:
            nonlocal received, refused, started
            if refused:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    refused = True
                    if not started:
                        started = True
                        await _answer(send, 413, f"the request body is over {limit} bytes")
                    return {"type": "http.disconnect"}
            return message

        async def headed(message: dict[str, Any]) -> None:
            nonlocal started
            if refused:
                return
            if message["type"] == "http.response.start":
                started = True
                message = {**message, "headers": self._headers(scope, message.get("headers", []))}
            await send(message)

        try:
            await self.app(scope, counted, headed)
        except Exception:
            if not refused:
                raise

    def _headers(self, scope: Scope, headers: list[tuple[bytes, bytes]]) -> list[tuple[bytes, bytes]]:
        """Ours on every answer, replacing the app's: never framed, whatever the path or status;
        the whole policy on every HTML page (found by its content type, not its path)."""
        html = any(k.lower() == b"content-type" and v.lower().startswith(b"text/html") for k, v in headers)
        out = [h for h in headers if h[0].lower() not in OURS]
        path = scope.get("path", "")
        if SELF_FRAMED_PREFIXES and path.startswith(SELF_FRAMED_PREFIXES):
            return out + [
                *FIXED[:2],
                (b"x-frame-options", b"SAMEORIGIN"),
                (b"content-security-policy", b"frame-ancestors 'self'"),
            ]
        policy = (
            self.csp(scope) if (html or path == "/dashboard/") and not path.startswith(DOCS_PREFIXES) else NOT_FRAMED
        )
        return out + [*FIXED, (b"content-security-policy", policy.encode("latin-1"))]

    def csp(self, scope: Scope) -> str:
        """The dashboard's policy: scripts from this server only, no inline script, the 3D
        view's origin as the only frame, never framed itself."""
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        name = host_name(host) or "localhost"
        frame = self.frame_origin(name)
        ws = f"ws://{host} wss://{host}" if host else ""
        return "; ".join(
            [
                "default-src 'self'",
                "script-src 'self'",
                "style-src 'self' 'unsafe-inline'",
                "img-src 'self' data: blob:",
                "font-src 'self' data:",
                f"connect-src 'self' {ws}".strip(),
                f"frame-src {frame}" if frame else "frame-src 'none'",
                NOT_FRAMED,
                "base-uri 'none'",
                "form-action 'self'",
                "object-src 'none'",
            ]
        )


FIXED = [(b"x-content-type-options", b"nosniff"), (b"referrer-policy", b"no-referrer"), (b"x-frame-options", b"DENY")]
OURS = frozenset({b"x-content-type-options", b"referrer-policy", b"x-frame-options", b"content-security-policy"})


async def _answer(send: Send, status: int, reason: str) -> None:
    body = json.dumps({"detail": {"msg": reason}}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *FIXED,
                (b"content-security-policy", NOT_FRAMED.encode()),
            ]
            + ([(b"www-authenticate", b"Bearer")] if status == 401 else []),
        }
    )
    await send({"type": "http.response.body", "body": body})
