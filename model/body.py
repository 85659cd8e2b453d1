"""The hull: mass, inertia, added mass (eqs 5-7, or Lamb's k-factors) and drag coefficients.

The equations of motion themselves (eqs 2-4, 8-9) live in ``model._kernels_physics.body_rates``;
this module computes the constants they use, for the record and for the packer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from model.params import FishParams


@dataclass(frozen=True)
class BodyConstants:
    """Derived constants of the hull, SI units."""

    mass_kg: float  # m_b
    yaw_inertia_kg_m2: float  # I_z
    added_mass_x_kg: float  # m_ax
    added_mass_y_kg: float  # m_ay
    added_inertia_z_kg_m2: float  # I_az
    drag_x_kg_m: float  # 1/2 rho Cd A_frontal, so that X_drag = -drag_x u|u|
    drag_y_kg_m: float  # 1/2 rho Cd_lat l d
    drag_n_kg_m2: float  # 1/2 rho Cd_lat d (x1^4 + x2^4) / 4

    @property
    def surge_mass_kg(self) -> float:
        return self.mass_kg + self.added_mass_x_kg

    @property
    def sway_mass_kg(self) -> float:
        return self.mass_kg + self.added_mass_y_kg

    @property
    def yaw_inertia_total_kg_m2(self) -> float:
        return self.yaw_inertia_kg_m2 + self.added_inertia_z_kg_m2


def ellipsoid_mass_kg(density_kg_m3: float, length_m: float, diameter_m: float) -> float:
    """Mass of a neutrally buoyant ellipsoid of revolution: rho (pi/6) l d^2."""
    return density_kg_m3 * math.pi / 6.0 * length_m * diameter_m**2


def ellipsoid_yaw_inertia_kg_m2(mass_kg: float, length_m: float, diameter_m: float) -> float:
    """Solid ellipsoid about a transverse axis: m (a^2 + b^2) / 5, a = l/2, b = d/2."""
    return mass_kg * ((length_m / 2) ** 2 + (diameter_m / 2) ** 2) / 5.0


def lamb_k_factors(length_m: float, diameter_m: float) -> tuple[float, float, float]:
    """Lamb's added-mass factors (k1 axial, k2 lateral, k' rotational) of a prolate spheroid.

    For l/d = 2.55 they are about 0.15, 0.77 and 0.38 (docs/model.md). A sphere gives 0.5, 0.5, 0.
    """
    a = length_m / 2.0
    b = diameter_m / 2.0
    if a <= b * (1 + 1e-9):
        return 0.5, 0.5, 0.0
    e2 = 1.0 - (b / a) ** 2
    e = math.sqrt(e2)
    log_term = math.log((1 + e) / (1 - e))
    alpha0 = 2.0 * (1.0 - e2) / e**3 * (0.5 * log_term - e)
    beta0 = 1.0 / e2 - (1.0 - e2) / (2.0 * e**3) * log_term
    k1 = alpha0 / (2.0 - alpha0)
    k2 = beta0 / (2.0 - beta0)
    k_rot = e**4 * (beta0 - alpha0) / ((2.0 - e2) * (2.0 * e2 - (2.0 - e2) * (beta0 - alpha0)))
    return k1, k2, k_rot


def body_constants(params: FishParams) -> BodyConstants:
    """Mass, inertia, added mass and drag coefficients for ``params``.

    ``paper``: eq 5 m_ax = 2 pi rho l d^2 / 6 (as printed: twice the displaced mass), eq 6
    m_ay = rho pi R^2 (x1 - x2), eq 7 I_az = rho pi R^2 (x1^3 - x2^3) / 3 with R = d/2.
    ``lamb_added_mass``: k1 m_b, k2 m_b and k' I_z instead.
    """
    rho = params.fluid.density_kg_m3
    body = params.body
    length, diameter = body.length_m, body.diameter_m
    m_b = body.mass_kg if body.mass_kg is not None else ellipsoid_mass_kg(rho, length, diameter)
    i_z = (
        body.yaw_inertia_kg_m2
        if body.yaw_inertia_kg_m2 is not None
        else ellipsoid_yaw_inertia_kg_m2(m_b, length, diameter)
    )
    x1, x2 = body.x1_m, body.x2_m
    radius = diameter / 2.0
    if params.options.lamb_added_mass:
        k1, k2, k_rot = lamb_k_factors(length, diameter)
        m_ax, m_ay, i_az = k1 * m_b, k2 * m_b, k_rot * i_z
    else:
        m_ax = 2.0 * math.pi * rho * length * diameter**2 / 6.0  # eq 5
        m_ay = rho * math.pi * radius**2 * (x1 - x2)  # eq 6
        i_az = rho * math.pi * radius**2 * (x1**3 - x2**3) / 3.0  # eq 7
    if params.options.body_drag:
        drag_x = 0.5 * rho * body.drag_coefficient * math.pi * diameter**2 / 4.0
        drag_y = 0.5 * rho * body.lateral_drag_coefficient * (x1 - x2) * diameter
        drag_n = 0.5 * rho * body.lateral_drag_coefficient * diameter * (x1**4 + x2**4) / 4.0
    else:
        drag_x = drag_y = drag_n = 0.0
    return BodyConstants(m_b, i_z, m_ax, m_ay, i_az, drag_x, drag_y, drag_n)
