"""A straight port of docs/model.md's equations for the `paper` variant: plain Python, a loop over
the blade elements, the same step (RK2, split at the phase boundaries) and the same elements
as the model. It is the baseline of bench/model.py and an independent check of the kernels
(tests/test_model_reference.py)."""

from __future__ import annotations

import math

import numpy as np

from model.body import body_constants
from model.params import FishParams, Gait


def fin_force(
    p: FishParams,
    sigma: float,
    gamma: float,
    gamma_dot: float,
    beta: float,
    u: float,
    v: float,
    r: float,
    nodes,
    weights,
) -> tuple[float, float, float]:
    """X, Y, N of one fin: eqs 10-20 in docs/model.md's vector form, element by element."""
    rho, c, nu = p.fluid.density_kg_m3, p.fin.chord_m, p.fluid.kinematic_viscosity_m2_s
    es = (-math.sin(gamma), sigma * math.cos(gamma), 0.0)
    ep = (-math.cos(gamma), -sigma * math.sin(gamma), 0.0)
    n = (math.sin(beta) * ep[0], math.sin(beta) * ep[1], math.cos(beta))
    ch = (math.cos(beta) * ep[0], math.cos(beta) * ep[1], -math.sin(beta))
    px, py = p.fin.pivot_x_m, sigma * p.fin.pivot_lateral_m
    X = Y = N = 0.0
    for s_bar, ds in zip(nodes, weights, strict=True):
        rx, ry = px + s_bar * es[0], py + s_bar * es[1]
        w = (u - r * ry + s_bar * gamma_dot * ep[0], v + r * rx + s_bar * gamma_dot * ep[1], 0.0)
        vn = sum(a * b for a, b in zip(w, n, strict=True))
        vs = sum(a * b for a, b in zip(w, es, strict=True))
        vc = sum(a * b for a, b in zip(w, ch, strict=True))
        alpha = math.atan2(abs(vn), math.hypot(vs, vc))
        cn = 2.5 * math.sin(alpha) if alpha <= math.pi / 4 else 1.1
        q = 0.5 * rho * c * ds
        fn = q * cn * abs(vn) * vn
        fs = q * 1.328 * math.sqrt(nu / s_bar) * math.sqrt(abs(vs)) * vs
        fc = q * 1.328 * math.sqrt(nu / s_bar) * math.sqrt(abs(vc)) * vc
        fx = -(fn * n[0] + fs * es[0] + fc * ch[0])
        fy = -(fn * n[1] + fs * es[1] + fc * ch[1])
        X += fx
        Y += fy
        N += rx * fy - ry * fx
    return X, Y, N


def simulate_naive(gait: Gait, p: FishParams, duration_s: float) -> dict[str, float]:
    bc = body_constants(p)
    mx, my, iz = bc.surge_mass_kg, bc.sway_mass_kg, bc.yaw_inertia_total_kg_m2
    x_, w_ = np.polynomial.legendre.leggauss(p.numerics.n_elements)
    lo, hi = p.fin.root_m, p.fin.pivot_to_tip_m
    nodes = list(0.5 * (hi - lo) * x_ + 0.5 * (hi + lo))
    weights = list(0.5 * (hi - lo) * w_)
    b1, b2, b3 = gait.boundaries()
    starts, ends = (0.0, b1, b2, b3), (b1, b2, b3, 1.0)
    f, g0, g1 = gait.freq_hz, gait.gamma0_rad, gait.gamma1_rad

    def rates(phase, seg, u, v, r, psi):
        if seg in (1, 3):  # idle: zero force (eq 27)
            X = Y = N = 0.0
        else:
            x = (phase - starts[seg]) / (ends[seg] - starts[seg])
            rate = (g1 - g0) * f / (ends[seg] - starts[seg])
            gamma, gdot, beta = (
                (g0 + (g1 - g0) * x, rate, gait.beta_pwr_rad)
                if seg == 0
                else (g1 - (g1 - g0) * x, -rate, gait.beta_rec_rad)
            )
            X = Y = N = 0.0
            for sigma, scale in ((1.0, gait.scale_left), (-1.0, gait.scale_right)):
                fx, fy, fn = fin_force(p, sigma, g0 + scale * (gamma - g0), scale * gdot, beta, u, v, r, nodes, weights)
                X, Y, N = X + fx, Y + fy, N + fn
        du = (X + my * v * r) / mx
        dv = (Y - mx * u * r) / my
        dr = N / iz
        return du, dv, dr, u * math.cos(psi) - v * math.sin(psi), u * math.sin(psi) + v * math.cos(psi), r, X

    dt = p.numerics.dt_s
    y = [0.0] * 6
    phase, peak = 0.0, -math.inf
    for _ in range(int(round(duration_s / dt))):
        h_left = dt
        while h_left > 0:
            seg = (phase >= b1) + (phase >= b2) + (phase >= b3)
            t_end = (ends[seg] - phase) / f
            reach = t_end <= h_left + 1e-9
            h = min(t_end, h_left)
            k1 = rates(phase, seg, y[0], y[1], y[2], y[5])
            peak = max(peak, k1[6])
            end = [y[i] + h * k1[i] for i in range(6)]  # Heun's method (RK2)
            k2 = rates(phase + h * f, seg, end[0], end[1], end[2], end[5])
            y = [y[i] + 0.5 * h * (k1[i] + k2[i]) for i in range(6)]
            phase = ends[seg] if reach else phase + h * f
            phase = phase - 1.0 if phase >= 1.0 else phase
            h_left -= h
    return {"u_m_s": y[0], "v_m_s": y[1], "x_m": y[3], "psi_rad": y[5], "peak_thrust_N": peak}
