"""Storage faults are loud once and lose nothing else: a full disk while recording (a real
small tmpfs), databases that are not fintwin's, newer, truncated or garbage at start-up, and a
corrupt page in one session."""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import sqlite3
import subprocess

import pytest
from fastapi.testclient import TestClient
from helpers import fintwin, wait_for
from sessions_fixture import record

from app.config import Settings
from app.server import create_app
from app.session.schema import APPLICATION_ID, VERSION
from app.session.store import DB_NAME, Store


@pytest.fixture
def small_disk(tmp_path):
    """A 6 MB tmpfs of our own (mounting needs root: CI runs as root; elsewhere skipped)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    ok = (
        shutil.which("mount")
        and subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)], capture_output=True).returncode
        == 0
    )
    if not ok:
        if os.environ.get("CI") == "true":
            pytest.fail("could not mount a small tmpfs for the full-disk test")
        pytest.skip("mounting a tmpfs needs root")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def fill(path, leave_bytes):
    """Fill the filesystem of ``path`` until ``leave_bytes`` are free; the filler file."""
    filler = path / "filler"
    with open(filler, "wb") as fh:
        while shutil.disk_usage(path).free > leave_bytes + (1 << 16):
            fh.write(b"\0" * (1 << 16))
            fh.flush()
    return filler


def test_a_full_disk_stops_the_recording_once_and_keeps_what_was_written(small_disk, caplog):
    settings = Settings(link_url="sim://?seed=95&noise=0&truth=model", data_dir=small_disk, viser=False)
    caplog.set_level(logging.WARNING)
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as c:
        wait_for(lambda: c.get("/api/link").json()["state"] == "up", what="the link")
        assert c.put("/api/gait", json={"freq_hz": 1.0}).status_code == 200
        filler = fill(small_disk, 400_000)
        sid = c.post("/api/sessions", json={"name": "until the disk fills"}).json()["id"]
        with c.websocket_connect("ws://127.0.0.1/ws/live") as ws:
            ws.receive_json()
            wait_for(lambda: c.get(f"/api/sessions/{sid}").json()["cut_reason"], 120.0, what="the cut")
            info = c.get(f"/api/sessions/{sid}").json()
            # the live stream went on
            seen = set()
            while "sample" not in seen:
                frame = ws.receive_json()
                seen |= {m["type"] for m in (frame if isinstance(frame, list) else [frame])}
        assert info["state"] == "done" and info["cut_reason"].startswith(
            f"disk full: recording of session {sid} stopped at t = "
        )
        assert info["samples"] > 50 and info["cut_s"] == pytest.approx(info["last_s"])
        assert c.get("/api/health").json()["status"] == "ok"
        assert c.get("/api/link").json()["state"] == "up"
        # /stop answers as usual, with the session as kept
        stop = c.post(f"/api/sessions/{sid}/stop")
        assert stop.status_code == 200 and stop.json()["cut_reason"] == info["cut_reason"]
        # everything written is readable on the full disk
        assert len(c.get(f"/api/sessions/{sid}/data").json()["t_s"]) > 10
        assert c.get(f"/api/sessions/{sid}/export?format=csv").text.count("\n") == info["samples"] + 1
        # a new recording on the full disk: a clear answer, not a 500
        r = c.post("/api/sessions", json={"name": "no room"})
        assert r.status_code in (201, 507), r.text
        if r.status_code == 201:
            c.post(f"/api/sessions/{r.json()['id']}/stop")
    errors = [r for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "disk full" in errors[0].getMessage(), [r.getMessage() for r in errors]
    # the server starts again on the full disk, and the session is there, cut where it was
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as c:
        again = c.get(f"/api/sessions/{sid}").json()
        assert again["cut_reason"] == info["cut_reason"] and again["samples"] == info["samples"]
    filler.unlink()


def one_line_error(data_dir):
    out = fintwin("serve", "--no-viser", "--port", "0", "--data", str(data_dir), timeout=60)
    lines = out.stderr.strip().splitlines()
    assert out.returncode == 1 and len(lines) == 1, out.stderr
    assert str(data_dir / DB_NAME) in lines[0]
    return lines[0]


def test_a_file_that_is_not_a_database_stops_start_up_with_one_line(tmp_path):
    (tmp_path / DB_NAME).write_bytes(random.Random(3).randbytes(8192))
    assert "is not a SQLite database: move it away" in one_line_error(tmp_path)


def test_another_programs_database_is_not_touched(tmp_path):
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY, total REAL)")
    db.commit()
    db.close()
    before = (tmp_path / DB_NAME).read_bytes()
    assert "is not a fintwin session store" in one_line_error(tmp_path)
    assert (tmp_path / DB_NAME).read_bytes() == before


def test_a_newer_database_is_refused_untouched(tmp_path):
    Store.open(tmp_path)
    db = sqlite3.connect(tmp_path / DB_NAME)
    db.execute(f"PRAGMA user_version = {VERSION + 3}")
    db.close()
    assert "written by a newer fintwin" in one_line_error(tmp_path)


def test_a_truncated_database_says_so(tmp_path):
    store = Store.open(tmp_path)
    record(store, 3.0)
    with store.connect() as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    path = tmp_path / DB_NAME
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 3])
    for extra in ("-wal", "-shm"):
        (tmp_path / (DB_NAME + extra)).unlink(missing_ok=True)
    line = one_line_error(tmp_path)
    assert "damaged" in line or "not a SQLite database" in line


def test_a_v1_database_is_migrated_and_keeps_its_sessions(tmp_path):
    from app.session.schema import V1

    db = sqlite3.connect(tmp_path / DB_NAME)
    db.executescript(V1 + "\nPRAGMA user_version = 1;")
    db.execute("INSERT INTO session (name, state, started_wall, model) VALUES ('old', 'done', 1.0, '{}')")
    db.commit()
    db.close()
    store = Store.open(tmp_path)
    s = store.sessions()[0]
    assert s["name"] == "old" and s["cut_s"] is None
    with store.connect() as db:
        assert db.execute("PRAGMA user_version").fetchone()[0] == VERSION
        assert db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID


def corrupt_a_leaf_of(store, session_id):
    """Overwrite the last sample leaf page in key order: it holds the newest session's rows."""
    with store.connect() as db:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        leaves = db.execute("SELECT pageno, path FROM dbstat WHERE name = 'sample' AND pagetype = 'leaf'").fetchall()
        (page_size,) = db.execute("PRAGMA page_size").fetchone()
    pageno = sorted(leaves, key=lambda r: r[1])[-1][0]
    with open(store.path, "r+b") as fh:
        fh.seek((pageno - 1) * page_size + 8)
        fh.write(random.Random(7).randbytes(page_size - 16))


def test_a_damaged_session_answers_a_clear_error_and_the_others_stay_readable(tmp_path):
    store = Store.open(tmp_path)
    good = record(store, 2.0, name="good")
    bad = record(store, 20.0, name="bad")
    corrupt_a_leaf_of(store, bad)
    settings = Settings(link_url="sim://?seed=96", data_dir=tmp_path, viser=False)
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as c:
        for path in (
            f"/api/sessions/{bad}/export?format=csv",
            f"/api/sessions/{bad}/export?format=mcap",
            f"/api/sessions/{bad}/export?format=csv&table=comparison",
            f"/api/sessions/{bad}/data?t0=19&t1=20",
            f"/api/sessions/{bad}/compare",
        ):
            r = c.get(path)
            assert r.status_code == 409, (path, r.status_code, r.text[:200])
            assert f"session {bad} is damaged" in r.json()["detail"]["msg"]
        for path in (
            f"/api/sessions/{good}/export?format=csv",
            f"/api/sessions/{good}/export?format=mcap",
            f"/api/sessions/{good}/data",
            f"/api/sessions/{good}",
            "/api/sessions",
        ):
            assert c.get(path).status_code == 200, path
        assert len(json.loads(c.get(f"/api/sessions/{good}/data").text)["t_s"]) > 10
