"""Mass and energy balance of an open, variable-volume space of ideal gas (uniform state).

With mass m (kg), temperature T (K), volume V (m^3), cv = r/(gamma-1), the inflows m_dot_k and their
enthalpy flows H_dot_k (W), heat input Q_dot (W):

    dm/dt      = sum_k m_dot_k
    d(m cv T)/dt = sum_k H_dot_k - p dV/dt + Q_dot          (first law for an open system)
    =>  m cv dT/dt = sum_k H_dot_k - cv T sum_k m_dot_k - p dV/dt + Q_dot
    p = m r T / V

Source: e.g. Moran & Shapiro, Fundamentals of Engineering Thermodynamics, control-volume energy
balance with negligible kinetic and potential energy of the gas.
"""

from __future__ import annotations


def gas_pressure(mass, temperature, volume, gas_constant):
    """Ideal gas: p = m r T / V (Pa)."""
    return mass * gas_constant * temperature / volume


def gas_space_rates(mass, temperature, pressure, volume_rate, m_dot_in, h_dot_in, q_dot, gamma, gas_constant):
    """Return (dm/dt, dT/dt) of a gas space from its net inflows (kg/s, W), dV/dt (m^3/s) and Q_dot (W)."""
    cv = gas_constant / (gamma - 1.0)
    dm_dt = m_dot_in
    dT_dt = (h_dot_in - cv * temperature * m_dot_in - pressure * volume_rate + q_dot) / (mass * cv)
    return dm_dt, dT_dt
