"""Fault injection: whatever the link does, STOP answers within 1 s, and the link comes back
whole (docs/security.md, "The link's fault model").

Each transport (a TCP robot behind ``socket://``, a real serial device on a pty, the
simulated robot) is cut in the middle of one of the robot's lines, while the host reads, and
while the host writes a command; STOP is pressed at that moment, and again once the robot is
back. Every STOP must answer within 1 s, acked or with an error that says the robot is in, or
will reach, its failsafe; after the fault the link must carry commands again (a STOP acked),
with both of its threads alive. ``FINTWIN_FAULT_RUNS`` sets the runs per case (3 in the suite;
20 for the figures in docs/security.md).
"""

from __future__ import annotations

import asyncio
import os
import time

import httpx
import pytest
from fakes import PtyRobot, TcpRobot
from helpers import Serve, until, wait_for

from app.link.link import STOP_ANSWER_S, CommandResult, Link, LinkDown, LinkError
from app.link.messages import PingCommand
from model import Gait

RUNS = int(os.environ.get("FINTWIN_FAULT_RUNS", "3"))
ANSWER_S = 1.0  # the promise: POST /api/stop answers within a second


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 240))


async def press_stop(link: Link) -> tuple[float, CommandResult | LinkError]:
    t = time.monotonic()
    try:
        outcome: CommandResult | LinkError = await link.stop_fins()
    except LinkError as exc:
        outcome = exc
    return time.monotonic() - t, outcome


ANSWERS: list[float] = []  # every STOP's answer time in this process (printed with -s)


def judge(took: float, outcome: CommandResult | LinkError, case: str) -> None:
    ANSWERS.append(took)
    assert took < ANSWER_S, f"{case}: STOP answered after {took:.3f} s"
    if isinstance(outcome, LinkError):
        assert "failsafe" in str(outcome), f"{case}: STOP failed without saying what the robot does: {outcome}"
    else:
        assert outcome.ack.ok


async def swimming(link: Link) -> None:
    """The link is up and carries commands, and a gait runs (so the keep-alive pings)."""
    await until(lambda: link.state == "up" and link.commands_flow, 15, "the link to be up")
    for _ in range(20):
        try:
            await link.gait(Gait())
            return
        except LinkError:  # the robot may drop again just as it came back
            await until(lambda: link.state == "up", 15, "the link to be up")
    raise AssertionError("no gait was acked after the link came back")


async def back_whole(link: Link, case: str, limit_s: float = 15.0) -> None:
    """After the fault: a STOP acked (the link carries commands), each try answered in time."""
    deadline = time.monotonic() + limit_s
    while True:
        took, outcome = await press_stop(link)
        judge(took, outcome, case + ", on the way back")
        if isinstance(outcome, CommandResult):
            break
        assert time.monotonic() < deadline, f"{case}: the link never carried a STOP again ({outcome})"
        await asyncio.sleep(0.05)
    assert all(t.is_alive() for t in link._threads), f"{case}: a link thread died"


@pytest.mark.parametrize("mode", ["line", "read", "write"])
def test_socket_robot_dropping_mid_line_read_and_write(mode):
    robot = TcpRobot().start()

    async def scenario():
        link = Link(robot.url, sink=lambda batch: None)
        await link.start()
        answers = []
        for i in range(RUNS):
            await swimming(link)
            robot.drop(mode, away_s=0.3 + 0.1 * (i % 3))
            if mode == "write":  # the STOP is the host's write that the drop cuts
                took, outcome = await press_stop(link)
            else:
                assert await asyncio.to_thread(robot.cut.wait, 10), "the fault never happened"
                took, outcome = await press_stop(link)
            judge(took, outcome, f"{mode}, run {i}")
            answers.append(took)
            await back_whole(link, f"{mode}, run {i}")
        await link.stop()
        return answers, link

    try:
        answers, link = run(scenario())
    finally:
        robot.stop()
    assert robot.connections >= RUNS + 1, "the robot was never dropped"
    assert max(answers) < ANSWER_S


@pytest.mark.parametrize("mode", ["line", "read", "write"])
def test_serial_port_going_away_mid_line_read_and_write(tmp_path, mode):
    robot = PtyRobot(tmp_path)
    robot.start()

    async def scenario():
        link = Link(f"serial://{robot.path}?baud=115200", sink=lambda batch: None)
        await link.start()
        for i in range(RUNS):
            await swimming(link)
            if mode == "read":
                robot.stop()
                took, outcome = await press_stop(link)
            else:
                robot.fault = mode
                if mode == "write":
                    stop = asyncio.ensure_future(press_stop(link))
                    assert await asyncio.to_thread(robot.cut.wait, 10), "the fault never happened"
                    await asyncio.to_thread(robot.stop)  # the port goes away mid-command
                    took, outcome = await stop
                else:
                    assert await asyncio.to_thread(robot.cut.wait, 10), "the fault never happened"
                    await asyncio.to_thread(robot.stop)
                    took, outcome = await press_stop(link)
            judge(took, outcome, f"{mode}, run {i}")
            await asyncio.sleep(0.2)
            robot.start()
            await back_whole(link, f"{mode}, run {i}")
        await link.stop()

    try:
        run(scenario())
    finally:
        robot.stop()


def test_simulated_robot_out_of_reach_in_a_drop_out():
    """sim:// in a drop-out window (robot time) is out of reach, as a robot that swam out of
    the radio's range: its port fails and cannot be reopened until the window ends. A STOP
    pressed then answers at once that the robot is in or will reach its failsafe, and it does:
    the robot reports FAILSAFE when it is back."""
    windows = [(3.0 + 7.0 * i, 2.0) for i in range(RUNS)]
    url = "sim://?seed=5&dropout=" + ",".join(f"{a:g}:{d:g}" for a, d in windows)

    async def scenario():
        link = Link(url, sink=lambda batch: None)
        await link.start()
        for i in range(len(windows)):
            await swimming(link)
            await until(lambda: link.state != "up", 20, "the drop-out")
            took, outcome = await press_stop(link)
            judge(took, outcome, f"drop-out {i}")
            assert isinstance(outcome, LinkError), "a STOP to a robot out of reach cannot be acked"
            await until(lambda: link.state == "up" and link.robot_state is not None, 20, "the robot back")
            await until(lambda: link.robot_state == "FAILSAFE", 5, "the robot's report of its failsafe")
            await back_whole(link, f"drop-out {i}")
        await link.stop()

    run(scenario())


def raise_once(obj, name: str, exc: Exception) -> None:
    """The next call of ``obj.name`` raises ``exc``; the ones after it are the real method."""
    real = getattr(obj, name)

    def broken(*args):
        setattr(obj, name, real)
        raise exc

    setattr(obj, name, broken)


def swimming_on_a_tcp_robot(then) -> Link:
    """A link to a TCP robot, swimming; ``then(link)`` (a coroutine) injects the fault and
    judges it; the link is stopped and returned."""
    robot = TcpRobot().start()

    async def scenario():
        link = Link(robot.url, sink=lambda batch: None)
        await link.start()
        await swimming(link)
        await then(link)
        await link.stop()
        return link

    try:
        return run(scenario())
    finally:
        robot.stop()


def test_a_writer_that_raises_anything_takes_the_link_down_and_it_comes_back():
    """The bug of issue 18: pyserial's socket write raised TypeError, the writer thread died,
    and every command after it waited for ever. Here the port's write raises TypeError once."""

    async def fault(link):
        raise_once(link._port, "write", TypeError("'NoneType' object has no attribute 'send'"))
        took, outcome = await press_stop(link)
        judge(took, outcome, "a writer fault")
        assert isinstance(outcome, LinkDown) and "TypeError" in str(outcome)
        await back_whole(link, "a writer fault")

    link = swimming_on_a_tcp_robot(fault)
    assert link.stats.reconnects >= 1


def test_a_reader_that_raises_anything_is_restarted():
    """An exception anywhere in the reader (here: the decoder, once) is caught by its
    supervisor: logged, the link goes down and reconnects, and never stays half alive."""

    async def fault(link):
        raise_once(link._decoder, "feed", RuntimeError("a decoder bug"))
        await until(lambda: link.thread_faults >= 1, 5, "the fault to be caught")
        await back_whole(link, "a reader fault")

    link = swimming_on_a_tcp_robot(fault)
    assert link.thread_faults == 1 and link.stats.reconnects >= 1


def test_the_keepalive_stops_while_commands_do_not_flow(tmp_path):
    """A robot that hears the host but whose ACKs never arrive: after two ACK time-outs the
    host stops pinging (so the robot's failsafe takes over), and pings again after an ACK."""
    robot = PtyRobot(tmp_path)
    robot.start()

    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None, ack_timeout_s=0.3)
        await link.start()
        await swimming(link)
        robot.answer = False
        await until(lambda: not link.commands_flow, 10, "the host to see that commands do not flow")
        quiet_from = time.monotonic()
        await asyncio.sleep(1.2)  # longer than three keep-alive periods
        pings_while_broken = [t for t, m in robot.host_lines if isinstance(m, PingCommand) and t > quiet_from]
        robot.answer = True
        await link.ping()  # an ACK: commands flow again
        resumed = time.monotonic()
        await until(
            lambda: any(isinstance(m, PingCommand) and t > resumed + 0.05 for t, m in robot.host_lines),
            5,
            "the keep-alive to resume",
        )
        await link.stop()
        return pings_while_broken

    try:
        assert run(scenario()) == []
    finally:
        robot.stop()


def test_post_stop_answers_within_a_second_while_the_robot_is_away(tmp_path):
    """From outside: the real server on a TCP robot that drops for 3 s; POST /api/stop answers
    within a second every time (503 with the failsafe while it is away, 200 once it is back)."""
    robot = TcpRobot().start()
    try:
        with Serve("--link", robot.url, "--no-viser", data_dir=tmp_path) as s:
            api = httpx.Client(base_url=s.url, timeout=10)
            wait_for(lambda: api.get("/api/link").json()["state"] == "up", 30, "the link to come up")
            # swimming (a busy host may miss an ACK: send again until one is acked)
            wait_for(lambda: api.put("/api/gait", json={}).status_code == 200, 30, "a gait acked")
            robot.drop("read", away_s=3.0)
            assert robot.cut.wait(10)
            codes = []
            while time.monotonic() < robot.away_until and len(codes) < 60:  # STOP pressed while it is away
                t = time.monotonic()
                r = api.post("/api/stop")
                took = time.monotonic() - t
                assert took < ANSWER_S, f"POST /api/stop took {took:.2f} s ({r.status_code})"
                codes.append(r.status_code)
                if r.status_code != 200:
                    assert "failsafe" in r.json()["detail"]["msg"]
            assert any(c in (503, 504) for c in codes)
            wait_for(
                lambda: api.post("/api/stop").status_code == 200,
                20,
                "STOP acked after the robot came back",
                interval=0.1,
            )
    finally:
        robot.stop()


def test_the_stop_budget_leaves_room_for_a_busy_loop():
    assert STOP_ANSWER_S <= 0.8 < ANSWER_S


def teardown_module() -> None:
    if ANSWERS:
        a = sorted(ANSWERS)
        print(
            f"\nSTOP answers: {len(a)}, median {a[len(a) // 2] * 1000:.0f} ms, "
            f"p99 {a[int(0.99 * (len(a) - 1))] * 1000:.0f} ms, max {a[-1] * 1000:.0f} ms"
        )
