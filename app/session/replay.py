"""Replay: a recorded session played to one viewer, as a view, not a state of the server.

Each websocket connection can have its own :class:`Player`; the player offers the session's
samples and fin angles (the same ``sample`` and ``fins`` messages as live, with ``source``
"replay" and ``session_s`` the session time) to that connection alone, with a ``replay``
message at every change. Everyone else stays live, the recorder keeps recording, nothing is
sent to the robot, and several viewers may replay different sessions at once.

Every control first checks everything it was given and only then changes the player, so a
refused request changes nothing; controls run one at a time (a lock), and the player reads
the store in self-contained chunks, so a seek never races a read in progress.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from app import stream
from app.session.faults import BadInput, Conflict
from app.session.schema import MEAS, PRED, PRED_KEYS
from app.session.store import Store, unpack_extra

COLUMNS = ("sess_s", "t_s", "phase", *MEAS, *PRED, "p_extra", "seq")
CHUNK = 2000
# A replay's speed: the one home of its bounds, its default and the choices the dashboard offers
# (the API's schemas take the bounds from here; GET /api/replay/speeds serves all of it).
MIN_SPEED, MAX_SPEED = 0.1, 20.0
DEFAULT_SPEED = 1.0
SPEED_CHOICES = (MIN_SPEED, 0.25, 0.5, DEFAULT_SPEED, 2.0, 5.0, 10.0, MAX_SPEED)
Sink = Callable[[stream.Wire], None]


def sample_message(row: tuple[Any, ...]) -> stream.Sample:
    """A stored sample row (``COLUMNS``) as the stream's replayed ``sample``."""
    sess_s, t_s, phase = row[0], row[1], row[2]
    meas = row[3:9]
    p = row[9 : 9 + len(PRED)]
    pred = None
    if p[0] is not None:
        extra = unpack_extra(row[9 + len(PRED)])
        fins_deg, forces = extra if extra else ([0.0] * 6, [[0.0, 0.0], [0.0, 0.0]])
        named = dict(zip(PRED_KEYS, p[6:], strict=True))
        pred = stream.Pred(
            accel_m_s2=tuple(p[0:3]), gyro_rad_s=tuple(p[3:6]), fins_deg=fins_deg, fin_force_N=forces, **named
        )
    return stream.Sample(
        t_s=t_s,
        session_s=sess_s,
        source="replay",
        phase=phase,
        meas=stream.Meas(accel_m_s2=tuple(meas[0:3]), gyro_rad_s=tuple(meas[3:6])),
        pred=pred,
    )


def fins_message(row: tuple[Any, ...]) -> stream.Fins:
    """A stored fin row (``Store.fins``) as the stream's replayed ``fins``."""
    return stream.Fins(
        t_s=row[1],
        session_s=row[0],
        source="replay",
        cycle=int(row[2]),
        left_deg=list(row[3:6]),
        right_deg=list(row[6:9]),
    )


def check_speed(speed: float) -> float:
    if isinstance(speed, bool) or not (
        isinstance(speed, int | float) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED
    ):
        raise BadInput(f"speed must be within {MIN_SPEED:g}-{MAX_SPEED:g}")
    return float(speed)


def check_time(t_s: float, what: str = "t_s") -> float:
    if isinstance(t_s, bool) or not (isinstance(t_s, int | float) and math.isfinite(t_s) and t_s >= 0):
        raise BadInput(f"{what} must be a number of seconds from the session's start, >= 0")
    return float(t_s)


class Player:
    """One viewer's replay. ``sinks`` receive every message it plays (the viewer's queue, and
    its 3D view when it has one)."""

    def __init__(self, store: Store, sinks: list[Sink]) -> None:
        self.store = store
        self.sinks = sinks
        self.session: dict[str, Any] | None = None
        self.speed = DEFAULT_SPEED
        self.playing = False
        self.position_s = 0.0  # session time shown last
        self._anchor: tuple[float, float] = (0.0, 0.0)  # (monotonic, session time) when playing began
        self._task: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()
        self._lock = asyncio.Lock()
        self.published = 0

    @property
    def active(self) -> bool:
        return self.session is not None

    @property
    def session_id(self) -> int | None:
        return None if self.session is None else self.session["id"]

    def state(self, gap: bool = False) -> stream.Replay:
        s = self.session
        if s is None:
            return stream.Replay(state="stopped", session_id=None)
        now = self.now_s()
        ended = not self.playing and now >= (s["last_s"] or 0.0)
        return stream.Replay(
            state="playing" if self.playing else ("ended" if ended else "paused"),
            session_id=s["id"],
            name=s["name"],
            position_s=round(now, 3),
            first_s=s["first_s"],
            last_s=s["last_s"],
            speed=self.speed,
            gap=gap,
        )

    def now_s(self) -> float:
        if not self.playing or self.session is None:
            return self.position_s
        mono0, sess0 = self._anchor
        return min(self.session["last_s"], sess0 + (time.monotonic() - mono0) * self.speed)

    def _send(self, message: stream.Wire) -> None:
        for sink in self.sinks:
            sink(message)

    # --- control (each: check, then change) ---------------------------------------------------
    async def start(self, session_id: int, speed: float = DEFAULT_SPEED, start_s: float = 0.0) -> stream.Replay:
        speed = check_speed(speed)
        start_s = check_time(start_s, "start_s")
        info = await asyncio.to_thread(self.store.get, session_id)
        if info["state"] == "recording":
            raise Conflict(f"session {session_id} is still recording: stop it before replaying it")
        if not info["samples"]:
            raise Conflict(f"session {session_id} has no samples to replay")
        async with self._lock:
            await self._halt()
            self.session = info
            self.speed = speed
            self.position_s = min(info["first_s"] + start_s, info["last_s"])
            self._play()
            state = self.state(gap=True)
        self._send(state)
        return state

    async def pause(self) -> stream.Replay:
        async with self._lock:
            self._need()
            if self.playing:
                self.position_s = self.now_s()
                await self._halt()
            state = self.state()
        self._send(state)
        return state

    async def resume(self) -> stream.Replay:
        async with self._lock:
            s = self._need()
            if not self.playing:
                if self.position_s >= s["last_s"]:
                    self.position_s = s["first_s"]
                self._play()
            state = self.state()
        self._send(state)
        return state

    async def seek(self, t_s: float) -> stream.Replay:
        """Jump to ``t_s`` seconds from the session's start (clamped to its end)."""
        t_s = check_time(t_s)
        async with self._lock:
            s = self._need()
            was_playing = self.playing
            await self._halt()
            self.position_s = min(s["first_s"] + t_s, s["last_s"])
            if was_playing:
                self._play()
            state = self.state(gap=True)
        self._send(state)
        if not was_playing:
            await self._show_one(self.position_s)
        return state

    async def set_speed(self, speed: float) -> stream.Replay:
        speed = check_speed(speed)
        async with self._lock:
            self._need()
            self.position_s = self.now_s()
            self.speed = speed
            if self.playing:
                self._anchor = (time.monotonic(), self.position_s)
                self._wake.set()
            state = self.state()
        self._send(state)
        return state

    async def stop(self, notify: bool = True) -> None:
        async with self._lock:
            await self._halt()
            was = self.session is not None
            self.session = None
        if was and notify:
            self._send(stream.Replay(state="stopped", session_id=None, gap=True))

    def _need(self) -> dict[str, Any]:
        if self.session is None:
            raise Conflict("this viewer is not replaying: POST /api/replay first")
        return self.session

    def _play(self) -> None:
        self.playing = True
        self._anchor = (time.monotonic(), self.position_s)
        self._task = asyncio.create_task(self._run(self.position_s), name="replay")

    async def _halt(self) -> None:
        """Stop the player task (and wait until it has stopped); keep the position."""
        self.playing = False
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    async def _show_one(self, t_s: float) -> None:
        """While paused, a seek shows the sample there (so the charts and the 3D view move)."""
        s = self.session
        if s is None:
            return
        rows = await asyncio.to_thread(self.store.sample_rows, s["id"], COLUMNS, t_s, 1)
        if rows:
            self._send(sample_message(rows[0]))

    # --- the player ------------------------------------------------------------------------------
    async def _run(self, from_s: float) -> None:
        s = self.session
        assert s is not None
        sid = s["id"]
        fins = await asyncio.to_thread(self.store.fins, sid, from_s, None)
        fin_i = 0
        after: tuple[float, int] | None = None
        while True:
            rows = await asyncio.to_thread(self.store.sample_rows, sid, COLUMNS, from_s, CHUNK, after)
            if not rows:
                break
            after = (rows[-1][0], rows[-1][-1])
            i = 0
            while i < len(rows):
                wait = self._wall_until(rows[i][0])
                if wait > 0.002:
                    self._wake.clear()
                    try:  # not wait_for: see Subscriber.wait
                        async with asyncio.timeout(wait):
                            await self._wake.wait()
                    except TimeoutError:
                        pass
                    continue  # the speed may have changed: look again
                now_s = self.now_s()
                while i < len(rows) and rows[i][0] <= now_s + 0.002:
                    while fin_i < len(fins) and fins[fin_i][0] <= rows[i][0]:
                        self._send(fins_message(fins[fin_i]))
                        fin_i += 1
                    self._send(sample_message(rows[i]))
                    self.position_s = rows[i][0]
                    self.published += 1
                    i += 1
                await asyncio.sleep(0)
        self.position_s = s["last_s"]
        self.playing = False
        self._task = None
        self._send(self.state())

    def _wall_until(self, sess_s: float) -> float:
        mono0, sess0 = self._anchor
        return mono0 + (sess_s - sess0) / self.speed - time.monotonic()
