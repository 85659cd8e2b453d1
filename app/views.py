"""The viewers: one :class:`View` per websocket connection, each with its own hub
subscription, its own id (sent first, in ``hello``) and, when it asks, its own replay.

A viewer that replays sees the session instead of the live samples and fin angles (its
events and status stay live: the robot, the link and the recorder carry on); nobody else is
affected. The views live on the event loop's thread, like the hub.

A viewer whose websocket closes is *away*, not gone, for ``GRACE_S``: its id, its secret, its
control, its replay and its queue are kept, and a websocket that opens with
``?resume=ID&secret=SECRET`` (the client's own id and secret, from its hello) is that viewer
again, with everything it had (the events it missed wait in its queue; the samples that waited
are dropped as old). A viewer away longer is closed: its control is released, its replay ends. A page that closes says
``bye`` on its websocket first, and its viewer is closed at once.
A resume while another websocket still serves the viewer (a half-open socket the server has
not noticed) closes that older one; a resume that does not prove the id gets a new viewer.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, cast

from app import stream
from app.hub import Hub, Message, Subscriber
from app.identity import Identities
from app.session.faults import NotFound
from app.session.replay import Player
from app.session.store import Store

if TYPE_CHECKING:
    from app.view3d import Scene3D

QUEUE = 2000  # messages waiting per client (20 s of samples at 100 Hz)
GRACE_S = 30.0  # a viewer whose websocket closed keeps its id, control and replay this long


class View:
    def __init__(self, client_id: str, sub: Subscriber, secret: str = "") -> None:
        self.id = client_id
        self.secret = secret  # proves this viewer's id (app.identity); never published
        self.sub = sub
        self.player: Player | None = None
        self.extra_sinks: list[Callable[[stream.Wire], None]] = []
        self.connection = 0  # which of its websockets serves it now (a resume counts one up)
        self.kick: Callable[[], None] | None = None  # closes the websocket serving it now
        self.away: asyncio.TimerHandle | None = None  # while away: the viewer's end, at GRACE_S
        self.expire: Callable[[], None] | None = None  # ... and that end, to run it sooner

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
            return cast(stream.Sample | stream.Fins, msg.value).source != "live"
        return True


class Views:
    def __init__(self, hub: Hub, store: Store, identities: Identities | None = None, grace_s: float = GRACE_S) -> None:
        self.hub = hub
        self.store = store
        self.identities = identities or Identities()
        self.grace_s = grace_s
        self.scene: Scene3D | None = None
        self._views: dict[str, View] = {}
        self.resumed = 0  # resumes granted (for scripts and tests: GET /api/health has none of this)

    def open(self, prefix: str = "", resume: tuple[str, str] | None = None) -> tuple[View, bool]:
        """The viewer for a new websocket, and whether it is one that came back: ``resume``
        (its id and secret) names a viewer that is away or still connected; anything else
        (unknown, expired, a wrong secret) gets a new viewer with a fresh id (``prefix`` helps a
        person read it: ``bench3-1a2b3c``)."""
        if resume is not None:
            client_id, secret = resume
            view = self._views.get(client_id)
            if view is not None and self.identities.proves(client_id, secret):
                if view.away is not None:
                    view.away.cancel()
                    view.away = None
                elif view.kick is not None:
                    view.kick()  # the websocket that served it until now goes
                view.kick = None
                view.connection += 1
                view.sub.clear_telemetry()  # the samples that waited are old; the events are news
                self.resumed += 1
                return view, True
        client_id, secret = self.identities.issue(prefix, self._views)
        view = View(client_id, self.hub.subscribe(f"ws:{client_id}", maxsize=QUEUE), secret)
        self._views[client_id] = view
        return view, False

    def leave(self, view: View, connection: int, gone: Callable[[], object] | None = None) -> bool:
        """The websocket ``connection`` of ``view`` ended. If it was the one serving the viewer,
        the viewer is away: it is closed (and ``gone`` called first) unless it comes back within
        ``grace_s``. Returns whether the viewer is now away (False: a newer websocket serves it)."""
        if connection != view.connection or self._views.get(view.id) is not view or view.away is not None:
            return False
        view.kick = None

        def expire() -> None:
            if view.away is None:
                return
            view.away = None
            view.expire = None
            if gone is not None:
                gone()
            asyncio.get_running_loop().create_task(self.close(view))

        view.away = asyncio.get_running_loop().call_later(self.grace_s, expire)
        view.expire = expire
        return True

    def expire_now(self, view: View) -> None:
        """End an away viewer's grace period now (its page said it is closing)."""
        if view.away is not None and view.expire is not None:
            view.expire()

    def is_away(self, client_id: str) -> bool:
        view = self._views.get(client_id)
        return view is not None and view.away is not None

    async def close(self, view: View) -> None:
        if view.away is not None:
            view.away.cancel()
            view.away = None
            view.expire = None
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
            raise NotFound(
                f"no viewer {client_id!r} is connected: open /ws/live and use the client_id of its hello message"
            )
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

    def __iter__(self) -> Iterator[View]:
        return iter(tuple(self._views.values()))
