"""Builder of a U column: its branches (levels, areas: :func:`add_branches`, before the gas spaces that sit
on them) and its motion (:func:`add_column`, after them: the momentum balance with the pressure, gravity,
loss and generator forces; the column's events, energy and powers).

The loss laws of the column's ``friction`` section are chosen in :func:`loss_coefficients`: a new friction
law is one function in :mod:`flpee_opt.physics.friction` and one call there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from ..config import Column
from ..physics.column import (
    column_acceleration,
    effective_mass,
    gravity_force,
    gravity_potential,
    kinetic_energy,
    pressure_force,
    second_branch_level,
)
from ..physics.friction import (
    blasius_wall_coefficient,
    column_loss_force,
    darcy_wall_damping,
    generator_force,
    laminar_damping,
    minor_loss_damping,
    oscillatory_wall_friction,
)
from ..physics.geometry import circle_area
from .accumulator import Assembly, RootInfo


def add_branches(asm: Assembly, ci: int, column: Column) -> None:
    """The areas, level changes and level rates of the column's two branches; its initial state."""
    xc, vc = asm.X[f"{column.name}.x"], asm.X[f"{column.name}.v"]
    b1, b2 = column.branches
    prefix = f"columns.{column.name}.branches"
    a1 = circle_area(asm.P[f"{prefix}.{b1.name}.diameter"])
    a2 = circle_area(asm.P[f"{prefix}.{b2.name}.diameter"])
    asm.area[b1.name], asm.area[b2.name] = a1, a2
    asm.level[b1.name], asm.level[b2.name] = xc, second_branch_level(xc, a1, a2)
    asm.level_rate[b1.name], asm.level_rate[b2.name] = vc, second_branch_level(vc, a1, a2)
    asm.branch_slots[b1.name], asm.branch_slots[b2.name] = (ci, 0), (ci, 1)
    asm.x0[f"{column.name}.x"] = asm.P[f"columns.{column.name}.initial.displacement"]
    asm.x0[f"{column.name}.v"] = asm.P[f"columns.{column.name}.initial.velocity"]


@dataclass
class Losses:
    """The coefficients of :func:`~flpee_opt.physics.friction.column_loss_force` and the added mass of the
    wall law (kg), all referred to the first branch."""

    viscous: ca.SX
    turbulent: ca.SX
    blasius: ca.SX
    added_mass: ca.SX


def loss_coefficients(asm: Assembly, column: Column, pieces, k_pieces, a1) -> Losses:
    """The loss laws chosen in the column's ``friction`` section, each wall law times its multiplier.

    ``pieces``: (length, area) of the liquid at rest in both branches and of every segment; ``k_pieces``:
    (minor-loss K, area)."""
    P, rho, mu = asm.P, asm.rho, asm.mu
    prefix = f"columns.{column.name}.friction"
    friction = column.friction
    viscous, added_mass = P[f"{prefix}.viscous_coefficient"], 0.0
    wall_k = P[f"{prefix}.wall_multiplier"]
    if friction.laminar_wall_friction and friction.wall_law == "oscillatory":
        # the declared frequency; the periodic solve replaces it by 1/period (config.cycle_frequency_paths)
        omega = 2 * math.pi * P[f"{prefix}.frequency"]
        c_wall, m_wall = oscillatory_wall_friction(rho, mu, omega, pieces, a1)
        viscous, added_mass = viscous + wall_k * c_wall, wall_k * m_wall
    elif friction.laminar_wall_friction:
        viscous = viscous + wall_k * laminar_damping(mu, pieces, a1)
    turbulent = P[f"{prefix}.turbulent_coefficient"] + minor_loss_damping(rho, k_pieces, a1)
    turb_k = P[f"{prefix}.turbulent_multiplier"]
    blasius = 0.0
    if friction.turbulent_wall_law == "darcy":
        turbulent = turbulent + turb_k * darcy_wall_damping(rho, P[f"{prefix}.darcy_factor"], pieces, a1)
    elif friction.turbulent_wall_law == "blasius":
        blasius = turb_k * blasius_wall_coefficient(rho, mu, pieces, a1)
    return Losses(viscous, turbulent, blasius, added_mass)


def add_column(asm: Assembly, ci: int, column: Column) -> None:
    """The momentum balance of the column (needs the pressures of the gas spaces above its branches)."""
    P, X = asm.P, asm.X
    prefix = f"columns.{column.name}"
    b1, b2 = column.branches
    a1, a2 = asm.area[b1.name], asm.area[b2.name]
    xc, vc = X[f"{column.name}.x"], X[f"{column.name}.v"]
    h1, h2 = asm.branch_param(b1.name, "rest_level"), asm.branch_param(b2.name, "rest_level")
    pieces = [(h1, a1), (h2, a2)]
    k_pieces = []
    for seg in column.segments:
        seg_prefix = f"{prefix}.segments.{seg.name}"
        seg_area = circle_area(P[f"{seg_prefix}.diameter"])
        pieces.append((P[f"{seg_prefix}.length"], seg_area))
        k_pieces.append((P[f"{seg_prefix}.minor_loss_k"], seg_area))
    k_pieces.append((P[f"{prefix}.friction.minor_loss_k"], a1))
    losses = loss_coefficients(asm, column, pieces, k_pieces, a1)
    m_eff = effective_mass(asm.rho, pieces, a1) + losses.added_mass
    dry = P[f"{prefix}.friction.dry_force"]

    f_p = pressure_force(a1, asm.pressure[asm.space_of(b1.name)], asm.pressure[asm.space_of(b2.name)])
    f_g = gravity_force(asm.rho, a1, a2, h1, h2, xc)
    f_loss = column_loss_force(vc, dry, asm.U[f"{column.name}.dry_direction"], losses.viscous, losses.turbulent,
                               losses.blasius, asm.velocity_width)
    f_gen = generator_force(vc, P[f"{prefix}.generator.damping"])
    stuck = asm.U[f"{column.name}.stuck"]
    accel = column_acceleration(m_eff, f_p, f_g, f_loss, f_gen)
    asm.dx[f"{column.name}.x"] = (1.0 - stuck) * vc
    asm.dx[f"{column.name}.v"] = (1.0 - stuck) * accel
    # the net force without dry friction: the drive that a stuck column's dry friction must hold
    f_drive = f_p + f_g + column_loss_force(vc, 0.0, 0.0, losses.viscous, losses.turbulent, losses.blasius,
                                            asm.velocity_width) + f_gen
    asm.output(f"{column.name}.F_drive", "N", f_drive)

    p_gen = -f_gen * vc * (1.0 - stuck)
    p_fric = -f_loss * vc * (1.0 - stuck)
    asm.add("generator", p_gen)
    asm.add("friction", p_fric)
    for b in (b1, b2):
        if asm.space_of(b.name) == "ambient":
            asm.add("ambient_head", -asm.p_amb * asm.area[b.name] * asm.level_rate[b.name] * (1.0 - stuck))
    for name, unit, expr in (
        (f"{column.name}.x", "m", xc),
        (f"{column.name}.v", "m/s", vc),
        (f"{b1.name}.level", "m", asm.level[b1.name]),
        (f"{b2.name}.level", "m", asm.level[b2.name]),
        (f"{column.name}.F_pressure", "N", f_p),
        (f"{column.name}.F_gravity", "N", f_g),
        (f"{column.name}.F_loss", "N", f_loss),
        (f"{column.name}.F_generator", "N", f_gen),
        (f"{column.name}.P_generator", "W", p_gen),
        (f"{column.name}.P_friction", "W", p_fric),
        (f"{column.name}.m_eff", "kg", m_eff),
    ):
        asm.output(name, unit, expr)

    asm.root(RootInfo("velocity", column=ci), vc)
    asm.root(RootInfo("unstick", column=ci), ca.fabs(f_drive) - dry)
    for b in (b1, b2):
        height, rest = asm.branch_param(b.name, "cylinder_height"), asm.branch_param(b.name, "rest_level")
        clearance = height - rest - asm.level[b.name]
        asm.root(RootInfo("limit", message=f"liquid reached the cylinder head of branch {b.name!r}"),
                 clearance / height)
        asm.root(RootInfo("limit", message=f"branch {b.name!r} emptied of liquid (gas would blow through "
                          "the column)"), (rest + asm.level[b.name]) / height)

    asm.energy_terms.append(kinetic_energy(m_eff, vc))
    asm.energy_terms.append(gravity_potential(asm.rho, a1, a2, h1, h2, xc))
