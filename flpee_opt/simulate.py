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
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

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
class Boundary:
    """A moment where the discrete modes change or a valve action is scheduled, with its causes.

    ``roots``: indices of the root functions that crossed zero (``Engine.root_info``); ``timed``:
    (trigger time, delay parameter path) of valve actions that fell due after a delay."""

    time: float
    roots: list[int]
    timed: list[tuple[float, str]]
    u_before: np.ndarray
    u_after: np.ndarray
    section: bool
    schedules: bool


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
    boundaries: list[Boundary] = field(default_factory=list)  # mode changes and their causes
    x_final: np.ndarray | None = None
    u_final: np.ndarray | None = None
    q_final: np.ndarray | None = None
    t_final: float = 0.0
    x_initial: np.ndarray | None = None

    @property
    def converged(self) -> bool:
        return self.status == "periodic"

    @property
    def cycles(self) -> int:
        return max(len(self.sections) - 1, 0)

    def states_si(self) -> np.ndarray:
        """States at the samples in SI units, shape (n, nx)."""
        return self.x * self.engine.x_scale

    def output_array(self) -> np.ndarray:
        """All named outputs (``engine.output_signals``) at the samples, SI, shape (n, ny)."""
        if len(self.t) == 0:
            return np.zeros((0, len(self.engine.output_signals)))
        fn = self.engine.outputs.map(len(self.t))
        return np.asarray(fn(self.x.T, self.u.T, self.p)).T

    def frame(self):
        """pandas DataFrame: ``time_s`` then every output, columns named ``name[unit]``."""
        import pandas as pd

        data = {"time_s": self.t}
        values = self.output_array()
        for k, sig in enumerate(self.engine.output_signals):
            data[sig.label] = values[:, k]
        return pd.DataFrame(data)

    def output(self, name: str) -> np.ndarray:
        """One output (SI) at the samples, e.g. ``result.output("tank.p")``."""
        return self.output_array()[:, self.engine.output_index(name)]


class Simulator:
    """Integrates an :class:`Engine` with events.  Build once per engine; ``run`` as often as needed.

    The integration runs in CasADi's CVODES (BDF, exact Jacobian, compiled), one call per output step
    ``output_step``; root functions are checked at every output point and a crossing is located by
    the Illinois method on exact integrations from the last output point, so that the state at an
    event is an integrated state, not an interpolated one.  Crossings that happen twice within one
    output step are not seen: keep ``output_step`` well below the shortest valve window.

    Options beyond the engine's ``simulation`` settings (``rtol``, ``atol``): ``event_tolerance`` (s,
    default 1e-12) to which events are located; ``bookkeeping=False`` leaves out the bookkeeping integrals
    (``Engine.rate_signals``: 10 states instead of 25 on the U-engine, ~20 % faster; no cycle
    summary or balances then); ``chunk`` output steps per CVODES call (default ``CHUNK``).  The
    periodic-steady-state warm-up uses a lean simulator (``pss.warmup_simulator``) with these.
    """

    CHUNK = 8
    REARM = 1e-9

    def __init__(self, engine: Engine, p: np.ndarray | None = None, rtol: float | None = None,
                 atol: float | None = None, max_step: float | None = None, event_tolerance: float = 1e-12,
                 bookkeeping: bool = True, chunk: int | None = None) -> None:
        self.engine = engine
        self.event_tolerance = event_tolerance  # s: events are located to within this (times max(1, t))
        sim = engine.config.simulation
        self.p = engine.p_values.copy() if p is None else np.asarray(p, dtype=float)
        self.rtol = sim.rtol if rtol is None else rtol
        self.atol = sim.atol if atol is None else atol
        nx, nq = engine.x.numel(), len(engine.rate_signals) if bookkeeping else 0
        self.nx, self.nq = nx, nq
        y = ca.SX.sym("y", nx + nq)
        tau = ca.SX.sym("tau")
        xs = y[:nx]
        f_aug = engine.rhs(xs, engine.u, engine.p)
        if bookkeeping:
            f_aug = ca.vertcat(f_aug, engine.rates(xs, engine.u, engine.p))
        params = ca.vertcat(tau, engine.u, engine.p)
        # no CasADi warning per non-finite right-hand side (a trial design or a Newton trial state beyond a
        # physical limit): the failure reaches the caller as a SimulationError with its message
        opts = {"abstol": self.atol, "reltol": self.rtol, "max_num_steps": 200000, "disable_internal_warnings": True,
                "show_eval_warnings": False}
        # dy/ds = tau f(y), s in [0, 1]: one integrator serves every step length tau
        dae = {"x": y, "p": params, "ode": tau * f_aug}
        self._dae, self._opts = dae, opts
        self._integrators: dict[tuple[float, ...], ca.Function] = {}
        # a chunk of CHUNK output steps in one call, without restarting the integrator at each step
        if chunk is not None:
            if chunk < 1:
                raise ValueError(f"chunk = {chunk}: the output steps per integrator call must be >= 1")
            self.CHUNK = int(chunk)
        self._chunk_grid = np.linspace(0.0, 1.0, self.CHUNK + 1)[1:]
        self._g_chunk = engine.roots.map(self.CHUNK)
        self._g = engine.roots
        g_expr = engine.roots(engine.x, engine.u, engine.p)
        rhs_expr = engine.rhs(engine.x, engine.u, engine.p)
        self._gdot_fn = ca.Function("roots_dot", [engine.x, engine.u, engine.p], [ca.jtimes(g_expr, engine.x, rhs_expr)])
        self._out = engine.outputs
        self.root_info = engine.root_info
        self._drive_idx = [engine.output_index(f"{c.name}.F_drive") for c in engine.config.columns]
        self._valves = engine.controlled_valves
        self._layout = engine.layout
        self._nc = self._layout.n_columns
        self._section_branch = engine.config.poincare_branch
        self._section_kind = engine.config.simulation.poincare.event
        self._col_names = [c.name for c in engine.config.columns]
        self._dry_paths = [f"columns.{c}.friction.dry_force" for c in self._col_names]
        self._v_index = [engine.state_index(f"{c}.v") for c in self._col_names]
        self._is_limit = np.array([info.kind == "limit" for info in self.root_info], dtype=bool)
        self.n_calls = 0

    # ---------------------------------------------------------------------------------------------
    def _branch_event(self, column: int, velocity_sign_after: float) -> list[tuple[str, str]]:
        """(kind, branch) pairs that happen when column velocity changes sign to ``velocity_sign_after``."""
        b1, b2 = (b.name for b in self.engine.config.columns[column].branches)
        if velocity_sign_after < 0:  # branch 1 was rising: it is at its top, branch 2 at its bottom
            return [("top", b1), ("bottom", b2)]
        return [("bottom", b1), ("top", b2)]

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        x0 = np.asarray(self.engine.initial_state(self.p)).ravel()
        return x0, self.consistent_modes(x0, self.engine.default_modes())

    def consistent_modes(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Modes consistent with state ``x``: check-valve regimes from their lift, and for a column at rest
        the dry-friction direction of the motion it is about to start (sign of the driving force)."""
        u = np.asarray(u, dtype=float).copy()
        g = np.asarray(self._g(x, u, self.p)).ravel()
        for i, info in enumerate(self.root_info):
            if info.kind == "check" and info.threshold == 0:
                lift = g[i]
                u[self._layout.check_of(info.valve)] = 0.0 if lift < 0 else (1.0 if lift < 1 else 2.0)
        y = np.asarray(self._out(x, u, self.p)).ravel()
        for c in range(self._nc):
            if x[self._v_index[c]] == 0.0:
                drive = y[self._drive_idx[c]]
                if drive != 0.0:
                    u[self._layout.direction_of(c)] = math.copysign(1.0, drive)
        return u

    def _integrator(self, grid) -> ca.Function:
        """The time-scaled CVODES integrator with output at the fractions ``grid`` of each call's length
        (built once per grid and kept): dy/ds = tau f(y), s in [0, 1], so one integrator serves every tau."""
        key = tuple(float(g) for g in grid)
        integrator = self._integrators.get(key)
        if integrator is None:
            integrator = ca.integrator(f"cvodes_grid{len(self._integrators)}", "cvodes", self._dae, 0.0, list(key),
                                       self._opts)
            self._integrators[key] = integrator
        return integrator

    def _integrate(self, grid, y: np.ndarray, u: np.ndarray, tau: float, t: float) -> np.ndarray:
        """States at t + tau * grid, shape (len(grid), ny), in one CVODES call with modes ``u``; a solver
        failure or a non-finite state becomes a SimulationError naming the time."""
        self.n_calls += 1
        try:
            out = self._integrator(grid)(x0=y, p=np.concatenate([[tau], u, self.p]))
        except RuntimeError as exc:
            raise SimulationError(
                f"CVODES failed between t = {t:.6g} s and {t + tau:.6g} s: {str(exc).splitlines()[-1]} "
                "(hint: a chamber may be emptying or a valve too large for its volume; try a smaller "
                "output_step or check the parameters)"
            ) from None
        ys = np.asarray(out["xf"]).T
        finite = np.all(np.isfinite(ys), axis=1)
        if not np.all(finite):
            bad = int(np.argmin(finite))
            raise SimulationError(f"non-finite state near t = {t + tau * grid[bad]:.6g} s "
                                  "(check the model's parameters)")
        return ys

    def _advance(self, y: np.ndarray, u: np.ndarray, tau: float, t: float) -> np.ndarray:
        """Exact integration of the augmented state over ``tau`` seconds with modes ``u``."""
        return self._integrate((1.0,), y, u, tau, t)[-1]

    def advance_on_grid(self, y: np.ndarray, u: np.ndarray, tau: float, t: float, grid: np.ndarray) -> np.ndarray:
        """States at the times t + tau * grid (grid: increasing fractions in (0, 1]) in one CVODES call with
        modes ``u``; shape (len(grid), ny)."""
        return self._integrate(grid, y, u, tau, t)

    def _advance_chunk(self, y: np.ndarray, u: np.ndarray, tau: float, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Integrate over ``tau`` seconds, returning the states at CHUNK equally spaced points and the
        root functions there, shapes (CHUNK, ny) and (CHUNK, ng)."""
        ys = self._integrate(self._chunk_grid, y, u, tau, t)
        gs = np.asarray(self._g_chunk(ys[:, : self.nx].T, u, self.p))
        return ys, gs.T

    def _gdot(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Time derivatives of the root functions along the flow (1/s)."""
        return np.asarray(self._gdot_fn(y[: self.nx], u, self.p)).ravel()

    def _roots(self, y: np.ndarray, u: np.ndarray) -> np.ndarray:
        return np.asarray(self._g(y[: self.nx], u, self.p)).ravel()

    def _relevant(self, u: np.ndarray) -> np.ndarray:
        mask = np.ones(len(self.root_info), dtype=bool)
        for i, info in enumerate(self.root_info):
            if info.kind == "velocity":
                mask[i] = u[self._layout.stuck_of(info.column)] < 0.5
            elif info.kind == "unstick":
                mask[i] = u[self._layout.stuck_of(info.column)] > 0.5
        return mask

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
        keep_cycles: int | None = None,
        progress: Callable[[int, float, float], None] | None = None,
        max_time: float | None = None,
        min_stroke: float = 1e-4,
        section_timeout: float = 5.0,
        start_on_section: bool = False,
    ) -> SimulationResult:
        """Integrate from ``x0`` (scaled; default the engine's initial state).

        With ``until_periodic`` the run stops once the state at the Poincare section has converged
        (see module docstring), after ``max_cycles`` sections, when the stroke has fallen below
        ``min_stroke`` or no section is crossed for ``section_timeout`` seconds (status ``no_cycle``).
        Otherwise it stops at ``t_end``.  ``keep_cycles`` keeps only the samples of the last cycles
        (default: all samples for ``t_end`` runs, the last 5 cycles for ``until_periodic``).
        ``start_on_section``: ``x0`` lies on the Poincare section (the state of an earlier run's section,
        or an extrapolation of such states), so t = 0 is recorded as a section and one cycle takes one
        period instead of two.  A valve action pending at that section in the earlier run (triggered before
        it, due after it) is not carried over: the run starts with none pending.  The shipped engines have
        none there (their delayed actions are triggered and due between two sections).
        """
        sim = self.engine.config.simulation
        wall0 = time.perf_counter()
        self.n_calls = 0
        p = self.p
        x_init, u_init = self.initial()
        x = x_init if x0 is None else np.asarray(x0, dtype=float).copy()
        for label, given, expected in (("x0", x0, self.engine.states), ("u0", u0, self.engine.modes)):
            if given is not None and np.size(given) != len(expected):
                raise ValueError(f"{label} has {np.size(given)} entries; engine {self.engine.config.name!r} has "
                                 f"{len(expected)}: {', '.join(s if isinstance(s, str) else s.name for s in expected)}")
        u = u_init if u0 is None else self.consistent_modes(x, u0)
        g_start = self._roots(np.concatenate([x, np.zeros(self.nq)]), u)
        for i, info in enumerate(self.root_info):
            if info.kind == "limit" and g_start[i] < 0:
                raise SimulationError(f"the initial state violates a physical limit: {info.message}")
        if until_periodic:
            t_end = max_time or math.inf
            keep_cycles = 5 if keep_cycles is None else keep_cycles
        else:
            t_end = sim.t_end if t_end is None else t_end
        max_cycles = max_cycles or sim.max_cycles
        min_cycles = min_cycles or sim.min_cycles
        tol = tolerance or sim.periodic_tolerance
        h = output_step or sim.output_step

        y = np.concatenate([x, np.zeros(self.nq)])
        t = 0.0
        samples_t: list[float] = [0.0]
        samples_y: list[np.ndarray] = [y.copy()]
        samples_u: list[np.ndarray] = [u.copy()]
        events: list[Event] = []
        sections: list[tuple[float, np.ndarray, np.ndarray]] = []
        convergence: list[float] = []
        pending: list[tuple] = []  # (due time, valve index, action, trigger time, delay path)
        boundaries: list[Boundary] = []
        if start_on_section:
            if self._section_branch is None:
                raise ValueError("start_on_section: the engine has no Poincare section branch")
            sections.append((0.0, x.copy(), np.zeros(self.nq)))
            boundaries.append(Boundary(time=0.0, roots=[], timed=[], u_before=u.copy(), u_after=u.copy(),
                                       section=True, schedules=False))
        status, message = "finished", ""
        diffs: list[float] = []
        good_streak = 0
        n_steps = 0
        g_sign = self._post_signs(self._roots(y, u), [], np.zeros(0), u)
        # a root that has just fired is disarmed until it moves REARM away from zero, so that a root
        # lying on zero right after its event (value ~1e-12) cannot chatter (Zeno) at the same instant
        armed = np.ones(len(self.root_info), dtype=bool)

        while t < t_end - 1e-14:
            t_next = min(t + self.CHUNK * h, t_end, *(a[0] for a in pending)) if pending else min(
                t + self.CHUNK * h, t_end)
            tau = t_next - t
            for attempt in range(4):
                try:
                    ys, gs = self._advance_chunk(y, u, tau, t)
                    break
                except SimulationError:
                    # CVODES failed inside the chunk: typically the modes became invalid past an event that
                    # lies in the chunk (a check valve still open after its flow reversed, a chamber
                    # emptying); a shorter chunk sees the event before the failure
                    if attempt == 3:
                        raise
                    tau /= 8.0
                    t_next = t + tau
            n_steps += self.CHUNK
            mask = self._relevant(u)
            fired: list[int] = []
            sign_before = g_sign.copy()
            for k in range(self.CHUNK):
                armed |= np.abs(gs[k]) > self.REARM
                # a crossing is a strict change of sign (a root resting exactly on zero has not crossed)
                crossed = np.where(mask & armed & (gs[k] * g_sign < 0) & ~(self._is_limit & (g_sign < 0)))[0]
                if crossed.size:
                    t_k0 = t + tau * (self._chunk_grid[k - 1] if k > 0 else 0.0)
                    y_k0 = ys[k - 1] if k > 0 else y
                    step = tau * (self._chunk_grid[k] - (self._chunk_grid[k - 1] if k > 0 else 0.0))
                    sign_before = g_sign.copy()
                    tau_ev, y_ev, fired = self._locate(y_k0, u, step, t_k0, crossed, g_sign, ys[k])
                    t, y = t_k0 + tau_ev, y_ev
                    g_new = self._roots(y, u)
                    break
                samples_t.append(t + tau * self._chunk_grid[k])
                samples_y.append(ys[k].copy())
                samples_u.append(u.copy())
                g_sign = np.where(armed & (gs[k] != 0), np.sign(gs[k]), g_sign)
            else:
                t, y = t_next, ys[-1].copy()
                g_new = gs[-1]
            if fired:
                samples_t.append(t)
                samples_y.append(y.copy())
                samples_u.append(u.copy())

            # ---- handle crossings -------------------------------------------------------------
            u_before = u.copy()
            n_pending_before = len(pending)
            stop = False
            new_section = False
            for i in fired:
                info = self.root_info[i]
                xs = y[: self.nx].copy()
                post = -sign_before[i] if sign_before[i] != 0 else 1.0
                if info.kind == "limit":
                    status, message = "stopped", f"{info.message} at t = {t:.6g} s"
                    events.append(Event(t, "limit", info.message, xs))
                    stop = True
                    break
                if info.kind == "velocity":
                    c = info.column
                    for kind, branch in self._branch_event(c, post):
                        events.append(Event(t, kind, branch, xs))
                        self._trigger(kind, branch, None, t, pending, u)
                        if kind == self._section_kind and branch == self._section_branch:
                            sections.append((t, xs, y[self.nx:].copy()))
                            new_section = True
                    drive = float(np.asarray(self._out(y[: self.nx], u, p)).ravel()[self._drive_idx[c]])
                    dry = self.engine.param_value(self._dry_paths[c], p)
                    if dry > 0 and abs(drive) <= dry:
                        u[self._layout.stuck_of(c)] = 1.0
                        y[self._v_index[c]] = 0.0
                        events.append(Event(t, "stick", self._col_names[c], xs))
                    else:
                        u[self._layout.direction_of(c)] = math.copysign(1.0, drive) if drive != 0 else post
                elif info.kind == "unstick":
                    c = info.column
                    drive = float(np.asarray(self._out(y[: self.nx], u, p)).ravel()[self._drive_idx[c]])
                    u[self._layout.stuck_of(c)] = 0.0
                    u[self._layout.direction_of(c)] = math.copysign(1.0, drive)
                    events.append(Event(t, "unstick", self._col_names[c], xs))
                elif info.kind == "check":
                    idx = self._layout.check_of(info.valve)
                    u[idx] = (1.0 if post > 0 else 0.0) if info.threshold == 0 else (2.0 if post > 0 else 1.0)
                elif info.kind == "level":
                    rising = post > 0
                    events.append(Event(t, "level", f"{info.branch}:{'rising' if rising else 'falling'}", xs))
                    self._trigger("level", info.branch, (info.level_path, rising), t, pending, u)
            if stop:
                break

            # ---- timed valve actions ----------------------------------------------------------------
            due = sorted(a for a in pending if a[0] <= t + 1e-12)
            if due:
                pending[:] = [a for a in pending if a[0] > t + 1e-12]
                for _, k, action, _, _ in due:
                    self._apply(k, action, t, pending, u, events, y)
            if fired or due:
                acting = [i for i in fired if self.root_info[i].kind != "limit"]
                boundaries.append(Boundary(
                    time=t, roots=acting, timed=[(a[3], a[4]) for a in due if a[3] < t - 1e-12],
                    u_before=u_before, u_after=u.copy(), section=new_section,
                    schedules=len(pending) > n_pending_before))
            if fired or due:
                new_sign = self._post_signs(self._roots(y, u), fired, sign_before, u)
                new_sign[~armed] = g_sign[~armed]  # disarmed roots sit on zero: keep their post-event sign
                g_sign = new_sign
                armed[fired] = False
                samples_u[-1] = u.copy()
            else:
                g_sign = np.where(armed & (g_new != 0), np.sign(g_new), g_sign)

            # ---- sections: sample buffer, progress, periodicity -------------------------------------
            if not new_section:
                if until_periodic and sections and t - sections[-1][0] > section_timeout:
                    status = "no_cycle"
                    message = (f"no self-sustained cycle: no Poincare section for {section_timeout:g} s "
                               f"(t = {t:.4g} s; the engine has stopped)")
                    break
                if until_periodic and not sections and t > 2 * section_timeout:
                    status = "no_cycle"
                    message = f"no self-sustained cycle: no Poincare section within t = {t:.4g} s"
                    break
                continue
            n = len(sections)
            if keep_cycles is not None and n > keep_cycles:
                t_keep = sections[-keep_cycles - 1][0]
                first = next(j for j, tt in enumerate(samples_t) if tt >= t_keep - 1e-12)
                if first > 0:
                    del samples_t[:first], samples_y[:first], samples_u[:first]
            if n >= 2:
                d = float(np.max(np.abs(sections[-1][1] - sections[-2][1])))
                diffs.append(d)
                estimate = math.inf
                if len(diffs) >= 3:
                    ratios = [diffs[-j] / diffs[-j - 1] for j in (1, 2) if diffs[-j - 1] > 0]
                    rho = max(ratios) if ratios else 0.0
                    estimate = max(d * rho / (1.0 - rho), d) if rho < 0.999 else math.inf
                convergence.append(estimate)
            if progress is not None:
                progress(n - 1, t, convergence[-1] if convergence else math.nan)
            if until_periodic and n >= 2:
                stroke = self._last_stroke(events)
                if stroke is not None and stroke < min_stroke and n > 3:
                    status = "no_cycle"
                    message = (f"no self-sustained cycle: the stroke fell to {stroke:.3g} m after {n - 1} "
                               f"cycles (t = {t:.4g} s)")
                    break
                good_streak = good_streak + 1 if convergence[-1] < tol else 0
                if good_streak >= 3 and n - 1 >= min_cycles:
                    status = "periodic"
                    message = f"periodic after {n - 1} cycles (estimated distance to the cycle {convergence[-1]:.2e})"
                    break
                if n - 1 >= max_cycles:
                    status = "not_converged"
                    message = (f"not periodic after {n - 1} cycles: estimated distance to the cycle "
                               f"{convergence[-1]:.2e} > tolerance {tol:.1e}")
                    break
        if until_periodic and status == "finished":
            status = "not_converged"
            message = f"no periodic operation within t = {t:.4g} s"
        if status == "finished":
            message = f"reached t_end = {t:.6g} s"

        y_arr = np.array(samples_y)
        return SimulationResult(
            engine=self.engine,
            p=p.copy(),
            t=np.array(samples_t),
            x=y_arr[:, : self.nx],
            u=np.array(samples_u),
            q=y_arr[:, self.nx:],
            events=events,
            sections=sections,
            status=status,
            message=message,
            wall_time_s=time.perf_counter() - wall0,
            n_steps=n_steps,
            convergence=convergence,
            boundaries=boundaries,
            x_final=y[: self.nx].copy(),
            u_final=u.copy(),
            q_final=y[self.nx:].copy(),
            t_final=t,
            x_initial=x.copy(),
        )

    # ---------------------------------------------------------------------------------------------
    def _locate(self, y0: np.ndarray, u: np.ndarray, tau: float, t0: float, crossed: np.ndarray,
                g_sign: np.ndarray, y_end: np.ndarray | None = None) -> tuple[float, np.ndarray, list[int]]:
        """Earliest crossing among ``crossed`` within (0, tau] after state ``y0`` at ``t0``.

        Safeguarded Newton on exact integrations from ``y0``, with dg/dt = grad(g) . f from CasADi,
        started from the root of the cubic Hermite interpolant of g on the step; the bracket is kept,
        so it never fails.  The returned state lies just past the crossing (the root function has its new
        sign), within ``event_tolerance`` (default 1e-12 s) of it.  Returns (time offset, state, indices of the roots that fired).
        """
        tol = self.event_tolerance * max(1.0, abs(t0))
        g0 = self._roots(y0, u)
        d0 = self._gdot(y0, u)
        best_tau, best_y = tau, y_end
        for i in crossed:
            pre = g_sign[i]
            lo, hi = 0.0, best_tau
            y_hi = self._advance(y0, u, hi, t0) if best_y is None else best_y
            g_hi = self._roots(y_hi, u)[i]
            if g_hi * pre >= 0:
                continue  # crosses later than the earliest one found so far
            d_hi = self._gdot(y_hi, u)[i]
            x = _hermite_root(g0[i], d0[i] * hi, g_hi, d_hi * hi) * hi
            if not lo < x < hi:
                x = hi * g0[i] / (g0[i] - g_hi) if g0[i] != g_hi else 0.5 * hi
            for _ in range(40):
                y_x = self._advance(y0, u, x, t0)
                g_x = self._roots(y_x, u)[i]
                on_pre = g_x * pre >= 0
                if on_pre:
                    lo = x
                else:
                    hi, y_hi = x, y_x
                if hi - lo <= 2 * tol:
                    break
                d_x = self._gdot(y_x, u)[i]
                nxt = x - g_x / d_x if d_x != 0 else 0.5 * (lo + hi)
                if not on_pre and x - nxt <= tol:
                    break  # x is past the crossing, within tol of it
                if on_pre:
                    nxt += tol  # aim just past the crossing
                if not lo < nxt < hi:
                    nxt = 0.5 * (lo + hi)
                x = nxt
            best_tau, best_y = hi, y_hi
        if best_y is None:
            best_y = self._advance(y0, u, best_tau, t0)
        g_final = self._roots(best_y, u)
        fired = [int(i) for i in crossed if g_final[i] * g_sign[i] < 0]
        return best_tau, best_y, fired

    def _post_signs(self, g: np.ndarray, fired: list[int], sign_before: np.ndarray,
                    u: np.ndarray) -> np.ndarray:
        """Signs of the root functions after an event: a root that just fired has the sign opposite to
        the one it had before (its value is ~0 and unreliable); a velocity root of a column that just broke
        loose takes the direction of its motion."""
        signs = np.sign(g)
        for i in fired:
            signs[i] = -sign_before[i] if sign_before[i] != 0 else 1.0
        for i, info in enumerate(self.root_info):
            if info.kind == "velocity" and (signs[i] == 0 or (u[self._layout.stuck_of(info.column)] > 0.5)):
                signs[i] = u[self._layout.direction_of(info.column)] or 1.0
            elif signs[i] == 0:
                signs[i] = 1.0
        return signs

    def _trigger(self, kind: str, branch: str, level: tuple[str, bool] | None, t: float,
                 pending: list[tuple], u: np.ndarray) -> None:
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
                pending.append((t + delay, k, action, t, f"valves.{valve.name}.{action}.delay"))

    def _apply(self, k: int, action: str, t: float, pending: list[tuple], u: np.ndarray,
               events: list[Event], y: np.ndarray) -> None:
        valve = self._valves[k]
        want = 1.0 if action == "open" else 0.0
        if u[k] == want:
            return
        u[k] = want
        events.append(Event(t, f"valve_{action}", valve.name, y[: self.nx].copy()))
        if action == "open" and valve.close.event == "opened":
            delay = self.engine.param_value(f"valves.{valve.name}.close.delay", self.p)
            pending.append((t + delay, k, "close", t, f"valves.{valve.name}.close.delay"))

    def _last_stroke(self, events: list[Event]) -> float | None:
        """Stroke (m) of the Poincare branch over its last cycle, from its top and bottom events."""
        if self._section_branch is None:
            return None
        ci, _ = self.engine.branch_slots[self._section_branch]
        ix = self.engine.state_index(f"{self._col_names[ci]}.x")
        scale = self.engine.x_scale[ix]
        tops = [e.x[ix] for e in events[-20:] if e.kind == "top" and e.label == self._section_branch][-1:]
        bottoms = [e.x[ix] for e in events[-20:] if e.kind == "bottom" and e.label == self._section_branch][-1:]
        if not tops or not bottoms:
            return None
        return abs(tops[0] - bottoms[0]) * scale


def _hermite_root(g0: float, s0: float, g1: float, s1: float) -> float:
    """Root in (0, 1) of the cubic Hermite interpolant with values g0, g1 and slopes s0, s1 (per unit
    interval); -1 when there is none."""
    # p(s) = (2s^3 - 3s^2 + 1) g0 + (s^3 - 2s^2 + s) s0 + (-2s^3 + 3s^2) g1 + (s^3 - s^2) s1
    coeffs = [2 * g0 + s0 - 2 * g1 + s1, -3 * g0 - 2 * s0 + 3 * g1 - s1, s0, g0]
    roots = [r.real for r in np.roots(coeffs) if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
    return min(roots) if roots else -1.0


def simulate(engine: Engine, t_end: float | None = None, until_periodic: bool = False,
             p: np.ndarray | None = None, **kwargs) -> SimulationResult:
    """Convenience wrapper: ``Simulator(engine, p).run(...)``."""
    return Simulator(engine, p).run(t_end=t_end, until_periodic=until_periodic, **kwargs)
