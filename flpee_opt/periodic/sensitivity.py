"""Parametric sensitivities of a periodic cycle: d(net power, efficiency, period)/d(every parameter).

At a solved cycle the collocation equations g(w, p) = 0 hold (w: states on the mesh and phase
durations, p: every parameter of the engine file).  Differentiating them (implicit-function theorem),

    dw/dp = -(dg/dw)^-1 dg/dp,        dm/dp = dm/dp|_w + dm/dw dw/dp,

for the cycle figures m: the cycle's net work W (pneumatic + generator, J), its period T (s) and the
heat taken from each hot wall Q_c (J); then net power P = W/T, heat input H = sum Q_c / T (walls hotter
than ambient, as in ``summary.cycle_summary``) and efficiency eta = P/H by the quotient rule.  One
condensed solve of the Newton Jacobian with one right-hand side per parameter (``CondensedNewton``) gives
all of them: the derivative of the discretised cycle, with the switching times moving (the phase
durations are unknowns, so the event conditions carry the saltation).  It is the exact derivative of
what the solver computes; its difference from the derivative of the exact cycle is of the order of the
discretisation error.  The phase schedule is held: a parameter change that reorders the events is beyond
a derivative's reach.  Square problems only (no free design variables).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..summary import is_heat_source
from .collocation import CollocationProblem, CollocationSolution

#: the figures differentiated, with their units
FIGURES = {"net_power_w": "W", "efficiency": "", "period_s": "s"}


@dataclass
class Sensitivities:
    """d(figure)/d(parameter) at one cycle: ``values[figure]`` (the figure), ``derivatives[figure]`` (one
    entry per parameter, SI units of figure per parameter), ``elasticities[figure]`` (p/m dm/dp: the
    relative change of the figure per relative change of the parameter; NaN where p or m is 0)."""

    parameters: list[str]
    units: list[str]
    p: np.ndarray
    values: dict[str, float]
    derivatives: dict[str, np.ndarray]

    @property
    def elasticities(self) -> dict[str, np.ndarray]:
        out = {}
        for name, d in self.derivatives.items():
            m = self.values[name]
            with np.errstate(divide="ignore", invalid="ignore"):
                e = np.where((self.p != 0) & (m != 0), d * self.p / m, np.nan)
            out[name] = e
        return out

    def rows(self) -> list[dict]:
        """One row per parameter: path, unit, value, derivative and elasticity of each figure."""
        el = self.elasticities
        rows = []
        for i, (path, unit) in enumerate(zip(self.parameters, self.units, strict=True)):
            row = {"parameter": path, "unit": unit, "value": float(self.p[i])}
            for name in self.derivatives:
                row[f"d_{name}"] = float(self.derivatives[name][i])
                row[f"elasticity_{name}"] = float(el[name][i])
            rows.append(row)
        return rows

    def largest(self, figure: str = "net_power_w", n: int = 12) -> list[tuple[str, float]]:
        """The ``n`` parameters with the largest |elasticity| of ``figure``."""
        e = self.elasticities[figure]
        order = [i for i in np.argsort(-np.nan_to_num(np.abs(e), nan=-1.0)) if np.isfinite(e[i])][:n]
        return [(self.parameters[i], float(e[i])) for i in order]


def _function(problem: CollocationProblem) -> ca.Function:
    """m(w, p) = [W, T, Q_c...] with dm/dw, dm/dp and dg/dp (built once per problem)."""
    if problem._sensitivity_fn is None:
        sym, engine = problem._sym, problem.engine
        names = [s.name for s in engine.rate_signals]
        q = sym["q_cycle"]
        walls = [c.name for c in engine.config.chambers if c.wall is not None]
        m = ca.vertcat(q[names.index("pneumatic_work")] + q[names.index("generator_work")], sym["period"],
                       *[q[names.index(f"{c}.heat")] for c in walls])
        w, P = sym["w"], sym["P"]
        problem._sensitivity_fn = ca.Function("cycle_sensitivity", [w, P],
                                              [m, ca.jacobian(m, w), ca.jacobian(m, P), ca.jacobian(sym["g"], P)])
    return problem._sensitivity_fn


def cycle_sensitivities(problem: CollocationProblem, sol: CollocationSolution) -> Sensitivities:
    """Sensitivities of the cycle ``sol`` solved by ``problem`` (module docstring)."""
    if problem.free_idx or problem.objective is not None:
        raise ValueError("sensitivities need a square problem (no free design variables)")
    engine = problem.engine
    w, p = np.asarray(sol.w, dtype=float), np.asarray(sol.p_nlp if sol.p_nlp is not None else sol.p, dtype=float)
    m, m_w, m_p, g_p = (np.asarray(ca.DM(a)) for a in _function(problem)(w, p))
    m = m.ravel()
    _, data = problem._evaluate(w, p)
    dw_dp = problem.solve_tied(data, -g_p, w, p)  # (n_w, n_p); with the frequency tie's derivative
    dm_dp = m_p + m_w @ dw_dp  # rows: W, T, Q_c...
    work, period = m[0], m[1]
    walls = [c.name for c in engine.config.chambers if c.wall is not None]
    hot = [k for k, c in enumerate(walls) if is_heat_source(engine, c, p)]
    heat = float(sum(m[2 + k] for k in hot))
    d_heat = sum((dm_dp[2 + k] for k in hot), np.zeros(dm_dp.shape[1]))
    power = work / period
    d_power = dm_dp[0] / period - work * dm_dp[1] / period**2
    values = {"net_power_w": float(power), "period_s": float(period)}
    derivatives = {"net_power_w": d_power, "period_s": dm_dp[1].copy()}
    if heat > 0:
        heat_in, d_heat_in = heat / period, d_heat / period - heat * dm_dp[1] / period**2
        values["efficiency"] = float(power / heat_in)
        derivatives["efficiency"] = d_power / heat_in - power * d_heat_in / heat_in**2
    return Sensitivities([info.path for info in engine.parameters], [info.unit for info in engine.parameters], p,
                         values, derivatives)
