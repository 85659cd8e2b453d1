"""Gait kinematics (eq 27 and its extensions): sweep, feathering and joint angles of a fin at
any phase or time, from the same kernel the integrator uses."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model._typing import FloatArray
from model._vector import flat, packed, unflat
from model.pack import pack_gait
from model.params import FishParams, Gait

SIGMA = {"left": 1.0, "right": -1.0}


@dataclass(frozen=True)
class FinKinematics:
    """Arrays of the shape of the phases asked for. theta* are the [Ry Rz Ry] joint angles."""

    gamma_rad: np.ndarray
    gamma_dot_rad_s: np.ndarray
    gamma_ddot_rad_s2: np.ndarray
    beta_rad: np.ndarray
    beta_dot_rad_s: np.ndarray
    theta1_rad: np.ndarray
    theta2_rad: np.ndarray
    theta3_rad: np.ndarray
    stroking: np.ndarray  # True in the power and recovery strokes
    segment: np.ndarray  # 0 power, 1 idle, 2 recovery, 3 idle


def phase_at(gait: Gait, t_s: np.ndarray | float, t0_s: float = 0.0) -> np.ndarray:
    """Phase (cycle fraction in [0, 1)) at time ``t_s`` of a gait that began at ``t0_s``."""
    return np.mod((np.asarray(t_s, dtype=np.float64) - t0_s) * gait.freq_hz, 1.0)


def kinematics(
    gait: Gait, phase: np.ndarray | float, side: str = "left", params: FishParams | None = None
) -> FinKinematics:
    """Kinematics of one fin at ``phase``; ``params.options.smooth_stroke`` picks the profile."""
    params = params or FishParams()
    sigma = SIGMA[side]
    K, P, G, *_ = packed(params, pack_gait(gait))
    shape, (ph,) = flat(np.mod(phase, 1.0))
    seg = K.segment_of(G, ..., ph)
    th1, th2, th2d, th2dd, th3, th3d, stroking, _, _ = K.fin_kinematics(P, G, ..., ph, seg, sigma)

    def u(x: FloatArray) -> FloatArray:
        return unflat(shape, x)

    return FinKinematics(
        gamma_rad=u(sigma * th2),
        gamma_dot_rad_s=u(sigma * th2d),
        gamma_ddot_rad_s2=u(sigma * th2dd),
        beta_rad=u(-th3),
        beta_dot_rad_s=u(-th3d),
        theta1_rad=u(th1),
        theta2_rad=u(th2),
        theta3_rad=u(th3),
        stroking=u(stroking) > 0.5,
        segment=u(seg).astype(int),
    )


def kinematics_at(
    gait: Gait, t_s: np.ndarray | float, side: str = "left", params: FishParams | None = None, t0_s: float = 0.0
) -> FinKinematics:
    return kinematics(gait, phase_at(gait, t_s, t0_s), side, params)
