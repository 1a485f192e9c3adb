"""The mode schedule of one engine cycle: its phases, their modes and the events that end them.

A cycle runs from one Poincare section to the next.  Between events the discrete modes (controlled
valves, direction of dry friction) are constant; the schedule lists the phases j = 1..M with their modes
``u_j`` and, for each phase end (boundary j), the condition that fixes it:

* ``root``: a root function of the engine vanishes there (a column velocity at a top or bottom, a branch
  level at a trigger level), g_r(x(tau_j)) = 0;
* ``timed``: a valve action a constant delay after its trigger boundary i,
  tau_j - tau_i = delay  (or tau_j + T - tau_i = delay when the trigger lies in the previous cycle),

with tau_j = T_1 + ... + T_j the boundary times.  Boundary M is the section itself, so periodicity
x(tau_M) = x(0) and the section condition pin the phase of the cycle.  Collocation and shooting both
solve the same conditions, which are exactly those the time-stepping simulator applies.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import Engine
from ..simulate import SimulationResult


class ScheduleError(RuntimeError):
    """A cycle schedule cannot be derived (no complete cycle, unsupported modes)."""


@dataclass(frozen=True)
class PhaseEnd:
    kind: str  # 'root' or 'timed'
    root: int = -1  # index into Engine.root_info (kind 'root')
    trigger: int = -1  # boundary index of the trigger, 0..M-1 (kind 'timed'); 0 is the cycle start
    delay_path: str = ""  # parameter path of the delay (kind 'timed')
    label: str = ""


@dataclass
class CycleSchedule:
    modes: list[np.ndarray]  # per phase, the mode vector u
    ends: list[PhaseEnd]  # per phase, the condition at its end
    durations: np.ndarray  # durations from the simulation (s), a guess for the solvers

    @property
    def n_phases(self) -> int:
        return len(self.modes)

    @property
    def period(self) -> float:
        return float(np.sum(self.durations))

    def structure_key(self) -> tuple:
        """What a collocation problem is built for: the phase ends and modes (not the durations).  Two
        schedules with the same key share one problem (``PeriodicSolver`` caches them by it)."""
        return tuple(self.ends), tuple(np.asarray(u, dtype=float).tobytes() for u in self.modes)

    def phase_end_conditions(self, engine: Engine, x_ends: list, durations: list, p, T_ref: float) -> list:
        """The condition at the end of every phase (module docstring), one expression each, zero on the cycle:

        * ``root``: g_r(x_end_j, u_j, p), the root function at the phase's end state;
        * ``timed``: (tau_j - tau_i - delay) / T_ref, or (tau_j + T - tau_i - delay) / T_ref when the
          trigger boundary i lies after j (in the previous cycle), with tau the boundary times.

        ``x_ends[j]`` is the state at the end of phase j and ``durations[j]`` its duration (CasADi
        expressions or numbers); collocation and shooting both call this, with their own states."""
        tau_b = [0.0]
        for duration in durations:
            tau_b.append(tau_b[-1] + duration)
        period = tau_b[-1]
        out = []
        for j, end in enumerate(self.ends):
            if end.kind == "root":
                out.append(engine.roots(x_ends[j], ca.DM(self.modes[j]), p)[end.root])
            else:
                i = end.trigger
                delay = p[engine.param_index(end.delay_path)]
                elapsed = tau_b[j + 1] - tau_b[i] if i <= j else tau_b[j + 1] + period - tau_b[i]
                out.append((elapsed - delay) / T_ref)
        return out

    def describe(self, engine: Engine) -> list[str]:
        lines = []
        for j, (u, end, dur) in enumerate(zip(self.modes, self.ends, self.durations), start=1):
            open_valves = [v.name for k, v in enumerate(engine.controlled_valves) if u[k] > 0.5]
            lines.append(f"phase {j}: {dur * 1e3:8.3f} ms, open {open_valves or '-'}, ends at {end.label}")
        return lines


def _root_label(engine: Engine, root: int) -> str:
    info = engine.root_info[root]
    if info.kind == "velocity":
        return f"velocity of column {engine.config.columns[info.column].name} = 0"
    if info.kind == "level":
        return f"level of {info.branch} = {info.level_path}"
    if info.kind == "check":
        from ..config import CheckValve

        name = [v.name for v in engine.config.valves if isinstance(v, CheckValve)][info.valve]
        return f"check valve {name} {'cracks/closes' if info.threshold == 0 else 'fully open/leaves full opening'}"
    return f"{info.kind} root {root}"


def schedule_from_simulation(result: SimulationResult) -> tuple[CycleSchedule, np.ndarray, float]:
    """Schedule of the last complete cycle of a simulation, with the state at its start and its start time."""
    engine = result.engine
    if len(result.sections) < 2:
        raise ScheduleError("the simulation has no complete cycle (fewer than two Poincare sections)")
    t_a, x_a, _ = result.sections[-2]
    t_b = result.sections[-1][0]
    period = t_b - t_a
    start = [b for b in result.boundaries if abs(b.time - t_a) < 1e-12]
    if not start:
        raise ScheduleError("the cycle start is not among the recorded boundaries")
    kept = [start[-1]]
    for b in result.boundaries:
        if not t_a + 1e-12 < b.time <= t_b + 1e-12:
            continue
        changes = not np.array_equal(b.u_before, b.u_after)
        if changes or b.schedules or b.section or b.timed:
            kept.append(b)
    if len(kept) < 2 or period <= 0:
        raise ScheduleError(f"the last cycle ({t_a:.6g} s to {t_b:.6g} s) has no phase boundaries")
    if not kept[-1].section:
        raise ScheduleError("the last boundary of the cycle is not the Poincare section")
    for b in kept:
        if np.any(b.u_after[engine.layout.stuck] > 0.5):
            raise ScheduleError("a column sticks during the cycle (dry friction): periodic solve not supported")
    times = np.array([b.time for b in kept])
    modes = [kept[j - 1].u_after.copy() for j in range(1, len(kept))]
    ends: list[PhaseEnd] = []
    section_roots = [i for i in kept[-1].roots if engine.root_info[i].kind == "velocity"]
    for j in range(1, len(kept)):
        b = kept[j]
        if b.roots:
            roots = b.roots
            if b.section and section_roots:
                roots = section_roots
            root = roots[0]
            ends.append(PhaseEnd("root", root=root, label=_root_label(engine, root)))
        elif b.timed:
            t_trig, path = b.timed[0]
            idx = [i for i in range(len(kept) - 1) if abs(times[i] - t_trig) < 1e-9]
            if not idx:  # trigger in the previous cycle: look one period later
                idx = [i for i in range(1, len(kept)) if abs(times[i] - (t_trig + period)) < 1e-9]
            if not idx:
                raise ScheduleError(f"the trigger of the delayed action at t = {b.time:.6g} s ({path}) is not a "
                                    "boundary of the cycle")
            trigger = idx[0] % (len(kept) - 1)
            ends.append(PhaseEnd("timed", trigger=trigger, delay_path=path, label=f"{path} after boundary {trigger}"))
        else:
            raise ScheduleError(f"boundary at t = {b.time:.6g} s has no cause")
    durations = np.diff(times)
    return CycleSchedule(modes=modes, ends=ends, durations=durations), x_a.copy(), t_a
