"""The simulated robot's body and sensors: a "truth" fish that is not the model.

Its parameters are the model's (``FishParams``), chosen by the URL: ``truth=default`` (the
``extended`` model with fins that push 75% of what the blade elements say, a body drag of 0.6,
servos 40 ms behind their commands and the IMU 4 cm ahead of the centroid, 1 cm to the right)
or ``truth=model`` (the default model itself), then any field changed with the same dotted
names as ``--set``: ``truth.fin.force_scale=0.6&truth.servos.lag_s=0.06``.

On top of them, two effects the twin's model family cannot represent, each switchable:

- ``servo_response=1``: each of the six servos follows its commanded angle as a second-order
  system (natural frequency ``servo_hz``, damping ``servo_zeta``) whose speed is limited to
  ``servo_rate_dps``; the model knows only a pure delay (``servos.lag_s``). The fins are then
  driven joint by joint through the model's own kernels (``MODE_DIRECT``).
- ``imu_mount=1``: the IMU is mounted slightly misaligned (1.5 deg of roll, -2 deg of pitch, 2.5
  deg of yaw): gravity leaks into the horizontal axes and forward and lateral mix; the model's
  IMU is aligned with the body.

Both are on in ``truth=default`` and off in ``truth=model``, which stays exactly the model. The
sensors add a bias, white noise and the quantisation of the real parts (ADXL335 on a 10-bit
ADC, L3G4200D at 8.75 mdps per count) unless ``noise=0``. The predictor never reads any of this.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from types import EllipsisType

import numpy as np
from scipy.spatial.transform import Rotation

from model import Body, Fin, FishParams, Gait, Options
from model import _layout as L
from model._typing import FloatArray
from model.backend import jit_with_kernels, kernels
from model.pack import one, pack_direct, pack_elements, pack_gait, pack_hold, pack_params
from model.simulate import new_accumulator
from model.stepper import Hold, Motion, Prediction, Stepper

ACCEL_LSB_M_S2 = 3.3 / 1023 / 0.330 * 9.80665  # ADXL335 (330 mV/g at 3.3 V) on a 10-bit ADC
GYRO_LSB_RAD_S = 8.75e-3 * np.pi / 180  # L3G4200D at 250 dps full scale
ACCEL_NOISE_M_S2 = 0.03
GYRO_NOISE_RAD_S = 0.0015
ACCEL_BIAS_M_S2 = 0.04
GYRO_BIAS_RAD_S = 0.003
MISALIGNMENT_DEG = (1.5, -2.0, 2.5)  # roll, pitch, yaw of the IMU on the hull
DT_S = 1e-3


def base_params(kind: str) -> FishParams:
    """The truth's parameters before the URL's ``truth.*`` changes."""
    if kind == "model":
        return FishParams()
    p = FishParams(
        options=Options.extended(),
        fin=Fin(force_scale=0.75),
        body=Body(drag_coefficient=0.6, imu_position_m=(0.04, -0.01, 0.0)),
    )
    return dataclasses.replace(p, servos=dataclasses.replace(p.servos, lag_s=0.04))


@dataclasses.dataclass(frozen=True)
class ServoResponse:
    """Six servos: theta'' = wn^2 (command - theta) - 2 zeta wn theta', |theta'| <= rate."""

    hz: float = 6.0
    zeta: float = 0.8
    rate_dps: float = 450.0


def _drive(
    P: FloatArray,
    Gc: FloatArray,
    Gd: FloatArray,
    E: FloatArray,
    method: int,
    lane: int | EllipsisType,
    phase: float,
    n: int,
    h: float,
    srv: FloatArray,
    lim: FloatArray,
    wn: float,
    zeta: float,
    rmax: float,
    u: float,
    v: float,
    r: float,
    x: float,
    y: float,
    psi: float,
    acc: FloatArray,
) -> tuple[float, float, float, float, float, float, float]:
    """``n`` steps of ``h``: the servos follow the commands of motion ``Gc`` (a gait at
    ``phase``, or a held pose) and the body moves with the fins where the servos put them.
    ``srv`` holds each joint's angle, rate and acceleration (L1 L2 L3 R1 R2 R3); ``lim`` its
    travel (min, max, radians), where it stops. Compiled with numba where it can be (it calls
    the model's own compiled kernels, one member in ``lane``)."""
    f = Gc[_at(_FREQ, lane)]
    row = Gc[_at(_MODE, lane)] < 0.5
    cmd = np.zeros(6)
    for _ in range(n):
        seg = _segment_of(Gc, lane, phase)
        a = _fin_kinematics(P, Gc, lane, phase, seg, 1.0)
        b = _fin_kinematics(P, Gc, lane, phase, seg, -1.0)
        cmd[0] = a[0]
        cmd[1] = a[1]
        cmd[2] = a[4]
        cmd[3] = b[0]
        cmd[4] = b[1]
        cmd[5] = b[4]
        for j in range(6):
            accel = wn * wn * (cmd[j] - srv[j, 0]) - 2.0 * zeta * wn * srv[j, 1]
            rate = srv[j, 1] + h * accel
            rate = min(max(rate, -rmax), rmax)
            angle = srv[j, 0] + h * rate
            if angle < lim[j, 0] or angle > lim[j, 1]:  # at the end of its travel
                angle = min(max(angle, lim[j, 0]), lim[j, 1])
                rate = 0.0
            srv[j, 2] = (rate - srv[j, 1]) / h
            srv[j, 1] = rate
            srv[j, 0] = angle
        for j in range(6):
            Gd[_at(_HOLD + j, lane)] = srv[j, 0]
        Gd[_at(_COS1_L, lane)] = math.cos(srv[0, 0])
        Gd[_at(_SIN1_L, lane)] = math.sin(srv[0, 0])
        Gd[_at(_COS1_R, lane)] = math.cos(srv[3, 0])
        Gd[_at(_SIN1_R, lane)] = math.sin(srv[3, 0])
        Gd[_at(_RATE_L2, lane)] = srv[1, 1]
        Gd[_at(_ACC_L2, lane)] = srv[1, 2]
        Gd[_at(_RATE_L3, lane)] = srv[2, 1]
        Gd[_at(_RATE_R2, lane)] = srv[4, 1]
        Gd[_at(_ACC_R2, lane)] = srv[4, 2]
        Gd[_at(_RATE_R3, lane)] = srv[5, 1]
        out = _advance(P, Gd, E, method, lane, 0.0, h, 1, u, v, r, x, y, psi, acc)
        u, v, r, x, y, psi = out[1], out[2], out[3], out[4], out[5], out[6]
        if row:
            phase = phase + h * f
            if phase >= 1.0:
                phase -= 1.0
    return phase, u, v, r, x, y, psi


K = kernels()
_segment_of, _fin_kinematics, _advance, _at = K.segment_of, K.fin_kinematics, K.advance_one, K.at
_FREQ, _MODE, _HOLD = L.FREQ, L.MODE, L.HOLD_L1
_RATE_L2, _ACC_L2, _RATE_L3 = L.RATE_L2, L.ACC_L2, L.RATE_L3
_RATE_R2, _ACC_R2, _RATE_R3 = L.RATE_R2, L.ACC_R2, L.RATE_R3
_COS1_L, _SIN1_L, _COS1_R, _SIN1_R = L.COS1_L, L.SIN1_L, L.COS1_R, L.SIN1_R
if K.BACKEND == "numba":
    _drive = jit_with_kernels(_drive)  # cached by this file and everything the kernels are made of


class ServoFish:
    """The truth with real servos: the fins follow their commands through :class:`ServoResponse`."""

    def __init__(self, params: FishParams, servo: ServoResponse) -> None:
        self.params = params
        self.servo = servo
        backend = K.BACKEND
        self._lane = 0 if backend == "numba" else Ellipsis
        self._P = one(pack_params(params), backend)
        self._E = one(pack_elements(params), backend)
        self._method = L.METHODS[params.numerics.method]
        self._Gd = one(pack_direct([0.0] * 6), backend)
        self._srv = np.zeros((6, 3))
        self._lim = np.radians([(sv.min_deg, sv.max_deg) for sv in params.servos.all()])
        self._y = np.zeros(6)
        self._acc = one(new_accumulator(1)[0], backend)
        self._pending: list[tuple[float, Motion]] = []
        self._set(Hold.neutral())
        self.t_s = 0.0

    def _set(self, motion: Motion) -> None:
        self.motion = motion
        self._Gc = one(pack_gait(motion) if isinstance(motion, Gait) else pack_hold(motion.joint_angles_rad), K.BACKEND)
        self._phase = 0.0

    def schedule(self, motion: Motion, t_s: float) -> None:
        self._pending.append((t_s + self.params.servos.lag_s, motion))
        self._pending.sort(key=lambda p: p[0])

    def advance(self, t_s: float) -> None:
        while self._pending and self._pending[0][0] <= t_s:
            t_switch, motion = self._pending.pop(0)
            self._run_to(t_switch)
            self._set(motion)
        self._run_to(t_s)

    def _run_to(self, t_end: float) -> None:
        n = int(math.floor((t_end - self.t_s) / DT_S + 1e-9))
        if n <= 0:
            return
        s = self.servo
        y = self._y
        out = _drive(
            self._P,
            self._Gc,
            self._Gd,
            self._E,
            self._method,
            self._lane,
            self._phase,
            n,
            DT_S,
            self._srv,
            self._lim,
            2 * math.pi * s.hz,
            s.zeta,
            math.radians(s.rate_dps),
            y[0],
            y[1],
            y[2],
            y[3],
            y[4],
            y[5],
            self._acc,
        )
        self._phase = float(out[0])
        y[:] = [float(c) for c in out[1:]]
        self.t_s += n * DT_S

    def predict(self) -> Prediction:
        cols = K.sample(self._P, self._Gd, self._E, self._lane, self.t_s, 0.0, *map(float, self._y))
        return Prediction(np.array([float(c) for c in cols]))


class ImuNoise:
    """The parts' errors: a bias drawn once per robot, white noise and quantisation (ADXL335 on
    a 10-bit ADC, L3G4200D at 8.75 mdps per count); exact values with ``noise=False``.

    ``batch`` > 0 draws the white noise that many readings at a time (the same distribution,
    another sequence: the MuJoCo truth's, which reads at up to 1 kHz); 0 draws it per reading."""

    def __init__(self, seed: int, noise: bool, batch: int = 0) -> None:
        self.noise = noise
        self.batch = batch
        self.rng = np.random.default_rng(seed)
        if noise:
            self.accel_bias = self.rng.normal(0.0, ACCEL_BIAS_M_S2, 3)
            self.gyro_bias = self.rng.normal(0.0, GYRO_BIAS_RAD_S, 3)
        else:
            self.accel_bias = np.zeros(3)
            self.gyro_bias = np.zeros(3)
        self._bias = [*map(float, self.accel_bias), *map(float, self.gyro_bias)]
        self._drawn: list[list[float]] = []

    def _white(self) -> list[float]:
        if not self.batch:
            accel = self.rng.normal(0.0, ACCEL_NOISE_M_S2, 3).tolist()
            return [*accel, *self.rng.normal(0.0, GYRO_NOISE_RAD_S, 3).tolist()]
        if not self._drawn:
            block = np.concatenate(
                [
                    self.rng.normal(0.0, ACCEL_NOISE_M_S2, (self.batch, 3)),
                    self.rng.normal(0.0, GYRO_NOISE_RAD_S, (self.batch, 3)),
                ],
                axis=1,
            )
            self._drawn = block.tolist()[::-1]
        return self._drawn.pop()

    def read(self, accel: Iterable[float], gyro: Iterable[float]) -> tuple[float, ...]:
        """The readings of a true specific force ``accel`` and rate ``gyro`` (three each)."""
        x = [*map(float, accel), *map(float, gyro)]
        if not self.noise:
            return tuple(x)
        w, b = self._white(), self._bias
        out = []
        for i in range(6):
            lsb = ACCEL_LSB_M_S2 if i < 3 else GYRO_LSB_RAD_S
            out.append(round((x[i] + b[i] + w[i]) / lsb) * lsb)  # np.round's half-to-even, as Python's
        return tuple(out)


class TruthFish:
    def __init__(
        self, params: FishParams, seed: int, noise: bool, servo: ServoResponse | None = None, misaligned: bool = False
    ) -> None:
        self.params = params
        self.servo = servo
        self.fish: Stepper | ServoFish = Stepper(params) if servo is None else ServoFish(params, servo)
        self.mount = Rotation.from_euler("xyz", MISALIGNMENT_DEG, degrees=True) if misaligned else None
        self.noise = noise
        self.imu = ImuNoise(seed, noise)

    @property
    def stepper(self) -> Stepper | ServoFish:
        return self.fish

    def schedule(self, motion: Motion, t_s: float) -> None:
        """The firmware commands ``motion`` at ``t_s``; the servos follow (``servos.lag_s`` later)."""
        self.fish.schedule(motion, t_s)

    def catch_up(self, t_s: float) -> None:
        """Run on to ``t_s`` without sensing (a host that was away)."""
        if t_s > self.fish.t_s:
            self.fish.advance(t_s)

    def sense(self, t_s: float) -> tuple[float, ...]:
        """What the accelerometer and gyro read at ``t_s`` (SI, body axes of the IMU)."""
        if isinstance(self.fish, Stepper):
            p = self.fish.advance(t_s)
        else:
            self.fish.advance(t_s)
            p = self.fish.predict()
        accel = np.array(p.accel_m_s2)
        gyro = np.array(p.gyro_rad_s)
        if self.mount is not None:
            accel = self.mount.inv().apply(accel)
            gyro = self.mount.inv().apply(gyro)
        return self.imu.read(accel, gyro)

    def truth_state(self) -> dict[str, float]:
        """The truth's state now (planar: no heave, roll or pitch). For tests and benches only."""
        fish = self.fish
        u, v, r, x, y, psi = (fish.state.as_array() if isinstance(fish, Stepper) else fish._y).tolist()
        return {
            "t_s": fish.t_s,
            "x_m": x,
            "y_m": y,
            "z_m": 0.0,
            "psi_rad": psi,
            "roll_rad": 0.0,
            "pitch_rad": 0.0,
            "u_m_s": u,
            "v_m_s": v,
            "w_m_s": 0.0,
            "p_rad_s": 0.0,
            "q_rad_s": 0.0,
            "r_rad_s": r,
        }

    def describe(self) -> dict[str, object]:
        return {
            "variant": self.params.variant_name,
            "flags": self.params.options.flags(),
            "params": dataclasses.asdict(self.params),
            "noise": self.noise,
            "servo_response": None if self.servo is None else dataclasses.asdict(self.servo),
            "imu_misalignment_deg": None if self.mount is None else MISALIGNMENT_DEG,
        }
