"""Gradient design optimisation: the engine design that maximises (or minimises) a cycle metric.

Problem, in the unit cube u of the design space (:meth:`DesignSpace.to_unit`, log axes for log variables)::

    optimise    m_0(c(u), p(u))                            e.g. net power (W) or efficiency
    subject to  lo_k <= m_k(c(u), p(u)) <= hi_k           cycle metrics: efficiency, power, stroke, ...
                clearance_b(t_i) >= margin                 every branch, head and bottom, every mesh point
                lo <= p_c(t_i) <= hi                       a chamber's pressure along the cycle
                0 <= u <= 1,    the cycle stable (spectral radius of its monodromy < ``max_spectral_radius``)

where c(u) is the periodic cycle of design u: the event-aligned collocation equations g(w, p(u)) = 0 of
:mod:`flpee_opt.periodic.collocation` (the engine's one formulation of the physics).

**Transcription (reduced space).**  The collocation equations are eliminated at every iterate: the cycle
of the trial design is solved by Newton, continued from the cycle of the last iterate on its schedule and
mesh (:func:`~flpee_opt.periodic.pss.resolve`, a few iterations), and every metric's gradient is exact by
the implicit-function theorem (:mod:`flpee_opt.design.figures`: one condensed solve of the Newton
Jacobian per iterate, one right-hand side per design variable).  SLSQP (``scipy.optimize``, a dense SQP
with BFGS updates, suited to a handful of variables and a few hundred constraint rows) takes the steps.
So every iterate is a true cycle of the engine: an optimiser stopped anywhere returns a design that runs.
The simultaneous alternative (states and design in one IPOPT NLP) was measured on the U-engine with 60
intervals: with the exact Hessian 0.5 s per iteration and no convergence in 200 iterations; with L-BFGS
an improvement in 6 s but ``Error_In_Step_Computation`` and an end point whose events had coalesced.

**The schedule is local.**  When the continuation fails, a phase duration is driven through zero or the
solution leaves its schedule (:func:`~flpee_opt.periodic.pss.check_consistency`), the trial design is
solved by the full pipeline from the last cycle's state (one simulated cycle, a new schedule, collocation):
a *schedule change*, counted in the result.  **Stability**: a trial design without a cycle, with an
unstable cycle (or above ``max_spectral_radius``), or invalid for the engine file's rules stops that SLSQP
run; the run restarts from the best verified design of the start, in a trust box around it that halves at
each failure (``OptimizerOptions.trust_radius``), and widens again when a run ends on the box's edge.

**Multi-start**: the baseline and a Latin-hypercube sample of the space (``starts``); every start with a
stable cycle runs; the distinct local optima (unit-cube distance > ``distinct_distance`` or objective
differing by more than 1e-4 relative) are reported.  The best is then **confirmed** with the mesh of
``flpee pss`` (120 intervals) and, on request, by time-stepping to a periodic cycle.

KKT check at the optimum: the multipliers of the active constraint rows and bounds from a non-negative
least-squares fit of the objective gradient (``scipy.optimize.nnls``), and the residual of that fit
relative to the gradient's norm (0 at a KKT point).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field
from scipy.optimize import minimize, nnls

from ..config import cycle_frequency_paths
from ..model import Engine
from ..periodic.pss import (
    PeriodicSolver,
    PSSOptions,
    PSSResult,
    check_consistency,
    finish,
    map_newton_step,
    solve_from_run,
    solve_from_schedule,
)
from ..periodic.schedule import ScheduleError
from ..schema import Strict
from ..simulate import SimulationError
from .evaluator import CycleEvaluator, CycleMetrics, EvaluatorOptions, clearances, metrics_from_result
from .figures import ALONG, DesignFigures, Figure, metric_problem
from .space import DesignError, DesignSpace, DesignSpaceSpec, engine_of
from .study import (
    ConstraintSpec,
    ObjectiveSpec,
    StudyFileError,
    constraint_bounds,
    metric_dimension,
    read_study_file,
)


# --------------------------------------------------------------------------------------------------
# options and the study file
# --------------------------------------------------------------------------------------------------
@dataclass
class OptimizerOptions:
    """Options of :class:`DesignOptimizer`.

    ``n_intervals``: collocation intervals of the cycles inside the optimisation (60: the evaluator's mesh);
    ``max_iterations``: SLSQP iterations per run; ``tolerance``: SLSQP's ``ftol`` on the scaled objective
    (the objective divided by its value at the start, so ~1e-6 relative); ``max_spectral_radius``: cycles
    above it count as unstable; ``trust_radius``: the first trust box's half width in the unit cube after
    a failed trial design; ``max_restarts``: SLSQP restarts per start; ``distinct_distance``: unit-cube
    distance above which two optima are distinct; ``confirm_intervals``: mesh of the confirmation solve;
    ``verify_time_stepping``: also confirm the optimum by time-stepping to a periodic cycle (~5-10 s);
    ``feasibility_tolerance``: on the scaled constraint rows (clearances in cm, pressures in bar, metrics
    relative to their bound); ``pipeline_distance``: a trial design that neither the tangent prediction nor a
    re-derived schedule solves gets the full pipeline only when it lies farther than this (unit cube) from
    every solved cycle (closer, the failure is two events about to coincide, and the pipeline fails too)."""

    n_intervals: int = 60
    max_iterations: int = 60
    tolerance: float = 1e-7
    max_spectral_radius: float = 0.999
    trust_radius: float = 0.1
    max_restarts: int = 12
    distinct_distance: float = 0.05
    confirm_intervals: int = 120
    verify_time_stepping: bool = False
    feasibility_tolerance: float = 1e-6
    pipeline_distance: float = 0.01
    verbose: bool = False


class OptimizerOptionsSpec(Strict):
    """``options:`` of an optimisation study file (fields of :class:`OptimizerOptions`)."""

    n_intervals: int = Field(60, ge=10, le=400)
    max_iterations: int = Field(60, ge=1, le=1000)
    tolerance: float = Field(1e-7, gt=0, lt=1)
    max_spectral_radius: float = Field(0.999, gt=0, le=1)
    trust_radius: float = Field(0.1, gt=0, le=1)
    max_restarts: int = Field(12, ge=0, le=50)
    distinct_distance: float = Field(0.05, gt=0)
    confirm_intervals: int = Field(120, ge=10, le=400)
    verify_time_stepping: bool = False
    feasibility_tolerance: float = Field(1e-6, gt=0)
    pipeline_distance: float = Field(0.01, ge=0)


class OptimizeSpec(Strict):
    """An optimisation study file (``flpee optimize STUDY.yaml``)::

        engine: ../models/u_engine.yaml
        design: {variables: {...}, fixed: {...}}       # the DesignSpace schema shared with flpee study
        objective: {metric: net_power_w, direction: maximize}
        constraints: [{metric: min_clearance_m, min: 5 mm}, {metric: pressure_max_pa.tank, max: 2 bar}]
        starts: 4                                      # the baseline and 3 Latin-hypercube designs
        seed: 0
        options: {max_iterations: 60, verify_time_stepping: true}
    """

    engine: str
    name: str | None = None
    description: str = ""
    design: DesignSpaceSpec
    objective: ObjectiveSpec
    constraints: list[ConstraintSpec] = Field(default_factory=list)
    starts: int = Field(4, ge=1, le=200)
    seed: int = 0
    options: OptimizerOptionsSpec = Field(default_factory=OptimizerOptionsSpec)


@dataclass
class Constraint:
    """``lower <= metric <= upper`` (SI; None: no bound)."""

    metric: str
    lower: float | None = None
    upper: float | None = None


@dataclass
class OptimizationDefinition:
    spec: OptimizeSpec
    path: Path
    engine_path: Path
    name: str
    constraints: list[Constraint]

    def options(self) -> OptimizerOptions:
        return OptimizerOptions(**self.spec.options.model_dump())


def load_optimization(path: str | Path) -> OptimizationDefinition:
    """Read and validate an optimisation study file; every problem is a :class:`StudyFileError` naming the
    field, the value and what is allowed (metrics without an exact derivative included, once the engine is
    known: :func:`build_optimizer`)."""
    path = Path(path)
    spec, engine_path, errors = read_study_file(path, OptimizeSpec, "optimisation study file")
    constraints = [Constraint(metric, lo, hi) for metric, lo, hi in constraint_bounds(spec.constraints, errors)]
    if errors:
        raise StudyFileError(f"invalid optimisation study file {path}:\n" + "\n".join(f"  - {e}" for e in errors))
    return OptimizationDefinition(spec, path, engine_path, spec.name or path.stem, constraints)


def build_optimizer(defn: OptimizationDefinition) -> DesignOptimizer:
    """The optimiser of a study file: its engine, design space, objective and constraints."""
    from .study import build_space

    engine, space = build_space(defn)
    try:
        return DesignOptimizer(engine, space, defn.spec.objective.metric, defn.spec.objective.direction,
                               defn.constraints, defn.options())
    except DesignError as exc:
        raise StudyFileError(f"{defn.path}: {exc}") from None


# --------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------
@dataclass
class StartOutcome:
    """One start of the multi-start: where it began, where it ended, and how."""

    index: int
    start: dict[str, float]
    start_verdict: str
    start_objective: float | None = None
    design: dict[str, float] = field(default_factory=dict)
    objective: float | None = None
    feasible: bool = False
    status: str = ""
    iterations: int = 0
    evaluations: int = 0
    restarts: int = 0
    wall_time_s: float = 0.0


@dataclass
class OptimizationResult:
    """The outcome of :func:`optimize` (``optimization.json``): the best verified design, its metrics, the
    KKT figures, every start and distinct optimum, and the solver's accounting."""

    success: bool
    message: str
    objective: str
    direction: str
    design: dict[str, float]
    objective_value: float | None
    baseline_design: dict[str, float]
    baseline_value: float | None
    metrics: CycleMetrics | None
    baseline: CycleMetrics | None
    confirmed: CycleMetrics | None
    constraint_values: list[dict[str, Any]] = field(default_factory=list)
    bound_multipliers: dict[str, float] = field(default_factory=dict)
    kkt_residual: float | None = None
    starts: list[StartOutcome] = field(default_factory=list)
    optima: list[dict[str, Any]] = field(default_factory=list)
    cycle_solves: int = 0
    schedule_changes: int = 0
    failed_trials: int = 0
    iterations: int = 0
    wall_time_s: float = 0.0
    history: list[dict[str, Any]] = field(default_factory=list)
    time_stepping: dict[str, Any] | None = None
    parameters: np.ndarray | None = None
    result: PSSResult | None = None  # the confirmed cycle (for plots and sensitivities)
    baseline_result: PSSResult | None = None

    def to_dict(self) -> dict[str, Any]:
        out = {k: v for k, v in asdict(self).items() if k not in ("history", "parameters", "result", "baseline_result",
                                                                  "metrics", "baseline", "confirmed")}
        for key in ("metrics", "baseline", "confirmed"):
            m = getattr(self, key)
            out[key] = None if m is None else {k: v for k, v in asdict(m).items() if k != "timings_s"}
        return out


class _TrialFailed(Exception):
    """A trial design of SLSQP has no usable cycle (invalid, no cycle, unstable, solver failed)."""


@dataclass
class _Iterate:
    u: np.ndarray
    design: dict[str, float]
    result: PSSResult
    figures: dict[str, Figure]
    f: float
    df: np.ndarray
    c: np.ndarray
    dc: np.ndarray
    owners: list[tuple[int, float]]  # per row of c: the constraint's index and the row's scale
    how: str

    @property
    def violation(self) -> float:
        return float(max(0.0, -self.c.min())) if self.c.size else 0.0


# --------------------------------------------------------------------------------------------------
# the optimiser
# --------------------------------------------------------------------------------------------------
_ROW_SCALE = {"length": 0.01, "pressure": 1e5}  # clearances in cm, pressures in bar


class DesignOptimizer:
    """Gradient optimisation of one metric over a :class:`DesignSpace` (module docstring).  Build once;
    ``run(starts)`` any number of times (the cycle evaluator, its solvers and collocation problems are
    kept)."""

    def __init__(self, engine: Engine, space: DesignSpace, objective: str = "net_power_w",
                 direction: Literal["maximize", "minimize"] = "maximize",
                 constraints: list[Constraint] | None = None, options: OptimizerOptions | None = None) -> None:
        engine = engine_of(engine, space)  # the space's engine: it carries the design's friction laws
        self.engine, self.space = engine, space
        self.options = options or OptimizerOptions()
        problems = []
        for where, metric in [("objective.metric", objective)] + [
                (f"constraints.[{i}].metric", c.metric) for i, c in enumerate(constraints or [])]:
            problem = metric_problem(metric, engine)
            if problem:
                problems.append(f"{where}: {problem}")
        if direction not in ("maximize", "minimize"):
            problems.append(f"objective.direction: {direction!r} (allowed: maximize, minimize)")
        if problems:
            raise DesignError("invalid optimisation problem:\n" + "\n".join(f"  - {p}" for p in problems))
        self.objective, self.direction = objective, direction
        self.sign = -1.0 if direction == "maximize" else 1.0
        self.constraints = list(constraints or [])
        self.metrics = list(dict.fromkeys([objective] + [c.metric for c in self.constraints]))
        # a trial design that the continuation cannot reach gets the pipeline from the nearest cycle's state,
        # cut short (2 map steps, 1 extrapolation round, 2 schedule updates): SLSQP's next step is cheaper than
        # the pipeline's robust path
        pss = PSSOptions(n_intervals=self.options.n_intervals, ipopt=False, early_death=True, map_steps=2,
                         rre_rounds=1, max_schedule_updates=2)
        self.evaluator = CycleEvaluator(engine, space, EvaluatorOptions(pss=pss))
        self.figures = DesignFigures(space)
        self._reset_counters()

    def _reset_counters(self) -> None:
        self.history: list[dict[str, Any]] = []
        self.cycle_solves = 0
        self.schedule_changes = 0
        self.failed_trials = 0
        self._failed: dict[bytes, str] = {}
        self._t0 = time.perf_counter()

    # ---- one trial design ------------------------------------------------------------------------------
    def _cycle(self, p: np.ndarray) -> tuple[PSSResult, str]:
        """The cycle at ``p`` (the trial design ``self._trial_design``) and how it was found: Newton from the
        tangent prediction of the nearest solved cycle of each schedule ('continuation'); else a schedule
        re-derived from one simulated cycle ('re-derived schedule', 'new schedule (one cycle)'); else, for a
        trial design farther than ``pipeline_distance`` from every solved cycle, the periodic solver's
        pipeline from the nearest cycle's state ('pipeline', 'new schedule (pipeline)').  :class:`_TrialFailed`
        when none gives a usable (stable, consistent) cycle."""
        u = self.space.to_unit(self._trial_design)
        nearest = sorted(self._anchors, key=lambda a: float(np.linalg.norm(a[0] - u)))
        self.cycle_solves += 1
        # the tangent prediction from the nearest solved cycle of each schedule (up to 3 schedules): on
        # either side of a change of the event order one of them holds
        tried: set = set()
        for u_b, other, tangent_b in nearest:
            key = other.schedule.structure_key()
            if key in tried or len(tried) >= 3:
                continue
            tried.add(key)
            result = self._predicted(other, tangent_b, u - u_b, p)
            if result is not None and self._usable(result):
                return result, "continuation"
        u_a, anchor, tangent = nearest[0]
        solver = self.evaluator.solver
        result = self._rescheduled(anchor, tangent, u - u_a, p)
        if result is not None and self._usable(result):
            return result, self._schedule_note(result, anchor, "one cycle")
        if float(np.linalg.norm(u - u_a)) < self.options.pipeline_distance:
            # close to a solved cycle, the prediction and the re-derived schedule both failed: typically two
            # events about to coincide (a phase of vanishing duration), where the pipeline fails too
            raise _TrialFailed(f"no cycle on either side of a change of the event order near the design at "
                               f"distance {float(np.linalg.norm(u - u_a)):.3g}")
        col = anchor.collocation
        result = solver.solve(p, col.x0, col.u[0], on_section=True, warmup_cycles=2, fallback=False)
        if result.verdict == "cycle" and self._usable(result):
            return result, self._schedule_note(result, anchor, "pipeline")
        if result.verdict == "cycle":
            radius = result.spectral_radius
            if radius is not None and radius >= self.options.max_spectral_radius:
                raise _TrialFailed(f"unstable cycle (spectral radius {radius:.4f} >= "
                                   f"{self.options.max_spectral_radius})")
            raise _TrialFailed(f"a cycle that leaves its schedule or has no stability figures: {result.message}")
        raise _TrialFailed(f"{result.verdict}: {result.message}")

    def _schedule_note(self, result: PSSResult, anchor: PSSResult, how: str) -> str:
        """How a cycle off the anchor's schedule was found ('new schedule (<how>)', counted in
        ``schedule_changes``; '<how>' when its schedule has the anchor's structure)."""
        if result.schedule.structure_key() == anchor.schedule.structure_key():
            return "re-derived schedule" if how == "one cycle" else how
        self.schedule_changes += 1
        return f"new schedule ({how})"

    def _predicted(self, anchor: PSSResult, tangent: np.ndarray | None, du: np.ndarray,
                   p: np.ndarray) -> PSSResult | None:
        """Newton on the anchor's schedule and mesh from the first-order prediction w_a + (dw/du) du (the
        cycle's tangent, from the gradient computation at the anchor), which stays in Newton's region of
        convergence for steps many times longer than the anchor itself (the smoothed valve laws make the
        collocation equations stiffly nonlinear in the design)."""
        if tangent is None:
            return None
        problem = anchor.problem
        t0 = time.perf_counter()
        # the collocation's own Newton (with a friction frequency tied to the period, on the tied system)
        sol = problem.solve(p, anchor.collocation.w + tangent @ du, method="newton")
        if not sol.success and sol.max_defect > NEARLY_CONVERGED:
            return None  # beyond the prediction's reach (typically: the event order changes)
        sol.success = True
        result = PSSResult("cycle", "", self.engine, p, schedule=anchor.schedule, collocation=sol,
                           timings={"solve_s": time.perf_counter() - t0}, problem=problem)
        return finish(result, self.evaluator.options.pss)

    def _rescheduled(self, anchor: PSSResult, tangent: np.ndarray | None, du: np.ndarray,
                     p: np.ndarray) -> PSSResult | None:
        """The schedule re-derived from one simulated cycle from the predicted cycle start (the anchor's
        cycle moved along its tangent), then collocation (Newton) on it: the cheap way across a change of
        the event order."""
        if tangent is None:
            return None
        problem, solver = anchor.problem, self.evaluator.solver
        options = self.evaluator.options.pss
        predicted = np.asarray(problem._unpack(anchor.collocation.w + tangent @ du)[0])[:, 0]
        sim = solver.lean_simulator(p)
        # from the predicted cycle start; when the prediction lies beyond a physical limit (the tangent
        # extrapolated past the cylinder head, a branch emptied), from the anchor's own cycle start
        result = None
        for x0 in (predicted, anchor.collocation.x0):
            try:
                run = sim.run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1, x0=x0,
                              u0=anchor.collocation.u[0], start_on_section=True, min_stroke=options.min_stroke)
                result = self._from_run(sim, run, p)
            except (SimulationError, ScheduleError, RuntimeError, np.linalg.LinAlgError):
                continue
            if result.verdict == "cycle":
                return result
        return result

    def _from_run(self, sim, run, p: np.ndarray) -> PSSResult:
        """Collocation (Newton) on the schedule of a simulated cycle; when Newton stalls near a cycle whose
        events differ, on the schedule of one cycle simulated from where it stalled; else after one Newton
        step on the cycle map."""
        solver, options = self.evaluator.solver, self.evaluator.options.pss
        result = _nearly(solve_from_run(self.engine, p, sim, run, options, {}, run.cycles, solver.fine,
                                        method="newton"), options)
        if result.verdict == "cycle":
            return result
        sol = result.collocation
        if sol is not None and sol.max_defect < 1e-3:
            # Newton stalled close to a cycle whose events differ from the simulated cycle's (a check valve
            # in another regime at the cycle start): the schedule of one cycle simulated from there
            try:
                again = sim.run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1, x0=sol.x0,
                                u0=sol.u[0], start_on_section=True, min_stroke=options.min_stroke)
                result = _nearly(solve_from_run(self.engine, p, sim, again, options, {}, again.cycles, solver.fine,
                                                method="newton"), options)
                if result.verdict == "cycle":
                    return result
            except (SimulationError, ScheduleError):
                pass
        # the simulated cycle is not periodic enough for Newton: one Newton step on the cycle map first
        x_new, schedule = map_newton_step(self.engine, sim, run, p, options, solver.coarse)
        return _nearly(solve_from_schedule(self.engine, p, sim, schedule, x_new, options, {}, run.cycles,
                                           solver.fine, method="newton"), options)

    def _usable(self, result: PSSResult) -> bool:
        sol = result.collocation
        if result.verdict != "cycle" or sol is None or np.any(sol.durations <= 0):
            return False
        if check_consistency(self.engine, result.schedule, sol):
            return False
        radius = result.spectral_radius
        return radius is not None and radius < self.options.max_spectral_radius

    def _rows(self, figures: dict[str, Figure]) -> tuple[np.ndarray, np.ndarray, list[tuple[int, float]]]:
        """Scaled constraint rows c >= 0, their gradients, and each row's constraint (index) and scale."""
        cs, dcs, owners = [], [], []
        for k, con in enumerate(self.constraints):
            fig = figures[con.metric]
            head = con.metric.partition(".")[0]
            scale = _ROW_SCALE.get(metric_dimension(con.metric))
            along = head in ALONG
            for bound, sense in ((con.lower, 1.0), (con.upper, -1.0)):
                if bound is None:
                    continue
                s = scale or max(abs(bound), abs(self._reference.get(con.metric, 0.0)), 1e-12)
                # where the bound is on its extreme's side (clearance >= margin at every point, pressure <= a
                # limit at every point): one row per profile, its extreme over the mesh points (the dead
                # centres are mesh points, so the extreme is smooth while the schedule holds; a fixed number
                # of rows whatever the mesh); the extreme of the whole metric otherwise
                if along and ((sense > 0 and fig.extreme == "min") or (sense < 0 and fig.extreme == "max")):
                    values, grads = fig.extremes()
                else:
                    values, grads = np.array([fig.value]), fig.value_gradient[None, :]
                cs.append(sense * (values - bound) / s)
                dcs.append(sense * grads / s)
                owners += [(k, s)] * values.size
        n = len(self.space.variables)
        if not cs:
            return np.zeros(0), np.zeros((0, n)), []
        return np.concatenate(cs), np.vstack(dcs), owners

    def _iterate(self, u: np.ndarray) -> _Iterate:
        key = np.asarray(u, dtype=float).round(15).tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        if key in self._failed:
            raise _TrialFailed(self._failed[key])  # tried already (a restart retracing its steps)
        t0 = time.perf_counter()
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        design = self.space.from_unit(u)
        row: dict[str, Any] = {"start": self._start_index, **design}
        try:
            check = self.space.check(design)
            if not check.valid:
                raise _TrialFailed(f"invalid design: {check.message}")
            self._trial_design = design
            result, how = self._cycle(check.p)
            figures = self.figures.evaluate(result, design, self.metrics)
        except _TrialFailed as exc:
            self.failed_trials += 1
            self._failed[key] = str(exc)
            row.update({"status": "failed", "message": str(exc), "wall_time_s": time.perf_counter() - t0})
            self.history.append(row)
            raise
        obj = figures[self.objective]
        f = self.sign * obj.value / self._objective_scale
        df = self.sign * obj.value_gradient / self._objective_scale
        c, dc, owners = self._rows(figures)
        it = _Iterate(u, design, result, figures, f, df, c, dc, owners, how)
        self._anchors.append((u, result, self.figures.tangent))
        self._cache = (key, it)
        row.update({"status": how, self.objective: obj.value, "violation": it.violation,
                    "spectral_radius": result.spectral_radius,
                    **{c.metric: figures[c.metric].value for c in self.constraints},
                    "wall_time_s": time.perf_counter() - t0, "elapsed_s": time.perf_counter() - self._t0})
        self.history.append(row)
        if self.options.verbose:
            print(f"  {self.objective} {obj.value:.6g}  violation {it.violation:.2e}  [{how}]  "
                  f"{self.space.describe(design)}")
        if it.violation <= self.options.feasibility_tolerance and (self._best is None or it.f < self._best.f):
            self._best = it
        return it

    # ---- one start ---------------------------------------------------------------------------------------
    def _begin(self, result: PSSResult, design: dict[str, float]) -> np.ndarray:
        """Start from the solved cycle ``result`` of ``design``: it is the only anchor, nothing cached, no best
        yet, and the start's metric values scale the objective and the constraint rows.  Returns its point
        of the unit cube."""
        u = self.space.to_unit(design)
        figures = self.figures.evaluate(result, design, self.metrics)
        self._anchors, self._cache, self._best = [(u, result, self.figures.tangent)], None, None
        self._reference = {m: figures[m].value for m in self.metrics}
        self._objective_scale = max(abs(self._reference[self.objective]), 1e-12)
        return u

    def _run_start(self, index: int, start: dict[str, float]) -> StartOutcome:
        """SLSQP from ``start`` in a sequence of trust boxes (module docstring): a box of half width
        ``trust_radius`` around the current best design; a run that ends on the box's edge moves the box
        there (and doubles it), a failed trial design halves it around the best verified design."""
        t0 = time.perf_counter()
        metrics = self.evaluator.evaluate(start)
        outcome = StartOutcome(index, dict(start), metrics.verdict)
        self._start_index = index
        self.cycle_solves += 1
        if not metrics.feasible:
            outcome.status = f"skipped: {metrics.verdict} ({metrics.message})"
            outcome.wall_time_s = time.perf_counter() - t0
            return outcome
        u = self._begin(self.evaluator.last_result, start)
        outcome.start_objective = self._reference[self.objective]
        first = self._iterate(u)
        radius = self.options.trust_radius
        status, iterations, evaluations = "", 0, 0
        for restart in range(self.options.max_restarts + 1):
            outcome.restarts = restart
            lo, hi = np.maximum(0.0, u - radius), np.minimum(1.0, u + radius)
            n_before = len(self.history)
            try:
                res = minimize(lambda z: self._iterate(z).f, u, jac=lambda z: self._iterate(z).df, method="SLSQP",
                               bounds=list(zip(lo, hi, strict=True)),
                               constraints=[{"type": "ineq", "fun": lambda z: self._iterate(z).c,
                                             "jac": lambda z: self._iterate(z).dc}] if first.c.size else [],
                               options={"maxiter": self.options.max_iterations, "ftol": self.options.tolerance})
            except _TrialFailed as exc:
                evaluations += len(self.history) - n_before
                best = self._best or first
                u, radius = best.u.copy(), radius / 2
                self._cache = (best.u.round(15).tobytes(), best)
                status = f"trust box halved to {radius:.3g} after a failed trial design ({exc})"
                if radius < 1e-2:
                    break  # the best design is hemmed in by designs without a usable cycle
                continue
            iterations += int(res.nit)
            evaluations += len(self.history) - n_before
            status = f"SLSQP: {res.message} (status {res.status})"
            best = self._best or self._iterate(res.x)
            on_edge = np.any(((np.abs(best.u - lo) < 1e-6) & (lo > 0)) | ((np.abs(best.u - hi) < 1e-6) & (hi < 1)))
            moved = float(np.max(np.abs(best.u - u)))
            u = best.u.copy()
            self._cache = (best.u.round(15).tobytes(), best)
            if on_edge:
                radius = min(0.5, 2 * radius)  # the optimum lies beyond the box: move it and widen it
                continue
            if res.success or moved < 1e-9:
                break
        best = self._best
        outcome.iterations, outcome.evaluations, outcome.status = iterations, evaluations, status
        if best is not None:
            outcome.design, outcome.objective, outcome.feasible = dict(best.design), best.figures[self.objective].value, True
            self._best_of_start = best
        else:
            outcome.status += " (no feasible design found from this start)"
            self._best_of_start = None
        outcome.wall_time_s = time.perf_counter() - t0
        return outcome

    # ---- the study -----------------------------------------------------------------------------------------
    def run(self, starts: int | list[dict[str, float]] = 1, seed: int = 0, jobs: int = 1) -> OptimizationResult:
        """Optimise from ``starts`` designs (an int: the baseline and ``starts - 1`` Latin-hypercube designs;
        or a list of designs), the starts in ``jobs`` worker processes (forked from this one, so they share
        its solvers' set-up; the best design is then re-solved here).  Never raises for a bad design or a
        solver failure: the result says why."""
        self._reset_counters()
        t0 = time.perf_counter()
        baseline = self.space.baseline
        if isinstance(starts, int):
            designs = [baseline] + (self.space.sample(starts - 1, seed=seed, method="lhs") if starts > 1 else [])
        else:
            designs = [self.space.complete(d) for d in starts]
        base_metrics = self.evaluator.evaluate(baseline)
        base_result = self.evaluator.last_result if base_metrics.has_cycle else None
        outcomes, bests = [], []
        if jobs > 1 and len(designs) > 1:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            global _FORKED
            _FORKED = self
            history, solves, changes, failed = [], self.cycle_solves, self.schedule_changes, self.failed_trials
            with ProcessPoolExecutor(min(jobs, len(designs)), mp_context=mp.get_context("fork")) as pool:
                for outcome, rows, counts in pool.map(_run_forked_start, list(enumerate(designs))):
                    outcomes.append(outcome)
                    history += rows
                    solves, changes, failed = solves + counts[0], changes + counts[1], failed + counts[2]
                    if outcome.feasible:
                        bests.append((outcome, None))
            _FORKED = None
            self.history, self.cycle_solves, self.schedule_changes, self.failed_trials = history, solves, changes, failed
        else:
            for k, d in enumerate(designs):
                outcome = self._run_start(k, d)
                outcomes.append(outcome)
                if outcome.feasible:
                    bests.append((outcome, self._best_of_start))
        base_value = _metric_of(base_metrics, self.objective, self.space) if base_metrics.feasible else None
        result = OptimizationResult(
            success=False, message="", objective=self.objective, direction=self.direction, design={},
            objective_value=None, baseline_design=baseline, baseline_value=base_value, metrics=None,
            baseline=base_metrics, confirmed=None, starts=outcomes, cycle_solves=self.cycle_solves,
            failed_trials=self.failed_trials, iterations=sum(o.iterations for o in outcomes),
            history=self.history, baseline_result=base_result)
        if not bests:
            result.message = ("no start reached a feasible design with a stable cycle: "
                              + "; ".join(f"start {o.index}: {o.status}" for o in outcomes))
            result.schedule_changes = self.schedule_changes
            result.wall_time_s = time.perf_counter() - t0
            return result
        # by the objective itself (each start scales its SLSQP objective by its own start value)
        bests.sort(key=lambda pair: self.sign * pair[0].objective)
        optima: list[dict[str, Any]] = []
        for outcome, _ in bests:
            value, u = outcome.objective, self.space.to_unit(outcome.design)
            if any(np.linalg.norm(u - np.asarray(o["u"])) < self.options.distinct_distance
                   or abs(value - o["objective"]) <= 1e-4 * abs(o["objective"]) for o in optima):
                for o in optima:
                    if np.linalg.norm(u - np.asarray(o["u"])) < self.options.distinct_distance:
                        o["starts"].append(outcome.index)
                continue
            optima.append({"design": dict(outcome.design), "objective": value, "u": u.tolist(),
                           "starts": [outcome.index]})
        best_outcome, best = bests[0]
        if best is None:  # solved in a worker process: the best design's cycle and figures again, here
            best = self._regenerate(best_outcome)
        result.optima = optima
        result.design = dict(best.design)
        result.objective_value = best.figures[self.objective].value
        result.metrics = metrics_from_result(best.result, best.design)
        result.parameters = best.result.p.copy()
        result.constraint_values, result.bound_multipliers, result.kkt_residual = self._kkt(best)
        confirmed = self._confirm(best)
        result.confirmed = confirmed[0]
        result.result = confirmed[1]
        if self.options.verify_time_stepping:
            result.time_stepping = self.time_stepping_check(best.result.p, confirmed[0], confirmed[1] or best.result)
        result.schedule_changes = self.schedule_changes
        result.cycle_solves = self.cycle_solves
        result.failed_trials = self.failed_trials
        result.wall_time_s = time.perf_counter() - t0
        conf_value = None if confirmed[0] is None else _metric_of(confirmed[0], self.objective, self.space)
        result.success = confirmed[0] is not None and confirmed[0].feasible
        note = (f"confirmed with {self.options.confirm_intervals} intervals: {conf_value:.6g}"
                if conf_value is not None else f"NOT confirmed: {confirmed[0].message if confirmed[0] else ''}")
        result.message = (f"{self.objective} {result.objective_value:.6g} (baseline "
                          f"{base_value if base_value is None else f'{base_value:.6g}'}), start {best_outcome.index}: "
                          f"{best_outcome.status}; {len(optima)} distinct optimum(s) from {len(bests)} of "
                          f"{len(designs)} starts; {note}")
        return result

    def _regenerate(self, outcome: StartOutcome) -> _Iterate:
        """The iterate of a start's best design, solved again in this process (after parallel starts)."""
        metrics = self.evaluator.evaluate(outcome.design)
        if not metrics.feasible:
            raise RuntimeError(f"the best design of start {outcome.index} gives {metrics.verdict} when solved again: "
                               f"{metrics.message}")
        self._start_index = outcome.index
        u = self._begin(self.evaluator.last_result, outcome.design)
        n = len(self.history)
        it = self._iterate(u)
        del self.history[n:]  # not a trial of the optimisation
        return it

    def _kkt(self, it: _Iterate) -> tuple[list[dict[str, Any]], dict[str, float], float]:
        """Constraint values, multipliers and the relative KKT residual at ``it`` (module docstring).  A
        multiplier (>= 0) is the objective's loss per unit tightening of the bound (objective units per
        constraint unit: e.g. W per metre of clearance margin); 0 for an inactive constraint."""
        tol = 1e-5
        active = np.where(it.c <= tol)[0] if it.c.size else np.zeros(0, dtype=int)
        columns = [it.dc[i] for i in active]
        names = [("row", int(i)) for i in active]
        for j, v in enumerate(self.space.variables):
            if it.u[j] <= 1e-7:
                columns.append(np.eye(it.u.size)[j])
                names.append(("lower", v.name))
            elif it.u[j] >= 1 - 1e-7:
                columns.append(-np.eye(it.u.size)[j])
                names.append(("upper", v.name))
        # minimisation of f subject to c >= 0: grad f = sum_i lambda_i grad c_i, lambda >= 0
        if columns:
            A = np.array(columns).T
            lam, res = nnls(A, it.df)
        else:
            lam, res = np.zeros(0), float(np.linalg.norm(it.df))
        residual = float(res / max(np.linalg.norm(it.df), 1e-300))
        per_constraint = np.zeros(len(self.constraints))
        bound_mult: dict[str, float] = {}
        for (kind, ref), value in zip(names, lam, strict=True):
            if kind == "row":
                k, s = it.owners[ref]
                per_constraint[k] += value * self._objective_scale / s
            else:
                v = self.space.variable(ref)
                width = (math.log(v.upper / v.lower) * it.design[v.name]) if v.log else (v.upper - v.lower)
                bound_mult[f"{ref}.{kind}"] = float(value * self._objective_scale / width)
        values = []
        for k, con in enumerate(self.constraints):
            fig = it.figures[con.metric]
            values.append({"metric": con.metric, "min": con.lower, "max": con.upper, "value": fig.value,
                           "satisfied": bool((con.lower is None or fig.value >= con.lower - 1e-9 * abs(con.lower))
                                             and (con.upper is None or fig.value <= con.upper + 1e-9 * abs(con.upper))),
                           "multiplier": float(per_constraint[k])})
        return values, bound_mult, residual

    def _confirm(self, it: _Iterate) -> tuple[CycleMetrics | None, PSSResult | None]:
        """The optimum through the periodic solver's pipeline on the mesh of ``flpee pss``
        (``confirm_intervals``): from the optimum's own cycle state (a two-cycle warm-up, a new schedule and
        mesh), and, if that gives no stable cycle, from the engine file's initial state."""
        solver = PeriodicSolver(self.engine, PSSOptions(n_intervals=self.options.confirm_intervals, ipopt=False))
        col = it.result.collocation
        result = solver.solve(it.result.p, col.x0, col.u[0], on_section=True, warmup_cycles=2, fallback=False)
        if result.verdict != "cycle" or result.stable is not True:
            result = solver.solve(it.result.p, fallback=False)
        return metrics_from_result(result, it.design), result

    def time_stepping_check(self, p: np.ndarray, reference: CycleMetrics | None,
                            cycle: PSSResult | None = None) -> dict[str, Any]:
        """Time-stepping of the design to a periodic cycle with the engine's own simulator, as ``flpee simulate
        --until-periodic`` with the overlay of the design (the frequency of the laws tied to the cycle declared
        as the reference cycle's 1/period, as :meth:`DesignSpace.overlay` writes it): from the engine file's initial state; if the start-up from there fails (a
        branch emptied, the liquid at a cylinder head), from the start of ``cycle`` (the optimum's periodic
        cycle), which the result's ``start`` says.  Its net power, period, efficiency and smallest
        clearances, against ``reference``."""
        from ..simulate import Simulator
        from ..summary import cycle_summary

        t0 = time.perf_counter()
        if reference is not None and reference.period_s:  # laws tied to the cycle: at its frequency, declared
            p = p.copy()
            p[[self.engine.param_index(path) for path in cycle_frequency_paths(self.engine.config)]] = 1.0 / reference.period_s
        sim = Simulator(self.engine, p)
        start, note = "engine file's initial state", ""
        try:
            run = sim.run(until_periodic=True)
        except SimulationError as exc:
            if cycle is None or cycle.collocation is None:
                return {"status": "failed", "message": f"time-stepping from the engine's initial state: {exc}",
                        "converged": False, "wall_time_s": time.perf_counter() - t0}
            note = f"the start-up from the engine file's initial state fails: {exc}"
            start = "the optimum's periodic cycle"
            run = sim.run(until_periodic=True, x0=cycle.collocation.x0, u0=cycle.collocation.u[0],
                          start_on_section=True)
        s = cycle_summary(run)
        t_a = run.sections[-2][0] if len(run.sections) >= 2 else 0.0
        head, bottom = clearances(self.engine, p, run.output_array()[run.t >= t_a - 1e-12])  # the last cycle
        clear = {**{f"head.{b}": v for b, v in head.items()}, **{f"bottom.{b}": v for b, v in bottom.items()}}
        out = {"status": run.status, "converged": bool(run.converged), "cycles": run.cycles, "start": start,
               "note": note, "wall_time_s": time.perf_counter() - t0, "net_power_w": s["net_power_w"],
               "period_s": s["period_s"], "efficiency": s["efficiency"], "min_clearance_m": min(clear.values()),
               "clearances_m": clear}
        if reference is not None and reference.net_power_w and s["net_power_w"] is not None:
            out["net_power_difference"] = (s["net_power_w"] - reference.net_power_w) / abs(reference.net_power_w)
            out["period_difference"] = (s["period_s"] - reference.period_s) / reference.period_s
        return out


_FORKED: DesignOptimizer | None = None  # the optimiser that forked the worker processes of parallel starts


def _run_forked_start(job: tuple[int, dict[str, float]]) -> tuple[StartOutcome, list[dict[str, Any]], tuple]:
    """One start in a worker process (forked: the optimiser is inherited, not pickled)."""
    opt = _FORKED
    opt._reset_counters()
    outcome = opt._run_start(*job)
    return outcome, opt.history, (opt.cycle_solves, opt.schedule_changes, opt.failed_trials)


#: max|g| at which a Newton solve that stalls (line search at the round-off floor of an ill-conditioned
#: Jacobian) still counts as converged inside the optimiser: the collocation solution's own success
#: threshold (``CollocationSolution.success``: defect < 1e-6); the objective's error is of order 1e-7
NEARLY_CONVERGED = 1e-6


def _nearly(result: PSSResult, options: PSSOptions) -> PSSResult:
    """A collocation result that failed only because Newton stalled below :data:`NEARLY_CONVERGED` (and keeps
    its schedule), finished as a cycle; any other result unchanged."""
    sol = result.collocation
    if (result.verdict != "failed" or sol is None or sol.max_defect > NEARLY_CONVERGED or result.schedule is None
            or check_consistency(result.engine, result.schedule, sol)):
        return result
    sol.success = True
    result.verdict = "cycle"
    return finish(result, options)


def _metric_of(metrics: CycleMetrics, metric: str, space: DesignSpace) -> float | None:
    from .study import metric_value

    p = space.check(metrics.design).p if metrics.design else space.engine.p_values
    return metric_value(metrics, metric, space, p)


def optimize(engine: Engine, space: DesignSpace, objective: str = "net_power_w",
             direction: Literal["maximize", "minimize"] = "maximize",
             constraints: list[Constraint | tuple[str, float | None, float | None]] | None = None,
             starts: int | list[dict[str, float]] = 1, seed: int = 0,
             options: OptimizerOptions | None = None) -> OptimizationResult:
    """Optimise ``objective`` over ``space`` (module docstring); ``constraints`` as :class:`Constraint` or
    ``(metric, lower, upper)`` in SI.  ``flpee optimize STUDY.yaml`` from a study file."""
    cons = [c if isinstance(c, Constraint) else Constraint(*c) for c in (constraints or [])]
    return DesignOptimizer(engine, space, objective, direction, cons, options).run(starts, seed=seed)


__all__ = ["Constraint", "DesignOptimizer", "OptimizationDefinition", "OptimizationResult", "OptimizeSpec",
           "OptimizerOptions", "StartOutcome", "build_optimizer", "load_optimization", "optimize"]
