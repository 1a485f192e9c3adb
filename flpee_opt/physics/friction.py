"""Losses of a liquid column, as a force on the column referred to the velocity v of its first branch.

    F_loss = -( F_dry * s  +  c_visc v  +  c_turb v |v|  [+ C_B |v|^0.75 v] )

* dry (Coulomb) friction F_dry (N), with s the direction of sliding (+1/-1, or a smoothed sign(v));
* viscous friction c_visc (N s/m) = the given coefficient + laminar wall friction of the liquid,
  8 pi mu sum_s L_s (A_ref/A_s)^2  (Hagen-Poiseuille, dp = 32 mu L u / D^2, referred to A_ref);
* turbulent friction c_turb (N s^2/m^2) = the given coefficient + minor losses
  0.5 rho A_ref sum_s K_s (A_ref/A_s)^2  (dp = K rho u^2 / 2 in a segment of area A_s)
  [+ turbulent wall friction at a given Darcy factor, or the Blasius term C_B |v|^0.75 v: below].

The referral to A_ref keeps the dissipated power: F v_ref = sum_s dp_s A_s u_s.

The laminar wall friction is either the steady Hagen-Poiseuille law above or, for columns oscillating at
a Womersley number Wo = R sqrt(omega/nu) well above 1 (the shipped 40 mm rig at 0.75 Hz: Wo ~ 43, a
Stokes layer of sqrt(2 nu/omega) ~ 0.65 mm), the laminar oscillatory-flow law of
:func:`oscillatory_wall_friction`: a damping and an added mass from the pipe's impedance at the
oscillation frequency.

Turbulent wall friction (Darcy-Weisbach, dp_s = f_s (L_s/D_s) rho u_s|u_s| / 2 in every piece) is either a
given Darcy factor f_D (:func:`darcy_wall_damping`, a quadratic coefficient like the minor losses) or the
Blasius smooth-pipe correlation on the instantaneous Reynolds number of the oscillating flow
(:func:`blasius_wall_force`, quasi-steady).  Both are added to the laminar law (``friction.wall_law``).

Every wall law carries a dimensionless multiplier in the engine file (``friction.wall_multiplier`` for the
laminar law, ``friction.turbulent_multiplier`` for the turbulent one, default 1): it scales the wall shear
of the law, so that a multiplier calibrated on one rig carries over to another diameter or length
(docs/friction.md).
"""

from __future__ import annotations

import math

import casadi as ca

from .geometry import diameter_of


def laminar_damping(viscosity, lengths_areas, reference_area):
    """8 pi mu sum L_s (A_ref/A_s)^2 (N s/m) for pipe pieces (length m, area m^2)."""
    return 8.0 * math.pi * viscosity * sum(length * (reference_area / area) ** 2 for length, area in lengths_areas)


def oscillatory_wall_friction(density, viscosity, omega, lengths_areas, reference_area):
    """Laminar oscillatory wall friction of pipe pieces at angular frequency ``omega`` (rad/s): returns the
    damping c_w (N s/m) and the added mass m_w (kg), both referred to A_ref.

    Fully developed laminar flow in a pipe of radius R driven harmonically (Womersley 1955; Uchida 1956):
    the mean velocity u and the pressure gradient G are related by rho i omega u = G (1 - F),
    F = 2 I1(z) / (z I0(z)), z = R sqrt(i omega / nu) = Wo e^(i pi/4), Wo = R sqrt(omega/nu).  Per unit
    length the piece then acts as a mass rho A Re[1/(1 - F)] and a damping -rho A omega Im[1/(1 - F)]
    (the wall shear's in-phase and quadrature parts).  With the asymptotic ratio
    I1(z)/I0(z) = 1 - 1/(2z) + O(z^-2) (Abramowitz & Stegun 9.7.1), F = 2/z - 1/z^2, i.e.

        1 - F = a + i b,   a = 1 - sqrt(2)/Wo,   b = sqrt(2)/Wo - 1/Wo^2,
        c_s = rho A_s L_s omega b / (a^2 + b^2),   m_s = rho A_s L_s (a / (a^2 + b^2) - 1)   (beyond rho A L)

    referred like the other losses: c_w = sum c_s (A_ref/A_s)^2, m_w = sum m_s (A_ref/A_s)^2.  To leading
    order c_s = pi D_s L_s sqrt(rho mu omega / 2) (the Stokes-layer law) and m_s = c_s / omega.  Valid for
    Wo >~ 5 (the engine file's check); at Wo = 30 the decrement of an open U-tube agrees with the exact
    root of its characteristic equation to 1e-4 (``flpee verify --case TUS1c``)."""
    c_total, m_total = 0.0, 0.0
    for length, area in lengths_areas:
        radius = diameter_of(area) / 2
        wo = radius * (omega * density / viscosity) ** 0.5
        a = 1.0 - 2.0**0.5 / wo
        b = 2.0**0.5 / wo - 1.0 / wo**2
        norm = a * a + b * b
        scale = density * area * length * (reference_area / area) ** 2
        c_total += scale * omega * b / norm
        m_total += scale * (a / norm - 1.0)
    return c_total, m_total


def darcy_wall_damping(density, darcy_factor, lengths_areas, reference_area):
    """Turbulent wall friction at a given Darcy friction factor f_D: the quadratic coefficient (N s^2/m^2)

        c_D = 0.5 rho A_ref sum_s f_D (L_s / D_s) (A_ref/A_s)^2,   D_s = sqrt(4 A_s / pi),

    of F = -c_D v|v|, from the Darcy-Weisbach law dp_s = f_D (L_s/D_s) rho u_s|u_s|/2 in every piece (length
    L_s m, area A_s m^2) moving at u_s = v A_ref/A_s, referred to A_ref by the power F v = sum dp_s A_s u_s:
    the minor-loss form with K_s = f_D L_s / D_s.  The factor of a fully turbulent smooth pipe is
    0.3164 Re^-1/4 (Blasius, 4e3 < Re < 1e5) or the Haaland / Colebrook value of a rough one (Moody chart);
    constant f_D is the fully rough (Reynolds-independent) regime."""
    total = 0.0
    for length, area in lengths_areas:
        diameter = diameter_of(area)
        total += darcy_factor * length / diameter * (reference_area / area) ** 2
    return 0.5 * density * reference_area * total


BLASIUS_COEFFICIENT = 0.3164  # f_D = 0.3164 Re^-1/4, smooth pipes, 4e3 < Re < 1e5 (Blasius 1913)


def blasius_wall_coefficient(density, viscosity, lengths_areas, reference_area):
    """The coefficient C_B (N (s/m)^1.75) of the Blasius wall friction F = -C_B |v|^0.75 v:

        C_B = 0.5 rho A_ref sum_s 0.3164 (nu / D_s)^(1/4) (L_s / D_s) (A_ref/A_s)^1.75,   nu = mu / rho,

    from dp_s = f_s (L_s/D_s) rho u_s|u_s|/2 with the smooth-pipe factor f_s = 0.3164 Re_s^-1/4 on the
    instantaneous Reynolds number Re_s = |u_s| D_s / nu of every piece (Blasius 1913; e.g. White, Fluid
    Mechanics, eq. 6.48), u_s = v A_ref/A_s, referred to A_ref by the power.  Quasi-steady: the correlation
    of steady flow at the oscillation's instantaneous velocity; it holds for 4e3 < Re_s < 1e5 (near the flow
    reversals Re_s is lower, where the force ~|v|^1.75 is small beside the laminar law that is added)."""
    nu = viscosity / density
    total = 0.0
    for length, area in lengths_areas:
        diameter = diameter_of(area)
        total += BLASIUS_COEFFICIENT * (nu / diameter) ** 0.25 * length / diameter * (reference_area / area) ** 1.75
    return 0.5 * density * reference_area * total


def blasius_wall_force(velocity, coefficient, width):
    """F = -C_B |v|^0.75 v (N) with |v| ~ sqrt(v^2 + w^2) (``width`` w in m/s: the model's velocity
    smoothing width) so that the Jacobian stays finite at v = 0 (the sharp law's second derivative is not)."""
    return -coefficient * (velocity * velocity + width * width) ** 0.375 * velocity


def minor_loss_damping(density, k_areas, reference_area):
    """0.5 rho A_ref sum K_s (A_ref/A_s)^2 (N s^2/m^2) for loss coefficients K_s at areas A_s."""
    return 0.5 * density * reference_area * sum(k * (reference_area / area) ** 2 for k, area in k_areas)


def column_loss_force(velocity, dry_force, dry_direction, viscous, turbulent, blasius=0.0, width=0.0):
    """The whole loss force of a column (N), referred to the velocity v of its first branch:

        F_loss = -(F_dry s + c_visc v + c_turb v|v|) - C_B (v^2 + w^2)^0.375 v

    with s the direction of dry friction, ``viscous`` c_visc (N s/m: the given coefficient plus the laminar
    wall law), ``turbulent`` c_turb (N s^2/m^2: the given coefficient, the minor losses, a Darcy wall
    factor) and ``blasius`` C_B (N (s/m)^1.75, :func:`blasius_wall_coefficient`; 0 without the Blasius wall
    law) with ``width`` w (m/s) the velocity smoothing of :func:`blasius_wall_force`."""
    return (-(dry_force * dry_direction + viscous * velocity + turbulent * velocity * ca.fabs(velocity))
            + blasius_wall_force(velocity, blasius, width))


def generator_force(velocity, damping):
    """Linear generator: F_gen = -c_g v (N); it converts the power c_g v^2 (W)."""
    return -damping * velocity
