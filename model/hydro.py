"""Blade-element loads (eqs 10-27) for any fin orientation and body velocity.

The same kernel the integrator uses, vectorised: every argument may be an array and the
results broadcast. The paper's quasi-static eqs 21-27 are special cases (see the tests):
with u = V, v = r = 0, theta1 = 0 and beta = 90 deg, a fin's x force is Fn cos g - Fs sin g.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model._typing import FloatArray
from model._vector import flat, packed, unflat
from model.gait import SIGMA
from model.pack import pack_direct, pack_gait
from model.params import FishParams, Gait


@dataclass(frozen=True)
class FinLoads:
    """Loads of one fin on the body, body axes, moments about the CG.

    ``normal_N``, ``spanwise_N``, ``chordwise_N`` are the signed resultants of each term of
    dF (the force is minus them along n, e_s, c_hat); their magnitudes are the paper's Fn,
    Fs, Fc. ``added_mass_N`` is the plate's acceleration reaction along n (extension; it also
    acts along n's rate of turn, inside ``force_N``). ``power_W`` is what the fin puts into the
    water through its own motion relative to the body.
    """

    force_N: np.ndarray  # (..., 3)
    moment_Nm: np.ndarray  # (..., 3)
    normal_N: np.ndarray
    spanwise_N: np.ndarray
    chordwise_N: np.ndarray
    added_mass_N: np.ndarray
    power_W: np.ndarray


def _fin(out: FloatArray, shape: tuple[int, ...]) -> FinLoads:
    f = [unflat(shape, x) for x in out[3:]]
    return FinLoads(np.stack(f[0:3], axis=-1), np.stack(f[3:6], axis=-1), f[6], f[7], f[8], f[9], f[10])


def fin_loads(
    params: FishParams,
    side: str,
    theta1_rad: float | np.ndarray,
    theta2_rad: float | np.ndarray,
    theta3_rad: float | np.ndarray,
    theta2_dot_rad_s: float | np.ndarray = 0.0,
    u_m_s: float | np.ndarray = 0.0,
    v_m_s: float | np.ndarray = 0.0,
    r_rad_s: float | np.ndarray = 0.0,
    *,
    theta2_ddot_rad_s2: float | np.ndarray = 0.0,
    theta3_dot_rad_s: float | np.ndarray = 0.0,
    stroking: bool = True,
) -> FinLoads:
    """Loads of fin ``side`` at joint angles theta1..3 turning at theta2_dot, on a body moving
    at (u, v, r): the integrator's own kernel, the fin driven angle by angle.
    ``stroking=False`` is an idle: zero in ``paper`` (eq 27), blade elements with the fin's own
    rates when ``idle_blade_elements`` is on."""
    sigma = SIGMA[side]
    K, P, _, E = packed(params)
    shape, (t1, t2, t3, t2d, uu, vv, rr, t2dd, t3d) = flat(
        theta1_rad,
        theta2_rad,
        theta3_rad,
        theta2_dot_rad_s,
        u_m_s,
        v_m_s,
        r_rad_s,
        theta2_ddot_rad_s2,
        theta3_dot_rad_s,
    )
    angles = (t1, t2, t3) * 2
    rates = (0.0, t2d, t3d) * 2
    G = pack_direct(angles, rates, (t2dd, t2dd), 1.0 if stroking else 0.0)
    out = K.fin_total(P, G, E, ..., 0.0 * uu, 0.0 * uu, sigma, uu, vv, rr)
    return _fin(out, shape)


@dataclass(frozen=True)
class BodyLoads:
    """Both fins' loads at one gait phase: X, Y, Z (N) and roll K, pitch M, yaw N (N m)."""

    X_N: np.ndarray
    Y_N: np.ndarray
    Z_N: np.ndarray
    K_Nm: np.ndarray
    M_Nm: np.ndarray
    N_Nm: np.ndarray
    left: FinLoads
    right: FinLoads


def gait_loads(
    params: FishParams,
    gait: Gait,
    phase: float | np.ndarray,
    u_m_s: float | np.ndarray = 0.0,
    v_m_s: float | np.ndarray = 0.0,
    r_rad_s: float | np.ndarray = 0.0,
) -> BodyLoads:
    """Quasi-static loads of both fins at ``phase`` of ``gait``, the body moving at (u, v, r)."""
    K, P, G, E = packed(params, pack_gait(gait))
    shape, (ph, uu, vv, rr) = flat(np.mod(phase, 1.0), u_m_s, v_m_s, r_rad_s)
    seg = K.segment_of(G, ..., ph)
    lf, rf = (_fin(K.fin_total(P, G, E, ..., ph, seg, sigma, uu, vv, rr), shape) for sigma in (1.0, -1.0))
    tot = lf.force_N + rf.force_N
    mom = lf.moment_Nm + rf.moment_Nm
    return BodyLoads(tot[..., 0], tot[..., 1], tot[..., 2], mom[..., 0], mom[..., 1], mom[..., 2], lf, rf)
