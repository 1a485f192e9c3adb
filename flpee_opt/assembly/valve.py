"""Builder of a valve between two gas spaces (chambers or 'ambient'): its opening (a check valve's law of
its pressure difference, a controlled valve's open mode, an orifice always open), its flow, the check
valve's events, the pneumatic power of an ``output`` valve (:func:`add_valve`, after the gas spaces); the
level triggers of a controlled valve (:func:`add_level_triggers`, after the columns).

A new valve kind: its schema in ``config.py`` (a member of ``config.Valve``), its opening or flow law in
:mod:`flpee_opt.physics.orifice`, and one branch of :func:`valve_opening` here.
"""

from __future__ import annotations

import casadi as ca

from ..config import CheckValve, ControlledValve, ValveBase
from ..physics.gas_space import expansion_power
from ..physics.geometry import circle_area
from ..physics.orifice import check_valve_opening, orifice_flow
from .accumulator import Assembly, RootInfo


def valve_opening(asm: Assembly, valve: ValveBase):
    """The open fraction of the valve (1.0 for an orifice); a check valve adds its two events (lift 0, 1)."""
    prefix = f"valves.{valve.name}"
    if isinstance(valve, CheckValve):
        crack, full = asm.P[f"{prefix}.cracking_pressure"], asm.P[f"{prefix}.full_open_pressure"]
        lift = (asm.pressure[valve.from_] - asm.pressure[valve.to] - crack) / (full - crack)
        opening = check_valve_opening(lift, asm.U[f"{valve.name}.regime"], asm.pressure_width / (full - crack))
        index = asm.checks.index(valve)
        asm.root(RootInfo("check", valve=index, threshold=0), lift)
        asm.root(RootInfo("check", valve=index, threshold=1), lift - 1.0)
        return opening
    if isinstance(valve, ControlledValve):
        return asm.U[f"{valve.name}.open"]
    return 1.0


def add_valve(asm: Assembly, valve: ValveBase) -> None:
    """The flow from ``valve.from_`` to ``valve.to``: the inflows of both spaces, the ambient bookkeeping,
    and for an ``output`` valve the delivered flow and its expansion power."""
    prefix = f"valves.{valve.name}"
    a, b = valve.from_, valve.to
    area_cd = circle_area(asm.P[f"{prefix}.diameter"], asm.P[f"{prefix}.discharge_coefficient"])
    opening = valve_opening(asm, valve)
    m_dot, h_dot = orifice_flow(opening * area_cd, asm.pressure[a], asm.temperature[a], asm.pressure[b],
                                asm.temperature[b], asm.gamma, asm.r, asm.pressure_width)
    asm.output(f"{valve.name}.m_dot", "kg/s", m_dot)
    asm.output(f"{valve.name}.opening", "", opening if not isinstance(opening, float) else ca.SX(opening))
    if a != "ambient":
        asm.m_in[a] -= m_dot
        asm.h_in[a] -= h_dot
    if b != "ambient":
        asm.m_in[b] += m_dot
        asm.h_in[b] += h_dot
    if a == "ambient":
        asm.add("ambient_mass", m_dot)
        asm.add("ambient_enthalpy", h_dot)
    if b == "ambient":
        asm.add("ambient_mass", -m_dot)
        asm.add("ambient_enthalpy", -h_dot)
    if "ambient" in (a, b):
        asm.add("ambient_mass_abs", ca.fabs(m_dot))
        asm.add("ambient_enthalpy_abs", ca.fabs(h_dot))
    if valve.output:
        # the gas discharged from the engine's side (upstream of the flow to ambient), expanded to ambient
        up = a if b == "ambient" else b
        flow_out = ca.fmax(m_dot if b == "ambient" else -m_dot, 0.0)
        asm.add("pneumatic", expansion_power(flow_out, asm.pressure[up], asm.temperature[up], asm.p_amb,
                                             asm.gamma, asm.r))
        asm.add("delivered", flow_out)


def add_level_triggers(asm: Assembly, valve: ControlledValve) -> None:
    """The events of a controlled valve's ``open``/``close`` triggers on a branch level (level - trigger)."""
    for which in ("open", "close"):
        trig = getattr(valve, which)
        if trig.event == "level":
            path = f"valves.{valve.name}.{which}.level"
            asm.root(RootInfo("level", branch=trig.branch, level_path=path), asm.level[trig.branch] - asm.P[path])
