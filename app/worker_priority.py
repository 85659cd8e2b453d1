"""Imported first in the worker processes' forkserver (``app.jobs.PRELOAD``): it lowers that
process's CPU priority, so that its imports (numpy, scipy, the model's compiled code: seconds
of CPU at start-up) and every job forked from it run below the server, and never delay the
live stream on a machine with few cores."""

from __future__ import annotations

import contextlib
import os

NICE = 10


def lower() -> None:
    """Run this process at ``NICE`` (or lower priority, if it already is)."""
    with contextlib.suppress(AttributeError, OSError):  # no os.nice (Windows), or not allowed
        now = os.nice(0)
        if now < NICE:
            os.nice(NICE - now)


lower()
