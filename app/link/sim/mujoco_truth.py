"""The MuJoCo truth: a simulated fish with physics of its own, not the model's (``truth=mujoco``,
the default of ``sim://``).

The MJCF is generated here from a :class:`model.FishParams` (:func:`mjcf`), so that the same
``truth.SECTION.FIELD`` names change it; nothing is hand-written apart from the parameters:

- **Hull**: an ellipsoid of the paper's length and diameter (``body.length_m``,
  ``body.diameter_m``) and mass (``body.mass_kg``, or the neutrally buoyant ellipsoid's), on a
  free joint: six degrees of freedom, so roll and pitch exist.
- **Buoyancy**: MuJoCo has none. Every moving body but the hull gets ``gravcomp="1"`` (each
  part's weight is balanced by its own buoyancy: it is neutrally buoyant); the hull gets none,
  and a welded child body of ``BUOY_MASS_KG`` at the centre of buoyancy, ``METACENTRIC_M``
  above the centre of mass, carries ``gravcomp`` = the hull's mass over its own: an upward
  force of the hull's weight there. The fish is then neutrally buoyant with its centre of
  buoyancy above its centre of mass, and a heeled hull feels the righting moment
  m g h sin(roll) and rights itself.
- **Fins**: two plates of the paper's span and chord (``fin.span_m``, ``fin.chord_m``, 2 mm
  thick) covering s_bar in [L - S, L] from the pivot (``fin.pivot_to_tip_m``) at the fin roots
  (``fin.pivot_x_m``, +/- ``fin.pivot_lateral_m``), each on three hinges in the servos'
  [Ry Rz Ry] order (docs/model.md): the nested bodies give R = Ry(theta1) Rz(theta2) Ry(theta3).
  The two intermediate bodies of each chain (a servo horn inside the hull's surface: no water
  reaches them, so no geom) carry a small mass and inertia, as MuJoCo needs.
- **Water**: ``<option density viscosity>`` from ``fluid.density_kg_m3`` and rho nu, and
  ``fluidshape="ellipsoid"`` on every geom in the water (the hull and the plates): MuJoCo's
  own fluid model (its added mass's velocity terms, viscous and quadratic drag, Kutta lift,
  Magnus force), nothing of the model's blade elements. Its coefficients are MuJoCo's defaults
  but two: the hull's blunt drag is ``HULL_BLUNT`` (0.25: MuJoCo writes C rho A |v| v, so this
  is the model's streamlined Cd of 0.5), and the plates have no added mass (their
  ``geom_fluid`` virtual mass and inertia are zeroed after compiling): MuJoCo keeps only the
  velocity (Kirchhoff) terms of added mass, not the acceleration reaction that balances them
  over a stroke, and on a plate that turns that half alone pushed the fish backwards (the
  default gait swam backwards at 0.03 m/s with it, docs/model.md's "free thrust" in reverse).
- **Servos**: ``<position>`` actuators on the six hinges, numbers from a 9 g micro servo's
  datasheet (TowerPro SG90 at 4.8 V: stall torque 1.8 kg cm = 0.177 N m, speed 0.1 s per
  60 deg = 600 deg/s, the same 600 deg/s as ``Servo.max_speed_deg_s``): ``forcerange`` is the
  stall torque; the gain ``SERVO_KP_NM_RAD`` gives the stall torque at ``SERVO_BAND_DEG`` of
  error (the proportional band, assumed); ``dampratio=1``; a reflected gear-train inertia
  ``SERVO_ARMATURE_KG_M2`` (assumed). The speed limit is enforced on the set point: the one
  fed to each actuator moves at most 600 deg/s x 1 ms per 1 ms step toward the command. The
  commands are the firmware's own (``firmware.gait_angles_rad``, the code that makes ``$FIN``
  angles), so a fin lags and saturates as a real one does: the instant feathering of the
  firmware's gait takes a real servo 150 ms for 90 deg.
- **IMU**: MuJoCo ``<accelerometer>`` and ``<gyro>`` sensors on a site at
  ``body.imu_position_m`` (by default 4 cm ahead, 1 cm to the right, 1 cm up) turned by
  ``truth.MISALIGNMENT_DEG`` (unless ``imu_mount=0``), then the parts' bias, noise and
  quantisation (``truth.ImuNoise``, the constants of ``truth.py``).

The knobs (``Knobs``, from the URL): ``fin_flex`` a passive hinge at each fin's root, about its
chord, of that stiffness (N m/rad); ``asym`` the left fin's chord (area) that fraction smaller
(negative: the right's); ``tether`` a linear drag on the hull's translation (N s/m, as damping
of the free joint's translational dofs); ``wall`` a square tank of four plane walls that
distance from the start (contacts with the hull and the fins); ``fault=T:left:0.5`` from robot
time T the left fin's fluid coefficients (drag, lift, added mass: ``model.geom_fluid``) scaled by
0.5, so its force is halved; ``push=T:0.1`` at robot time T a hand pushes the hull along its x
axis for ``PUSH_S`` (50 ms) with the force that changes the surge by +0.1 m/s (the fish's whole
mass times 0.1 m/s over 50 ms; the water's drag takes a little of it): a push is a force, which
the accelerometer feels as a real one does (a velocity set directly would be invisible to any
accelerometer). ``fin.force_scale`` scales both fins' coefficients the same way from the
start, and ``servos.lag_s`` delays the commands.

:meth:`MujocoFish.truth_state` is the truth's own state (pose, body velocities), for tests and
benches only (``SimRobot.truth_state``); the predictor never reads it.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from app.link.sim.firmware import gait_angles_rad
from app.link.sim.truth import DT_S, MISALIGNMENT_DEG, ImuNoise
from model import Body, FishParams
from model.stepper import Hold, Motion

SERVO_STALL_NM = 1.8 * 9.80665e-2  # SG90 datasheet: 1.8 kg cm at 4.8 V
SERVO_SPEED_DEG_S = 60.0 / 0.1  # SG90 datasheet: 0.1 s / 60 deg at 4.8 V
SERVO_BAND_DEG = 5.0  # stall torque at this error (assumed)
SERVO_KP_NM_RAD = SERVO_STALL_NM / math.radians(SERVO_BAND_DEG)
SERVO_ARMATURE_KG_M2 = 5e-5  # gear train's reflected inertia (assumed)
HORN_MASS_KG = 0.002  # each intermediate body of a fin's hinge chain
HORN_INERTIA_KG_M2 = 2e-7
FIN_THICKNESS_M = 0.002
METACENTRIC_M = 0.01  # centre of buoyancy above the centre of mass (assumed)
BUOY_MASS_KG = 0.001
FLEX_DAMPING_NMS_RAD = 2e-4  # of the passive fin joint
IMU_POSITION_M = (0.04, -0.01, 0.01)
MUJOCO_FLUIDCOEF = (0.5, 0.25, 1.5, 1.0, 1.0)  # MuJoCo's defaults: blunt, slender, angular drag, Kutta, Magnus
HULL_BLUNT = 0.25  # MuJoCo's C rho A v^2 = the model's 1/2 rho Cd A v^2 with Cd 0.5
END_STOP_DEG = 5.0  # each hinge's mechanical stop beyond its servo's travel
BLOCK_MS = 1000  # commands made this many steps at a time
PUSH_S = 0.05  # a push's duration (a hand's shove)


def base_params() -> FishParams:
    """The MuJoCo truth's parameters before the URL's ``truth.*`` changes: the model's default
    geometry, the IMU off the centroid."""
    return FishParams(body=Body(imu_position_m=IMU_POSITION_M))


@dataclass(frozen=True)
class Knobs:
    """What a lab meets, from the URL (app/link/sim/options.py documents the syntax)."""

    fin_flex_nm_rad: float | None = None
    asym: float = 0.0
    tether_ns_m: float = 0.0
    wall_m: float | None = None
    faults: tuple[tuple[float, str, float], ...] = ()  # (t_s, side, force factor)
    pushes: tuple[tuple[float, float], ...] = ()  # (t_s, surge change m/s)


def _f(x: float) -> str:
    return f"{x:.9g}"


def _v(*xs: float) -> str:
    return " ".join(_f(x) for x in xs)


def mjcf(params: FishParams, knobs: Knobs = Knobs(), misaligned: bool = True) -> str:
    """The MJCF of the fish described by ``params`` (module docstring)."""
    b, fin, fl = params.body, params.fin, params.fluid
    a, r = b.length_m / 2, b.diameter_m / 2
    mass = b.mass_kg if b.mass_kg is not None else fl.density_kg_m3 * math.pi * b.length_m * b.diameter_m**2 / 6
    buoy = min(BUOY_MASS_KG, mass / 100)
    hull_mass = mass - buoy
    collide = knobs.wall_m is not None
    con = 'contype="1" conaffinity="0"' if collide else 'contype="0" conaffinity="0"'
    x, y, z, w = Rotation.from_euler("xyz", MISALIGNMENT_DEG if misaligned else (0, 0, 0), degrees=True).as_quat()
    imu_quat = (w, x, y, z)  # MuJoCo's order (scipy < 1.14 has no scalar_first)
    fins = []
    for side, sigma in (("left", 1.0), ("right", -1.0)):
        shrink = knobs.asym if (knobs.asym > 0) == (sigma > 0) else 0.0
        chord = fin.chord_m * (1.0 - abs(shrink))
        servo = params.servos.left if sigma > 0 else params.servos.right
        rng = [f'range="{_v(s.min_deg - END_STOP_DEG, s.max_deg + END_STOP_DEG)}"' for s in servo]
        horn = f'<inertial pos="0 0 0" mass="{_f(HORN_MASS_KG)}" diaginertia="{_v(*[HORN_INERTIA_KG_M2] * 3)}"/>'
        plate = (
            f'<geom name="{side}_fin" type="box" size="{_v(chord / 2, fin.span_m / 2, FIN_THICKNESS_M / 2)}" '
            f'pos="{_v(0, sigma * (fin.pivot_to_tip_m - fin.span_m / 2), 0)}" '
            f'density="{_f(fl.density_kg_m3)}" fluidshape="ellipsoid" {con}/>'
        )
        if knobs.fin_flex_nm_rad is not None:  # a passive hinge about the chord at the fin's root
            plate = (
                f'<body name="{side}_plate" pos="0 0 0" gravcomp="1">'
                f'<joint name="{side}_flex" type="hinge" axis="1 0 0" pos="{_v(0, sigma * fin.root_m, 0)}" '
                f'stiffness="{_f(knobs.fin_flex_nm_rad)}" damping="{_f(FLEX_DAMPING_NMS_RAD)}" '
                f'range="-80 80" limited="true"/>{plate}</body>'
            )
        fins.append(
            f'<body name="{side}_1" pos="{_v(fin.pivot_x_m, sigma * fin.pivot_lateral_m, 0)}" gravcomp="1">{horn}'
            f'<joint name="{side}_1" axis="0 1 0" {rng[0]}/>'
            f'<body name="{side}_2" gravcomp="1">{horn}<joint name="{side}_2" axis="0 0 1" {rng[1]}/>'
            f'<body name="{side}_3" gravcomp="1">{horn if knobs.fin_flex_nm_rad is not None else ""}'
            f'<joint name="{side}_3" axis="0 1 0" {rng[2]}/>'
            f"{plate}</body></body></body>"
        )
    actuators = "".join(
        f'<position name="{j}" joint="{j}" kp="{_f(SERVO_KP_NM_RAD)}" dampratio="1" '
        f'forcerange="{_v(-SERVO_STALL_NM, SERVO_STALL_NM)}" forcelimited="true"/>'
        for j in ("left_1", "left_2", "left_3", "right_1", "right_2", "right_3")
    )
    walls = ""
    if knobs.wall_m is not None:
        d = knobs.wall_m
        walls = "".join(
            f'<geom name="wall_{i}" type="plane" pos="{_v(*p)}" zaxis="{_v(*n)}" size="0 0 0.01" '
            f'contype="0" conaffinity="1"/>'
            for i, (p, n) in enumerate(
                [((d, 0, 0), (-1, 0, 0)), ((-d, 0, 0), (1, 0, 0)), ((0, d, 0), (0, -1, 0)), ((0, -d, 0), (0, 1, 0))]
            )
        )
    flags = "" if collide else '<flag contact="disable"/>'
    viscosity = fl.density_kg_m3 * fl.kinematic_viscosity_m2_s
    return (
        f'<mujoco model="fintwin-truth">'
        f'<compiler angle="degree" autolimits="true"/>'
        f'<option timestep="{_f(DT_S)}" integrator="Euler" gravity="0 0 {_f(-fl.gravity_m_s2)}" '
        f'density="{_f(fl.density_kg_m3)}" viscosity="{_f(viscosity)}">{flags}</option>'
        f'<default><joint armature="{_f(SERVO_ARMATURE_KG_M2)}"/></default>'
        f"<worldbody>{walls}"
        f'<body name="hull" pos="0 0 0"><freejoint name="hull"/>'
        f'<geom name="hull" type="ellipsoid" size="{_v(a, r, r)}" mass="{_f(hull_mass)}" fluidshape="ellipsoid" '
        f'fluidcoef="{_v(HULL_BLUNT, *MUJOCO_FLUIDCOEF[1:])}" {con}/>'
        f'<site name="imu" pos="{_v(*b.imu_position_m)}" quat="{_v(*imu_quat)}" size="0.005"/>'
        f'<body name="buoyancy" pos="{_v(0, 0, METACENTRIC_M)}" gravcomp="{_f(mass / buoy)}">'
        f'<inertial pos="0 0 0" mass="{_f(buoy)}" diaginertia="1e-9 1e-9 1e-9"/></body>'
        f"{''.join(fins)}</body></worldbody>"
        f"<actuator>{actuators}</actuator>"
        f'<sensor><accelerometer name="accel" site="imu"/><gyro name="gyro" site="imu"/></sensor>'
        f"</mujoco>"
    )


def compile_model(params: FishParams, knobs: Knobs = Knobs(), misaligned: bool = True) -> mujoco.MjModel:
    """The compiled MJCF; ValueError (MuJoCo's reason) if these parameters make no model."""
    return mujoco.MjModel.from_xml_string(mjcf(params, knobs, misaligned))


class MujocoFish:
    """The MuJoCo truth behind the robot: the interface of :class:`app.link.sim.truth.TruthFish`
    (``schedule``, ``catch_up``, ``sense``, ``describe``) and ``truth_state`` for tests."""

    def __init__(
        self, params: FishParams, seed: int, noise: bool, knobs: Knobs = Knobs(), misaligned: bool = True
    ) -> None:
        self.params = params
        self.knobs = knobs
        self.misaligned = misaligned
        self.noise = noise
        self.imu = ImuNoise(seed, noise, batch=1000)
        self.xml = mjcf(params, knobs, misaligned)
        self.model = m = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(m)
        if knobs.tether_ns_m:
            m.dof_damping[0:3] = knobs.tether_ns_m
        self._fin_geoms = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{s}_fin") for s in ("left", "right")}
        for g in self._fin_geoms.values():
            m.geom_fluid[g, 6:] = 0.0  # no added mass on the plates (module docstring)
            m.geom_fluid[g, 1:] *= params.fin.force_scale
        self._hull = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hull")
        self._accel = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "accel")]
        self._gyro = m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, "gyro")]
        self._step_deg = SERVO_SPEED_DEG_S * DT_S
        self._max_step = math.radians(self._step_deg)
        mujoco.mj_forward(m, self.data)
        self.t_ms = 0  # steps taken (1 ms each)
        self._pending: list[tuple[int, int, Motion]] = []
        self._serial = 0
        self._events: list[tuple[int, int, str, tuple[Any, ...]]] = []
        for i, (t, side, factor) in enumerate(knobs.faults):
            self._events.append((_ms(t), i, "fault", (side, factor)))
        for i, (t, dv) in enumerate(knobs.pushes):
            self._events.append((_ms(t), len(knobs.faults) + i, "push", (dv,)))
            self._events.append((_ms(t) + round(PUSH_S * 1000), len(knobs.faults) + i, "push_end", ()))
        self._mass_kg = float(sum(m.body_mass))
        self._events.sort()
        self.motion: Motion = Hold.neutral()
        self._start_ms = 0
        self._setpoint = np.zeros(6)  # what the actuators are fed (rate-limited)
        self._block: np.ndarray | None = None  # commands of the steps from _block_ms
        self._block_ms = 0
        self.sensed = (0.0, 0.0, params.fluid.gravity_m_s2, 0.0, 0.0, 0.0)

    @property
    def t_s(self) -> float:
        return self.t_ms * DT_S

    # --- what the firmware commands ---------------------------------------------------------
    def schedule(self, motion: Motion, t_s: float) -> None:
        """The firmware commands ``motion`` at ``t_s`` (``servos.lag_s`` later at the servos)."""
        self._serial += 1
        bisect.insort(self._pending, (_ms(t_s + self.params.servos.lag_s), self._serial, motion))

    def _commands(self, k0: int, n: int) -> np.ndarray:
        """The commanded angles of steps k0 .. k0 + n - 1, (n, 6)."""
        if isinstance(self.motion, Hold):
            return np.broadcast_to(np.asarray(self.motion.joint_angles_rad, dtype=np.float64), (n, 6))
        blk = self._block
        if blk is None or k0 < self._block_ms or k0 + n > self._block_ms + len(blk):
            self._block_ms = k0
            blk = self._block = gait_angles_rad(
                self.motion, self._start_ms, np.arange(k0, k0 + max(n, BLOCK_MS), dtype=np.int64)
            )
        i = k0 - self._block_ms
        return blk[i : i + n]

    def _setpoints(self, cmd: np.ndarray) -> list[list[float]]:
        """The rate-limited set points for these commands (each moves at most the servo's speed
        per step toward its command)."""
        out = []
        sp = [float(x) for x in self._setpoint]
        lim = self._max_step
        for row in cmd.tolist():
            for j in range(6):
                d = row[j] - sp[j]
                sp[j] += lim if d > lim else -lim if d < -lim else d
            out.append(sp[:])
        self._setpoint[:] = sp
        return out

    # --- stepping ---------------------------------------------------------------------------
    def _run(self, k_end: int) -> None:
        m, d = self.model, self.data
        ctrl = d.ctrl
        step = mujoco.mj_step
        while self.t_ms < k_end:
            n = min(k_end - self.t_ms, BLOCK_MS)
            for sp in self._setpoints(self._commands(self.t_ms, n)):
                ctrl[:] = sp
                step(m, d)
            self.t_ms += n

    def _apply(self, kind: str, args: tuple[Any, ...]) -> None:
        m, d = self.model, self.data
        if kind == "fault":
            side, factor = args
            m.geom_fluid[self._fin_geoms[side], 1:] *= factor
        elif kind == "push":  # a force along the hull's x axis, held by MuJoCo in the world frame
            (dv,) = args
            x_axis = d.xmat[self._hull].reshape(3, 3)[:, 0]
            d.xfrc_applied[self._hull, 0:3] = self._mass_kg * dv / PUSH_S * x_axis
        else:
            d.xfrc_applied[self._hull, :] = 0.0

    def advance(self, t_s: float) -> None:
        k_target = _ms(t_s)
        while True:
            nxt = min(
                k_target + 1,
                self._pending[0][0] if self._pending else k_target + 1,
                self._events[0][0] if self._events else k_target + 1,
            )
            if nxt > k_target:
                self._run(k_target)
                return
            self._run(max(nxt, self.t_ms))
            if self._pending and self._pending[0][0] <= self.t_ms:
                t_ms, _, motion = self._pending.pop(0)
                self.motion, self._start_ms, self._block = motion, t_ms, None
            elif self._events and self._events[0][0] <= self.t_ms:
                _, _, kind, args = self._events.pop(0)
                self._apply(kind, args)

    # --- the interface of TruthFish ---------------------------------------------------------
    def catch_up(self, t_s: float) -> None:
        """Run on to ``t_s`` without sensing (a host that was away)."""
        self.advance(t_s)

    def sense(self, t_s: float) -> tuple[float, ...]:
        """What the accelerometer and gyro read at ``t_s`` (SI, the IMU's axes): MuJoCo's
        sensors at the last step, with the parts' bias, noise and quantisation."""
        self.advance(t_s)
        s = self.data.sensordata
        a, g = self._accel, self._gyro
        return self.imu.read(s[a : a + 3].tolist(), s[g : g + 3].tolist())

    def truth_state(self) -> dict[str, float]:
        """The truth's state now (world frame X Y Z up, Z-Y-X Euler angles; body velocities
        u v w forward/left/up, p q r about them). For tests and benches only."""
        d = self.data
        q = d.qpos
        rot = Rotation.from_quat([q[4], q[5], q[6], q[3]])
        psi, pitch, roll = rot.as_euler("ZYX")
        u, v, w = rot.inv().apply(np.array(d.qvel[0:3]))
        p, qq, r = (float(x) for x in d.qvel[3:6])
        return {
            "t_s": self.t_s,
            "x_m": float(q[0]),
            "y_m": float(q[1]),
            "z_m": float(q[2]),
            "psi_rad": float(psi),
            "roll_rad": float(roll),
            "pitch_rad": float(pitch),
            "u_m_s": float(u),
            "v_m_s": float(v),
            "w_m_s": float(w),
            "p_rad_s": p,
            "q_rad_s": qq,
            "r_rad_s": r,
        }

    def describe(self) -> dict[str, object]:
        return {
            "variant": "mujoco",
            "params": dataclasses.asdict(self.params),
            "noise": self.noise,
            "knobs": dataclasses.asdict(self.knobs),
            "servo": {
                "kp_nm_rad": SERVO_KP_NM_RAD,
                "stall_nm": SERVO_STALL_NM,
                "speed_deg_s": SERVO_SPEED_DEG_S,
                "armature_kg_m2": SERVO_ARMATURE_KG_M2,
            },
            "metacentric_height_m": METACENTRIC_M,
            "imu_misalignment_deg": MISALIGNMENT_DEG if self.misaligned else None,
            "mujoco": mujoco.__version__,
        }


def _ms(t_s: float) -> int:
    return int(math.floor(t_s * 1000.0 + 1e-6))
