"""Cycle metrics with exact derivatives: the figures of a solved collocation cycle and d(figure)/d(design).

At a solved cycle the collocation equations g(w, p) = 0 hold (w: states on the mesh and phase durations,
p: every parameter of the engine file).  For a design u (a point of the design space's unit cube) the
parameters are p(u) (:meth:`DesignSpace.check`) and, by the implicit-function theorem,

    dw/du = -(dg/dw)^-1 (dg/dp) (dp/du)

(one condensed solve of the Newton Jacobian with one right-hand side per design variable,
:class:`~flpee_opt.periodic.newton.CondensedNewton`).  The raw cycle quantities r(w, p) -- the cycle's
pneumatic and generator work (J), period T (s), delivered mass (kg), heat of every walled gas space (J),
and at every mesh and collocation point the clearance of every branch to its cylinder head and bottom
(m), every column's displacement (m) and every chamber's pressure (Pa) -- then have the total
derivative dr/du = dr/dp dp/du + dr/dw dw/du, and every metric follows by the chain rule:

    net power P = (W_pn + W_gen)/T,  heat input H = sum_hot Q_c / T,  efficiency = P/H,
    delivered mass flow = M/T,  stroke = max x - min x,  clearances min over the points, ...

with the definitions of :class:`~flpee_opt.design.evaluator.CycleMetrics` (``summary.cycle_summary``), so
that a metric here equals the evaluator's on the same mesh.  The dead centres are phase boundaries of the
event-aligned mesh, so the extreme levels sit on mesh points and min/max over the points is smooth while
the schedule holds.  The derivative is that of the discretised cycle (the exact derivative of what the
solver computes); the phase schedule is held, as for :mod:`~flpee_opt.periodic.sensitivity`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import Engine
from ..periodic.collocation import CollocationProblem
from ..periodic.pss import PSSResult
from ..physics.geometry import circle_area
from ..summary import is_heat_source
from .space import DesignSpace

#: scalar metrics of the cycle with exact derivatives
SCALAR = ("net_power_w", "pneumatic_power_w", "generator_power_w", "heat_input_w", "efficiency", "period_s",
          "frequency_hz", "delivered_mass_flow_kg_s")
#: metrics along the cycle (one value per mesh point); ``<name>`` is a branch, a chamber or a column
ALONG = ("min_clearance_m", "clearance_head_m", "clearance_bottom_m", "pressure_min_pa", "pressure_max_pa")
#: metrics of the parameters alone, or of the parameters and the stroke
GEOMETRIC = ("water_volume_m3", "swept_volume_m3", "stroke_m")
#: every metric the gradient optimiser accepts (``stroke_m``, ``clearance_*`` and ``pressure_*`` take ``.<name>``)
DIFFERENTIABLE = SCALAR + ALONG + GEOMETRIC


def metric_problem(metric: str, engine: Engine) -> str | None:
    """Why ``metric`` cannot be optimised with exact derivatives on ``engine`` (None if it can)."""
    head, _, entry = metric.partition(".")
    names = {
        "clearance_head_m": [b.name for c in engine.config.columns for b in c.branches],
        "clearance_bottom_m": [b.name for c in engine.config.columns for b in c.branches],
        "pressure_min_pa": [c.name for c in engine.config.chambers],
        "pressure_max_pa": [c.name for c in engine.config.chambers],
        "stroke_m": [c.name for c in engine.config.columns],
    }
    if head in names:
        if entry not in names[head]:
            return f"{metric!r}: {head}.<name> needs one of {names[head]} (got {entry or 'no name'!r})"
        return None
    if entry or head not in DIFFERENTIABLE:
        hint = (" (stability is a rule of the optimiser: options.max_spectral_radius)" if head == "spectral_radius"
                else "")
        return (f"{metric!r} has no exact derivative for the gradient optimiser{hint} (allowed: "
                f"{', '.join(SCALAR + GEOMETRIC[:2] + ALONG[:1])}, or {', '.join(n + '.<name>' for n in names)})")
    return None


@dataclass
class Figure:
    """One metric at one design: ``values`` (one per mesh point for metrics along the cycle, else one) and
    ``gradient`` (d value / d u, one row per value); ``extreme``: 'min' or 'max' for metrics that are the
    extreme over the points, '' for scalars."""

    values: np.ndarray
    gradient: np.ndarray
    extreme: str = ""
    profiles: list[slice] | None = None  # the separate profiles in ``values`` (each branch's head and bottom)

    def extremes(self) -> tuple[np.ndarray, np.ndarray]:
        """The extreme of every profile (one value each, a fixed number whatever the mesh) and its gradient.
        The profile is >= a bound at every point exactly when its minimum is."""
        if not self.extreme:
            return self.values[:1], self.gradient[:1]
        pick = np.argmin if self.extreme == "min" else np.argmax
        idx = [s.start + int(pick(self.values[s])) for s in (self.profiles or [slice(0, self.values.size)])]
        return self.values[idx], self.gradient[idx]

    @property
    def value(self) -> float:
        if self.extreme == "min":
            return float(self.values.min())
        if self.extreme == "max":
            return float(self.values.max())
        return float(self.values[0])

    @property
    def value_gradient(self) -> np.ndarray:
        """The gradient of :attr:`value` (of the extreme point: a subgradient where two points tie)."""
        if self.extreme:
            k = int(np.argmin(self.values) if self.extreme == "min" else np.argmax(self.values))
            return self.gradient[k]
        return self.gradient[0]


class CycleFigures:
    """The raw quantities r(w, p) of one collocation problem with their derivatives (built once per problem,
    module docstring).  ``evaluate(result, dp_du)`` gives every raw quantity and its derivative in u."""

    def __init__(self, problem: CollocationProblem) -> None:
        engine = problem.engine
        sym = problem._sym
        w, P, q = sym["w"], sym["P"], sym["q_cycle"]
        X, XC, _theta, _Z = problem._unpack(w)
        K = problem.K
        U_starts = np.concatenate([problem.schedule.modes[problem.phase_of[k]][:, None] for k in range(K)]
                                  + [problem.schedule.modes[-1][:, None]], axis=1)
        Y = ca.horzcat(engine.outputs.map(K + 1)(X, ca.DM(U_starts), P),
                       engine.outputs.map(K * problem.degree)(XC, problem._U_dm, P))  # (ny, n_points)
        rates = [s.name for s in engine.rate_signals]
        self.walls = [c.name for c in engine.config.chambers if c.wall is not None]
        scalars = [q[rates.index("pneumatic_work")], q[rates.index("generator_work")], sym["period"],
                   q[rates.index("delivered_mass")], *[q[rates.index(f"{c}.heat")] for c in self.walls]]
        rows: dict[str, ca.MX] = {}
        for column in engine.config.columns:
            for b in column.branches:
                base = f"columns.{column.name}.branches.{b.name}"
                level = Y[engine.output_index(f"{b.name}.level"), :]
                height, rest = P[engine.param_index(f"{base}.cylinder_height")], P[engine.param_index(f"{base}.rest_level")]
                rows[f"clearance_head_m.{b.name}"] = height - rest - level
                rows[f"clearance_bottom_m.{b.name}"] = rest + level
            rows[f"x.{column.name}"] = Y[engine.output_index(f"{column.name}.x"), :]
        for c in engine.config.chambers:
            rows[f"p.{c.name}"] = Y[engine.output_index(f"{c.name}.p"), :]
        self.n_points = K + 1 + K * problem.degree
        self.slices: dict[str, slice] = {}
        start = len(scalars)
        for name in rows:
            self.slices[name] = slice(start, start + self.n_points)
            start += self.n_points
        r = ca.vertcat(*scalars, *[ca.vec(v) for v in rows.values()])
        # forward directional derivatives, one direction per design variable (n_u of them, a few): cheaper
        # than the full Jacobians in w (thousands of columns) and p (every parameter)
        self._w, self._P, self._r, self._g = w, P, r, sym["g"]
        self._fns: dict[int, tuple[ca.Function, ca.Function]] = {}
        self.problem = problem

    def _functions(self, n_u: int) -> tuple[ca.Function, ca.Function]:
        """(g_p S) and (r, r_w dW + r_p S) for n_u directions (built once per n_u)."""
        if n_u not in self._fns:
            w, P, r, g = self._w, self._P, self._r, self._g
            S = ca.MX.sym("S", P.numel(), n_u)
            dW = ca.MX.sym("dW", w.numel(), n_u)
            g_dir = ca.Function("design_g_p", [w, P, S], [ca.jtimes(g, P, S)])
            r_dir = ca.Function("design_figures", [w, P, S, dW], [r, ca.jtimes(r, ca.vertcat(w, P),
                                                                               ca.vertcat(dW, S))])
            self._fns[n_u] = (g_dir, r_dir)
        return self._fns[n_u]

    def evaluate(self, result: PSSResult, dp_du: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r, dr/du, dw/du) at the solved cycle of ``result`` (solved by this problem), ``dp_du`` (n_p, n_u).
        dw/du is the tangent of the cycle (a first-order predictor of the cycle at a nearby design)."""
        sol, problem = result.collocation, self.problem
        w = np.asarray(sol.w, dtype=float)
        p = np.asarray(sol.p_nlp if sol.p_nlp is not None else sol.p, dtype=float)
        g_dir, r_dir = self._functions(dp_du.shape[1])
        _, data = problem._evaluate(w, p)
        # with the tie's derivative where a friction frequency is tied to the period (solve_tied)
        dw_du = problem.solve_tied(data, -np.asarray(g_dir(w, p, dp_du)), w, p)
        r, dr_du = r_dir(w, p, dp_du, dw_du)
        return np.asarray(r).ravel(), np.asarray(dr_du), dw_du


class DesignFigures:
    """Every optimiser metric of a design with its gradient in the unit cube of ``space``."""

    def __init__(self, space: DesignSpace) -> None:
        self.space = space
        self.engine = space.engine
        self._by_problem: dict[int, CycleFigures] = {}
        self.tangent: np.ndarray | None = None  # dw/du of the last evaluation (the cycle's tangent)

    def dp_du(self, design: dict[str, float]) -> np.ndarray:
        """d(parameters)/d(unit-cube coordinates): (hi - lo) per path, or value ln(hi/lo) on a log axis."""
        S = np.zeros((self.engine.p.numel(), len(self.space.variables)))
        for j, v in enumerate(self.space.variables):
            slope = (design[v.name] * math.log(v.upper / v.lower) if v.log else v.upper - v.lower)
            for i in v.indices:
                S[i, j] = slope
        return S

    def _figures(self, problem: CollocationProblem) -> CycleFigures:
        key = id(problem)
        if key not in self._by_problem:
            self._by_problem[key] = CycleFigures(problem)
        return self._by_problem[key]

    def evaluate(self, result: PSSResult, design: dict[str, float], metrics: list[str]) -> dict[str, Figure]:
        """The figures ``metrics`` (names as in :data:`DIFFERENTIABLE`) at the solved cycle ``result`` of
        ``design``."""
        engine, p = self.engine, result.p
        cf = self._figures(result.problem)
        S = self.dp_du(design)
        r, dr, self.tangent = cf.evaluate(result, S)
        wp, wg, period, mass = r[:4]
        d_wp, d_wg, d_period, d_mass = dr[:4]
        hot = [k for k, c in enumerate(cf.walls) if is_heat_source(engine, c, p)]
        heat = float(sum(r[4 + k] for k in hot))
        d_heat = sum((dr[4 + k] for k in hot), np.zeros(dr.shape[1]))
        work, d_work = wp + wg, d_wp + d_wg

        def per_time(a: float, da: np.ndarray) -> Figure:
            return Figure(np.array([a / period]), (da / period - a * d_period / period**2)[None, :])

        def rows(name: str) -> tuple[np.ndarray, np.ndarray]:
            s = cf.slices[name]
            return r[s], dr[s]

        out: dict[str, Figure] = {}
        for metric in metrics:
            head, _, entry = metric.partition(".")
            if head == "net_power_w":
                out[metric] = per_time(work, d_work)
            elif head == "pneumatic_power_w":
                out[metric] = per_time(wp, d_wp)
            elif head == "generator_power_w":
                out[metric] = per_time(wg, d_wg)
            elif head == "delivered_mass_flow_kg_s":
                out[metric] = per_time(mass, d_mass)
            elif head == "heat_input_w":
                out[metric] = per_time(heat, d_heat)
            elif head == "efficiency":
                if heat <= 0:
                    raise ValueError("efficiency: no heat input (no hot wall)")
                out[metric] = Figure(np.array([work / heat]), (d_work / heat - work * d_heat / heat**2)[None, :])
            elif head == "period_s":
                out[metric] = Figure(np.array([period]), d_period[None, :])
            elif head == "frequency_hz":
                out[metric] = Figure(np.array([1 / period]), (-d_period / period**2)[None, :])
            elif head in ("clearance_head_m", "clearance_bottom_m"):
                out[metric] = Figure(*rows(f"{head}.{entry}"), extreme="min")
            elif head == "min_clearance_m":
                parts = [rows(name) for name in cf.slices if name.startswith("clearance_")]
                n = cf.n_points
                out[metric] = Figure(np.concatenate([a for a, _ in parts]), np.vstack([b for _, b in parts]),
                                     extreme="min", profiles=[slice(k * n, (k + 1) * n) for k in range(len(parts))])
            elif head in ("pressure_min_pa", "pressure_max_pa"):
                out[metric] = Figure(*rows(f"p.{entry}"), extreme="min" if head == "pressure_min_pa" else "max")
            elif head == "stroke_m":
                out[metric] = _stroke(*rows(f"x.{entry}"))
            elif head == "swept_volume_m3":
                total, grad = 0.0, np.zeros(dr.shape[1])
                for column in engine.config.columns:
                    stroke = _stroke(*rows(f"x.{column.name}"))
                    path = f"columns.{column.name}.branches.{column.branches[0].name}.diameter"
                    d = engine.param_value(path, p)
                    area, d_area = circle_area(d), math.pi * d / 2 * S[engine.param_index(path)]  # dA/dd = pi d/2
                    total += area * stroke.value
                    grad += d_area * stroke.value + area * stroke.value_gradient
                out[metric] = Figure(np.array([total]), grad[None, :])
            elif head == "water_volume_m3":
                out[metric] = water_volume(engine, p, S)
            else:  # pragma: no cover - metric names are checked when the study is loaded
                raise ValueError(metric_problem(metric, engine) or f"unknown metric {metric!r}")
        return out


def _stroke(x: np.ndarray, dx: np.ndarray) -> Figure:
    hi, lo = int(np.argmax(x)), int(np.argmin(x))
    return Figure(np.array([x[hi] - x[lo]]), (dx[hi] - dx[lo])[None, :])


def water_volume(engine: Engine, p: np.ndarray, S: np.ndarray | None = None) -> Figure:
    """Liquid volume at rest: sum of pi d^2/4 L over the branches (rest level) and segments (length), m^3,
    and its gradient through ``S`` = dp/du (no gradient columns without ``S``)."""
    S = np.zeros((len(p), 0)) if S is None else S
    total, grad = 0.0, np.zeros(S.shape[1])
    for column in engine.config.columns:
        base = f"columns.{column.name}"
        parts = [(f"{base}.branches.{b.name}.diameter", f"{base}.branches.{b.name}.rest_level") for b in column.branches]
        parts += [(f"{base}.segments.{s.name}.diameter", f"{base}.segments.{s.name}.length") for s in column.segments]
        for dpath, lpath in parts:
            d, length = engine.param_value(dpath, p), engine.param_value(lpath, p)
            total += circle_area(d) * length  # d(A L) = pi d/2 L dd + A dL
            grad += math.pi * d / 2 * length * S[engine.param_index(dpath)] + circle_area(d) * S[engine.param_index(lpath)]
    return Figure(np.array([total]), grad[None, :])


__all__ = ["ALONG", "DIFFERENTIABLE", "GEOMETRIC", "SCALAR", "CycleFigures", "DesignFigures", "Figure",
           "metric_problem", "water_volume"]
