"""Builder of a chamber (a gas space): its volume and pressure (:func:`add_gas_space`, after the columns'
branches that bound it, before the valves that connect it), then its mass and energy balance, initial
state and events (:func:`add_gas_balance`, once the valves have added their inflows and the wall its heat
flow)."""

from __future__ import annotations

import casadi as ca

from ..config import Chamber
from ..physics.gas_space import gas_pressure, gas_space_rates, internal_energy
from .accumulator import Assembly, RootInfo, Signal


def add_gas_space(asm: Assembly, chamber: Chamber) -> None:
    """Volume (fixed, or dead volume plus the gas column above each bounding branch), its rate, pressure."""
    prefix = f"chambers.{chamber.name}"
    if chamber.volume is not None:
        vol, vol_rate = asm.P[f"{prefix}.volume"], 0.0
    else:
        vol, vol_rate = asm.P[f"{prefix}.dead_volume"], 0.0
        for b in chamber.branches:
            gap = asm.branch_param(b, "cylinder_height") - asm.branch_param(b, "rest_level") - asm.level[b]
            vol = vol + asm.area[b] * gap
            vol_rate = vol_rate - asm.area[b] * asm.level_rate[b]
    asm.volume[chamber.name], asm.volume_rate[chamber.name] = vol, vol_rate
    mass, temp = asm.X[f"{chamber.name}.m"], asm.X[f"{chamber.name}.T"]
    asm.pressure[chamber.name] = gas_pressure(mass, temp, vol, asm.r)
    asm.temperature[chamber.name] = temp


def add_gas_balance(asm: Assembly, chamber: Chamber, q_dot: ca.SX) -> None:
    """dm/dt and dT/dt from the net inflows and the wall heat flow ``q_dot`` (W); outputs, the indicated
    work, the limits (no gas left, 1 K), the internal energy and the initial state."""
    name, prefix = chamber.name, f"chambers.{chamber.name}"
    mass, temperature, pressure = asm.X[f"{name}.m"], asm.temperature[name], asm.pressure[name]
    dm, dT = gas_space_rates(mass, temperature, pressure, asm.volume_rate[name], asm.m_in[name], asm.h_in[name],
                             q_dot, asm.gamma, asm.r)
    asm.dx[f"{name}.m"], asm.dx[f"{name}.T"] = dm, dT
    asm.output(f"{name}.p", "Pa", pressure)
    asm.output(f"{name}.T", "K", temperature)
    asm.output(f"{name}.V", "m^3", asm.volume[name])
    asm.output(f"{name}.m", "kg", mass)
    asm.output(f"{name}.Q_dot", "W", q_dot)
    if chamber.branches:
        asm.indicated.append((Signal(f"{name}.pdV", "J"), pressure * asm.volume_rate[name]))
        asm.output(f"{name}.dV_dt", "m^3/s", asm.volume_rate[name])
    mass_scale = asm.x_scale[[s.name for s in asm.states].index(f"{name}.m")]
    asm.root(RootInfo("limit", message=f"gas in chamber {name!r} is exhausted (mass reached zero)"),
             mass / mass_scale - 1e-6)
    asm.root(RootInfo("limit", message=f"gas temperature in chamber {name!r} fell to 1 K"), temperature - 1.0)
    asm.energy_terms.append(internal_energy(mass, temperature, asm.gamma, asm.r))

    # initial state: the given pressure (default ambient) and temperature (default: the wall's, else ambient)
    p_init = asm.P.get(f"{prefix}.initial.pressure", asm.p_amb)
    if f"{prefix}.initial.temperature" in asm.P:
        t_init = asm.P[f"{prefix}.initial.temperature"]
    elif chamber.wall is not None and chamber.wall.conductance > 0:
        t_init = asm.P[f"{prefix}.wall.temperature"]
    else:
        t_init = asm.T_amb
    volume0 = asm.at_initial_positions(asm.volume[name])  # at the initial column positions
    asm.x0[f"{name}.m"] = p_init * volume0 / (asm.r * t_init)
    asm.x0[f"{name}.T"] = t_init
