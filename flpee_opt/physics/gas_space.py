"""Mass and energy balance of an open, variable-volume space of ideal gas (uniform state).

With mass m (kg), temperature T (K), volume V (m^3), cv = r/(gamma-1), the inflows m_dot_k and their
enthalpy flows H_dot_k (W), heat input Q_dot (W):

    dm/dt      = sum_k m_dot_k
    d(m cv T)/dt = sum_k H_dot_k - p dV/dt + Q_dot          (first law for an open system)
    =>  m cv dT/dt = sum_k H_dot_k - cv T sum_k m_dot_k - p dV/dt + Q_dot
    p = m r T / V

Source: e.g. Moran & Shapiro, Fundamentals of Engineering Thermodynamics, control-volume energy
balance with negligible kinetic and potential energy of the gas.

The pneumatic power of a flow discharged to ambient (:func:`expansion_power`) is the work of its ideal
adiabatic (isentropic) expansion from the state of the space it leaves down to the ambient pressure.
"""

from __future__ import annotations

import casadi as ca


def gas_pressure(mass, temperature, volume, gas_constant):
    """Ideal gas: p = m r T / V (Pa)."""
    return mass * gas_constant * temperature / volume


def internal_energy(mass, temperature, gamma, gas_constant):
    """Internal energy of the gas (J) relative to 0 K: m cv T, cv = r/(gamma-1)."""
    return mass * (gas_constant / (gamma - 1.0)) * temperature


def gas_space_rates(mass, temperature, pressure, volume_rate, m_dot_in, h_dot_in, q_dot, gamma, gas_constant):
    """Return (dm/dt, dT/dt) of a gas space from its net inflows (kg/s, W), dV/dt (m^3/s) and Q_dot (W)."""
    cv = gas_constant / (gamma - 1.0)
    dm_dt = m_dot_in
    dT_dt = (h_dot_in - cv * temperature * m_dot_in - pressure * volume_rate + q_dot) / (mass * cv)
    return dm_dt, dT_dt


def expansion_power(mass_flow, pressure, temperature, ambient_pressure, gamma, gas_constant):
    """Power (W) of the ideal adiabatic expansion of a gas flow ``mass_flow`` (kg/s, >= 0) from (p, T) (Pa, K)
    to the ambient pressure p_a (Pa):

        P = m_dot cp T (1 - (p_a / p)^((gamma - 1)/gamma)),   cp = gamma r / (gamma - 1),

    the isentropic enthalpy drop of a steady flow (e.g. Moran & Shapiro, isentropic turbine work); a gas
    below ambient pressure gives nothing (the bracket is clipped at 0)."""
    cp = gamma * gas_constant / (gamma - 1.0)
    expansion = 1.0 - (ambient_pressure / pressure) ** ((gamma - 1.0) / gamma)
    return mass_flow * cp * temperature * ca.fmax(expansion, 0.0)
