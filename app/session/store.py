"""The session store: one SQLite database (WAL) in the data folder.

Writers and readers each use their own connection (``Store.connect``): the recorder's thread
writes while API handlers read, which WAL allows without blocking either. Long time ranges
are served from min/max summaries (built when a session ends, or on first use; the thinning is
``app/session/thinning.py``'s), so a chart of an hour-long session costs a few thousand rows,
not 360,000.

Faults are named, not raised raw (the errors, and SQLite's faults named as them, are
``app/session/faults.py``'s): a file that is not fintwin's, is from a newer fintwin, or is
damaged stops :meth:`Store.open` with :class:`StoreOpenError` (the file, what is wrong, what to
do; a full disk is said to be full, never damage); a full disk at start-up leaves the store
readable (with the reserve's space if SQLite needs it to open); a damaged session answers
:class:`Damaged` on every read while the other sessions stay readable, and a store that can no
longer be read at all (overwritten while running) says so, not that the others stay readable.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import sqlite3
import struct
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from app.session import thinning
from app.session.faults import (
    MAX_ID,
    RESERVE_BYTES,
    BadInput,
    Busy,
    Conflict,
    DiskFull,
    NotFound,
    StoreOpenError,
    check_id,
    guarded,
    is_corrupt,
    is_disk_full,
    no_space,
    storage_error,
)
from app.session.schema import APPLICATION_ID, MIGRATIONS, SAMPLE_COLUMNS, SUMMARY_CHANNELS, VERSION
from model._typing import FloatArray

log = logging.getLogger("fintwin.store")
DB_NAME = "fintwin.sqlite"
RESERVE_NAME = ".fintwin-reserve"  # space kept aside, freed to close a session when the disk fills
EXTRA = struct.Struct("<10f")
MAX_ANNOTATIONS = 1000  # per session
ANNOTATION_CHARS = 500


def pack_extra(fins_deg: list[float], fin_force_N: list[list[float]]) -> bytes:
    """The prediction's joint angles (deg) and fin forces (N) as the ``p_extra`` blob."""
    f = fin_force_N
    return EXTRA.pack(*fins_deg, f[0][0], f[0][1], f[1][0], f[1][1])


def took_effect_s(sess_s: float, ack: dict[str, Any]) -> float:
    """The session time at which an acked command took effect: the ACK names a robot time
    (the next cycle boundary), ``t_s`` is the robot time the event was recorded at."""
    if "t_s" not in ack:
        return sess_s
    took: float = ack.get("t_effective_s", ack["t_s"]) - ack["t_s"]
    return sess_s + took


def unpack_extra(blob: bytes | None) -> tuple[list[float], list[list[float]]] | None:
    if not blob:
        return None
    v = EXTRA.unpack(blob)
    return list(v[:6]), [[v[6], v[7]], [v[8], v[9]]]


class Store:
    def __init__(self, data_dir: Path) -> None:
        self.data_dir = Path(data_dir)
        self.path = self.data_dir / DB_NAME

    @classmethod
    def open(cls, data_dir: Path, _retry: bool = True) -> Store:
        """Open (creating and migrating as needed); sessions left 'recording' by a crash become
        'interrupted', with the time of their last sample. StoreOpenError if the file cannot be
        used; a full disk only leaves the store read-only until space is freed."""
        store = cls(data_dir)
        path = store.path
        try:
            store.data_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreOpenError(
                f"{store.data_dir}: cannot make the data folder ({exc.strerror or exc}): "
                "pass --data DIR with a folder you can write"
            ) from None
        try:
            store.check_identity()
            with store.connect() as db:
                store.migrate(db)
                for (sid,) in db.execute("SELECT id FROM session WHERE state = 'recording'").fetchall():
                    store._close_session(db, sid, "interrupted")
        except StoreOpenError:
            raise
        except sqlite3.Error as exc:
            if is_disk_full(exc):
                log.warning("disk full: %s cannot be written; sessions stay readable, recording waits for space", path)
                return store
            if not is_corrupt(exc) and no_space(store.data_dir):
                # SQLite says "disk I/O error" when it cannot make its -shm file on a full disk: the
                # reserve's megabyte lets it open, read-only until space is freed
                if _retry and store.release_reserve():
                    log.warning("disk full: %s opened with the space kept in reserve; free some space", path)
                    return cls.open(data_dir, _retry=False)
                raise StoreOpenError(
                    f"the disk holding {path} is full ({exc}): free some space, or pass --data DIR on another disk"
                ) from None
            if "not a database" in str(exc):
                raise StoreOpenError(
                    f"{path} is not a SQLite database: move it away (or pass --data DIR) and fintwin starts a new one"
                ) from None
            if not is_corrupt(exc):
                raise StoreOpenError(
                    f"{path} cannot be opened ({exc}): check the disk and the data folder's "
                    "permissions, or pass --data DIR"
                ) from None
            raise StoreOpenError(
                f"{path} is damaged ({exc}): move it away (or pass --data DIR); "
                "`sqlite3 FILE .recover` may save its sessions"
            ) from None
        except OSError as exc:
            raise StoreOpenError(
                f"{path}: {exc.strerror or exc}: check the data folder's permissions, or pass --data DIR"
            ) from None
        store.keep_reserve()  # unless that would fill the disk again
        return store

    def readable(self) -> bool:
        """The store's own table still reads (a fresh connection): a fault is then one session's."""
        try:
            db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=2.0)
            try:
                db.execute("SELECT count(*) FROM session").fetchone()
            finally:
                db.close()
            return True
        except sqlite3.Error:
            return False

    # --- the reserve: a full disk still lets a recording close cleanly ----------------------------
    def keep_reserve(self) -> bool:
        """Set RESERVE_BYTES aside in the data folder (if there is room): freed when the disk fills,
        so that the recording it stopped can still be closed and marked."""
        path = self.data_dir / RESERVE_NAME
        if path.exists():
            return True
        try:
            if shutil.disk_usage(self.data_dir).free < 2 * RESERVE_BYTES:
                return False  # taking it would leave SQLite no room to open the store
            with open(path, "wb") as fh:
                if hasattr(os, "posix_fallocate"):
                    os.posix_fallocate(fh.fileno(), 0, RESERVE_BYTES)
                else:
                    fh.write(b"\0" * RESERVE_BYTES)
            return True
        except OSError:
            path.unlink(missing_ok=True)
            return False

    def release_reserve(self) -> bool:
        try:
            (self.data_dir / RESERVE_NAME).unlink()
            return True
        except OSError:
            return False

    @guarded()
    def close_cut(self, session_id: int, cut_s: float | None, reason: str) -> None:
        """Close a recording a storage fault stopped: done, with where it was cut and why."""
        with self.connect() as db:
            db.execute("UPDATE session SET cut_s = ?, cut_reason = ? WHERE id = ?", (cut_s, reason, session_id))
            self._close_session(db, session_id, "done")

    @contextmanager
    def connect(self) -> Iterator[sqlite3.Connection]:
        db = sqlite3.connect(self.path, timeout=10.0, isolation_level=None, check_same_thread=False)
        try:
            db.execute("PRAGMA journal_mode = WAL")
            db.execute("PRAGMA synchronous = NORMAL")
            db.execute("PRAGMA foreign_keys = ON")
            yield db
        finally:
            db.close()

    def check_identity(self) -> None:
        """Look at an existing file before anything writes to it (WAL mode changes its header):
        StoreOpenError if it is not fintwin's, or from a newer fintwin."""
        if not self.path.exists() or self.path.stat().st_size == 0:
            return
        db = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=10.0)
        try:
            self._identity(db)
        finally:
            db.close()

    def _identity(self, db: sqlite3.Connection) -> int:
        (version,) = db.execute("PRAGMA user_version").fetchone()
        (app_id,) = db.execute("PRAGMA application_id").fetchone()
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        not_ours = StoreOpenError(
            f"{self.path} is not a fintwin session store (another program's database): move it away or pass --data DIR"
        )
        if app_id not in (0, APPLICATION_ID):
            raise not_ours
        if version > VERSION:
            raise StoreOpenError(
                f"{self.path} was written by a newer fintwin (schema {version}; this one knows "
                f"{VERSION}): upgrade fintwin, or pass --data DIR for another folder"
            )
        if (version == 0 and tables) or (version > 0 and "session" not in tables):
            raise not_ours
        return int(version)

    def migrate(self, db: sqlite3.Connection) -> int:
        version = self._identity(db)
        (app_id,) = db.execute("PRAGMA application_id").fetchone()
        for i in range(version, VERSION):  # each step in one transaction, with its version
            db.executescript(f"BEGIN;\n{MIGRATIONS[i]}\nPRAGMA user_version = {i + 1};\nCOMMIT;")
        if app_id == 0:
            db.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        return VERSION

    # --- sessions ----------------------------------------------------------------------------
    @guarded()
    def create(self, name: str, notes: str, link_url: str, hello: dict[str, Any] | None, model: dict[str, Any]) -> int:
        with self.connect() as db:
            cur = db.execute(
                "INSERT INTO session (name, notes, state, started_wall, link_url, hello, model) "
                "VALUES (?, ?, 'recording', ?, ?, ?, ?)",
                (name, notes, time.time(), link_url, None if hello is None else json.dumps(hello), json.dumps(model)),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    @guarded()
    def finish(self, session_id: int, state: str = "done") -> None:
        with self.connect() as db:
            self._close_session(db, session_id, state)
        self.build_summaries(session_id)

    def _close_session(self, db: sqlite3.Connection, session_id: int, state: str) -> None:
        n, first, last = db.execute(
            "SELECT count(*), min(sess_s), max(sess_s) FROM sample WHERE session_id = ?", (session_id,)
        ).fetchone()
        ended = time.time()
        if state == "interrupted":  # when the last thing was written, not now
            (started,) = db.execute("SELECT started_wall FROM session WHERE id = ?", (session_id,)).fetchone()
            (last_event,) = db.execute("SELECT max(wall_s) FROM event WHERE session_id = ?", (session_id,)).fetchone()
            ended = max(started + ((last or 0.0) - (first or 0.0)), last_event or started)
        db.execute(
            "UPDATE session SET state = ?, ended_wall = ?, samples = ?, first_s = ?, last_s = ? WHERE id = ?",
            (state, ended, n, first, last, session_id),
        )

    def _row(self, db: sqlite3.Connection, session_id: int) -> sqlite3.Row:
        check_id(session_id)
        db.row_factory = sqlite3.Row
        row: sqlite3.Row | None = db.execute("SELECT * FROM session WHERE id = ?", (session_id,)).fetchone()
        db.row_factory = None
        if row is None:
            raise NotFound(f"no session {session_id}")
        return row

    @guarded()
    def state(self, session_id: int) -> str:
        with self.connect() as db:
            state: str = self._row(db, session_id)["state"]
            return state

    def summary(self, db: sqlite3.Connection, row: sqlite3.Row) -> dict[str, Any]:
        sid = row["id"]
        if row["state"] == "recording":
            n, first, last = db.execute(
                "SELECT count(*), min(sess_s), max(sess_s) FROM sample WHERE session_id = ?", (sid,)
            ).fetchone()
        else:
            n, first, last = row["samples"], row["first_s"], row["last_s"]
        gaits = []  # the gait running at the start, then each acked one
        for kind, data in db.execute(
            "SELECT kind, data FROM event WHERE session_id = ? AND kind IN ('ack', 'session') ORDER BY seq", (sid,)
        ):
            e = json.loads(data)
            if (kind == "session" or e.get("command") == "GAIT") and e.get("gait") and e["gait"] not in gaits:
                gaits.append(e["gait"])
        model = json.loads(row["model"])
        return {
            "id": sid,
            "name": row["name"],
            "notes": row["notes"],
            "state": row["state"],
            "started_wall": row["started_wall"],
            "ended_wall": row["ended_wall"],
            "link_url": row["link_url"],
            "samples": n,
            "duration_s": 0.0 if first is None else round(last - first, 3),
            "first_s": first,
            "last_s": last,
            "gaits": gaits,
            "model": {"variant": model.get("variant"), "flags": model.get("flags"), "profile": row["profile"]},
            "cut_s": row["cut_s"],
            "cut_reason": row["cut_reason"],
        }

    @guarded()
    def sessions(self) -> list[dict[str, Any]]:
        with self.connect() as db:
            db.row_factory = sqlite3.Row
            rows = db.execute("SELECT * FROM session ORDER BY id DESC").fetchall()
            db.row_factory = None
            return [self.summary(db, r) for r in rows]

    @guarded()
    def get(self, session_id: int) -> dict[str, Any]:
        with self.connect() as db:
            row = self._row(db, session_id)
            out = self.summary(db, row)
            out["hello"] = None if row["hello"] is None else json.loads(row["hello"])
            out["model"] = json.loads(row["model"])
            out["marks"] = self.marks(db, session_id)
            out["annotations"] = self._annotations(db, session_id)
            out["tracks"] = [
                {"id": t[0], "name": t[1], "source": t[2], "offset_s": t[3], "aligned_by": t[4], "score": t[5]}
                for t in db.execute(
                    "SELECT id, name, source, offset_s, aligned_by, score FROM track WHERE session_id = ? ORDER BY id",
                    (session_id,),
                )
            ]
            out["fins"] = db.execute("SELECT count(*) FROM fin WHERE session_id = ?", (session_id,)).fetchone()[0]
            out["events"] = db.execute("SELECT count(*) FROM event WHERE session_id = ?", (session_id,)).fetchone()[0]
            return out

    @guarded()
    def update(self, session_id: int, name: str | None = None, notes: str | None = None) -> dict[str, Any]:
        with self.connect() as db:
            self._row(db, session_id)
            if name is not None:
                db.execute("UPDATE session SET name = ? WHERE id = ?", (name, session_id))
            if notes is not None:
                db.execute("UPDATE session SET notes = ? WHERE id = ?", (notes, session_id))
        return self.get(session_id)

    @guarded()
    def delete(self, session_id: int) -> None:
        with self.connect() as db:
            if self._row(db, session_id)["state"] == "recording":
                raise Conflict(f"session {session_id} is still recording: stop it first")
            db.execute("DELETE FROM session WHERE id = ?", (session_id,))

    # --- writing (the recorder's thread) ----------------------------------------------------------
    @staticmethod
    def write(
        db: sqlite3.Connection,
        samples: list[tuple[Any, ...]],
        fins: list[tuple[Any, ...]],
        events: list[tuple[Any, ...]],
    ) -> None:
        """One transaction: rows already in column order (schema.SAMPLE_COLUMNS, fin, event)."""
        db.execute("BEGIN")
        try:
            if samples:
                db.executemany(f"INSERT INTO sample VALUES ({','.join('?' * len(SAMPLE_COLUMNS))})", samples)
            if fins:
                db.executemany("INSERT INTO fin VALUES (?,?,?,?,?,?,?,?,?,?,?)", fins)
            if events:
                db.executemany("INSERT INTO event VALUES (?,?,?,?,?,?)", events)
            db.execute("COMMIT")
        except BaseException:
            # SQLite may have rolled back already (a full disk does): the first error is the one to tell
            if db.in_transaction:
                try:
                    db.execute("ROLLBACK")
                except sqlite3.Error:
                    pass
            raise

    # --- reading ---------------------------------------------------------------------------------
    @guarded()
    def events(self, session_id: int) -> list[dict[str, Any]]:
        with self.connect() as db:
            return [
                {"seq": s, "wall_s": w, "sess_s": t, "kind": k, **json.loads(d)}
                for s, w, t, k, d in db.execute(
                    "SELECT seq, wall_s, sess_s, kind, data FROM event WHERE session_id = ? ORDER BY seq", (session_id,)
                )
            ]

    def marks(self, db: sqlite3.Connection, session_id: int) -> list[dict[str, Any]]:
        """Gait changes (at the time they took effect), stops, link drops and returns, failsafes."""
        out = []
        for sess_s, kind, data in db.execute(
            "SELECT sess_s, kind, data FROM event WHERE session_id = ? ORDER BY seq", (session_id,)
        ):
            e = json.loads(data)
            if sess_s is None:
                continue
            if kind == "ack" and e.get("command") in ("GAIT", "STOP", "POSE"):
                at = took_effect_s(sess_s, e)
                label = e["command"].lower()
                if e["command"] == "GAIT" and e.get("gait"):
                    g = e["gait"]
                    label = f"gait {g['freq_hz']:g} Hz, {g['gamma0_deg']:g}-{g['gamma1_deg']:g} deg"
                kind_ = "gait" if e["command"] == "GAIT" else "stop"
                out.append({"sess_s": round(at, 3), "kind": kind_, "label": label})
            elif kind == "link" and e.get("state") in ("down", "up"):
                out.append({"sess_s": sess_s, "kind": f"link_{e['state']}", "label": f"link {e['state']}"})
            elif kind == "robot" and e.get("state") == "FAILSAFE":
                out.append({"sess_s": sess_s, "kind": "failsafe", "label": "FAILSAFE"})
        for a in self._annotations(db, session_id):
            out.append(
                {"sess_s": a["sess_s"], "kind": "annotation", "label": f"{a['author']}: {a['text']}", "id": a["id"]}
            )
        out.sort(key=lambda m: m["sess_s"])
        return out

    # --- annotations ---------------------------------------------------------------------------
    @staticmethod
    def _annotations(db: sqlite3.Connection, session_id: int) -> list[dict[str, Any]]:
        return [
            {"id": i, "session_id": session_id, "sess_s": s, "t_s": t, "wall_s": w, "author": a, "text": x}
            for i, s, t, w, a, x in db.execute(
                "SELECT id, sess_s, t_s, wall_s, author, text FROM annotation WHERE session_id = ? ORDER BY sess_s, id",
                (session_id,),
            )
        ]

    @guarded()
    def annotations(self, session_id: int) -> list[dict[str, Any]]:
        """A session's annotations in time order: id, sess_s, t_s (robot time), wall_s, author, text."""
        with self.connect() as db:
            self._row(db, session_id)
            return self._annotations(db, session_id)

    @guarded()
    def add_annotation(
        self,
        session_id: int,
        sess_s: float,
        author: str,
        text: str,
        t_s: float | None = None,
        until_s: float | None = None,
    ) -> dict[str, Any]:
        """Keep a note at session time ``sess_s`` (within the session's samples, or up to
        ``until_s`` for a recording, whose last rows may not be written yet). ``t_s``: the robot
        time there, if the caller knows it; else that of the nearest sample before it."""
        if not isinstance(sess_s, int | float) or isinstance(sess_s, bool) or not math.isfinite(sess_s):
            raise BadInput("the annotation's session time must be a finite number of seconds")
        if not text or len(text) > ANNOTATION_CHARS:
            raise BadInput(f"an annotation holds 1-{ANNOTATION_CHARS} characters")
        with self.connect() as db:
            row = self._row(db, session_id)
            info = self.summary(db, row)
            first = info["first_s"] if info["first_s"] is not None else 0.0
            last = info["last_s"] if info["last_s"] is not None else 0.0
            if until_s is not None:
                last = max(last, until_s)
            if not first - 1e-6 <= sess_s <= last + 1e-6:
                raise BadInput(f"session time {sess_s:g} s is outside the session ({first:g}-{last:g} s)")
            (n,) = db.execute("SELECT count(*) FROM annotation WHERE session_id = ?", (session_id,)).fetchone()
            if n >= MAX_ANNOTATIONS:
                raise Conflict(f"session {session_id} holds {MAX_ANNOTATIONS} annotations already: delete some first")
            if t_s is None:
                near = db.execute(
                    "SELECT t_s, sess_s FROM sample WHERE session_id = ? AND sess_s <= ? ORDER BY sess_s DESC LIMIT 1",
                    (session_id, sess_s),
                ).fetchone()
                t_s = None if near is None else near[0] + (sess_s - near[1])
            cur = db.execute(
                "INSERT INTO annotation (session_id, sess_s, t_s, wall_s, author, text) VALUES (?, ?, ?, ?, ?, ?)",
                (
                    session_id,
                    round(float(sess_s), 6),
                    None if t_s is None else round(float(t_s), 6),
                    round(time.time(), 3),
                    author,
                    text,
                ),
            )
            aid = cur.lastrowid
        return next(a for a in self.annotations(session_id) if a["id"] == aid)

    @guarded()
    def delete_annotation(self, session_id: int, annotation_id: int) -> dict[str, Any]:
        if isinstance(annotation_id, bool) or not isinstance(annotation_id, int) or not 0 < annotation_id <= MAX_ID:
            raise NotFound(f"session {session_id} has no annotation {annotation_id}")
        with self.connect() as db:
            self._row(db, session_id)
            found = [a for a in self._annotations(db, session_id) if a["id"] == annotation_id]
            if not found:
                raise NotFound(f"session {session_id} has no annotation {annotation_id}")
            db.execute("DELETE FROM annotation WHERE session_id = ? AND id = ?", (session_id, annotation_id))
            return found[0]

    def samples(
        self,
        session_id: int,
        columns: tuple[str, ...],
        t0: float | None = None,
        t1: float | None = None,
        chunk: int = 5000,
    ) -> Iterator[list[tuple[Any, ...]]]:
        """Rows of ``columns`` in time order, in chunks (Damaged if SQLite cannot read them)."""
        check_id(session_id)
        cols = ", ".join(columns)
        lo = -math.inf if t0 is None else t0
        hi = math.inf if t1 is None else t1
        try:
            with self.connect() as db:
                cur = db.execute(
                    f"SELECT {cols} FROM sample WHERE session_id = ? AND sess_s >= ? AND sess_s <= ? "
                    "ORDER BY session_id, sess_s",
                    (session_id, lo, hi),
                )
                while rows := cur.fetchmany(chunk):
                    yield rows
        except sqlite3.Error as exc:
            raise storage_error(exc, f"session {session_id}", self) from None

    @guarded()
    def sample_rows(
        self, session_id: int, columns: tuple[str, ...], t0: float, limit: int, after: tuple[float, int] | None = None
    ) -> list[tuple[Any, ...]]:
        """Up to ``limit`` rows from session time ``t0`` on, or after the row ``(sess_s, seq)``
        (a page of its own: each call opens, reads and closes, so pages can be read from any
        thread in any order). ``columns`` must end with ``seq``."""
        check_id(session_id)
        cols = ", ".join(columns)
        with self.connect() as db:
            if after is None:
                return db.execute(
                    f"SELECT {cols} FROM sample WHERE session_id = ? AND sess_s >= ? ORDER BY sess_s, seq LIMIT ?",
                    (session_id, t0, limit),
                ).fetchall()
            return db.execute(
                f"SELECT {cols} FROM sample WHERE session_id = ? AND (sess_s > ? OR (sess_s = ? AND "
                "seq > ?)) ORDER BY sess_s, seq LIMIT ?",
                (session_id, after[0], after[0], after[1], limit),
            ).fetchall()

    @guarded()
    def check_readable(self, session_id: int) -> None:
        """Read every row of the session once (Damaged if a page of it is corrupt): before an
        export begins, so that a damaged session never answers 200 with half a file."""
        check_id(session_id)
        with self.connect() as db:
            self._row(db, session_id)
            # every leaf page of the session's rows, and its part of the time index
            every = " + ".join(f"total(length(quote({c})))" for c in SAMPLE_COLUMNS)
            db.execute(f"SELECT count(*), {every} FROM sample WHERE session_id = ?", (session_id,)).fetchone()
            db.execute(
                f"SELECT count(*), {every} FROM sample INDEXED BY sample_time WHERE session_id = ? "  # noqa: S608
                "AND sess_s > -1e308",
                (session_id,),
            ).fetchone()  # as the exports read them
            db.execute(
                "SELECT count(*), total(length(quote(t_s))) + total(length(quote(l1))) "
                "+ total(length(quote(r3))) FROM fin WHERE session_id = ?",
                (session_id,),
            ).fetchone()
            db.execute("SELECT count(*), sum(length(data)) FROM event WHERE session_id = ?", (session_id,)).fetchone()
            db.execute("SELECT count(*), sum(length(data)) FROM track WHERE session_id = ?", (session_id,)).fetchone()
            db.execute(
                "SELECT count(*), sum(length(text)) FROM annotation WHERE session_id = ?", (session_id,)
            ).fetchone()

    def array(
        self, session_id: int, columns: tuple[str, ...], t0: float | None = None, t1: float | None = None
    ) -> FloatArray:
        parts = [np.array(rows, dtype=np.float64) for rows in self.samples(session_id, columns, t0, t1)]
        return np.concatenate(parts) if parts else np.zeros((0, len(columns)))

    @guarded()
    def fins(self, session_id: int, t0: float | None = None, t1: float | None = None) -> list[tuple[Any, ...]]:
        with self.connect() as db:
            return db.execute(
                "SELECT sess_s, t_s, cycle, l1, l2, l3, r1, r2, r3 FROM fin WHERE session_id = ? "
                "AND sess_s >= ? AND sess_s <= ? ORDER BY seq",
                (session_id, -math.inf if t0 is None else t0, math.inf if t1 is None else t1),
            ).fetchall()

    # --- decimated windows for charts (app/session/thinning.py) -------------------------------------
    @guarded()
    def build_summaries(self, session_id: int) -> None:
        a = self.array(session_id, ("sess_s", *SUMMARY_CHANNELS))
        with self.connect() as db:
            db.execute("DELETE FROM summary WHERE session_id = ?", (session_id,))
            if len(a) == 0:
                return
            db.executemany("INSERT INTO summary VALUES (?, ?, ?)", [(session_id, *s) for s in thinning.summaries(a)])

    @guarded()
    def window(
        self, session_id: int, t0: float | None = None, t1: float | None = None, max_points: int = 2000
    ) -> dict[str, Any]:
        """Min and max of every chart channel per bucket over [t0, t1] (session time), at most
        ``max_points`` points per channel (two per bucket), peaks kept (``thinning.window``)."""
        if not 10 <= max_points <= 100_000:
            raise BadInput("max_points must be within 10-100000")
        with self.connect() as db:
            row = self._row(db, session_id)
            info = self.summary(db, row)
            first, last = info["first_s"], info["last_s"]
            if first is None:
                return dict(thinning.EMPTY)
            t0 = first if t0 is None else max(first, t0)
            t1 = last if t1 is None else min(last, t1)
            if t1 < t0:
                raise BadInput("t1 must not be before t0")
            period = (last - first) / max(1, info["samples"] - 1) if info["samples"] > 1 else 0.01
            levels = (
                []
                if row["state"] == "recording"
                else [
                    (b, d)
                    for b, d in db.execute(
                        "SELECT bucket_s, data FROM summary WHERE session_id = ? ORDER BY bucket_s", (session_id,)
                    )
                ]
            )
        if row["state"] != "recording" and not levels and info["samples"]:
            try:
                self.build_summaries(session_id)
                return self.window(session_id, t0, t1, max_points)
            except (DiskFull, Busy):
                pass  # a full disk: read the samples themselves
        return thinning.window(
            t0,
            t1,
            max_points,
            period,
            levels,
            lambda lo, hi: self.array(session_id, ("sess_s", *SUMMARY_CHANNELS), lo, hi),
        )

    # --- tracks ------------------------------------------------------------------------------------
    @guarded()
    def add_track(
        self,
        session_id: int,
        name: str,
        source: str,
        offset_s: float,
        aligned_by: str,
        score: float | None,
        points: FloatArray,
    ) -> int:
        with self.connect() as db:
            self._row(db, session_id)
            cur = db.execute(
                "INSERT INTO track (session_id, name, source, imported_wall, offset_s, aligned_by, score, "
                "data) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    session_id,
                    name,
                    source,
                    time.time(),
                    offset_s,
                    aligned_by,
                    score,
                    np.ascontiguousarray(points, dtype=np.float64).tobytes(),
                ),
            )
            assert cur.lastrowid is not None
            return int(cur.lastrowid)

    @guarded()
    def tracks(self, session_id: int) -> list[dict[str, Any]]:
        with self.connect() as db:
            out = []
            for tid, name, source, offset, by, score, blob in db.execute(
                "SELECT id, name, source, offset_s, aligned_by, score, data FROM track WHERE session_id = ? "
                "ORDER BY id",
                (session_id,),
            ):
                out.append(
                    {
                        "id": tid,
                        "name": name,
                        "source": source,
                        "offset_s": offset,
                        "aligned_by": by,
                        "score": score,
                        "points": np.frombuffer(blob, dtype=np.float64).reshape(-1, 8),
                    }
                )
            return out
