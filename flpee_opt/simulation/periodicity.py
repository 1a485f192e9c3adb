"""Periodicity monitor: the Poincare-section states of a run, the cycle count, the periodicity test of
``until_periodic`` and the detection of an engine that has stopped.

The section is the engine's ``simulation.poincare`` event (e.g. the top of the hot branch).  A
successive difference d_k = max |x_k - x_(k-1)| (scaled states) alone is fooled by slow modes (a buffer
tank drifting over hundreds of cycles), so the test estimates the contraction factor rho of the section
map as the larger of the last two ratios d_k / d_(k-1) and takes the extrapolated distance to the fixed
point, max(d_k rho / (1 - rho), d_k) (inf while fewer than three differences are known or rho >= 0.999),
as the estimated distance to the cycle; the run is periodic once it is below the tolerance at three
consecutive sections and at least ``min_cycles`` cycles are done.  It is not converged after
``max_cycles`` cycles.  The engine has no self-sustained cycle (status ``no_cycle``) when the stroke of
the section branch between its last top and bottom falls below ``min_stroke`` (after three cycles), or no
section is crossed for ``section_timeout`` seconds (for 2 ``section_timeout`` from the start).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..model import Engine
from .results import Event, Observation, Observer

Stop = tuple[str, str]  # (status, message) of a run that stops


class PeriodicityMonitor:
    """The sections of one run and, with ``until_periodic``, the test of when to stop (module docstring).

    ``progress(cycles, t, estimate)`` is called at every section crossed during the run; ``observer``
    receives an :class:`Observation` of kind 'section' for every section recorded."""

    def __init__(self, engine: Engine, until_periodic: bool, tolerance: float, min_cycles: int, max_cycles: int,
                 min_stroke: float, section_timeout: float, progress: Callable[[int, float, float], None] | None,
                 observer: Observer | None) -> None:
        self._engine = engine
        self.until_periodic = until_periodic
        self.tolerance, self.min_cycles, self.max_cycles = tolerance, min_cycles, max_cycles
        self.min_stroke, self.section_timeout = min_stroke, section_timeout
        self._progress, self._observer = progress, observer
        self.branch = engine.config.poincare_branch
        self.kind = engine.config.simulation.poincare.event
        self.sections: list[tuple[float, np.ndarray, np.ndarray]] = []  # (time, scaled state, integrals)
        self.convergence: list[float] = []  # estimated distance to the cycle, from the second section on
        self._diffs: list[float] = []
        self._good_streak = 0

    @property
    def cycles(self) -> int:
        """Cycles completed: sections recorded minus one (at least 0)."""
        return max(len(self.sections) - 1, 0)

    def is_section(self, kind: str, branch: str) -> bool:
        return kind == self.kind and branch == self.branch

    def add(self, t: float, x: np.ndarray, q: np.ndarray) -> None:
        """Record a section at ``t`` (state and integrals are kept as given)."""
        self.sections.append((t, x, q))

    def start_on_section(self, x: np.ndarray, nq: int) -> None:
        """t = 0 is a section (``run(start_on_section=True)``)."""
        if self.branch is None:
            raise ValueError("start_on_section: the engine has no Poincare section branch")
        self.add(0.0, x.copy(), np.zeros(nq))
        if self._observer is not None:
            self._observer(Observation("section", 0.0, 0, x=self.sections[-1][1], q=self.sections[-1][2]))

    def on_section(self, t: float, events: list[Event]) -> Stop | None:
        """After the section just recorded at ``t``: update the estimate, report it, and test whether the
        run stops (``events``: the run's events so far, for the stroke)."""
        sections = self.sections
        n = len(sections)
        d = math.nan
        if n >= 2:
            d = float(np.max(np.abs(sections[-1][1] - sections[-2][1])))
            diffs = self._diffs
            diffs.append(d)
            estimate = math.inf
            if len(diffs) >= 3:
                ratios = [diffs[-j] / diffs[-j - 1] for j in (1, 2) if diffs[-j - 1] > 0]
                rho = max(ratios) if ratios else 0.0
                estimate = max(d * rho / (1.0 - rho), d) if rho < 0.999 else math.inf
            self.convergence.append(estimate)
        last = self.convergence[-1] if self.convergence else math.nan
        if self._observer is not None:
            self._observer(Observation("section", t, n - 1, x=sections[-1][1], q=sections[-1][2], difference=d,
                                       estimate=last))
        if self._progress is not None:
            self._progress(n - 1, t, last)
        if not (self.until_periodic and n >= 2):
            return None
        stroke = self._last_stroke(events)
        if stroke is not None and stroke < self.min_stroke and n > 3:
            return "no_cycle", (f"no self-sustained cycle: the stroke fell to {stroke:.3g} m after {n - 1} "
                                f"cycles (t = {t:.4g} s)")
        self._good_streak = self._good_streak + 1 if last < self.tolerance else 0
        if self._good_streak >= 3 and n - 1 >= self.min_cycles:
            return "periodic", f"periodic after {n - 1} cycles (estimated distance to the cycle {last:.2e})"
        if n - 1 >= self.max_cycles:
            return "not_converged", (f"not periodic after {n - 1} cycles: estimated distance to the cycle "
                                     f"{last:.2e} > tolerance {self.tolerance:.1e}")
        return None

    def without_section(self, t: float) -> Stop | None:
        """After a step without a section, at ``t``: has the engine stopped?"""
        if not self.until_periodic:
            return None
        sections = self.sections
        if sections and t - sections[-1][0] > self.section_timeout:
            return "no_cycle", (f"no self-sustained cycle: no Poincare section for {self.section_timeout:g} s "
                                f"(t = {t:.4g} s; the engine has stopped)")
        if not sections and t > 2 * self.section_timeout:
            return "no_cycle", f"no self-sustained cycle: no Poincare section within t = {t:.4g} s"
        return None

    def _last_stroke(self, events: list[Event]) -> float | None:
        """Stroke (m) of the Poincare branch over its last cycle, from its top and bottom events."""
        if self.branch is None:
            return None
        engine = self._engine
        ci, _ = engine.branch_slots[self.branch]
        ix = engine.state_index(f"{engine.config.columns[ci].name}.x")
        scale = engine.x_scale[ix]
        tops = [e.x[ix] for e in events[-20:] if e.kind == "top" and e.label == self.branch][-1:]
        bottoms = [e.x[ix] for e in events[-20:] if e.kind == "bottom" and e.label == self.branch][-1:]
        if not tops or not bottoms:
            return None
        return abs(tops[0] - bottoms[0]) * scale
