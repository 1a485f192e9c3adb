"""Verification suite: the unit tests TUS of the seed paper (Table 1) against independent references.

Each case is a small engine file in ``flpee_opt/data/tus/`` (``models/tus/``) plus a reference computed *from that case's
parameters* (read from the validated configuration, never typed in): a closed form where one exists,
otherwise a second, separately written method -- a reduced ODE integrated by scipy.  Nothing here
uses :mod:`flpee_opt.physics` or the CasADi model for the references; the model is only run through
the public simulator API and its results are compared with the references.

==========  =====================================================================================
case        what is checked
==========  =====================================================================================
TUS1a/b     open heads: gravity oscillation frequency, uniform and non-uniform U
TUS2        closed heads: adiabatic gas-spring frequency (small amplitude, closed form) and the
            amplitude dependence at large stroke (scipy integration of the nonlinear 1-DOF ODE)
TUS3        TUS2 + dry friction: linear amplitude decay 4F/k per cycle, finite stop time and rest
            position (scipy stick-slip integration), rest inside the dead band |x - x_eq| <= F/k
TUS4        TUS2 + viscous friction: logarithmic decrement, damped frequency
TUS5        TUS2 + turbulent friction: energy dissipated per cycle (8/3) c w^2 X^3, hyperbolic decay
TUS11a/b    heating of the buffer tank: exponential temperature rise; with a discharge orifice, the
            outflow it drives (scipy tank ODE with the sharp Saint-Venant-Wantzel law)
TUS12a/b    blowdown of the tank: choked isentropic / isothermal closed forms, subsonic phase (scipy)
TUS12c      the tank driving a U column through one head (paper Fig. 9): first swing (scipy model),
            closed-form final equilibrium, energy bookkeeping
TUS13       isothermal expansion of the tank into the discharge valve: polytropic exponent 1 and the
            wall heat Q = V (p0 - p)
TUS21       closed heads with a linear generator: energy bookkeeping to 1e-6, generator share
WTUBE       W-tube, shared middle chamber: both normal-mode frequencies (eigenvalues of K, M)
==========  =====================================================================================

Entry points: :func:`list_cases`, :func:`run_case` (one case, optional ``--set``-style overrides) and
:func:`run_suite` (table, JSON, plots, exit code).
"""

from __future__ import annotations

import copy
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import quad, solve_ivp
from scipy.linalg import eigh
from scipy.optimize import brentq, minimize_scalar

from .config import EngineModel, apply_override, build_model, load_raw, override_items
from .units import to_si

#: standard gravity (m/s^2), the value of the model (ISO 80000-3)
G_STANDARD = 9.80665

#: folder of the case files: package data (``flpee_opt/data/tus``; ``models/tus`` in the repository links to it),
#: so that ``flpee verify`` runs from any directory after a normal ``pip install .``
TUS_DIR = Path(__file__).resolve().parent / "data" / "tus"

#: large-amplitude run of TUS2: turning point at this fraction of the head clearance of branch 1
LARGE_AMPLITUDE_FRACTION = 0.4

#: W-tube modal runs: largest column amplitude, as a fraction of the smallest head clearance
MODE_AMPLITUDE_FRACTION = 0.01


# ==================================================================================================
# results
# ==================================================================================================
@dataclass
class Check:
    """One compared quantity.

    ``mode`` says how the error is measured:

    * ``rel``: ``|model - reference| / |reference|``;
    * ``scaled``: ``|model - reference| / scale`` (for quantities whose reference may be ~0, e.g. a
      rest position measured against the dead band, or a balance residual against the energy turnover);
    * ``bound``: ``max(0, model / reference - 1)``, the model must not exceed the reference.
    """

    case: str
    quantity: str
    model: float
    reference: float
    tolerance: float
    mode: str = "rel"
    scale: float | None = None
    note: str = ""

    @property
    def rel_error(self) -> float:
        m, r = float(self.model), float(self.reference)
        if not (math.isfinite(m) and math.isfinite(r)):
            return math.inf
        if self.mode == "bound":
            return max(0.0, m / r - 1.0) if r != 0 else (0.0 if m <= 0 else math.inf)
        scale = abs(self.scale) if self.mode == "scaled" and self.scale else abs(r)
        if scale == 0:
            return 0.0 if m == r else math.inf
        return abs(m - r) / scale

    @property
    def passed(self) -> bool:
        return bool(self.rel_error <= self.tolerance)

    def as_dict(self) -> dict[str, Any]:
        def num(v: float) -> float | None:
            v = float(v)
            return v if math.isfinite(v) else None

        return {
            "case": self.case,
            "quantity": self.quantity,
            "model": num(self.model),
            "reference": num(self.reference),
            "rel_error": num(self.rel_error),
            "tolerance": self.tolerance,
            "passed": self.passed,
        }


@dataclass
class Curve:
    label: str
    x: np.ndarray
    y: np.ndarray
    style: str = "-"  # matplotlib format string


@dataclass
class Panel:
    title: str
    xlabel: str
    ylabel: str
    curves: list[Curve] = field(default_factory=list)
    hlines: list[tuple[float, str]] = field(default_factory=list)


@dataclass
class CaseResult:
    name: str
    checks: list[Check]
    panels: list[Panel]
    runtime_s: float = 0.0
    config: EngineModel | None = None
    error: str = ""

    @property
    def passed(self) -> bool:
        return not self.error and bool(self.checks) and all(c.passed for c in self.checks)


@dataclass(frozen=True)
class CaseSpec:
    name: str
    file: str
    physics: str
    reference: str
    tolerance: str
    run: Callable[[dict[str, Any], str], CaseResult]


# ==================================================================================================
# helpers: configuration, simulation, measurements on the model's results
# ==================================================================================================
def _area(diameter: float) -> float:
    return math.pi * diameter**2 / 4.0


def _build(raw: dict[str, Any], extra: dict[str, Any] | None = None):
    """Validated model and engine of a raw case dict, with extra overrides (excitations) applied."""
    from .model import build_engine

    data = copy.deepcopy(raw)
    for key, value in (extra or {}).items():
        apply_override(data, key, value)
    cfg = build_model(data, source=str(data.get("name", "")))
    return cfg, build_engine(cfg)


def _simulate(engine, cfg: EngineModel, min_t_end: float = 0.0):
    """Run the model to the case file's ``simulation.t_end``, or longer if the reference needs it
    (``min_t_end``, derived from the parameters, so that overrides keep the check inside the run)."""
    from .simulate import Simulator

    sim = cfg.simulation
    result = Simulator(engine).run(t_end=max(sim.t_end, min_t_end), output_step=sim.output_step)
    if result.status == "stopped":
        raise RuntimeError(f"simulation stopped early: {result.message}")
    return result


def _column_x(engine, column: str, x_scaled: np.ndarray) -> float:
    i = engine.state_index(f"{column}.x")
    return float(x_scaled[i] * engine.x_scale[i])


def _extrema(result, engine, branch: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and column displacements (m) of the model's 'top' or 'bottom' events of ``branch``."""
    ci, _ = engine.branch_slots[branch]
    column = engine.config.columns[ci].name
    evs = [e for e in result.events if e.kind == kind and e.label == branch]
    return np.array([e.time for e in evs]), np.array([_column_x(engine, column, e.x) for e in evs])


def _parabolic_peak(t: np.ndarray, y: np.ndarray, i: int) -> tuple[float, float]:
    """Vertex (t, y) of the parabola through samples i-1, i, i+1 (the sample itself at an end)."""
    if i <= 0 or i >= len(t) - 1:
        return float(t[i]), float(y[i])
    a, b, c = np.polyfit(t[i - 1:i + 2] - t[i], y[i - 1:i + 2], 2)
    if a >= 0:
        return float(t[i]), float(y[i])
    tv = -b / (2 * a)
    return float(t[i] + tv), float(c - b * b / (4 * a))


def _frequency(times: np.ndarray) -> float:
    if len(times) < 2:
        return math.nan
    return (len(times) - 1) / (times[-1] - times[0])


def _outputs_at(engine, x_scaled: np.ndarray, p: np.ndarray) -> dict[str, float]:
    y = np.asarray(engine.outputs(x_scaled, engine.default_modes(), p)).ravel()
    return {s.name: float(y[k]) for k, s in enumerate(engine.output_signals)}


def _rate(result, engine, name: str, final: bool = True) -> np.ndarray | float:
    k = [s.name for s in engine.rate_signals].index(name)
    return float(result.q_final[k]) if final else result.q[:, k]


def _initial_gas_state(cfg: EngineModel, chamber) -> tuple[float, float]:
    """(p0, T0) of a chamber as the engine file defines them (defaults: ambient p; T given, else the
    wall's if it exchanges heat, else ambient)."""
    p0 = chamber.initial.pressure if chamber.initial.pressure is not None else cfg.ambient.pressure
    if chamber.initial.temperature is not None:
        T0 = chamber.initial.temperature
    elif chamber.wall is not None and chamber.wall.conductance > 0:
        T0 = chamber.wall.temperature
    else:
        T0 = cfg.ambient.temperature
    return p0, T0


# ==================================================================================================
# independent reference 1: reduced mechanics of liquid columns on closed polytropic gas springs
# ==================================================================================================
@dataclass
class _Col:
    name: str
    branch1: str
    A1: float
    A2: float
    h1: float
    h2: float
    H1: float
    H2: float
    mass: float  # effective mass rho A1^2 sum L/A (kg)
    k_gravity: float  # rho g A1 (1 + A1/A2) (N/m)
    viscous: float  # N s/m
    turbulent: float  # N s^2/m^2
    dry: float  # N
    generator: float  # N s/m


def _column_props(cfg: EngineModel, column) -> _Col:
    """Mass, gravity stiffness and loss coefficients of a U column, referred to its first branch."""
    rho, mu = cfg.liquid.density, cfg.liquid.viscosity
    b1, b2 = column.branches
    A1, A2 = _area(b1.diameter), _area(b2.diameter)
    pieces = [(b1.rest_level, A1), (b2.rest_level, A2)] + [(s.length, _area(s.diameter)) for s in column.segments]
    mass = rho * A1**2 * sum(length / a for length, a in pieces)
    fr = column.friction
    viscous = fr.viscous_coefficient
    if fr.laminar_wall_friction:  # Hagen-Poiseuille in every liquid piece, power referred to branch 1
        viscous += 8.0 * math.pi * mu * sum(length * (A1 / a) ** 2 for length, a in pieces)
    k_pieces = [(s.minor_loss_k, _area(s.diameter)) for s in column.segments] + [(fr.minor_loss_k, A1)]
    turbulent = fr.turbulent_coefficient + 0.5 * rho * A1 * sum(k * (A1 / a) ** 2 for k, a in k_pieces)
    return _Col(column.name, b1.name, A1, A2, b1.rest_level, b2.rest_level, b1.cylinder_height,
                b2.cylinder_height, mass, rho * G_STANDARD * A1 * (1.0 + A1 / A2), viscous, turbulent,
                fr.dry_force, column.generator.damping)

def _require_only(case: str, col: _Col, allowed: set[str]) -> None:
    """The reference of a case models only some losses: refuse a configuration with others (an override
    that adds them) rather than report a misleading failure."""
    losses = {"dry friction": col.dry, "viscous friction": col.viscous, "turbulent friction": col.turbulent,
              "generator": col.generator}
    extra = [f"{name} ({value:g})" for name, value in losses.items() if value > 0 and name not in allowed]
    if extra:
        raise ValueError(f"{case}: the reference does not model {', '.join(extra)} of column {col.name!r}"
                         + (f"; it allows only {', '.join(sorted(allowed))}" if allowed else "; set it to zero"))


class _Mechanics:
    """Columns x_i (rise of branch 1 of column i) coupled by closed gas chambers with p V^n = const.

    Generalised force on column i (virtual work; V_c is linear in x):

        F_i = sum_c p_c dV_c/dx_i + p_amb dV_amb/dx_i - rho g A1 ((h1 + x_i) - (h2 + z2_i)),  z2 = -x A1/A2

    with dV/dx_i = -A1 for a chamber above branch 1 and +A1 above branch 2.  Linearised stiffness
    K = diag(rho g A1 (1 + A1/A2)) + sum_c n p_c / V_c (dV_c/dx)(dV_c/dx)^T, mass M = diag(m_eff).
    """

    def __init__(self, cfg: EngineModel, exponent: float | None = None) -> None:
        self.cfg = cfg
        self.cols = [_column_props(cfg, c) for c in cfg.columns]
        n = len(self.cols)
        self.n_cols = n
        self.x0 = np.array([c.initial.displacement for c in cfg.columns], dtype=float)
        self.v0 = np.array([c.initial.velocity for c in cfg.columns], dtype=float)
        slot = {b.name: (i, j) for i, c in enumerate(cfg.columns) for j, b in enumerate(c.branches)}
        rows, vref, p_init = [], [], []
        covered: set[str] = set()
        for ch in cfg.chambers:
            if not ch.branches:
                raise ValueError(f"chamber {ch.name!r} has a fixed volume: not a gas spring")
            if any(ch.name in (v.from_, v.to) for v in cfg.valves):
                raise ValueError(f"chamber {ch.name!r} has valves: not a closed gas spring")
            row, volume = np.zeros(n), ch.dead_volume
            for bname in ch.branches:
                i, j = slot[bname]
                br = cfg.columns[i].branches[j]
                volume += _area(br.diameter) * (br.cylinder_height - br.rest_level)
                row[i] += -self.cols[i].A1 if j == 0 else self.cols[i].A1
                covered.add(bname)
            rows.append(row)
            vref.append(volume)
            p_init.append(_initial_gas_state(cfg, ch)[0])
        self.D = np.array(rows).reshape(len(rows), n)
        self.Vref = np.array(vref)
        self.V_init = self.Vref + self.D @ self.x0  # volumes at the initial displacement
        self.p_init = np.array(p_init)
        self.D_amb = np.zeros(n)
        for bname, (i, j) in slot.items():
            if bname not in covered:
                self.D_amb[i] += -self.cols[i].A1 if j == 0 else self.cols[i].A1
        self.exponent = cfg.gas.gamma if exponent is None else exponent
        self.M = np.diag([c.mass for c in self.cols])

    # ---- statics -----------------------------------------------------------------------------------
    def volumes(self, x: np.ndarray) -> np.ndarray:
        return self.Vref + self.D @ np.atleast_1d(x)

    def pressures(self, x: np.ndarray) -> np.ndarray:
        return self.p_init * (self.V_init / self.volumes(x)) ** self.exponent

    def force(self, x: np.ndarray) -> np.ndarray:
        x = np.atleast_1d(np.asarray(x, dtype=float))
        f = self.D.T @ self.pressures(x) + self.D_amb * self.cfg.ambient.pressure
        rho = self.cfg.liquid.density
        for i, c in enumerate(self.cols):
            z2 = -x[i] * c.A1 / c.A2
            f[i] -= rho * G_STANDARD * c.A1 * ((c.h1 + x[i]) - (c.h2 + z2))
        return f

    def equilibrium(self) -> np.ndarray:
        """Static equilibrium F(x) = 0 by Newton's method with the analytic stiffness K = -dF/dx."""
        x = self.x0.copy()
        for _ in range(100):
            step = np.linalg.solve(self.stiffness(x), self.force(x))
            x = x + step
            if np.max(np.abs(step)) < 1e-15:
                return x
        raise RuntimeError("reference equilibrium not found (Newton did not converge)")

    def stiffness(self, x: np.ndarray) -> np.ndarray:
        K = np.diag([c.k_gravity for c in self.cols])
        w = self.exponent * self.pressures(x) / self.volumes(x)
        return K + self.D.T @ np.diag(w) @ self.D

    def normal_modes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(frequencies in Hz ascending, mode shapes as columns, equilibrium)."""
        x_eq = self.equilibrium()
        w2, phi = eigh(self.stiffness(x_eq), self.M)
        return np.sqrt(w2) / (2 * math.pi), phi, x_eq

    def potential(self, x: float, x_ref: float) -> float:
        """Potential energy (J) of a single column at x relative to x_ref: -int F dx."""
        value, _ = quad(lambda s: -self.force(np.array([s]))[0], x_ref, x, epsabs=1e-14, epsrel=1e-12)
        return value

    # ---- dynamics ------------------------------------------------------------------------------------
    def rhs(self, y: np.ndarray, direction: np.ndarray) -> np.ndarray:
        n = self.n_cols
        x, v = y[:n], y[n:]
        f = self.force(x)
        acc = np.empty(n)
        for i, c in enumerate(self.cols):
            loss = c.viscous * v[i] + c.turbulent * v[i] * abs(v[i]) + c.generator * v[i] + c.dry * direction[i]
            acc[i] = (f[i] - loss) / c.mass
        return np.concatenate([v, acc])

    def integrate(self, t_end: float, x0: np.ndarray | None = None, v0: np.ndarray | None = None,
                  n_eval: int = 2000):
        """Smooth dynamics (no dry friction) by DOP853; returns the solve_ivp solution with events at the
        maxima of x_0 (velocity of column 0 crossing zero downwards)."""
        x0 = self.x0 if x0 is None else x0
        v0 = self.v0 if v0 is None else v0
        zero = np.zeros(self.n_cols)

        def vel0(_t, y):
            return y[self.n_cols]

        vel0.direction = -1.0
        return solve_ivp(lambda _t, y: self.rhs(y, zero), (0.0, t_end), np.concatenate([x0, v0]),
                         method="DOP853", rtol=1e-12, atol=1e-14, events=vel0,
                         t_eval=np.linspace(0.0, t_end, n_eval))

    def stick_slip(self, t_end: float) -> dict[str, Any]:
        """Single column with dry friction: integrate half-swing by half-swing with a fixed direction of the
        friction force, stop when the spring force at a turning point is within the dry friction."""
        assert self.n_cols == 1
        col = self.cols[0]
        t, y = 0.0, np.concatenate([self.x0, self.v0])
        ts, xs, turning = [np.array([0.0])], [np.array([y[0]])], []
        stop_time, stop_x = math.nan, math.nan
        if y[1] != 0:
            direction = np.array([math.copysign(1.0, y[1])])
        else:  # released at rest: it slides along the spring force, or never moves
            spring = self.force(y[:1])[0]
            if abs(spring) <= col.dry:
                return {"t": np.array([0.0, t_end]), "x": np.array([y[0], y[0]]), "turning": [],
                        "stop_time": 0.0, "stop_x": y[0]}
            direction = np.array([math.copysign(1.0, spring)])

        def vel(_t, yy):
            return yy[1]

        vel.terminal = True
        while t < t_end:
            vel.direction = -direction[0]
            sol = solve_ivp(lambda _t, yy, d=direction: self.rhs(yy, d), (t, t_end), y, method="DOP853",
                            rtol=1e-12, atol=1e-14, events=vel, dense_output=True)
            grid = np.linspace(t, sol.t[-1], 200)
            ts.append(grid)
            xs.append(sol.sol(grid)[0])
            if sol.status != 1:
                break
            t, y = float(sol.t_events[0][0]), sol.y_events[0][0].copy()
            y[1] = 0.0
            turning.append((t, y[0]))
            spring = self.force(y[:1])[0]
            if abs(spring) <= col.dry:
                stop_time, stop_x = t, y[0]
                ts.append(np.array([t, t_end]))
                xs.append(np.array([y[0], y[0]]))
                break
            direction = np.array([math.copysign(1.0, spring)])
        return {"t": np.concatenate(ts), "x": np.concatenate(xs), "turning": turning,
                "stop_time": stop_time, "stop_x": stop_x}


# ==================================================================================================
# independent reference 2: gas spaces with orifices (sharp Saint-Venant-Wantzel law)
# ==================================================================================================
def _svw_mass_flow(cd_area: float, p_up: float, T_up: float, p_down: float, gamma: float, r: float) -> float:
    """Saint-Venant-Wantzel mass flow (kg/s) from (p_up, T_up) to p_down <= p_up, choked below the critical
    pressure ratio (the seed paper's equation, written directly)."""
    if p_up <= p_down:
        return 0.0
    critical = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    R = max(p_down / p_up, critical)
    bracket = 2.0 * gamma / ((gamma - 1.0) * r * T_up) * (R ** (2.0 / gamma) - R ** ((gamma + 1.0) / gamma))
    return cd_area * p_up * math.sqrt(max(bracket, 0.0))


def _choked_flow_factor(gamma: float) -> float:
    """psi* = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))): choked m_dot = Cd A p psi* / sqrt(r T)."""
    return math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))


@dataclass
class _Tank:
    """A fixed-volume tank discharging through one orifice to the ambient, from the case's parameters."""

    V: float
    p0: float
    T0: float
    G: float
    Tw: float
    cd_area: float
    p_amb: float
    T_amb: float
    gamma: float
    r: float

    @classmethod
    def from_config(cls, cfg: EngineModel) -> _Tank:
        tanks = [c for c in cfg.chambers if not c.branches]
        if len(tanks) != 1:
            raise ValueError("the tank reference needs exactly one fixed-volume chamber")
        tank = tanks[0]
        p0, T0 = _initial_gas_state(cfg, tank)
        valves = [v for v in cfg.valves if tank.name in (v.from_, v.to)]
        if len(valves) > 1 or any("ambient" not in (v.from_, v.to) for v in valves):
            raise ValueError("the tank reference allows at most one orifice, to the ambient")
        cd_area = valves[0].discharge_coefficient * _area(valves[0].diameter) if valves else 0.0
        G = tank.wall.conductance if tank.wall else 0.0
        Tw = tank.wall.temperature if tank.wall else T0
        return cls(tank.volume, p0, T0, G, Tw, cd_area, cfg.ambient.pressure, cfg.ambient.temperature,
                   cfg.gas.gamma, cfg.gas.gas_constant)

    @property
    def cv(self) -> float:
        return self.r / (self.gamma - 1.0)

    @property
    def m0(self) -> float:
        return self.p0 * self.V / (self.r * self.T0)

    @property
    def critical_ratio(self) -> float:
        return (2.0 / (self.gamma + 1.0)) ** (self.gamma / (self.gamma - 1.0))

    def K(self, T: float) -> float:
        """Choked blowdown rate (1/s): Cd A sqrt(gamma r T) (2/(gamma+1))^((gamma+1)/(2(gamma-1))) / V."""
        return self.cd_area * _choked_flow_factor(self.gamma) * math.sqrt(self.r * T) / self.V

    def rhs(self, _t: float, y: np.ndarray) -> list[float]:
        """State (mass, internal energy U = m cv T): dm/dt = inflow, dU/dt = h_in m_in - h_out m_out + Q."""
        m, U = y
        T = U / (m * self.cv)
        p = m * self.r * T / self.V
        cp = self.gamma * self.cv
        if p >= self.p_amb:
            out = _svw_mass_flow(self.cd_area, p, T, self.p_amb, self.gamma, self.r)
            dm, dU = -out, -cp * T * out
        else:
            inflow = _svw_mass_flow(self.cd_area, self.p_amb, self.T_amb, p, self.gamma, self.r)
            dm, dU = inflow, cp * self.T_amb * inflow
        return [dm, dU + self.G * (self.Tw - T)]

    def integrate(self, t_end: float, stop_gauge: float | None = None):
        """Integrate by Radau.  With ``stop_gauge`` (Pa) the integration ends when the falling gauge pressure
        reaches it: the sharp law has an infinite slope at p = p_amb, where the reference is not needed."""
        y0 = [self.m0, self.m0 * self.cv * self.T0]
        events = None
        if stop_gauge is not None:
            def near_ambient(_t, y):
                return y[0] * self.r * (y[1] / (y[0] * self.cv)) / self.V - self.p_amb - stop_gauge

            near_ambient.terminal = True
            near_ambient.direction = -1.0
            events = near_ambient
        sol = solve_ivp(self.rhs, (0.0, t_end), y0, method="Radau", rtol=1e-11,
                        atol=[1e-12 * self.m0, 1e-12 * y0[1]], dense_output=True, events=events)
        if not sol.success:
            raise RuntimeError(f"reference tank integration failed: {sol.message}")
        return sol

    def state(self, sol, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m, T, p) of the reference at times t; NaN after the end of the reference integration."""
        t = np.asarray(t, dtype=float)
        m, U = sol.sol(np.minimum(t, sol.t[-1]))
        beyond = t > sol.t[-1] + 1e-12
        m, U = np.where(beyond, np.nan, m), np.where(beyond, np.nan, U)
        T = U / (m * self.cv)
        return m, T, m * self.r * T / self.V


# ==================================================================================================
# the cases
# ==================================================================================================
def _sample(result, engine, name: str) -> np.ndarray:
    return result.output_array()[:, engine.output_index(name)]


def _case_tus1(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    if len(cfg.columns) != 1 or cfg.chambers:
        raise ValueError(f"{case}: one column with both heads open (no chambers) expected")
    col = _column_props(cfg, cfg.columns[0])
    _require_only(case, col, set())
    column = cfg.columns[0]
    pieces = [(b.rest_level, _area(b.diameter)) for b in column.branches]
    pieces += [(s.length, _area(s.diameter)) for s in column.segments]
    # closed form: f = sqrt(g (1/A1 + 1/A2) / sum L_i/A_i) / (2 pi)
    f_ref = math.sqrt(G_STANDARD * (1 / col.A1 + 1 / col.A2) / sum(length / a for length, a in pieces)) / (2 * math.pi)
    result = _simulate(engine, cfg, 5.0 / f_ref)
    t_top, _ = _extrema(result, engine, col.branch1, "top")
    f_model = _frequency(t_top)
    checks = [Check(case, "frequency f (Hz)", f_model, f_ref, 2e-3)]
    diameters = {round(d, 12) for d in [b.diameter for b in column.branches] + [s.diameter for s in column.segments]}
    if len(diameters) == 1:  # uniform U: the textbook form sqrt(2 g / L) / (2 pi)
        L = sum(length for length, _ in pieces)
        checks.append(Check(case, "frequency f, uniform: sqrt(2g/L)/2pi (Hz)", f_model,
                            math.sqrt(2 * G_STANDARD / L) / (2 * math.pi), 2e-3))
    w = 2 * math.pi * f_ref
    x_eq = (col.h2 - col.h1) / (1 + col.A1 / col.A2)  # equal free-surface heights
    x0, v0 = column.initial.displacement - x_eq, column.initial.velocity
    t = result.t
    panel = Panel(f"{case}: open heads, free oscillation", "t (s)", f"x of {col.branch1} (mm)", [
        Curve("model", t, 1e3 * _sample(result, engine, f"{column.name}.x")),
        Curve(f"reference, f = {f_ref:.4f} Hz", t, 1e3 * (x_eq + x0 * np.cos(w * t) + v0 / w * np.sin(w * t)), "--"),
    ])
    return CaseResult(case, checks, [panel], config=cfg)


def womersley_decrement(length: float, radius: float, nu: float) -> tuple[float, float]:
    """Logarithmic decrement and frequency (Hz) of the free oscillation of a uniform open U-tube of liquid
    length ``length`` and radius ``radius`` in exact laminar flow (kinematic viscosity ``nu``): the dominant
    root lambda of  lambda^2 L + 2 g (1 - 2 I1(q R) / (q R I0(q R))) = 0,  q = sqrt(lambda / nu)  (the mean
    velocity of oscillatory pipe flow, Womersley 1955, with the restoring head 2 g x / L), by Newton on its
    real and imaginary parts from the inviscid root i sqrt(2 g / L).  Written with scipy's Bessel functions,
    independently of ``flpee_opt.physics``."""
    from scipy.optimize import fsolve
    from scipy.special import ive  # exponentially scaled: the ratio I1/I0 without overflow at large q R

    def residual(z: np.ndarray) -> list[float]:
        lam = complex(z[0], z[1])
        qr = np.sqrt(lam / nu) * radius
        value = lam**2 * length + 2 * G_STANDARD * (1 - 2 * ive(1, qr) / (qr * ive(0, qr)))
        return [value.real, value.imag]

    w0 = math.sqrt(2 * G_STANDARD / length)
    re, im = fsolve(residual, [-1e-3 * w0, w0], xtol=1e-12)
    return -2 * math.pi * re / im, im / (2 * math.pi)


def _case_tus1c(raw: dict[str, Any], case: str) -> CaseResult:
    """Open uniform U-tube with the oscillatory wall law at two diameters and two bend lengths."""
    checks, curves = [], []
    column_name = raw["columns"][0]["name"]
    for diameter, bend in ((0.03, 0.2), (0.03, 0.8), (0.05, 0.2), (0.05, 0.8)):
        variant = copy.deepcopy(raw)
        column = variant["columns"][0]
        for branch in column["branches"]:
            branch["diameter"] = diameter
        column["segments"][0].update(diameter=diameter, length=bend)
        length = sum(to_si(b["rest_level"], "length") for b in column["branches"]) + bend
        f0 = math.sqrt(2 * G_STANDARD / length) / (2 * math.pi)
        column["friction"]["frequency"] = f0  # the law's frequency: the column's own (natural) frequency
        cfg, engine = _build(variant)
        col = _column_props(cfg, cfg.columns[0])
        delta_ref, f_ref = womersley_decrement(length, diameter / 2, cfg.liquid.viscosity / cfg.liquid.density)
        result = _simulate(engine, cfg, 6.0 / f0)
        _, x_tops = _extrema(result, engine, col.branch1, "top")
        delta = float(np.mean(np.log(x_tops[:-1] / x_tops[1:]))) if len(x_tops) >= 2 else math.nan
        label = f"D {diameter * 1e3:.0f} mm, L {length:.2f} m"
        checks.append(Check(case, f"decrement, {label}, vs exact Womersley root", delta, delta_ref, 2e-2))
        t_tops, _ = _extrema(result, engine, col.branch1, "top")
        checks.append(Check(case, f"frequency (Hz), {label}, vs exact root", _frequency(t_tops), f_ref, 2e-3))
        curves.append(Curve(label, result.t, 1e3 * _sample(result, engine, f"{column_name}.x")))
    panel = Panel(f"{case}: open U-tube, laminar oscillatory wall friction", "t (s)", "x (mm)", curves)
    return CaseResult(case, checks, [panel], config=None)


def _case_tus2(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    mech = _Mechanics(cfg)
    col = mech.cols[0]
    _require_only(case, col, set())
    column = cfg.columns[0]
    x_eq = mech.equilibrium()
    # closed form, small amplitude: k = rho g A1 (1 + A1/A2) + gamma A1^2 (p1/V1 + p2/V2)
    k = mech.stiffness(x_eq)[0, 0]
    f_small_ref = math.sqrt(k / col.mass) / (2 * math.pi)
    small = _simulate(engine, cfg, 5.0 / f_small_ref)
    f_small = _frequency(_extrema(small, engine, col.branch1, "top")[0])

    # large amplitude: turning point at a fraction of the head clearance, launched from the initial position
    x_top = x_eq[0] + LARGE_AMPLITUDE_FRACTION * (col.H1 - col.h1)
    energy = mech.potential(x_top, mech.x0[0])
    if energy <= 0:
        raise ValueError("large-amplitude run: the initial position is above the requested turning point")
    v0_large = math.sqrt(2 * energy / col.mass)
    cfg_l, engine_l = _build(raw, {f"columns.{column.name}.initial.velocity": v0_large})
    large = _simulate(engine_l, cfg_l, 5.0 / f_small_ref)
    t_top_l, x_top_l = _extrema(large, engine_l, col.branch1, "top")
    f_large = _frequency(t_top_l)
    ref = mech.integrate(large.t_final, v0=np.array([v0_large]))
    f_large_ref = _frequency(ref.t_events[0])
    # peak pressure above branch 1 at the top of the large swing: adiabatic p0 (V0 / V(x_top))^gamma
    head1 = next(c.name for c in cfg.chambers if col.branch1 in c.branches)
    first_top = next((e for e in large.events if e.kind == "top" and e.label == col.branch1), None)
    p_top_model = _outputs_at(engine_l, first_top.x, large.p)[f"{head1}.p"] if first_top else math.nan
    ref_top = ref.y_events[0][0][0] if len(ref.t_events[0]) else math.nan
    p_top_ref = float(mech.pressures(np.array([ref_top]))[[c.name for c in cfg.chambers].index(head1)])
    checks = [
        Check(case, "f, small amplitude (Hz) vs closed form", f_small, f_small_ref, 5e-3),
        Check(case, f"f, large amplitude {1e3 * (x_top - x_eq[0]):.0f} mm (Hz) vs scipy ODE", f_large, f_large_ref, 5e-3),
        Check(case, "top of the large swing x_top (m) vs scipy ODE", float(np.mean(x_top_l)), ref_top, 5e-3),
        Check(case, f"p in {head1} at the top (Pa) vs adiabatic", p_top_model, p_top_ref, 5e-3),
    ]
    panels = [
        Panel(f"{case}: small amplitude (f_ref = {f_small_ref:.4f} Hz)", "t (s)", "x (mm)", [
            Curve("model", small.t, 1e3 * _sample(small, engine, f"{column.name}.x")),
            Curve("linear reference", small.t, 1e3 * (x_eq[0] + mech.v0[0] / (2 * math.pi * f_small_ref)
                                                      * np.sin(2 * math.pi * f_small_ref * small.t)), "--")]),
        Panel(f"{case}: large amplitude", "t (s)", "x (mm)", [
            Curve("model", large.t, 1e3 * _sample(large, engine_l, f"{column.name}.x")),
            Curve("scipy nonlinear ODE", ref.t, 1e3 * ref.y[0], "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus3(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    mech = _Mechanics(cfg)
    col = mech.cols[0]
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    F = col.dry
    ref = mech.stick_slip(max(cfg.simulation.t_end, 1e3 * math.sqrt(col.mass / k)))
    result = _simulate(engine, cfg, 1.2 * ref["stop_time"] if math.isfinite(ref["stop_time"]) else 0.0)
    _, x_tops = _extrema(result, engine, col.branch1, "top")
    sticks = [e for e in result.events if e.kind == "stick"]
    t_stop = sticks[0].time if sticks else math.nan
    x_stop = _column_x(engine, column.name, sticks[0].x) if sticks else math.nan
    decrement = float(np.mean(-np.diff(x_tops))) if len(x_tops) >= 2 else math.nan
    period = 2 * math.pi * math.sqrt(col.mass / k)
    checks = []
    pure_dry = col.viscous == 0 and col.turbulent == 0 and col.generator == 0
    if pure_dry and len(ref["turning"]) >= 4:  # 4F/k holds for dry friction alone, with at least two tops
        checks.append(Check(case, "amplitude decrement per cycle (m) vs 4F/k", decrement, 4 * F / k, 5e-3))
    checks += [
        Check(case, "stop time (s) vs scipy stick-slip", t_stop, ref["stop_time"], 5e-3, mode="scaled",
              scale=ref["stop_time"] if ref["stop_time"] > 0 else period),
        Check(case, "rest position (m) vs scipy stick-slip; error / (F/k)", x_stop, ref["stop_x"], 5e-3,
              mode="scaled", scale=F / k),
        Check(case, "|x_rest - x_eq| (m) vs dead band F/k, upper bound", abs(x_stop - x_eq), F / k, 0.0,
              mode="bound"),
    ]
    panel = Panel(f"{case}: dry friction F = {F:g} N", "t (s)", "x (mm)", [
        Curve("model", result.t, 1e3 * _sample(result, engine, f"{column.name}.x")),
        Curve("scipy stick-slip reference", ref["t"], 1e3 * ref["x"], "--")],
        hlines=[(1e3 * (x_eq + F / k), "dead band"), (1e3 * (x_eq - F / k), "")])
    return CaseResult(case, checks, [panel], config=cfg)


def _case_tus4(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    mech = _Mechanics(cfg)
    col = mech.cols[0]
    _require_only(case, col, {"viscous friction", "generator"})
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    c = col.viscous + col.generator
    zeta = c / (2 * math.sqrt(k * col.mass))
    delta_ref = 2 * math.pi * zeta / math.sqrt(1 - zeta**2)
    wn = math.sqrt(k / col.mass)
    fd_ref = wn * math.sqrt(1 - zeta**2) / (2 * math.pi)
    result = _simulate(engine, cfg, 5.0 / fd_ref)
    t_tops, x_tops = _extrema(result, engine, col.branch1, "top")
    amp = x_tops - x_eq
    delta = float(np.mean(np.log(amp[:-1] / amp[1:]))) if len(amp) >= 2 else math.nan
    checks = [
        Check(case, "logarithmic decrement vs 2 pi zeta / sqrt(1 - zeta^2)", delta, delta_ref, 5e-3),
        Check(case, "damped frequency (Hz) vs f_n sqrt(1 - zeta^2)", _frequency(t_tops), fd_ref, 5e-3),
    ]
    wd = 2 * math.pi * fd_ref
    x0, v0 = mech.x0[0] - x_eq, mech.v0[0]
    t = result.t
    x_ref = x_eq + np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + (v0 + zeta * wn * x0) / wd * np.sin(wd * t))
    panel = Panel(f"{case}: viscous friction (zeta = {zeta:.4f})", "t (s)", "x (mm)", [
        Curve("model", t, 1e3 * _sample(result, engine, f"{column.name}.x")),
        Curve("closed form", t, 1e3 * x_ref, "--")])
    return CaseResult(case, checks, [panel], config=cfg)


def _case_tus5(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    mech = _Mechanics(cfg)
    col = mech.cols[0]
    _require_only(case, col, {"turbulent friction"})
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    w = math.sqrt(k / col.mass)
    c = col.turbulent
    result = _simulate(engine, cfg, 2 * math.pi * 6 / w)
    # cycle by cycle between successive tops of branch 1 (Poincare sections carry the cumulative integrals)
    kq = [s.name for s in engine.rate_signals].index("friction_work")
    ix = engine.state_index(f"{column.name}.x")
    secs = [(t, xs[ix] * engine.x_scale[ix] - x_eq, q[kq]) for t, xs, q in result.sections]
    if len(secs) < 3:
        raise RuntimeError("TUS5: fewer than 3 cycles simulated")
    amp = np.array([s[1] for s in secs])
    work = np.diff([s[2] for s in secs])
    x_mid = 0.5 * (amp[:-1] + amp[1:])
    e_ref = 8.0 / 3.0 * c * w**2 * x_mid**3
    inv = 1.0 / amp
    slope = float(np.polyfit(np.arange(len(inv)), inv, 1)[0])
    checks = [
        Check(case, "energy dissipated per cycle (J), mean vs (8/3) c w^2 X^3", float(np.mean(work)),
              float(np.mean(e_ref)), 5e-3),
        Check(case, "hyperbolic decay d(1/X)/cycle (1/m) vs 8c/(3m)", slope, 8 * c / (3 * col.mass), 5e-3),
    ]
    n = np.arange(len(amp))
    x_start = math.hypot(mech.x0[0] - x_eq, mech.v0[0] / w)  # harmonic amplitude at the start
    envelope = 1.0 / (1.0 / x_start + 4 * c * w * result.t / (3 * math.pi * col.mass))
    panels = [
        Panel(f"{case}: turbulent friction c = {c:g} N s^2/m^2", "t (s)", "x (mm)", [
            Curve("model", result.t, 1e3 * _sample(result, engine, f"{column.name}.x")),
            Curve("envelope 1/X = 1/X0 + 4 c w t / (3 pi m)", result.t, 1e3 * (x_eq + envelope), "--")]),
        Panel(f"{case}: amplitude decay", "cycle", "1/X (1/m)", [
            Curve("model tops", n, inv, "o"),
            Curve("reference slope 8c/(3m)", n, inv[0] + 8 * c / (3 * col.mass) * n, "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus11a(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    tank = _Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    tau = tank.m0 * tank.cv / tank.G  # time constant m cv / G

    def T_ref(t):
        return tank.Tw + (tank.T0 - tank.Tw) * np.exp(-np.asarray(t) / tau)

    def p_ref(t):
        return tank.m0 * tank.r * T_ref(t) / tank.V

    result = _simulate(engine, cfg, 2.2 * tau)
    t = result.t
    T_model, p_model = _sample(result, engine, f"{name}.T"), _sample(result, engine, f"{name}.p")
    # time constant of the model: the time at which T has covered 1 - 1/e of its rise
    rise = (T_model - tank.T0) / (tank.Tw - tank.T0)
    k = int(np.argmax(rise >= 1 - math.exp(-1)))
    tau_model = float(np.interp(1 - math.exp(-1), rise[k - 1:k + 1], t[k - 1:k + 1])) if k > 0 else math.nan
    t1 = 0.5 * result.t_final  # a fixed time of the run
    checks = [
        Check(case, "time constant: T reaches 63.2 % of its rise (s) vs m cv / G", tau_model, tau, 1e-3),
        Check(case, f"T - T0 at t = {t1:.3g} s (K) vs exponential", float(np.interp(t1, t, T_model)) - tank.T0,
              float(T_ref(t1)) - tank.T0, 1e-3),
        Check(case, f"p at t = {t1:.3g} s (Pa) vs m r T / V", float(np.interp(t1, t, p_model)), float(p_ref(t1)),
              1e-3),
    ]
    panels = [
        Panel(f"{case}: tank temperature (tau = {tau:.3g} s)", "t (s)", "T (K)", [
            Curve("model", t, T_model), Curve("closed form", t, T_ref(t), "--")]),
        Panel(f"{case}: tank pressure", "t (s)", "p (kPa)", [
            Curve("model", t, 1e-3 * p_model), Curve("closed form", t, 1e-3 * p_ref(t), "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus11b(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    tank = _Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    tau = tank.m0 * tank.cv / tank.G if tank.G > 0 else cfg.simulation.t_end
    probe = tank.integrate(max(cfg.simulation.t_end, 5 * tau))
    grid = np.linspace(0.0, probe.t[-1], 5001)
    t_peak_probe = float(grid[int(np.argmax(tank.state(probe, grid)[2]))])
    result = _simulate(engine, cfg, 2.0 * t_peak_probe)
    ref = tank.integrate(result.t_final)
    t = result.t
    p_model, m_model = _sample(result, engine, f"{name}.p"), _sample(result, engine, f"{name}.m")
    m_ref, T_ref, p_ref = tank.state(ref, t)
    # peak of the model: parabola through the largest sample and its neighbours; of the reference: maximum
    # of its dense output
    i_pk = int(np.argmax(p_model))
    t_pk, p_pk = _parabolic_peak(t, p_model, i_pk)
    fine = np.linspace(0.0, result.t_final, 20001)
    j_pk = int(np.argmax(tank.state(ref, fine)[2]))
    opt = minimize_scalar(lambda tt: -float(tank.state(ref, tt)[2]), bounds=(fine[max(j_pk - 1, 0)],
                          fine[min(j_pk + 1, len(fine) - 1)]), method="bounded", options={"xatol": 1e-10})
    t_pk_ref, p_pk_ref = float(opt.x), -float(opt.fun)
    valve = next(v for v in cfg.valves)
    m_dot_model = _sample(result, engine, f"{valve.name}.m_dot")
    m_dot_ref = np.array([_svw_mass_flow(tank.cd_area, pp, TT, tank.p_amb, tank.gamma, tank.r)
                          for pp, TT in zip(p_ref, T_ref)])
    checks = [
        Check(case, "peak gauge pressure (Pa) vs scipy tank ODE", p_pk - tank.p_amb, p_pk_ref - tank.p_amb, 5e-3),
        Check(case, "time of the peak (s) vs scipy tank ODE", t_pk, t_pk_ref, 5e-3),
        Check(case, f"mass discharged by t = {result.t_final:.3g} s (kg) vs scipy tank ODE",
              tank.m0 - float(m_model[-1]), tank.m0 - float(m_ref[-1]), 5e-3),
        Check(case, "discharge flow at the peak (kg/s) vs scipy tank ODE", float(m_dot_model[i_pk]),
              float(m_dot_ref[i_pk]), 5e-3),
    ]
    panels = [
        Panel(f"{case}: heated tank with discharge", "t (s)", "p - p_amb (kPa)", [
            Curve("model", t, 1e-3 * (p_model - tank.p_amb)), Curve("scipy tank ODE", t, 1e-3 * (p_ref - tank.p_amb), "--")]),
        Panel(f"{case}: discharge flow", "t (s)", "m_dot (g/s)", [
            Curve("model", t, 1e3 * m_dot_model), Curve("scipy tank ODE", t, 1e3 * m_dot_ref, "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus12(raw: dict[str, Any], case: str) -> CaseResult:
    """Blowdown: adiabatic (no wall) or isothermal (strong wall) -- chosen by the case file's wall."""
    cfg, engine = _build(raw)
    tank = _Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    isothermal = tank.G > 0
    g = tank.gamma
    # end of the choked phase: p = p_amb / R_c
    ratio_c = tank.p_amb / tank.critical_ratio / tank.p0
    if ratio_c >= 1:
        raise ValueError(f"{case}: the initial pressure is too low for a choked phase")
    if isothermal:
        K = tank.K(tank.Tw)
        t_c = -math.log(ratio_c) / K

        def p_closed(t):
            return tank.p0 * np.exp(-K * np.asarray(t))

        def T_closed(t):
            return np.full_like(np.asarray(t, dtype=float), tank.Tw)
    else:
        K = tank.K(tank.T0)
        t_c = (ratio_c ** (-(g - 1) / (2 * g)) - 1) / ((g - 1) / 2 * K)

        def p_closed(t):
            return tank.p0 * (1 + (g - 1) / 2 * K * np.asarray(t)) ** (-2 * g / (g - 1))

        def T_closed(t):
            return tank.T0 * (1 + (g - 1) / 2 * K * np.asarray(t)) ** (-2.0)

    # the subsonic phase: the time at which the gauge pressure falls to 5 % of its value at the end of choking
    gauge_c = tank.p0 * ratio_c - tank.p_amb
    target = tank.p_amb + 0.05 * gauge_c
    ref = tank.integrate(cfg.simulation.t_end + 100 * t_c, stop_gauge=0.01 * gauge_c)
    t_ref5 = brentq(lambda tt: float(tank.state(ref, tt)[2]) - target, t_c, float(ref.t[-1]), xtol=1e-12)
    result = _simulate(engine, cfg, 1.1 * t_ref5)
    t = result.t
    p_model, T_model = _sample(result, engine, f"{name}.p"), _sample(result, engine, f"{name}.T")
    _, T_ref, p_ref = tank.state(ref, t)
    t_half = 0.5 * t_c
    k = int(np.argmax(p_model <= target))  # first sample below the target (the run goes past it)
    t_mod5 = float(np.interp(target, [p_model[k], p_model[k - 1]], [t[k], t[k - 1]])) if k > 0 else math.nan
    checks = [
        Check(case, f"p at t_c/2 = {t_half:.3g} s (Pa) vs closed form", float(np.interp(t_half, t, p_model)),
              float(p_closed(t_half)), 5e-3),
        Check(case, f"p at end of choking t_c = {t_c:.3g} s (Pa) vs closed form",
              float(np.interp(t_c, t, p_model)), float(p_closed(t_c)), 5e-3),
        Check(case, "T at t_c (K) vs closed form", float(np.interp(t_c, t, T_model)), float(T_closed(t_c)), 5e-3),
        Check(case, "subsonic: time to 5 % of the choked-end gauge (s) vs scipy tank ODE", t_mod5, t_ref5, 5e-3),
    ]
    tc_mask = t <= t_c
    panels = [
        Panel(f"{case}: {'isothermal' if isothermal else 'adiabatic'} blowdown", "t (s)", "p (bar)", [
            Curve("model", t, 1e-5 * p_model),
            Curve("closed form (choked)", t[tc_mask], 1e-5 * p_closed(t[tc_mask]), "--"),
            Curve("scipy tank ODE", t, 1e-5 * p_ref, ":")], hlines=[(1e-5 * tank.p_amb, "ambient")]),
        Panel(f"{case}: tank temperature", "t (s)", "T (K)", [
            Curve("model", t, T_model), Curve("closed form (choked)", t[tc_mask], T_closed(t[tc_mask]), "--"),
            Curve("scipy tank ODE", t, T_ref, ":")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus13(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    tank = _Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    if tank.G <= 0:
        raise ValueError(f"{case}: the tank needs a wall exchange")
    K = tank.K(tank.Tw)
    t_c = -math.log(tank.p_amb / tank.critical_ratio / tank.p0) / K
    result = _simulate(engine, cfg, 1.05 * t_c)
    t_chk = t_c
    t = result.t
    p_model, m_model = _sample(result, engine, f"{name}.p"), _sample(result, engine, f"{name}.m")
    heat = _rate(result, engine, "heat_input", final=False)
    p1 = float(np.interp(t_chk, t, p_model))
    m1 = float(np.interp(t_chk, t, m_model))
    m0 = float(m_model[0])
    n_poly = math.log(tank.p0 / p1) / math.log(m0 / m1)
    p_iso = tank.p0 * math.exp(-K * t_chk)
    checks = [
        Check(case, "polytropic exponent ln(p0/p)/ln(m0/m) vs isothermal: 1", n_poly, 1.0, 5e-3),
        Check(case, f"p/m at t = {t_chk:.3g} s (Pa/kg) vs r T_wall / V", p1 / m1, tank.r * tank.Tw / tank.V, 5e-3),
        Check(case, f"wall heat Q by t = {t_chk:.3g} s (J) vs V (p0 - p0 exp(-K t))",
              float(np.interp(t_chk, t, heat)), tank.V * (tank.p0 - p_iso), 5e-3),
    ]
    mask = t <= t_chk
    panels = [
        Panel(f"{case}: isothermal expansion of the tank", "t (s)", "heat from the wall (J)", [
            Curve("model", t[mask], heat[mask]),
            Curve("V (p0 - p(t)), p closed form", t[mask], tank.V * tank.p0 * (1 - np.exp(-K * t[mask])), "--")]),
        Panel(f"{case}: state path", "m/m0", "p/p0", [
            Curve("model", m_model / m0, p_model / tank.p0),
            Curve("isothermal p ~ m", m_model / m0, m_model / m0, "--"),
            Curve("adiabatic p ~ m^gamma", m_model / m0, (m_model / m0) ** tank.gamma, ":")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


def _energy_terms(result, engine) -> tuple[float, dict[str, float]]:
    """(E(t_end) - E(0), bookkeeping integrals) with E the engine's stored energy."""
    x0 = np.asarray(engine.initial_state(result.p)).ravel()
    e0 = float(engine.energy(x0, result.p))
    e1 = float(engine.energy(result.x_final, result.p))
    names = ["heat_input", "ambient_head_work", "enthalpy_in_ambient", "friction_work", "generator_work"]
    return e1 - e0, {n: _rate(result, engine, n) for n in names}


def _case_tus12c(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    if len(cfg.columns) != 1:
        raise ValueError(f"{case}: one column expected")
    column = cfg.columns[0]
    col = _column_props(cfg, column)
    _require_only(case, col, {"viscous friction", "turbulent friction", "generator"})  # no dead band
    heads = [c for c in cfg.chambers if c.branches]
    tanks = [c for c in cfg.chambers if not c.branches]
    if len(heads) != 1 or len(tanks) != 1 or len(cfg.valves) != 1 or len(heads[0].branches) != 1 \
            or {cfg.valves[0].from_, cfg.valves[0].to} != {heads[0].name, tanks[0].name}:
        raise ValueError(f"{case}: expected one tank, one head over one branch, one valve between them")
    head, tank, valve = heads[0], tanks[0], cfg.valves[0]
    j = [b.name for b in column.branches].index(head.branches[0])
    br = column.branches[j]
    sgn = -1.0 if j == 0 else 1.0  # dV_head/dx
    p_amb = cfg.ambient.pressure
    g, r, rho = cfg.gas.gamma, cfg.gas.gas_constant, cfg.liquid.density
    cv, cp = r / (g - 1), g * r / (g - 1)
    cd_area = valve.discharge_coefficient * _area(valve.diameter)
    V_t = tank.volume

    def V_h(x):
        return head.dead_volume + _area(br.diameter) * (br.cylinder_height - br.rest_level) + sgn * col.A1 * x

    ph0, Th0 = _initial_gas_state(cfg, head)
    pt0, Tt0 = _initial_gas_state(cfg, tank)
    x0, v0 = column.initial.displacement, column.initial.velocity
    mh0, mt0 = ph0 * V_h(x0) / (r * Th0), pt0 * V_t / (r * Tt0)

    def wall(ch, T):
        return ch.wall.conductance * (ch.wall.temperature - T) if ch.wall else 0.0

    def rhs(_t, y):
        x, v, mt, Ut, mh, Uh = y
        Tt, Th = Ut / (mt * cv), Uh / (mh * cv)
        pt, ph = mt * r * Tt / V_t, mh * r * Th / V_h(x)
        if pt >= ph:  # tank -> head
            md = _svw_mass_flow(cd_area, pt, Tt, ph, g, r)
            H = cp * Tt * md
        else:
            md = -_svw_mass_flow(cd_area, ph, Th, pt, g, r)
            H = cp * Th * md
        dVh = sgn * col.A1 * v
        p1, p2 = (ph, p_amb) if j == 0 else (p_amb, ph)
        force = col.A1 * (p2 - p1) - rho * G_STANDARD * col.A1 * ((col.h1 + x) - (col.h2 - x * col.A1 / col.A2))
        acc = (force - col.viscous * v - col.turbulent * v * abs(v) - col.generator * v) / col.mass
        return [v, acc, -md, -H + wall(tank, Tt), md, H - ph * dVh + wall(head, Th)]

    # settle to the closed-form equilibrium: the viscous envelope decays as exp(-c t / (2 m)) whatever the
    # stiffness (the orifice adds damping): run for a 1e-4 decay at least
    c_lin = col.viscous + col.generator
    result = _simulate(engine, cfg, 2 * col.mass * math.log(1e4) / c_lin if c_lin > 0 else 0.0)
    # reference over the first swings: one period of the softest spring (gravity + isothermal head and tank
    # together), an upper bound of the time to the first turning point
    k_soft = col.k_gravity + p_amb * col.A1**2 / (V_t + V_h(x0))
    t_ref_end = min(result.t_final, 2 * math.pi * math.sqrt(col.mass / k_soft))
    y0 = [x0, v0, mt0, mt0 * cv * Tt0, mh0, mh0 * cv * Th0]
    ref = solve_ivp(rhs, (0.0, t_ref_end), y0, method="Radau", rtol=1e-10,
                    atol=[1e-12, 1e-12, 1e-14 * mt0, 1e-10, 1e-14 * mh0, 1e-10], dense_output=True, max_step=2e-3)
    if not ref.success:
        raise RuntimeError(f"{case}: reference integration failed: {ref.message}")
    fine = np.linspace(0.0, t_ref_end, 100001)
    x_fine, v_fine = ref.sol(fine)[:2]
    flips = np.where(np.sign(v_fine[1:]) * np.sign(v_fine[:-1]) < 0)[0]  # true reversals, not the start at rest
    if flips.size:
        i1 = int(flips[0])
        t_first_ref = float(brentq(lambda tt: ref.sol(tt)[1], fine[i1], fine[i1 + 1], xtol=1e-13))
        x_first_ref = float(ref.sol(t_first_ref)[0])
    else:
        t_first_ref = x_first_ref = math.nan
    # first extremum of the model in the direction the head pushes the column (events at the start skipped)
    push_kind = "bottom" if j == 0 else "top"
    t_ext, x_ext = _extrema(result, engine, col.branch1, push_kind)
    keep = t_ext > 0.1 * t_first_ref if math.isfinite(t_first_ref) else t_ext > 0
    t_ext, x_ext = t_ext[keep], x_ext[keep]

    # closed-form final state: walls hold each gas at its wall temperature; pressures equal; gravity balance
    M = mt0 + mh0
    Tw_t = tank.wall.temperature if tank.wall else Tt0
    Tw_h = head.wall.temperature if head.wall else Th0

    def p_final(x):
        return M * r / (V_t / Tw_t + V_h(x) / Tw_h)

    def balance(x):
        p1, p2 = (p_final(x), p_amb) if j == 0 else (p_amb, p_final(x))
        return col.A1 * (p2 - p1) - rho * G_STANDARD * col.A1 * ((col.h1 + x) - (col.h2 - x * col.A1 / col.A2))

    x_f = brentq(balance, -0.999 * col.h1, 0.999 * (col.H1 - col.h1), xtol=1e-15)
    x_model_final = _column_x(engine, column.name, result.x_final)
    out_final = _outputs_at(engine, result.x_final, result.p)
    dE, terms = _energy_terms(result, engine)
    supplied = terms["heat_input"] + terms["ambient_head_work"] + terms["enthalpy_in_ambient"] \
        - terms["friction_work"] - terms["generator_work"]
    turnover = sum(abs(v) for v in terms.values())
    checks = [
        Check(case, f"first {push_kind} of {col.branch1}: x (m) vs scipy model",
              float(x_ext[0]) if len(x_ext) else math.nan, x_first_ref, 5e-3),
        Check(case, f"first {push_kind}: time (s) vs scipy model", float(t_ext[0]) if len(t_ext) else math.nan,
              t_first_ref, 5e-3),
        Check(case, f"final displacement at t = {result.t_final:.3g} s (m) vs closed-form equilibrium",
              x_model_final, x_f, 5e-3),
        Check(case, "final head gauge pressure (Pa) vs closed-form equilibrium",
              out_final[f"{head.name}.p"] - p_amb, p_final(x_f) - p_amb, 5e-3),
        Check(case, "energy: E(t) - E(0) (J) vs Q + W_amb - W_fric; error / turnover", dE, supplied, 1e-6,
              mode="scaled", scale=turnover),
    ]
    panels = [Panel(f"{case}: tank discharging into the head of {br.name}", "t (s)", "x (mm)", [
        Curve("model", result.t, 1e3 * _sample(result, engine, f"{column.name}.x")),
        Curve("scipy model (first swings)", fine[::100], 1e3 * x_fine[::100], "--")],
        hlines=[(1e3 * x_f, "closed-form equilibrium")])]
    return CaseResult(case, checks, panels, config=cfg)


def _case_tus21(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, engine = _build(raw)
    mech = _Mechanics(cfg)
    col = mech.cols[0]
    _require_only(case, col, {"viscous friction", "generator"})
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    zeta = (col.generator + col.viscous) / (2 * math.sqrt(k * col.mass))
    result = _simulate(engine, cfg, math.log(1e7) / (2 * zeta * math.sqrt(k / col.mass)) if zeta > 0 else 0.0)
    dE, terms = _energy_terms(result, engine)
    w_gen, w_fric = terms["generator_work"], terms["friction_work"]
    # initial mechanical energy above the equilibrium: kinetic + potential of the reduced model
    e_mech = 0.5 * col.mass * mech.v0[0] ** 2 + mech.potential(mech.x0[0], x_eq)
    share = col.generator / (col.generator + col.viscous)
    # energy left at t_end (reference decay of a linear oscillator, zeta from the closed form)
    left = math.exp(-2 * zeta * math.sqrt(k / col.mass) * result.t_final)
    checks = [
        Check(case, "energy: E(0) - E(t) (J) vs W_gen + W_fric", -dE, w_gen + w_fric, 1e-6),
        Check(case, f"generator energy by t = {result.t_final:.3g} s (J) vs c_g/(c_g+c) E_mech (1 - e^-2 zeta w t)",
              w_gen, share * e_mech * (1 - left), 5e-3),
        Check(case, "friction energy (J) vs c/(c_g+c) E_mech (1 - e^-2 zeta w t)", w_fric,
              (1 - share) * e_mech * (1 - left), 5e-3),
    ]
    t = result.t
    q_gen = _rate(result, engine, "generator_work", final=False)
    q_fric = _rate(result, engine, "friction_work", final=False)
    E = np.asarray(engine.energy.map(len(t))(result.x.T, result.p)).ravel()
    panels = [Panel(f"{case}: energy bookkeeping", "t (s)", "energy (J)", [
        Curve("generator work", t, q_gen), Curve("friction work", t, q_fric),
        Curve("E(0) - E(t)", t, E[0] - E), Curve("reference total", t, e_mech * (1 - np.exp(-2 * zeta * math.sqrt(k / col.mass) * t)), "--")])]
    return CaseResult(case, checks, panels, config=cfg)


def _case_wtube(raw: dict[str, Any], case: str) -> CaseResult:
    cfg, _ = _build(raw)
    mech = _Mechanics(cfg)
    for col in mech.cols:
        _require_only(case, col, set())
    freqs, phi, x_eq = mech.normal_modes()
    clearance = min(min(b.cylinder_height - b.rest_level, b.rest_level) for c in cfg.columns for b in c.branches)
    checks, panels = [], []
    for k in range(len(freqs)):
        shape = phi[:, k] / np.max(np.abs(phi[:, k]))
        amp = MODE_AMPLITUDE_FRACTION * clearance * shape  # modal amplitude of each column (m)
        w = 2 * math.pi * freqs[k]
        extra = {f"columns.{c.name}.initial.displacement": float(x_eq[i]) for i, c in enumerate(cfg.columns)}
        extra.update({f"columns.{c.name}.initial.velocity": float(w * amp[i]) for i, c in enumerate(cfg.columns)})
        cfg_k, engine_k = _build(raw, extra)
        result = _simulate(engine_k, cfg_k)
        i_big = int(np.argmax(np.abs(shape)))
        branch = cfg.columns[i_big].branches[0].name
        f_model = _frequency(_extrema(result, engine_k, branch, "top")[0])
        label = "in phase" if np.all(shape * np.sign(shape[i_big]) > 0) else "anti-phase"
        checks.append(Check(case, f"mode {k + 1} ({label}) frequency (Hz) vs eig(K, M)", f_model, freqs[k], 5e-3))
        curves = []
        for i, c in enumerate(cfg.columns):
            curves.append(Curve(f"model {c.name}", result.t, 1e3 * _sample(result, engine_k, f"{c.name}.x")))
            curves.append(Curve(f"mode shape {c.name}", result.t,
                                1e3 * (x_eq[i] + amp[i] * np.sin(w * result.t)), "--"))
        panels.append(Panel(f"{case}: mode {k + 1}, f_ref = {freqs[k]:.4f} Hz", "t (s)", "x (mm)", curves))
    return CaseResult(case, checks, panels, config=cfg)


_CASES: list[CaseSpec] = [
    CaseSpec("TUS1a", "tus1a_open_uniform.yaml", "gravity oscillation, open heads, uniform U",
             "f = sqrt(2g/L)/(2 pi) (closed form)", "0.2 %", _case_tus1),
    CaseSpec("TUS1b", "tus1b_open_nonuniform.yaml", "gravity oscillation, open heads, non-uniform U",
             "f = sqrt(g (1/A1+1/A2) / sum L_i/A_i)/(2 pi) (closed form)", "0.2 %", _case_tus1),
    CaseSpec("TUS1c", "tus1c_oscillatory_wall.yaml", "laminar oscillatory wall friction, open uniform U, "
             "2 diameters x 2 lengths", "dominant root of the characteristic equation with the exact pipe "
             "impedance (Womersley; scipy Bessel functions)", "2 % (decrement), 0.2 % (frequency)", _case_tus1c),
    CaseSpec("TUS2", "tus2_gas_spring.yaml", "adiabatic gas springs, closed heads, small and large amplitude",
             "linearised stiffness gamma p A^2/V per side + gravity; nonlinear 1-DOF ODE (scipy DOP853)",
             "0.5 %", _case_tus2),
    CaseSpec("TUS3", "tus3_dry_friction.yaml", "dry friction: linear decay, finite stop time, dead band",
             "4F/k per cycle; stick-slip ODE (scipy); |x - x_eq| <= F/k",
             "0.5 % (rest position: 0.5 % of F/k)", _case_tus3),
    CaseSpec("TUS4", "tus4_viscous.yaml", "viscous friction: exponential decay",
             "delta = 2 pi zeta/sqrt(1-zeta^2), zeta = c/(2 sqrt(k m)); f_d = f_n sqrt(1-zeta^2)", "0.5 %",
             _case_tus4),
    CaseSpec("TUS5", "tus5_turbulent.yaml", "turbulent friction: energy dissipated per cycle",
             "(8/3) c w^2 X^3 per cycle; 1/X grows by 8c/(3m) per cycle", "0.5 %", _case_tus5),
    CaseSpec("TUS11a", "tus11a_tank_heating.yaml", "wall heating of a closed tank",
             "T = Tw + (T0-Tw) exp(-G t/(m cv)), p = m r T/V (closed form)", "0.1 %", _case_tus11a),
    CaseSpec("TUS11b", "tus11b_tank_heating_discharge.yaml", "heating drives a discharge flow",
             "tank mass + energy ODE with the sharp Saint-Venant-Wantzel law (scipy Radau)",
             "0.5 %", _case_tus11b),
    CaseSpec("TUS12a", "tus12a_blowdown_adiabatic.yaml", "adiabatic blowdown, choked then subsonic",
             "p/p0 = (1 + (gamma-1)/2 K t)^(-2gamma/(gamma-1)) while choked; tank ODE (scipy) after", "0.5 %",
             _case_tus12),
    CaseSpec("TUS12b", "tus12b_blowdown_isothermal.yaml", "isothermal blowdown (strong wall exchange)",
             "p = p0 exp(-K t) while choked; tank ODE (scipy) after", "0.5 %", _case_tus12),
    CaseSpec("TUS12c", "tus12c_tank_drives_u.yaml", "tank discharging into one branch drives the column (Fig. 9)",
             "tank + orifice + head + column ODE (scipy Radau); closed-form final equilibrium; energy balance",
             "0.5 %; energy balance 1e-6 of the turnover", _case_tus12c),
    CaseSpec("TUS13", "tus13_isothermal_expansion.yaml", "isothermal expansion of the tank into the valve",
             "p/m = r T_w/V (n = 1); wall heat Q = V (p0 - p), p = p0 exp(-K t)", "0.5 %", _case_tus13),
    CaseSpec("TUS21", "tus21_generator.yaml", "linear generator: power delivered, energy bookkeeping",
             "E(0) - E(t) = W_gen + W_fric; W_gen = c_g/(c_g+c) of the initial mechanical energy",
             "1e-6 (balance); 0.5 % (shares)", _case_tus21),
    CaseSpec("WTUBE", "wtube_normal_modes.yaml", "W-tube, shared middle chamber: coupled gas springs",
             "normal-mode frequencies from eig(K, M) of the linearised system", "0.5 %", _case_wtube),
]
CASES: dict[str, CaseSpec] = {spec.name: spec for spec in _CASES}


# ==================================================================================================
# public API
# ==================================================================================================
def list_cases() -> list[str]:
    """Names of the verification cases, in the order of the suite."""
    return [spec.name for spec in _CASES]


def describe_cases() -> list[dict[str, str]]:
    """Name, engine file, physics checked, reference and tolerance of every case (the docs table)."""
    return [{"case": s.name, "file": f"models/tus/{s.file}", "physics": s.physics, "reference": s.reference,
             "tolerance": s.tolerance} for s in _CASES]


def case_file(name: str) -> Path:
    return TUS_DIR / _spec(name).file


def _spec(name: str) -> CaseSpec:
    for spec in _CASES:
        if spec.name.lower() == name.lower():
            return spec
    raise ValueError(f"unknown verification case {name!r}; known cases: {', '.join(list_cases())}")


def run_case(name: str, overrides: list[str] | dict[str, Any] | None = None) -> CaseResult:
    """Run one case; ``overrides`` as for ``--set`` (``["columns.u.branches.left.diameter=50 mm"]`` or a
    dict).  Model and reference are both computed from the overridden parameters."""
    spec = _spec(name)
    raw = copy.deepcopy(load_raw(TUS_DIR / spec.file))
    for key, value in override_items(overrides):
        apply_override(raw, key, value)
    wall0 = time.perf_counter()
    result = spec.run(raw, spec.name)
    result.runtime_s = time.perf_counter() - wall0
    return result


def _fmt(value: float) -> str:
    return "nan" if not math.isfinite(value) else f"{value:.6g}"


def format_table(results: list[CaseResult]) -> list[str]:
    rows = [("case", "quantity", "model", "reference", "rel. error", "tolerance", "result")]
    for res in results:
        if res.error:
            text = res.error.replace("[", "(").replace("]", ")").replace("\n", " ")  # no rich markup
            rows.append((res.name, f"ERROR: {text}", "", "", "", "", "FAIL"))
        for chk in res.checks:
            rows.append((chk.case, chk.quantity, _fmt(chk.model), _fmt(chk.reference), f"{chk.rel_error:.2e}",
                         f"{chk.tolerance:.1e}", "pass" if chk.passed else "FAIL"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for n, row in enumerate(rows):
        lines.append("  ".join(cell.ljust(widths[i]) if i < 2 else cell.rjust(widths[i]) for i, cell in enumerate(row)))
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return lines


def plot_case(result: CaseResult, path: str | Path) -> None:
    """One PNG: the model against its reference, one panel per compared signal."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    n = max(len(result.panels), 1)
    fig = Figure(figsize=(7.5, 3.2 * n))
    FigureCanvasAgg(fig)
    axes = fig.subplots(n, 1, squeeze=False)[:, 0]
    for ax, panel in zip(axes, result.panels):
        for curve in panel.curves:
            marker_only = curve.style in ("o", ".", "x", "s")
            ax.plot(curve.x, curve.y, curve.style, label=curve.label, ms=4 if marker_only else None,
                    lw=1.2)
        for y, label in panel.hlines:
            ax.axhline(y, color="grey", lw=0.8, ls="-.", label=label or None)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel(panel.xlabel)
        ax.set_ylabel(panel.ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    status = "PASS" if result.passed else "FAIL"
    fig.suptitle(f"{result.name} ({status})", fontsize=11)
    fig.tight_layout()
    fig.savefig(str(path), dpi=110)


def run_suite(cases: list[str] | None = None, json_path: str | None = None, plots_dir: str | None = None,
              echo=print) -> int:
    """Run the verification cases (all by default), print the table, optionally write JSON and plots.

    Returns 0 if every compared quantity is within its tolerance, else 1.
    """
    names = [_spec(c).name for c in cases] if cases else list_cases()
    wall0 = time.perf_counter()
    results: list[CaseResult] = []
    for name in names:
        t0 = time.perf_counter()
        try:
            res = run_case(name)
        except Exception as exc:  # noqa: BLE001 - a case that cannot run is a failed case, the suite goes on
            res = CaseResult(name, [], [], error=f"{type(exc).__name__}: {exc}")
        res.runtime_s = time.perf_counter() - t0
        results.append(res)
        if plots_dir and res.panels:
            Path(plots_dir).mkdir(parents=True, exist_ok=True)
            plot_case(res, Path(plots_dir) / f"{name}.png")
    for line in format_table(results):
        echo(line)
    checks = [c for r in results for c in r.checks]
    n_fail = sum(not c.passed for c in checks) + sum(1 for r in results if r.error)
    total = time.perf_counter() - wall0
    echo(f"{len(checks)} quantities in {len(results)} cases: {len(checks) - sum(not c.passed for c in checks)} "
         f"passed, {n_fail} failed ({total:.1f} s)")
    if json_path:
        rows = [c.as_dict() for c in checks]
        rows += [{"case": r.name, "quantity": "error: " + r.error, "model": None, "reference": None,
                  "rel_error": None, "tolerance": None, "passed": False} for r in results if r.error]
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(rows, indent=2))
    return 0 if n_fail == 0 and results else 1
