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

The physics comes only from :mod:`flpee_opt.physics`; solvers consume this object and derive nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from .config import CheckValve, ControlledValve, EngineModel, ParameterInfo, parameter_table
from .physics.column import (
    column_acceleration,
    effective_mass,
    gravity_force,
    gravity_potential,
    pressure_force,
)
from .physics.friction import (
    blasius_wall_coefficient,
    blasius_wall_force,
    column_loss_force,
    darcy_wall_damping,
    generator_force,
    laminar_damping,
    minor_loss_damping,
    oscillatory_wall_friction,
)
from .physics.gas_space import gas_pressure, gas_space_rates
from .physics.heat import wall_heat_flow
from .physics.orifice import orifice_flow
from .physics.smoothing import smooth_clip01, smooth_sign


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


def _state_scales(model: EngineModel) -> list[tuple[Signal, float]]:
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
                model.branch(b)[2].area * (model.branch(b)[2].cylinder_height - model.branch(b)[2].rest_level)
                for b in chamber.branches
            )
        mass_scale = model.ambient.pressure * volume / (r * model.ambient.temperature)
        out.append((Signal(f"{chamber.name}.m", "kg"), mass_scale))
        out.append((Signal(f"{chamber.name}.T", "K"), model.ambient.temperature))
    return out


def build_engine(model: EngineModel) -> Engine:
    """Assemble the symbolic model of an engine (see module docstring)."""
    params = parameter_table(model)
    names = [info.path for info in params]
    p = ca.SX.sym("p", len(params))
    P = {name: p[i] for i, name in enumerate(names)}

    scaled = _state_scales(model)
    states = [s for s, _ in scaled]
    x_scale = np.array([scale for _, scale in scaled])
    x = ca.SX.sym("x", len(states))
    X = {s.name: x[i] * x_scale[i] for i, s in enumerate(states)}

    controlled = [v for v in model.valves if isinstance(v, ControlledValve)]
    mode_names = [f"{v.name}.open" for v in controlled]
    mode_names += [f"{c.name}.dry_direction" for c in model.columns]
    mode_names += [f"{c.name}.stuck" for c in model.columns]
    checks = [v for v in model.valves if isinstance(v, CheckValve)]
    mode_names += [f"{v.name}.regime" for v in checks]
    u = ca.SX.sym("u", len(mode_names))
    U = {name: u[i] for i, name in enumerate(mode_names)}

    gamma = P["gas.gamma"]
    r = P["gas.gas_constant"]
    cv = r / (gamma - 1.0)
    cp = gamma * r / (gamma - 1.0)
    rho = P["liquid.density"]
    mu = P["liquid.viscosity"]
    p_amb = P["ambient.pressure"]
    T_amb = P["ambient.temperature"]
    w_p = P["smoothing.pressure_width"]

    outputs: list[tuple[Signal, ca.SX]] = []
    rates: list[tuple[Signal, ca.SX]] = []
    roots: list[tuple[RootInfo, ca.SX]] = []

    # ---- geometry of branches -----------------------------------------------------------------
    branch_slots: dict[str, tuple[int, int]] = {}
    level: dict[str, ca.SX] = {}  # level change z_b (m)
    level_rate: dict[str, ca.SX] = {}
    area: dict[str, ca.SX] = {}
    for ci, column in enumerate(model.columns):
        xc, vc = X[f"{column.name}.x"], X[f"{column.name}.v"]
        b1, b2 = column.branches
        prefix = f"columns.{column.name}.branches"
        a1 = math.pi * P[f"{prefix}.{b1.name}.diameter"] ** 2 / 4
        a2 = math.pi * P[f"{prefix}.{b2.name}.diameter"] ** 2 / 4
        area[b1.name], area[b2.name] = a1, a2
        level[b1.name], level[b2.name] = xc, -xc * a1 / a2
        level_rate[b1.name], level_rate[b2.name] = vc, -vc * a1 / a2
        branch_slots[b1.name], branch_slots[b2.name] = (ci, 0), (ci, 1)

    def branch_param(name: str, key: str) -> ca.SX:
        ci, _ = branch_slots[name]
        return P[f"columns.{model.columns[ci].name}.branches.{name}.{key}"]

    # ---- gas chambers: pressure, volume --------------------------------------------------------
    pressure: dict[str, ca.SX] = {"ambient": p_amb}
    temperature: dict[str, ca.SX] = {"ambient": T_amb}
    volume: dict[str, ca.SX] = {}
    volume_rate: dict[str, ca.SX] = {}
    for chamber in model.chambers:
        prefix = f"chambers.{chamber.name}"
        if chamber.volume is not None:
            vol, vol_rate = P[f"{prefix}.volume"], 0.0
        else:
            vol, vol_rate = P[f"{prefix}.dead_volume"], 0.0
            for b in chamber.branches:
                gap = branch_param(b, "cylinder_height") - branch_param(b, "rest_level") - level[b]
                vol = vol + area[b] * gap
                vol_rate = vol_rate - area[b] * level_rate[b]
        volume[chamber.name], volume_rate[chamber.name] = vol, vol_rate
        mass, temp = X[f"{chamber.name}.m"], X[f"{chamber.name}.T"]
        pressure[chamber.name] = gas_pressure(mass, temp, vol, r)
        temperature[chamber.name] = temp

    # ---- valves ---------------------------------------------------------------------------------
    m_in: dict[str, ca.SX] = {c.name: 0.0 for c in model.chambers}
    h_in: dict[str, ca.SX] = {c.name: 0.0 for c in model.chambers}
    amb_mass_in, amb_enthalpy_in, amb_mass_abs, amb_enthalpy_abs = 0.0, 0.0, 0.0, 0.0
    pneumatic_power, delivered_flow = 0.0, 0.0
    for valve in model.valves:
        prefix = f"valves.{valve.name}"
        a, b = valve.from_, valve.to
        area_cd = P[f"{prefix}.discharge_coefficient"] * math.pi * P[f"{prefix}.diameter"] ** 2 / 4
        if isinstance(valve, CheckValve):
            crack, full = P[f"{prefix}.cracking_pressure"], P[f"{prefix}.full_open_pressure"]
            lift = (pressure[a] - pressure[b] - crack) / (full - crack)
            opening = check_valve_opening(lift, U[f"{valve.name}.regime"], w_p / (full - crack))
            roots.append((RootInfo("check", valve=checks.index(valve), threshold=0), lift))
            roots.append((RootInfo("check", valve=checks.index(valve), threshold=1), lift - 1.0))
        elif isinstance(valve, ControlledValve):
            opening = U[f"{valve.name}.open"]
        else:
            opening = 1.0
        m_dot, h_dot = orifice_flow(opening * area_cd, pressure[a], temperature[a], pressure[b], temperature[b],
                                    gamma, r, w_p)
        outputs += [
            (Signal(f"{valve.name}.m_dot", "kg/s"), m_dot),
            (Signal(f"{valve.name}.opening", ""), opening if not isinstance(opening, float) else ca.SX(opening)),
        ]
        if a != "ambient":
            m_in[a] -= m_dot
            h_in[a] -= h_dot
        if b != "ambient":
            m_in[b] += m_dot
            h_in[b] += h_dot
        if a == "ambient":
            amb_mass_in += m_dot
            amb_enthalpy_in += h_dot
        if b == "ambient":
            amb_mass_in -= m_dot
            amb_enthalpy_in -= h_dot
        if "ambient" in (a, b):
            amb_mass_abs += ca.fabs(m_dot)
            amb_enthalpy_abs += ca.fabs(h_dot)
        if valve.output:
            # ideal adiabatic expansion of the discharged gas from its upstream state to ambient
            up = a if b == "ambient" else b
            flow_out = ca.fmax(m_dot if b == "ambient" else -m_dot, 0.0)
            expansion = 1.0 - (p_amb / pressure[up]) ** ((gamma - 1.0) / gamma)
            pneumatic_power += flow_out * cp * temperature[up] * ca.fmax(expansion, 0.0)
            delivered_flow += flow_out

    # ---- chamber balances --------------------------------------------------------------------
    dx: dict[str, ca.SX] = {}
    heat_total = 0.0
    indicated: list[tuple[Signal, ca.SX]] = []
    for chamber in model.chambers:
        prefix = f"chambers.{chamber.name}"
        name = chamber.name
        if chamber.wall is not None:
            q_dot = wall_heat_flow(P[f"{prefix}.wall.conductance"], P[f"{prefix}.wall.temperature"], temperature[name])
        else:
            q_dot = ca.SX(0.0)
        heat_total += q_dot
        if chamber.wall is not None:
            indicated.append((Signal(f"{name}.heat", "J"), q_dot))
        dm, dT = gas_space_rates(X[f"{name}.m"], temperature[name], pressure[name], volume_rate[name],
                                 m_in[name], h_in[name], q_dot, gamma, r)
        dx[f"{name}.m"], dx[f"{name}.T"] = dm, dT
        outputs += [
            (Signal(f"{name}.p", "Pa"), pressure[name]),
            (Signal(f"{name}.T", "K"), temperature[name]),
            (Signal(f"{name}.V", "m^3"), volume[name]),
            (Signal(f"{name}.m", "kg"), X[f"{name}.m"]),
            (Signal(f"{name}.Q_dot", "W"), q_dot),
        ]
        if chamber.branches:
            indicated.append((Signal(f"{name}.pdV", "J"), pressure[name] * volume_rate[name]))
            outputs.append((Signal(f"{name}.dV_dt", "m^3/s"), volume_rate[name]))
        roots.append((RootInfo("limit", message=f"gas in chamber {name!r} is exhausted (mass reached zero)"),
                      X[f"{name}.m"] / x_scale[[s.name for s in states].index(f"{name}.m")] - 1e-6))
        roots.append((RootInfo("limit", message=f"gas temperature in chamber {name!r} fell to 1 K"),
                      temperature[name] - 1.0))

    # ---- columns -------------------------------------------------------------------------------
    generator_total, friction_total, ambient_head_work = 0.0, 0.0, 0.0
    for ci, column in enumerate(model.columns):
        prefix = f"columns.{column.name}"
        b1, b2 = column.branches
        a1, a2 = area[b1.name], area[b2.name]
        xc, vc = X[f"{column.name}.x"], X[f"{column.name}.v"]
        h1, h2 = branch_param(b1.name, "rest_level"), branch_param(b2.name, "rest_level")
        pieces = [(h1, a1), (h2, a2)]
        k_pieces = []
        for seg in column.segments:
            seg_prefix = f"{prefix}.segments.{seg.name}"
            seg_area = math.pi * P[f"{seg_prefix}.diameter"] ** 2 / 4
            pieces.append((P[f"{seg_prefix}.length"], seg_area))
            k_pieces.append((P[f"{seg_prefix}.minor_loss_k"], seg_area))
        k_pieces.append((P[f"{prefix}.friction.minor_loss_k"], a1))
        m_eff = effective_mass(rho, pieces, a1)
        viscous = P[f"{prefix}.friction.viscous_coefficient"]
        # wall friction of every branch and segment (physics.friction), each law times its multiplier
        wall_k = P[f"{prefix}.friction.wall_multiplier"]
        if column.friction.laminar_wall_friction and column.friction.wall_law == "oscillatory":
            # the declared frequency; the periodic solve replaces it by 1/period (config.cycle_frequency_paths)
            omega = 2 * math.pi * P[f"{prefix}.friction.frequency"]
            c_wall, m_wall = oscillatory_wall_friction(rho, mu, omega, pieces, a1)
            viscous, m_eff = viscous + wall_k * c_wall, m_eff + wall_k * m_wall
        elif column.friction.laminar_wall_friction:
            viscous = viscous + wall_k * laminar_damping(mu, pieces, a1)
        turbulent = P[f"{prefix}.friction.turbulent_coefficient"] + minor_loss_damping(rho, k_pieces, a1)
        turb_k = P[f"{prefix}.friction.turbulent_multiplier"]
        if column.friction.turbulent_wall_law == "darcy":
            turbulent = turbulent + turb_k * darcy_wall_damping(rho, P[f"{prefix}.friction.darcy_factor"], pieces, a1)
        f_blasius = 0.0
        if column.friction.turbulent_wall_law == "blasius":
            f_blasius = blasius_wall_force(vc, turb_k * blasius_wall_coefficient(rho, mu, pieces, a1),
                                           P["smoothing.velocity_width"])
        dry = P[f"{prefix}.friction.dry_force"]
        p1 = pressure[_chamber_of(model, b1.name)]
        p2 = pressure[_chamber_of(model, b2.name)]
        f_p = pressure_force(a1, p1, p2)
        f_g = gravity_force(rho, a1, a2, h1, h2, xc)
        f_loss = column_loss_force(vc, dry, U[f"{column.name}.dry_direction"], viscous, turbulent) + f_blasius
        f_gen = generator_force(vc, P[f"{prefix}.generator.damping"])
        stuck = U[f"{column.name}.stuck"]
        accel = column_acceleration(m_eff, f_p, f_g, f_loss, f_gen)
        dx[f"{column.name}.x"] = (1.0 - stuck) * vc
        dx[f"{column.name}.v"] = (1.0 - stuck) * accel
        net_without_dry = f_p + f_g + column_loss_force(vc, 0.0, 0.0, viscous, turbulent) + f_blasius + f_gen
        outputs.append((Signal(f"{column.name}.F_drive", "N"), net_without_dry))
        p_gen = -f_gen * vc * (1.0 - stuck)
        p_fric = -f_loss * vc * (1.0 - stuck)
        generator_total += p_gen
        friction_total += p_fric
        for b in (b1, b2):
            if _chamber_of(model, b.name) == "ambient":
                ambient_head_work += -p_amb * area[b.name] * level_rate[b.name] * (1.0 - stuck)
        outputs += [
            (Signal(f"{column.name}.x", "m"), xc),
            (Signal(f"{column.name}.v", "m/s"), vc),
            (Signal(f"{b1.name}.level", "m"), level[b1.name]),
            (Signal(f"{b2.name}.level", "m"), level[b2.name]),
            (Signal(f"{column.name}.F_pressure", "N"), f_p),
            (Signal(f"{column.name}.F_gravity", "N"), f_g),
            (Signal(f"{column.name}.F_loss", "N"), f_loss),
            (Signal(f"{column.name}.F_generator", "N"), f_gen),
            (Signal(f"{column.name}.P_generator", "W"), p_gen),
            (Signal(f"{column.name}.P_friction", "W"), p_fric),
            (Signal(f"{column.name}.m_eff", "kg"), m_eff),
        ]
        roots.append((RootInfo("velocity", column=ci), vc))
        roots.append((RootInfo("unstick", column=ci), ca.fabs(net_without_dry) - dry))
        for b in (b1, b2):
            clearance = branch_param(b.name, "cylinder_height") - branch_param(b.name, "rest_level") - level[b.name]
            roots.append((RootInfo("limit", message=f"liquid reached the cylinder head of branch {b.name!r}"),
                          clearance / branch_param(b.name, "cylinder_height")))
            roots.append((RootInfo("limit", message=f"branch {b.name!r} emptied of liquid (gas would blow through "
                                   "the column)"), (branch_param(b.name, "rest_level") + level[b.name])
                          / branch_param(b.name, "cylinder_height")))

    # ---- level triggers of controlled valves -----------------------------------------------------
    for valve in controlled:
        for which in ("open", "close"):
            trig = getattr(valve, which)
            if trig.event == "level":
                path = f"valves.{valve.name}.{which}.level"
                roots.append((RootInfo("level", branch=trig.branch, level_path=path), level[trig.branch] - P[path]))

    # ---- totals ----------------------------------------------------------------------------------
    outputs += [
        (Signal("heat_input", "W"), heat_total),
        (Signal("generator_power", "W"), generator_total),
        (Signal("friction_power", "W"), friction_total),
        (Signal("pneumatic_power", "W"), pneumatic_power),
        (Signal("delivered_mass_flow", "kg/s"), delivered_flow),
    ]
    rates += [
        (Signal("mass_in_ambient", "kg"), amb_mass_in),
        (Signal("mass_abs_ambient", "kg"), amb_mass_abs),
        (Signal("enthalpy_in_ambient", "J"), amb_enthalpy_in),
        (Signal("enthalpy_abs_ambient", "J"), amb_enthalpy_abs),
        (Signal("heat_input", "J"), heat_total),
        (Signal("heat_abs", "J"), _abs_sum([
            wall_heat_flow(P[f"chambers.{c.name}.wall.conductance"], P[f"chambers.{c.name}.wall.temperature"],
                           temperature[c.name]) for c in model.chambers if c.wall is not None])),
        (Signal("generator_work", "J"), generator_total),
        (Signal("friction_work", "J"), friction_total),
        (Signal("ambient_head_work", "J"), ambient_head_work),
        (Signal("pneumatic_work", "J"), pneumatic_power),
        (Signal("delivered_mass", "kg"), delivered_flow),
        *indicated,
    ]

    # ---- energy --------------------------------------------------------------------------------
    energy = 0.0
    for chamber in model.chambers:
        energy += X[f"{chamber.name}.m"] * cv * temperature[chamber.name]
    for column in model.columns:
        b1, b2 = column.branches
        ci = branch_slots[b1.name][0]
        m_eff = outputs[[s.name for s, _ in outputs].index(f"{column.name}.m_eff")][1]
        energy += 0.5 * m_eff * X[f"{column.name}.v"] ** 2
        energy += gravity_potential(rho, area[b1.name], area[b2.name], branch_param(b1.name, "rest_level"),
                                    branch_param(b2.name, "rest_level"), X[f"{column.name}.x"])

    # ---- initial state ------------------------------------------------------------------------------
    x0_si: list[ca.SX] = []
    for column in model.columns:
        x0_si += [P[f"columns.{column.name}.initial.displacement"], P[f"columns.{column.name}.initial.velocity"]]
    x0_sub = ca.vertcat(*x0_si)
    for chamber in model.chambers:
        prefix = f"chambers.{chamber.name}"
        p_init = P.get(f"{prefix}.initial.pressure", p_amb)
        if f"{prefix}.initial.temperature" in P:
            t_init = P[f"{prefix}.initial.temperature"]
        elif chamber.wall is not None and chamber.wall.conductance > 0:
            t_init = P[f"{prefix}.wall.temperature"]
        else:
            t_init = T_amb
        # volume at the initial column positions
        vol0 = ca.substitute(volume[chamber.name], x[: 2 * len(model.columns)],
                             x0_sub / x_scale[: 2 * len(model.columns)])
        x0_si += [p_init * vol0 / (r * t_init), t_init]

    xdot_scaled = ca.vertcat(*[dx[s.name] for s in states]) / x_scale
    rhs = ca.Function("rhs", [x, u, p], [xdot_scaled], ["x", "u", "p"], ["xdot"])
    out_fn = ca.Function("outputs", [x, u, p], [ca.vertcat(*[e for _, e in outputs])], ["x", "u", "p"], ["y"])
    rate_fn = ca.Function("rates", [x, u, p], [ca.vertcat(*[e for _, e in rates])], ["x", "u", "p"], ["r"])
    root_fn = ca.Function("roots", [x, u, p], [ca.vertcat(*[e for _, e in roots])], ["x", "u", "p"], ["g"])
    energy_fn = ca.Function("energy", [x, p], [energy], ["x", "p"], ["E"])
    init_fn = ca.Function("x0", [p], [ca.vertcat(*x0_si) / x_scale], ["p"], ["x0"])

    return Engine(
        config=model,
        parameters=params,
        p=p,
        p_values=np.array([info.value for info in params]),
        states=states,
        x=x,
        x_scale=x_scale,
        modes=mode_names,
        u=u,
        rhs=rhs,
        outputs=out_fn,
        output_signals=[s for s, _ in outputs],
        rates=rate_fn,
        rate_signals=[s for s, _ in rates],
        roots=root_fn,
        root_info=[info for info, _ in roots],
        energy=energy_fn,
        initial_state=init_fn,
        controlled_valves=controlled,
        branch_slots=branch_slots,
    )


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


def _chamber_of(model: EngineModel, branch: str) -> str:
    chamber = model.chamber_above(branch)
    return chamber.name if chamber is not None else "ambient"


def _abs_sum(terms: list[ca.SX]) -> ca.SX:
    total = ca.SX(0.0)
    for term in terms:
        total += ca.fabs(term)
    return total
