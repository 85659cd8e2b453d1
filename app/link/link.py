"""The robot link: one connection to one robot, by URL.

Two threads, so that nothing here can block the asyncio loop:

- the reader opens the port (and reopens it, with backoff, when it goes away), reads in
  chunks (``read(in_waiting or 1)``), decodes, updates the statistics, resolves the ACK of
  each command and hands every message, with the link's state changes in order, to the
  loop in one ``call_soon_threadsafe`` per chunk;
- the writer sends commands one at a time (the firmware's 64-byte receive buffer overflows
  if commands come back to back: a command waits until the previous one is acked or timed
  out, except STOP, which never waits), and sends ``$PING`` while a gait runs, so that the
  robot hears the host at least every 0.5 s of wall or robot time, whichever is shorter.

Commands are validated before anything is written: a bad value raises CommandInvalid and no
byte reaches the robot.
"""

from __future__ import annotations

import asyncio
import itertools
import queue
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from serial import SerialException

from app.link.codec import Decoder, EncodeError, encode, on_the_wire
from app.link.csvcodec import CsvDecoder
from app.link.messages import (
    Ack,
    Command,
    GaitCommand,
    Hello,
    HelloRequest,
    Imu,
    PingCommand,
    PoseCommand,
    Status,
    StopCommand,
)
from app.link.stats import LinkStats
from app.link.transport import open_port
from app.link.url import LinkUrl, parse
from model import FishParams, Gait, ParameterError, Servos
from model.servos import check_gait, check_pose

STATES = ("connecting", "up", "stale", "down", "stopped")
BACKLOG_BATCHES = 8         # undelivered batches before the reader waits for the consumer
BACKLOG_WAIT_S = 0.2        # ... for at most this long (a real port's buffer must not overflow)


class LinkError(Exception):
    """A command could not be carried out; the message says why."""


class LinkDown(LinkError):
    pass


class LinkReadOnly(LinkError):
    pass


class CommandInvalid(LinkError):
    """A command value is out of range; ``field`` names it (as the model does: ``Gait.freq_hz``,
    ``pose.L2``), ``value`` is the value at fault. Nothing was sent."""

    def __init__(self, field: str, message: str, value: object = None) -> None:
        super().__init__(message)
        self.field = field
        self.value = value


class CommandRejected(LinkError):
    """The robot answered ERR; ``reason`` is its reason."""

    def __init__(self, ack: Ack, command: Command) -> None:
        super().__init__(f"the robot refused the command: {ack.reason}")
        self.ack = ack
        self.reason = ack.reason
        self.command = command


class CommandTimeout(LinkError):
    pass


@dataclass(frozen=True)
class LinkEvent:
    """A change of the link's state, delivered in order with the messages."""

    state: str
    wall_s: float
    detail: str = ""


@dataclass(frozen=True)
class CommandResult:
    command: Command
    ack: Ack
    rtt_s: float


@dataclass(order=True)
class _Outgoing:
    priority: int
    order: int
    seq: int = field(compare=False)
    line: bytes = field(compare=False)
    command: Command = field(compare=False)
    future: asyncio.Future | None = field(compare=False, default=None)


@dataclass
class _Pending:
    out: _Outgoing
    sent_wall: float


Sink = Callable[[list], None]


class Link:
    def __init__(self, url: str | LinkUrl | None = None, *, sink: Sink | None = None,
                 servos: Servos | None = None, ack_timeout_s: float = 1.0, keepalive_s: float = 0.4,
                 stale_after_s: float = 2.0, on_bytes: Callable[[bytes], None] | None = None) -> None:
        self.url = url if isinstance(url, LinkUrl) else parse(url)
        self.servos = servos or FishParams().servos
        self.ack_timeout_s = ack_timeout_s
        self.keepalive_s = keepalive_s
        self.stale_after_s = stale_after_s
        self.stats = LinkStats(self.url.baud)
        self.state = "connecting"
        self.states: list[str] = ["connecting"]
        self.hello: Hello | None = None
        self.robot_state: str | None = None
        self.robot_t_s: float | None = None
        self._sink = sink
        self._on_bytes = on_bytes
        self._queue: asyncio.Queue | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._port = None
        self._port_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._stopping = threading.Event()
        self._out: queue.PriorityQueue[_Outgoing] = queue.PriorityQueue()
        self._order = itertools.count()
        self._seq = itertools.count(1)
        self._cv = threading.Condition()
        self._inflight: dict[int, _Pending] = {}
        self._gait_acked = False          # the host sent a gait and has not stopped it since
        self._imu_phase: float | None = None
        self._last_sent_wall = 0.0
        self._last_sent_robot: float | None = None
        self._ping_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._backlog = threading.BoundedSemaphore(BACKLOG_BATCHES)
        self._opened_once = False
        self._opened_wall = 0.0
        self._decoder: Decoder | CsvDecoder = Decoder() if self.url.csv is None else CsvDecoder(self.url.csv)

    # --- life cycle -----------------------------------------------------------------------
    @property
    def read_only(self) -> bool:
        return self.url.read_only

    async def start(self, *, require_open: bool = False) -> None:
        """Start the reader and writer. With ``require_open`` the first open must succeed
        (LinkDown otherwise); without, the link keeps trying in the background."""
        self._loop = asyncio.get_running_loop()
        if self._sink is None:
            self._queue = asyncio.Queue()
        if require_open:
            await asyncio.to_thread(self._open)
        self._threads = [threading.Thread(target=self._reader, name="link-reader", daemon=True),
                         threading.Thread(target=self._writer, name="link-writer", daemon=True)]
        for t in self._threads:
            t.start()

    async def stop(self) -> None:
        self._stopping.set()
        self._out.put(_Outgoing(-1, next(self._order), 0, b"", PingCommand(0)))
        for t in self._threads:
            await asyncio.to_thread(t.join, 2.0)
        self._close_port()
        with self._cv:
            pending = list(self._inflight.values())
            self._inflight.clear()
        for p in pending:
            self._resolve(p.out.future, LinkDown("the link was stopped"))
        while not self._out.empty():
            self._resolve(self._out.get_nowait().future, LinkDown("the link was stopped"))
        self._set_state("stopped", "")

    # --- commands -----------------------------------------------------------------------
    def wire_gait(self, gait: Gait) -> Gait:
        """The gait as the robot will run it (rounded to the wire's units), after the one check
        that it keeps every servo within its limits and speed; CommandInvalid otherwise."""
        try:
            check_gait(gait, self.servos)
            return on_the_wire(gait)
        except ParameterError as exc:
            raise CommandInvalid(exc.field, exc.allowed, exc.value) from None
        except EncodeError as exc:
            raise CommandInvalid("Gait", str(exc)) from None

    async def gait(self, gait: Gait) -> CommandResult:
        """Send ``gait``, checked and rounded by :meth:`wire_gait` (CommandInvalid, and no byte
        sent, if the servos cannot do it); the result's command holds the gait as sent."""
        wire = self.wire_gait(gait)
        result = await self._command(lambda seq: GaitCommand(seq, wire))
        self._gait_acked = True
        return result

    async def pose(self, angles_rad: Sequence[float]) -> CommandResult:
        try:
            check_pose(angles_rad, self.servos)
        except ParameterError as exc:
            raise CommandInvalid(exc.field, exc.allowed, exc.value) from None
        angles = tuple(float(a) for a in angles_rad)
        result = await self._command(lambda seq: PoseCommand(seq, angles))
        self._gait_acked = False
        return result

    async def stop_fins(self) -> CommandResult:
        """``$STOP``: fins to neutral. Never waits behind another command."""
        result = await self._command(StopCommand, priority=0)
        self._gait_acked = False
        return result

    async def ping(self) -> CommandResult:
        return await self._command(PingCommand)

    async def raw(self, line: bytes) -> None:
        """Write one line as it is (``fintwin monitor --send``): the caller framed it."""
        if self.read_only:
            raise LinkReadOnly("this link reads a plain-CSV robot: it cannot send")
        await asyncio.to_thread(self._write, line)

    async def _command(self, build: Callable[[int], Command], priority: int = 1) -> CommandResult:
        if self.read_only:
            raise LinkReadOnly("this link reads a plain-CSV robot: it cannot send commands")
        if self._port is None:
            why = f": {self.stats.last_error}" if self.stats.last_error else ""
            raise LinkDown(f"the link is {self.state}{why}")
        seq = self._next_seq()
        command = build(seq)
        try:
            line = encode(command)
        except EncodeError as exc:
            raise CommandInvalid(type(command).__name__, str(exc)) from None
        assert self._loop is not None
        future = self._loop.create_future()
        self._out.put(_Outgoing(priority, next(self._order), seq, line, command, future))
        return await future

    def _next_seq(self) -> int:
        seq = next(self._seq) % 65536
        if seq == 0:
            seq = next(self._seq) % 65536
        return seq

    # --- status -------------------------------------------------------------------------
    @property
    def robot_running(self) -> bool:
        """A gait runs, as far as the host can tell: the robot reports a phase or RUN, or the
        host's own gait was acked and not stopped since (pinging too long is harmless;
        pinging too little stops the fish)."""
        return self._imu_phase is not None or self.robot_state == "RUN" or self._gait_acked

    def status(self) -> dict[str, object]:
        return {
            "url": self.url.raw, "kind": self.url.kind, "state": self.state, "read_only": self.read_only,
            "baud": self.url.baud, "robot": None if self.hello is None else self.hello._asdict(),
            "robot_state": self.robot_state, "robot_t_s": self.robot_t_s, **self.stats.snapshot(),
        }

    # --- threads --------------------------------------------------------------------------
    def _set_state(self, state: str, detail: str) -> None:
        if state == self.state:
            return
        self.state = state
        self.states.append(state)
        self._emit([LinkEvent(state, time.time(), detail)])

    def _emit(self, batch: list) -> None:
        """Hand a batch to the loop. With BACKLOG_BATCHES undelivered, wait for the consumer
        (flow control: the simulator's realtime=0 then runs as fast as the host consumes)."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        if not self._backlog.acquire(timeout=BACKLOG_WAIT_S):
            self.stats.consumer_lag += 1
        try:
            loop.call_soon_threadsafe(self._deliver, batch)
        except RuntimeError:            # the loop closed under us
            pass

    def _delivered(self) -> None:
        try:
            self._backlog.release()
        except ValueError:              # delivered a batch that did not wait (after a timeout)
            pass

    def _deliver(self, batch: list) -> None:
        if self._sink is not None:
            try:
                self._sink(batch)
            finally:
                self._delivered()
        elif self._queue is not None:
            self._queue.put_nowait(batch)

    async def messages(self):
        """Messages and LinkEvents in order (when no sink was given)."""
        assert self._queue is not None, "messages() needs a Link made without a sink"
        while True:
            batch = await self._queue.get()
            self._delivered()
            for item in batch:
                yield item

    def _open(self) -> None:
        try:
            port = open_port(self.url)
        except (SerialException, OSError, ValueError) as exc:
            self.stats.last_error = f"cannot open {self.url.raw}: {exc}"
            raise LinkDown(self.stats.last_error) from None
        with self._port_lock:
            self._port = port
        self._decoder.reset()
        if self._opened_once:
            self.stats.reconnects += 1
        self._opened_once = True
        self._opened_wall = time.monotonic()
        if not self.read_only:
            self._out.put(_Outgoing(1, next(self._order), 0, encode(HelloRequest()), HelloRequest()))

    def _close_port(self) -> None:
        with self._port_lock:
            port, self._port = self._port, None
        if port is not None:
            try:
                port.close()
            except (SerialException, OSError):
                pass

    def _drop(self, exc: BaseException) -> None:
        self.stats.last_error = f"{type(exc).__name__}: {exc}"
        self._close_port()
        self._imu_phase = None
        self._set_state("down", self.stats.last_error)

    def _reader(self) -> None:
        backoff = 0.2
        while not self._stopping.is_set():
            port = self._port
            if port is None:
                try:
                    self._open()
                except LinkDown as exc:
                    self._set_state("down", str(exc))
                    self._stopping.wait(backoff)
                    backoff = min(backoff * 2, 2.0)
                    continue
                backoff = 0.2
                continue
            try:
                data = port.read(port.in_waiting or 1)
            except (SerialException, OSError, TypeError, AttributeError) as exc:
                if not self._stopping.is_set():
                    self._drop(exc)
                continue
            if data:
                self._received(data)
            elif self.state == "up" and self.stats.last_line_wall is not None \
                    and time.monotonic() - self.stats.last_line_wall > self.stale_after_s:
                self._set_state("stale", f"no valid line for {self.stale_after_s:g} s")
            elif self.state in ("connecting", "down") and time.monotonic() - self._opened_wall > self.stale_after_s:
                self._set_state("stale", "the port is open but nothing valid arrives")

    def _received(self, data: bytes) -> None:
        if self._on_bytes is not None:
            self._emit_raw(data)
        dec = self._decoder
        msgs = dec.feed(data)
        self.stats.count_in(dec.bytes_in, dec.valid, dec.rejected, bool(msgs))
        if not msgs:
            return
        if self.state != "up":
            self.stats.last_error = ""
            self._set_state("up", "")
        for m in msgs:
            if isinstance(m, Imu):
                self.robot_t_s = m.t_s
                self._imu_phase = m.phase
            elif isinstance(m, Ack):
                self._acked(m)
            elif isinstance(m, Status):
                self.robot_state = m.state
                if m.state == "FAILSAFE":
                    self._gait_acked = False
            elif isinstance(m, Hello):
                self.hello = m
        self._emit(msgs)
        self._keepalive()

    def _emit_raw(self, data: bytes) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed() and self._on_bytes is not None:
            loop.call_soon_threadsafe(self._on_bytes, data)

    def _acked(self, ack: Ack) -> None:
        with self._cv:
            pending = self._inflight.pop(ack.seq, None)
            self._cv.notify_all()
        if pending is None:
            return
        rtt = time.monotonic() - pending.sent_wall
        self.stats.round_trip(rtt)
        if ack.ok:
            self._resolve(pending.out.future, CommandResult(pending.out.command, ack, rtt))
        else:
            self._resolve(pending.out.future, CommandRejected(ack, pending.out.command))

    def _resolve(self, future: asyncio.Future | None, value: object) -> None:
        if future is None or self._loop is None or self._loop.is_closed():
            return

        def settle() -> None:
            if future.done():
                return
            if isinstance(value, BaseException):
                future.set_exception(value)
            else:
                future.set_result(value)

        try:
            self._loop.call_soon_threadsafe(settle)
        except RuntimeError:
            pass

    def _keepalive(self) -> None:
        """Send a PING now if a gait runs and the robot has not heard us for keepalive_s of wall
        or robot time. Called by the reader after each chunk (so that a robot running faster
        than real time, the simulator's realtime=0, is pinged at its own pace) and by the
        writer when idle (so that a silent robot is still pinged)."""
        if self.read_only or self._port is None or not self.robot_running:
            return
        with self._ping_lock:
            wall_due = time.monotonic() - self._last_sent_wall >= self.keepalive_s
            robot_due = self.robot_t_s is not None and (
                self._last_sent_robot is None or self.robot_t_s - self._last_sent_robot >= self.keepalive_s)
            if not (wall_due or robot_due):
                return
            seq = self._next_seq()
            out = _Outgoing(1, next(self._order), seq, encode(PingCommand(seq)), PingCommand(seq))
            with self._cv:
                self._inflight[seq] = _Pending(out, time.monotonic())
            try:
                self._write(out.line)
            except (SerialException, OSError) as exc:
                with self._cv:
                    self._inflight.pop(seq, None)
                self._drop(exc)

    def _expire(self) -> None:
        now = time.monotonic()
        with self._cv:
            late = [s for s, p in self._inflight.items() if now - p.sent_wall > self.ack_timeout_s]
            expired = [self._inflight.pop(s) for s in late]
            if expired:
                self._cv.notify_all()
        for p in expired:
            self.stats.acks_timed_out += 1
            name = type(p.out.command).__name__.removesuffix("Command").upper()
            self._resolve(p.out.future, CommandTimeout(
                f"no ACK for {name} (seq {p.out.seq}) within {self.ack_timeout_s:g} s"))

    def _writer(self) -> None:
        while not self._stopping.is_set():
            self._expire()
            try:
                item = self._out.get(timeout=0.02)
            except queue.Empty:
                self._keepalive()
                continue
            if item.priority < 0 or self._stopping.is_set():
                break
            if item.priority > 0:            # one command in flight at a time (STOP excepted)
                while not self._stopping.is_set():
                    self._expire()
                    with self._cv:
                        if not self._inflight:
                            break
                        self._cv.wait(timeout=0.02)
            if self._port is None:
                self._resolve(item.future, LinkDown(f"the link is {self.state}"))
                continue
            wants_ack = not isinstance(item.command, HelloRequest)
            if wants_ack:
                with self._cv:
                    self._inflight[item.seq] = _Pending(item, time.monotonic())
            try:
                self._write(item.line)
            except (SerialException, OSError) as exc:
                with self._cv:
                    self._inflight.pop(item.seq, None)
                self._resolve(item.future, LinkDown(f"could not write to the robot: {exc}"))
                self._drop(exc)

    def _write(self, line: bytes) -> None:
        """Write one line; the reader's keep-alive and the writer may both call this."""
        with self._write_lock:
            port = self._port
            if port is None:
                raise SerialException("the port is closed")
            port.write(line)
            self._last_sent_wall = time.monotonic()
            self._last_sent_robot = self.robot_t_s
        self.stats.count_out(line)
