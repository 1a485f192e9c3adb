"""Assembly of an engine definition into one symbolic CasADi model.

:func:`build_engine` turns a validated :class:`~flpee_opt.config.EngineModel` into an :class:`Engine`:

* ``x``: the state vector, scaled to order one (per column: displacement, velocity; per chamber: mass,
  temperature), with ``x_scale`` such that ``x_SI = x_scale * x``;
* ``u``: the discrete modes (controlled valve open flags, direction of dry friction, column stuck flags),
  piecewise constant between events;
* ``p``: every numeric quantity of the engine file as a named CasADi symbol (``param_names``), so
  calibration and optimisation can free any of them without rebuilding;
* CasADi Functions built once: ``rhs(x, u, p)``, ``outputs(x, u, p)`` (named, with units),
  ``rates(x, u, p)`` (bookkeeping flows, integrated by the simulator), ``roots(x, u, p)`` (event
  functions) and ``energy(x, p)``.

The assembly is done by per-component builders (:mod:`flpee_opt.assembly`: column, gas space, wall, valve)
adding to one accumulator; every law they apply is one function of :mod:`flpee_opt.physics`.  Solvers
consume the Engine and derive nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .assembly.accumulator import Assembly, RootInfo, Signal
from .assembly.column import add_branches, add_column
from .assembly.gas_space import add_gas_balance, add_gas_space
from .assembly.valve import add_level_triggers, add_valve
from .assembly.wall import add_wall
from .config import ControlledValve, EngineModel, ParameterInfo
from .physics.smoothing import smooth_sign

__all__ = ["Engine", "ModeLayout", "RootInfo", "Signal", "build_engine"]


@dataclass(frozen=True)
class ModeLayout:
    """Named slices of the mode vector ``u`` (one definition for model, simulator and periodic solver):

    ``u = [valve_open (controlled valves) | direction (dry friction, per column) | stuck (per column) |
    check_regime (check valves: -1 smoothed law, 0 shut, 1 opening, 2 fully open)]``.
    """

    n_valves: int
    n_columns: int
    n_checks: int

    @property
    def size(self) -> int:
        return self.n_valves + 2 * self.n_columns + self.n_checks

    @property
    def valve_open(self) -> slice:
        return slice(0, self.n_valves)

    @property
    def direction(self) -> slice:
        return slice(self.n_valves, self.n_valves + self.n_columns)

    @property
    def stuck(self) -> slice:
        return slice(self.n_valves + self.n_columns, self.n_valves + 2 * self.n_columns)

    @property
    def check_regime(self) -> slice:
        return slice(self.n_valves + 2 * self.n_columns, self.size)

    def direction_of(self, column: int) -> int:
        """Index of the dry-friction direction of ``column``."""
        return self.n_valves + column

    def stuck_of(self, column: int) -> int:
        """Index of the stuck flag of ``column``."""
        return self.n_valves + self.n_columns + column

    def check_of(self, valve: int) -> int:
        """Index of the regime of check valve ``valve`` (its index among the check valves)."""
        return self.n_valves + 2 * self.n_columns + valve


@dataclass
class Engine:
    config: EngineModel
    parameters: list[ParameterInfo]
    p: ca.SX
    p_values: np.ndarray
    states: list[Signal]
    x: ca.SX
    x_scale: np.ndarray
    modes: list[str]
    u: ca.SX
    rhs: ca.Function
    outputs: ca.Function
    output_signals: list[Signal]
    rates: ca.Function
    rate_signals: list[Signal]
    roots: ca.Function
    root_info: list[RootInfo]
    energy: ca.Function
    initial_state: ca.Function
    controlled_valves: list[ControlledValve]
    branch_slots: dict[str, tuple[int, int]] = field(default_factory=dict)
    # where the engine came from (``flpee_opt.load_engine``): the engine file and the overrides applied to
    # it, so that tools that re-read the file per record or per run (calibration) start from the same engine
    source: Path | None = None
    overrides: list[tuple[str, object]] = field(default_factory=list)

    # ---------------------------------------------------------------------------------------------
    @property
    def param_names(self) -> list[str]:
        return [info.path for info in self.parameters]

    def param_index(self, path: str) -> int:
        try:
            return self.param_names.index(path)
        except ValueError:
            raise KeyError(f"unknown parameter {path!r}; see `flpee check MODEL` for the list") from None

    def param_value(self, path: str, p: np.ndarray | None = None) -> float:
        values = self.p_values if p is None else p
        return float(values[self.param_index(path)])

    def with_params(self, updates: dict[str, float]) -> np.ndarray:
        """A copy of the parameter vector with some entries replaced (SI values)."""
        values = self.p_values.copy()
        for path, value in updates.items():
            values[self.param_index(path)] = float(value)
        return values

    def state_index(self, name: str) -> int:
        return [s.name for s in self.states].index(name)

    def output_index(self, name: str) -> int:
        return [s.name for s in self.output_signals].index(name)

    @property
    def layout(self) -> ModeLayout:
        """The slices of the mode vector (:class:`ModeLayout`)."""
        nv, nc = len(self.controlled_valves), len(self.config.columns)
        return ModeLayout(nv, nc, len(self.modes) - nv - 2 * nc)

    def default_modes(self) -> np.ndarray:
        """Initial discrete modes: valves as ``initially_open``, dry friction opposing the initial velocity."""
        layout = self.layout
        u = np.zeros(layout.size)
        u[layout.valve_open] = [1.0 if valve.initially_open else 0.0 for valve in self.controlled_valves]
        u[layout.direction] = [1.0 if column.initial.velocity >= 0 else -1.0 for column in self.config.columns]
        u[layout.check_regime] = -1.0  # check valves: smoothed law until the simulator knows their regime
        return u

    def smooth_modes(self, x: ca.SX, p: ca.SX, valve_open: ca.SX) -> ca.SX:
        """Modes for a smooth formulation: dry-friction direction = smoothed sign of the velocity."""
        layout = self.layout
        width = self.p[self.param_index("smoothing.velocity_width")]
        width = ca.substitute(width, self.p, p)
        dirs = [smooth_sign(x[2 * c + 1] * self.x_scale[2 * c + 1], width) for c in range(layout.n_columns)]
        return ca.vertcat(valve_open, *dirs, ca.DM.zeros(layout.n_columns), -ca.DM.ones(layout.n_checks))


def build_engine(model: EngineModel) -> Engine:
    """Assemble the symbolic model of an engine (see module docstring).

    The component builders of :mod:`flpee_opt.assembly` add to one :class:`~flpee_opt.assembly.Assembly`,
    in the order of the outputs, rates and roots: the columns' branches (levels and areas), the gas spaces
    on them (volumes, pressures), the valves between the spaces (flows), each chamber's wall and balance,
    the columns' motion, the controlled valves' level triggers."""
    asm = Assembly(model)
    for ci, column in enumerate(model.columns):
        add_branches(asm, ci, column)
    for chamber in model.chambers:
        add_gas_space(asm, chamber)
    for valve in model.valves:
        add_valve(asm, valve)
    for chamber in model.chambers:
        add_gas_balance(asm, chamber, add_wall(asm, chamber))
    for ci, column in enumerate(model.columns):
        add_column(asm, ci, column)
    for valve in asm.controlled:
        add_level_triggers(asm, valve)
    functions = asm.functions()
    return Engine(
        config=model,
        parameters=asm.parameters,
        p=asm.p,
        p_values=np.array([info.value for info in asm.parameters]),
        states=asm.states,
        x=asm.x,
        x_scale=asm.x_scale,
        modes=asm.mode_names,
        u=asm.u,
        controlled_valves=asm.controlled,
        branch_slots=asm.branch_slots,
        **functions,
    )
