"""The model side of a case: build the engine of a raw case dict, run the simulator, and measure its results
(column displacement, top/bottom events, frequency, outputs, bookkeeping integrals, stored energy).
Only the public :mod:`flpee_opt.model` and :mod:`flpee_opt.simulate` API is used."""

from __future__ import annotations

import copy
import math
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import EngineModel, apply_override, build_model

if TYPE_CHECKING:
    from ..model import Engine
    from ..simulate import SimulationResult


def build(raw: dict[str, Any], extra: dict[str, Any] | None = None) -> tuple[EngineModel, Engine]:
    """Validated model and engine of a raw case dict, with extra overrides (excitations) applied."""
    from ..model import build_engine

    data = copy.deepcopy(raw)
    for key, value in (extra or {}).items():
        apply_override(data, key, value)
    cfg = build_model(data, source=str(data.get("name", "")))
    return cfg, build_engine(cfg)


def simulate(engine: Engine, cfg: EngineModel, min_t_end: float = 0.0) -> SimulationResult:
    """Run the model to the case file's ``simulation.t_end``, or longer if the reference needs it
    (``min_t_end``, derived from the parameters, so that overrides keep the check inside the run)."""
    from ..simulate import Simulator

    sim = cfg.simulation
    result = Simulator(engine).run(t_end=max(sim.t_end, min_t_end), output_step=sim.output_step)
    if result.status == "stopped":
        raise RuntimeError(f"simulation stopped early: {result.message}")
    return result


def column_x(engine: Engine, column: str, x_scaled: np.ndarray) -> float:
    """Displacement x (m) of ``column`` in a scaled state vector."""
    i = engine.state_index(f"{column}.x")
    return float(x_scaled[i] * engine.x_scale[i])


def extrema(result: SimulationResult, engine: Engine, branch: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Times and column displacements (m) of the model's 'top' or 'bottom' events of ``branch``."""
    ci, _ = engine.branch_slots[branch]
    column = engine.config.columns[ci].name
    evs = [e for e in result.events if e.kind == kind and e.label == branch]
    return np.array([e.time for e in evs]), np.array([column_x(engine, column, e.x) for e in evs])


def parabolic_peak(t: np.ndarray, y: np.ndarray, i: int) -> tuple[float, float]:
    """Vertex (t, y) of the parabola through samples i-1, i, i+1 (the sample itself at an end)."""
    if i <= 0 or i >= len(t) - 1:
        return float(t[i]), float(y[i])
    a, b, c = np.polyfit(t[i - 1:i + 2] - t[i], y[i - 1:i + 2], 2)
    if a >= 0:
        return float(t[i]), float(y[i])
    tv = -b / (2 * a)
    return float(t[i] + tv), float(c - b * b / (4 * a))


def frequency(times: np.ndarray) -> float:
    """Mean frequency (Hz) of successive event times (s): (n - 1) / (t_last - t_first); NaN below two."""
    if len(times) < 2:
        return math.nan
    return (len(times) - 1) / (times[-1] - times[0])


def outputs_at(engine: Engine, x_scaled: np.ndarray, p: np.ndarray) -> dict[str, float]:
    """The engine's outputs (SI, by name) at a scaled state, default modes, parameters p."""
    y = np.asarray(engine.outputs(x_scaled, engine.default_modes(), p)).ravel()
    return {s.name: float(y[k]) for k, s in enumerate(engine.output_signals)}


def rate(result: SimulationResult, engine: Engine, name: str, final: bool = True) -> np.ndarray | float:
    """Bookkeeping integral ``name`` (e.g. ``friction_work``, J): its final value, or its samples."""
    k = [s.name for s in engine.rate_signals].index(name)
    return float(result.q_final[k]) if final else result.q[:, k]


def sample(result: SimulationResult, engine: Engine, name: str) -> np.ndarray:
    """Samples of the output signal ``name`` (SI) at the result's output times."""
    return result.output_array()[:, engine.output_index(name)]


def energy_terms(result: SimulationResult, engine: Engine) -> tuple[float, dict[str, float]]:
    """(E(t_end) - E(0), bookkeeping integrals) in J, with E the engine's stored energy."""
    x0 = np.asarray(engine.initial_state(result.p)).ravel()
    e0 = float(engine.energy(x0, result.p))
    e1 = float(engine.energy(result.x_final, result.p))
    names = ["heat_input", "ambient_head_work", "enthalpy_in_ambient", "friction_work", "generator_work"]
    return e1 - e0, {n: rate(result, engine, n) for n in names}
