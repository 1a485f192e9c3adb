"""The simulator: the run loop over the parts, and what each crossing does to the discrete modes."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..model import Engine
from .actions import TimedActions
from .buffered import BufferedFunction
from .crossing import CrossingLocator, RootSigns
from .periodicity import PeriodicityMonitor, Stop
from .results import Boundary, Event, Observation, Observer, SimulationError, SimulationResult
from .stepping import Stepper


class Simulator:
    """Integrates an :class:`Engine` with events.  Build once per engine; ``run`` as often as needed.

    The integration runs in CasADi's CVODES (BDF, exact Jacobian, compiled) in chunks of ``chunk``
    output steps per call (:mod:`.stepping`); the root functions are checked at every output point, and
    a crossing is located on exact integrations from the last output point before it, to within
    ``event_tolerance`` (:mod:`.crossing`), so that the state at an event is an integrated state, not an
    interpolated one.  Crossings that happen twice within one output step are not seen: keep
    ``output_step`` well below the shortest valve window.

    Options beyond the engine's ``simulation`` settings (``rtol``, ``atol``): ``event_tolerance`` (s,
    default 1e-12) to which events are located; ``bookkeeping=False`` leaves out the bookkeeping integrals
    (``Engine.rate_signals``: 10 states instead of 25 on the U-engine, ~20 % faster; no cycle
    summary or balances then); ``chunk`` output steps per CVODES call (default ``CHUNK``).  The
    periodic-steady-state warm-up uses a lean simulator (``pss.warmup_simulator``) with these.
    The parameter values ``p`` may be replaced between runs (``sim.p = ...``).
    """

    CHUNK = 8

    def __init__(self, engine: Engine, p: np.ndarray | None = None, rtol: float | None = None,
                 atol: float | None = None, max_step: float | None = None, event_tolerance: float = 1e-12,
                 bookkeeping: bool = True, chunk: int | None = None) -> None:
        self.engine = engine
        sim = engine.config.simulation
        self.p = engine.p_values.copy() if p is None else np.asarray(p, dtype=float)
        self.rtol = sim.rtol if rtol is None else rtol
        self.atol = sim.atol if atol is None else atol
        self._stepper = Stepper(engine, self.rtol, self.atol, bookkeeping, self.CHUNK if chunk is None else chunk)
        self.CHUNK = self._stepper.chunk
        self.nx, self.nq = self._stepper.nx, self._stepper.nq
        self._locator = CrossingLocator(engine, self._stepper, event_tolerance)
        self._out = BufferedFunction(engine.outputs)
        self.root_info = engine.root_info
        self._drive_idx = [engine.output_index(f"{c.name}.F_drive") for c in engine.config.columns]
        self._layout = engine.layout
        self._nc = self._layout.n_columns
        self._col_names = [c.name for c in engine.config.columns]
        self._dry_paths = [f"columns.{c}.friction.dry_force" for c in self._col_names]
        self._v_index = [engine.state_index(f"{c}.v") for c in self._col_names]

    @property
    def event_tolerance(self) -> float:
        """s: events are located to within this (times max(1, t))."""
        return self._locator.event_tolerance

    @property
    def n_calls(self) -> int:
        """CVODES calls of the last run (with ``advance_on_grid`` calls since)."""
        return self._stepper.n_calls

    # ---------------------------------------------------------------------------------------------
    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        x0 = np.asarray(self.engine.initial_state(self.p)).ravel()
        return x0, self.consistent_modes(x0, self.engine.default_modes())

    def consistent_modes(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Modes consistent with state ``x``: check-valve regimes from their lift, and for a column at rest
        the dry-friction direction of the motion it is about to start (sign of the driving force)."""
        u = np.asarray(u, dtype=float).copy()
        g = self._locator.roots(x, u, self.p)  # (reads the first nx entries)
        for i, info in enumerate(self.root_info):
            if info.kind == "check" and info.threshold == 0:
                lift = g[i]
                u[self._layout.check_of(info.valve)] = 0.0 if lift < 0 else (1.0 if lift < 1 else 2.0)
        y = self._out(x, u, self.p)
        for c in range(self._nc):
            if x[self._v_index[c]] == 0.0:
                drive = y[self._drive_idx[c]]
                if drive != 0.0:
                    u[self._layout.direction_of(c)] = math.copysign(1.0, drive)
        return u

    def advance_on_grid(self, y: np.ndarray, u: np.ndarray, tau: float, t: float, grid: np.ndarray) -> np.ndarray:
        """States at the times t + tau * grid (grid: increasing fractions in (0, 1]) in one CVODES call with
        modes ``u``; shape (len(grid), ny)."""
        return self._stepper.integrate(grid, y, u, tau, t, self.p)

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
        observer: Observer | None = None,
    ) -> SimulationResult:
        """Integrate from ``x0`` (scaled; default the engine's initial state).

        With ``until_periodic`` the run stops once the state at the Poincare section has converged
        (:mod:`.periodicity`), after ``max_cycles`` sections, when the stroke has fallen below
        ``min_stroke`` or no section is crossed for ``section_timeout`` seconds (status ``no_cycle``).
        Otherwise it stops at ``t_end``.  ``keep_cycles`` keeps only the samples of the last cycles
        (default: all samples for ``t_end`` runs, the last 5 cycles for ``until_periodic``).
        ``start_on_section``: ``x0`` lies on the Poincare section (the state of an earlier run's section,
        or an extrapolation of such states), so t = 0 is recorded as a section and one cycle takes one
        period instead of two.  A valve action pending at that section in the earlier run (triggered before
        it, due after it) is not carried over: the run starts with none pending.  The shipped engines have
        none there (their delayed actions are triggered and due between two sections).

        ``progress(cycles, t, estimate)`` is called at every section crossed; ``observer`` receives an
        :class:`~flpee_opt.simulation.results.Observation` at every event and every section, as they
        happen (a run interrupted by an exception has reported every step it completed).
        """
        sim = self.engine.config.simulation
        wall0 = time.perf_counter()
        self._stepper.n_calls = 0
        p = self.p
        x, u = self._start(x0, u0)
        if until_periodic:
            t_end = max_time or math.inf
            keep_cycles = 5 if keep_cycles is None else keep_cycles
        else:
            t_end = sim.t_end if t_end is None else t_end
        h = output_step or sim.output_step

        y = np.concatenate([x, np.zeros(self.nq)])
        t = 0.0
        samples = _Samples(t, y, u)
        events: list[Event] = []
        boundaries: list[Boundary] = []
        actions = TimedActions(self.engine, p, self.nx)
        monitor = PeriodicityMonitor(self.engine, until_periodic, tolerance or sim.periodic_tolerance,
                                     min_cycles or sim.min_cycles, max_cycles or sim.max_cycles, min_stroke,
                                     section_timeout, progress, observer)
        if start_on_section:
            monitor.start_on_section(x, self.nq)
            boundaries.append(Boundary(time=0.0, roots=[], timed=[], u_before=u.copy(), u_after=u.copy(),
                                       section=True, schedules=False))
        status, message = "finished", ""
        n_steps = 0
        stepper, grid = self._stepper, self._stepper.grid
        signs = RootSigns(self._locator, y, u, p)

        while t < t_end - 1e-14:
            ys, gs, tau, t_next = stepper.step(y, u, t, min(t + self.CHUNK * h, t_end, actions.next_due()), p)
            n_steps += self.CHUNK
            k, crossing = signs.scan(ys, gs, y, u, t, tau, grid)
            samples.add_chunk(t, tau, grid, ys, u, k)
            if crossing is None:
                t, y, fired, sign_before = t_next, ys[-1].copy(), [], signs.sign
            else:
                t, y, fired, sign_before = crossing.time, crossing.y, crossing.fired, crossing.sign_before
                if fired:
                    samples.add(t, y, u)
            n_events, u_before, n_pending = len(events), u.copy(), len(actions.pending)
            stop, new_section = self._on_crossings(fired, sign_before, t, y, u, events, actions, monitor)
            if stop is None:
                due = actions.apply_due(t, u, y, events)
                if fired or due:
                    boundaries.append(Boundary(
                        time=t, roots=[i for i in fired if self.root_info[i].kind != "limit"],
                        timed=[(a[3], a[4]) for a in due if a[3] < t - 1e-12], u_before=u_before, u_after=u.copy(),
                        section=new_section, schedules=len(actions.pending) > n_pending))
                    signs.after_event(y, u, fired, sign_before)
                    samples.u[-1] = u.copy()
                else:
                    signs.after_step(gs[-1] if crossing is None else self._locator.roots(y, u, p))
            if observer is not None:
                for event in events[n_events:]:
                    observer(Observation("event", event.time, monitor.cycles, event=event))
            if stop is None and new_section:
                if keep_cycles is not None and len(monitor.sections) > keep_cycles:
                    samples.keep_from(monitor.sections[-keep_cycles - 1][0])
                stop = monitor.on_section(t, events)
            elif stop is None:
                stop = monitor.without_section(t)
            if stop is not None:
                status, message = stop
                break
        if until_periodic and status == "finished":
            status = "not_converged"
            message = f"no periodic operation within t = {t:.4g} s"
        if status == "finished":
            message = f"reached t_end = {t:.6g} s"

        y_arr = np.array(samples.y)
        return SimulationResult(
            engine=self.engine, p=p.copy(), t=np.array(samples.t), x=y_arr[:, : self.nx], u=np.array(samples.u),
            q=y_arr[:, self.nx:], events=events, sections=monitor.sections, status=status, message=message,
            wall_time_s=time.perf_counter() - wall0, n_steps=n_steps, convergence=monitor.convergence,
            boundaries=boundaries, x_final=y[: self.nx].copy(), u_final=u.copy(), q_final=y[self.nx:].copy(),
            t_final=t, x_initial=x.copy(),
        )

    # ---------------------------------------------------------------------------------------------
    def _start(self, x0: np.ndarray | None, u0: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """The checked initial state and its consistent modes."""
        x_init, u_init = self.initial()
        x = x_init if x0 is None else np.asarray(x0, dtype=float).copy()
        for label, given, expected in (("x0", x0, self.engine.states), ("u0", u0, self.engine.modes)):
            if given is not None and np.size(given) != len(expected):
                raise ValueError(f"{label} has {np.size(given)} entries; engine {self.engine.config.name!r} has "
                                 f"{len(expected)}: {', '.join(s if isinstance(s, str) else s.name for s in expected)}")
        u = u_init if u0 is None else self.consistent_modes(x, u0)
        g_start = self._locator.roots(np.concatenate([x, np.zeros(self.nq)]), u, self.p)
        for i, info in enumerate(self.root_info):
            if info.kind == "limit" and g_start[i] < 0:
                raise SimulationError(f"the initial state violates a physical limit: {info.message}")
        return x, u

    def _branch_event(self, column: int, velocity_sign_after: float) -> list[tuple[str, str]]:
        """(kind, branch) pairs that happen when column velocity changes sign to ``velocity_sign_after``."""
        b1, b2 = (b.name for b in self.engine.config.columns[column].branches)
        if velocity_sign_after < 0:  # branch 1 was rising: it is at its top, branch 2 at its bottom
            return [("top", b1), ("bottom", b2)]
        return [("bottom", b1), ("top", b2)]

    def _on_crossings(self, fired: list[int], sign_before: np.ndarray, t: float, y: np.ndarray, u: np.ndarray,
                      events: list[Event], actions: TimedActions,
                      monitor: PeriodicityMonitor) -> tuple[Stop | None, bool]:
        """What the roots that fired at ``t`` do: events, new modes ``u`` (in place; a column that sticks has
        its velocity set to zero in ``y``), valve triggers and the Poincare section.  Returns (the stop of a
        physical limit or None, whether a section was recorded)."""
        p = self.p
        new_section = False
        for i in fired:
            info = self.root_info[i]
            xs = y[: self.nx].copy()
            post = -sign_before[i] if sign_before[i] != 0 else 1.0
            if info.kind == "limit":
                events.append(Event(t, "limit", info.message, xs))
                return ("stopped", f"{info.message} at t = {t:.6g} s"), new_section
            if info.kind == "velocity":
                c = info.column
                for kind, branch in self._branch_event(c, post):
                    events.append(Event(t, kind, branch, xs))
                    actions.trigger(kind, branch, None, t, u)
                    if monitor.is_section(kind, branch):
                        monitor.add(t, xs, y[self.nx:].copy())
                        new_section = True
                drive = float(self._out(y[: self.nx], u, p)[self._drive_idx[c]])
                dry = self.engine.param_value(self._dry_paths[c], p)
                if dry > 0 and abs(drive) <= dry:
                    u[self._layout.stuck_of(c)] = 1.0
                    y[self._v_index[c]] = 0.0
                    events.append(Event(t, "stick", self._col_names[c], xs))
                else:
                    u[self._layout.direction_of(c)] = math.copysign(1.0, drive) if drive != 0 else post
            elif info.kind == "unstick":
                c = info.column
                drive = float(self._out(y[: self.nx], u, p)[self._drive_idx[c]])
                u[self._layout.stuck_of(c)] = 0.0
                u[self._layout.direction_of(c)] = math.copysign(1.0, drive)
                events.append(Event(t, "unstick", self._col_names[c], xs))
            elif info.kind == "check":
                idx = self._layout.check_of(info.valve)
                u[idx] = (1.0 if post > 0 else 0.0) if info.threshold == 0 else (2.0 if post > 0 else 1.0)
            elif info.kind == "level":
                rising = post > 0
                events.append(Event(t, "level", f"{info.branch}:{'rising' if rising else 'falling'}", xs))
                actions.trigger("level", info.branch, (info.level_path, rising), t, u)
        return None, new_section


class _Samples:
    """The output samples of a run: times, augmented states, modes."""

    def __init__(self, t: float, y: np.ndarray, u: np.ndarray) -> None:
        self.t: list[float] = [t]
        self.y: list[np.ndarray] = [y.copy()]
        self.u: list[np.ndarray] = [u.copy()]

    def add(self, t: float, y: np.ndarray, u: np.ndarray) -> None:
        self.t.append(t)
        self.y.append(y.copy())
        self.u.append(u.copy())

    def add_chunk(self, t: float, tau: float, grid: np.ndarray, ys: np.ndarray, u: np.ndarray, n: int) -> None:
        """The first ``n`` points t + tau * grid of a chunk (states ``ys``), with modes ``u``."""
        for k in range(n):
            self.add(t + tau * grid[k], ys[k], u)

    def keep_from(self, t_keep: float) -> None:
        """Drop the samples before ``t_keep``."""
        first = next(j for j, tt in enumerate(self.t) if tt >= t_keep - 1e-12)
        if first > 0:
            del self.t[:first], self.y[:first], self.u[:first]


def simulate(engine: Engine, t_end: float | None = None, until_periodic: bool = False,
             p: np.ndarray | None = None, **kwargs) -> SimulationResult:
    """Convenience wrapper: ``Simulator(engine, p).run(...)``."""
    return Simulator(engine, p).run(t_end=t_end, until_periodic=until_periodic, **kwargs)
