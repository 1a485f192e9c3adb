"""Losses of a liquid column, as a force on the column referred to the velocity v of its first branch.

    F_loss = -( F_dry * s  +  c_visc v  +  c_turb v |v| )

* dry (Coulomb) friction F_dry (N), with s the direction of sliding (+1/-1, or a smoothed sign(v));
* viscous friction c_visc (N s/m) = the given coefficient + laminar wall friction of the liquid,
  8 pi mu sum_s L_s (A_ref/A_s)^2  (Hagen-Poiseuille, dp = 32 mu L u / D^2, referred to A_ref);
* turbulent friction c_turb (N s^2/m^2) = the given coefficient + minor losses
  0.5 rho A_ref sum_s K_s (A_ref/A_s)^2  (dp = K rho u^2 / 2 in a segment of area A_s).

The referral to A_ref keeps the dissipated power: F v_ref = sum_s dp_s A_s u_s.
"""

from __future__ import annotations

import math

import casadi as ca


def laminar_damping(viscosity, lengths_areas, reference_area):
    """8 pi mu sum L_s (A_ref/A_s)^2 (N s/m) for pipe pieces (length m, area m^2)."""
    return 8.0 * math.pi * viscosity * sum(length * (reference_area / area) ** 2 for length, area in lengths_areas)


def minor_loss_damping(density, k_areas, reference_area):
    """0.5 rho A_ref sum K_s (A_ref/A_s)^2 (N s^2/m^2) for loss coefficients K_s at areas A_s."""
    return 0.5 * density * reference_area * sum(k * (reference_area / area) ** 2 for k, area in k_areas)


def column_loss_force(velocity, dry_force, dry_direction, viscous, turbulent):
    """F_loss (N) = -(F_dry s + c_visc v + c_turb v|v|)."""
    return -(dry_force * dry_direction + viscous * velocity + turbulent * velocity * ca.fabs(velocity))


def generator_force(velocity, damping):
    """Linear generator: F_gen = -c_g v (N); it converts the power c_g v^2 (W)."""
    return -damping * velocity
