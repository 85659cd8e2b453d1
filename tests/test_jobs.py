"""Worker processes: below the server's priority, so that a fit or a map never delays the
live stream on a machine with few cores."""

from __future__ import annotations

import asyncio
import math
import os
import sys
import time

import pytest

from app.jobs import STOPPED, Jobs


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


# --- fair slots, progress as n of N, background jobs ---------------------------------------------
def counting(n: int, step_s: float, progress) -> int:
    """A job that takes n steps of step_s, saying n of N after each."""
    import time

    for i in range(n):
        time.sleep(step_s)
        progress({"done": i + 1, "of": n, "unit": "steps"})
    return n


def waiting(path: str, progress) -> str:
    """A job that runs until the file at ``path`` exists (the test decides when it ends)."""
    import time

    progress({"done": 0, "of": 1, "unit": "files"})
    while not os.path.exists(path):
        time.sleep(0.02)
    return "seen"


async def until(check, what: str, timeout_s: float = 60.0) -> None:
    """Poll ``check()`` until true (a deadline for a stuck test, never an upper bound on speed)."""
    deadline = asyncio.get_running_loop().time() + timeout_s
    while not check():
        assert asyncio.get_running_loop().time() < deadline, f"timed out waiting for {what}"
        await asyncio.sleep(0.02)


def test_one_owner_cannot_hold_every_slot_and_a_full_house_says_when_to_come_back(tmp_path):
    from app.jobs import JobsBusy

    release = tmp_path / "go"

    async def main() -> None:
        jobs = Jobs(max_workers=2, queue_wait_s=0.3)
        try:
            a = asyncio.create_task(jobs.run("test_jobs:waiting", str(release), owner="client:a"))
            await until(lambda: len(jobs._held) == 1, "a's job to take its slot")
            # a second job of a's own: refused at once, however long a's first runs
            with pytest.raises(JobsBusy) as mine:
                await jobs.run("test_jobs:counting", 1, 0.0, owner="client:a")
            assert mine.value.reason == "yours" and mine.value.retry_after >= 1 and "your own job" in str(mine.value)
            # another owner still gets the other slot
            b = asyncio.create_task(jobs.run("test_jobs:waiting", str(release), owner="peer:10.0.0.7"))
            await until(lambda: len(jobs._held) == 2, "b's job to take the other slot")
            # a third owner: every slot stays busy past the queue's wait
            with pytest.raises(JobsBusy) as full:
                await jobs.run("test_jobs:counting", 1, 0.0, owner="server")
            assert full.value.reason == "full" and full.value.retry_after >= 1 and "busy" in str(full.value)
            release.touch()
            assert await a == "seen" and await b == "seen"
            # slots and shares are given back: a runs again, twice in a row
            assert await jobs.run("test_jobs:counting", 2, 0.0, owner="client:a") == 2
            assert await jobs.run("test_jobs:counting", 1, 0.0, owner="client:a") == 1
            assert jobs._owned == {} and jobs._held == []
        finally:
            jobs.close()

    asyncio.run(main())


def test_progress_says_n_of_n_with_the_time_left():
    async def main() -> list[dict]:
        jobs = Jobs()
        seen: list[dict] = []
        try:
            assert await jobs.run("test_jobs:counting", 4, 0.05, on_progress=seen.append, owner="client:a") == 4
        finally:
            jobs.close()
        return seen

    seen = asyncio.run(main())
    assert [p["done"] for p in seen] == [1, 2, 3, 4] and all(p["of"] == 4 for p in seen)
    assert all(p["eta_s"] is not None and p["eta_s"] >= 0 and p["elapsed_s"] >= 0 for p in seen)
    assert seen[-1]["eta_s"] == 0


def test_a_background_job_is_kept_for_its_owner_and_a_cancel_ends_its_worker(tmp_path):
    from app.jobs import JobError

    def error(exc: Exception) -> tuple[int, str]:
        return (exc.status or 422) if isinstance(exc, JobError) else 503, str(exc)

    async def main() -> None:
        jobs = Jobs()
        try:
            bg = jobs.background
            job = await bg.start(
                "client:a",
                "count",
                "test_jobs:counting",
                3,
                0.05,
                timeout_s=60.0,
                error=error,
                total={"done": 0, "of": 3, "unit": "steps"},
            )
            assert job.state == "running" and job.progress["done"] == 0 and job.progress["of"] == 3
            await until(lambda: job.state != "running", "the job to end")
            assert job.state == "done" and job.result == 3 and job.progress["done"] == job.progress["of"] == 3
            assert bg.get(job.id) is job and bg.of("client:a") == [job] and bg.of("client:b") == []
            # a job that waits for ever, cancelled: its worker process is ended, its slot given back
            slow = await bg.start(
                "client:a", "wait", "test_jobs:waiting", str(tmp_path / "never"), timeout_s=60.0, error=error
            )
            await until(lambda: jobs.running == 1, "its worker to start")
            assert bg.cancel(slow)
            await bg.cancelled(slow)
            assert slow.state == "cancelled" and jobs.running == 0 and jobs._owned == {}
            # the job's own error, with the status it would have had
            bad = await bg.start("client:a", "count", "test_jobs:counting", "x", 0.0, timeout_s=60.0, error=error)
            await until(lambda: bad.state != "running", "the bad job to end")
            assert bad.state == "failed" and bad.error["status"] == 422 and "str" in bad.error["msg"]
        finally:
            jobs.close()

    asyncio.run(main())


def test_ended_jobs_are_kept_a_while_and_only_so_many():
    from app.jobs import Background

    async def main() -> None:
        jobs = Jobs()
        try:
            bg = Background(jobs, keep_s=60.0, keep=2)
            done = []
            for _ in range(3):
                j = await bg.start(
                    "client:a", "count", "test_jobs:counting", 1, 0.0, timeout_s=60.0, error=lambda exc: (422, str(exc))
                )
                await until(lambda j=j: j.state == "done", "a job")
                done.append(j)
            assert [bg.get(j.id) for j in done] == [None, done[1], done[2]]
            bg.keep_s = 0.0
            await asyncio.sleep(0.01)
            assert bg.get(done[2].id) is None
        finally:
            jobs.close()

    asyncio.run(main())


# --- a compile first: the job's own time limit counts from when it is done -----------------------
def compiling_then(path: str, compiled: bool, progress) -> str:
    """A job that "compiles" until the file at ``path`` exists (saying so when ``compiled``:
    model.warmup's progress), then works for 0.3 s: past a 1 s limit only by its compile."""
    import time

    if compiled:
        progress({"done": 0, "of": 1, "stage": "compiling", "clock": "compiling"})
    while not os.path.exists(path):
        time.sleep(0.02)
    if compiled:
        progress({"done": 1, "of": 1, "stage": "compiled", "clock": "restart"})
    time.sleep(0.3)
    return "done"


def test_a_compile_the_job_announces_does_not_count_against_its_time_limit(tmp_path):
    """A first map after an install spent its whole 10-minute limit compiling and was stopped
    ("ask for less"): a job that says it compiles gets its limit counted from when it is done;
    the same job saying nothing is stopped at its limit, and so is one whose work after the
    compile overruns (the limit restarts once)."""
    from app.jobs import JobTimeout

    async def main() -> None:
        jobs = Jobs()
        try:
            # the limit is judged against a control: a job that does nothing, start to answer (a
            # worker process starts and imports; seconds on a machine whose cores are busy)
            t0 = time.monotonic()
            await jobs.run("test_jobs:counting", 0, 0.0, timeout_s=120.0, owner="client:control")
            limit = 1.0 + 4 * (time.monotonic() - t0)
            for compiled in (True, False):
                release = tmp_path / f"compiled-{compiled}"
                task = asyncio.create_task(
                    jobs.run(
                        "test_jobs:compiling_then", str(release), compiled, timeout_s=limit, owner=f"client:{compiled}"
                    )
                )
                await asyncio.sleep(limit + 0.5)  # the compile outlasts the job's own limit
                release.touch()
                if compiled:
                    assert await task == "done"
                else:
                    with pytest.raises(JobTimeout):
                        await task
            with pytest.raises(JobTimeout):  # after the compile, the limit holds
                (tmp_path / "late").touch()
                await jobs.run(
                    "test_jobs:counting", math.ceil((limit + 1.0) / 0.25), 0.25, timeout_s=limit, owner="client:late"
                )
        finally:
            jobs.close()

    asyncio.run(main())


def test_the_warm_up_job_compiles_every_part_and_says_so():
    seen: list = []

    async def main():
        jobs = Jobs()
        try:
            return await jobs.run("model.warmup:warm_up_job", timeout_s=600.0, on_progress=seen.append)
        finally:
            jobs.close()

    took = asyncio.run(main())
    assert took >= 0.0
    stages = [p["stage"] for p in seen]
    assert stages[-1] == "compiled" and seen[-1]["clock"] == "restart"
    assert sum("compiling" in s for s in stages) == 4 and all(p["of"] == 4 for p in seen)


def test_a_warm_up_ended_by_a_shutdown_says_it_was_stopped_not_that_it_failed(caplog):
    """A stop sent to the whole process group (Ctrl-C, a service manager's SIGTERM) reaches the
    compiling worker before the server cancels the warm-up (it said "could not be compiled ...:
    the worker process ended without an answer (exit code 255)"); the server's own cancel at
    shutdown, too, is said as a stop."""
    import signal

    said = lambda: [r.getMessage() for r in caplog.records if r.name == "fintwin.jobs"]  # noqa: E731

    async def main():
        jobs = Jobs()
        try:
            for stop in ("SIGTERM", "cancel"):
                caplog.clear()
                task = asyncio.create_task(jobs.warm_up(target="test_jobs:waiting_for", wait_s=0.0))
                # its first progress: the worker is past its signal handlers' setting
                await until(lambda: any(s.progress for s in jobs._held), what="the job's first progress")
                if stop == "SIGTERM":
                    (proc,) = tuple(jobs._running)
                    os.kill(proc.pid, signal.SIGTERM)
                    await asyncio.wait_for(task, 30)
                    assert said() == [STOPPED.format(why="SIGTERM")]
                else:
                    task.cancel()
                    with pytest.raises(asyncio.CancelledError):
                        await task
                    assert said() == [STOPPED.format(why="the server is stopping")]
                assert jobs.running == 0
        finally:
            jobs.close()

    with caplog.at_level("INFO", logger="fintwin.jobs"):
        asyncio.run(main())


def waiting_for(progress) -> None:
    """A job that runs until it is stopped: it waits for a signal (the worker's handlers of
    SIGTERM and SIGINT end it), with no time of its own."""
    import signal

    progress({"done": 0, "of": 1, "unit": "files"})
    while True:
        signal.pause()
