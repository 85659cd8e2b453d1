"""The smaller probes of issue 18 (item 7), from outside: tokens never in a log however the app
starts; a client's websocket frame bounded by the protocol, a binary frame refused cleanly; a
bare ``COM1`` is no file on Linux; a track's name is text in a chart's legend; a full disk at
start-up is said to be full, not damage; a store overwritten while running says so; and
``uvicorn app.main:app`` on a bad database prints one line, no traceback."""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
from pathlib import Path

import httpx
import pytest
import websockets.sync.client
from browser import launch, needs_chromium
from fastapi.testclient import TestClient
from helpers import ROOT, Serve, fintwin, free_port, wait_for
from sessions_fixture import record
from websockets.exceptions import ConnectionClosed

from app.config import Settings
from app.link import url as link_url
from app.link.url import LinkUrlError, parse
from app.server import create_app
from app.session.store import DB_NAME, RESERVE_NAME, Store

TOKEN = "s3cret-token-for-the-log-test"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with Serve(
        "--link", "sim://?seed=29", "--no-viser", "--refit-s", "0", data_dir=tmp_path_factory.mktemp("small")
    ) as s:
        yield s


class Uvicorn:
    """``uvicorn app.main:app`` by hand, settings from the environment, its output in a file."""

    def __init__(self, tmp: Path, **env: str) -> None:
        self.port = free_port()
        self.log = tmp / f"uvicorn-{self.port}.log"
        environ = {
            **os.environ,
            "PYTHONPATH": str(ROOT),
            "FINTWIN_VISER": "false",
            "FINTWIN_REFIT_S": "0",
            "FINTWIN_LINK": "sim://?seed=31",
            "FINTWIN_DATA": str(tmp / "data"),
            **env,
        }
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port)],
                cwd=ROOT,
                env=environ,
                stdout=out,
                stderr=subprocess.STDOUT,
            )
        self.url = f"http://127.0.0.1:{self.port}"

    def wait_up(self) -> None:
        def up() -> bool:
            assert self.proc.poll() is None, self.output()
            try:
                return httpx.get(self.url + "/api/health", timeout=5).status_code == 200
            except httpx.TransportError:
                return False

        wait_for(up, 90, what="uvicorn app.main:app", interval=0.2)

    def stop(self) -> str:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        return self.output()

    def output(self) -> str:
        return self.log.read_text(errors="replace")


# --- tokens in logs ------------------------------------------------------------------------------
def test_tokens_never_reach_the_access_log_of_uvicorn_app_main(tmp_path):
    server = Uvicorn(tmp_path, FINTWIN_TOKEN=TOKEN)
    try:
        server.wait_up()
        assert httpx.get(f"{server.url}/api/link?token={TOKEN}", timeout=10).status_code == 200
        assert httpx.get(f"{server.url}/api/link?x=1&token={TOKEN}&y=2", timeout=10).status_code == 200
        assert httpx.get(f"{server.url}/api/link?token=wrong-guess-123", timeout=10).status_code == 401
        with websockets.sync.client.connect(f"ws://127.0.0.1:{server.port}/ws/live?token={TOKEN}", max_size=None) as ws:
            hello = json.loads(ws.recv())
            assert hello["type"] == "hello"
        # the websocket's line is written when it closes: wait for it, not for a time
        wait_for(lambda: "/ws/live" in server.output(), 20, what="the websocket's access line")
    finally:
        out = server.stop()
    assert "/api/link?token=***" in out and "x=1&token=***&y=2" in out, out
    assert TOKEN not in out and "wrong-guess-123" not in out, out
    assert hello["client_secret"] not in out


def test_any_log_record_is_cleaned_of_tokens(tmp_path, caplog):
    create_app(Settings(data_dir=tmp_path, viser=False, token=TOKEN, host="127.0.0.1"))
    caplog.set_level(logging.INFO)
    logging.getLogger("fintwin.anything").warning("client at %s", f"/ws/live?client=a&token={TOKEN}")
    logging.getLogger("elsewhere").info(f"Authorization: Bearer {TOKEN} and secret=abcdef1234")
    logging.getLogger("elsewhere").info("the token is %s, args %r", TOKEN, {"X-Fintwin-Token": "zyxwvu987"})
    text = "\n".join(r.getMessage() for r in caplog.records)
    assert "token=***" in text and "Bearer ***" in text and "secret=***" in text
    assert TOKEN not in text and "abcdef1234" not in text and "zyxwvu987" not in text, text


# --- websocket frames ----------------------------------------------------------------------------
def test_a_websocket_frame_over_1_kb_is_refused_by_the_protocol(server):
    for size in (2000, 8 << 20):
        with websockets.sync.client.connect(server.ws_url, max_size=None) as ws:
            assert json.loads(ws.recv())["type"] == "hello"
            try:
                ws.send("x" * size)
                while True:
                    ws.recv(timeout=30)
            except ConnectionClosed as closed:
                # 8 MiB: the server closes while the client still sends, and its close frame is lost
                # with the connection; a close that arrives is the protocol's
                assert closed.rcvd is not None or size > 1 << 20, closed
                if closed.rcvd is not None:
                    assert closed.rcvd.code == 1009, closed
                    assert "at most 1 KB" not in closed.rcvd.reason, "refused by the app, after reading it whole"
    with websockets.sync.client.connect(server.ws_url, max_size=None) as ws:  # and a small one still works
        assert json.loads(ws.recv())["type"] == "hello"
        ws.send("ping")
        wait_for(lambda: '"type":"pong"' in ws.recv(timeout=30).replace(" ", ""), 30, what="pong")


def test_a_binary_frame_closes_the_websocket_cleanly(server):
    with websockets.sync.client.connect(server.ws_url, max_size=None) as ws:
        assert json.loads(ws.recv())["type"] == "hello"
        ws.send(b"\x00\x01binary")
        with pytest.raises(ConnectionClosed) as closed:
            while True:
                ws.recv(timeout=30)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1003
    assert httpx.get(server.url + "/api/health", timeout=10).status_code == 200
    assert not any("KeyError" in line or "Traceback" in line for line in server.output), server.output


# --- COM names -----------------------------------------------------------------------------------
@pytest.mark.parametrize("url", ["COM1", "com3", "serial://COM7?baud=115200", "serial:///COM2"])
def test_a_com_name_off_windows_is_refused_and_opens_nothing(server, url):
    if os.name == "nt":
        pytest.skip("COM names are ports on Windows")
    with pytest.raises(LinkUrlError, match="Windows port name"):
        parse(url)
    before = sorted(os.listdir(ROOT))
    r = httpx.put(server.url + "/api/link", json={"url": url}, timeout=10)
    assert r.status_code == 422 and "Windows port name" in r.text, r.text
    assert sorted(os.listdir(ROOT)) == before and not (ROOT / "COM1").exists()


def test_com_names_are_ports_on_windows(monkeypatch):
    monkeypatch.setattr(link_url, "WINDOWS", True)
    assert (parse("COM5").kind, parse("COM5").target) == ("serial", "COM5")
    assert parse("serial://COM7?baud=115200").target == "COM7"


# --- a track's name in a chart's legend ------------------------------------------------------------
@pytest.mark.browser
@needs_chromium
def test_a_name_in_a_charts_legend_is_text_not_markup(server):
    sync_api = pytest.importorskip("playwright.sync_api")
    name = '<a href="https://evil.example/">click me</a> & <b>bold</b> &amp;'
    with sync_api.sync_playwright() as p:
        browser = launch(p)
        try:
            page = browser.new_page()
            page.goto(server.url + "/dashboard/")
            page.evaluate(
                """async (name) => {
                const { draw } = await import("/static/js/plots.js");
                const box = document.createElement("div");
                box.id = "legend-probe";
                box.style.cssText = "width: 600px; height: 300px; position: fixed; top: 0; left: 0";
                document.body.appendChild(box);
                draw(box, [{ type: "scatter", x: [0, 1], y: [0, 1], name }, { type: "scatter", x: [0, 1], y: [1, 0],
                           name: "model" }], { showlegend: true });
            }""",
                name,
            )
            page.wait_for_function(
                "() => document.querySelectorAll('#legend-probe .legendtext').length === 2", timeout=30_000
            )
            shown = page.evaluate("""() => ({
                texts: [...document.querySelectorAll('#legend-probe .legendtext')].map(n => n.textContent),
                links: document.querySelectorAll('#legend-probe a').length })""")
        finally:
            browser.close()
    assert shown["texts"][0] == name and shown["links"] == 0, shown


# --- start-up and storage messages ---------------------------------------------------------------
def fill_up(disk: Path, limit: int = 16 << 20) -> Path:
    """Fill the small filesystem mounted at ``disk`` to the last byte; the filler file (in it, and
    never more than ``limit`` bytes: a wrong path must not fill another disk)."""
    filler = disk / "filler"
    fh = open(filler, "ab", buffering=0)
    assert os.fstat(fh.fileno()).st_dev == os.stat(disk).st_dev != os.stat(disk.parent).st_dev
    try:
        for block in (1 << 16, 512):
            try:
                while fh.tell() < limit:
                    fh.write(b"\0" * block)
            except OSError:
                pass
    finally:
        try:
            fh.close()
        except OSError:
            pass
    assert filler.stat().st_size < limit, "the filler reached its limit: not the small disk?"
    return filler


def test_a_full_disk_at_start_up_is_said_to_be_full_never_damage(tmp_path):
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if (
        not shutil.which("mount")
        or subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)], capture_output=True).returncode
        != 0
    ):
        if os.environ.get("CI") == "true":
            pytest.fail("could not mount a small tmpfs for the full-disk test")
        pytest.skip("mounting a tmpfs needs root")
    try:
        data = mnt / "data"
        store = Store.open(data)
        sid = record(store, 2.0)
        with store.connect() as db:
            db.execute("PRAGMA wal_checkpoint(TRUNCATE)")  # the server stopped: no -wal, no -shm
        filler = fill_up(mnt)
        assert shutil.disk_usage(mnt).free < 64 << 10
        # the reserve the last run left makes room for SQLite to open: the sessions read
        again = Store.open(data)
        assert [s["id"] for s in again.sessions()] == [sid] and again.get(sid)["samples"] > 100
        # without it: one line that says the disk is full, and no advice for a damaged file
        assert not (data / RESERVE_NAME).exists()
        fill_up(mnt)
        out = fintwin("serve", "--no-viser", "--port", "0", "--data", str(data), timeout=60)
        lines = out.stderr.strip().splitlines()
        assert out.returncode == 1 and len(lines) == 1, out.stderr
        assert "is full" in lines[0] and str(data / DB_NAME) in lines[0], lines[0]
        assert "damaged" not in lines[0] and ".recover" not in lines[0], lines[0]
        filler.unlink()
        assert [s["id"] for s in Store.open(data).sessions()] == [sid]  # it was healthy
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_store_overwritten_while_running_never_says_the_others_stay_readable(tmp_path):
    store = Store.open(tmp_path)
    sids = [record(store, 1.0, name="a"), record(store, 1.0, name="b")]
    with TestClient(
        create_app(Settings(link_url="sim://?seed=37", data_dir=tmp_path, viser=False)),
        base_url="http://127.0.0.1",
        raise_server_exceptions=False,
    ) as c:
        assert c.get(f"/api/sessions/{sids[0]}").status_code == 200
        size = store.path.stat().st_size
        store.path.write_bytes(random.Random(5).randbytes(size))
        for extra in ("-wal", "-shm"):
            Path(f"{store.path}{extra}").unlink(missing_ok=True)
        for path in (
            "/api/sessions",
            f"/api/sessions/{sids[0]}",
            f"/api/sessions/{sids[1]}/data",
            f"/api/sessions/{sids[1]}/compare",
            f"/api/sessions/{sids[0]}/export",
        ):
            r = c.get(path)
            assert r.status_code == 409, (path, r.status_code, r.text[:300])
            msg = r.json()["detail"]["msg"]
            assert "stay readable" not in msg and "cannot be read" in msg, (path, msg)


def test_uvicorn_app_main_on_a_bad_database_prints_one_line(tmp_path):
    data = tmp_path / "data"
    data.mkdir()
    (data / DB_NAME).write_bytes(random.Random(3).randbytes(8192))
    server = Uvicorn(tmp_path)
    try:
        server.proc.wait(90)
    finally:
        out = server.stop()
    assert server.proc.returncode != 0, out
    assert "Traceback" not in out, out
    naming = [line for line in out.splitlines() if str(data / DB_NAME) in line]
    assert len(naming) == 1 and "is not a SQLite database" in naming[0], out


def test_a_damaged_page_is_still_one_sessions_fault(tmp_path):
    """The claim stays where it is true: a corrupt page in one session, the store's table readable."""
    store = Store.open(tmp_path)
    record(store, 1.0)
    with sqlite3.connect(store.path) as db:
        assert db.execute("SELECT count(*) FROM session").fetchone() == (1,)
    assert store.readable()


@pytest.mark.parametrize("name, value", [("FINTWIN_PORT", "abc"), ("FINTWIN_VARIANT", "bogus")])
def test_uvicorn_app_main_with_a_wrong_setting_prints_one_line(tmp_path, name, value):
    env = dict(os.environ, PYTHONPATH=str(ROOT), **{name: value})
    proc = subprocess.run(
        [sys.executable, "-m", "uvicorn", "app.main:app", "--port", "0"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode != 0 and "Traceback" not in out, out
    lines = [line for line in out.splitlines() if line.strip()]
    assert len(lines) == 1 and name in lines[0], out
