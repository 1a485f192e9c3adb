"""The public Python API: a few verbs over the model, solver, calibration and design packages.

    import flpee_opt as fl

    engine = fl.load_engine("models/u_engine.yaml", set={"chambers.heater.wall.temperature": "230 degC"})
    cycle = fl.solve_cycle(engine)                       # periodic steady state (PSSResult)
    print(cycle.summary()["net_power_w"], cycle.stable)
    run = fl.simulate(engine, t_end=2.0)                 # time-stepping (SimulationResult)
    rows, _ = fl.sweep(engine, "chambers.heater.wall.temperature", ["200 degC", "250 degC"])
    space = fl.DesignSpace.from_spec(engine, {"variables": {"diameter": {
        "paths": ["columns.main.branches.cold.diameter", "columns.main.branches.hot.diameter",
                  "columns.main.segments.bend.diameter"], "lower": "30 mm", "upper": "50 mm"}}})
    evaluator = fl.CycleEvaluator(engine, space)
    metrics = evaluator.evaluate({"diameter": 0.045})    # CycleMetrics, never raises
    results = fl.verify(["TUS1a"])                       # verification cases (CaseResult)
    fit = fl.calibrate("studies/calibrate_tus1.yaml")    # CalibrationResult

Each verb is a thin wrapper: the work is done by :mod:`flpee_opt.config` / :mod:`flpee_opt.model`
(engine files), :mod:`flpee_opt.simulate`, :mod:`flpee_opt.periodic`, :mod:`flpee_opt.design`,
:mod:`flpee_opt.verification` and :mod:`flpee_opt.calibration`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import load_model, overlay_items, override_items
from .model import Engine, build_engine
from .periodic.pss import PeriodicSolver, PSSOptions, PSSResult
from .periodic.sweep import SweepSpec, pss_sweep
from .simulate import SimulationResult, Simulator
from .units import to_si


def load_engine(path: str | Path, set: dict[str, Any] | list[str] | None = None,
                params: str | Path | Sequence[str | Path] | None = None) -> Engine:
    """Read, validate and assemble an engine file.

    ``set``: overrides as for ``--set`` (a mapping ``{dotted path: value}``, values with units allowed, or
    ``["PATH=VALUE", ...]``); ``params``: one or more YAML overlay files (e.g. a ``calibrated.yaml``),
    applied before ``set``.  An invalid file or override is a :class:`~flpee_opt.config.ModelError` naming
    the field, the value and what is allowed."""
    files = [params] if isinstance(params, (str, Path)) else list(params or [])
    items: list[tuple[str, Any]] = []
    for overlay in files:
        items += overlay_items(overlay)
    items += override_items(set)
    engine = build_engine(load_model(path, dict(items) if items else None))
    engine.source = Path(path).resolve()
    engine.overrides = items
    return engine


def _engine(engine: Engine | str | Path) -> Engine:
    return engine if isinstance(engine, Engine) else load_engine(engine)


def simulate(engine: Engine | str | Path, t_end: float | None = None, until_periodic: bool = False,
             p: np.ndarray | None = None, **run_options: Any) -> SimulationResult:
    """Time-stepping simulation (``Simulator(engine, p).run(...)``): ``t_end`` seconds (default the engine
    file's ``simulation.t_end``) or ``until_periodic``; further options of :meth:`Simulator.run`."""
    return Simulator(_engine(engine), p).run(t_end=t_end, until_periodic=until_periodic, **run_options)


def solve_cycle(engine: Engine | str | Path, p: np.ndarray | None = None, options: PSSOptions | None = None,
                **option_values: Any) -> PSSResult:
    """The periodic steady state (``flpee pss``): warm-up, Newton step on the cycle map, event-aligned
    collocation, Floquet stability.  ``options`` or keyword options of :class:`PSSOptions` (e.g.
    ``n_intervals=80``).  The verdict is in ``result.verdict`` ('cycle', 'no_cycle', 'failed') with a
    message; ``result.summary()`` has the figures of ``summary.json``."""
    if options is None:
        options = PSSOptions(**option_values)
    elif option_values:
        raise TypeError("give either options or keyword options, not both")
    return PeriodicSolver(_engine(engine), options).solve(p)


def sweep(engine: Engine | str | Path, path: str, values: Sequence[float | str] | np.ndarray,
          options: PSSOptions | None = None,
          progress: Callable[[int, float, PSSResult], None] | None = None) -> tuple[list[dict], list[PSSResult]]:
    """Continuation of the cycle in one parameter (``flpee pss --sweep``): one row of figures per value
    (values in SI or with units) and the results."""
    engine = _engine(engine)
    info = engine.parameters[engine.param_index(path)]
    spec = SweepSpec(path, np.array([to_si(v, info.dimension) for v in values], dtype=float))
    return pss_sweep(engine, spec, options, progress=progress)


def verify(cases: Sequence[str] | None = None, set: dict[str, Any] | list[str] | None = None):
    """Run verification cases (all by default; names as ``flpee verify --case``) and return their
    :class:`~flpee_opt.verification.CaseResult` (``.passed``, ``.checks`` with model, reference, error, tolerance)."""
    from . import verification

    names = list(cases) if cases else verification.list_cases()
    return [verification.run_case(name, set) for name in names]


def calibrate(study_or_engine: Engine | str | Path, out: str | Path | None = None, *, records=None,
              channels=None, parameters=None, options=None):
    """Least-squares calibration.

    * ``calibrate("study.yaml", out=...)``: a calibration study file (``flpee calibrate``), optionally
      writing its result folder (crash-safe: staged, moved into place when complete);
    * ``calibrate(engine_or_engine_file, records=[RecordFit...], channels=[ChannelFit...],
      parameters=[FreeParameter...], options=EstimatorOptions(...))``: the fit itself; an engine from
      :func:`load_engine` keeps its overrides.

    Returns the :class:`~flpee_opt.calibration.CalibrationResult`."""
    from .calibration import fit
    from .calibration.study import run_study

    if records is None:
        if isinstance(study_or_engine, Engine):
            raise TypeError("calibrate(engine, ...) needs records=, channels= and parameters= (or give a study file)")
        if out is None:
            return run_study(study_or_engine, None)[0]
        from .results import ResultFolder

        with ResultFolder(out) as folder:  # crash-safe, as ``flpee calibrate`` writes it
            result, _ = run_study(study_or_engine, out)
            folder.commit()
        return result
    if isinstance(study_or_engine, Engine):
        if study_or_engine.source is None:
            raise ValueError("this engine was not loaded from a file (use flpee_opt.load_engine): calibration "
                             "re-reads the engine file for every record")
        return fit(study_or_engine.source, records, channels, parameters, options,
                   dict(study_or_engine.overrides) or None)
    return fit(study_or_engine, records, channels, parameters, options)
