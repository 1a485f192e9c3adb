"""The independent references of the verification suite, computed from a case's validated configuration
(SI units) and never from :mod:`flpee_opt.physics` or the CasADi model:

* closed-form helpers: the pipe area, a chamber's initial gas state, the reduced properties of a U column
  (effective mass, gravity stiffness, loss coefficients referred to its first branch);
* reference 1, :class:`Mechanics`: liquid columns on closed polytropic gas springs (statics, normal modes,
  smooth dynamics by DOP853, dry-friction stick-slip half-swing by half-swing);
* reference 2, :class:`Tank`: a fixed-volume tank discharging through one orifice, with the sharp
  Saint-Venant-Wantzel law (:func:`svw_mass_flow`), integrated by Radau;
* :func:`womersley_decrement`: the exact laminar (Womersley) decrement and frequency of an open U-tube.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.integrate import quad, solve_ivp
from scipy.linalg import eigh

from ..config import Chamber, Column, EngineModel

#: standard gravity (m/s^2), the value of the model (ISO 80000-3)
G_STANDARD = 9.80665


def area(diameter: float) -> float:
    """Cross-section (m^2) of a pipe of ``diameter`` (m): pi D^2 / 4."""
    return math.pi * diameter**2 / 4.0


def initial_gas_state(cfg: EngineModel, chamber: Chamber) -> tuple[float, float]:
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
# reference 1: reduced mechanics of liquid columns on closed polytropic gas springs
# ==================================================================================================
@dataclass
class ReducedColumn:
    """A U column reduced to one degree of freedom, the rise x of its first branch (SI units): areas A1, A2,
    rest levels h1, h2 and cylinder heights H1, H2 of the two branches, and its coefficients."""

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


def column_props(cfg: EngineModel, column: Column) -> ReducedColumn:
    """Mass, gravity stiffness and loss coefficients of a U column, referred to its first branch."""
    rho, mu = cfg.liquid.density, cfg.liquid.viscosity
    b1, b2 = column.branches
    A1, A2 = area(b1.diameter), area(b2.diameter)
    pieces = [(b1.rest_level, A1), (b2.rest_level, A2)] + [(s.length, area(s.diameter)) for s in column.segments]
    mass = rho * A1**2 * sum(length / a for length, a in pieces)
    fr = column.friction
    viscous = fr.viscous_coefficient
    if fr.laminar_wall_friction:  # Hagen-Poiseuille in every liquid piece, power referred to branch 1
        viscous += 8.0 * math.pi * mu * sum(length * (A1 / a) ** 2 for length, a in pieces)
    k_pieces = [(s.minor_loss_k, area(s.diameter)) for s in column.segments] + [(fr.minor_loss_k, A1)]
    turbulent = fr.turbulent_coefficient + 0.5 * rho * A1 * sum(k * (A1 / a) ** 2 for k, a in k_pieces)
    return ReducedColumn(column.name, b1.name, A1, A2, b1.rest_level, b2.rest_level, b1.cylinder_height,
                         b2.cylinder_height, mass, rho * G_STANDARD * A1 * (1.0 + A1 / A2), viscous, turbulent,
                         fr.dry_force, column.generator.damping)


def require_only(case: str, col: ReducedColumn, allowed: set[str]) -> None:
    """The reference of a case models only some losses: refuse a configuration with others (an override
    that adds them) rather than report a misleading failure."""
    losses = {"dry friction": col.dry, "viscous friction": col.viscous, "turbulent friction": col.turbulent,
              "generator": col.generator}
    extra = [f"{name} ({value:g})" for name, value in losses.items() if value > 0 and name not in allowed]
    if extra:
        raise ValueError(f"{case}: the reference does not model {', '.join(extra)} of column {col.name!r}"
                         + (f"; it allows only {', '.join(sorted(allowed))}" if allowed else "; set it to zero"))


class Mechanics:
    """Columns x_i (rise of branch 1 of column i) coupled by closed gas chambers with p V^n = const.

    Generalised force on column i (virtual work; V_c is linear in x):

        F_i = sum_c p_c dV_c/dx_i + p_amb dV_amb/dx_i - rho g A1 ((h1 + x_i) - (h2 + z2_i)),  z2 = -x A1/A2

    with dV/dx_i = -A1 for a chamber above branch 1 and +A1 above branch 2.  Linearised stiffness
    K = diag(rho g A1 (1 + A1/A2)) + sum_c n p_c / V_c (dV_c/dx)(dV_c/dx)^T, mass M = diag(m_eff).
    """

    def __init__(self, cfg: EngineModel, exponent: float | None = None) -> None:
        self.cfg = cfg
        self.cols = [column_props(cfg, c) for c in cfg.columns]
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
                volume += area(br.diameter) * (br.cylinder_height - br.rest_level)
                row[i] += -self.cols[i].A1 if j == 0 else self.cols[i].A1
                covered.add(bname)
            rows.append(row)
            vref.append(volume)
            p_init.append(initial_gas_state(cfg, ch)[0])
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
        """Chamber volumes (m^3) at column displacements x (m): V = V_ref + D x."""
        return self.Vref + self.D @ np.atleast_1d(x)

    def pressures(self, x: np.ndarray) -> np.ndarray:
        """Chamber pressures (Pa) at x, polytropic from the initial state: p = p_init (V_init / V)^n."""
        return self.p_init * (self.V_init / self.volumes(x)) ** self.exponent

    def force(self, x: np.ndarray) -> np.ndarray:
        """Generalised force F(x) (N) on every column: gas and ambient pressures minus the gravity head."""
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
        """Linearised stiffness K = -dF/dx (N/m) at x (class docstring)."""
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
        """d(x, v)/dt with m dv/dt = F(x) - (c + c_g) v - c_t v|v| - F_dry direction (direction: sign of
        the dry-friction force per column, fixed over a half-swing)."""
        n = self.n_cols
        x, v = y[:n], y[n:]
        f = self.force(x)
        acc = np.empty(n)
        for i, c in enumerate(self.cols):
            loss = c.viscous * v[i] + c.turbulent * v[i] * abs(v[i]) + c.generator * v[i] + c.dry * direction[i]
            acc[i] = (f[i] - loss) / c.mass
        return np.concatenate([v, acc])

    def integrate(self, t_end: float, x0: np.ndarray | None = None, v0: np.ndarray | None = None,
                  n_eval: int = 2000) -> Any:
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
# reference 2: gas spaces with orifices (sharp Saint-Venant-Wantzel law)
# ==================================================================================================
def svw_mass_flow(cd_area: float, p_up: float, T_up: float, p_down: float, gamma: float, r: float) -> float:
    """Saint-Venant-Wantzel mass flow (kg/s) from (p_up, T_up) to p_down <= p_up, choked below the critical
    pressure ratio (the seed paper's equation, written directly)."""
    if p_up <= p_down:
        return 0.0
    critical = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    R = max(p_down / p_up, critical)
    bracket = 2.0 * gamma / ((gamma - 1.0) * r * T_up) * (R ** (2.0 / gamma) - R ** ((gamma + 1.0) / gamma))
    return cd_area * p_up * math.sqrt(max(bracket, 0.0))


def choked_flow_factor(gamma: float) -> float:
    """psi* = sqrt(gamma) (2/(gamma+1))^((gamma+1)/(2(gamma-1))): choked m_dot = Cd A p psi* / sqrt(r T)."""
    return math.sqrt(gamma) * (2.0 / (gamma + 1.0)) ** ((gamma + 1.0) / (2.0 * (gamma - 1.0)))


@dataclass
class Tank:
    """A fixed-volume tank discharging through one orifice to the ambient, from the case's parameters: volume
    V (m^3), initial p0 (Pa) and T0 (K), wall conductance G (W/K) at Tw (K), orifice Cd A (m^2), ambient
    p_amb (Pa) and T_amb (K), the gas's gamma and r (J/(kg K))."""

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
    def from_config(cls, cfg: EngineModel) -> Tank:
        """The case's only fixed-volume chamber and its orifice (if any) to the ambient."""
        tanks = [c for c in cfg.chambers if not c.branches]
        if len(tanks) != 1:
            raise ValueError("the tank reference needs exactly one fixed-volume chamber")
        tank = tanks[0]
        p0, T0 = initial_gas_state(cfg, tank)
        valves = [v for v in cfg.valves if tank.name in (v.from_, v.to)]
        if len(valves) > 1 or any("ambient" not in (v.from_, v.to) for v in valves):
            raise ValueError("the tank reference allows at most one orifice, to the ambient")
        cd_area = valves[0].discharge_coefficient * area(valves[0].diameter) if valves else 0.0
        G = tank.wall.conductance if tank.wall else 0.0
        Tw = tank.wall.temperature if tank.wall else T0
        return cls(tank.volume, p0, T0, G, Tw, cd_area, cfg.ambient.pressure, cfg.ambient.temperature,
                   cfg.gas.gamma, cfg.gas.gas_constant)

    @property
    def cv(self) -> float:
        """Specific heat at constant volume (J/(kg K)): r / (gamma - 1)."""
        return self.r / (self.gamma - 1.0)

    @property
    def m0(self) -> float:
        """Initial mass (kg): p0 V / (r T0)."""
        return self.p0 * self.V / (self.r * self.T0)

    @property
    def critical_ratio(self) -> float:
        """Critical pressure ratio of choking: (2/(gamma+1))^(gamma/(gamma-1))."""
        return (2.0 / (self.gamma + 1.0)) ** (self.gamma / (self.gamma - 1.0))

    def K(self, T: float) -> float:
        """Choked blowdown rate (1/s): Cd A sqrt(gamma r T) (2/(gamma+1))^((gamma+1)/(2(gamma-1))) / V."""
        return self.cd_area * choked_flow_factor(self.gamma) * math.sqrt(self.r * T) / self.V

    def rhs(self, _t: float, y: np.ndarray) -> list[float]:
        """State (mass, internal energy U = m cv T): dm/dt = inflow, dU/dt = h_in m_in - h_out m_out + Q."""
        m, U = y
        T = U / (m * self.cv)
        p = m * self.r * T / self.V
        cp = self.gamma * self.cv
        if p >= self.p_amb:
            out = svw_mass_flow(self.cd_area, p, T, self.p_amb, self.gamma, self.r)
            dm, dU = -out, -cp * T * out
        else:
            inflow = svw_mass_flow(self.cd_area, self.p_amb, self.T_amb, p, self.gamma, self.r)
            dm, dU = inflow, cp * self.T_amb * inflow
        return [dm, dU + self.G * (self.Tw - T)]

    def integrate(self, t_end: float, stop_gauge: float | None = None) -> Any:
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

    def state(self, sol: Any, t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(m, T, p) of the reference at times t; NaN after the end of the reference integration."""
        t = np.asarray(t, dtype=float)
        m, U = sol.sol(np.minimum(t, sol.t[-1]))
        beyond = t > sol.t[-1] + 1e-12
        m, U = np.where(beyond, np.nan, m), np.where(beyond, np.nan, U)
        T = U / (m * self.cv)
        return m, T, m * self.r * T / self.V


# ==================================================================================================
# exact laminar (Womersley) decrement of an open U-tube
# ==================================================================================================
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

