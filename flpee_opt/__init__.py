"""flpee_opt: model, verify, calibrate and optimise Free Liquid Piston Ericsson Engines.

The public API (see the README's "Python API" section)::

    import flpee_opt as fl
    engine = fl.load_engine("models/u_engine.yaml")
    cycle = fl.solve_cycle(engine)
    best = fl.optimize(engine, space, "net_power_w", constraints=[("min_clearance_m", 0.01, None)])
"""

__version__ = "0.1.0"

from .api import calibrate, load_engine, simulate, solve_cycle, sweep, verify
from .config import ModelError
from .design import (
    Constraint,
    CycleEvaluator,
    CycleMetrics,
    DesignError,
    DesignSpace,
    EvaluatorOptions,
    OptimizationResult,
    OptimizerOptions,
    optimize,
)
from .model import Engine
from .periodic.pss import PeriodicSolver, PSSOptions, PSSResult
from .simulate import SimulationError, SimulationResult, Simulator

__all__ = [
    "Constraint",
    "CycleEvaluator",
    "CycleMetrics",
    "DesignError",
    "DesignSpace",
    "Engine",
    "EvaluatorOptions",
    "ModelError",
    "OptimizationResult",
    "OptimizerOptions",
    "PSSOptions",
    "PSSResult",
    "PeriodicSolver",
    "SimulationError",
    "SimulationResult",
    "Simulator",
    "__version__",
    "calibrate",
    "load_engine",
    "optimize",
    "simulate",
    "solve_cycle",
    "sweep",
    "verify",
]
