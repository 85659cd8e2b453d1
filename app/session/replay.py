"""Replay: a recorded session published into the same hub as live, with source "replay".

The dashboard, its charts and the 3D view show it exactly as they show the live robot; a
client tells them apart only by ``source``. Samples carry ``t_s`` = session time (seconds
since the session's first sample; ``robot_t_s`` is the robot's own clock). While a replay
runs, the websockets hold the live samples back (the link, the prediction and the recorder
go on) and nothing is sent to the robot.
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

from app.hub import Hub, Message
from app.session.schema import MEAS, PRED, PRED_KEYS
from app.session.store import BadInput, Conflict, Store, unpack_extra

COLUMNS = ("sess_s", "t_s", "phase", *MEAS, *PRED, "p_extra")
CHUNK = 2000
MIN_SPEED, MAX_SPEED = 0.1, 20.0


def sample_message(row: tuple) -> dict[str, Any]:
    sess_s, t_s, phase = row[0], row[1], row[2]
    meas = row[3:9]
    p = row[9:9 + len(PRED)]
    pred = None
    if p[0] is not None:
        extra = unpack_extra(row[-1])
        fins_deg, forces = extra if extra else ([0.0] * 6, [[0.0, 0.0], [0.0, 0.0]])
        pred = {"accel_m_s2": list(p[0:3]), "gyro_rad_s": list(p[3:6]), **dict(zip(PRED_KEYS, p[6:], strict=True)),
                "fins_deg": fins_deg, "fin_force_N": forces}
    return {"type": "sample", "t_s": sess_s, "robot_t_s": t_s, "source": "replay", "phase": phase,
            "meas": {"accel_m_s2": list(meas[0:3]), "gyro_rad_s": list(meas[3:6])}, "pred": pred}


def check_speed(speed: float) -> float:
    if not (isinstance(speed, int | float) and math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
        raise BadInput(f"speed must be within {MIN_SPEED:g}-{MAX_SPEED:g}")
    return float(speed)


class Replay:
    def __init__(self, store: Store, hub: Hub, on_mode=None) -> None:
        self.store = store
        self.hub = hub
        self.on_mode = on_mode or (lambda mode: None)
        self.session: dict[str, Any] | None = None
        self.speed = 1.0
        self.playing = False
        self.position_s = 0.0          # session time shown last
        self._anchor: tuple[float, float] = (0.0, 0.0)    # (wall, session time) when playing began
        self._task: asyncio.Task | None = None
        self._wake = asyncio.Event()
        self.published = 0

    @property
    def active(self) -> bool:
        return self.session is not None

    def status(self) -> dict[str, Any] | None:
        if self.session is None:
            return None
        s = self.session
        return {"session_id": s["id"], "name": s["name"], "position_s": round(self.now_s(), 3),
                "first_s": s["first_s"], "last_s": s["last_s"], "duration_s": s["duration_s"],
                "speed": self.speed, "playing": self.playing, "ended": self.now_s() >= (s["last_s"] or 0.0)}

    def now_s(self) -> float:
        if not self.playing:
            return self.position_s
        wall0, sess0 = self._anchor
        return min(self.session["last_s"], sess0 + (time.monotonic() - wall0) * self.speed)

    # --- control -----------------------------------------------------------------------------
    async def start(self, session_id: int, speed: float = 1.0, start_s: float | None = None) -> dict:
        speed = check_speed(speed)
        info = await asyncio.to_thread(self.store.get, session_id)
        if info["state"] == "recording":
            raise Conflict(f"session {session_id} is still recording: stop it before replaying it")
        if not info["samples"]:
            raise BadInput(f"session {session_id} has no samples to replay")
        await self.stop(publish=False)
        self.session = info
        self.speed = speed
        first = info["first_s"]
        self.position_s = first if start_s is None else self._clamp(first + start_s)
        self.on_mode("replay")
        self._play()
        self._publish_state()
        return self.status()

    def _clamp(self, t: float) -> float:
        s = self.session
        if not math.isfinite(t):
            raise BadInput("the time must be a number of seconds")
        return min(max(t, s["first_s"]), s["last_s"])

    def _play(self) -> None:
        self.playing = True
        self._anchor = (time.monotonic(), self.position_s)
        self._restart()

    def _restart(self) -> None:
        if self._task is not None:
            self._task.cancel()
        self._task = asyncio.create_task(self._run(self.position_s), name="replay")

    def pause(self) -> dict:
        self._need()
        if self.playing:
            self.position_s = self.now_s()
            self.playing = False
            if self._task is not None:
                self._task.cancel()
        self._publish_state()
        return self.status()

    def resume(self) -> dict:
        self._need()
        if not self.playing:
            if self.position_s >= self.session["last_s"]:
                self.position_s = self.session["first_s"]
            self._play()
        self._publish_state()
        return self.status()

    def seek(self, t_s: float) -> dict:
        """Jump to session time ``t_s`` (seconds from the session's start)."""
        self._need()
        self.position_s = self._clamp(self.session["first_s"] + float(t_s))
        if self.playing:
            self._play()
        else:
            self._show_one(self.position_s)
        self._publish_state()
        return self.status()

    def set_speed(self, speed: float) -> dict:
        self._need()
        speed = check_speed(speed)
        self.position_s = self.now_s()
        self.speed = speed
        if self.playing:
            self._anchor = (time.monotonic(), self.position_s)
            self._wake.set()
        self._publish_state()
        return self.status()

    async def stop(self, publish: bool = True) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        was = self.session is not None
        self.session = None
        self.playing = False
        if was:
            self.on_mode("live")
            if publish:
                self.hub.publish(Message({"type": "event", "kind": "replay", "source": "replay", "wall_s": time.time(),
                                          "state": "stopped"}, kind="event"))

    def _need(self) -> None:
        if self.session is None:
            raise BadInput("no replay is running: POST /api/replay first")

    def _publish_state(self) -> None:
        self.hub.publish(Message({"type": "event", "kind": "replay", "source": "replay", "wall_s": time.time(),
                                  **(self.status() or {})}, kind="event"))

    def _show_one(self, t_s: float) -> None:
        """While paused, a seek shows the sample there (so the 3D view moves)."""
        rows = next(self.store.samples(self.session["id"], COLUMNS, t_s, t_s + 0.05, chunk=1), [])
        if rows:
            self.hub.publish(Message(sample_message(rows[0])))

    # --- the player --------------------------------------------------------------------------
    async def _run(self, from_s: float) -> None:
        sid = self.session["id"]
        samples = self.store.samples(sid, COLUMNS, from_s, None, chunk=CHUNK)
        fins = await asyncio.to_thread(self.store.fins, sid, from_s, None)
        fin_i = 0
        publish = self.hub.publish
        try:
            while True:
                rows = await asyncio.to_thread(next, samples, None)
                if rows is None:
                    break
                i = 0
                while i < len(rows):
                    due_s = rows[i][0]
                    wait = self._wall_until(due_s)
                    if wait > 0.002:
                        self._wake.clear()
                        try:                           # not wait_for: see Subscriber.wait
                            async with asyncio.timeout(wait):
                                await self._wake.wait()
                        except TimeoutError:
                            pass
                        continue                       # the speed may have changed: look again
                    now_s = self.now_s()
                    while i < len(rows) and rows[i][0] <= now_s + 0.002:
                        while fin_i < len(fins) and fins[fin_i][0] <= rows[i][0]:
                            f = fins[fin_i]
                            publish(Message({"type": "fins", "t_s": f[0], "robot_t_s": f[1], "source": "replay",
                                             "cycle": f[2], "left_deg": list(f[3:6]), "right_deg": list(f[6:9])}))
                            fin_i += 1
                        publish(Message(sample_message(rows[i])))
                        self.published += 1
                        i += 1
                    await asyncio.sleep(0)
            self.position_s = self.session["last_s"]
            self.playing = False
            self._publish_state()
        finally:
            samples.close()

    def _wall_until(self, sess_s: float) -> float:
        wall0, sess0 = self._anchor
        return wall0 + (sess_s - sess0) / self.speed - time.monotonic()
