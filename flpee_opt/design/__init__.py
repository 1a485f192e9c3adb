"""The design layer: design spaces over an engine's parameters and a fast, never-raising cycle evaluator.

* :mod:`.space`     - :class:`DesignSpace` (named variables mapped onto parameter paths, bounds, checks) and
  its YAML schema :class:`DesignSpaceSpec`, shared by the design study files
* :mod:`.evaluator` - :class:`CycleEvaluator` (one design in, :class:`CycleMetrics` out; solvers and solved
  cycles kept across calls)
* :mod:`.figures`   - cycle metrics with exact derivatives in the design variables (implicit-function theorem)
* :mod:`.optimizer` - gradient design optimisation (:func:`optimize`, ``flpee optimize``); its result folder in
  :mod:`.optimize_report`
* :mod:`.study`     - design studies from YAML study files with Optuna (:class:`Study`, ``flpee study``); the
  report in :mod:`.study_report`
"""

from .evaluator import VERDICTS, CycleEvaluator, CycleMetrics, EvaluatorOptions, metrics_from_result
from .optimizer import (
                    Constraint,
                    DesignOptimizer,
                    OptimizationResult,
                    OptimizerOptions,
                    load_optimization,
                    optimize,
)
from .space import (
                    DesignCheck,
                    DesignError,
                    DesignSpace,
                    DesignSpaceSpec,
                    DesignVariable,
                    VariableSpec,
                    load_design_spec,
                    space_from_file,
)
from .study import Study, StudyFileError, StudySpec, load_study

__all__ = [
                    "VERDICTS",
                    "Constraint",
                    "CycleEvaluator",
                    "CycleMetrics",
                    "DesignCheck",
                    "DesignError",
                    "DesignOptimizer",
                    "DesignSpace",
                    "DesignSpaceSpec",
                    "DesignVariable",
                    "EvaluatorOptions",
                    "OptimizationResult",
                    "OptimizerOptions",
                    "Study",
                    "StudyFileError",
                    "StudySpec",
                    "VariableSpec",
                    "load_design_spec",
                    "load_optimization",
                    "load_study",
                    "metrics_from_result",
                    "optimize",
                    "space_from_file",
]
