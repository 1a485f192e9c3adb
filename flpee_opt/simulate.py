"""Time-stepping simulator: stiff integration of the engine model with event handling.

The continuous dynamics come from :class:`~flpee_opt.model.Engine` (CasADi-compiled right-hand side
and Jacobian); between events the discrete modes (controlled valves, direction of dry friction, stuck
columns) are constant, so the integrator only ever sees a smooth system.  Events are zero crossings of
``Engine.roots``, located on the integrator's dense output by bracketing:

* column velocity = 0: top/bottom of its branches (valve triggers, Poincare section), and a new
  direction of dry friction, or sticking when the driving force is within the dry friction;
* driving force = dry friction of a stuck column: the column breaks loose;
* branch level = trigger level: level-crossing valve triggers;
* physical limits (liquid at a cylinder head, a branch emptied, gas exhausted): the run stops with a
  message and the time, and the output holds only valid states.

Valve actions take place a constant delay after their trigger (the seed paper's assumption).

Bookkeeping integrals (mass and enthalpy exchanged with the ambient, heat, generator and friction
work, indicated work of every cylinder chamber) are integrated as extra states with the same
integrator, so that cycle integrals and balance residuals are exact to the integration tolerance.

``until_periodic`` stops when the full state at the Poincare section has converged.  A successive
difference alone is fooled by slow modes (a buffer tank drifting over hundreds of cycles), so the test
estimates the contraction factor rho of the section map from successive differences d_k and requires
the extrapolated distance to the fixed point, d_k rho / (1 - rho), to be below the tolerance on
several consecutive cycles.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
from scipy.integrate import LSODA

from .model import Engine


class SimulationError(RuntimeError):
    """The integration failed (solver error or non-finite state); the message gives time and cause."""


@dataclass
class Event:
    time: float
    kind: str  # 'top', 'bottom', 'level', 'stick', 'unstick', 'valve_open', 'valve_close', 'section', 'limit'
    label: str
    x: np.ndarray


@dataclass
class SimulationResult:
    engine: Engine
    p: np.ndarray
    t: np.ndarray  # sample times (s)
    x: np.ndarray  # scaled states at samples, shape (n, nx)
    u: np.ndarray  # modes at samples, shape (n, nu)
    q: np.ndarray  # cumulative bookkeeping integrals at samples, shape (n, nq)
    events: list[Event]
    sections: list[tuple[float, np.ndarray, np.ndarray]]  # (time, scaled state, cumulative integrals)
    status: str  # 'finished', 'periodic', 'not_converged', 'no_cycle', 'stopped'
    message: str
    wall_time_s: float
    n_steps: int
    convergence: list[float] = field(default_factory=list)  # estimated distance to the cycle, per section
    x_final: np.ndarray | None = None
    u_final: np.ndarray | None = None
    q_final: np.ndarray | None = None
    t_final: float = 0.0

    @property
    def converged(self) -> bool:
        return self.status == "periodic"

    @property
    def cycles(self) -> int:
        return max(len(self.sections) - 1, 0)

    def states_si(self) -> np.ndarray:
        return self.x * self.engine.x_scale


class Simulator:
    """Integrates an :class:`Engine` with events.  Build once per engine; ``run`` as often as needed."""

    def __init__(self, engine: Engine, p: np.ndarray | None = None, rtol: float | None = None,
                 atol: float | None = None, max_step: float | None = None) -> None:
        self.engine = engine
        sim = engine.config.simulation
        self.p = engine.p_values.copy() if p is None else np.asarray(p, dtype=float)
        self.rtol = sim.rtol if rtol is None else rtol
        self.atol = sim.atol if atol is None else atol
        self.max_step = sim.max_step if max_step is None else max_step
        nx, nq = engine.x.numel(), len(engine.rate_signals)
        self.nx, self.nq = nx, nq
        y = ca.SX.sym("y", nx + nq)
        xs = y[:nx]
        f_aug = ca.vertcat(engine.rhs(xs, engine.u, engine.p), engine.rates(xs, engine.u, engine.p))
        self._f = ca.Function("f_aug", [y, engine.u, engine.p], [f_aug])
        self._jac = ca.Function("jac_aug", [y, engine.u, engine.p], [ca.densify(ca.jacobian(f_aug, y))])
        self._g = engine.roots
        self._out = engine.outputs
        self.root_info = engine.root_info
        self._drive_idx = [engine.output_index(f"{c.name}.F_drive") for c in engine.config.columns]
        # valve triggers
        self._valves = engine.controlled_valves
        self._nv = len(self._valves)
        self._nc = len(engine.config.columns)
        self._section_branch = engine.config.poincare_branch
        self._section_kind = engine.config.simulation.poincare.event
        # absolute tolerance per component: states are scaled to O(1); integrals get a scale of their own
        self._atol_vec = np.concatenate([np.full(nx, self.atol), np.full(nq, self.atol * 1e-3)])

    # ---------------------------------------------------------------------------------------------
    def _branch_event(self, column: int, velocity_sign_after: float) -> list[tuple[str, str]]:
        """(kind, branch) pairs that happen when column velocity changes sign to ``velocity_sign_after``."""
        b1, b2 = (b.name for b in self.engine.config.columns[column].branches)
        if velocity_sign_after < 0:  # branch 1 was rising: it is at its top, branch 2 at its bottom
            return [("top", b1), ("bottom", b2)]
        return [("bottom", b1), ("top", b2)]

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        x0 = np.asarray(self.engine.initial_state(self.p)).ravel()
        return x0, self.engine.default_modes()

    def run(
        self,
        t_end: float | None = None,
        until_periodic: bool = False,
        x0: np.ndarray | None = None,
        u0: np.ndarray | None = None,
        max_cycles: int | None = None,
        min_cycles: int | None = None,
        tolerance: float | None = None,
        output_step: float | None = None,
        keep_samples_from: float = 0.0,
        progress: Callable[[int, float, float], None] | None = None,
        max_time: float | None = None,
        min_stroke: float = 1e-4,
    ) -> SimulationResult:
        """Integrate from ``x0`` (scaled; default the engine's initial state).

        With ``until_periodic`` the run stops once the state at the Poincare section has converged
        (see module docstring), after ``max_cycles`` sections, or when the column has come to rest
        (status ``no_cycle``).  Otherwise it stops at ``t_end``.
        """
        sim = self.engine.config.simulation
        wall0 = time.perf_counter()
        p = self.p
        x_init, u_init = self.initial()
        x = x_init if x0 is None else np.asarray(x0, dtype=float).copy()
        u = u_init if u0 is None else np.asarray(u0, dtype=float).copy()
        t_end = (sim.t_end if t_end is None else t_end) if not until_periodic else (max_time or math.inf)
        max_cycles = max_cycles or sim.max_cycles
        min_cycles = min_cycles or sim.min_cycles
        tol = tolerance or sim.periodic_tolerance
        dt_out = output_step or sim.output_step

        y = np.concatenate([x, np.zeros(self.nq)])
        t = 0.0
        samples_t: list[float] = []
        samples_y: list[np.ndarray] = []
        samples_u: list[np.ndarray] = []
        next_sample = keep_samples_from
        events: list[Event] = []
        sections: list[tuple[float, np.ndarray, np.ndarray]] = []
        convergence: list[float] = []
        pending: list[tuple[float, int, str]] = []
        status, message = "finished", ""
        n_steps = 0
        diffs: list[float] = []
        good_streak = 0

        def record(t_lo: float, t_hi: float, interp, u_now: np.ndarray) -> None:
            nonlocal next_sample
            while next_sample <= t_hi + 1e-15:
                if next_sample >= t_lo - 1e-15:
                    samples_t.append(next_sample)
                    samples_y.append(np.asarray(interp(next_sample)).ravel())
                    samples_u.append(u_now.copy())
                next_sample += dt_out

        def roots(yv: np.ndarray, uv: np.ndarray) -> np.ndarray:
            return np.asarray(self._g(yv[: self.nx], uv, p)).ravel()

        def relevant(uv: np.ndarray) -> np.ndarray:
            mask = np.ones(len(self.root_info), dtype=bool)
            for i, info in enumerate(self.root_info):
                if info.kind == "velocity":
                    mask[i] = uv[self._nv + self._nc + info.column] < 0.5
                elif info.kind == "unstick":
                    mask[i] = uv[self._nv + self._nc + info.column] > 0.5
            return mask

        fun = lambda _t, yv: np.asarray(self._f(yv, u, p)).ravel()  # noqa: E731
        jac = lambda _t, yv: np.asarray(self._jac(yv, u, p))  # noqa: E731

        g_sign = np.sign(roots(y, u))
        stop = False
        while not stop and t < t_end:
            t_stop = min([t_end] + [a[0] for a in pending])
            if t_stop > t:
                solver = LSODA(fun, t, y, t_stop, rtol=self.rtol, atol=self._atol_vec, max_step=self.max_step,
                               jac=jac)
                mask = relevant(u)
                fired: list[tuple[int, float]] = []
                while True:
                    msg = solver.step()
                    n_steps += 1
                    if solver.status == "failed":
                        raise SimulationError(f"integrator failed at t = {solver.t:.6g} s: {msg}")
                    t_new, y_new = solver.t, solver.y
                    if not np.all(np.isfinite(y_new)):
                        raise SimulationError(f"non-finite state at t = {t_new:.6g} s (check the model's parameters)")
                    g_new = roots(y_new, u)
                    crossed = np.where(mask & (np.sign(g_new) != g_sign) & (g_sign != 0))[0]
                    interp = solver.dense_output()
                    if crossed.size:
                        t_ev, fired = self._locate(interp, solver.t_old, t_new, crossed, g_sign, u)
                        sign_before = g_sign.copy()
                        record(solver.t_old, t_ev, interp, u)
                        t = t_ev
                        y = np.asarray(interp(t_ev)).ravel()
                        break
                    record(solver.t_old, t_new, interp, u)
                    t, y = t_new, y_new
                    if solver.status == "finished" or t >= t_stop:
                        break
            else:
                fired = []
                sign_before = g_sign

            # ---- handle crossings -----------------------------------------------------------------
            for i, _ in fired:
                info = self.root_info[i]
                xs = y[: self.nx].copy()
                if info.kind == "limit":
                    status, message = "stopped", f"{info.message} at t = {t:.6g} s"
                    events.append(Event(t, "limit", info.message, xs))
                    stop = True
                    break
                if info.kind == "velocity":
                    c = info.column
                    v_after = -sign_before[i]
                    for kind, branch in self._branch_event(c, v_after):
                        events.append(Event(t, kind, branch, xs))
                        self._trigger(kind, branch, None, t, pending, u)
                        if kind == self._section_kind and branch == self._section_branch:
                            sections.append((t, xs, y[self.nx:].copy()))
                    # dry friction: new direction or stick
                    drive = float(np.asarray(self._out(y[: self.nx], u, p)).ravel()[self._drive_idx[c]])
                    dry = self.engine.param_value(f"columns.{self.engine.config.columns[c].name}.friction.dry_force", p)
                    iv = self.engine.state_index(f"{self.engine.config.columns[c].name}.v")
                    if dry > 0 and abs(drive) <= dry:
                        u[self._nv + self._nc + c] = 1.0
                        y[iv] = 0.0
                        events.append(Event(t, "stick", self.engine.config.columns[c].name, xs))
                    else:
                        u[self._nv + c] = math.copysign(1.0, drive) if drive != 0 else v_after
                elif info.kind == "unstick":
                    c = info.column
                    drive = float(np.asarray(self._out(y[: self.nx], u, p)).ravel()[self._drive_idx[c]])
                    u[self._nv + self._nc + c] = 0.0
                    u[self._nv + c] = math.copysign(1.0, drive)
                    events.append(Event(t, "unstick", self.engine.config.columns[c].name, xs))
                elif info.kind == "level":
                    rising = -sign_before[i] > 0
                    events.append(Event(t, "level", f"{info.branch}:{'rising' if rising else 'falling'}", xs))
                    self._trigger("level", info.branch, (info.level_path, rising), t, pending, u)
            if stop:
                break

            # ---- timed valve actions ------------------------------------------------------------------
            due = [a for a in pending if a[0] <= t + 1e-12]
            pending[:] = [a for a in pending if a[0] > t + 1e-12]
            for _, k, action in sorted(due):
                self._apply(k, action, t, pending, u, events, y)
            g_sign = self._post_signs(roots(y, u), fired, sign_before, u)

            # ---- periodicity test -------------------------------------------------------------------
            if fired and sections and sections[-1][0] == t:
                n = len(sections)
                if progress is not None:
                    progress(n - 1, t, convergence[-1] if convergence else math.nan)
                if n >= 2:
                    d = float(np.max(np.abs(sections[-1][1] - sections[-2][1])))
                    diffs.append(d)
                    if len(diffs) >= 3:
                        ratios = [diffs[-j] / diffs[-j - 1] for j in (1, 2) if diffs[-j - 1] > 0]
                        rho = max(ratios) if ratios else 0.0
                        estimate = d * rho / (1.0 - rho) if rho < 0.999 else math.inf
                        estimate = max(estimate, d)
                    else:
                        estimate = math.inf
                    convergence.append(estimate)
                    stroke = self._last_stroke(events)
                    if until_periodic:
                        if stroke is not None and stroke < min_stroke and n > 3:
                            status = "no_cycle"
                            message = (f"no self-sustained cycle: the stroke fell to {stroke:.3g} m after {n - 1} "
                                       f"cycles (t = {t:.4g} s)")
                            break
                        good_streak = good_streak + 1 if estimate < tol else 0
                        if good_streak >= 3 and n - 1 >= min_cycles:
                            status = "periodic"
                            message = f"periodic after {n - 1} cycles (estimated distance {estimate:.2e})"
                            break
                        if n - 1 >= max_cycles:
                            status = "not_converged"
                            message = (f"not periodic after {n - 1} cycles: estimated distance to the cycle "
                                       f"{estimate:.2e} > tolerance {tol:.1e}")
                            break
        else:
            if until_periodic and status == "finished":
                status = "not_converged"
                message = f"no periodic operation within t = {t:.4g} s"
        if until_periodic and status == "finished":
            status = "not_converged"
        if status == "finished" and not message:
            message = f"reached t_end = {t:.6g} s"

        y_arr = np.array(samples_y) if samples_y else np.zeros((0, self.nx + self.nq))
        return SimulationResult(
            engine=self.engine,
            p=p.copy(),
            t=np.array(samples_t),
            x=y_arr[:, : self.nx],
            u=np.array(samples_u) if samples_u else np.zeros((0, len(u))),
            q=y_arr[:, self.nx:],
            events=events,
            sections=sections,
            status=status,
            message=message,
            wall_time_s=time.perf_counter() - wall0,
            n_steps=n_steps,
            convergence=convergence,
            x_final=y[: self.nx].copy(),
            u_final=u.copy(),
            q_final=y[self.nx:].copy(),
            t_final=t,
        )

    # ---------------------------------------------------------------------------------------------
    def _locate(self, interp, t_lo: float, t_hi: float, crossed: np.ndarray, g_sign: np.ndarray,
                u: np.ndarray) -> tuple[float, list[tuple[int, float]]]:
        """Earliest crossing among ``crossed`` in (t_lo, t_hi]: bisection to ~1e-13 s on dense output.

        Returns the time just after the crossing and the list of roots that changed sign by then.
        """
        p = self.p

        def g_at(tt: float) -> np.ndarray:
            return np.asarray(self._g(np.asarray(interp(tt)).ravel()[: self.nx], u, p)).ravel()

        best_hi = t_hi
        for i in crossed:
            lo, hi = t_lo, best_hi
            s_lo = g_sign[i]
            if np.sign(g_at(hi)[i]) == s_lo:
                continue
            for _ in range(200):
                if hi - lo <= 1e-13 * max(1.0, abs(hi)):
                    break
                # regula falsi with bisection safeguard
                mid = 0.5 * (lo + hi)
                if np.sign(g_at(mid)[i]) == s_lo:
                    lo = mid
                else:
                    hi = mid
            best_hi = hi
        g_final = g_at(best_hi)
        fired = [(int(i), best_hi) for i in crossed if np.sign(g_final[i]) != g_sign[i]]
        return best_hi, fired

    def _post_signs(self, g: np.ndarray, fired: list[tuple[int, float]], sign_before: np.ndarray,
                    u: np.ndarray) -> np.ndarray:
        """Signs of the root functions after an event: a root that just fired has the sign opposite to
        the one it had before (its value is ~0 and unreliable); a velocity root of a column that just broke
        loose takes the direction of its motion."""
        signs = np.sign(g)
        for i, _ in fired:
            signs[i] = -sign_before[i] if sign_before[i] != 0 else 1.0
        for i, info in enumerate(self.root_info):
            if info.kind == "velocity" and signs[i] == 0:
                signs[i] = u[self._nv + info.column] or 1.0
            elif signs[i] == 0:
                signs[i] = 1.0
        return signs

    def _trigger(self, kind: str, branch: str, level: tuple[str, bool] | None, t: float,
                 pending: list[tuple[float, int, str]], u: np.ndarray) -> None:
        for k, valve in enumerate(self._valves):
            for action in ("open", "close"):
                trig = getattr(valve, action)
                if trig.event != kind or trig.branch != branch:
                    continue
                if kind == "level":
                    path, rising = level
                    if path != f"valves.{valve.name}.{action}.level":
                        continue
                    if trig.direction == "rising" and not rising or trig.direction == "falling" and rising:
                        continue
                is_open = u[k] > 0.5
                if (action == "open") == is_open:
                    continue  # already in the requested state
                delay = self.engine.param_value(f"valves.{valve.name}.{action}.delay", self.p)
                pending.append((t + delay, k, action))

    def _apply(self, k: int, action: str, t: float, pending: list[tuple[float, int, str]], u: np.ndarray,
               events: list[Event], y: np.ndarray) -> None:
        valve = self._valves[k]
        want = 1.0 if action == "open" else 0.0
        if u[k] == want:
            return
        u[k] = want
        events.append(Event(t, f"valve_{action}", valve.name, y[: self.nx].copy()))
        if action == "open" and valve.close.event == "opened":
            delay = self.engine.param_value(f"valves.{valve.name}.close.delay", self.p)
            pending.append((t + delay, k, "close"))

    def _last_stroke(self, events: list[Event]) -> float | None:
        """Stroke (m) of the Poincare branch over its last cycle, from its top and bottom events."""
        ci, bi = self.engine.branch_slots[self._section_branch]
        ix = self.engine.state_index(f"{self.engine.config.columns[ci].name}.x")
        scale = self.engine.x_scale[ix]
        tops = [e.x[ix] for e in events if e.kind == "top" and e.label == self._section_branch][-1:]
        bottoms = [e.x[ix] for e in events if e.kind == "bottom" and e.label == self._section_branch][-1:]
        if not tops or not bottoms:
            return None
        return abs(tops[0] - bottoms[0]) * scale


def simulate(engine: Engine, t_end: float | None = None, until_periodic: bool = False,
             p: np.ndarray | None = None, **kwargs) -> SimulationResult:
    """Convenience wrapper: ``Simulator(engine, p).run(...)``."""
    return Simulator(engine, p).run(t_end=t_end, until_periodic=until_periodic, **kwargs)
