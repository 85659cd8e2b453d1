"""Work that can take long (a Tracker file, a fit), in worker processes.

Each job runs in a process of its own, forked from a clean server process that has already
imported numpy, scipy and the model (``multiprocessing``'s forkserver; spawn where there is
none), at a lower priority than the server. So a job never holds the event loop or a request
thread, and the live stream keeps its latency while one runs. A job has a time limit, can be
cancelled (its process is ended), reports progress, and at most ``max_workers`` run at once;
the server ends every job when it stops.

A job is a module-level function named ``"package.module:function"``, called with picklable
arguments and a ``progress`` callable; it returns a picklable result. Progress is a dict; a job
that knows how far it is sends ``{"done": n, "of": N, "unit": ...}`` (``of`` None when it does
not know N), and the server adds the time so far and, from the rate, the time left
(``elapsed_s``, ``eta_s``).

**Fair slots.** Each job has an owner (a proven client id, an anonymous peer's address, or
``"server"``); one owner holds at most ``max(1, max_workers - 1)`` slots, waiting or running,
so that one client can never hold every worker. Beyond that, or when every slot stays busy for
``queue_wait_s``, :class:`JobsBusy` says why and when to try again (``retry_after_s``).

**Background jobs** (:class:`Background`): a job that outlives its request (a map, the
optimiser). ``start`` takes a slot first (so a refusal is still the request's answer), then runs
the job in a task; its state, progress and result are kept, bound to its owner, for a few
minutes after it ends.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import importlib.util
import logging
import math
import multiprocessing
import os
import secrets
import signal
import sys
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any, Literal

log = logging.getLogger("fintwin.jobs")
PRELOAD = [
    "app.worker_priority",
    "numpy",
    "scipy.signal",
    "scipy.optimize",
    "model",
    "model.stepper",
    "model.replay",
    "app.session.tracker",
    "app.calibrate",
]


class JobError(Exception):
    """The job's own error, named and explained (raised again in the server); ``status`` is the
    HTTP status the error answers with (``app.statuses.status_of``: a TrackError's 422), if any."""

    def __init__(self, kind: str, message: str, status: int | None = None) -> None:
        super().__init__(message)
        self.kind = kind
        self.status = status


class JobStopped(JobError):
    """The job's worker was stopped by a signal (SIGTERM, SIGINT: the server, or the machine,
    shutting down), not failed by its own error; ``signal`` names it."""

    def __init__(self, signal_name: str) -> None:
        super().__init__("JobStopped", f"the job was stopped ({signal_name}) before it ended")
        self.signal = signal_name


class JobTimeout(Exception):
    pass


class _Stopped(BaseException):
    """In a worker: a signal asked it to end (raised by its handler, reported to the server)."""


class JobsBusy(Exception):
    """No slot for this job now: ``reason`` is ``"yours"`` (the owner already holds its share)
    or ``"full"`` (every slot stayed busy for the queue's wait); ``retry_after_s`` is when a
    slot is likely free (the running jobs' own estimate where they have one)."""

    def __init__(self, message: str, reason: Literal["yours", "full"], retry_after_s: float) -> None:
        super().__init__(message)
        self.reason = reason
        self.retry_after_s = retry_after_s

    @property
    def retry_after(self) -> int:
        """Whole seconds, for a Retry-After header (1 at least)."""
        return max(1, min(3600, math.ceil(self.retry_after_s)))


RETRY_S = 5.0  # when nothing running knows how long it will take

# A job that compiles the model first (model.warmup) says so in its progress ("clock"): while it
# compiles its limit is COMPILE_LIMIT_S, and its own time limit counts from when it is done (a
# first map after an install was killed by its 10-minute limit while it compiled, then told to
# "ask for less")
CLOCK_COMPILING = "compiling"
CLOCK_RESTART = "restart"
COMPILE_LIMIT_S = 3600.0
STOPPED = "the compile of the model's kernels ahead of need was stopped ({why}): they compile when first needed"


def compile_first(parts: tuple[str, ...], progress: Callable[[Any], None] | None, **terms: Any) -> None:
    """In a job, before its work: ``model.warmup``'s ``parts`` compiled (a second once cached),
    each step said in the job's own terms (``terms``: its done, of, unit) with the stage and the
    clock (``CLOCK_COMPILING``, then ``CLOCK_RESTART``: its time limit counts from there)."""
    from model.warmup import warm_up

    def say(p: dict[str, Any]) -> None:
        if progress is not None:
            progress({**terms, "stage": p["stage"], "clock": p["clock"]})

    warm_up(parts, say)


def with_eta(info: Any, elapsed_s: float) -> dict[str, Any]:
    """A job's progress message with the time so far and, where it says n of N, the time left
    (from the rate so far: ``elapsed * (N - n) / n``)."""
    out = dict(info) if isinstance(info, dict) else {"info": info}
    out["elapsed_s"] = round(elapsed_s, 1)
    if "eta_s" not in out:
        done, of = out.get("done"), out.get("of")
        eta = None
        if isinstance(done, int | float) and isinstance(of, int | float) and of > 0 and done > 0:
            eta = max(0.0, elapsed_s * (of - done) / done)
        out["eta_s"] = None if eta is None else round(eta, 1)
    return out


@dataclass
class Slot:
    """A worker slot held by ``owner`` (from :meth:`Jobs.acquire`); released once."""

    jobs: Jobs
    owner: str | None
    started: float = field(default_factory=time.monotonic)
    progress: dict[str, Any] | None = None
    released: bool = False

    def release(self) -> None:
        if self.released:
            return
        self.released = True
        self.jobs._release(self)

    def eta_s(self) -> float | None:
        return None if self.progress is None else self.progress.get("eta_s")


def _child(conn: Connection, target: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
    from app.worker_priority import lower

    lower()  # forked from the forkserver, already low; spawned (no forkserver): now

    def stopped(signum: int, frame: Any) -> None:
        raise _Stopped(signal.Signals(signum).name)

    # a stop sent to the whole process group (Ctrl-C, a service manager's SIGTERM) reaches the
    # worker too, often before the server has cancelled its job: said as a stop, not a failure
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, stopped)
    try:
        module, _, name = target.partition(":")
        fn = getattr(importlib.import_module(module), name)

        def progress(info: Any) -> None:
            conn.send(("progress", info))

        result = fn(*args, progress=progress, **kwargs)
        conn.send(("ok", result))
    except _Stopped as exc:
        with contextlib.suppress(Exception):
            conn.send(("stopped", str(exc)))
    except BaseException as exc:  # report every failure; the parent decides
        with contextlib.suppress(Exception):  # the parent went away: nobody to tell
            from app.statuses import status_of

            conn.send(("error", (type(exc).__name__, str(exc), status_of(exc))))
    finally:
        conn.close()


class Jobs:
    def __init__(self, max_workers: int = 2, queue_wait_s: float = 5.0) -> None:
        methods = multiprocessing.get_all_start_methods()
        self._ctx = (
            multiprocessing.get_context("forkserver")
            if "forkserver" in methods
            else multiprocessing.get_context("spawn")
        )
        if "forkserver" in methods:
            self._ctx.set_forkserver_preload(_main_preload() + PRELOAD)
        self.max_workers = max_workers
        self.queue_wait_s = queue_wait_s
        self.per_owner = max(1, max_workers - 1)
        self._slots = asyncio.Semaphore(max_workers)
        self._running: set[BaseProcess] = set()
        self._held: list[Slot] = []  # slots acquired (running jobs)
        self._owned: dict[str, int] = {}  # owner -> slots held or waited for
        self.started = 0
        self.background = Background(self)

    async def acquire(self, owner: str | None = None) -> Slot:
        """A worker slot for ``owner`` (None: the server's own, unlimited share): at once if one
        is free, else within ``queue_wait_s``; JobsBusy otherwise."""
        if owner is not None:
            if self._owned.get(owner, 0) >= self.per_owner:
                mine = [s.eta_s() for s in self._held if s.owner == owner]
                known = [e for e in mine if e is not None]
                n = self.per_owner
                raise JobsBusy(
                    f"your own job{'s are' if n > 1 else ' is'} running ({n} at a time per client, so that "
                    "others get a worker too): wait for it, or cancel it",
                    "yours",
                    min(known) if known else RETRY_S,
                )
            self._owned[owner] = self._owned.get(owner, 0) + 1
        try:
            async with asyncio.timeout(self.queue_wait_s):
                await self._slots.acquire()
        except TimeoutError:
            self._disown(owner)
            known = [e for e in (s.eta_s() for s in self._held) if e is not None]
            raise JobsBusy(
                f"all {self.max_workers} worker slots are busy: try again in a moment",
                "full",
                min(known) if known else RETRY_S,
            ) from None
        except BaseException:
            self._disown(owner)
            raise
        slot = Slot(self, owner)
        self._held.append(slot)
        return slot

    def _disown(self, owner: str | None) -> None:
        if owner is not None:
            left = self._owned.get(owner, 0) - 1
            if left > 0:
                self._owned[owner] = left
            else:
                self._owned.pop(owner, None)

    def _release(self, slot: Slot) -> None:
        with contextlib.suppress(ValueError):
            self._held.remove(slot)
        self._disown(slot.owner)
        self._slots.release()

    async def warm_up(
        self, ready: Callable[[], bool] | None = None, wait_s: float = 300.0, target: str = "model.warmup:warm_up_job"
    ) -> None:
        """Start the forkserver now (it imports the model once), not on the first upload; then,
        once ``ready()`` (the live twin's own compile is done: it must not slow the robot's
        HELLO) or after ``wait_s``, compile the gait lab's and the fit's kernels in a worker
        (``model.warmup``: a second once cached, minutes on a fresh install), so that the first
        map or fit finds them made (``target``: that job). A stop at shutdown is said as one."""
        try:
            await self.run("app.jobs:nothing", timeout_s=60.0)
        except Exception as exc:  # a machine where it cannot: jobs still start, slower
            log.warning("worker processes could not be warmed up: %s", exc)
            return
        deadline = time.monotonic() + wait_s
        # ready() is a thread's event (the estimator's compile thread): polled, so that a server
        # stopping meanwhile cancels this at once (a thread waiting on it would hold the exit)
        while ready is not None and not ready() and time.monotonic() < deadline:  # noqa: ASYNC110
            await asyncio.sleep(0.5)
        t0 = time.monotonic()
        try:
            took = await self.run(target, timeout_s=COMPILE_LIMIT_S, owner="server")
        except JobStopped as exc:  # a shutdown's signal reached the worker before the server cancelled it
            log.warning(STOPPED.format(why=exc.signal))
            return
        except asyncio.CancelledError:
            log.warning(STOPPED.format(why="the server is stopping"))
            raise
        except Exception as exc:
            log.warning("the model's kernels could not be compiled ahead of need: %s", exc)
            return
        if took > 10.0:
            log.info(
                "compiled the gait lab's and the fit's kernels in %.0f s (once after an install)", time.monotonic() - t0
            )

    async def run(
        self,
        target: str,
        *args: Any,
        timeout_s: float = 60.0,
        on_progress: Callable[[Any], None] | None = None,
        owner: str | None = None,
        slot: Slot | None = None,
        **kwargs: Any,
    ) -> Any:
        """Run ``target(*args, progress=..., **kwargs)`` in a worker process; its result.

        The slot is ``slot`` (acquired before, released here) or one acquired for ``owner``:
        JobsBusy when the owner holds its share or every worker stays busy for
        ``queue_wait_s``; JobTimeout past ``timeout_s``; JobError for the job's own exception.
        ``on_progress`` gets each progress message with ``elapsed_s`` and ``eta_s``
        (:func:`with_eta`). Cancelling the awaiting task ends the worker at once."""
        if slot is None:
            slot = await self.acquire(owner)
        try:
            return await self._run(target, args, kwargs, timeout_s, on_progress, slot)
        finally:
            slot.release()

    async def _run(
        self,
        target: str,
        args: tuple[Any, ...],
        kwargs: dict[str, Any],
        timeout_s: float,
        on_progress: Callable[[Any], None] | None,
        slot: Slot,
    ) -> Any:
        loop = asyncio.get_running_loop()
        slot.started = time.monotonic()

        def progressed(value: Any) -> None:  # on the loop
            slot.progress = with_eta(value, time.monotonic() - slot.started)
            if on_progress is not None:
                on_progress(slot.progress)

        parent, child = self._ctx.Pipe(duplex=False)
        proc = self._ctx.Process(
            target=_child,
            args=(child, target, args, kwargs),
            daemon=True,
            name=f"fintwin-job-{target}",
        )
        proc.start()
        child.close()
        self.started += 1
        self._running.add(proc)
        deadline = time.monotonic() + timeout_s
        restarted = False
        stop = threading.Event()

        def wait() -> tuple[str, Any]:
            """On a thread: read the worker's messages until its answer (or the deadline)."""
            nonlocal deadline, restarted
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
                    clock = value.get("clock") if isinstance(value, dict) else None
                    if clock == CLOCK_COMPILING and not restarted:
                        deadline = max(deadline, time.monotonic() + COMPILE_LIMIT_S)
                    elif clock == CLOCK_RESTART and not restarted:
                        restarted = True  # its compile is done: the limit counts from here, once
                        deadline = time.monotonic() + timeout_s
                        slot.started = time.monotonic()
                    loop.call_soon_threadsafe(progressed, value)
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
        if kind == "stopped":
            raise JobStopped(value)
        raise JobError("WorkerDied", f"the worker process ended without an answer (exit code {proc.exitcode})")

    def _end(self, proc: BaseProcess) -> None:
        self._running.discard(proc)
        if proc.is_alive():
            proc.terminate()
            proc.join(1.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)

    def close(self) -> None:
        """End every running job (the server is stopping)."""
        self.background.close()
        for proc in tuple(self._running):
            self._end(proc)

    @property
    def running(self) -> int:
        return len(self._running)


JobState = Literal["running", "done", "failed", "cancelled"]


@dataclass
class Job:
    """A background job as its owner sees it (``GET /api/lab/jobs/{id}``)."""

    id: str
    kind: str
    owner: str
    started_wall: float
    state: JobState = "running"
    progress: dict[str, Any] | None = None
    result: Any = None
    error: dict[str, Any] | None = None  # {"status": the HTTP status it would have had, "msg": ...}
    ended_wall: float | None = None
    ended: float | None = None  # monotonic, for keeping it a while
    task: asyncio.Task[None] | None = None

    def to_dict(self, result: bool = True) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "kind": self.kind,
            "state": self.state,
            "progress": self.progress,
            "started_wall": self.started_wall,
            "ended_wall": self.ended_wall,
            "error": self.error,
        }
        if result:
            out["result"] = self.result
        return out


class Background:
    """Jobs that outlive their request: started with a slot already taken, kept (state,
    progress, result) for ``keep_s`` after they end, at most ``keep`` of them ended."""

    def __init__(self, jobs: Jobs, keep_s: float = 300.0, keep: int = 16) -> None:
        self.jobs = jobs
        self.keep_s = keep_s
        self.keep = keep
        self._jobs: OrderedDict[str, Job] = OrderedDict()

    async def start(
        self,
        owner: str,
        kind: str,
        target: str,
        *args: Any,
        timeout_s: float,
        error: Callable[[Exception], tuple[int, str]],
        total: dict[str, Any] | None = None,
    ) -> Job:
        """Take a slot for ``owner`` (JobsBusy: the request's answer), then run ``target`` in a
        task; ``error`` turns the job's failure into (status, message). ``total`` is the
        progress to show until the job's first report (``{"done": 0, "of": N, ...}``)."""
        self._forget()
        slot = await self.jobs.acquire(owner)
        job = Job(
            id=f"{kind}-{secrets.token_hex(6)}",
            kind=kind,
            owner=owner,
            started_wall=round(time.time(), 3),
            progress=with_eta(total, 0.0) if total is not None else None,
        )
        self._jobs[job.id] = job

        def progressed(info: dict[str, Any]) -> None:
            job.progress = info

        async def main() -> None:
            try:
                job.result = await self.jobs.run(target, *args, timeout_s=timeout_s, on_progress=progressed, slot=slot)
                job.state = "done"
                if job.progress is not None and job.progress.get("of"):
                    job.progress = {**job.progress, "done": job.progress["of"], "eta_s": 0.0}
            except asyncio.CancelledError:
                job.state = "cancelled"
            except Exception as exc:  # the job's own error, a timeout, a worker that died
                status, msg = error(exc)
                job.state, job.error = "failed", {"status": status, "msg": msg}
            finally:
                slot.release()  # run() released it, unless cancelled before it began
                job.ended_wall = round(time.time(), 3)
                job.ended = time.monotonic()
                if job.progress is not None:
                    job.progress = {**job.progress, "elapsed_s": round(job.ended_wall - job.started_wall, 1)}
                self._forget()

        job.task = asyncio.create_task(main(), name=f"job-{job.id}")
        return job

    def get(self, job_id: str) -> Job | None:
        self._forget()
        return self._jobs.get(job_id)

    def of(self, owner: str) -> list[Job]:
        self._forget()
        return [j for j in self._jobs.values() if j.owner == owner]

    def cancel(self, job: Job) -> bool:
        """End a running job's worker; False if it had ended already."""
        if job.state != "running" or job.task is None or job.task.done():
            return False
        job.task.cancel()
        return True

    async def cancelled(self, job: Job) -> None:
        """Wait until a cancelled job has ended (its worker is gone)."""
        if job.task is not None:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(asyncio.shield(job.task), 5.0)

    def drop(self, job: Job) -> None:
        self._jobs.pop(job.id, None)

    def _forget(self) -> None:
        """Ended jobs older than ``keep_s``, and the oldest beyond ``keep``."""
        now = time.monotonic()
        ended = [j for j in self._jobs.values() if j.ended is not None]
        for j in ended:
            if now - (j.ended or now) > self.keep_s:
                self._jobs.pop(j.id, None)
        ended = [j for j in self._jobs.values() if j.ended is not None]
        for j in ended[: max(0, len(ended) - self.keep)]:
            self._jobs.pop(j.id, None)

    def close(self) -> None:
        for j in self._jobs.values():
            if j.task is not None and not j.task.done():
                j.task.cancel()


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
