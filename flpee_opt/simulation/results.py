"""What a simulation run returns and what its observer sees: events, mode boundaries, the result."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from ..model import Engine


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


@dataclass(frozen=True)
class Observation:
    """One record for the observer of a run (``Simulator.run(..., observer=...)``).

    ``kind = 'event'``: one per entry of ``SimulationResult.events``, in the same order, ``event`` being
    that very entry.  ``kind = 'section'``: one per entry of ``SimulationResult.sections`` (a crossing of
    the Poincare section, and t = 0 of a ``start_on_section`` run), after the events of the same instant;
    ``x`` and ``q`` are the section's scaled state and cumulative bookkeeping integrals (the arrays of
    ``result.sections``: read them, do not change them), ``difference`` the periodicity monitor's
    successive difference max |x_k - x_(k-1)| (nan at the first section) and ``estimate`` its estimated
    distance to the cycle (``result.convergence``: nan at the first section, inf until three differences
    give a contraction factor).

    ``cycles``: cycles completed at ``time`` (sections recorded so far, this instant's included, minus
    one; at least 0): after the last record it equals ``result.cycles``."""

    kind: Literal["event", "section"]
    time: float  # s
    cycles: int
    event: Event | None = None
    x: np.ndarray | None = None
    q: np.ndarray | None = None
    difference: float = math.nan
    estimate: float = math.nan


Observer = Callable[[Observation], None]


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
