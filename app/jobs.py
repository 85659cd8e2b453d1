"""Work that can take long (a Tracker file, a fit), in worker processes.

Each job runs in a process of its own, forked from a clean server process that has already
imported numpy, scipy and the model (``multiprocessing``'s forkserver; spawn where there is
none), at a lower priority than the server. So a job never holds the event loop or a request
thread, and the live stream keeps its latency while one runs. A job has a time limit, can be
cancelled (its process is ended), reports progress, and at most ``max_workers`` run at once;
the server ends every job when it stops.

A job is a module-level function named ``"package.module:function"``, called with picklable
arguments and a ``progress`` callable; it returns a picklable result.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import importlib.util
import logging
import multiprocessing
import os
import sys
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

log = logging.getLogger("fintwin.jobs")
PRELOAD = ["app.worker_priority", "numpy", "scipy.signal", "scipy.optimize", "model", "model.stepper", "model.replay",
           "app.session.tracker", "app.calibrate"]


class JobError(Exception):
    """The job's own error, named and explained (raised again in the server); ``status`` is the
    HTTP status the error carried (a TrackError's 422), if any."""

    def __init__(self, kind: str, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.status = status


class JobTimeout(Exception):
    pass


class JobsBusy(Exception):
    pass


def _child(conn: Connection, target: str, args: tuple, kwargs: dict) -> None:
    from app.worker_priority import lower

    lower()                 # forked from the forkserver, already low; spawned (no forkserver): now
    try:
        module, _, name = target.partition(":")
        fn = getattr(importlib.import_module(module), name)

        def progress(info: Any) -> None:
            conn.send(("progress", info))

        result = fn(*args, progress=progress, **kwargs)
        conn.send(("ok", result))
    except BaseException as exc:            # report every failure; the parent decides
        with contextlib.suppress(Exception):     # the parent went away: nobody to tell
            conn.send(("error", (type(exc).__name__, str(exc), getattr(exc, "status", None))))
    finally:
        conn.close()


class Jobs:
    def __init__(self, max_workers: int = 2, queue_wait_s: float = 5.0) -> None:
        methods = multiprocessing.get_all_start_methods()
        self._ctx = multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")
        if "forkserver" in methods:
            self._ctx.set_forkserver_preload(_main_preload() + PRELOAD)
        self.max_workers = max_workers
        self.queue_wait_s = queue_wait_s
        self._slots = asyncio.Semaphore(max_workers)
        self._running: set[Any] = set()
        self.started = 0

    async def warm_up(self) -> None:
        """Start the forkserver now (it imports the model once), not on the first upload."""
        try:
            await self.run("app.jobs:nothing", timeout_s=60.0)
        except Exception as exc:            # a machine where it cannot: jobs still start, slower
            log.warning("worker processes could not be warmed up: %s", exc)

    async def run(self, target: str, *args: Any, timeout_s: float = 60.0,
                  on_progress: Callable[[Any], None] | None = None, **kwargs: Any) -> Any:
        """Run ``target(*args, progress=..., **kwargs)`` in a worker process; its result.

        JobsBusy when every worker stays busy for ``queue_wait_s``; JobTimeout past
        ``timeout_s``; JobError for the job's own exception. Cancelling the awaiting task ends
        the worker at once."""
        try:
            async with asyncio.timeout(self.queue_wait_s):
                await self._slots.acquire()
        except TimeoutError:
            raise JobsBusy(f"{self.max_workers} jobs are running: try again in a moment") from None
        try:
            return await self._run(target, args, kwargs, timeout_s, on_progress)
        finally:
            self._slots.release()

    async def _run(self, target: str, args: tuple, kwargs: dict, timeout_s: float,
                   on_progress: Callable[[Any], None] | None) -> Any:
        loop = asyncio.get_running_loop()
        parent, child = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(target=_child, args=(child, target, args, kwargs), daemon=True,  # type: ignore[attr-defined]
                                 name=f"fintwin-job-{target}")
        proc.start()
        child.close()
        self.started += 1
        self._running.add(proc)
        deadline = time.monotonic() + timeout_s
        stop = threading.Event()

        def wait() -> tuple[str, Any]:
            """On a thread: read the worker's messages until its answer (or the deadline)."""
            while not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return "timeout", None
                try:
                    ready = parent.poll(min(left, 0.1))
                except (EOFError, OSError):
                    return "died", None
                if not ready:
                    if not proc.is_alive() and not parent.poll(0):
                        return "died", None
                    continue
                try:
                    kind, value = parent.recv()
                except (EOFError, OSError):
                    return "died", None
                if kind == "progress":
                    if on_progress is not None:
                        loop.call_soon_threadsafe(on_progress, value)
                    continue
                return kind, value
            return "cancelled", None

        try:
            kind, value = await asyncio.to_thread(wait)
        finally:
            stop.set()
            self._end(proc)
            parent.close()
        if kind == "ok":
            return value
        if kind == "timeout":
            raise JobTimeout(f"the job took longer than {timeout_s:g} s and was stopped")
        if kind == "error":
            name, message, status = value
            raise JobError(name, message, status)
        raise JobError("WorkerDied", f"the worker process ended without an answer (exit code {proc.exitcode})")

    def _end(self, proc: Any) -> None:
        self._running.discard(proc)
        if proc.is_alive():
            proc.terminate()
            proc.join(1.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)

    def close(self) -> None:
        """End every running job (the server is stopping)."""
        for proc in tuple(self._running):
            self._end(proc)

    @property
    def running(self) -> int:
        return len(self._running)


def _main_preload() -> list[str]:
    """The server's main script, when it is a file (``fintwin``'s entry point): imported once in
    the forkserver, so that each job does not import it again."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if getattr(main, "__spec__", None) is None and path and os.path.isfile(path):
        return ["__main__"]
    return []


def nothing(progress: Callable[[Any], None]) -> None:
    """The warm-up job."""
    return None
