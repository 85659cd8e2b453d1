"""The [Ry Rz Ry] joint of each fin: joint angles, fin orientation, calibration and limits.

Conventions (docs/model.md, "Servos: the [Ry Rz Ry] joint"): the fin's orientation in body axes
is R = Ry(theta1) Rz(theta2) Ry(theta3) applied to its rest pose (span (0, sigma, 0), plate
normal +z, chord toward the tail). For a gait, theta1 is the stroke plane, theta2 = sigma
gamma and theta3 = -beta for both fins: a positive Ry turns the normal from +z toward the
nose, while beta turns it toward the stroke direction e_p, which at gamma = 0 points to the
tail. Mirror symmetry keeps theta1 and theta3 equal on both sides and flips theta2.

Servo angles on the wire and in ``$FIN`` lines are these joint angles; each servo's
calibration (:class:`model.params.Servo`) turns them into pulse widths.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from model.errors import ParameterError
from model.params import DEG, FishParams, Gait, Servo, Servos

SERVO_NAMES = ("L1", "L2", "L3", "R1", "R2", "R3")
SIDES = {"left": 1.0, "right": -1.0}

REST_SPAN = {1.0: np.array([0.0, 1.0, 0.0]), -1.0: np.array([0.0, -1.0, 0.0])}
REST_NORMAL = np.array([0.0, 0.0, 1.0])
REST_CHORD = np.array([-1.0, 0.0, 0.0])


def orientation(theta1_rad: float, theta2_rad: float, theta3_rad: float) -> Rotation:
    """R = Ry(theta1) Rz(theta2) Ry(theta3) (scipy's intrinsic "YZY")."""
    return Rotation.from_euler("YZY", [theta1_rad, theta2_rad, theta3_rad])


def fin_axes(
    sigma: float, theta1_rad: float, theta2_rad: float, theta3_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Span, plate normal and chord directions of fin ``sigma`` in body axes."""
    R = orientation(theta1_rad, theta2_rad, theta3_rad)
    return R.apply(REST_SPAN[sigma]), R.apply(REST_NORMAL), R.apply(REST_CHORD)


def gait_joint_angles(
    sigma: float, gamma_rad: float, beta_rad: float, stroke_plane_rad: float = 0.0
) -> tuple[float, float, float]:
    """Joint angles (theta1, theta2, theta3) of fin ``sigma`` at sweep gamma and feathering beta."""
    return stroke_plane_rad, sigma * gamma_rad, -beta_rad


def fin_pose_from_joint_angles(
    sigma: float, theta1_rad: float, theta2_rad: float, theta3_rad: float
) -> tuple[float, float, float]:
    """The inverse of :func:`gait_joint_angles`: (gamma, beta, stroke plane) of a fin."""
    return sigma * theta2_rad, -theta3_rad, theta1_rad


def joint_angles_from_orientation(R: Rotation, stroke_plane_rad: float | None = None) -> tuple[float, float, float]:
    """Joint angles (theta1, theta2, theta3) that give orientation ``R``, with |theta1| <= pi/2.

    At theta2 = 0 (gamma = 0: the fin straight out) the joint is in gimbal lock and only
    theta1 + theta3 is defined: pass the stroke plane (theta1) to resolve it, else theta1 = 0.
    """
    m = R.as_matrix()
    # R = Ry(a) Rz(b) Ry(c): m[1,1] = cos b, m[0,1] = -cos a sin b, m[2,1] = sin a sin b,
    # m[1,0] = sin b cos c, m[1,2] = sin b sin c.
    sin_b = float(np.hypot(m[1, 0], m[1, 2]))
    if sin_b > 1e-9:
        a = float(np.arctan2(m[2, 1], -m[0, 1]))
        b = float(np.arctan2(sin_b, m[1, 1]))
        c = float(np.arctan2(m[1, 2], m[1, 0]))
        if abs(a) > np.pi / 2:  # the other solution (a + pi, -b, c + pi)
            a, b, c = _wrap(a + np.pi), -b, _wrap(c + np.pi)
        return a, b, c
    if m[1, 1] < 0:  # theta2 = pi: no servo pose, scipy's answer
        a, b, c = R.as_euler("YZY")
        return float(a), float(b), float(c)
    total = float(np.arctan2(m[0, 2], m[0, 0]))  # R = Ry(theta1 + theta3)
    a = 0.0 if stroke_plane_rad is None else float(stroke_plane_rad)
    return a, 0.0, _wrap(total - a)


def _wrap(x: float) -> float:
    return float((x + np.pi) % (2 * np.pi) - np.pi)


def pulse_us(servo: Servo, angle_rad: float) -> float:
    return servo.pulse_us(angle_rad / DEG)


def pulses_us(servos: Servos, angles_rad: Sequence[float]) -> list[float]:
    """Pulse widths of the six servos (L1 L2 L3 R1 R2 R3) for six joint angles."""
    return [s.pulse_us(a / DEG) for s, a in zip(servos.all(), angles_rad, strict=True)]


def angles_from_pulses_rad(servos: Servos, pulses: Sequence[float]) -> list[float]:
    return [s.angle_deg(p) * DEG for s, p in zip(servos.all(), pulses, strict=True)]


def check_pose(angles_rad: Sequence[float], servos: Servos, field: str = "pose") -> None:
    """Refuse six joint angles any of which is outside its servo's limits."""
    if len(angles_rad) != 6:
        raise ParameterError(field, list(angles_rad), "must be six servo angles (L1 L2 L3 R1 R2 R3)")
    for name, servo, a in zip(SERVO_NAMES, servos.all(), angles_rad, strict=True):
        deg = float(a) / DEG
        if not np.isfinite(deg) or not servo.min_deg - 1e-9 <= deg <= servo.max_deg + 1e-9:
            raise ParameterError(
                f"{field}.{name}",
                round(deg, 3),
                f"must be within the servo's limits [{servo.min_deg:g}, {servo.max_deg:g}] deg",
            )


def _gait_servo_extremes(gait: Gait) -> list[tuple[str, float, str]]:
    """(servo, angle in degrees, gait field that sets it) for every extreme of a cycle."""
    out = []
    for prefix, sigma, scale in (("L", 1.0, gait.scale_left), ("R", -1.0, gait.scale_right)):
        g_far = gait.gamma0_rad + scale * (gait.gamma1_rad - gait.gamma0_rad)
        out += [
            (prefix + "1", gait.stroke_plane_rad / DEG, "stroke_plane_rad"),
            (prefix + "2", sigma * gait.gamma0_rad / DEG, "gamma0_rad"),
            (prefix + "2", sigma * g_far / DEG, "gamma1_rad"),
            (prefix + "3", -gait.beta_pwr_rad / DEG, "beta_pwr_rad"),
            (prefix + "3", -gait.beta_rec_rad / DEG, "beta_rec_rad"),
        ]
    return out


def gait_servo_ranges_deg(gait: Gait) -> dict[str, tuple[float, float]]:
    """The smallest and largest angle each servo reaches over a cycle of ``gait``."""
    ranges: dict[str, tuple[float, float]] = {}
    for name, deg, _ in _gait_servo_extremes(gait):
        lo, hi = ranges.get(name, (deg, deg))
        ranges[name] = (min(lo, deg), max(hi, deg))
    return ranges


def check_gait(gait: Gait, servos: Servos) -> None:
    """Refuse a gait that would drive a servo past its limits or faster than it can turn.

    The error names the gait field to change; its text names the servo.
    """
    by_name = dict(zip(SERVO_NAMES, servos.all(), strict=True))
    for name, deg, field in _gait_servo_extremes(gait):
        servo = by_name[name]
        if not servo.min_deg - 1e-9 <= deg <= servo.max_deg + 1e-9:
            if field == "gamma1_rad":
                # the sweep's far end: the scale is at fault when the unscaled sweep end is not
                sigma = 1.0 if name[0] == "L" else -1.0
                if servo.min_deg - 1e-9 <= sigma * gait.gamma1_rad / DEG <= servo.max_deg + 1e-9:
                    field = "scale_left" if name[0] == "L" else "scale_right"
            raise ParameterError(
                f"Gait.{field}",
                getattr(gait, field),
                f"servo {name} would reach {deg:.1f} deg, outside its limits "
                f"[{servo.min_deg:g}, {servo.max_deg:g}] deg",
            )
    sweep_deg = abs(gait.gamma1_rad - gait.gamma0_rad) / DEG
    for side, scale, servo in (("L", gait.scale_left, servos.left[1]), ("R", gait.scale_right, servos.right[1])):
        for stroke, frac in (("power", gait.tr_pwr), ("recovery", gait.tr_rec)):
            speed = sweep_deg * scale * gait.freq_hz / frac
            if speed > servo.max_speed_deg_s + 1e-9:
                raise ParameterError(
                    "Gait.freq_hz",
                    gait.freq_hz,
                    f"servo {side}2 would turn at {speed:.0f} deg/s in the {stroke} "
                    f"stroke, above its limit {servo.max_speed_deg_s:g} deg/s",
                )


def check(gait: Gait, params: FishParams) -> None:
    check_gait(gait, params.servos)


def widened_limits(safe: Servos, new: Servos) -> list[str]:
    """What ``new`` would allow that ``safe`` does not: each servo's travel (``min_deg``,
    ``max_deg``) and speed (``max_speed_deg_s``), named as ``L2.max_deg 170 > 90``. Empty if
    ``new`` keeps within ``safe`` (narrowing is always allowed)."""
    out = []
    for name, s, n in zip(SERVO_NAMES, (*safe.left, *safe.right), (*new.left, *new.right), strict=True):
        if n.min_deg < s.min_deg:
            out.append(f"{name}.min_deg {n.min_deg:g} < {s.min_deg:g}")
        if n.max_deg > s.max_deg:
            out.append(f"{name}.max_deg {n.max_deg:g} > {s.max_deg:g}")
        if n.max_speed_deg_s > s.max_speed_deg_s:
            out.append(f"{name}.max_speed_deg_s {n.max_speed_deg_s:g} > {s.max_speed_deg_s:g}")
    return out
