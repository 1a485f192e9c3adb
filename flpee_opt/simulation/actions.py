"""Timed actions: the controlled valves' openings and closings, a constant delay after their trigger.

A trigger (the top or bottom of a branch, a level crossing in a given direction) schedules the action
``valves.<name>.<open|close>.delay`` seconds later (the seed paper's assumption), unless the valve is
already in the requested state; a close triggered by ``opened`` is scheduled when the valve opens.  The
stepping never steps over a pending action: a chunk ends at the earliest due time.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import Engine
from .results import Event

DUE = 1e-12  # s: an action due within this of the current time is due now


class TimedActions:
    """The pending valve actions of one run: (due time, valve index, action, trigger time, delay path)."""

    def __init__(self, engine: Engine, p: np.ndarray, nx: int) -> None:
        self._engine, self._p, self._nx = engine, p, nx
        self._valves = engine.controlled_valves
        self.pending: list[tuple[float, int, str, float, str]] = []

    def next_due(self) -> float:
        """The earliest due time (inf with none pending)."""
        return min(a[0] for a in self.pending) if self.pending else math.inf

    def trigger(self, kind: str, branch: str, level: tuple[str, bool] | None, t: float, u: np.ndarray) -> None:
        """Schedule the actions triggered at ``t`` by an event ``kind`` ('top', 'bottom', 'level') of
        ``branch``; ``level``: (level parameter path, rising) of a level crossing."""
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
                self._schedule(t, k, action)

    def _schedule(self, t: float, k: int, action: str) -> None:
        path = f"valves.{self._valves[k].name}.{action}.delay"
        self.pending.append((t + self._engine.param_value(path, self._p), k, action, t, path))

    def apply_due(self, t: float, u: np.ndarray, y: np.ndarray, events: list[Event]) -> list[tuple]:
        """Carry out the actions due at ``t`` (in order of due time) on the modes ``u``, with an event
        per valve that changes state (state ``y``); returns them."""
        due = sorted(a for a in self.pending if a[0] <= t + DUE)
        if due:
            self.pending[:] = [a for a in self.pending if a[0] > t + DUE]
            for _, k, action, _, _ in due:
                self._apply(k, action, t, u, y, events)
        return due

    def _apply(self, k: int, action: str, t: float, u: np.ndarray, y: np.ndarray, events: list[Event]) -> None:
        valve = self._valves[k]
        want = 1.0 if action == "open" else 0.0
        if u[k] == want:
            return
        u[k] = want
        events.append(Event(t, f"valve_{action}", valve.name, y[: self._nx].copy()))
        if action == "open" and valve.close.event == "opened":
            self._schedule(t, k, "close")
