"""Fan-out: one publisher side, many subscribers, each with its own bounded queue.

A slow subscriber (a browser on a bad network, a stalled disk) never slows the publisher or
another subscriber. The messages are those of ``app.stream``; each says how it is queued:

- ``telemetry`` (samples, fin angles): a full queue drops its *oldest* entry, counted in
  that subscriber's ``drops``;
- ``event`` (commands, acks, link state changes): never merged; a bounded queue of its own
  (drops counted too, but it holds minutes of events);
- ``state`` (link status, gait, control): only the latest per key is kept.

The hub belongs to the event loop: :meth:`Hub.publish` refuses to run on any other thread
(the link's threads hand their messages over with ``call_soon_threadsafe``). Every message
is JSON-encoded at most once, however many websockets send it. Replay does not go through
the hub: a player offers its messages to its own viewer's subscriber alone.
"""

from __future__ import annotations

import asyncio
import threading
from collections import deque
from collections.abc import Iterable

from app.stream import Wire


class Message:
    """A stream message (``value``, an ``app.stream`` message) as the hub queues it; ``text``
    is its JSON, made once, on first use."""

    __slots__ = ("value", "kind", "key", "type", "_text")

    def __init__(self, value: Wire, key: str | None = None) -> None:
        self.value = value
        self.kind = value.KIND
        self.type = value.TYPE or ""
        self.key = key or self.type
        self._text: str | None = None

    @property
    def text(self) -> str:
        if self._text is None:
            self._text = self.value.to_json()
        return self._text


class Subscriber:
    def __init__(self, hub: Hub, name: str, maxsize: int, types: frozenset[str] | None) -> None:
        self.hub = hub
        self.name = name
        self.types = types
        self.drops = 0
        self.event_drops = 0
        self.delivered = 0
        self._telemetry: deque[Message] = deque(maxlen=maxsize)
        self._events: deque[Message] = deque(maxlen=max(256, maxsize))
        self._state: dict[str, Message] = {}
        self._wake = asyncio.Event()
        self.closed = False

    def offer(self, msg: Message) -> None:
        if self.types is not None and msg.type not in self.types:
            return
        if msg.kind == "state":
            self._state[msg.key] = msg
        elif msg.kind == "event":
            if len(self._events) == self._events.maxlen:
                self.event_drops += 1
            self._events.append(msg)
        else:
            if len(self._telemetry) == self._telemetry.maxlen:
                self.drops += 1
            self._telemetry.append(msg)
        self._wake.set()

    def clear_telemetry(self) -> None:
        """Forget the samples waiting (a viewer that switches between live and replay)."""
        self._telemetry.clear()

    @property
    def pending(self) -> int:
        return len(self._telemetry) + len(self._events) + len(self._state)

    def take(self, limit: int = 1 << 30) -> list[Message]:
        """Everything waiting (up to ``limit``), in a fair order: events, then state, then telemetry."""
        out: list[Message] = []
        while self._events and len(out) < limit:
            out.append(self._events.popleft())
        if self._state and len(out) < limit:
            out.extend(self._state.values())
            self._state.clear()
        while self._telemetry and len(out) < limit:
            out.append(self._telemetry.popleft())
        if not self.pending:
            self._wake.clear()
        self.delivered += len(out)
        return out

    async def get_batch(self, limit: int = 1 << 30) -> list[Message]:
        """Wait for at least one message, then return all that are waiting."""
        while not self.pending:
            if self.closed:
                raise asyncio.CancelledError("subscriber closed")
            self._wake.clear()
            await self._wake.wait()
        return self.take(limit)

    async def wait(self, timeout_s: float) -> None:
        """Until a message is waiting or the subscriber is closed, or ``timeout_s`` passed.

        For loops that must also flush on a clock (the recorder). Built on ``asyncio.timeout``,
        not ``asyncio.wait_for``: on Python 3.11 ``wait_for`` swallows a cancellation that
        arrives as the awaited thing completes, and a loop cancelled that way never ends."""
        if self.pending or self.closed:
            return
        self._wake.clear()
        try:
            async with asyncio.timeout(timeout_s):
                await self._wake.wait()
        except TimeoutError:
            pass

    async def get(self) -> Message:
        return (await self.get_batch(1))[0]

    def close(self) -> None:
        self.closed = True
        self._wake.set()
        self.hub._subs.discard(self)


class Hub:
    """Publish from the event loop's thread (the one that made the hub); subscribers read in
    their own tasks."""

    def __init__(self) -> None:
        self._subs: set[Subscriber] = set()
        self.published = 0
        self._last_state: dict[str, Message] = {}
        self._thread = threading.get_ident()

    def subscribe(
        self, name: str, maxsize: int = 2000, types: Iterable[str] | None = None, replay_state: bool = True
    ) -> Subscriber:
        """A new subscriber; it first receives the latest state messages."""
        sub = Subscriber(self, name, maxsize, None if types is None else frozenset(types))
        self._subs.add(sub)
        if replay_state:
            for msg in self._last_state.values():
                sub.offer(msg)
        return sub

    def publish(self, value: Wire | Message) -> Message:
        """Offer a message to every subscriber; only on the event loop's thread."""
        if threading.get_ident() != self._thread:
            raise RuntimeError(
                "Hub.publish was called off the event loop's thread: hand the message over "
                "with loop.call_soon_threadsafe"
            )
        msg = value if isinstance(value, Message) else Message(value)
        self.published += 1
        if msg.kind == "state":
            self._last_state[msg.key] = msg
        for sub in tuple(self._subs):
            sub.offer(msg)
        return msg

    @property
    def subscribers(self) -> list[Subscriber]:
        return sorted(self._subs, key=lambda s: s.name)

    def close(self) -> None:
        for sub in tuple(self._subs):
            sub.close()
