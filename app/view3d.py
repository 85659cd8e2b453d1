"""The 3D view (viser): the only place that turns model frames into scene nodes.

The fish swims at the estimated pose (x, y, heading: ``model.estimator``, the model corrected by
the IMU) with a trail of its path, which breaks at every gap (a link drop, a reconnect, a seek)
and where the pose's source changes; a sample without an estimate (a replay, an older session,
the model not knowing) puts it at the open-loop prediction's pose, as before. The open-loop
prediction swims beside it as a faint ghost ("show the open-loop ghost", on by default, for every
viewer), shown only while there is an estimate to differ from. Its fins are plates oriented from the servo
angles through [Ry Rz Ry] (the prediction's, which follow the robot's reported phase; the
last reported ``$FIN`` angles when there is no prediction); arrows show each fin's predicted
force; an orange wire hull shows the measured attitude from the IMU (AttitudeFilter); a
grid marks the tank floor (10 m, moved with the fish in whole 1 m sections: it never ends).

Every viewer sees the live fish in the shared scene. A dashboard that replays a session
embeds the 3D view with its own viewer id (``?websocket=ws://HOST:PORT/view/ID``): that
viewer's viser client then gets its own copy of the fish, which shadows the shared one and
shows the replay, while everyone else stays live. "Follow the fish" is each viewer's own
option (on by default): that viewer's camera looks at the fish wherever it swims, from the angle
and distance the viewer chose (kept between ``CAMERA_MIN_M`` and ``CAMERA_MAX_M``), set whole at
every frame so that nothing accumulates however long it swims. The control panel starts folded
for every viewer (the dashboard embeds the view in a small cell: the fish first). It updates at
up to 20 frames a second from its own hub subscription, so it never slows the live stream. viser
runs its own thread: its callbacks hand over to the event loop, which owns every bit of state here.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import re
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from app import stream
from app.hub import Hub, Subscriber
from model import FishParams
from model._typing import FloatArray
from model.attitude import AttitudeFilter
from model.params import DEG
from model.servos import orientation

log = logging.getLogger("fintwin.view3d")
FPS = 20.0  # scene updates per second: smooth for a 1 Hz fin beat, light on laptops
TRAIL_POINTS = 600
FORCE_SCALE_M_PER_N = 0.4
TRAIL_EVERY = 10  # frames between trail updates (the trail is the heaviest node to send)
GAP_S = 0.5  # a jump of robot time this large breaks the trail
SETTLE_S = 0.3  # a track quiet this long (wall time) gets its trail's last points at once
FLOOR_M = 10.0  # the floor grid's side
FLOOR_SECTION_M = 1.0  # its thick lines; it moves with the fish in whole sections
FLOOR_Z_M = -0.3
VIEW_PATH = re.compile(r"^/view/([A-Za-z0-9_.:-]{1,64})$")
CAMERA_OFFSET_M = (-0.32, -0.38, 0.26)  # where a following camera starts, from the fish
CAMERA_MIN_M, CAMERA_MAX_M = 0.15, 3.0  # how near and far a following camera may be


def floor_centre(x_m: float, y_m: float) -> tuple[float, float]:
    """Where the floor grid goes under a fish at (x, y): the nearest whole section, so its lines
    stay where they were on the tank floor while it follows the fish."""
    return (round(x_m / FLOOR_SECTION_M) * FLOOR_SECTION_M, round(y_m / FLOOR_SECTION_M) * FLOOR_SECTION_M)


def ellipsoid_mesh(
    length_m: float, diameter_m: float, n_lat: int = 16, n_lon: int = 24
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """Vertices and triangles of an ellipsoid of revolution about body x."""
    lat = np.linspace(0, math.pi, n_lat + 1)
    lon = np.linspace(0, 2 * math.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    verts = np.stack(
        [np.cos(la) * length_m / 2, np.sin(la) * np.cos(lo) * diameter_m / 2, np.sin(la) * np.sin(lo) * diameter_m / 2],
        axis=-1,
    ).reshape(-1, 3)
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [(a, c, b), (b, c, d)]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def wxyz(R: Rotation) -> FloatArray:
    q: FloatArray = R.as_quat(scalar_first=True)
    return q


class Track:
    """The fish as one source shows it (live, or one viewer's replay): the latest sample, the
    measured attitude, the fins, and the trail as polylines broken at gaps."""

    def __init__(self) -> None:
        self.attitude = AttitudeFilter()
        self.trail: list[list[tuple[float, float]]] = [[]]
        self.latest: stream.Sample | None = None
        self.fins_deg: list[float] = [0.0] * 6
        self.last_t: float | None = None
        self.estimated: bool | None = None  # whether the trail's current line follows the estimate
        # what changed, counted, so that each fish drawn from this track (the shared one, or
        # every viser client of a replaying viewer) knows for itself what it has not yet sent
        self.version = 0  # anything at all
        self.trail_version = 0  # the trail's points
        self.touched_s = time.monotonic()

    def break_trail(self, attitude: bool = True) -> None:
        if self.trail[-1]:
            self.trail.append([])
        if attitude:
            self.attitude.reset()
            self.last_t = None

    def clear(self) -> None:
        self.trail = [[]]
        self.trail_version += 1
        self.version += 1
        self.touched_s = time.monotonic()

    def take(self, v: Any) -> None:
        self.version += 1
        self.touched_s = time.monotonic()
        if isinstance(v, stream.Fins):
            if self.latest is None or self.latest.pred is None:
                self.fins_deg = [*v.left_deg, *v.right_deg]
            return
        if isinstance(v, stream.Replay):
            if v.gap:
                self.break_trail()
            return
        if not isinstance(v, stream.Sample):
            return
        if self.last_t is not None and not 0 <= v.t_s - self.last_t < GAP_S:
            self.break_trail()
        self.last_t = v.t_s
        self.attitude.update(v.t_s, v.meas.gyro_rad_s, v.meas.accel_m_s2)
        p = v.pred
        if p is not None:
            self.fins_deg = p.fins_deg
        at = v.est if v.est is not None else p  # the pose drawn: the estimate's, else the prediction's
        if at is not None:
            if self.estimated is not None and self.estimated != (v.est is not None):
                self.break_trail(attitude=False)  # never a line from one pose's path to the other's
            self.estimated = v.est is not None
            line = self.trail[-1]
            if not line or math.dist(line[-1], (at.x_m, at.y_m)) > 0.005:
                line.append((at.x_m, at.y_m))
                self.trail_version += 1
                total = sum(len(seg) for seg in self.trail)
                while total > TRAIL_POINTS and self.trail:
                    if len(self.trail[0]) > 1:
                        self.trail[0].pop(0)
                    else:
                        self.trail.pop(0)
                    total -= 1
                if not self.trail:
                    self.trail = [[]]
        self.latest = v

    def pose(self) -> tuple[float, float, float]:
        """The fish's pose: the estimate's, the prediction's without one, the origin with neither."""
        v = self.latest
        at = None if v is None else v.est if v.est is not None else v.pred
        return (at.x_m, at.y_m, at.heading_rad) if at is not None else (0.0, 0.0, 0.0)

    def ghost_pose(self) -> tuple[float, float, float] | None:
        """The open-loop prediction's pose, when it differs from the fish's (there is an estimate)."""
        v = self.latest
        if v is None or v.est is None or v.pred is None:
            return None
        return (v.pred.x_m, v.pred.y_m, v.pred.heading_rad)

    def segments(self) -> np.ndarray:
        """The trail as line segments (never across a break)."""
        segs = []
        for line in self.trail:
            if len(line) > 1:
                pts = np.array([(x, y, -0.02) for x, y in line], dtype=np.float32)
                segs.append(np.stack([pts[:-1], pts[1:]], axis=1))
        return np.concatenate(segs) if segs else np.zeros((1, 2, 3), dtype=np.float32)


class FishNodes:
    """The fish's nodes in one scope: the shared scene, or one viewer's own (same names, so
    a viewer's copy shadows the shared one)."""

    def __init__(self, scene: Any, params: FishParams) -> None:
        p = params
        self.params = params
        verts, faces = ellipsoid_mesh(p.body.length_m, p.body.diameter_m)
        self.fish = scene.add_frame("/fish", show_axes=True, axes_length=0.08, axes_radius=0.003)
        self.handles = [
            self.fish,
            scene.add_mesh_simple(
                "/fish/body", verts, faces, color=(70, 140, 220), opacity=0.85, cast_shadow=False, receive_shadow=False
            ),
            scene.add_icosphere(
                "/fish/nose",
                radius=0.008,
                color=(250, 250, 250),
                position=(p.body.length_m / 2, 0, 0),
                cast_shadow=False,
                receive_shadow=False,
            ),
        ]
        self.fins = {}
        for side, sigma in (("left", 1.0), ("right", -1.0)):
            fr = scene.add_frame(
                f"/fish/{side}", show_axes=False, position=(p.fin.pivot_x_m, sigma * p.fin.pivot_lateral_m, 0.0)
            )
            plate = scene.add_box(
                f"/fish/{side}/plate",
                color=(230, 190, 60) if sigma > 0 else (230, 120, 60),
                dimensions=(p.fin.chord_m, p.fin.span_m, 0.003),
                position=(0.0, sigma * (p.fin.pivot_to_tip_m - p.fin.span_m / 2), 0.0),
                cast_shadow=False,
                receive_shadow=False,
            )
            self.fins[side] = fr
            self.handles += [fr, plate]
        # the open-loop prediction: a faint body, hidden while there is no estimate (it is the fish then)
        self.ghost = scene.add_frame("/ghost", show_axes=False, visible=False)
        self.handles += [
            self.ghost,
            scene.add_mesh_simple(
                "/ghost/body",
                verts,
                faces,
                color=(170, 180, 200),
                opacity=0.25,
                cast_shadow=False,
                receive_shadow=False,
            ),
        ]
        self.ghost_shown = False
        self.measured = scene.add_frame("/measured", show_axes=False)
        hull = scene.add_mesh_simple(
            "/measured/hull",
            verts * 1.04,
            faces,
            color=(255, 140, 0),
            wireframe=True,
            opacity=0.5,
            cast_shadow=False,
            receive_shadow=False,
        )
        self.forces = scene.add_line_segments(
            "/forces", np.zeros((2, 2, 3), dtype=np.float32), colors=(220, 30, 30), thickness=0.004
        )
        self.trail = scene.add_line_segments(
            "/trail", np.zeros((1, 2, 3), dtype=np.float32), colors=(120, 120, 120), thickness=0.002
        )
        # a floor of 10 m with 0.25 m cells (a finer, wider one costs the page several frames a
        # second in software WebGL, docs/dashboard.md), kept under the fish in whole sections, so
        # that it looks fixed and never ends (the fish swims off a fixed 10 m in half a minute)
        self.floor = scene.add_grid(
            "/floor",
            width=FLOOR_M,
            height=FLOOR_M,
            plane="xy",
            cell_size=0.25,
            section_size=FLOOR_SECTION_M,
            shadow_opacity=0.0,
            position=(0.0, 0.0, FLOOR_Z_M),
        )
        self.floor_at = (0.0, 0.0)
        self.handles += [self.measured, hull, self.forces, self.trail, self.floor]
        self.frames = 0
        self.drawn = -1  # the track's version last drawn here
        self.trail_drawn = -1  # its trail version last sent here
        self.trail_frame = -TRAIL_EVERY

    def due(self, track: Track, now_s: float) -> bool:
        """Whether ``track`` has anything this fish has not shown: a pose, or trail points (every
        ``TRAIL_EVERY`` frames while it moves, at once when it has been quiet ``SETTLE_S``)."""
        if track.latest is None:
            return False
        return track.version != self.drawn or self._trail_due(track, now_s)

    def _trail_due(self, track: Track, now_s: float) -> bool:
        return track.trail_version != self.trail_drawn and (
            self.frames - self.trail_frame >= TRAIL_EVERY or now_s - track.touched_s >= SETTLE_S
        )

    def show(self, track: Track, now_s: float, ghost: bool = True) -> None:
        """Draw ``track`` (what ``due`` said is new); the open-loop ghost too if ``ghost``."""
        x, y, psi = track.pose()
        yaw = Rotation.from_euler("z", psi)
        self.fish.position = (x, y, 0.0)
        self.fish.wxyz = wxyz(yaw)
        gp = track.ghost_pose() if ghost else None
        if gp is not None:
            self.ghost.position = (gp[0], gp[1], 0.0)
            self.ghost.wxyz = wxyz(Rotation.from_euler("z", gp[2]))
        if (gp is not None) != self.ghost_shown:
            self.ghost_shown = gp is not None
            self.ghost.visible = self.ghost_shown
        for side, k in (("left", 0), ("right", 3)):
            th = [a * DEG for a in track.fins_deg[k : k + 3]]
            self.fins[side].wxyz = wxyz(orientation(*th))
        self.measured.position = (x, y, 0.0)
        at = floor_centre(x, y)
        if at != self.floor_at:
            self.floor.position = (*at, FLOOR_Z_M)
            self.floor_at = at
        self.measured.wxyz = wxyz(track.attitude.q)
        pred = None if track.latest is None else track.latest.pred
        if pred is not None:
            fin = self.params.fin
            seg = []
            for sigma, force in ((1.0, pred.fin_force_N[0]), (-1.0, pred.fin_force_N[1])):
                base_b = np.array([fin.pivot_x_m, sigma * (fin.pivot_lateral_m + fin.pivot_to_tip_m / 2), 0.0])
                tip_b = base_b + FORCE_SCALE_M_PER_N * np.array([force[0], force[1], 0.0])
                seg.append([yaw.apply(base_b) + (x, y, 0.0), yaw.apply(tip_b) + (x, y, 0.0)])
            self.forces.points = np.array(seg, dtype=np.float32)
        if self._trail_due(track, now_s):
            self.trail.points = track.segments()
            self.trail_drawn = track.trail_version
            self.trail_frame = self.frames
        self.drawn = track.version
        self.frames += 1

    def remove(self) -> None:
        for h in reversed(self.handles):
            with contextlib.suppress(Exception):  # the client went away first
                h.remove()


class Scene3D:
    """Owns the viser server and every node in it."""

    def __init__(self, hub: Hub, params: FishParams, host: str, port: int) -> None:
        self.hub = hub
        self.params = params
        self.host = host
        self.requested_port = port
        self.server: Any = None
        self.live = Track()
        self.frames = 0
        self.show_ghost = True  # the open-loop ghost beside the estimated fish (a GUI checkbox)
        self.ghost_box: Any = None
        self._task: asyncio.Task[None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._clients: dict[int, dict[str, Any]] = {}  # viser client id -> its view id, follow, camera
        self._replays: dict[str, Track] = {}  # view id -> the replay it shows
        self._nodes: dict[int, FishNodes] = {}  # viser client id -> its own fish (while replaying)
        self.shared: FishNodes | None = None

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.get_port())

    async def start(self) -> None:
        import viser

        self._loop = asyncio.get_running_loop()
        self.server = await asyncio.to_thread(
            viser.ViserServer, host=self.host, port=self.requested_port, verbose=False
        )
        self._build()
        sub = self.hub.subscribe("view3d", maxsize=400, types=("sample", "fins"))  # before start returns
        self._task = asyncio.create_task(self._run(sub), name="view3d")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self.server is not None:
            await asyncio.to_thread(self.server.stop)

    def _build(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="small", show_logo=False, show_share_button=False)
        gui.main_panel.minimize()  # embedded in the dashboard: the fish first
        gui.add_markdown(
            "blue: the fish as estimated (the model corrected by the IMU; the prediction when "
            "there is no estimate) · faint: the open-loop prediction · orange wire: the attitude "
            "the IMU measures · red: predicted fin forces · grey: the path (broken at gaps)"
        )
        ghost = gui.add_checkbox("show the open-loop ghost", initial_value=True)
        ghost.on_update(lambda _: self._handover(self.set_ghost, bool(ghost.value)))
        self.ghost_box = ghost
        s = self.server.scene
        s.set_up_direction("+z")
        # no shadow maps: in software WebGL (a lab PC without a GPU, headless Chromium) each
        # shadow-casting light renders the scene once more per frame (docs/benchmarks.md)
        s.configure_default_lights(enabled=True, cast_shadow=False)
        self.shared = FishNodes(s, self.params)
        self.server.initial_camera.position = CAMERA_OFFSET_M
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self.server.on_client_connect(lambda client: self._handover(self._connected, client))
        self.server.on_client_disconnect(lambda client: self._handover(self._disconnected, client.client_id))

    # --- viser's thread hands over to the loop ---------------------------------------------------
    def _handover(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(fn, *args)

    def _connected(self, client: Any) -> None:
        view_id = self._view_of(client.client_id)
        state: dict[str, Any] = {"client": client, "view": view_id, "follow": True, "last": None}
        self._clients[client.client_id] = state
        follow = client.gui.add_checkbox("follow the fish", initial_value=True)
        follow.on_update(lambda _: self._handover(self._set_follow, client.client_id, bool(follow.value)))
        clear = client.gui.add_button("clear the trail")
        clear.on_click(lambda _: self._handover(self._clear_trail, view_id))
        with contextlib.suppress(Exception):  # folded for this client too (its own controls were just added)
            client.gui.main_panel.minimize()
        if view_id is not None and view_id in self._replays:
            self._nodes[client.client_id] = FishNodes(client.scene, self.params)

    def _disconnected(self, client_id: int) -> None:
        self._clients.pop(client_id, None)
        self._nodes.pop(client_id, None)

    def set_ghost(self, on: bool) -> None:
        """Show the open-loop ghost, or not (for every viewer: it is part of the shared scene)."""
        if on == self.show_ghost:
            return
        self.show_ghost = on
        for nodes, _ in self.shown():
            nodes.drawn = -1  # drawn again at the next frame, with or without it

    def _set_follow(self, client_id: int, on: bool) -> None:
        if client_id in self._clients:
            self._clients[client_id]["follow"] = on
            self._clients[client_id]["last"] = None

    def _clear_trail(self, view_id: str | None) -> None:
        track = self._replays.get(view_id) if view_id else None
        (track or self.live).clear()

    def _view_of(self, client_id: int) -> str | None:
        """The dashboard viewer a viser client belongs to: the path its websocket opened
        (``/view/ID``, from the iframe's ``?websocket=``). Reads viser 1.1's connection table."""
        try:
            conn = self.server._websock_server._live_connections[client_id]
            m = VIEW_PATH.match(conn.request.path.partition("?")[0])
        except (AttributeError, KeyError):
            return None
        return m.group(1) if m else None

    # --- replays, per dashboard viewer -------------------------------------------------------
    def view_sink(self, view_id: str) -> Callable[[stream.Wire], None]:
        """Where a viewer's replay sends its messages: that viewer's own fish."""

        def sink(v: stream.Wire) -> None:
            if isinstance(v, stream.Replay) and v.state == "stopped":
                self.detach_view(view_id)
                return
            track = self._replays.get(view_id)
            if track is None:
                track = self._replays[view_id] = Track()
                for cid, st in self._clients.items():
                    if st["view"] == view_id and cid not in self._nodes:
                        self._nodes[cid] = FishNodes(st["client"].scene, self.params)
            track.take(v)

        return sink

    def detach_view(self, view_id: str) -> None:
        """The viewer is live again (or gone): its viser clients show the shared fish."""
        self._replays.pop(view_id, None)
        for cid, st in self._clients.items():
            if st["view"] == view_id:
                nodes = self._nodes.pop(cid, None)
                if nodes is not None:
                    nodes.remove()
                st["last"] = None

    # --- the loop ----------------------------------------------------------------------------
    async def _run(self, sub: Subscriber) -> None:
        try:
            loop = asyncio.get_running_loop()
            next_frame = loop.time()
            while not sub.closed:
                # a message, or a frame's time: a replay feeds its viewer's track directly, not
                # through the hub, and must be drawn when the live stream is silent too
                await sub.wait(1.0 / FPS)
                wait = next_frame - loop.time()
                if wait > 0:
                    await asyncio.sleep(wait)
                for msg in sub.take():
                    self.live.take(msg.value)
                if self.render():
                    next_frame = loop.time() + 1.0 / FPS
        except asyncio.CancelledError:
            pass
        except Exception:  # the view must never take the server down
            log.exception("3D view stopped")
        finally:
            sub.close()

    def shown(self) -> list[tuple[FishNodes, Track]]:
        """Every fish in the scene with the track it shows: the shared live one, and each
        replaying viewer's viser clients' own."""
        assert self.shared is not None
        pairs = [(self.shared, self.live)]
        for cid, nodes in self._nodes.items():
            st = self._clients.get(cid)
            track = self._replays.get(st["view"]) if st else None
            if track is not None:
                pairs.append((nodes, track))
        return pairs

    def render(self) -> bool:
        """One frame: every fish that has something it has not shown, every following camera
        whose fish moved. Nothing is sent when nothing changed; False then."""
        now_s = time.monotonic()
        due = [(nodes, track) for nodes, track in self.shown() if nodes.due(track, now_s)]
        moves = [
            (st, track)
            for st in self._clients.values()
            if st["follow"]
            for track in (self._replays.get(st["view"], self.live),)
            if track.latest is not None and st["last"] != track.pose()[:2]
        ]
        if not due and not moves:
            return False
        with self.server.atomic():
            for nodes, track in due:
                nodes.show(track, now_s, ghost=self.show_ghost)
            for st, track in moves:
                self._follow(st, track)
        self.frames += 1
        return True

    def _follow(self, st: dict[str, Any], track: Track) -> None:
        """Keep this viewer's camera on the fish: it looks at the fish, from where the viewer put
        it relative to the fish (its orbit: direction and distance, the distance kept within
        ``CAMERA_MIN_M``..``CAMERA_MAX_M``). Both are set whole each time from the fish's pose and
        the orbit kept here, never moved by increments, so nothing drifts over a long swim. The
        orbit is the viewer's when the camera its client reports is one this did not set but looks
        where this did (the viewer orbited or zoomed about the fish); a report that mixes two of
        this one's own settings (the client applied one message of a pair) is not the viewer's."""
        x, y, _ = track.pose()
        st["last"] = (x, y)
        cam = st["client"].camera
        with contextlib.suppress(Exception), st["client"].atomic():  # the client may be going away
            sets: deque[tuple[np.ndarray, np.ndarray]] = st.setdefault("sets", deque(maxlen=40))
            pos, look = np.asarray(cam.position, dtype=float), np.asarray(cam.look_at, dtype=float)
            offset = st.get("offset")
            if offset is None:  # a camera that starts following: the usual view of the fish
                offset = np.array(CAMERA_OFFSET_M, dtype=float)
            elif _viewers_orbit(pos, look, offset, sets):
                offset = camera_offset(pos - look)
            st["offset"] = offset
            target = np.array([x, y, 0.0])
            cam.position = tuple(target + offset)  # (viser moves look_at by as much)
            cam.look_at = tuple(target)
            sets.append((target + offset, target))


def _near(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.all(np.abs(a - b) < 1e-4))


def _viewers_orbit(
    pos: FloatArray, look: FloatArray, offset: FloatArray, sets: deque[tuple[FloatArray, FloatArray]]
) -> bool:
    """Whether the camera a client reports (``pos``, ``look``) is the viewer's own orbit about the
    fish: it looks where this server last looked (one of its last two settings: a client that
    is behind reports an older one), from a place this server never set, and it is not the
    camera trailing the fish (a change of the orbit against the fish's way over the last
    second, no longer than that way: what a client that lags or eases its camera reports). A
    CI run whose page was slow took such reports for the viewer's: the camera fell behind the
    fish report by report, to its far limit (3 of the fish's pixels after 10 minutes)."""
    recent = list(sets)[-2:]
    if not any(_near(look, lk) for _, lk in recent) or any(_near(pos, ps) for ps, _ in sets):
        return False
    change = (pos - look) - offset
    way = sets[-1][1] - sets[max(0, len(sets) - 1 - int(FPS))][1]  # the fish's way, about a second
    n_change, n_way = float(np.linalg.norm(change)), float(np.linalg.norm(way))
    trailing = n_way > 1e-6 and n_change <= 1.5 * n_way and float(change @ way) < -0.8 * n_change * n_way
    return not trailing


def camera_offset(offset: FloatArray) -> FloatArray:
    """A following camera's place relative to the fish: the viewer's own, its distance kept within
    ``CAMERA_MIN_M``..``CAMERA_MAX_M``; the default when it is not a usable one (not finite, or
    nothing)."""
    d = float(np.linalg.norm(offset)) if np.all(np.isfinite(offset)) else 0.0
    if d < 1e-6:
        return np.array(CAMERA_OFFSET_M, dtype=float)
    return offset * (min(max(d, CAMERA_MIN_M), CAMERA_MAX_M) / d)
