"""Momentum balance of a U column of incompressible liquid (one degree of freedom).

The coordinate x is the rise of the liquid level in branch 1 (area A1); continuity gives the level
change in branch 2 as z2 = -x A1/A2, and the velocity u_s = v A1/A_s in a piece of area A_s.  With the
kinetic energy (1/2) m_eff v^2, the effective mass is

    m_eff = rho A1^2 sum_s L_s / A_s     (kg; the sum runs over the liquid in both branches at rest
                                           and the connecting segments)

and Lagrange's equation gives (the change of m_eff with x is neglected; it is zero for equal branches)

    m_eff dv/dt = A1 (p2 - p1) - rho g A1 (h1 + x - h2 - z2) + F_loss + F_gen

with p_i the gas pressure above branch i and h_i its rest level.  Sources: the seed paper, section 3.2
(m a = F_p + P + F_loss); e.g. White, Fluid Mechanics, U-tube manometer oscillation.
"""

from __future__ import annotations

G_STANDARD = 9.80665  # m/s^2


def effective_mass(density, lengths_areas, reference_area):
    """m_eff = rho A_ref^2 sum L_s/A_s (kg)."""
    return density * reference_area**2 * sum(length / area for length, area in lengths_areas)


def second_branch_level(displacement, area1, area2):
    """Continuity of the incompressible column: the level change of branch 2, z2 = -x A1/A2 (m); the same
    map gives the velocity of its surface from v."""
    return -displacement * area1 / area2


def gravity_force(density, area1, area2, rest_level1, rest_level2, displacement):
    """Weight term on the column (N): -rho g A1 (h1 + x - (h2 + z2)) with z2 = -x A1/A2."""
    z2 = second_branch_level(displacement, area1, area2)
    return -density * G_STANDARD * area1 * (rest_level1 + displacement - rest_level2 - z2)


def pressure_force(area1, pressure1, pressure2):
    """Net gas pressure force on the column (N), positive raising branch 1: A1 (p2 - p1)."""
    return area1 * (pressure2 - pressure1)


def column_acceleration(m_eff, f_pressure, f_gravity, f_loss, f_generator):
    """dv/dt = (F_p + P + F_loss + F_gen) / m_eff (m/s^2)."""
    return (f_pressure + f_gravity + f_loss + f_generator) / m_eff


def gravity_potential(density, area1, area2, rest_level1, rest_level2, displacement):
    """Potential energy (J) relative to x = 0: rho g sum_i A_i (h_i z_i + z_i^2/2)."""
    z2 = second_branch_level(displacement, area1, area2)
    return density * G_STANDARD * (
        area1 * (rest_level1 * displacement + 0.5 * displacement**2) + area2 * (rest_level2 * z2 + 0.5 * z2**2)
    )


def kinetic_energy(m_eff, velocity):
    """Kinetic energy of the liquid (J): (1/2) m_eff v^2."""
    return 0.5 * m_eff * velocity**2
