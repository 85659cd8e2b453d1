"""The paper's parametric study (its Figs. 2-5): angle of attack, relative speed and the
quasi-static forces against fin orientation, for the power and the recovery stroke, at
several swimming speeds.

For each speed V and sweep angle gamma (gamma_0 to gamma_1 in steps of ``step_deg``) the
fin turns at the stroke's constant rate (eq 27: omega = (gamma_1 - gamma_0) f / tr_pwr in
the power stroke, the opposite sign at f / tr_rec in the recovery), feathered at the
stroke's beta, on a body moving straight at V. Fn, Fs, Fc are one fin's resultants
(magnitudes, as the paper plots them); Fx is both fins' x force, the stroke's thrust of
eqs 21 and 24 (corrected, docs/model.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from model._typing import FloatArray
from model.hydro import fin_loads
from model.params import DEG, FishParams, Gait

COLUMNS = ("speed_m_s", "gamma_deg", "alpha_deg", "rel_speed_m_s", "Fn_N", "Fs_N", "Fc_N", "Fx_N")
DEFAULT_SPEEDS_M_S = (0.0, 0.05, 0.1, 0.15, 0.2)


@dataclass(frozen=True)
class StrokeStudy:
    stroke: str  # "power" or "recovery"
    omega_rad_s: float  # the fin's sweep rate in this stroke (signed: d gamma / dt)
    beta_rad: float
    columns: dict[str, np.ndarray]

    def rows(self) -> list[tuple[float, ...]]:
        return list(zip(*(self.columns[c] for c in COLUMNS), strict=True))


def flow_angle_deg(omega: float, s_bar: float, speed: FloatArray, gamma: FloatArray) -> FloatArray:
    """The flow angle in the stroke plane, as the paper plots alpha (eq 14 with beta = 90 deg):
    atan(|omega s_bar - V cos g| / (V |sin g|)), 90 deg where V sin g = 0."""
    num = np.abs(omega * s_bar - speed * np.cos(gamma))
    den = speed * np.abs(np.sin(gamma))
    return np.degrees(np.arctan2(num, den))


def relative_speed(omega: float, s_bar: float, speed: FloatArray, gamma: FloatArray) -> FloatArray:
    """Eq 13 (corrected: cos, not sin): sqrt(w^2 s^2 + V^2 - 2 V w s cos g)."""
    return np.sqrt(np.maximum(omega**2 * s_bar**2 + speed**2 - 2 * speed * omega * s_bar * np.cos(gamma), 0.0))


def stroke_study(
    params: FishParams, gait: Gait, stroke: str, speeds_m_s: Sequence[float] = DEFAULT_SPEEDS_M_S, step_deg: float = 1.0
) -> StrokeStudy:
    if stroke not in ("power", "recovery"):
        raise ValueError("stroke must be 'power' or 'recovery'")
    sweep = gait.gamma1_rad - gait.gamma0_rad
    if stroke == "power":
        omega, beta = sweep * gait.freq_hz / gait.tr_pwr, gait.beta_pwr_rad
    else:
        omega, beta = -sweep * gait.freq_hz / gait.tr_rec, gait.beta_rec_rad
    n = int(round(abs(sweep) / DEG / step_deg)) + 1
    gamma = np.linspace(gait.gamma0_rad, gait.gamma1_rad, n)
    V, g = np.meshgrid(np.asarray(speeds_m_s, dtype=np.float64), gamma, indexing="ij")
    plane = gait.stroke_plane_rad
    left = fin_loads(params, "left", plane, g, -beta, omega, V)
    right = fin_loads(params, "right", plane, -g, -beta, -omega, V)
    s_mid = params.fin.pivot_to_tip_m - params.fin.span_m / 2.0
    cols = {
        "speed_m_s": V,
        "gamma_deg": np.degrees(g),
        "alpha_deg": flow_angle_deg(omega, s_mid, V, g),
        "rel_speed_m_s": relative_speed(omega, s_mid, V, g),
        "Fn_N": np.abs(left.normal_N),
        "Fs_N": np.abs(left.spanwise_N),
        "Fc_N": np.abs(left.chordwise_N),
        "Fx_N": left.force_N[..., 0] + right.force_N[..., 0],
    }
    return StrokeStudy(stroke, float(omega), float(beta), {k: v.ravel() for k, v in cols.items()})


def study(
    params: FishParams, gait: Gait, speeds_m_s: Sequence[float] = DEFAULT_SPEEDS_M_S, step_deg: float = 1.0
) -> dict[str, StrokeStudy]:
    """Both strokes: ``{"power": ..., "recovery": ...}``."""
    return {s: stroke_study(params, gait, s, speeds_m_s, step_deg) for s in ("power", "recovery")}
