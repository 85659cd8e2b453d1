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

The fault model (docs/security.md, "The link's fault model"):

- **Supervised threads.** Any exception in the reader or the writer (a pyserial socket that
  raises ``TypeError`` when its peer vanishes mid-write, a driver bug) is logged once per kind,
  takes the link *down* (the port is closed, every command in flight fails with LinkDown) and
  the thread goes on: the reader reopens the port with backoff. A link is never half alive.
- **Deadlines on the loop's clock.** Every command's ACK time-out is a timer of the asyncio
  loop, not of the writer: a writer that is stuck or dead cannot hold a command for ever. A
  command not written by its turn fails as not sent (and is never written later).
- **STOP answers within** ``STOP_ANSWER_S`` (0.8 s), whatever the link does: acked, or an
  error that says the robot is in, or will reach, its failsafe.
- **The keep-alive only while commands flow**: no PING while the writer is not beating, or
  after ``FLOW_BROKEN_AFTER`` ACK time-outs in a row, so that a robot the host cannot command
  reaches its failsafe (1.5 s of silence) instead of being kept swimming by PINGs alone.

Commands are validated before anything is written: a bad value raises CommandInvalid and no
byte reaches the robot.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import queue
import threading
import time
from collections.abc import AsyncIterator, Callable, Sequence
from dataclasses import dataclass, field
from typing import TypeAlias, get_args

from serial import SerialBase, SerialException

from app.link.codec import Decoder, EncodeError, WireGait, encode, to_wire
from app.link.csvcodec import CsvDecoder
from app.link.messages import (
    FAILSAFE_MS,
    Ack,
    Command,
    GaitCommand,
    Hello,
    HelloRequest,
    Imu,
    LinkState,
    Message,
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

STATES: tuple[str, ...] = get_args(LinkState)
BACKLOG_BATCHES = 8  # undelivered batches before the reader waits for the consumer
BACKLOG_WAIT_S = 0.2  # ... for at most this long (a real port's buffer must not overflow)
STOP_ANSWER_S = 0.8  # POST /api/stop answers within this (plus the loop's own latency)
STOP_SEND_S = 0.3  # ... and STOP is written within this or not at all
WRITER_BEAT_S = 0.25  # a writer silent this long is not carrying commands: no keep-alive
FLOW_BROKEN_AFTER = 2  # ACK time-outs in a row after which commands do not flow
FAILSAFE_NOTE = f"the robot is in, or will reach within {FAILSAFE_MS / 1000:g} s, its failsafe (fins neutral)"

log = logging.getLogger(__name__)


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

    state: LinkState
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
    future: asyncio.Future[CommandResult] | None = field(compare=False, default=None)
    # deadlines (time.monotonic); the loop's timer judges them, the writer only reads them
    send_by: float = field(compare=False, default=float("inf"))
    answer_by: float = field(compare=False, default=float("inf"))
    # set under Link._cv: by the writer when written, by the loop's timer when given up
    sent_wall: float | None = field(compare=False, default=None)
    abandoned: bool = field(compare=False, default=False)

    @property
    def name(self) -> str:
        return type(self.command).__name__.removesuffix("Command").upper()


@dataclass
class _Pending:
    out: _Outgoing
    sent_wall: float


Delivered: TypeAlias = Message | LinkEvent  # what the link hands on, in order
Batch: TypeAlias = Sequence[Delivered]
Sink = Callable[[Batch], None]


class Link:
    def __init__(
        self,
        url: str | LinkUrl | None = None,
        *,
        sink: Sink | None = None,
        servos: Servos | None = None,
        ack_timeout_s: float = 1.0,
        keepalive_s: float = 0.4,
        stale_after_s: float = 2.0,
        on_bytes: Callable[[bytes], None] | None = None,
        stop_answer_s: float = STOP_ANSWER_S,
    ) -> None:
        self.url = url if isinstance(url, LinkUrl) else parse(url)
        self.servos = servos or FishParams().servos
        self.ack_timeout_s = ack_timeout_s
        self.stop_answer_s = stop_answer_s  # a simulated chip slower than real time needs more
        self.keepalive_s = keepalive_s
        self.stale_after_s = stale_after_s
        self.stats = LinkStats(self.url.baud)
        self.state: LinkState = "connecting"
        self.states: list[LinkState] = ["connecting"]
        self.hello: Hello | None = None
        self.robot_state: str | None = None
        self.robot_t_s: float | None = None
        self._sink = sink
        self._on_bytes = on_bytes
        self._queue: asyncio.Queue[Batch] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._port: SerialBase | None = None
        self._port_lock = threading.Lock()
        self._write_lock = threading.Lock()
        self._stopping = threading.Event()
        self._out: queue.PriorityQueue[_Outgoing] = queue.PriorityQueue()
        self._order = itertools.count()
        self._seq = itertools.count(1)
        self._cv = threading.Condition()
        self._inflight: dict[int, _Pending] = {}
        self._urgent: list[_Outgoing] = []  # STOP: under _cv, taken before anything else
        self._held: _Outgoing | None = None  # the writer's next command, waiting for its turn
        self._gait_acked = False  # the host sent a gait and has not stopped it since
        self._imu_phase: float | None = None
        self._last_sent_wall = 0.0
        self._last_sent_robot: float | None = None
        self._ping_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self._backlog = threading.BoundedSemaphore(BACKLOG_BATCHES)
        self._writer_beat = time.monotonic()
        self._timeouts_in_row = 0  # ACK time-outs since the last ACK: commands do not flow
        self._logged: set[tuple[str, str]] = set()
        self.thread_faults = 0  # exceptions the supervisor caught in the reader or writer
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
        self._threads = [
            threading.Thread(target=self._supervised, args=("reader", self._reader), name="link-reader", daemon=True),
            threading.Thread(target=self._supervised, args=("writer", self._writer), name="link-writer", daemon=True),
        ]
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
            waiting = [*self._urgent, *([self._held] if self._held is not None else [])]
            self._urgent.clear()
            self._held = None
        for out in [p.out for p in pending] + waiting:
            self._resolve(out.future, LinkDown("the link was stopped"))
        while not self._out.empty():
            self._resolve(self._out.get_nowait().future, LinkDown("the link was stopped"))
        self._set_state("stopped", "")

    # --- commands -----------------------------------------------------------------------
    def wire_gait(self, gait: Gait) -> WireGait:
        """The gait as the robot will run it (rounded to the wire's units, its line's fields
        encoded), after the one check that it keeps every servo within its limits and speed;
        CommandInvalid otherwise. :meth:`gait` sends what this returns as it is."""
        try:
            check_gait(gait, self.servos)
            return to_wire(gait)
        except ParameterError as exc:
            raise CommandInvalid(exc.field, exc.allowed, exc.value) from None
        except EncodeError as exc:
            raise CommandInvalid("Gait", str(exc)) from None

    async def gait(self, gait: Gait | WireGait) -> CommandResult:
        """Send ``gait``: a :class:`WireGait` from :meth:`wire_gait` as it is (checked and
        encoded once, there), a plain Gait through :meth:`wire_gait` first (CommandInvalid, and
        no byte sent, if the servos cannot do it); the result's command holds the gait as sent."""
        wire = gait if isinstance(gait, WireGait) else self.wire_gait(gait)
        result = await self._command(lambda seq: GaitCommand(seq, wire.gait), line=lambda seq: wire.line(seq))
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

    async def _command(
        self, build: Callable[[int], Command], priority: int = 1, line: Callable[[int], bytes] | None = None
    ) -> CommandResult:
        """Send the command ``build(seq)`` makes, as ``line(seq)`` (already encoded) or encoded
        here; its result once acked."""
        if self.read_only:
            raise LinkReadOnly("this link reads a plain-CSV robot: it cannot send commands")
        if self._port is None:
            why = f": {self.stats.last_error}" if self.stats.last_error else ""
            raise LinkDown(f"the link is {self.state}{why}; {FAILSAFE_NOTE}")
        seq = self._next_seq()
        command = build(seq)
        try:
            data = encode(command) if line is None else line(seq)
        except EncodeError as exc:
            raise CommandInvalid(type(command).__name__, str(exc)) from None
        loop = self._loop
        assert loop is not None
        future: asyncio.Future[CommandResult] = loop.create_future()
        now = time.monotonic()
        if priority == 0:  # STOP: written at once or not at all, answered in time
            send_by, answer_by = now + min(STOP_SEND_S, self.stop_answer_s), now + self.stop_answer_s
        else:  # its turn comes after those queued and in flight
            with self._cv:
                ahead = self._out.qsize() + len(self._inflight)
            send_by, answer_by = now + self.ack_timeout_s * (1 + ahead), float("inf")
        out = _Outgoing(priority, next(self._order), seq, data, command, future, send_by, answer_by)
        if priority == 0:
            with self._cv:
                self._urgent.append(out)
                self._cv.notify_all()
        else:
            self._out.put(out)
        handle = loop.call_at(loop.time() + min(send_by, answer_by) - now, self._judge, out)
        try:
            return await future
        finally:
            handle.cancel()
            if not future.done():  # the caller was cancelled: never write it later
                with self._cv:
                    out.abandoned = True
                    self._inflight.pop(out.seq, None)
                    self._cv.notify_all()

    def _judge(self, out: _Outgoing) -> None:
        """On the loop, at a command's deadline: fail it if it was not written by its turn, or
        not acked within ``ack_timeout_s`` of being written (or STOP's answer time); otherwise
        look again at the next deadline."""
        future = out.future
        if future is None or future.done():
            return
        now = time.monotonic()
        error: LinkError | None = None
        with self._cv:
            if out.sent_wall is None:
                if now >= min(out.send_by, out.answer_by):
                    out.abandoned = True
                    why = f": {self.stats.last_error}" if self.state != "up" and self.stats.last_error else ""
                    error = LinkDown(
                        f"{out.name} was not sent: the link is not carrying commands "
                        f"(it is {self.state}{why}); {FAILSAFE_NOTE}"
                    )
                    if self._timeouts_in_row < FLOW_BROKEN_AFTER:
                        self._timeouts_in_row = FLOW_BROKEN_AFTER
            else:
                due = min(out.sent_wall + self.ack_timeout_s, out.answer_by)
                if now >= due:
                    self._inflight.pop(out.seq, None)
                    self._cv.notify_all()
                    self._timeouts_in_row += 1
                    error = CommandTimeout(
                        f"no ACK for {out.name} (seq {out.seq}) within {due - out.sent_wall:.2g} s"
                        + (f"; {FAILSAFE_NOTE}" if out.priority == 0 else "")
                    )
        if error is None:
            nxt = (
                out.answer_by
                if out.sent_wall is None and out.answer_by < out.send_by
                else (out.send_by if out.sent_wall is None else min(out.sent_wall + self.ack_timeout_s, out.answer_by))
            )
            assert self._loop is not None
            self._loop.call_at(self._loop.time() + max(0.0, nxt - now), self._judge, out)
            return
        if isinstance(error, CommandTimeout):
            self.stats.acks_timed_out += 1
        future.set_exception(error)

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
            "url": self.url.raw,
            "kind": self.url.kind,
            "state": self.state,
            "read_only": self.read_only,
            "baud": self.url.baud,
            "robot": None if self.hello is None else self.hello._asdict(),
            "robot_state": self.robot_state,
            "robot_t_s": self.robot_t_s,
            "commands_flow": self.commands_flow,
            "thread_faults": self.thread_faults,
            **self.stats.snapshot(),
        }

    # --- threads --------------------------------------------------------------------------
    def _set_state(self, state: LinkState, detail: str) -> None:
        if state == self.state:
            return
        self.state = state
        self.states.append(state)
        self._emit([LinkEvent(state, time.time(), detail)])

    def _emit(self, batch: Batch) -> None:
        """Hand a batch to the loop. With BACKLOG_BATCHES undelivered, wait for the consumer
        (flow control: the simulator's realtime=0 then runs as fast as the host consumes)."""
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        if not self._backlog.acquire(timeout=BACKLOG_WAIT_S):
            self.stats.consumer_lag += 1
        try:
            loop.call_soon_threadsafe(self._deliver, batch)
        except RuntimeError:  # the loop closed under us
            pass

    def _delivered(self) -> None:
        try:
            self._backlog.release()
        except ValueError:  # delivered a batch that did not wait (after a timeout)
            pass

    def _deliver(self, batch: Batch) -> None:
        if self._sink is not None:
            try:
                self._sink(batch)
            finally:
                self._delivered()
        elif self._queue is not None:
            self._queue.put_nowait(batch)

    async def messages(self) -> AsyncIterator[Delivered]:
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
        """The port failed: close it, fail what is in flight (its ACK cannot come), go down;
        the reader reopens it."""
        self.stats.last_error = f"{type(exc).__name__}: {exc}"
        self._close_port()
        self._imu_phase = None
        with self._cv:
            pending = list(self._inflight.values())
            self._inflight.clear()
            self._cv.notify_all()
        for p in pending:
            self._resolve(
                p.out.future,
                LinkDown(f"the link dropped before the ACK of {p.out.name} ({self.stats.last_error}); {FAILSAFE_NOTE}"),
            )
        self._set_state("down", self.stats.last_error)

    def _supervised(self, name: str, body: Callable[[], None]) -> None:
        """Run a thread's body; any exception takes the link down (logged once per kind) and
        the body starts again, until the link stops."""
        while not self._stopping.is_set():
            try:
                body()
                return
            except Exception as exc:
                if self._stopping.is_set():
                    return
                self.thread_faults += 1
                key = (name, type(exc).__name__)
                if key not in self._logged:
                    self._logged.add(key)
                    log.exception("link %s: %s; the link goes down and reconnects", name, exc)
                try:
                    self._drop(exc)
                except Exception:  # closing a broken port may fail too: it is closed
                    log.debug("link %s: dropping after a fault failed", name, exc_info=True)
                self._stopping.wait(0.05)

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
            except Exception as exc:  # pyserial raises TypeError/AttributeError mid-close too
                if not self._stopping.is_set() and port is self._port:
                    self._drop(exc)
                continue
            if data:
                self._received(data)
            elif (
                self.state == "up"
                and self.stats.last_line_wall is not None
                and time.monotonic() - self.stats.last_line_wall > self.stale_after_s
            ):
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
        self._timeouts_in_row = 0
        rtt = time.monotonic() - pending.sent_wall
        self.stats.round_trip(rtt)
        if ack.ok:
            self._resolve(pending.out.future, CommandResult(pending.out.command, ack, rtt))
        else:
            self._resolve(pending.out.future, CommandRejected(ack, pending.out.command))

    def _resolve(self, future: asyncio.Future[CommandResult] | None, value: CommandResult | BaseException) -> None:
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
        if self.read_only or self._port is None or not self.robot_running or not self.commands_flow:
            return
        if not self._ping_lock.acquire(blocking=False):
            return  # the other thread is pinging
        try:
            self._ping_once()
        except Exception as exc:  # the write failed: the port is gone
            self._drop(exc)
        finally:
            self._ping_lock.release()

    def _ping_once(self) -> None:
        now = time.monotonic()
        wall_due = now - self._last_sent_wall >= self.keepalive_s
        robot_due = self.robot_t_s is not None and (
            self._last_sent_robot is None or self.robot_t_s - self._last_sent_robot >= self.keepalive_s
        )
        if not (wall_due or robot_due):
            return
        with self._cv:
            if self._inflight:  # a command is in flight: it keeps the robot awake
                return
            seq = self._next_seq()
            out = _Outgoing(1, next(self._order), seq, encode(PingCommand(seq)), PingCommand(seq), sent_wall=now)
            self._inflight[seq] = _Pending(out, now)
        try:
            written = self._write(out.line, wait=False)
        except Exception:
            with self._cv:
                self._inflight.pop(seq, None)
            raise
        if not written:
            with self._cv:
                self._inflight.pop(seq, None)
            return
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._watch_ping, out)
            except RuntimeError:
                pass

    def _watch_ping(self, out: _Outgoing) -> None:
        """On the loop: a keep-alive PING's ACK time-out (it has no caller to tell)."""
        assert self._loop is not None and out.sent_wall is not None
        delay = out.sent_wall + self.ack_timeout_s - time.monotonic()

        def judge() -> None:
            with self._cv:
                late = self._inflight.get(out.seq)
                if late is None or late.out is not out:
                    return
                del self._inflight[out.seq]
                self._cv.notify_all()
                self._timeouts_in_row += 1
            self.stats.acks_timed_out += 1

        self._loop.call_at(self._loop.time() + max(0.0, delay), judge)

    @property
    def commands_flow(self) -> bool:
        """Whether commands can reach the robot, as far as the host can tell: the writer beats
        and the last ACKs did not all time out. The keep-alive runs only while they do."""
        return time.monotonic() - self._writer_beat <= WRITER_BEAT_S and self._timeouts_in_row < FLOW_BROKEN_AFTER

    def _writer(self) -> None:
        """Write STOP at once; other commands one at a time, each after the previous one's ACK
        (or its time-out, which the loop decides); PING while idle and a gait runs."""
        while not self._stopping.is_set():
            self._writer_beat = time.monotonic()
            with self._cv:
                urgent = self._urgent.pop(0) if self._urgent else None
            if urgent is not None:
                self._send(urgent)
                continue
            if self._held is None:
                try:
                    item = self._out.get(timeout=0.02)
                except queue.Empty:
                    self._keepalive()
                    continue
                if item.priority < 0 or self._stopping.is_set():
                    break
                self._held = item
            with self._cv:
                held = self._held
                if self._inflight and not held.abandoned and not self._urgent:
                    self._cv.wait(timeout=0.02)
                    continue
                if self._urgent:
                    continue
                self._held = None
            self._send(held)

    def _send(self, item: _Outgoing) -> None:
        wants_ack = not isinstance(item.command, HelloRequest)
        with self._cv:
            if item.abandoned or (item.future is not None and item.future.done()):
                return  # given up by the loop: never written late
            if self._port is None:
                item.abandoned = True
                self._resolve(item.future, LinkDown(f"the link is {self.state}; {FAILSAFE_NOTE}"))
                return
            now = time.monotonic()
            item.sent_wall = now
            if wants_ack:
                self._inflight[item.seq] = _Pending(item, now)
        try:
            self._write(item.line)
        except Exception as exc:  # TypeError too: pyserial's socket mid-close
            with self._cv:
                self._inflight.pop(item.seq, None)
            self._resolve(
                item.future, LinkDown(f"could not write to the robot ({type(exc).__name__}: {exc}); {FAILSAFE_NOTE}")
            )
            self._drop(exc)

    def _write(self, line: bytes, wait: bool = True) -> bool:
        """Write one line; the reader's keep-alive and the writer may both call this. With
        ``wait=False`` give up (False) if the other thread is writing."""
        if not self._write_lock.acquire(blocking=wait):
            return False
        try:
            port = self._port
            if port is None:
                raise SerialException("the port is closed")
            port.write(line)
            self._last_sent_wall = time.monotonic()
            self._last_sent_robot = self.robot_t_s
        finally:
            self._write_lock.release()
        self.stats.count_out(line)
        return True
