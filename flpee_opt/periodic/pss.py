"""Periodic steady state of an engine: initialisation, collocation, shooting cross-check, stability, sweeps.

``periodic_steady_state(engine)``:

1. **Warm-up**: ``warmup_cycles`` (3) cycles of the time-stepping simulator (same model, same events) from
   the start, so that the fast modes decay.  The simulator is a lean one (``warmup_simulator``: no
   bookkeeping integrals, rtol 1e-5): it only makes a guess.  If the engine dies here the verdict is
   "no self-sustained cycle", with the evidence (stroke, time) in the message: a resting solution is
   never returned as a cycle.
2. **Newton step on the cycle map**: the slow modes (the buffer tank's mass and temperature, multipliers
   up to ~0.95, hundreds of cycles to settle) are solved for instead of waited for:
   x_new = x_a + (I - M)^-1 (P(x_a) - x_a), with x_a -> P(x_a) the last simulated cycle and M its
   linearised cycle map from the collocation equations on a coarse mesh (``map_newton_step``).
3. **Schedule** of the last simulated cycle (phases, modes, the events that end them).
4. **Collocation** on the event-aligned multi-phase mesh (``collocation.CollocationProblem``) from the
   exact trajectory integrated from x_new through the schedule; the square system is solved by damped
   Newton with the exact sparse Jacobian; when its first step leaves max|g| above 1e-3, Newton restarts
   from the trajectory integrated again from that iterate's start state and phase durations
   (``reintegration``).  If Newton fails, one cycle is simulated from x_new and steps 2-4 are repeated (up
   to ``map_steps``); after that the robust path takes over: a warm-up accelerated by reduced-rank
   extrapolation (RRE) of the section states, Newton then IPOPT, and last time-stepping to decide the
   verdict.
5. **Consistency** of the solution with its schedule (check-valve lifts inside their regimes, the sliding
   direction of each column, no acting level crossing inside a phase); if violated, the schedule is
   re-derived by simulating one cycle from the solution and the solve repeated.
6. **Stability**: Floquet multipliers of the cycle from the collocation equations (the linearised
   Poincare map by implicit differentiation, ``CollocationProblem.floquet``: one solve with the Jacobian
   at the solution).
7. Optionally (``shooting_check``) **shooting** (``shooting.CycleShooting``): Newton on the cycle map with
   exact CVODES sensitivities from the collocation solution (a second method), with its own multipliers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import pairwise
from typing import Any

import numpy as np

from ..model import Engine
from ..simulate import Event, SimulationError, SimulationResult, Simulator
from ..summary import cycle_summary
from .collocation import CollocationProblem, CollocationSolution
from .schedule import CycleSchedule, ScheduleError, schedule_from_simulation
from .shooting import CycleShooting, ShootingSolution


class PeriodicSolveError(RuntimeError):
    """The periodic solve failed; the message carries the solver status and a hint."""


@dataclass
class PSSOptions:
    n_intervals: int = 120
    degree: int = 3
    scheme: str = "radau"
    grading: float = 2.0
    warmup_cycles: int = 3
    # the warm-up only makes a guess: a lean simulator (no bookkeeping integrals, looser tolerances)
    warmup_rtol: float = 1e-5
    warmup_event_tolerance: float = 1e-7  # s
    map_steps: int = 3  # Newton steps on the cycle map (each followed by a collocation attempt)
    map_intervals: int = 40  # collocation intervals of the coarse mesh that linearises the cycle map
    map_tolerance: float = 2e-4  # section defect (scaled) at which the collocation solve takes over
    rre_rounds: int = 2  # reduced-rank extrapolation rounds when the map steps do not converge
    rre_tolerance: float = 1e-5  # stop extrapolating once the section state jumps less than this
    # Newton restarts from the re-integrated trajectory when its first step leaves max|g| above 1e-3
    # (``reintegration``)
    reintegrate: bool = True
    floquet: bool = True  # Floquet multipliers from the collocation equations (cheap)
    shooting_check: bool = False  # Newton shooting on the exact flow as a second method (~1-3 s more)
    min_stroke: float = 1e-3
    verbose: bool = False
    max_schedule_updates: int = 3
    fallback_cycles: int = 600  # time-stepping cycles to decide the verdict when collocation fails
    ipopt: bool = True  # IPOPT after Newton fails (up to 300 iterations: costly on a design without a cycle)
    # early death: when the collocation from a map step fails, simulate death_probe_cycles from the map
    # step's state; a stroke that keeps falling there (each cycle below the last, ending below
    # death_stroke_ratio of the warm-up's stroke) is the verdict "no self-sustained cycle" (``_dying``)
    early_death: bool = False
    death_probe_cycles: int = 4
    death_stroke_ratio: float = 0.9
    death_min_fall: float = 0.03  # relative fall of the stroke over the probed cycles
    death_confirmations: int = 2  # consecutive map steps that must show it


@dataclass
class PSSResult:
    verdict: str  # 'cycle', 'no_cycle', 'failed'
    message: str
    engine: Engine
    p: np.ndarray
    schedule: CycleSchedule | None = None
    collocation: CollocationSolution | None = None
    shooting: ShootingSolution | None = None
    cycle: SimulationResult | None = None  # the collocation cycle in the simulator's result form
    warmup: SimulationResult | None = None
    timings: dict[str, float] = field(default_factory=dict)
    warmup_cycles: int = 0
    problem: CollocationProblem | None = None
    natural: SimulationResult | None = None  # the warm-up from the engine's start (where a fallback runs on)

    def sensitivities(self):
        """d(net power, efficiency, period)/d(every parameter) at this cycle, from one solve of the
        collocation system (:func:`~flpee_opt.periodic.sensitivity.cycle_sensitivities`)."""
        from .sensitivity import cycle_sensitivities

        if self.verdict != "cycle" or self.problem is None or self.collocation is None:
            raise ValueError(f"no cycle to differentiate ({self.verdict}: {self.message})")
        return cycle_sensitivities(self.problem, self.collocation)

    @property
    def needs_fallback(self) -> bool:
        """Failed, or an unstable cycle: time-stepping has to decide (``PeriodicSolver.fallback``)."""
        return self.verdict == "failed" or (self.verdict == "cycle" and self.stable is False)

    @property
    def converged(self) -> bool:
        return self.verdict == "cycle"

    @property
    def multipliers(self) -> np.ndarray:
        """Floquet multipliers: from the collocation equations, else from shooting (empty if neither ran)."""
        if self.collocation is not None and self.collocation.multipliers.size:
            return self.collocation.multipliers
        if self.shooting is not None and self.shooting.multipliers.size:
            return self.shooting.multipliers
        return np.zeros(0)

    @property
    def spectral_radius(self) -> float | None:
        mult = self.multipliers
        return float(np.max(np.abs(mult))) if mult.size else None

    @property
    def stable(self) -> bool | None:
        radius = self.spectral_radius
        return None if radius is None else radius < 1.0

    def summary(self) -> dict[str, Any]:
        """Summary with the keys of ``flpee simulate`` plus ``solver`` and ``stability``."""
        if self.cycle is not None:
            out = cycle_summary(self.cycle)
        else:
            out = {"model": self.engine.config.name, "period_s": None, "frequency_hz": None, "net_power_w": None,
                   "heat_input_w": None, "efficiency": None, "columns": {}, "chambers": {}}
        out["status"] = self.verdict
        out["message"] = self.message
        out["converged"] = self.converged
        out["cycles"] = self.warmup_cycles
        out["wall_time_s"] = float(sum(self.timings.values()))
        col = self.collocation
        out["solver"] = {
            "method": "direct collocation, event-aligned multi-phase mesh, " + (
                "damped Newton with the exact sparse Jacobian (condensed per interval, SuperLU)" if col and col.solver == "newton" else "IPOPT"),
            "nlp_solver": col.solver if col else None,
            "status": col.status if col else None,
            "iterations": col.iterations if col else None,
            "wall_time_s": col.wall_time_s if col else None,
            "mesh": col.mesh if col else None,
            "smoothing_widths": {"pressure_Pa": float(self.engine.param_value("smoothing.pressure_width", self.p)),
                                 "velocity_m_s": float(self.engine.param_value("smoothing.velocity_width", self.p))},
            "max_collocation_defect": col.max_defect if col else None,
            "phases": self.schedule.describe(self.engine) if self.schedule else None,
            "timings_s": dict(self.timings),
            "warmup_cycles": self.warmup_cycles,
        }
        sh = self.shooting
        if sh is not None:
            out["solver"]["shooting"] = {"message": sh.message, "iterations": sh.iterations,
                                         "period_s": sh.period, "residual": sh.residual,
                                         "period_difference": (sh.period - col.period) / col.period if col else None,
                                         "max_state_difference": float(np.max(np.abs(sh.x0 - col.x0))) if col else None,
                                         "spectral_radius": sh.spectral_radius if sh.multipliers.size else None}
        mult = self.multipliers
        if mult.size:
            source = ("collocation equations (implicit differentiation)" if col is not None and col.multipliers.size
                      else "shooting (CVODES sensitivities)")
            order = np.argsort(-np.abs(mult))
            mult = mult[order]
            out["stability"] = {
                "method": source,
                "floquet_multipliers_abs": np.abs(mult).tolist(),
                "floquet_multipliers_real": mult.real.tolist(),
                "floquet_multipliers_imag": mult.imag.tolist(),
                "spectral_radius": self.spectral_radius,
                "stable": self.stable,
            }
            if not self.stable:
                out["stability"]["warning"] = ("UNSTABLE cycle: a free-piston engine cannot run on it "
                                               f"(largest |multiplier| {self.spectral_radius:.4f} >= 1)")
        return out


def rre_extrapolate(states: list[np.ndarray]) -> np.ndarray:
    """Reduced-rank extrapolation of a fixed point from iterates x_0..x_k of a contracting map:
    x* = sum g_i x_i with sum g_i = 1 minimising |sum g_i (x_{i+1} - x_i)|."""
    X = np.asarray(states)
    U = np.diff(X, axis=0)
    A = U @ U.T
    m = len(U)
    try:
        g = np.linalg.solve(A + 1e-13 * np.trace(A) * np.eye(m), np.ones(m))
    except np.linalg.LinAlgError:
        return X[-1]
    g = g / g.sum()
    return g @ X[:-1]


def _stroke(result: SimulationResult) -> float | None:
    """Smallest stroke (m) among the columns over the last cycle of a run, from its samples (which include
    the dead-centre events)."""
    if len(result.sections) < 2 or len(result.t) == 0:
        return None
    engine = result.engine
    last = result.t >= result.sections[-2][0] - 1e-12
    strokes = []
    for column in engine.config.columns:
        i = engine.state_index(f"{column.name}.x")
        x = result.x[last, i] * engine.x_scale[i]
        strokes.append(float(np.max(x) - np.min(x)))
    return min(strokes) if strokes else None


def _section_defect(run: SimulationResult) -> float:
    """max |x(section k) - x(section k-1)| over the scaled states, for the last two sections."""
    return float(np.max(np.abs(run.sections[-1][1] - run.sections[-2][1])))


def map_newton_step(engine: Engine, sim: Simulator, run: SimulationResult, p: np.ndarray, options: PSSOptions,
                    problems: dict[tuple, CollocationProblem]) -> tuple[np.ndarray, CycleSchedule]:
    """A Newton step on the cycle (Poincare) map P from the last simulated cycle x_a -> x_b = P(x_a):

        x_new = x_a + (I - M)^-1 (x_b - x_a),      M = dP/dx at x_a,

    with M the linearised map of the discretised flow through the cycle's own schedule on a coarse mesh
    of ``map_intervals`` intervals (``CollocationProblem.monodromy`` at the trajectory integrated from x_a:
    one sparse LU).  A step that would take a mass or a temperature below a fifth of its value is
    shortened.  Returns x_new and the cycle's schedule; ``problems`` caches the coarse problems by
    schedule structure."""
    schedule, x_a, _ = schedule_from_simulation(run)
    key = schedule.structure_key()
    problem = problems.get(key)
    if problem is None:
        problem = problems[key] = CollocationProblem(engine, schedule, n_intervals=options.map_intervals,
                                                     degree=options.degree, scheme=options.scheme,
                                                     grading=options.grading)
    w = problem.guess_by_integration(sim, x_a, schedule.durations, p)
    M = problem.monodromy(w, p)
    x_b = run.sections[-1][1]
    step = np.linalg.solve(np.eye(len(x_a)) - M, x_b - x_a)
    if not np.all(np.isfinite(step)):
        raise RuntimeError("non-finite Newton step on the cycle map")
    positive = np.isfinite(problem.lbx[: len(x_a)])  # the masses and temperatures (bounded below by the NLP)
    alpha = 1.0
    while np.any((x_a + alpha * step)[positive] < 0.2 * x_a[positive]) and alpha > 1e-3:
        alpha *= 0.5
    return x_a + alpha * step, schedule


def warm_up(sim: Simulator, options: PSSOptions, x0: np.ndarray | None = None, u0: np.ndarray | None = None,
            on_section: bool = False) -> tuple[SimulationResult | None, str, int]:
    """Simulate to near-periodic operation with reduced-rank extrapolation (RRE) of the section states;
    returns (last run, message, cycles simulated), the run None when the engine dies.  ``on_section``: x0
    lies on the Poincare section (a state of an earlier run's section)."""
    m = options.warmup_cycles
    run = sim.run(until_periodic=True, max_cycles=m + 1, min_cycles=2, keep_cycles=1, x0=x0, u0=u0,
                  start_on_section=on_section, min_stroke=options.min_stroke)
    cycles = run.cycles
    if run.status in ("no_cycle", "stopped"):
        return None, run.message, cycles
    if run.status == "periodic" or len(run.sections) < 3:
        return run, run.message, cycles
    history = [s[1] for s in run.sections]
    for _ in range(options.rre_rounds):
        guess = rre_extrapolate(history[-(m + 2):])
        nxt = sim.run(until_periodic=True, max_cycles=m + 1, min_cycles=2, keep_cycles=1, x0=guess,
                      u0=run.u_final, start_on_section=True, min_stroke=options.min_stroke)
        cycles += nxt.cycles
        if nxt.status in ("no_cycle", "stopped"):
            # the extrapolation may have overshot: fall back on plain simulation from the last state
            nxt = sim.run(until_periodic=True, max_cycles=m + 1, min_cycles=2, keep_cycles=1, x0=run.x_final,
                          u0=run.u_final, start_on_section=True, min_stroke=options.min_stroke)
            cycles += nxt.cycles
            if nxt.status in ("no_cycle", "stopped"):
                return None, nxt.message, cycles
        run = nxt
        history = [s[1] for s in run.sections]
        jump = float(np.max(np.abs(history[1] - history[0]))) if len(history) > 1 else math.inf
        if jump < options.rre_tolerance or run.status == "periodic":
            break
    return run, f"warm-up of {cycles} cycles", cycles


def collocation_cycle(engine: Engine, schedule: CycleSchedule, sol: CollocationSolution) -> SimulationResult:
    """The collocation cycle in the form of a simulation result (for the summary, CSV and plots)."""
    events: list[Event] = []
    tb = np.concatenate([[0.0], np.cumsum(sol.durations)])
    K_ends = []
    for j, end in enumerate(schedule.ends):
        t_end = tb[j + 1]
        k = int(np.argmin(np.abs(sol.t - t_end)))
        K_ends.append(k)
        if end.kind == "root" and engine.root_info[end.root].kind == "velocity":
            c = engine.root_info[end.root].column
            b1, b2 = (b.name for b in engine.config.columns[c].branches)
            rising = schedule.modes[j][engine.layout.direction_of(c)] > 0
            events.append(Event(t_end, "top" if rising else "bottom", b1, sol.x[k]))
            events.append(Event(t_end, "bottom" if rising else "top", b2, sol.x[k]))
    return SimulationResult(
        engine=engine, p=sol.p, t=sol.t, x=sol.x, u=sol.u, q=sol.q, events=events,
        sections=[(0.0, sol.x[0], sol.q[0]), (sol.period, sol.x[-1], sol.q[-1])],
        status="periodic" if sol.success else "failed", message=f"collocation: {sol.status}",
        wall_time_s=sol.wall_time_s, n_steps=0, x_final=sol.x[-1].copy(), u_final=sol.u[-1].copy(),
        q_final=sol.q[-1].copy(), t_final=sol.period, x_initial=sol.x[0].copy())


def check_consistency(engine: Engine, schedule: CycleSchedule, sol: CollocationSolution, tol: float = 1e-6) -> list[str]:
    """Violations of the schedule's assumptions by a solution (empty when consistent)."""
    layout = engine.layout
    problems: list[str] = []
    g = np.asarray(engine.roots.map(len(sol.t))(sol.x.T, sol.u.T, sol.p)).T
    for i, info in enumerate(engine.root_info):
        if info.kind == "check":
            regime = sol.u[:, layout.check_of(info.valve)]
            lift = g[:, i] if info.threshold == 0 else g[:, i] + 1.0
            if info.threshold == 0:
                bad = ((regime == 0) & (lift > tol)) | ((regime >= 1) & (lift < -tol))
            else:
                bad = ((regime <= 1) & (lift > 1 + tol)) | ((regime == 2) & (lift < 1 - tol))
            if np.any(bad):
                problems.append(f"check valve {info.valve}: lift leaves its regime at t = {sol.t[bad][0]:.5g} s")
        elif info.kind == "velocity":
            direction = sol.u[:, layout.direction_of(info.column)]
            v = g[:, i]
            bad = direction * v < -1e-6
            if np.any(bad):
                problems.append(f"column {info.column}: velocity against its sliding direction at t = "
                                f"{sol.t[bad][0]:.5g} s")
    return problems


def warmup_simulator(engine: Engine, p: np.ndarray, options: PSSOptions) -> Simulator:
    """The simulator of the warm-up and of the collocation guess: the same model and events, without the
    bookkeeping integrals and with the looser ``warmup_rtol`` and ``warmup_event_tolerance`` (it makes a
    guess; the collocation solve fixes the accuracy)."""
    return Simulator(engine, p, rtol=options.warmup_rtol, atol=0.1 * options.warmup_rtol,
                     event_tolerance=options.warmup_event_tolerance, bookkeeping=False, chunk=16)


class PeriodicSolver:
    """The periodic-steady-state pipeline of one engine (module docstring), keeping its simulators and its
    collocation problems (by schedule structure) across solves: the cycle at new parameter values costs
    no rebuild.  ``periodic_steady_state`` is one solve of a fresh solver; design loops, sweeps and the
    :class:`~flpee_opt.design.CycleEvaluator` keep one."""

    def __init__(self, engine: Engine, options: PSSOptions | None = None) -> None:
        self.engine = engine
        self.options = options or PSSOptions()
        self._lean: Simulator | None = None
        self._accurate: Simulator | None = None
        self.fine: dict[tuple, CollocationProblem] = {}  # n_intervals problems by schedule structure
        self.coarse: dict[tuple, CollocationProblem] = {}  # map_intervals problems (cycle-map linearisation)

    def lean_simulator(self, p: np.ndarray) -> Simulator:
        """The warm-up's simulator (``warmup_simulator``), built once, at parameter values ``p``."""
        if self._lean is None:
            self._lean = warmup_simulator(self.engine, p, self.options)
        self._lean.p = np.asarray(p, dtype=float).copy()
        return self._lean

    def accurate_simulator(self, p: np.ndarray) -> Simulator:
        """The engine's own simulator (its tolerances, bookkeeping), built once: the fallback's verdict."""
        if self._accurate is None:
            self._accurate = Simulator(self.engine, p)
        self._accurate.p = np.asarray(p, dtype=float).copy()
        return self._accurate

    def solve(self, p: np.ndarray | None = None, x_start: np.ndarray | None = None,
              u_start: np.ndarray | None = None, on_section: bool = False,
              warmup_cycles: int | None = None, fallback: bool = True) -> PSSResult:
        """The cycle at parameter values ``p`` (default the engine file's), warming up from ``x_start``
        (default the engine's initial state) for ``warmup_cycles`` (default ``options.warmup_cycles``).
        ``on_section``: ``x_start`` lies on the Poincare section (e.g. the start state of a cycle found for
        nearby parameter values), so that one warm-up cycle is enough for the Newton step on the cycle map.
        A time-stepping failure (CVODES, a non-finite state, an initial state beyond a physical limit) is the
        verdict 'failed' with its message, never an exception.  ``fallback=False`` leaves out the
        time-stepping fallback (a failed or unstable result then has ``needs_fallback``; ``fallback(result)``
        runs it later, e.g. after a cheaper attempt)."""
        p = self.engine.p_values.copy() if p is None else np.asarray(p, dtype=float)
        timings: dict[str, float] = {}
        cycles = self.options.warmup_cycles if warmup_cycles is None else warmup_cycles
        try:
            return self._solve(p, x_start, u_start, timings, on_section, cycles, fallback)
        except SimulationError as exc:
            return PSSResult("failed", f"time-stepping failed: {exc}", self.engine, p, timings=timings)

    def _solve(self, p: np.ndarray, x_start: np.ndarray | None, u_start: np.ndarray | None,
               timings: dict[str, float], on_section: bool, m: int, fallback: bool) -> PSSResult:
        engine, options = self.engine, self.options
        t0 = time.perf_counter()
        sim = self.lean_simulator(p)
        run = sim.run(until_periodic=True, max_cycles=m, min_cycles=min(2, m), keep_cycles=1, x0=x_start,
                      u0=u_start, min_stroke=options.min_stroke, start_on_section=on_section)
        cycles = run.cycles
        timings["warmup_s"] = time.perf_counter() - t0
        dead = _dead(engine, p, run, cycles, options, timings)
        if dead is not None:
            return dead
        natural = run  # the engine's own trajectory from its start (the map steps and RRE jump off it)
        # Newton on the cycle map, each step followed by the collocation solve (Newton only) from its state
        fine, coarse = self.fine, self.coarse
        first = ""
        unstable_cycle: PSSResult | None = None
        dying: list[str] = []  # evidence of consecutive map steps after which the engine ran down (early death)
        for step in range(options.map_steps):
            t0 = time.perf_counter()
            near = _section_defect(run) <= options.map_tolerance  # near-periodic already: no step needed
            try:
                if near:
                    schedule, x_new, _ = schedule_from_simulation(run)
                else:
                    x_new, schedule = map_newton_step(engine, sim, run, p, options, coarse)
            except (ScheduleError, RuntimeError, np.linalg.LinAlgError) as exc:
                first = f"map step {step + 1}: {exc}"
                break
            finally:
                timings["map_steps_s"] = timings.get("map_steps_s", 0.0) + time.perf_counter() - t0
            try:
                result = solve_from_schedule(engine, p, sim, schedule, x_new, options, timings, cycles, fine,
                                             method="newton")
            except SimulationError as exc:
                # the map step's state lies beyond a physical limit (a branch emptied, the liquid at a head):
                # the step overshot; the robust path below continues from the last simulated cycle
                first = f"map step {step + 1}: its state cannot be integrated ({exc})"
                break
            if result.verdict == "cycle":
                result.message += f" (warm-up of {cycles} cycles, {step + 1} map steps)"
                if result.stable is not False:
                    return result
                # Newton finds unstable cycles too (e.g. one with the tank below the discharge pressure, whose
                # equilibrium is unstable): the engine cannot run on it, so time-stepping decides below
                unstable_cycle = result
                break
            first = result.message
            if near:
                break  # simulating on from here would repeat the same cycle: take the robust path
            t0 = time.perf_counter()
            n_probe = options.death_probe_cycles if options.early_death else 1
            try:
                nxt = sim.run(until_periodic=True, max_cycles=n_probe, min_cycles=n_probe, keep_cycles=n_probe,
                              x0=x_new, u0=run.u_final, start_on_section=True, min_stroke=options.min_stroke)
            except SimulationError as exc:
                first = f"map step {step + 1}: its state cannot be integrated ({exc})"
                timings["warmup_s"] += time.perf_counter() - t0
                break
            timings["warmup_s"] += time.perf_counter() - t0
            cycles += nxt.cycles
            if options.early_death:
                evidence = _dying(natural, nxt, options, confirming=bool(dying))
                dying = [*dying, evidence] if evidence else []
                if len(dying) >= options.death_confirmations:
                    return PSSResult("no_cycle", f"no self-sustained cycle: {'; then '.join(dying)} (after {cycles} "
                                     f"cycles, {step + 1} map steps)", engine, p, timings=timings, warmup=nxt,
                                     warmup_cycles=cycles)
                if evidence and len(nxt.sections) >= 2:
                    run = nxt  # confirm it by the next map step, from where the engine went
                    continue
            if nxt.status in ("no_cycle", "stopped") or len(nxt.sections) < 2 or (
                    _section_defect(nxt) > 2.0 * _section_defect(run)):
                break  # the step went wrong: continue from the last good cycle
            run = nxt
        if unstable_cycle is not None:
            result = unstable_cycle
        else:
            # the robust path: RRE-accelerated warm-up, Newton then IPOPT, then time-stepping to decide
            t0 = time.perf_counter()
            longer, message, more = warm_up(sim, options, run.sections[-1][1], run.u_final, on_section=True)
            timings["warmup_s"] += time.perf_counter() - t0
            cycles += more
            if longer is None:
                return PSSResult("no_cycle", f"no self-sustained cycle: {message}", engine, p, timings=timings,
                                 warmup_cycles=cycles)
            dead = _dead(engine, p, longer, cycles, options, timings)
            if dead is not None:
                return dead
            run = longer
            result = solve_from_run(engine, p, sim, run, options, timings, cycles, fine,
                                    method="auto" if options.ipopt else "newton")
            if first and result.verdict == "cycle":
                result.message += f" (after the map steps failed: {first})"
        result.natural = natural
        if fallback and result.needs_fallback:
            result = self.fallback(result)
        return result

    def fallback(self, result: PSSResult) -> PSSResult:
        """The time-stepping fallback of a failed or unstable collocation result (``result.needs_fallback``):
        the engine's own simulator runs on along the engine's own trajectory (``result.natural``; not from an
        extrapolated state, which may lie on the far side of an unstable cycle) until periodic or dead, for
        at most ``fallback_cycles``, and decides the verdict.  An unstable cycle is not one the engine can run
        on: the warm-up may have stopped short of the attractor (e.g. before the tank reached the discharge
        pressure).  Returns ``result`` itself when there is nothing to do."""
        options, engine, p = self.options, self.engine, result.p
        natural = result.natural
        if not result.needs_fallback or natural is None or options.fallback_cycles <= 0:
            return result
        timings, cycles, first = result.timings, result.warmup_cycles, result.message
        t0 = time.perf_counter()
        try:
            # the verdict is the engine's own time-stepping, at its own tolerances (the lean simulator's
            # periodicity test is not reliable at rtol 1e-5)
            longer = self.accurate_simulator(p).run(until_periodic=True, max_cycles=options.fallback_cycles,
                                                    keep_cycles=1, x0=natural.x_final, u0=natural.u_final,
                                                    start_on_section=True)
        except SimulationError as exc:
            result.message += f" (time-stepping fallback failed: {exc})"
            return result
        finally:
            timings["fallback_s"] = time.perf_counter() - t0
        cycles += longer.cycles
        if longer.status in ("no_cycle", "stopped"):
            return PSSResult("no_cycle", f"no self-sustained cycle: {longer.message} (collocation had failed: "
                             f"{first})", engine, p, timings=timings, warmup=longer, warmup_cycles=cycles)
        if longer.status == "periodic":
            try:
                result = solve_from_run(engine, p, self.lean_simulator(p), longer, options, timings, cycles,
                                        self.fine, method="auto" if options.ipopt else "newton")
            except SimulationError as exc:
                return PSSResult("failed", f"time-stepping failed: {exc}", engine, p, timings=timings)
            result.message += f" (after a fallback of {longer.cycles} time-stepping cycles; first attempt: {first})"
        return result


def periodic_steady_state(engine: Engine, p: np.ndarray | None = None, options: PSSOptions | None = None,
                          x_start: np.ndarray | None = None, u_start: np.ndarray | None = None) -> PSSResult:
    """Find the periodic cycle of ``engine`` (see module docstring): one solve of a fresh
    :class:`PeriodicSolver` (keep the solver for repeated solves)."""
    return PeriodicSolver(engine, options).solve(p, x_start, u_start)


def _dead(engine: Engine, p: np.ndarray, run: SimulationResult, cycles: int, options: PSSOptions,
          timings: dict[str, float]) -> PSSResult | None:
    """The "no self-sustained cycle" verdict when a warm-up run shows the engine stopping, else None."""
    if run.status in ("no_cycle", "stopped"):
        return PSSResult("no_cycle", f"no self-sustained cycle: {run.message}", engine, p, timings=timings,
                         warmup=run, warmup_cycles=cycles)
    stroke = _stroke(run)
    if stroke is not None and stroke < options.min_stroke:
        return PSSResult("no_cycle", f"no self-sustained cycle: stroke {stroke:.3g} m after {cycles} cycles",
                         engine, p, timings=timings, warmup=run, warmup_cycles=cycles)
    if len(run.sections) < 2:
        return PSSResult("no_cycle", f"no self-sustained cycle: {run.message}", engine, p, timings=timings,
                         warmup=run, warmup_cycles=cycles)
    return None


def _cycle_strokes(run: SimulationResult) -> list[float]:
    """Per simulated cycle (section to section), the smallest stroke (m) among the columns, from the samples
    (which include the dead-centre events)."""
    engine = run.engine
    idx = [engine.state_index(f"{c.name}.x") for c in engine.config.columns]
    out = []
    for (t_a, _, _), (t_b, _, _) in zip(run.sections[:-1], run.sections[1:], strict=True):
        inside = (run.t >= t_a - 1e-12) & (run.t <= t_b + 1e-12)
        if not np.any(inside):
            continue
        x = run.x[inside][:, idx] * engine.x_scale[idx]
        out.append(float(np.min(x.max(axis=0) - x.min(axis=0))))
    return out


def _dying(warmup: SimulationResult, probe: SimulationResult, options: PSSOptions, confirming: bool = False) -> str:
    """Evidence that the engine is dying, from the cycles simulated after a Newton step on the cycle map
    (``probe``, started from the step's state), or "" when there is none.

    The map step jumps over the slow transient of the buffer tank (hundreds of cycles) to where the
    linearised cycle map says the cycle lies.  On an engine that cannot sustain itself that state has a
    much smaller stroke than the warm-up's and the stroke keeps falling from it cycle after cycle; on an
    engine with a cycle the stroke from the step's state stays near the warm-up's and settles (measured on
    the random designs of ``benchmarks/pss_random_designs.py``).  The evidence needs a stroke that falls
    in every probed cycle, by at least ``death_min_fall`` (relative) over them, to below
    ``death_stroke_ratio`` times the warm-up's; the pipeline takes the verdict only when
    ``death_confirmations`` consecutive map steps show it (a single step can overshoot).  An
    engine that stops outright from the step's state is not taken as evidence: a step from a state far
    from the cycle can overshoot to where any engine stops (the pipeline then goes on from the last good
    cycle).  When ``confirming`` (the previous map step showed the engine running down), an engine that
    stops outright from the step's state confirms it: the step from a falling trajectory extrapolated to
    rest."""
    before = _stroke(warmup)
    if confirming and probe.status == "no_cycle":
        return f"the next map step leads to rest ({probe.message.removeprefix('no self-sustained cycle: ')})"
    strokes = _cycle_strokes(probe)
    if before is None or len(strokes) < max(options.death_probe_cycles, 2):
        return ""
    falling = all(b < a for a, b in pairwise(strokes)) and strokes[-1] < (1.0 - options.death_min_fall) * strokes[0]
    if falling and strokes[-1] < options.death_stroke_ratio * before:
        return (f"the engine is running down: the Newton step on the cycle map (over the slow buffer-tank "
                f"transient) leads to a stroke of {strokes[0] * 1e3:.4g} mm that keeps falling, to "
                f"{strokes[-1] * 1e3:.4g} mm in {len(strokes)} cycles, against {before * 1e3:.4g} mm in the warm-up")
    return ""


def solve_from_run(engine: Engine, p: np.ndarray, sim: Simulator, run: SimulationResult, options: PSSOptions,
                   timings: dict[str, float], cycles: int,
                   problems: dict[tuple, CollocationProblem] | None = None, method: str = "auto") -> PSSResult:
    """Steps 3-6 of the module docstring, from a near-periodic simulation ``run``."""
    try:
        schedule, xa, _ = schedule_from_simulation(run)
    except ScheduleError as exc:
        return PSSResult("failed", f"cannot derive the cycle's schedule: {exc}", engine, p, timings=timings,
                         warmup=run, warmup_cycles=cycles)
    return solve_from_schedule(engine, p, sim, schedule, xa, options, timings, cycles, problems, method=method)


def solve_from_schedule(engine: Engine, p: np.ndarray, sim: Simulator, schedule: CycleSchedule,
                        x_start: np.ndarray, options: PSSOptions, timings: dict[str, float], cycles: int,
                        problems: dict[tuple, CollocationProblem] | None = None,
                        method: str = "auto") -> PSSResult:
    """Collocation through ``schedule`` from the trajectory integrated from ``x_start`` (a state on the
    section), with ``method`` ('auto': Newton, then IPOPT); when the solution leaves its schedule, the schedule
    is re-derived from one simulated cycle from the solution and the solve repeated.  ``problems`` caches
    the problems (``n_intervals``) by schedule structure."""
    problems = {} if problems is None else problems
    result = None
    for _attempt in range(options.max_schedule_updates):
        t0 = time.perf_counter()
        key = schedule.structure_key()
        problem = problems.get(key)
        if problem is None:
            problem = problems[key] = CollocationProblem(
                engine, schedule, n_intervals=options.n_intervals, degree=options.degree, scheme=options.scheme,
                grading=options.grading, verbose=options.verbose)
        timings["build_s"] = timings.get("build_s", 0.0) + time.perf_counter() - t0
        t0 = time.perf_counter()
        w0 = problem.guess_by_integration(sim, x_start, schedule.durations, p)
        timings["guess_s"] = timings.get("guess_s", 0.0) + time.perf_counter() - t0
        sol = problem.solve(p, w0, method=method,
                            restart=reintegration(problem, sim, p) if options.reintegrate else None)
        timings["solve_s"] = timings.get("solve_s", 0.0) + sol.wall_time_s
        # the schedule of this solve (a cached problem of the same structure may have been built for another)
        result = PSSResult("cycle" if sol.success else "failed", "", engine, p, schedule=schedule,
                           collocation=sol, timings=timings, warmup_cycles=cycles, problem=problem)
        if not sol.success:
            result.message = (f"collocation failed: {sol.solver} status {sol.status} after {sol.iterations} iterations, "
                              f"max defect {sol.max_defect:.2e} (hint: increase the number of intervals, or "
                              "simulate longer before solving with a larger warmup_cycles)")
            return result
        problems_found = check_consistency(engine, problem.schedule, sol)
        if not problems_found:
            break
        # the solution left its schedule: re-derive it from one simulated cycle from the solution
        result.message = "; ".join(problems_found)
        run = sim.run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1, x0=sol.x0, u0=sol.u[0],
                      start_on_section=True)
        try:
            schedule, x_start, _ = schedule_from_simulation(run)
        except ScheduleError as exc:
            result.verdict = "failed"
            result.message = f"the cycle left its schedule ({result.message}) and no new one: {exc}"
            return result
    else:
        result.verdict = "failed"
        result.message = f"the cycle keeps leaving its schedule: {result.message}"
        return result
    return finish(result, options)


def reintegration(problem: CollocationProblem, sim: Simulator,
                  p: np.ndarray) -> Callable[[np.ndarray], np.ndarray | None]:
    """Newton's restart for ``problem`` (``CondensedNewton.solve_newton(..., restart=...)``): the trajectory
    integrated again through the schedule from the start state and phase durations of an iterate
    (``CollocationProblem.reintegrated``), or None when that state cannot be integrated.

    Newton's first step from the integrated guess mostly corrects the periodicity and the phase ends; its
    corrections inside the phases are those of a linear model, poor where a valve's regularised law turns
    sharply: on the W-engine a flow reversing in the heater in the first phase then kept max|g| near 2e-3
    for four steps (10 iterations in all).  The trajectory integrated again satisfies the flow exactly, with
    the start state and durations of the first step: from there Newton converges in 4 more (5 in all, the
    same solution to 1e-13; the U-engine 4 instead of 7)."""

    def restart(w: np.ndarray) -> np.ndarray | None:
        try:
            return problem.reintegrated(sim, w, p)
        except SimulationError:
            return None

    return restart


def finish(result: PSSResult, options: PSSOptions) -> PSSResult:
    """Stroke guard, shooting cross-check and Floquet multipliers of a collocation solution."""
    engine, schedule, sol = result.engine, result.schedule, result.collocation
    timings = result.timings
    result.cycle = collocation_cycle(engine, schedule, sol)
    stroke = _stroke(result.cycle)
    if stroke is not None and stroke < options.min_stroke:
        result.verdict = "no_cycle"
        result.message = f"no self-sustained cycle: the periodic solution has a stroke of {stroke:.3g} m"
        return result
    note = ""
    if options.floquet:
        t0 = time.perf_counter()
        try:
            sol.monodromy, sol.multipliers = result.problem.floquet(sol)
        except RuntimeError as exc:
            note = f"; Floquet multipliers by shooting instead of collocation ({exc})"
        timings["floquet_s"] = time.perf_counter() - t0
    if options.shooting_check or (options.floquet and not sol.multipliers.size):
        t0 = time.perf_counter()
        shooting = CycleShooting(engine, schedule)
        # the parameters of the solved cycle (with a frequency tied to the period, the tied value)
        p_cycle = sol.p
        result.shooting = shooting.solve(sol.x0, sol.durations, p_cycle, tol=1e-8, max_iter=3)
        if not result.shooting.success and options.floquet:
            z = np.concatenate([sol.x0, sol.durations / shooting.T_ref])
            result.shooting.monodromy, result.shooting.multipliers = shooting.floquet(z, p_cycle)
        timings["shooting_s"] = time.perf_counter() - t0
    result.verdict = "cycle"
    result.message = (f"periodic cycle: {sol.period * 1e3:.4g} ms, {sol.solver} {sol.status} in {sol.iterations} "
                      f"iterations, max defect {sol.max_defect:.1e}{note}")
    if result.stable is False:
        result.message += " -- UNSTABLE (largest Floquet multiplier outside the unit circle)"
    return result


def resolve(previous: PSSResult, p: np.ndarray, options: PSSOptions, max_substeps: int = 8) -> PSSResult | None:
    """Warm start at new parameter values with the previous schedule, mesh and solution (continuation).

    The solve starts from the previous solution; if it fails, the parameter change is split into 2, 4, ...
    up to ``max_substeps`` equal sub-steps, each warm-started from the last (natural-parameter
    continuation with step halving).  Returns None when the previous solution cannot be continued (no
    solution, every subdivision failed, or the new solution leaves the schedule): the caller then runs the
    full pipeline.
    """
    if previous.problem is None or previous.collocation is None or not previous.converged:
        return None
    problem, schedule, engine = previous.problem, previous.schedule, previous.engine
    p_old, p_new = np.asarray(previous.p, dtype=float), np.asarray(p, dtype=float)
    t0 = time.perf_counter()
    sol = None
    n = 1
    while n <= max_substeps:
        w, ok = previous.collocation.w, True
        for k in range(1, n + 1):
            # Newton only, except on the finest subdivision's last point: IPOPT's fallback (up to 300
            # iterations) would cost more than halving the step again
            last_chance = n * 2 > max_substeps and k == n
            sol = problem.solve(p_old + (p_new - p_old) * k / n, w, method="auto" if last_chance else "newton")
            if not sol.success or check_consistency(engine, schedule, sol):
                ok = False
                break
            w = sol.w
        if ok:
            break
        n *= 2
    timings = {"solve_s": time.perf_counter() - t0}
    if sol is None or n > max_substeps:
        return None
    result = PSSResult("cycle", "", engine, p_new, schedule=schedule, collocation=sol, timings=timings,
                       problem=problem)
    result = finish(result, options)
    if n > 1:
        result.message += f" (continued in {n} sub-steps)"
    return result
