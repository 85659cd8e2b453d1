"""The session store's errors, and SQLite's faults named as them: the one place that decides
what a failure of the store is (not found, busy, a full disk, damage) and says so in words.

Not to be confused with ``app/api/errors.py``, which turns errors (these among them) into HTTP
answers; the HTTP status of each error here is decided in ``app/statuses.py``, not here.
"""

from __future__ import annotations

import functools
import shutil
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, cast

if TYPE_CHECKING:
    from app.session.store import Store

_F = TypeVar("_F", bound=Callable[..., Any])
MAX_ID = (1 << 63) - 1  # SQLite's integers
RESERVE_BYTES = 1 << 20  # the space the store keeps aside; a disk with less free is full
SQLITE_CORRUPT, SQLITE_NOTADB = 11, 26  # primary result codes: the file's content is wrong


class StoreError(Exception):
    """A store operation that cannot be done (its HTTP status: ``app/statuses.py``)."""


class NotFound(StoreError):
    pass


class Conflict(StoreError):
    pass


class Damaged(Conflict):
    """Stored data that SQLite cannot read back (a corrupt page)."""


class BadInput(StoreError):
    pass


class Busy(StoreError):
    pass


class DiskFull(StoreError):
    pass


class StoreOpenError(Exception):
    """The data folder's database cannot be used: the message names the file, what is wrong
    and what to do, in one line."""


def is_disk_full(exc: BaseException) -> bool:
    return isinstance(exc, sqlite3.OperationalError) and "full" in str(exc)


def is_corrupt(exc: sqlite3.Error) -> bool:
    """SQLite found the file's content wrong (not a failure to read or write it)."""
    code = getattr(exc, "sqlite_errorcode", None)
    if code is not None:
        return code & 0xFF in (SQLITE_CORRUPT, SQLITE_NOTADB)
    return isinstance(exc, sqlite3.DatabaseError) and any(w in str(exc) for w in ("malformed", "not a database"))


def no_space(folder: Path) -> bool:
    """The disk holding ``folder`` has (next to) no room left: SQLite's "disk I/O error" or
    "unable to open" on it mean a full disk, not a damaged file."""
    try:
        return shutil.disk_usage(folder).free < RESERVE_BYTES
    except OSError:
        return False


def storage_error(exc: sqlite3.Error, what: str, store: Store | None = None) -> StoreError:
    """A SQLite failure while working on ``what`` ("session 3", "the session store"), named;
    the other sessions are said to stay readable only when the store's own table still reads."""
    text = str(exc)
    if is_disk_full(exc):
        return DiskFull(f"the disk is full: {what} cannot be written ({text}); free some space")
    if isinstance(exc, sqlite3.OperationalError) and ("locked" in text or "busy" in text):
        return Busy(f"the session store is busy ({text}): try again")
    if store is not None and not is_corrupt(exc) and no_space(store.data_dir):
        return DiskFull(f"the disk is full: {what} cannot be read or written ({text}); free some space")
    if store is not None and not store.readable():
        return Damaged(
            f"the session store {store.path} cannot be read ({text}): was it replaced or overwritten "
            "while fintwin ran? No session can be read: restart fintwin, which says what to do"
        )
    if not is_corrupt(exc):
        return Damaged(f"{what} cannot be read from the database ({text})")
    return Damaged(f"{what} is damaged in the database ({text}); the other sessions stay readable")


def check_id(session_id: int) -> int:
    if isinstance(session_id, bool) or not isinstance(session_id, int) or not 0 < session_id <= MAX_ID:
        raise NotFound(f"no session {session_id}")
    return session_id


def guarded(what: str = "the session store") -> Callable[[_F], _F]:
    """Turn SQLite's own errors inside a store method into named StoreErrors (the session
    named when the method's first argument is a session id)."""

    def wrap(fn: _F) -> _F:
        @functools.wraps(fn)
        def inner(self: Any, *args: Any, **kw: Any) -> Any:
            if args and isinstance(args[0], int) and not isinstance(args[0], bool):
                check_id(args[0])  # a session id: beyond SQLite's integers is no session
            try:
                return fn(self, *args, **kw)
            except sqlite3.Error as exc:
                sid = args[0] if args and isinstance(args[0], int) and not isinstance(args[0], bool) else None
                raise storage_error(exc, what if sid is None else f"session {sid}", self) from None

        return cast(_F, inner)

    return wrap
