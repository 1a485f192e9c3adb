"""Wall heat exchange of a gas space: Q_dot = G (T_wall - T_gas), G = h*A in W/K (Newton's law)."""

from __future__ import annotations


def wall_heat_flow(conductance, wall_temperature, gas_temperature):
    """Heat flow into the gas (W) from a wall at ``wall_temperature`` (K) through ``conductance`` (W/K)."""
    return conductance * (wall_temperature - gas_temperature)
