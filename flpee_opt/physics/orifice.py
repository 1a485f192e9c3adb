"""Compressible flow through an orifice or valve: the Saint-Venant-Wantzel law.

For flow from an upstream reservoir (p_u, T_u) to a downstream one at p_d, with R = p_d / p_u:

    m_dot = Cd A p_u sqrt( 2 gamma / ((gamma - 1) r T_u) * (R^(2/gamma) - R^((gamma+1)/gamma)) )

valid for R >= R_c = (2 / (gamma + 1))^(gamma / (gamma - 1)); for R < R_c the flow is choked and R is
replaced by R_c (the flow function has its maximum there, so the switch is C1).  Source: the seed
paper, section 3.2 (Saint-Venant and Wantzel, 1839); e.g. also ISO 6358 and any gas-dynamics text.

Reverse flow is handled by blending the two directional laws with a smoothed step of p_a - p_b;
near p_a = p_b the square root is regularised (``signed_sqrt``) so that the law is linear in the
pressure difference within ``pressure_width`` (Pa) and keeps a finite slope.

A check valve's flow area is Cd A times its opening fraction (:func:`check_valve_opening`): shut below
its cracking pressure difference, fully open above its full-open one, linear in between.
"""

from __future__ import annotations

import casadi as ca

from .smoothing import signed_sqrt, smooth_clip01, smooth_step


def critical_pressure_ratio(gamma):
    """R_c = (2 / (gamma + 1))^(gamma / (gamma - 1)); 0.5283 for gamma = 1.4."""
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


def _directional_flow(area_cd, p_u, T_u, p_d, gamma, r, pressure_width):
    """Saint-Venant-Wantzel flow u -> d (kg/s); negative (regularised) when p_d > p_u."""
    ratio = ca.fmax(p_d / p_u, critical_pressure_ratio(gamma))
    z = 1.0 - ratio ** ((gamma - 1.0) / gamma)
    z_width = (gamma - 1.0) / gamma * pressure_width / p_u
    psi = ca.sqrt(2.0 * gamma / (gamma - 1.0)) * ratio ** (1.0 / gamma) * signed_sqrt(z, z_width)
    return area_cd * p_u / ca.sqrt(r * T_u) * psi


def orifice_flow(area_cd, p_a, T_a, p_b, T_b, gamma, r, pressure_width):
    """Mass flow (kg/s) and enthalpy flow (W) from reservoir a to reservoir b through area Cd*A (m^2).

    The forward part carries the stagnation enthalpy cp*T_a of reservoir a, the reverse part cp*T_b
    (upwind).  Returns ``(m_dot, H_dot)``, both positive from a to b.
    """
    cp = gamma * r / (gamma - 1.0)
    w = smooth_step(p_a - p_b, pressure_width)
    forward = _directional_flow(area_cd, p_a, T_a, p_b, gamma, r, pressure_width)
    backward = _directional_flow(area_cd, p_b, T_b, p_a, gamma, r, pressure_width)
    m_dot = w * forward - (1.0 - w) * backward
    h_dot = cp * (w * forward * T_a - (1.0 - w) * backward * T_b)
    return m_dot, h_dot


def check_valve_opening(lift, regime, width):
    """Open fraction of a check valve from its lift s = (dp - dp_crack)/(dp_full - dp_crack).

    The sharp law is min(max(s, 0), 1).  ``regime`` selects how it is evaluated: 0 closed, 1 opening
    (fraction max(s, 0)), 2 fully open, so that within a phase of the simulator or of the multi-phase
    collocation the law is smooth and the kinks lie on phase boundaries; -1 uses the smoothed law
    ``smooth_clip01(s, width)`` everywhere (for formulations without check-valve events).  The selection
    uses the Lagrange polynomials of the nodes -1, 0, 1, 2, exact for these integer values.
    """
    r = regime
    smooth_part = -r * (r - 1.0) * (r - 2.0) / 6.0
    ramp_part = -(r + 1.0) * r * (r - 2.0) / 2.0
    open_part = (r + 1.0) * r * (r - 1.0) / 6.0
    # the opening fraction is max(s, 0): within its phase s >= 0 and the law is smooth; past the closing
    # event, before the simulator has located it, a negative s would be a negative area (flow against the
    # pressure difference, an explosive instability that makes CVODES fail within one output step)
    return smooth_part * smooth_clip01(lift, width) + ramp_part * ca.fmax(lift, 0.0) + open_part
