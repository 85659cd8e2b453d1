"""The measured attitude: a complementary filter on the gyro and the accelerometer, and the
accelerometer's reading levelled with it.

The gyro's body rates are integrated into an orientation (scipy's Rotation); the
accelerometer, which reads +g along body z when level and still, pulls roll and pitch back
toward the measured "up" with a small gain, so gyro bias cannot tilt the estimate away. Yaw
has no reference (no magnetometer) and follows the gyro alone.

**Levelling** (docs/model.md, "Levelled specific force"): the model is planar (surge, sway,
yaw: the paper's eqs 16-18); a real hull, and the MuJoCo truth's, also rolls and pitches, and
a pitch of theta puts g sin(theta) of gravity into the forward accelerometer (0.05 rad: about
0.5 m/s^2, several times the fins' own forward acceleration). The filter's roll and pitch
(which include the IMU's own mounting tilt) rotate the measured specific force into the level,
yaw-only frame: f_level = R_x,y(roll, pitch) f_body. Its x and y are what the planar model
predicts at zero roll and pitch, so the estimator, the live fidelity and the fits compare them,
not the raw ones.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.spatial.transform import Rotation

G = 9.81
Quat = tuple[float, float, float, float]  # (w, x, y, z), body -> world


def _mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _rotvec(x: float, y: float, z: float) -> Quat:
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return (1.0, 0.5 * x, 0.5 * y, 0.5 * z)
    s = math.sin(0.5 * angle) / angle
    return (math.cos(0.5 * angle), x * s, y * s, z * s)


def _normalised(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _up_in_body(q: Quat) -> tuple[float, float, float]:
    """World +z seen in body axes: the third row of the body -> world rotation matrix."""
    w, x, y, z = q
    return (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))


class AttitudeFilter:
    """Scalar quaternion arithmetic (about 10 us a sample; scipy's Rotation took 380 us)."""

    def __init__(self, gain_per_s: float = 1.0) -> None:
        self.gain_per_s = gain_per_s
        self._q: Quat = (1.0, 0.0, 0.0, 0.0)  # body -> world
        self.t_s: float | None = None

    def reset(self) -> None:
        self._q = (1.0, 0.0, 0.0, 0.0)
        self.t_s = None

    @property
    def q(self) -> Rotation:
        """The orientation, body -> world."""
        w, x, y, z = self._q
        return Rotation.from_quat([x, y, z, w])

    def update(self, t_s: float, gyro_rad_s: Iterable[float], accel_m_s2: Iterable[float]) -> Rotation:
        self.step(t_s, gyro_rad_s, accel_m_s2)
        return self.q

    def step(
        self,
        t_s: float,
        gyro_rad_s: Iterable[float],
        accel_m_s2: Iterable[float],
        linear_m_s2: tuple[float, float, float] | None = None,
    ) -> None:
        """One sample: integrate the gyro, pull roll and pitch toward the accelerometer's up.

        ``linear_m_s2``: the body's own acceleration as far as it is known (the model's
        prediction, body axes), taken out of the reading before it is used as "up". An IMU
        alone cannot tell a sustained surge acceleration from a tilt: without it, the filter
        leans the hull into it and levelling takes it away (0.02 m/s^2 over the seconds a gait
        takes to reach its speed is 0.002 rad)."""
        if self.t_s is None or t_s <= self.t_s or t_s - self.t_s > 1.0:
            self.t_s = t_s  # first sample, or a gap: no integration across it
            return
        dt = t_s - self.t_s
        self.t_s = t_s
        gx, gy, gz = (float(v) for v in gyro_rad_s)
        q = _mul(self._q, _rotvec(gx * dt, gy * dt, gz * dt))
        ax, ay, az = (float(v) for v in accel_m_s2)
        if linear_m_s2 is not None:
            ax, ay, az = ax - linear_m_s2[0], ay - linear_m_s2[1], az - linear_m_s2[2]
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if 0.5 * G < norm < 1.5 * G:  # trust the accelerometer only near 1 g
            mx, my, mz = ax / norm, ay / norm, az / norm  # up, measured (body axes)
            ex, ey, ez = _up_in_body(q)  # up, estimated (body axes)
            k = self.gain_per_s * dt
            q = _mul(q, _rotvec(k * (my * ez - mz * ey), k * (mz * ex - mx * ez), k * (mx * ey - my * ex)))
        self._q = _normalised(q)

    def roll_pitch(self) -> tuple[float, float]:
        """Roll and pitch (rad) of the intrinsic z-y-x angles."""
        w, x, y, z = self._q
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        return roll, pitch

    def level(self, accel_m_s2: Iterable[float]) -> tuple[float, float, float]:
        """The specific force ``accel_m_s2`` (body axes) in the level frame of the current roll
        and pitch (yaw left out): what a level IMU would read. f_level = Ry(pitch) Rx(roll) f."""
        roll, pitch = self.roll_pitch()
        ax, ay, az = (float(v) for v in accel_m_s2)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        y1, z1 = cr * ay - sr * az, sr * ay + cr * az  # Rx(roll)
        return cp * ax + sp * z1, y1, -sp * ax + cp * z1  # Ry(pitch)

    @property
    def euler_deg(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees, intrinsic z-y-x."""
        yaw, pitch, roll = self.q.as_euler("ZYX", degrees=True)
        return float(roll), float(pitch), float(yaw)


def level_series(
    t_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    accel_m_s2: np.ndarray,
    gain_per_s: float = 1.0,
    linear_m_s2: np.ndarray | None = None,
) -> np.ndarray:
    """A recording's specific force levelled sample by sample as :meth:`AttitudeFilter.level`
    does live (``t_s`` (n,), ``gyro_rad_s`` and ``accel_m_s2`` (n, 3), body axes): (n, 3).
    Non-finite samples stay non-finite and do not move the filter.

    ``linear_m_s2`` (n, 3): the body's own acceleration as the model predicts it (a recorded
    prediction's ``p_ax``, ``p_ay`` and 0), as the live predictor gives it (see
    :meth:`AttitudeFilter.step`); pass it wherever it is known: without it a sustained surge
    acceleration is taken for a tilt and levelled away (rows where it is not finite: none)."""
    f = AttitudeFilter(gain_per_s)
    out = np.full((len(t_s), 3), np.nan)
    ok = np.isfinite(t_s) & np.all(np.isfinite(gyro_rad_s), axis=1) & np.all(np.isfinite(accel_m_s2), axis=1)
    for i in np.flatnonzero(ok):
        a = accel_m_s2[i]
        lin = None
        if linear_m_s2 is not None and np.all(np.isfinite(linear_m_s2[i])):
            lin = (float(linear_m_s2[i, 0]), float(linear_m_s2[i, 1]), float(linear_m_s2[i, 2]))
        f.step(float(t_s[i]), gyro_rad_s[i], a, lin)
        out[i] = f.level(a)
    return out
