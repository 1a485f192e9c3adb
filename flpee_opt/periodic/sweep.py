"""Continuation of the periodic cycle through one parameter (``flpee pss --sweep PATH=START:STOP:N``).

Each point is warm-started from the previous one: same schedule and mesh, the previous solution as
initial guess and the new parameter value in the NLP (no rebuild).  When that fails or the solution leaves
its schedule (an event changes order, a check valve changes regime), the full pipeline runs again, starting
its warm-up from the previous cycle's state.  Every row reports the verdict, the cycle's figures and its
largest Floquet multiplier; the points where the cycle is lost or turns unstable are listed.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from ..model import Engine
from ..units import to_si
from .pss import PSSOptions, PSSResult, periodic_steady_state, resolve


@dataclass
class SweepSpec:
    path: str
    values: np.ndarray  # SI

    @classmethod
    def parse(cls, engine: Engine, text: str) -> SweepSpec:
        """Parse ``PATH=START:STOP:N`` (START and STOP may carry units, e.g. ``200 degC``)."""
        if "=" not in text or text.count(":") != 2:
            raise ValueError(f"--sweep {text!r}: expected PATH=START:STOP:N, e.g. "
                             "chambers.heater.wall.temperature='200 degC:300 degC:6'")
        path, rest = text.split("=", 1)
        path = path.strip()
        try:
            info = engine.parameters[engine.param_index(path)]
        except KeyError as exc:
            raise ValueError(f"--sweep: {exc.args[0]}") from None
        start, stop, count = (part.strip() for part in rest.split(":"))
        try:
            n = int(count)
        except ValueError:
            raise ValueError(f"--sweep {text!r}: N must be a whole number, got {count!r}") from None
        if n < 2:
            raise ValueError(f"--sweep {text!r}: N must be at least 2, got {n}")
        lo, hi = to_si(start, info.dimension), to_si(stop, info.dimension)
        return cls(path, np.linspace(lo, hi, n))


def pss_sweep(engine: Engine, spec: SweepSpec, options: PSSOptions | None = None,
              progress: Callable[[int, float, PSSResult], None] | None = None) -> tuple[list[dict], list[PSSResult]]:
    """Follow the cycle through ``spec``; returns one row per point and the results."""
    options = options or PSSOptions()
    rows: list[dict] = []
    results: list[PSSResult] = []
    previous: PSSResult | None = None
    for k, value in enumerate(spec.values):
        p = engine.with_params({spec.path: float(value)})
        result = resolve(previous, p, options) if previous is not None else None
        warm = result is not None
        if result is None:
            x_start = previous.collocation.x0 if previous is not None and previous.converged else None
            u_start = previous.collocation.u[0] if x_start is not None else None
            result = periodic_steady_state(engine, p, options, x_start=x_start, u_start=u_start)
        summary = result.summary()
        row = {
            spec.path: float(value),
            "verdict": result.verdict,
            "warm_start": warm,
            "period_s": summary.get("period_s"),
            "frequency_hz": summary.get("frequency_hz"),
            "net_power_w": summary.get("net_power_w"),
            "heat_input_w": summary.get("heat_input_w"),
            "efficiency": summary.get("efficiency"),
            "spectral_radius": summary.get("stability", {}).get("spectral_radius"),
            "stable": summary.get("stability", {}).get("stable"),
            "solver_status": summary["solver"]["status"],
            "iterations": summary["solver"]["iterations"],
            "wall_time_s": summary["wall_time_s"],
            "message": result.message,
        }
        for name, column in summary.get("columns", {}).items():
            row[f"{name}.stroke_m"] = column["stroke_m"]
        rows.append(row)
        results.append(result)
        if progress is not None:
            progress(k, float(value), result)
        previous = result if result.converged else previous
    return rows, results


def transitions(rows: list[dict], path: str) -> list[str]:
    """Where the cycle is lost, found again, or changes stability along the sweep."""
    notes = []
    for a, b in pairwise(rows):
        if a["verdict"] == "cycle" and b["verdict"] != "cycle":
            notes.append(f"cycle lost between {path} = {a[path]:.6g} and {b[path]:.6g} ({b['message']})")
        elif a["verdict"] != "cycle" and b["verdict"] == "cycle":
            notes.append(f"cycle found again between {path} = {a[path]:.6g} and {b[path]:.6g}")
        elif a.get("stable") is True and b.get("stable") is False:
            notes.append(f"cycle turns unstable between {path} = {a[path]:.6g} and {b[path]:.6g}")
        elif a.get("stable") is False and b.get("stable") is True:
            notes.append(f"cycle turns stable between {path} = {a[path]:.6g} and {b[path]:.6g}")
    return notes
