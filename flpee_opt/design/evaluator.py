"""The cycle evaluator: one engine design in, its periodic cycle's figures out, fast and without exceptions.

``CycleEvaluator(engine, space).evaluate(design) -> CycleMetrics``.  The evaluator keeps one
:class:`~flpee_opt.periodic.pss.PeriodicSolver` (its simulators and its collocation problems, cached by
schedule structure) for all designs, and the stable cycles it has found:

1. the design is checked (:meth:`DesignSpace.check`: bounds and the engine file's rules); an invalid
   design is the verdict ``invalid_design`` with the rule it broke;
2. **warm start of the slow states**: the pipeline of ``periodic_steady_state`` (warm-up, Newton step on
   the cycle map, event-aligned collocation, Floquet multipliers) runs from the engine's own initial
   state, except for the slow states -- mass and temperature of the gas spaces of fixed volume, the
   buffer tank and the heater, which take hundreds of cycles to settle and do not depend on the columns'
   geometry -- taken from the cycle of the nearest design already solved with a stable cycle (distance
   in the unit cube of the design space).  The warm-up then starts near the operating pressure and the
   collocation converges in a few Newton iterations (on the 50 random U-engine designs of the benchmark:
   median Newton time 0.022 s instead of 0.084 s).  If that gives no cycle, the pipeline runs again from
   the engine's own start, which decides;
3. options (:class:`EvaluatorOptions`): by default 60 collocation intervals, no IPOPT after Newton fails
   (it costs up to 300 iterations on a design without a cycle) and early recognition of a dying engine
   (``PSSOptions.early_death``);
4. when the pipeline fails or finds an unstable cycle, before the time-stepping fallback (hundreds of
   cycles) decides: one more attempt from the engine's own warm-up with the neighbour's slow states
   (``CycleEvaluator._warm_start``).  Design #14 of the benchmark is the case: its warm-up stops with the
   tank below the relief pressure and Newton finds the unstable cycle with the discharge valve shut.

Reproducibility: a collocation problem is cached by schedule structure and keeps the mesh laid out for the
first design of that structure, so the figures of one design can differ by the difference of two mesh
errors (up to ~6e-4 relative in net power at 60 intervals, measured by the study tests) depending on the
designs evaluated before it; the verdict does not.  Use 120 intervals (the mesh of ``flpee pss``) where
that matters.

Starting a design from its neighbour's whole cycle state is not faster: random designs lie too far apart,
and a neighbour's stroke can overshoot the new cylinders.  A warm start finds the stable cycle nearest to
the neighbour's operating point: an engine with two stable cycles at one design would need time-stepping
from its own start to tell which one it reaches.

Verdicts: ``stable_cycle``, ``unstable_cycle`` (a periodic solution with a Floquet multiplier outside
the unit circle: the engine cannot run on it), ``no_cycle`` (no self-sustained cycle: the engine stops),
``invalid_design``, ``solver_failed`` (with the solver's status).  Each comes with a plain message.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..model import Engine
from ..periodic.pss import PeriodicSolver, PSSOptions, PSSResult
from .space import DesignSpace, engine_of

VERDICTS = ("stable_cycle", "unstable_cycle", "no_cycle", "invalid_design", "solver_failed")


@dataclass
class EvaluatorOptions:
    """Options of :class:`CycleEvaluator`.

    ``pss``: the periodic solver's options.  Default: those of ``flpee pss`` with 60 collocation intervals
    instead of 120 (half the Newton cost, for accuracy figures see ``benchmarks/README.md``),
    ``ipopt=False`` and ``early_death=True`` (:class:`PSSOptions`); pass
    ``PSSOptions(ipopt=False, early_death=True)`` for the mesh of ``flpee pss``.  ``warm_start``: the slow states from
    the nearest stable design already solved (module docstring, steps 2 and 4); ``warm_start_max_distance``: only from designs this close (Euclidean
    distance in the unit cube of the design space; ``inf``: any); ``warm_start_cycles``: warm-up cycles
    from the warm-start state before the Newton step on the cycle map; ``history``: stable cycles
    kept for warm starts.
    """

    pss: PSSOptions = field(default_factory=lambda: PSSOptions(n_intervals=60, ipopt=False, early_death=True))
    warm_start: bool = True
    warm_start_max_distance: float = math.inf
    warm_start_cycles: int = 2
    history: int = 400


@dataclass
class CycleMetrics:
    """The figures of one design's periodic cycle (SI units; ``None`` where there is no cycle).

    Powers are cycle means (W): ``net_power_w`` = pneumatic + generator power; ``pneumatic_power_w`` is
    the indicated work of the gas spaces on the liquid minus what leaves as surplus-air expansion work
    (``summary.cycle_summary``); ``efficiency`` = net power / heat input from the hot walls.
    Clearances (m) are the smallest distances over the cycle's collocation points between each branch's
    liquid level and its cylinder head (``clearance_head_m``) and its bottom (``clearance_bottom_m``).
    """

    verdict: str
    message: str
    design: dict[str, float] = field(default_factory=dict)
    period_s: float | None = None
    frequency_hz: float | None = None
    net_power_w: float | None = None
    pneumatic_power_w: float | None = None
    generator_power_w: float | None = None
    heat_input_w: float | None = None
    efficiency: float | None = None
    delivered_mass_flow_kg_s: float | None = None
    stroke_m: dict[str, float] = field(default_factory=dict)
    clearance_head_m: dict[str, float] = field(default_factory=dict)
    clearance_bottom_m: dict[str, float] = field(default_factory=dict)
    pressure_min_pa: dict[str, float] = field(default_factory=dict)
    pressure_max_pa: dict[str, float] = field(default_factory=dict)
    spectral_radius: float | None = None
    method: str = ""
    iterations: int | None = None
    wall_time_s: float = 0.0
    warm_start: bool = False
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def has_cycle(self) -> bool:
        return self.verdict in ("stable_cycle", "unstable_cycle")

    @property
    def feasible(self) -> bool:
        """A cycle the engine can run on."""
        return self.verdict == "stable_cycle"

    @property
    def min_clearance_m(self) -> float | None:
        values = list(self.clearance_head_m.values()) + list(self.clearance_bottom_m.values())
        return min(values) if values else None

    def to_row(self) -> dict[str, Any]:
        """One flat row (for ``pandas.DataFrame``): design variables, verdict, figures, per-column and
        per-branch/chamber entries as ``stroke_m.<column>``, ``clearance_head_m.<branch>``, ...."""
        row: dict[str, Any] = dict(self.design)
        for key, value in asdict(self).items():
            if key in ("design", "timings_s"):
                continue
            if isinstance(value, dict):
                row.update({f"{key}.{k}": v for k, v in value.items()})
            else:
                row[key] = value
        return row


class CycleEvaluator:
    """Evaluates designs of ``engine`` in ``space`` (see module docstring).  Build once; ``evaluate`` many
    times: the solvers and the solved cycles are kept across calls.  With a space, the designs run on the
    space's engine (``space.engine``: the engine given to ``DesignSpace.from_spec`` with the geometric
    friction laws of the design, see :mod:`flpee_opt.design.space`)."""

    def __init__(self, engine: Engine, space: DesignSpace | None = None, options: EvaluatorOptions | None = None):
        engine = engine_of(engine, space)
        self.engine = engine
        self.space = space
        self.options = options or EvaluatorOptions()
        self.solver = PeriodicSolver(engine, self.options.pss)
        # the slow states: mass and temperature of the gas spaces of fixed volume (buffer tank, heater)
        self._slow = [engine.state_index(f"{c.name}.{q}") for c in engine.config.chambers if c.volume is not None
                      for q in ("m", "T")]
        self._solved: list[tuple[np.ndarray, PSSResult]] = []  # (unit-cube point, stable result)
        self.n_evaluations = 0
        self.last_result: PSSResult | None = None  # the periodic solver's result of the last evaluation

    # ---------------------------------------------------------------------------------------------
    def evaluate(self, design: dict[str, float] | None = None) -> CycleMetrics:
        """The cycle of ``design`` ({variable: SI value}; None or {}: the engine file's own values).  Never
        raises: an invalid design, a dying engine or a failed solver are verdicts with a message."""
        t0 = time.perf_counter()
        self.n_evaluations += 1
        design = dict(design or {})
        try:
            metrics = self._evaluate(design)
        except Exception as exc:  # noqa: BLE001 - an evaluator never raises; the message keeps the cause
            metrics = CycleMetrics("solver_failed", f"internal error while evaluating the design: "
                                                    f"{type(exc).__name__}: {exc}", design=design)
        metrics.wall_time_s = time.perf_counter() - t0
        return metrics

    def evaluate_many(self, designs: list[dict[str, float]]) -> list[CycleMetrics]:
        return [self.evaluate(d) for d in designs]

    # ---------------------------------------------------------------------------------------------
    def _evaluate(self, design: dict[str, float]) -> CycleMetrics:
        if self.space is None:
            if design:
                return CycleMetrics("invalid_design", f"no design space: cannot set {sorted(design)}", design=design)
            p, z = self.engine.p_values.copy(), np.zeros(0)
        else:
            if not design:
                design = self.space.baseline
            check = self.space.check(design)
            if not check.valid:
                return CycleMetrics("invalid_design", check.message, design=design)
            p, z = check.p, self.space.to_unit(check.design)
        result, warm = None, False
        neighbour = self._neighbour(z)
        if neighbour is not None:
            # the engine's own start, with the slow states (buffer tank, heater) of the nearest solved cycle
            x0 = self._with_slow_states(np.asarray(self.engine.initial_state(p)).ravel(), neighbour)
            result, warm = self.solver.solve(p, x0, fallback=False), True
        if result is None or result.verdict != "cycle":
            result, warm = self.solver.solve(p, fallback=False), False  # from the engine's own start
        if result.needs_fallback and neighbour is not None:
            # before the time-stepping fallback (hundreds of cycles), one cheap attempt from the nearest cycle
            nearby = self._warm_start(p, result, neighbour)
            if nearby is not None:
                result, warm = nearby, True
        if result.needs_fallback:
            result = self.solver.fallback(result)
        self.last_result = result
        metrics = metrics_from_result(result, design)
        metrics.warm_start = warm
        if metrics.verdict == "stable_cycle":
            self._solved.append((z, result))
            if len(self._solved) > self.options.history:
                del self._solved[0]
        return metrics

    def _neighbour(self, z: np.ndarray) -> tuple[PSSResult, float] | None:
        """The stable result of the solved design nearest to the unit-cube point ``z`` and its distance, or
        None (no warm start, none solved yet, or none within ``warm_start_max_distance``)."""
        if not self.options.warm_start or not self._solved:
            return None
        distances = [float(np.linalg.norm(zz - z)) if z.size else 0.0 for zz, _ in self._solved]
        k = int(np.argmin(distances)) if z.size else len(self._solved) - 1
        if distances[k] > self.options.warm_start_max_distance:
            return None
        return self._solved[k][1], distances[k]

    def _with_slow_states(self, x: np.ndarray, neighbour: tuple[PSSResult, float]) -> np.ndarray:
        """``x`` with the slow states (fixed-volume gas spaces) of the neighbour's cycle start."""
        x = x.copy()
        x[self._slow] = neighbour[0].collocation.x0[self._slow]
        return x

    def _warm_start(self, p: np.ndarray, failed: PSSResult, neighbour: tuple[PSSResult, float]) -> PSSResult | None:
        """A second attempt at a design whose pipeline failed or found an unstable cycle, before the
        time-stepping fallback: the slow states (mass and temperature of the fixed-volume gas spaces: the
        buffer tank and the heater, hundreds of cycles to settle, and independent of the columns' geometry)
        are taken from the cycle of the nearest stable design already solved, the others from the engine's
        own warm-up at its section; a short warm-up, the Newton step on the cycle map and the collocation
        solve follow.  A typical case: the warm-up stopped with the tank below the relief pressure, and
        Newton found the unstable cycle with the discharge valve shut; from the neighbour's tank state the
        stable cycle is found.  None (time-stepping decides) unless that gives a stable cycle."""
        natural = failed.natural
        if natural is None or len(natural.sections) < 1:
            return None
        x = self._with_slow_states(natural.sections[-1][1], neighbour)
        result = self.solver.solve(p, x, natural.u_final, on_section=True, warmup_cycles=self.options.warm_start_cycles,
                                   fallback=False)
        if result.verdict != "cycle" or result.stable is not True:
            return None
        result.message += (f" (second attempt with the buffer-tank and heater states of the solved design at distance "
                           f"{neighbour[1]:.3g}, after: {failed.message})")
        return result


def clearances(engine: Engine, p: np.ndarray, y: np.ndarray) -> tuple[dict[str, float], dict[str, float]]:
    """The smallest distance (m) over the samples ``y`` (outputs, one cycle) between each branch's liquid
    level and its cylinder head, and its branch bottom: cylinder_height - rest_level - max(level) and
    rest_level + min(level)."""
    head, bottom = {}, {}
    for column in engine.config.columns:
        for branch in column.branches:
            level = y[:, engine.output_index(f"{branch.name}.level")]
            height = engine.param_value(f"columns.{column.name}.branches.{branch.name}.cylinder_height", p)
            rest = engine.param_value(f"columns.{column.name}.branches.{branch.name}.rest_level", p)
            head[branch.name] = float(height - rest - level.max())
            bottom[branch.name] = float(rest + level.min())
    return head, bottom


def metrics_from_result(result: PSSResult, design: dict[str, float] | None = None) -> CycleMetrics:
    """:class:`CycleMetrics` of a periodic-solver result (the same figures as ``summary.json``)."""
    design = dict(design or {})
    col = result.collocation
    timings = dict(result.timings)
    solver_info = {"method": "", "iterations": None}
    if col is not None:
        solver_info = {"method": f"collocation ({col.solver} {col.status})", "iterations": col.iterations}
    if "fallback_s" in timings:
        solver_info["method"] += " after a time-stepping fallback"
    if result.verdict == "no_cycle":
        return CycleMetrics("no_cycle", result.message, design=design, timings_s=timings,
                            method=solver_info["method"] or "time-stepping warm-up")
    if result.verdict != "cycle" or result.cycle is None:
        return CycleMetrics("solver_failed", result.message, design=design, timings_s=timings,
                            method=solver_info["method"], iterations=solver_info["iterations"])
    s = result.summary()
    head, bottom = clearances(result.engine, result.p, result.cycle.output_array())
    stable = result.stable
    verdict = "stable_cycle" if stable is not False else "unstable_cycle"
    message = result.message if stable is not None else result.message + " (stability not computed)"
    return CycleMetrics(
        verdict, message, design=design,
        period_s=s["period_s"], frequency_hz=s["frequency_hz"], net_power_w=s["net_power_w"],
        pneumatic_power_w=s.get("pneumatic_power_w"), generator_power_w=s.get("generator_power_w"),
        heat_input_w=s["heat_input_w"], efficiency=s["efficiency"],
        delivered_mass_flow_kg_s=s.get("delivered_mass_flow_kg_s"),
        stroke_m={name: c["stroke_m"] for name, c in s["columns"].items()},
        clearance_head_m=head, clearance_bottom_m=bottom,
        pressure_min_pa={name: c["p_min_pa"] for name, c in s["chambers"].items() if "p_min_pa" in c},
        pressure_max_pa={name: c["p_max_pa"] for name, c in s["chambers"].items() if "p_max_pa" in c},
        spectral_radius=result.spectral_radius, method=solver_info["method"], iterations=solver_info["iterations"],
        timings_s=timings)


__all__ = ["VERDICTS", "CycleEvaluator", "CycleMetrics", "EvaluatorOptions", "clearances", "metrics_from_result"]
