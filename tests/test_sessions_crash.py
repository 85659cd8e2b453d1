"""A recording survives ``kill -9``: everything up to half a second before it, a clean database."""

import asyncio
import json
import signal
import sqlite3
import time

import numpy as np
import websockets
from helpers import Serve

from app.session.store import DB_NAME, Store


def test_kill_9_loses_at_most_half_a_second_and_the_database_opens_clean(tmp_path):
    with Serve("--link", "sim://?seed=81&noise=0", "--no-viser", "--record", data_dir=tmp_path) as s:

        async def follow():
            last = None
            async with websockets.connect(s.ws_url, max_size=None) as ws:
                t0 = time.monotonic()
                while time.monotonic() - t0 < 4.0:
                    frame = json.loads(await ws.recv())
                    for m in frame if isinstance(frame, list) else [frame]:
                        if m["type"] == "sample":
                            last = m["t_s"]
                s.proc.send_signal(signal.SIGKILL)  # while the stream still flows
                s.proc.wait(10)
            return last

        last_seen = asyncio.run(follow())
    db = sqlite3.connect(tmp_path / DB_NAME)
    assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    db.close()
    store = Store.open(tmp_path)
    (session,) = store.sessions()
    assert session["state"] == "interrupted" and session["name"].startswith("run ")
    t = store.array(session["id"], ("t_s",))[:, 0]
    assert t[-1] >= last_seen - 0.5
    gaps = np.diff(t)
    assert gaps.max() < 0.0105 and len(t) > 300  # every sample up to there, none missing
