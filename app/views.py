"""The viewers: one :class:`View` per websocket connection, each with its own hub
subscription, its own id (sent first, in ``hello``) and, when it asks, its own replay.

A viewer that replays sees the session instead of the live samples and fin angles (its
events and status stay live: the robot, the link and the recorder carry on); nobody else is
affected. The views live on the event loop's thread, like the hub.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from app import stream
from app.hub import Hub, Message, Subscriber
from app.identity import Identities
from app.session.replay import Player
from app.session.store import NotFound, Store

if TYPE_CHECKING:
    from app.view3d import Scene3D

QUEUE = 2000          # messages waiting per client (20 s of samples at 100 Hz)


class View:
    def __init__(self, client_id: str, sub: Subscriber, secret: str = "") -> None:
        self.id = client_id
        self.secret = secret           # proves this viewer's id (app.identity); never published
        self.sub = sub
        self.player: Player | None = None
        self.extra_sinks: list[Callable[[stream.Wire], None]] = []

    @property
    def replaying(self) -> bool:
        return self.player is not None and self.player.active

    def deliver(self, value: stream.Wire) -> None:
        """Offer a message to this viewer alone (its replay, its own notices). A jump (a new
        replay, a seek, back to live) drops the samples still waiting from before it."""
        if isinstance(value, stream.Replay) and value.gap:
            self.sub.clear_telemetry()
        self.sub.offer(Message(value))

    def wants(self, msg: Message) -> bool:
        """Live samples and fin angles wait while this viewer replays."""
        if msg.type in ("sample", "fins") and self.replaying:
            return msg.value.source != "live"        # type: ignore[attr-defined]
        return True


class Views:
    def __init__(self, hub: Hub, store: Store, identities: Identities | None = None) -> None:
        self.hub = hub
        self.store = store
        self.identities = identities or Identities()
        self.scene: Scene3D | None = None
        self._views: dict[str, View] = {}

    def open(self, prefix: str = "") -> View:
        """A new viewer with a fresh id (``prefix`` helps a person read it: ``bench3-1a2b3c``)."""
        client_id, secret = self.identities.issue(prefix, self._views)
        view = View(client_id, self.hub.subscribe(f"ws:{client_id}", maxsize=QUEUE), secret)
        self._views[client_id] = view
        return view

    async def close(self, view: View) -> None:
        self._views.pop(view.id, None)
        self.identities.forget(view.id)
        view.sub.close()
        if view.player is not None:
            await view.player.stop(notify=False)
        if self.scene is not None:
            self.scene.detach_view(view.id)

    def get(self, client_id: str) -> View:
        view = self._views.get(client_id)
        if view is None:
            raise NotFound(f"no viewer {client_id!r} is connected: open /ws/live and use the client_id "
                           "of its hello message")
        return view

    def player(self, client_id: str) -> Player:
        """This viewer's player (made on first use, fed to its queue and its 3D view)."""
        view = self.get(client_id)
        if view.player is None:
            sinks: list[Callable[[stream.Wire], None]] = [view.deliver]
            if self.scene is not None:
                sinks.append(self.scene.view_sink(view.id))
            view.player = Player(self.store, sinks)
        return view.player

    def replaying(self, session_id: int) -> list[str]:
        """The viewers replaying ``session_id``."""
        return [v.id for v in self._views.values() if v.player is not None and v.player.session_id == session_id]

    def __len__(self) -> int:
        return len(self._views)

    def __iter__(self):
        return iter(tuple(self._views.values()))
