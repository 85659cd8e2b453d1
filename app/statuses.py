"""The HTTP status of every error the app's own modules raise: the one place it is decided.

The errors themselves (the session store's, the profiles', a track's, a smoothing's) say what is
wrong and nothing about HTTP; the API answers with :func:`status_of` (``app/api/errors.py``),
and a worker process reports it with the error it raised (``app/jobs.py``), so that a job's
failure answers as the same error would have in the server. docs/api.md lists the codes.
"""

from __future__ import annotations

from app.profiles import ProfileError, ProfileExists, ProfileNotFound
from app.session.faults import BadInput, Busy, Conflict, DiskFull, NotFound, StoreError
from app.session.smooth import SmoothError
from app.session.tracker import TrackError, TrackNotText, TrackTooLarge

# The order here does not matter: the first class of an error's own MRO found here wins.
STATUS: dict[type[Exception], int] = {
    StoreError: 400,
    NotFound: 404,
    Conflict: 409,
    BadInput: 422,
    Busy: 503,
    DiskFull: 507,
    ProfileError: 422,
    ProfileNotFound: 404,
    ProfileExists: 409,
    TrackError: 422,
    TrackTooLarge: 413,
    TrackNotText: 415,
    SmoothError: 422,
}


def status_of(exc: BaseException) -> int | None:
    """The HTTP status ``exc`` answers with (None: not an error of ours that has one)."""
    for cls in type(exc).__mro__:
        if cls in STATUS:
            return STATUS[cls]
    return None
