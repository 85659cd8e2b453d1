"""The 3D view (viser): the only place that turns model frames into scene nodes.

The fish swims at the predicted pose (x, y, heading), with a trail of its path; its fins are
plates oriented from the servo angles through [Ry Rz Ry] (the prediction's, which follow the
robot's reported phase; the last reported $FIN angles when there is no prediction); arrows
show each fin's predicted force; an orange wire hull shows the measured attitude from the IMU
(AttitudeFilter); a grid marks the tank floor. It updates at up to 20 frames a second from
its own hub subscription, so it never slows the live stream.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections import deque

import numpy as np
from scipy.spatial.transform import Rotation

from app.attitude import AttitudeFilter
from app.hub import Hub
from model import FishParams
from model.params import DEG
from model.servos import orientation

log = logging.getLogger("fintwin.view3d")
FPS = 20.0            # scene updates per second: smooth for a 1 Hz fin beat, light on laptops
TRAIL_POINTS = 600
FORCE_SCALE_M_PER_N = 0.4
TRAIL_EVERY = 10          # frames between trail updates (the trail is the heaviest node to send)


def ellipsoid_mesh(length_m: float, diameter_m: float, n_lat: int = 16, n_lon: int = 24):
    """Vertices and triangles of an ellipsoid of revolution about body x."""
    lat = np.linspace(0, math.pi, n_lat + 1)
    lon = np.linspace(0, 2 * math.pi, n_lon, endpoint=False)
    la, lo = np.meshgrid(lat, lon, indexing="ij")
    verts = np.stack([np.cos(la) * length_m / 2, np.sin(la) * np.cos(lo) * diameter_m / 2,
                      np.sin(la) * np.sin(lo) * diameter_m / 2], axis=-1).reshape(-1, 3)
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [(a, c, b), (b, c, d)]
    return verts.astype(np.float32), np.array(faces, dtype=np.uint32)


def wxyz(R: Rotation) -> np.ndarray:
    return R.as_quat(scalar_first=True)


class Scene3D:
    """Owns the viser server and every node in it."""

    def __init__(self, hub: Hub, params: FishParams, host: str, port: int) -> None:
        self.hub = hub
        self.params = params
        self.host = host
        self.requested_port = port
        self.server = None
        self.attitude = AttitudeFilter()
        self.trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.frames = 0
        self._task: asyncio.Task | None = None
        self._latest: dict | None = None
        self._fins_deg: list[float] = [0.0] * 6

    @property
    def port(self) -> int | None:
        return None if self.server is None else int(self.server.get_port())

    async def start(self) -> None:
        import viser

        self.server = await asyncio.to_thread(viser.ViserServer, host=self.host, port=self.requested_port,
                                              verbose=False)
        self._build()
        sub = self.hub.subscribe("view3d", maxsize=400, types=("sample", "fins"))   # before start returns
        self._task = asyncio.create_task(self._run(sub), name="view3d")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
        if self.server is not None:
            await asyncio.to_thread(self.server.stop)

    def _build(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_layout="floating", control_width="small", show_logo=False, show_share_button=False)
        with gui.add_folder("legend and view", expand_by_default=False):   # folded: the fish stays visible
            gui.add_markdown("blue: the predicted fish · orange wire: the attitude the IMU measures · "
                             "red: predicted fin forces")
            self.follow = gui.add_checkbox("follow the fish", initial_value=True)
            gui.add_button("clear the trail").on_click(lambda _: self.trail.clear())
        s = self.server.scene
        p = self.params
        s.set_up_direction("+z")
        self.world = s.add_frame("/world", show_axes=False)     # moves under the fish when following it
        s.add_grid("/world/floor", width=6.0, height=6.0, plane="xy", cell_size=0.1, section_size=0.5,
                   position=(0.0, 0.0, -0.3))
        verts, faces = ellipsoid_mesh(p.body.length_m, p.body.diameter_m)
        self.fish = s.add_frame("/fish", show_axes=True, axes_length=0.08, axes_radius=0.003)
        s.add_mesh_simple("/fish/body", verts, faces, color=(70, 140, 220), opacity=0.85)
        s.add_icosphere("/fish/nose", radius=0.008, color=(250, 250, 250), position=(p.body.length_m / 2, 0, 0))
        self.fins = {}
        for side, sigma in (("left", 1.0), ("right", -1.0)):
            fr = s.add_frame(f"/fish/{side}", show_axes=False,
                             position=(p.fin.pivot_x_m, sigma * p.fin.pivot_lateral_m, 0.0))
            s.add_box(f"/fish/{side}/plate", color=(230, 190, 60) if sigma > 0 else (230, 120, 60),
                      dimensions=(p.fin.chord_m, p.fin.span_m, 0.003),
                      position=(0.0, sigma * (p.fin.pivot_to_tip_m - p.fin.span_m / 2), 0.0))
            self.fins[side] = fr
        self.measured = s.add_frame("/measured", show_axes=False)
        s.add_mesh_simple("/measured/hull", verts * 1.04, faces, color=(255, 140, 0), wireframe=True, opacity=0.5)
        self.forces = s.add_line_segments("/world/forces", np.zeros((2, 2, 3), dtype=np.float32),
                                          colors=(220, 30, 30), thickness=0.004)
        self.trail_node = s.add_line_segments("/world/trail", np.zeros((1, 2, 3), dtype=np.float32),
                                              colors=(120, 120, 120), thickness=0.002)
        self.server.initial_camera.position = (-0.32, -0.38, 0.26)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)

    async def _run(self, sub) -> None:
        try:
            loop = asyncio.get_running_loop()
            next_frame = loop.time()
            while True:
                for msg in await sub.get_batch():
                    self._take(msg.data)
                now = loop.time()
                if now >= next_frame and self._latest is not None:
                    self.render()
                    next_frame = now + 1.0 / FPS
                elif self._latest is not None:
                    await asyncio.sleep(max(0.0, next_frame - now))
        except asyncio.CancelledError:
            pass
        except Exception:          # the view must never take the server down
            log.exception("3D view stopped")
        finally:
            sub.close()

    def _take(self, d: dict) -> None:
        if d["type"] == "fins":
            if self._latest is None or self._latest.get("pred") is None:
                self._fins_deg = d["left_deg"] + d["right_deg"]
            return
        meas = d["meas"]
        self.attitude.update(d["t_s"], meas["gyro_rad_s"], meas["accel_m_s2"])
        pred = d.get("pred")
        if pred is not None:
            self._fins_deg = pred["fins_deg"]
            if not self.trail or math.dist(self.trail[-1], (pred["x_m"], pred["y_m"])) > 0.005:
                self.trail.append((pred["x_m"], pred["y_m"]))
        self._latest = d

    def render(self) -> None:
        d = self._latest
        pred = d.get("pred")
        x, y, psi = (pred["x_m"], pred["y_m"], pred["heading_rad"]) if pred else (0.0, 0.0, 0.0)
        yaw = Rotation.from_euler("z", psi)
        follow = bool(self.follow.value)
        with self.server.atomic():
            self.world.position = (-x, -y, 0.0) if follow else (0.0, 0.0, 0.0)
            self.fish.position = (0.0, 0.0, 0.0) if follow else (x, y, 0.0)
            self.fish.wxyz = wxyz(yaw)
            for side, k in (("left", 0), ("right", 3)):
                th = [a * DEG for a in self._fins_deg[k:k + 3]]
                self.fins[side].wxyz = wxyz(orientation(*th))
            self.measured.position = self.fish.position
            self.measured.wxyz = wxyz(self.attitude.q)
            if pred:
                seg = []
                for side, sigma, force in (("left", 1.0, pred["fin_force_N"][0]), ("right", -1.0, pred["fin_force_N"][1])):
                    base_b = np.array([self.params.fin.pivot_x_m, sigma * (self.params.fin.pivot_lateral_m
                                                                             + self.params.fin.pivot_to_tip_m / 2), 0.0])
                    tip_b = base_b + FORCE_SCALE_M_PER_N * np.array([force[0], force[1], 0.0])
                    seg.append([yaw.apply(base_b) + (x, y, 0.0), yaw.apply(tip_b) + (x, y, 0.0)])
                self.forces.points = np.array(seg, dtype=np.float32)
            if len(self.trail) > 1 and self.frames % TRAIL_EVERY == 0:
                pts = np.array([(px, py, -0.02) for px, py in self.trail], dtype=np.float32)
                self.trail_node.points = np.stack([pts[:-1], pts[1:]], axis=1)
        self.frames += 1
