"""No page of the server can be framed by another (issue 18, item 3: ``/static/index.html/``
once served the working dashboard without its CSP, and a page on another origin framed it
invisibly and took its STOP button's clicks).

From outside, on a real server: every answer -- each HTML page, the files, the API, its errors,
the front door's own refusals -- carries ``X-Frame-Options: DENY`` and ``frame-ancestors
'none'``; the pages' odd addresses (a trailing slash, an encoded slash, double slashes, dot
segments) are 404, never the page; and in Chromium a page on another origin that frames each
of them finds every frame blank, while a frame of its own loads (so the test can fail).
"""

from __future__ import annotations

import http.server
import json
import socket
import threading
import urllib.parse

import pytest
from browser import launch, needs_chromium

from app.testing import Serve

HTML = ["/dashboard/", "/static/index.html", "/docs", "/redoc", "/docs/oauth2-redirect"]
DASHBOARD = ["/dashboard/", "/static/index.html"]
OTHER = [
    "/",
    "/dashboard",
    "/api/health",
    "/api/model",
    "/api/profiles",
    "/openapi.json",
    "/static/js/main.js",
    "/static/style.css",
    "/static/fish.svg",
    "/vendor/plotly.min.js",
    "/nope",
    "/static/nope.html",
    "/api/sessions/99999",
    "/api/sessions/abc",
    "/ws/live",
]
ODD = [
    "/static/index.html/",
    "/static/index.html%2f",
    "/static/index.html%2F",
    "/static%2findex.html",
    "/static//index.html",
    "//static/index.html",
    "/static/./index.html",
    "/static/js/../index.html",
    "/static/js/..%2findex.html",
    "/static/js/%2e%2e/index.html",
    "/static/index.html/.",
    "/static/index.html%00",
    "/static/index.html%5c",
    "/static/index.html//",
    "/static/",
    "/static",
    "/dashboard//",
    "//dashboard/",
    "/dashboard/./",
    "/dashboard/index.html",
    "/dashboard/%2e/",
    "/vendor/plotly.min.js/",
    "/api//health",
    "/static/index%2ehtml",
    "/static/index%2Ehtml",
    "/%64ashboard/",
    "/static/%69ndex.html",
    "/dashboard%2f",
]
MARK = b'id="viser"'  # in the dashboard's page, in nothing else


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Serve(
        "--link", "sim://?seed=23", "--no-viser", "--refit-s", "0", data_dir=tmp_path_factory.mktemp("framing")
    ) as s:
        yield s


def fetch(
    port: int, target: str, method: str = "GET", host: str | None = None, extra: str = ""
) -> tuple[int, dict[str, str], bytes]:
    """One request with the target exactly as written (no client normalises it): status, headers, body."""
    with socket.create_connection(("127.0.0.1", port), timeout=30) as sock:
        sock.sendall(
            f"{method} {target} HTTP/1.1\r\nHost: {host or f'127.0.0.1:{port}'}\r\n{extra}"
            "Connection: close\r\n\r\n".encode("latin-1")
        )
        data = b""
        while chunk := sock.recv(1 << 16):
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        name, _, value = line.partition(":")
        headers[name.strip().lower()] = headers.get(name.strip().lower(), "") + value.strip()
    return int(lines[0].split()[1]), headers, body


def assert_not_frameable(headers: dict[str, str], what: str) -> None:
    assert headers.get("x-frame-options") == "DENY", (what, headers)
    assert "frame-ancestors 'none'" in headers.get("content-security-policy", ""), (what, headers)


@pytest.mark.parametrize("path", HTML + OTHER)
def test_every_answer_forbids_framing(server, path):
    status, headers, body = fetch(server.port, path)
    assert status < 500, (path, status)
    assert_not_frameable(headers, path)
    if headers.get("content-type", "").startswith("text/html"):
        assert path in HTML, f"{path} answers HTML: add it to HTML"
    if path in DASHBOARD:
        assert status == 200 and MARK in body
        csp = headers["content-security-policy"]
        assert "script-src 'self'" in csp and "object-src 'none'" in csp


@pytest.mark.parametrize("path", ODD)
def test_an_odd_address_of_a_page_is_404_never_the_page(server, path):
    status, headers, body = fetch(server.port, path)
    assert MARK not in body, (path, status)
    if status in (301, 302, 307, 308):  # to the canonical page, or to something that is not a page
        to = urllib.parse.urlsplit(headers["location"]).path
        assert to in DASHBOARD or fetch(server.port, to)[0] == 404, (path, headers)
    else:
        assert status in (404, 405), (path, status, body[:200])
    assert_not_frameable(headers, path)
    status, headers, body = fetch(server.port, path, method="HEAD")
    assert MARK not in body and status != 200, (path, status)


def test_the_front_doors_own_refusals_forbid_framing_too(server):
    status, headers, _ = fetch(server.port, "/dashboard/", host="attacker.example")
    assert status == 400
    assert_not_frameable(headers, "a foreign Host")
    status, headers, _ = fetch(
        server.port, "/api/stop", method="POST", extra="Origin: http://evil.example\r\nContent-Length: 0\r\n"
    )
    assert status == 403
    assert_not_frameable(headers, "a foreign Origin")
    status, headers, _ = fetch(
        server.port,
        "/api/sessions",
        method="POST",
        extra="Content-Type: application/json\r\nContent-Length: 99999999\r\n",
    )
    assert status == 413
    assert_not_frameable(headers, "a body over the limit")


# --- in a real browser ---------------------------------------------------------------------------
class Attacker(http.server.BaseHTTPRequestHandler):
    """A page on another origin (another port of 127.0.0.1) that frames each target, and a page
    of its own it frames as well."""

    targets: list[str] = []

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        if self.path == "/own":
            body = b'<!doctype html><p id="own">a frame of my own</p>'
        else:
            frames = "".join(
                f'<iframe name="f{i}" src="{t}" width="400" height="300"></iframe>' for i, t in enumerate(self.targets)
            )
            body = f'<!doctype html><title>a prize!</title><iframe name="own" src="/own"></iframe>{frames}'.encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args: object) -> None:
        pass


def viewers(server) -> list[str]:
    return sorted(s["name"] for s in json.loads(fetch(server.port, "/api/clients")[2])["subscribers"])


@pytest.mark.browser
@needs_chromium
def test_a_page_on_another_origin_that_frames_any_page_finds_it_blank(server):
    sync_api = pytest.importorskip("playwright.sync_api")
    targets = [
        server.url + p
        for p in [*HTML, "/", "/static/index.html/", "/static/index.html%2f", "/static//index.html", "/dashboard//"]
    ]
    Attacker.targets = targets
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Attacker)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    before = viewers(server)
    try:
        with sync_api.sync_playwright() as p:
            browser = launch(p)
            try:
                page = browser.new_page()
                page.goto(f"http://127.0.0.1:{evil.server_address[1]}/", wait_until="load")  # and every frame's
                own = page.frame(name="own")
                assert own is not None and own.evaluate("() => !!document.getElementById('own')"), (
                    "the attacker's own frame did not load: the test cannot tell"
                )
                for i, target in enumerate(targets):
                    frame = page.frame(name=f"f{i}")
                    assert frame is not None, target
                    shown = frame.evaluate("""() => ({ url: location.href, title: document.title,
                        dashboard: !!document.getElementById('viser') || !!document.getElementById('stop')
                                   || 'fintwinStats' in window,
                        text: (document.body && document.body.innerText || '').slice(0, 200) })""")
                    assert not shown["dashboard"], (target, shown)
                    assert not shown["url"].startswith(server.url), (target, shown)  # never navigated there
            finally:
                browser.close()
    finally:
        evil.shutdown()
        evil.server_close()
    assert viewers(server) == before  # no framed dashboard connected its stream
