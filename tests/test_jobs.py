"""Worker processes: below the server's priority, so that a fit or a map never delays the
live stream on a machine with few cores."""

from __future__ import annotations

import asyncio
import os
import sys

import pytest

from app.jobs import Jobs


def niceness(progress) -> int:
    return os.nice(0)


@pytest.mark.skipif(sys.platform == "win32", reason="no os.nice on Windows")
def test_jobs_run_below_the_servers_priority():
    async def main() -> int:
        jobs = Jobs()
        try:
            return await jobs.run("test_jobs:niceness", timeout_s=60.0)
        finally:
            jobs.close()

    assert asyncio.run(main()) >= min(19, os.nice(0) + 10)
