"""The link over a real serial device (a pty), and over the simulated robot."""

import asyncio
import itertools
import time

import pytest
from fakes import PtyRobot
from helpers import until

from app.link.codec import frame
from app.link.link import CommandInvalid, CommandRejected, CommandTimeout, Link, LinkDown, LinkEvent, LinkReadOnly
from app.link.messages import Ack, GaitCommand, Imu, PingCommand, StopCommand
from app.link.url import LinkUrlError, parse
from model import DEG, Gait, Servo, Servos


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


@pytest.fixture
def robot(tmp_path):
    r = PtyRobot(tmp_path)
    r.start()
    yield r
    r.stop()


def test_port_goes_away_and_comes_back_and_the_consumer_sees_the_gap(robot):
    async def scenario():
        got = []
        link = Link(f"serial://{robot.path}?baud=115200", sink=got.extend)
        await link.start()
        imus = lambda: [m for m in got if isinstance(m, Imu)]  # noqa: E731
        await until(lambda: len(imus()) >= 20, what="IMU lines")
        assert link.state == "up"
        robot.stop()
        await until(lambda: link.state == "down", what="the link to go down")
        n_before = len(imus())
        await asyncio.sleep(0.3)  # a while with no port at all: retries fail
        assert link.state == "down"
        robot.start()
        await until(lambda: len(imus()) > n_before + 20, what="IMU lines after the port came back")
        await link.stop()
        return got, link

    got, link = run(scenario())
    states = [e.state for e in got if isinstance(e, LinkEvent)]
    assert states[:3] == ["up", "down", "up"]
    assert link.states[:4] == ["connecting", "up", "down", "up"]
    assert link.stats.reconnects == 1
    # the consumer sees the gap: a down event between two runs of samples
    i_down = next(i for i, e in enumerate(got) if isinstance(e, LinkEvent) and e.state == "down")
    assert any(isinstance(m, Imu) for m in got[:i_down]) and any(isinstance(m, Imu) for m in got[i_down:])


def test_every_refused_command_sends_no_byte(robot):
    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None)
        await link.start()
        await until(lambda: link.state == "up", what="the link")
        await until(lambda: len(robot.received) > 0, what="the HELLO request")
        sent = bytes(robot.received)
        bad = [Gait(freq_hz=3.0), Gait(gamma1_rad=90 * DEG, scale_left=1.2)]
        fields = []
        for g in bad[:2]:
            with pytest.raises(CommandInvalid) as err:
                await link.gait(g)
            fields.append(err.value.field)
        with pytest.raises(CommandInvalid) as err:
            await link.pose([0, 100 * DEG, 0, 0, 0, 0])
        fields.append(err.value.field)
        with pytest.raises(CommandInvalid) as err:
            await link.pose([0, 0, 0])
        fields.append(err.value.field)
        # nothing went out: the next line the robot receives is this PING
        await link.ping()
        assert bytes(robot.received)[len(sent) :].startswith(b"$PING,")
        await link.stop()
        return fields

    assert run(scenario()) == ["Gait.freq_hz", "Gait.scale_left", "pose.L2", "pose"]


def test_commands_are_acked_and_paced_one_at_a_time(robot):
    robot.ack_delay_s = 0.03

    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None)
        await link.start()
        await until(lambda: link.state == "up", what="the link")
        results = await asyncio.gather(*(link.ping() for _ in range(5)), link.gait(Gait()))
        await link.stop()
        return results, link

    results, link = run(scenario())
    assert [type(r.command) for r in results] == [PingCommand] * 5 + [GaitCommand]
    assert all(r.ack.ok and r.rtt_s > 0.02 for r in results)
    cmds = [t for t, m in robot.host_lines if isinstance(m, (PingCommand, GaitCommand))]
    gaps = [b - a for a, b in zip(cmds, cmds[1:], strict=False)]
    assert min(gaps) >= 0.025  # each waited for the previous ACK (30 ms away)
    assert link.stats.snapshot()["rtt_ms"] > 20


def test_stop_does_not_wait_behind_other_commands(robot):
    robot.ack_delay_s = 0.2

    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None)
        await link.start()
        await until(lambda: link.state == "up", what="the link")
        slow = asyncio.ensure_future(link.ping())
        await asyncio.sleep(0.02)
        t = time.monotonic()
        stop = asyncio.ensure_future(link.stop_fins())
        await until(lambda: any(isinstance(m, StopCommand) for _, m in robot.host_lines), 2, "STOP on the wire")
        on_wire = time.monotonic() - t
        await asyncio.gather(slow, stop)
        await link.stop()
        return on_wire

    assert run(scenario()) < 0.15


def test_a_missing_ack_is_reported_as_a_timeout(robot):
    robot.answer = False

    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None, ack_timeout_s=0.3)
        await link.start()
        await until(lambda: link.state == "up", what="the link")
        t = time.monotonic()
        with pytest.raises(CommandTimeout, match="no ACK for PING"):
            await link.ping()
        took = time.monotonic() - t
        await link.stop()
        return took, link.stats.acks_timed_out

    took, timed_out = run(scenario())
    assert 0.25 < took < 1.0 and timed_out == 1


def test_keepalive_pings_while_a_gait_runs(robot):
    async def scenario():
        link = Link(f"serial://{robot.path}", sink=lambda batch: None)
        await link.start()
        await until(lambda: link.state == "up", what="the link")
        await link.gait(Gait())
        t0 = time.monotonic()
        await asyncio.sleep(1.6)
        await link.stop()
        return [t - t0 for t, m in robot.host_lines if isinstance(m, PingCommand) and t > t0]

    pings = run(scenario())
    assert len(pings) >= 3
    assert max(b - a for a, b in itertools.pairwise([0.0, *pings])) <= 0.5


def test_commands_on_a_down_link_fail_at_once(tmp_path):
    async def scenario():
        link = Link(f"serial://{tmp_path}/nothing-here", sink=lambda batch: None)
        await link.start()
        await until(lambda: link.state == "down" or "cannot open" in link.stats.last_error, what="the failure")
        with pytest.raises(LinkDown, match="cannot open"):
            await link.ping()
        await link.stop()

    run(scenario())


def test_csv_links_are_read_only(robot):
    async def scenario():
        link = Link(f"serial://{robot.path}?format=csv&cols=ax,ay,az", sink=lambda batch: None)
        await link.start()
        with pytest.raises(LinkReadOnly, match="read"):
            await link.gait(Gait())
        assert link.status()["read_only"] is True
        await link.stop()

    run(scenario())


def test_the_simulated_robot_refuses_bad_commands_with_a_reason():
    async def scenario():
        got = []
        link = Link("sim://?seed=11&realtime=0", sink=got.extend)
        await link.start(require_open=True)
        await until(lambda: link.state == "up", what="the link")
        await link.raw(frame("GAIT,77,1000,300,900,0,900,900,0,1000,1000,0"))  # tr_pwr + tr_rec > 1
        await until(lambda: any(isinstance(m, Ack) and m.seq == 77 for m in got), what="the ERR")
        # a host whose servo calibration is looser than the robot's: only the robot can refuse
        link.servos = Servos(
            left=(Servo(), Servo(min_deg=-120, max_deg=120), Servo()),
            right=(Servo(), Servo(min_deg=-120, max_deg=120), Servo()),
        )
        with pytest.raises(CommandRejected) as err:
            await link.gait(Gait(gamma0_rad=-60 * DEG, gamma1_rad=60 * DEG, scale_left=1.5, scale_right=1.5))
        ok = await link.gait(Gait())
        await link.stop()
        return next(m for m in got if isinstance(m, Ack) and m.seq == 77), err.value, ok

    refused, rejected, ok = run(scenario())
    assert not refused.ok and refused.reason == "range:tr_rec"
    assert rejected.reason == "limits:gamma1" and isinstance(rejected.command, GaitCommand)
    assert ok.ack.ok


@pytest.mark.parametrize(
    "url, kind, target",
    [
        ("sim://", "sim", "sim://?baud=57600"),
        ("", "sim", "sim://?baud=57600"),
        ("serial:///dev/rfcomm0?baud=57600", "serial", "/dev/rfcomm0"),
        ("/dev/ttyUSB0", "serial", "/dev/ttyUSB0"),
        ("socket://127.0.0.1:7000", "pyserial", "socket://127.0.0.1:7000"),
        ("loop://?baud=9600", "pyserial", "loop://"),
        ("rfc2217://host:2217", "pyserial", "rfc2217://host:2217"),
    ],
)
def test_link_urls(url, kind, target):
    u = parse(url)
    assert (u.kind, u.target) == (kind, target)


@pytest.mark.parametrize(
    "url, says",
    [
        ("serial:///dev/rfcomm0?baud=12345", "baud=12345"),
        ("bluetooth", "not a link URL"),
        ("serial://nowhere", "name a device"),
        ("sim://?format=xml", "format='xml'"),
        ("sim://?format=csv", "needs cols"),
        ("serial:///dev/x?format=csv&cols=t_ms,ax&accel=furlongs", "accel='furlongs'"),
    ],
)
def test_bad_link_urls_say_why(url, says):
    with pytest.raises(LinkUrlError, match=says.replace("(", r"\(").replace("?", r"\?")):
        parse(url)


def test_a_robot_behind_a_tcp_socket_via_pyserials_socket_url():
    import socket
    import threading

    from app.link.codec import Decoder, encode
    from app.link.messages import Hello

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    port = server.getsockname()[1]
    stop = threading.Event()

    def robot():  # a minimal robot: HELLO, IMU at 100 Hz, ACKs
        conn, _ = server.accept()
        conn.settimeout(0.01)
        dec, t = Decoder(), 0
        conn.sendall(encode(Hello("tcp-robot", 1, 100)))
        while not stop.is_set():
            t += 10
            try:
                conn.sendall(encode(Imu(t, 0, None, 0, 0, 9.81, 0, 0, 0)))
                for m in dec.feed(conn.recv(4096)):
                    if isinstance(m, PingCommand):
                        conn.sendall(encode(Ack(m.seq, True, t, 0, "")))
            except (TimeoutError, BlockingIOError):
                pass
            except OSError:  # the host closed the connection: the test is over
                break
            time.sleep(0.01)
        conn.close()

    threading.Thread(target=robot, daemon=True).start()

    async def scenario():
        got = []
        link = Link(f"socket://127.0.0.1:{port}", sink=got.extend)
        await link.start(require_open=True)
        await until(lambda: sum(isinstance(m, Imu) for m in got) > 20, what="IMU over TCP")
        ack = await link.ping()
        await link.stop()
        return link, ack

    link, ack = run(scenario())
    stop.set()
    server.close()
    assert link.hello.firmware == "tcp-robot" and ack.ack.ok and link.url.kind == "pyserial"
