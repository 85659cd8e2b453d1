"""The recorder: a hub subscriber that keeps a session of the live stream.

Its task collects the hub's messages and hands them over at most every BATCH_S; its own
thread writes each batch in one transaction on its own connection. So a crash or a
``kill -9`` loses at most the last batch or two (a few tenths of a second), and a slow disk
only fills the recorder's own queue (60 s deep), never the live stream's.

A storage fault (a full disk) stops the recording at once, loudly and once: one log line, one
``session`` event (state ``cut``), the session keeps every row written before the fault and
records where it was cut; the live stream goes on and ``stop`` answers as usual.
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from app import stream
from app.hub import Hub, Subscriber
from app.session.faults import Conflict, DiskFull, StoreError, is_disk_full
from app.session.schema import PRED, PRED_KEYS
from app.session.store import Store, pack_extra

if TYPE_CHECKING:
    from app.twin import Twin

log = logging.getLogger("fintwin.recorder")
BATCH_S = 0.2
QUEUE = 100_000  # messages the recorder's subscription holds (minutes at 100 Hz)
_NONE_PRED: tuple[float | None, ...] = (None,) * len(PRED)


@dataclass
class _Batch:
    samples: list[tuple[Any, ...]] = field(default_factory=list)
    fins: list[tuple[Any, ...]] = field(default_factory=list)
    events: list[tuple[Any, ...]] = field(default_factory=list)

    def __bool__(self) -> bool:
        return bool(self.samples or self.fins or self.events)


class Recorder:
    def __init__(self, store: Store, hub: Hub) -> None:
        self.store = store
        self.hub = hub
        self.session_id: int | None = None
        self.name = ""
        self.started_wall = 0.0
        self.written = {"samples": 0, "fins": 0, "events": 0}
        self.error = ""
        self._task: asyncio.Task[None] | None = None
        self._thread: threading.Thread | None = None
        self._q: queue.Queue[_Batch | None] = queue.Queue(maxsize=300)
        self._seq = {"sample": 0, "fin": 0, "event": 0}
        self._last_t: float | None = None
        self._sess_s = 0.0
        self._last_robot_t = 0.0
        self._sub: Subscriber | None = None
        self._early: list[stream.Event] = []  # events before the first sample: no robot time yet
        self._loop: asyncio.AbstractEventLoop | None = None
        self.cut: tuple[float | None, str] | None = None  # (session time kept to, why) after a fault
        self._closed = False  # the fault's handler closed the session
        self.on_cut: Callable[[int, float | None, str], None] | None = None  # set by the server

    @property
    def recording(self) -> bool:
        return self.session_id is not None

    def status(self) -> stream.RecordingState | None:
        if self.session_id is None:
            return None
        return stream.RecordingState(
            session_id=self.session_id,
            name=self.name,
            since_wall_s=self.started_wall,
            duration_s=round(self._sess_s, 2),
            samples=self.written["samples"],
            fins=self.written["fins"],
            events=self.written["events"],
            error=self.error,
            drops=self._sub.drops if self._sub is not None else 0,
        )

    def session_time(self, t_s: float) -> float | None:
        """The session time of robot time ``t_s`` in the recording (None before its first
        sample). A time ahead of the last sample is that sample's (a clock read a moment ago)."""
        if self._last_t is None:
            return None
        return self._sess_s - (self._last_robot_t - t_s)

    @property
    def now_s(self) -> float:
        """Session time of the last sample recorded (0 before the first)."""
        return self._sess_s

    @property
    def last_robot_t(self) -> float | None:
        return self._last_t

    # --- life cycle --------------------------------------------------------------------------
    async def start(
        self, name: str, notes: str, link_url: str, hello: dict[str, Any] | None, model: dict[str, Any]
    ) -> int:
        if self.recording:
            raise Conflict(f"session {self.session_id} is recording: stop it first")
        self._loop = asyncio.get_running_loop()
        await asyncio.to_thread(self.store.keep_reserve)  # space to close it cleanly if the disk fills
        sid: int = await asyncio.to_thread(self.store.create, name, notes, link_url, hello, model)
        self.session_id, self.name, self.started_wall = sid, name, time.time()
        self.cut = None
        self._closed = False
        self.written = {"samples": 0, "fins": 0, "events": 0}
        self.error = ""
        self._seq = {"sample": 0, "fin": 0, "event": 0}
        self._last_t, self._sess_s = None, 0.0
        self._early = []
        self._q = queue.Queue(maxsize=300)
        self._sub = self.hub.subscribe(
            f"recorder:{sid}", maxsize=QUEUE, types=("sample", "fins", "event"), replay_state=False
        )
        self._thread = threading.Thread(target=self._writer, args=(sid, self._q), name=f"recorder-{sid}", daemon=True)
        self._thread.start()
        self._task = asyncio.create_task(self._collect(), name=f"recorder-{sid}")
        return sid

    async def stop(self) -> int | None:
        """Write what is left, close the session (its summaries are built), stop."""
        sid = self.session_id
        if sid is None or self._sub is None or self._task is None or self._thread is None:
            return None
        self._sub.close()  # the collector drains what is waiting and returns
        failed: BaseException | None
        (failed,) = await asyncio.gather(self._task, return_exceptions=True)
        if isinstance(failed, BaseException):
            log.error("recording session %s: the collector failed: %r", sid, failed)
        await asyncio.to_thread(self._q.put, None)
        await asyncio.to_thread(self._thread.join)
        self.session_id = None
        if self._closed:
            return sid  # the storage fault closed it, as far as it was kept
        try:
            await asyncio.to_thread(self.store.finish, sid, "done")
        except StoreError as exc:
            # the disk is full: the session is closed as 'interrupted' when the store next opens
            log.warning("session %s could not be closed (%s): it will show as interrupted", sid, exc)
        return sid

    # --- the event loop's side ---------------------------------------------------------------
    async def _collect(self) -> None:
        """Batch the subscriber's messages for the writer: every ``BATCH_S``, and once more,
        with everything still waiting, when ``stop`` closes the subscriber. Stopping is by
        closing, not by cancelling, so nothing taken from the queue is dropped on the way out."""
        loop = asyncio.get_running_loop()
        sub = self._sub
        assert sub is not None
        batch = _Batch()
        flush_at = loop.time() + BATCH_S
        while not sub.closed:
            await sub.wait(flush_at - loop.time())
            for m in sub.take():
                self._add(m.value, batch)
            if loop.time() >= flush_at:
                if batch:
                    self._hand_over(batch)
                    batch = _Batch()
                flush_at = loop.time() + BATCH_S
        for m in sub.take():
            self._add(m.value, batch)
        early, self._early = self._early, []
        for e in early:  # a session with no sample at all keeps its events
            self._seq["event"] += 1
            batch.events.append(
                (self.session_id, self._seq["event"], e.wall_s, 0.0, e.EVENT_KIND, json.dumps(_details(e)))
            )
        if batch and self.cut is None:
            self._hand_over(batch, block=True)

    def _hand_over(self, batch: _Batch, block: bool = False) -> None:
        try:
            self._q.put(batch, block=block, timeout=5.0 if block else None)
        except queue.Full:  # the disk is far behind: keep the rows, count them lost
            self.error = "the disk cannot keep up: rows were lost"
            log.warning(self.error)

    def _add(self, v: stream.Wire, batch: _Batch) -> None:
        if getattr(v, "source", None) != "live":
            return
        sid = self.session_id
        if isinstance(v, stream.Sample):
            t = v.t_s
            if self._last_t is not None:
                dt = t - self._last_t
                self._sess_s += dt if 0 <= dt < 3600 else 0.01  # a reboot: the clock went back
            self._last_t = self._last_robot_t = t
            early, self._early = self._early, []
            for e in early:  # now they have a robot time: the session's start
                self._add(e, batch)
            self._seq["sample"] += 1
            p = v.pred
            pred: tuple[float | None, ...]
            if p is None:
                pred, extra = _NONE_PRED, None
            else:
                pred = (*p.accel_m_s2, *p.gyro_rad_s, *(getattr(p, k) for k in PRED_KEYS))
                extra = pack_extra(p.fins_deg, p.fin_force_N)
            batch.samples.append(
                (
                    sid,
                    self._seq["sample"],
                    t,
                    self._sess_s,
                    v.phase,
                    *v.meas.accel_m_s2,
                    *v.meas.gyro_rad_s,
                    *pred,
                    extra,
                )
            )
        elif isinstance(v, stream.Fins):
            self._seq["fin"] += 1
            sess = self._sess_s + (v.t_s - self._last_robot_t if self._last_t is not None else 0.0)
            batch.fins.append((sid, self._seq["fin"], v.t_s, sess, v.cycle, *v.left_deg, *v.right_deg))
        elif isinstance(v, stream.Event):
            if self._last_t is None:
                self._early.append(v)
                return
            self._seq["event"] += 1
            data = _details(v)
            data["t_s"] = self._last_robot_t
            batch.events.append((sid, self._seq["event"], v.wall_s, self._sess_s, v.EVENT_KIND, json.dumps(data)))

    # --- the writer's thread -----------------------------------------------------------------
    def _writer(self, sid: int, q: queue.Queue[_Batch | None]) -> None:
        kept_s: float | None = None
        try:
            with self.store.connect() as db:
                while (batch := q.get()) is not None:
                    try:
                        self.store.write(db, batch.samples, batch.fins, batch.events)
                    except Exception as exc:
                        self._fault(sid, kept_s, exc)
                        break
                    self.written["samples"] += len(batch.samples)
                    self.written["fins"] += len(batch.fins)
                    self.written["events"] += len(batch.events)
                    if batch.samples:
                        kept_s = batch.samples[-1][3]
                else:
                    return  # stop(): everything was written
        except Exception as exc:  # the connection itself failed
            self._fault(sid, kept_s, exc)
        while q.get() is not None:  # after a fault nothing more is written
            pass

    def _fault(self, sid: int, kept_s: float | None, exc: BaseException) -> None:
        """A storage fault on the writer's thread: stop the recording where it is, say so once."""
        at = "the start" if kept_s is None else f"t = {kept_s:.2f} s"
        if is_disk_full(exc) or isinstance(exc, DiskFull):
            reason = f"disk full: recording of session {sid} stopped at {at}"
        else:
            reason = f"storage fault ({exc}): recording of session {sid} stopped at {at}"
        self.cut = (kept_s, reason)
        self.error = reason
        log.error(reason)
        self.store.release_reserve()  # the space set aside: enough to close the session
        try:
            self.store.close_cut(sid, kept_s, reason)
            self._closed = True
        except StoreError:
            pass  # closed as 'interrupted' when the store next opens
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._cut_on_loop, sid, kept_s, reason)
            except RuntimeError:
                pass

    def _cut_on_loop(self, sid: int, kept_s: float | None, reason: str) -> None:
        if self.session_id != sid:
            return
        if self._sub is not None:
            self._sub.close()  # nothing more is collected
        if self.on_cut is not None:
            self.on_cut(sid, kept_s, reason)


def _details(e: stream.Event) -> dict[str, Any]:
    """An event's own fields, as the session's event table keeps them (JSON)."""
    d = e.to_dict()
    for k in ("type", "kind", "source", "wall_s"):
        d.pop(k, None)
    return d


async def record_on_connect(recorder: Recorder, hub: Hub, twin: Twin) -> None:
    """``fintwin serve --record``: start a session whenever the robot link comes up and none
    is recording (a drop and return within a session stays in that session)."""
    sub = hub.subscribe("auto-record", types=("event",), replay_state=False)
    try:
        while True:
            for m in await sub.get_batch():
                v = m.value
                if isinstance(v, stream.LinkEvent) and v.state == "up" and not recorder.recording:
                    await twin.start_recording(time.strftime("run %Y-%m-%d %H:%M:%S"), "recorded on connect")
    finally:
        sub.close()
