"""The measured attitude: a complementary filter on the gyro and the accelerometer.

The gyro's body rates are integrated into an orientation (scipy's Rotation); the
accelerometer, which reads +g along body z when level and still, pulls roll and pitch back
toward the measured "up" with a small gain, so gyro bias cannot tilt the estimate away. Yaw
has no reference (no magnetometer) and follows the gyro alone.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

G = 9.81


class AttitudeFilter:
    def __init__(self, gain_per_s: float = 1.0) -> None:
        self.gain_per_s = gain_per_s
        self.q = Rotation.identity()       # body -> world
        self.t_s: float | None = None

    def reset(self) -> None:
        self.q = Rotation.identity()
        self.t_s = None

    def update(self, t_s: float, gyro_rad_s, accel_m_s2) -> Rotation:
        if self.t_s is None or t_s <= self.t_s or t_s - self.t_s > 1.0:
            self.t_s = t_s                  # first sample, or a gap: no integration across it
            return self.q
        dt = t_s - self.t_s
        self.t_s = t_s
        self.q = self.q * Rotation.from_rotvec(np.asarray(gyro_rad_s, dtype=float) * dt)
        a = np.asarray(accel_m_s2, dtype=float)
        norm = float(np.linalg.norm(a))
        if 0.5 * G < norm < 1.5 * G:        # trust the accelerometer only near 1 g
            up_measured = a / norm                                  # body axes
            up_estimated = self.q.inv().apply([0.0, 0.0, 1.0])     # body axes
            error = np.cross(up_measured, up_estimated)
            self.q = self.q * Rotation.from_rotvec(self.gain_per_s * dt * error)
        return self.q

    @property
    def euler_deg(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) in degrees, intrinsic z-y-x."""
        yaw, pitch, roll = self.q.as_euler("ZYX", degrees=True)
        return float(roll), float(pitch), float(yaw)
