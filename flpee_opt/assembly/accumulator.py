"""The accumulator of the engine's assembly: what the component builders read and what they add.

:class:`Assembly` holds the symbols (parameters ``p``, scaled states ``x``, modes ``u``), the quantities one
component gives another (branch levels and areas from the columns; pressures, temperatures and volumes from
the gas spaces; net mass and enthalpy inflows from the valves), and the collections every builder appends
to: the state rates, outputs, bookkeeping rates, roots, energy terms and initial states.
:meth:`Assembly.functions` turns the collections into the CasADi Functions of the Engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..config import CheckValve, ControlledValve, EngineModel, parameter_table
from ..physics.geometry import circle_area


@dataclass(frozen=True)
class Signal:
    """A named scalar (state, output or rate) with its SI unit."""

    name: str
    unit: str

    @property
    def label(self) -> str:
        return f"{self.name}[{self.unit}]" if self.unit else self.name


@dataclass(frozen=True)
class RootInfo:
    """An event function of the simulator.

    kind: ``velocity`` (column velocity, for top/bottom and dry friction), ``unstick`` (net force minus
    dry friction of a stuck column), ``level`` (branch level minus a trigger level), ``check`` (lift of a
    check valve at its cracking or fully-open threshold), ``limit`` (a physical limit: the run stops
    when it reaches zero from above).
    """

    kind: str
    column: int = -1
    branch: str = ""
    level_path: str = ""
    message: str = ""
    valve: int = -1  # index among the check valves (kind 'check')
    threshold: int = 0  # 0: cracking (lift 0), 1: fully open (lift 1)


def state_scales(model: EngineModel) -> list[tuple[Signal, float]]:
    """The states in their order (per column: displacement, velocity; per chamber: mass, temperature) with
    the scale of each (x_SI = scale * x): the stroke, 1 m/s, the ambient mass of the chamber, T_ambient."""
    out: list[tuple[Signal, float]] = []
    r = model.gas.gas_constant
    for column in model.columns:
        b1 = column.branches[0]
        stroke_scale = max(b1.cylinder_height - b1.rest_level, 0.05)
        out.append((Signal(f"{column.name}.x", "m"), stroke_scale))
        out.append((Signal(f"{column.name}.v", "m/s"), 1.0))
    for chamber in model.chambers:
        if chamber.volume is not None:
            volume = chamber.volume
        else:
            volume = chamber.dead_volume + sum(
                circle_area(model.branch(b)[2].diameter) * (model.branch(b)[2].cylinder_height
                                                            - model.branch(b)[2].rest_level)
                for b in chamber.branches
            )
        mass_scale = model.ambient.pressure * volume / (r * model.ambient.temperature)
        out.append((Signal(f"{chamber.name}.m", "kg"), mass_scale))
        out.append((Signal(f"{chamber.name}.T", "K"), model.ambient.temperature))
    return out


class Assembly:
    """The symbols of an engine and everything its component builders add (see the module docstring)."""

    def __init__(self, model: EngineModel):
        self.model = model
        # parameters: every number of the engine file, in the order of config.parameter_table
        self.parameters = parameter_table(model)
        self.p = ca.SX.sym("p", len(self.parameters))
        self.P: dict[str, ca.SX] = {info.path: self.p[i] for i, info in enumerate(self.parameters)}
        # states, scaled; X: the SI value of each
        scaled = state_scales(model)
        self.states = [s for s, _ in scaled]
        self.x_scale = np.array([scale for _, scale in scaled])
        self.x = ca.SX.sym("x", len(self.states))
        self.X: dict[str, ca.SX] = {s.name: self.x[i] * self.x_scale[i] for i, s in enumerate(self.states)}
        # modes, in the order of model.ModeLayout: valve open | dry direction | stuck | check regime
        self.controlled = [v for v in model.valves if isinstance(v, ControlledValve)]
        self.checks = [v for v in model.valves if isinstance(v, CheckValve)]
        self.mode_names = [f"{v.name}.open" for v in self.controlled]
        self.mode_names += [f"{c.name}.dry_direction" for c in model.columns]
        self.mode_names += [f"{c.name}.stuck" for c in model.columns]
        self.mode_names += [f"{v.name}.regime" for v in self.checks]
        self.u = ca.SX.sym("u", len(self.mode_names))
        self.U: dict[str, ca.SX] = {name: self.u[i] for i, name in enumerate(self.mode_names)}

        P = self.P
        self.gamma, self.r = P["gas.gamma"], P["gas.gas_constant"]
        self.rho, self.mu = P["liquid.density"], P["liquid.viscosity"]
        self.p_amb, self.T_amb = P["ambient.pressure"], P["ambient.temperature"]
        self.pressure_width, self.velocity_width = P["smoothing.pressure_width"], P["smoothing.velocity_width"]

        # shared between components: branches (columns) ...
        self.branch_slots: dict[str, tuple[int, int]] = {}  # branch -> (column index, 0 or 1)
        self.level: dict[str, ca.SX] = {}  # level change z_b (m)
        self.level_rate: dict[str, ca.SX] = {}
        self.area: dict[str, ca.SX] = {}
        # ... gas spaces ('ambient' included) ...
        self.pressure: dict[str, ca.SX] = {"ambient": self.p_amb}
        self.temperature: dict[str, ca.SX] = {"ambient": self.T_amb}
        self.volume: dict[str, ca.SX] = {}
        self.volume_rate: dict[str, ca.SX] = {}
        # ... and the net inflows of every chamber (valves)
        self.m_in: dict[str, ca.SX] = {c.name: 0.0 for c in model.chambers}
        self.h_in: dict[str, ca.SX] = {c.name: 0.0 for c in model.chambers}

        # collected
        self.dx: dict[str, ca.SX] = {}  # SI rate of every state
        self.outputs: list[tuple[Signal, ca.SX]] = []
        self.indicated: list[tuple[Signal, ca.SX]] = []  # per-chamber rates (heat, p dV), after the totals
        self.roots: list[tuple[RootInfo, ca.SX]] = []
        self.energy_terms: list[ca.SX] = []
        self.x0: dict[str, ca.SX] = {}  # SI initial value of every state
        self.heat_flows: list[ca.SX] = []  # wall heat flows (for |Q| integrated)
        # totals over components (W or kg/s; integrated as rates)
        self.totals: dict[str, ca.SX] = {key: 0.0 for key in (
            "heat", "generator", "friction", "ambient_head", "pneumatic", "delivered",
            "ambient_mass", "ambient_mass_abs", "ambient_enthalpy", "ambient_enthalpy_abs")}

    # ---- reading -------------------------------------------------------------------------------
    def branch_param(self, branch: str, key: str) -> ca.SX:
        """The parameter ``key`` of a branch given by its name (e.g. ``rest_level``)."""
        ci, _ = self.branch_slots[branch]
        return self.P[f"columns.{self.model.columns[ci].name}.branches.{branch}.{key}"]

    def space_of(self, branch: str) -> str:
        """The name of the gas space above a branch: its chamber or 'ambient'."""
        chamber = self.model.chamber_above(branch)
        return chamber.name if chamber is not None else "ambient"

    def at_initial_positions(self, expr: ca.SX) -> ca.SX:
        """``expr`` with the columns' states at their initial values (e.g. a chamber's initial volume)."""
        n = 2 * len(self.model.columns)
        x0 = ca.vertcat(*[self.x0[s.name] for s in self.states[:n]])
        return ca.substitute(expr, self.x[:n], x0 / self.x_scale[:n])

    # ---- adding --------------------------------------------------------------------------------
    def output(self, name: str, unit: str, expr) -> None:
        self.outputs.append((Signal(name, unit), expr))

    def root(self, info: RootInfo, expr) -> None:
        self.roots.append((info, expr))

    def add(self, total: str, value) -> None:
        """Add ``value`` to one of the :attr:`totals`."""
        self.totals[total] += value

    # ---- the Functions -------------------------------------------------------------------------
    def _total_outputs(self) -> None:
        """The engine totals as outputs (W, kg/s), after every component's outputs."""
        t = self.totals
        self.output("heat_input", "W", t["heat"])
        self.output("generator_power", "W", t["generator"])
        self.output("friction_power", "W", t["friction"])
        self.output("pneumatic_power", "W", t["pneumatic"])
        self.output("delivered_mass_flow", "kg/s", t["delivered"])

    def rates(self) -> list[tuple[Signal, ca.SX]]:
        """The bookkeeping rates integrated by the simulator: the totals, then the per-chamber rates."""
        t = self.totals
        heat_abs = ca.SX(0.0)
        for q_dot in self.heat_flows:
            heat_abs += ca.fabs(q_dot)
        return [
            (Signal("mass_in_ambient", "kg"), t["ambient_mass"]),
            (Signal("mass_abs_ambient", "kg"), t["ambient_mass_abs"]),
            (Signal("enthalpy_in_ambient", "J"), t["ambient_enthalpy"]),
            (Signal("enthalpy_abs_ambient", "J"), t["ambient_enthalpy_abs"]),
            (Signal("heat_input", "J"), t["heat"]),
            (Signal("heat_abs", "J"), heat_abs),
            (Signal("generator_work", "J"), t["generator"]),
            (Signal("friction_work", "J"), t["friction"]),
            (Signal("ambient_head_work", "J"), t["ambient_head"]),
            (Signal("pneumatic_work", "J"), t["pneumatic"]),
            (Signal("delivered_mass", "kg"), t["delivered"]),
            *self.indicated,
        ]

    def functions(self) -> dict[str, object]:
        """The CasADi Functions ``rhs``, ``outputs``, ``rates``, ``roots``, ``energy``, ``initial_state`` and
        the signal lists (``output_signals``, ``rate_signals``, ``root_info``) of the Engine; called once, when
        every builder has run."""
        x, u, p = self.x, self.u, self.p
        self._total_outputs()
        rates = self.rates()
        energy = 0.0
        for term in self.energy_terms:
            energy += term
        xdot_scaled = ca.vertcat(*[self.dx[s.name] for s in self.states]) / self.x_scale
        x0_scaled = ca.vertcat(*[self.x0[s.name] for s in self.states]) / self.x_scale
        return {
            "rhs": ca.Function("rhs", [x, u, p], [xdot_scaled], ["x", "u", "p"], ["xdot"]),
            "outputs": ca.Function("outputs", [x, u, p], [ca.vertcat(*[e for _, e in self.outputs])],
                                   ["x", "u", "p"], ["y"]),
            "output_signals": [s for s, _ in self.outputs],
            "rates": ca.Function("rates", [x, u, p], [ca.vertcat(*[e for _, e in rates])], ["x", "u", "p"], ["r"]),
            "rate_signals": [s for s, _ in rates],
            "roots": ca.Function("roots", [x, u, p], [ca.vertcat(*[e for _, e in self.roots])],
                                 ["x", "u", "p"], ["g"]),
            "root_info": [info for info, _ in self.roots],
            "energy": ca.Function("energy", [x, p], [energy], ["x", "p"], ["E"]),
            "initial_state": ca.Function("x0", [p], [x0_scaled], ["p"], ["x0"]),
        }
