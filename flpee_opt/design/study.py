"""Design studies from YAML study files with Optuna: objectives, constraints, samplers, resumable parallel runs.

A study file (``flpee study run STUDY.yaml``)::

    engine: ../models/u_engine.yaml        # relative to the study file
    name: pareto_u_power_efficiency        # optional; default: the file's stem
    design:                                # the shared design-space schema (flpee_opt.design.space)
      variables: {diameter: {paths: [...], lower: 30 mm, upper: 50 mm}, ...}
      fixed: {}
    objectives:                            # one or more
      - {metric: net_power_w, direction: maximize}
      - {metric: efficiency, direction: maximize}
    constraints:                           # feasible: min <= metric <= max (unit strings allowed)
      - {metric: min_clearance_m, min: 5 mm}
      - {metric: spectral_radius, max: 0.98}   # a stability margin (a stable cycle is always required)
    sampler: {name: tpe, seed: 0, options: {n_startup_trials: 8}}   # tpe, nsga2, nsga3, random, cmaes, qmc, gp
    n_trials: 60                           # total over all workers and restarts
    timeout: 20 min                        # wall time of one run (optional)
    trial_timeout: 60 s                    # time limit of one design (optional)
    baseline: true                         # the engine file's design is trial 0

Metrics (:data:`METRICS`): the scalar figures of :class:`CycleMetrics` (``net_power_w``, ``efficiency``,
``frequency_hz``, ``period_s``, ``heat_input_w``, ``pneumatic_power_w``, ``generator_power_w``,
``delivered_mass_flow_kg_s``, ``spectral_radius``, ``min_clearance_m``), per-entry figures as
``stroke_m.<column>``, ``clearance_head_m.<branch>``, ``clearance_bottom_m.<branch>``,
``pressure_min_pa.<chamber>``, ``pressure_max_pa.<chamber>``, and two derived from the design's parameters:
``water_volume_m3`` (liquid at rest: branch areas times rest levels plus segment areas times lengths) and
``swept_volume_m3`` (per column the stroke of the first branch's level times its area, summed).

Trials: every trial is one :meth:`CycleEvaluator.evaluate` in a worker process (one evaluator per process,
reused by all its trials).  Verdict, message, metrics, method, iterations and wall time are trial user
attributes.  A stable cycle is a COMPLETE trial with its objective values and its constraint values
(``metric - max``, ``min - metric``: <= 0 is satisfied) given to the sampler's constraints API; an unstable
cycle is COMPLETE with its figures and one more violated constraint (``spectral_radius - 1``); a design
without figures (``no_cycle``, ``invalid_design``, ``solver_failed``, over the per-trial time limit) is a
PRUNED trial with the verdict and the reason.  Feasible = stable cycle and every constraint satisfied.

Storage: an Optuna ``JournalStorage`` with a ``JournalFileBackend`` at ``OUT/journal.log`` (open it with
``optuna-dashboard OUT/journal.log``), or any Optuna storage URL.  ``jobs`` worker processes share it;
each takes a trial under a file lock only while the trials finished or running are fewer than
``n_trials``, so the total is exact.  Resume: the same command continues the study; trials left RUNNING by
a killed run are marked FAIL and their parameters are enqueued again (the count does not include FAIL); one
run at a time per study folder and per journal file.  A worker process that fails makes the run fail
(:class:`StudyWorkerError`).  Progress: :class:`ProgressView` (a rich bar on a terminal, plain lines otherwise).
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import multiprocessing
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, Self

import typer
from pydantic import AfterValidator, BaseModel, Field, ValidationError

from ..cli_errors import SolverFailure
from ..config import cycle_frequency_paths
from ..results import json_ready
from ..schema import Strict, format_pydantic_errors, read_yaml_mapping
from ..units import UnitError, to_si
from .space import DesignError, DesignSpace, DesignSpaceSpec

SCALAR_METRICS = ("net_power_w", "efficiency", "frequency_hz", "period_s", "heat_input_w", "pneumatic_power_w",
                  "generator_power_w", "delivered_mass_flow_kg_s", "spectral_radius", "min_clearance_m")
ENTRY_METRICS = ("stroke_m", "clearance_head_m", "clearance_bottom_m", "pressure_min_pa", "pressure_max_pa")
DERIVED_METRICS = ("water_volume_m3", "swept_volume_m3")
METRICS = SCALAR_METRICS + DERIVED_METRICS
SAMPLERS = ("tpe", "nsga2", "nsga3", "random", "cmaes", "qmc", "gp")
_DIMENSIONS = {"_w": "power", "_hz": "dimensionless", "_s": "time", "_m": "length", "_m3": "volume", "_pa": "pressure",
               "_kg_s": "mass_flow"}
JOURNAL = "journal.log"
REPORT_FILES = ("trials.csv", "pareto.csv", "pareto.png", "study.json")


class StudyFileError(DesignError):
    """A study file is invalid (exit code 2); the message names the field, the value and what is allowed."""


# --------------------------------------------------------------------------------------------------
# the study file schema
# --------------------------------------------------------------------------------------------------
def _metric_problem(metric: str) -> str | None:
    if metric in METRICS:
        return None
    head, _, entry = metric.partition(".")
    if head in ENTRY_METRICS and entry:
        return None
    return (f"unknown metric {metric!r} (allowed: {', '.join(METRICS)}, or {', '.join(e + '.<name>' for e in ENTRY_METRICS)})")


def metric_dimension(metric: str) -> str:
    head = metric.partition(".")[0]
    if head == "frequency_hz":
        return "dimensionless"  # Hz has no dimension of its own in flpee_opt.units; bare numbers only
    for suffix in sorted(_DIMENSIONS, key=len, reverse=True):
        if head.endswith(suffix):
            return _DIMENSIONS[suffix]
    return "dimensionless"


def _known_metric(value: str) -> str:
    problem = _metric_problem(value)
    if problem:
        raise ValueError(problem)
    return value


#: a metric name of the study file (a CycleMetrics field, a per-entry field or a derived metric)
Metric = Annotated[str, AfterValidator(_known_metric)]


class ObjectiveSpec(Strict):
    """One objective: a metric and its direction."""

    metric: Metric
    direction: Literal["maximize", "minimize"]


class ConstraintSpec(Strict):
    """A constraint ``min <= metric <= max`` (bounds as bare SI numbers or unit strings)."""

    metric: Metric
    min: float | str | None = None
    max: float | str | None = None

    def bounds(self) -> tuple[float | None, float | None]:
        dim = metric_dimension(self.metric)
        return (None if self.min is None else to_si(self.min, dim), None if self.max is None else to_si(self.max, dim))


class SamplerSpec(Strict):
    """The Optuna sampler: its name, seed and keyword options."""

    name: Literal["tpe", "nsga2", "nsga3", "random", "cmaes", "qmc", "gp"] = "tpe"
    seed: int | None = 0
    options: dict[str, Any] = Field(default_factory=dict)


class StudySpec(Strict):
    """A design study file (module docstring)."""

    engine: str
    name: str | None = None
    description: str = ""
    design: DesignSpaceSpec
    objectives: list[ObjectiveSpec] = Field(min_length=1)
    constraints: list[ConstraintSpec] = Field(default_factory=list)
    sampler: SamplerSpec = Field(default_factory=SamplerSpec)
    n_trials: int = Field(ge=1, le=100000)
    timeout: float | str | None = None
    trial_timeout: float | str | None = None
    baseline: bool = True


def _seconds(value: float | str | None, where: str, errors: list[str]) -> float | None:
    if value is None:
        return None
    try:
        out = to_si(value, "time")
    except UnitError as exc:
        errors.append(f"{where}: {exc} (got {value!r})")
        return None
    if not (math.isfinite(out) and out > 0):
        errors.append(f"{where}: must be a positive duration (got {value!r})")
        return None
    return out


@dataclass
class StudyDefinition:
    """A validated study file bound to its engine: spec, engine path, design space, SI limits."""

    spec: StudySpec
    path: Path
    engine_path: Path
    name: str
    timeout_s: float | None
    trial_timeout_s: float | None
    constraint_bounds: list[tuple[str, float | None, float | None]]

    @property
    def directions(self) -> list[str]:
        return [o.direction for o in self.spec.objectives]

    @property
    def objective_names(self) -> list[str]:
        return [o.metric for o in self.spec.objectives]


def read_study_file(path: Path, schema: type[BaseModel], what: str) -> tuple[Any, Path, list[str]]:
    """A design or optimisation study file validated by ``schema``: (spec, engine path, problems so far).
    Shared by :func:`load_study` and :func:`~flpee_opt.design.optimizer.load_optimization`."""
    raw = read_yaml_mapping(path, what=what, error=StudyFileError)
    try:
        spec = schema.model_validate(raw)
    except ValidationError as exc:
        raise StudyFileError(format_pydantic_errors(raw, exc, f"invalid {what} {path}")) from None
    errors: list[str] = []
    engine_path = (path.parent / spec.engine).resolve()
    if not engine_path.is_file():
        errors.append(f"engine: no such engine file {str(engine_path)!r} (the path is relative to the study file) "
                      f"(got {spec.engine!r})")
    return spec, engine_path, errors


def constraint_bounds(constraints: list[ConstraintSpec], errors: list[str]) -> list[tuple[str, float | None,
                                                                                          float | None]]:
    """(metric, SI lower, SI upper) of each constraint; problems (no bound, a unit of the wrong kind, min above
    max) appended to ``errors`` naming the constraint."""
    bounds = []
    for i, c in enumerate(constraints):
        if c.min is None and c.max is None:
            errors.append(f"constraints.[{i}] ({c.metric}): give min, max or both")
            continue
        try:
            lo, hi = c.bounds()
        except UnitError as exc:
            errors.append(f"constraints.[{i}] ({c.metric}): {exc}")
            continue
        if lo is not None and hi is not None and lo > hi:
            errors.append(f"constraints.[{i}] ({c.metric}): min {c.min!r} is above max {c.max!r}")
        bounds.append((c.metric, lo, hi))
    return bounds


def load_study(path: str | Path) -> StudyDefinition:
    """Read and validate a study file; every problem is a :class:`StudyFileError` naming the field."""
    path = Path(path)
    spec, engine_path, errors = read_study_file(path, StudySpec, "study file")
    timeout = _seconds(spec.timeout, "timeout", errors)
    trial_timeout = _seconds(spec.trial_timeout, "trial_timeout", errors)
    bounds = constraint_bounds(spec.constraints, errors)
    metrics = [o.metric for o in spec.objectives]
    if len(set(metrics)) != len(metrics):
        errors.append(f"objectives: a metric appears twice ({metrics})")
    if spec.sampler.name == "cmaes" and len(metrics) > 1:
        errors.append(f"sampler.name: 'cmaes' optimises one objective (the study has {len(metrics)}: {metrics}); "
                      "use tpe, nsga2 or nsga3")
    need = {"cmaes": "cmaes", "gp": "torch"}.get(spec.sampler.name)
    if need:
        import importlib.util

        if importlib.util.find_spec(need) is None:
            errors.append(f"sampler.name: {spec.sampler.name!r} needs the Python package {need!r} "
                          f"(pip install {need}), which is not installed")
    if errors:
        raise StudyFileError(f"invalid study file {path}:\n" + "\n".join(f"  - {e}" for e in errors))
    return StudyDefinition(spec, path, engine_path, spec.name or path.stem, timeout, trial_timeout, bounds)


def build_space(defn: StudyDefinition):
    """The engine and the design space of a study (errors: :class:`StudyFileError`)."""
    from ..config import ModelError, load_model
    from ..model import build_engine

    try:
        engine = build_engine(load_model(defn.engine_path))
    except ModelError as exc:
        raise StudyFileError(f"{defn.path}: engine: {exc}") from None
    try:
        space = DesignSpace.from_spec(engine, defn.spec.design)
    except DesignError as exc:
        raise StudyFileError(f"{defn.path}: design: {exc}") from None
    return space.engine, space


def make_sampler(defn: StudyDefinition, stream: int = 0):
    """The study's sampler.  ``stream`` (a worker's index and the number of trials in the storage when it
    starts) gives every worker process and every resumed run its own random stream derived from the seed:
    with one seed for all, two workers, or a run and its resumption, would draw the same designs.  QMC keeps
    the seed (its scrambling must be the same everywhere; the sequence index comes from the storage)."""
    import optuna

    s = defn.spec.sampler
    opts = dict(s.options)
    seed = s.seed
    if seed is not None and stream and s.name != "qmc":
        seed = (seed * 1_000_003 + stream * 7_919) % (2**32)
    # optuna >= 5: constraints set on the trial (Trial.set_constraint); before: a constraints function
    cons = None if _HAS_SET_CONSTRAINT else constraints_func
    kinds = {
        "tpe": lambda: optuna.samplers.TPESampler(seed=seed, constraints_func=cons, **opts),
        "nsga2": lambda: optuna.samplers.NSGAIISampler(seed=seed, constraints_func=cons, **opts),
        "nsga3": lambda: optuna.samplers.NSGAIIISampler(seed=seed, constraints_func=cons, **opts),
        "random": lambda: optuna.samplers.RandomSampler(seed=seed, **opts),
        "cmaes": lambda: optuna.samplers.CmaEsSampler(seed=seed, **opts),
        "qmc": lambda: optuna.samplers.QMCSampler(seed=s.seed, **opts),
        "gp": lambda: optuna.samplers.GPSampler(seed=seed, constraints_func=cons, **opts),
    }
    try:
        return kinds[s.name]()
    except TypeError as exc:
        raise StudyFileError(f"invalid study file {defn.path}:\n  - sampler.options: {exc} "
                             f"(got {opts!r})") from None


def _has_set_constraint() -> bool:
    import optuna

    return hasattr(optuna.trial.Trial, "set_constraint")


_HAS_SET_CONSTRAINT = _has_set_constraint()


def constraints_func(trial) -> list[float]:
    return list(trial.user_attrs.get("constraints", [1.0]))


# --------------------------------------------------------------------------------------------------
# metrics of a trial
# --------------------------------------------------------------------------------------------------
def metric_value(metrics, metric: str, space: DesignSpace | None = None, p=None) -> float | None:
    """The value of ``metric`` (see :data:`METRICS`) for a :class:`CycleMetrics` (``p``: the design's parameter
    vector, for the derived metrics)."""
    if metric in SCALAR_METRICS:
        value = getattr(metrics, metric)
    elif metric in DERIVED_METRICS:
        if space is None or p is None:
            return None
        value = derived_metric(space.engine, p, metric, metrics)
    else:
        head, _, entry = metric.partition(".")
        value = getattr(metrics, head, {}).get(entry)
    return None if value is None or not math.isfinite(float(value)) else float(value)


def derived_metric(engine, p, metric: str, metrics=None) -> float | None:
    """``water_volume_m3`` (liquid at rest, :func:`~flpee_opt.design.figures.water_volume`) or
    ``swept_volume_m3`` (sum over the columns of the first branch's area times the stroke, m^3)."""
    from ..physics.geometry import circle_area
    from .figures import water_volume

    if metric == "water_volume_m3":
        return float(water_volume(engine, p).values[0])
    total = 0.0
    for column in engine.config.columns:
        stroke = (metrics.stroke_m or {}).get(column.name) if metrics is not None else None
        if stroke is None:
            return None
        total += circle_area(engine.param_value(f"columns.{column.name}.branches.{column.branches[0].name}.diameter",
                                                p)) * stroke
    return total


class _TrialTimeout(BaseException):
    """Raised by SIGALRM inside an evaluation over the per-trial time limit (a BaseException: the evaluator
    catches Exception)."""


_TIMED_OUT = {"fired": False}


def _alarm(signum, frame):  # pragma: no cover - signal handler
    # CasADi turns an exception raised while it runs into a solver failure ("rhs failed: KeyboardInterrupt") and
    # goes on: the timer repeats every 50 ms until the exception reaches Python code, and the flag decides
    _TIMED_OUT["fired"] = True
    raise _TrialTimeout()


@dataclass
class TrialOutcome:
    """What a trial gives Optuna: state ('complete' or 'pruned'), objective values, constraint values, attrs."""

    state: str
    values: list[float] | None
    constraints: list[float]
    attrs: dict[str, Any]


class Study:
    """Runs a study file: storage, samplers, worker processes, resume, the report (module docstring).

    ``Study(path, out=None, storage=None)``; :meth:`run` (``jobs`` worker processes), :meth:`evaluate_trial`
    (one design through this process's evaluator), :meth:`report` (write trials.csv, pareto.csv, ...).
    """

    def __init__(self, path: str | Path, out: str | Path | None = None, storage: str | None = None):
        self.defn = load_study(path)
        self.path = Path(path)
        self.out = Path(out) if out is not None else Path("results") / self.defn.name
        self.storage_url = storage
        self._evaluator = None
        self._space = None
        self._storage = None

    # ---- storage and study ---------------------------------------------------------------------------
    @property
    def journal_path(self) -> Path:
        return self.out / JOURNAL

    def storage(self):
        if self._storage is None:
            self._storage = open_storage(self.storage_url, self.out)
        return self._storage

    def optuna_study(self, stream: int = 0):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        directions = self.defn.directions
        return optuna.create_study(study_name=self.defn.name, storage=self.storage(), directions=directions,
                                   sampler=make_sampler(self.defn, stream), load_if_exists=True)

    @property
    def is_rdb(self) -> bool:
        return self.storage_url is not None and "://" in self.storage_url and not self.storage_url.startswith(
            "journal:")

    @contextlib.contextmanager
    def storage_lock(self):
        """Serialises taking trials (and creating the study): a PostgreSQL advisory lock for a postgresql://
        storage (workers on several machines), else a file lock in the study folder."""
        if self.is_rdb and self.storage_url.startswith("postgresql"):
            from sqlalchemy import text

            key = int.from_bytes(self.defn.name.encode()[:8].ljust(8, b"_"), "big") % (2**63)
            with self.storage().engine.connect() as conn:
                conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": key})
                try:
                    yield
                finally:
                    conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": key})
                    conn.commit()
        else:
            with _file_lock(self.out / ".ask.lock"):
                yield

    @property
    def space(self) -> DesignSpace:
        if self._space is None:
            _, self._space = build_space(self.defn)
        return self._space

    def distributions(self):
        from optuna.distributions import FloatDistribution

        return {v.name: FloatDistribution(v.lower, v.upper, log=v.log) for v in self.space.variables}

    @property
    def constraint_names(self) -> list[str]:
        names = []
        for metric, lo, hi in self.defn.constraint_bounds:
            names += ([f"{metric} >= {lo:g}"] if lo is not None else []) + ([f"{metric} <= {hi:g}"] if hi is not None else [])
        return names + ["stable cycle"]

    # ---- one trial -----------------------------------------------------------------------------------
    @property
    def evaluator(self):
        if self._evaluator is None:
            from .evaluator import CycleEvaluator

            self._evaluator = CycleEvaluator(self.space.engine, self.space)
        return self._evaluator

    def evaluate_trial(self, design: dict[str, float]) -> TrialOutcome:
        """Evaluate one design (within the per-trial time limit) and turn the metrics into a trial outcome."""
        limit = self.defn.trial_timeout_s
        t0 = time.perf_counter()
        metrics = None
        old = None
        evaluator = self.evaluator  # built outside the time limit (CasADi functions, once per process)
        _TIMED_OUT["fired"] = False
        if limit is not None and hasattr(signal, "setitimer"):
            old = signal.signal(signal.SIGALRM, _alarm)
            signal.setitimer(signal.ITIMER_REAL, limit, 0.05)
        try:
            metrics = evaluator.evaluate(design)
        except _TrialTimeout:
            pass
        finally:
            if old is not None:
                signal.setitimer(signal.ITIMER_REAL, 0)
                signal.signal(signal.SIGALRM, old)
        if _TIMED_OUT["fired"]:
            metrics = None
            self._evaluator = None  # its state may be half-updated: a fresh one for the next trial
        wall = time.perf_counter() - t0
        if metrics is None:
            attrs = {"verdict": "trial_timeout", "message": f"the evaluation took longer than the per-trial time "
                     f"limit trial_timeout = {limit:g} s", "metrics": {}, "method": "", "iterations": None,
                     "wall_time_s": wall}
            return TrialOutcome("pruned", None, [1.0], attrs)
        return self.outcome(metrics, wall)

    def outcome(self, metrics, wall: float | None = None) -> TrialOutcome:
        row = json_ready(metrics.to_row())
        for name in self.defn.spec.design.variables:
            row.pop(name, None)
        check = self.space.check(metrics.design) if metrics.design else None
        p = check.p if check is not None and check.valid else None
        for m in DERIVED_METRICS:
            row[m] = metric_value(metrics, m, self.space, p) if metrics.has_cycle else (
                derived_metric(self.space.engine, p, m) if m == "water_volume_m3" and p is not None else None)
        row["min_clearance_m"] = metrics.min_clearance_m
        attrs = {"verdict": metrics.verdict, "message": metrics.message, "metrics": row, "method": metrics.method,
                 "iterations": metrics.iterations, "wall_time_s": wall if wall is not None else metrics.wall_time_s}
        if not metrics.has_cycle:
            return TrialOutcome("pruned", None, [1.0], attrs)
        values = [metric_value(metrics, m, self.space, p) for m in self.defn.objective_names]
        if any(v is None for v in values):
            attrs["message"] += "; an objective has no value"
            return TrialOutcome("pruned", None, [1.0], attrs)
        constraints = []
        for metric, lo, hi in self.defn.constraint_bounds:
            v = metric_value(metrics, metric, self.space, p)
            if v is None:
                constraints.append(1.0)
                continue
            if lo is not None:
                constraints.append(lo - v)
            if hi is not None:
                constraints.append(v - hi)
        rho = metrics.spectral_radius
        constraints.append(0.0 if metrics.verdict == "stable_cycle" else max(1e-9, (rho or 2.0) - 1.0))
        attrs["feasible"] = all(c <= 0 for c in constraints)
        return TrialOutcome("complete", [float(v) for v in values], [float(c) for c in constraints], attrs)

    # ---- running ---------------------------------------------------------------------------------------
    def prepare(self) -> dict[str, Any]:
        """Create or load the study; mark trials left RUNNING by a killed run FAIL and enqueue them again;
        enqueue the baseline of a new study.  Returns counts."""
        from optuna.trial import TrialState

        self.out.mkdir(parents=True, exist_ok=True)
        self.space  # noqa: B018 - a bad design space or engine is an error here, not in every worker process
        with self.storage_lock():
            return self._prepare(TrialState)

    def _prepare(self, TrialState) -> dict[str, Any]:
        study = self.optuna_study()
        storage = study._storage
        retried = []
        if self.is_rdb:  # other machines' workers may be running: their heartbeats tell the dead ones
            before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))}
            _fail_stale(study)
            retried = sorted({t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))} - before)
        else:  # one run per folder (.run.lock): every RUNNING trial belongs to a dead process
            for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                storage.set_trial_user_attr(t._trial_id, "failed_reason", "its worker process died (killed run); "
                                            "the design is enqueued again")
                storage.set_trial_state_values(t._trial_id, TrialState.FAIL)
                _enqueue_retry(study, t)
                retried.append(t.number)
        self._check_same_study(study)
        if not study.user_attrs.get("created"):
            study.set_user_attr("created", time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
            study.set_user_attr("study_file", str(self.path.resolve()))
            study.set_user_attr("objectives", [o.model_dump() for o in self.defn.spec.objectives])
            study.set_user_attr("n_trials", self.defn.spec.n_trials)
            study.set_user_attr("variables", {v.name: list(v.paths) for v in self.space.variables})
            study.set_user_attr("fixed", dict(self.space.fixed))
            study.set_user_attr("engine_overrides", dict(self.space.engine_overrides))
            study.set_user_attr("cycle_frequency_paths", cycle_frequency_paths(self.space.engine.config))
            study.set_user_attr("engine", str(self.defn.engine_path))
            if self.defn.spec.baseline:
                study.enqueue_trial(self.space.baseline, user_attrs={"baseline": True})
        done = len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))
        return {"retried": retried, "done": done}

    def _check_same_study(self, study) -> None:
        """A study continued from the storage must have the study file's design variables and objectives
        (another study file with the same name, or an edited one, would mix two searches in one front)."""
        stored_vars, stored_objs = study.user_attrs.get("variables"), study.user_attrs.get("objectives")
        current_vars = {v.name: list(v.paths) for v in self.space.variables}
        current_objs = [o.model_dump() for o in self.defn.spec.objectives]
        problems = []
        if stored_vars is not None and stored_vars != current_vars:
            problems.append(f"design variables {stored_vars} (the file has {current_vars})")
        if stored_objs is not None and stored_objs != current_objs:
            problems.append(f"objectives {stored_objs} (the file has {current_objs})")
        if problems:
            where = self.storage_url or str(self.journal_path)
            raise StudyFileError(f"{self.path}: the study {self.defn.name!r} in the storage {where!r} was created with "
                                 f"other {' and '.join(problems)}; give the study another name: (or another --out "
                                 "or --storage) to start a new one")

    def work(self, deadline: float | None = None, progress=None, max_new: int | None = None, worker: int = 0) -> int:
        """The worker loop of one process: take a trial while fewer than ``n_trials`` are finished or running,
        evaluate it, tell the storage.  Returns the number of trials this worker ran."""
        from optuna.trial import TrialState

        with self.storage_lock():
            existing = len(self.optuna_study().get_trials(deepcopy=False))
        study = self.optuna_study(stream=1 + worker + 1000 * existing + (os.getpid() % 997 if self.is_rdb else 0))
        import warnings

        # optuna warns that heartbeats are kept by study.optimize only: this loop keeps them itself (_heartbeat)
        warnings.filterwarnings("ignore", message=".*[Hh]eartbeat.*")
        dists = self.distributions()
        total = self.defn.spec.n_trials
        ran = 0
        while True:
            if deadline is not None and time.time() >= deadline:
                break
            if max_new is not None and ran >= max_new:
                break
            with self.storage_lock():
                if self.is_rdb:
                    _fail_stale(study)  # a dead worker's trial (no heartbeat) is failed and enqueued again
                counted = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED,
                                                                   TrialState.RUNNING))
                if len(counted) >= total:
                    break
                trial = study.ask(dists)
                trial.set_user_attr("pid", os.getpid())
            design = {name: float(trial.params[name]) for name in dists}
            with _heartbeat(trial, study):
                out = self.evaluate_trial(design)
            for key, value in out.attrs.items():
                trial.set_user_attr(key, json_ready(value))
            trial.set_user_attr("constraints", out.constraints)
            if _HAS_SET_CONSTRAINT:  # a design without figures violates every constraint (as constraints_func gave)
                values = out.constraints if out.state == "complete" else [1.0] * len(self.constraint_names)
                for key, value in zip(self.constraint_names, values, strict=True):
                    trial.set_constraint(key, value)
            if out.state == "complete":
                study.tell(trial, out.values)
            else:
                study.tell(trial, state=TrialState.PRUNED)
            ran += 1
            if progress is not None:
                progress(trial.number, out)
        return ran

    def run(self, jobs: int = 1, echo=print, progress: bool = True) -> dict[str, Any]:
        """Prepare, run ``jobs`` worker processes (in this process for 1), write the report.

        ``progress``: a progress bar (rich) while the study runs: trials finished / total, feasible trials, the
        best feasible value of each objective, the ETA; polled from the storage by this process, so the same
        with ``jobs`` worker processes; plain lines now and then instead when stdout is not a terminal
        (:class:`ProgressView`).  A worker process that ends with a non-zero exit code (killed, an error) makes
        the run fail with :class:`StudyWorkerError` (exit code 1) once the other workers have finished and the
        report of the finished trials is written."""
        with self._run_locks():
            info = self.prepare()
            if info["retried"]:
                echo(f"resumed: trial(s) {info['retried']} of a killed run marked FAIL and enqueued again")
            if info["done"]:
                echo(f"resumed: {info['done']} of {self.defn.spec.n_trials} trials already finished")
            deadline = time.time() + self.defn.timeout_s if self.defn.timeout_s else None
            t0 = time.time()
            failed: list[tuple[int, int | None, int]] = []
            view = ProgressView(self, echo, deadline=deadline, jobs=jobs) if progress else None
            with view if view is not None else contextlib.nullcontext():
                if jobs <= 1:
                    self.work(deadline, progress=(lambda number, out: view.update()) if view is not None else None)
                else:
                    from multiprocessing.connection import wait

                    ctx = multiprocessing.get_context("spawn")
                    procs = [ctx.Process(target=_worker_main, args=(str(self.path), str(self.out), self.storage_url,
                                                                     deadline, False, k), daemon=False)
                             for k in range(jobs)]
                    for proc in procs:
                        proc.start()
                    while any(proc.is_alive() for proc in procs):
                        wait([proc.sentinel for proc in procs if proc.is_alive()], timeout=POLL_S)
                        if view is not None:
                            view.update()
                    for proc in procs:
                        proc.join()
                    failed = [(k, proc.pid, proc.exitcode) for k, proc in enumerate(procs) if proc.exitcode]
            summary = self.report(echo=echo)
            summary["run_wall_time_s"] = time.time() - t0
            if failed:
                raise StudyWorkerError(failed, jobs, summary)
            return summary

    @contextlib.contextmanager
    def _run_locks(self):
        """One run per study folder (``OUT/.run.lock``: its report files) and, for a journal storage, one run
        per journal file (``.<journal name>.run.lock`` next to it, whatever ``--out`` is): a run fails every
        trial left RUNNING in its journal as a killed run's, which holds only while no other run uses it."""
        with contextlib.ExitStack() as stack:
            stack.enter_context(_file_lock(self.out / ".run.lock", blocking=False,
                                           what=f"the study folder {str(self.out)!r}"))
            journal = journal_file(self.storage_url, self.out)
            if journal is not None:
                journal = journal.resolve()
                stack.enter_context(_file_lock(
                    journal.parent / f".{journal.name}.run.lock", blocking=False,
                    what=f"the journal file {str(journal)!r}", field="--out" if self.storage_url is None else "--storage",
                    hint="a journal file takes one 'flpee study run' at a time (a run takes every trial left RUNNING "
                         "in it for a killed run's and fails it); use --jobs N for more workers on this machine, or a "
                         "postgresql:// storage for runs on several machines"))
            yield

    # ---- report ------------------------------------------------------------------------------------
    def report(self, echo=print) -> dict[str, Any]:
        from .study_report import write_report

        return write_report(self.storage(), self.out, name=self.defn.name, echo=echo)


# --------------------------------------------------------------------------------------------------
# progress while a study runs; a worker process that failed
# --------------------------------------------------------------------------------------------------
POLL_S = 1.0  #: how often the parent of the worker processes polls the storage for the progress


def _interactive_stdout() -> bool:
    try:
        return sys.stdout.isatty() and os.environ.get("TERM", "") != "dumb"
    except (AttributeError, ValueError):  # no real stdout (closed, replaced)
        return False


def _duration(seconds: float) -> str:
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s"
    if seconds < 3600:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"


class ProgressView:
    """The progress of a running study, polled from its storage (so the same with any number of worker
    processes): trials finished / total, running, feasible, the best feasible value of each objective and the
    ETA (from this run's rate; the timeout when it comes first).

    A rich progress bar when stdout is an interactive terminal; otherwise (CI logs, pipes) a plain line when
    the count has changed and ``plain_every_s`` have passed or another tenth of the total is done, and one at
    the end.  Used as a context manager; :meth:`update` polls and shows."""

    def __init__(self, study: Study, echo=print, deadline: float | None = None, jobs: int = 1,
                 terminal: bool | None = None, plain_every_s: float = 30.0):
        self.study, self.echo, self.deadline, self.jobs = study, echo, deadline, jobs
        self.total = study.defn.spec.n_trials
        self.terminal = _interactive_stdout() if terminal is None else terminal
        self.plain_every_s = plain_every_s
        self.stats: dict[str, Any] = {}
        self.lines: list[str] = []  # the plain lines shown
        self._optuna = None
        self._bar = self._task = None
        self._t0 = time.time()
        self._done0: int | None = None
        self._ref: tuple[float, int] | None = None
        self._last_time, self._last_step, self._last_done = time.time(), -1, None

    def poll(self) -> dict[str, Any]:
        """Counts and best values from the storage."""
        import optuna

        if self._optuna is None:
            self._optuna = optuna.load_study(study_name=self.study.defn.name, storage=self.study.storage())
        trials = self._optuna.get_trials(deepcopy=False)
        names, directions = self.study.defn.objective_names, self.study.defn.directions
        done = running = feasible = 0
        best: dict[str, float] = {}
        for t in trials:
            state = t.state.name
            if state == "RUNNING":
                running += 1
            if state not in ("COMPLETE", "PRUNED"):
                continue
            done += 1
            if state == "COMPLETE" and t.user_attrs.get("feasible") and t.values is not None:
                feasible += 1
                for n, d, v in zip(names, directions, t.values, strict=True):
                    if n not in best or (v > best[n] if d == "maximize" else v < best[n]):
                        best[n] = v
        now = time.time()
        if self._done0 is None:
            self._done0, self._t0 = done, now
        elif self._ref is None and done > self._done0:
            self._ref = (now, done)  # the first trial(s) of this run: the rate from here (not the start-up)
        if self._ref is not None and done > self._ref[1]:
            rate = (done - self._ref[1]) / (now - self._ref[0])
        else:
            rate = (done - self._done0) / (now - self._t0) if now > self._t0 else 0.0
        remaining = max(0, self.total - done)
        eta = remaining / rate if rate > 0 else None
        self.stats = {"done": done, "running": running, "feasible": feasible, "best": best, "eta_s": eta,
                      "timeout_in_s": None if self.deadline is None else self.deadline - now}
        return self.stats

    def text(self) -> str:
        """feasible, best values and ETA in one line (without the count)."""
        s = self.stats
        best = ", ".join(f"{n} {v:.4g}" for n, v in s["best"].items()) or "-"
        eta = "-" if s["done"] >= self.total else "?" if s["eta_s"] is None else _duration(s["eta_s"])
        left = s["timeout_in_s"]
        timeout = (f" (timeout in {_duration(left)})" if left is not None and s["done"] < self.total
                   and (s["eta_s"] is None or s["eta_s"] > left) else "")
        running = f", {s['running']} running" if s["running"] else ""
        return f"{s['feasible']} feasible{running}; best {best}; ETA {eta}{timeout}"

    def __enter__(self) -> Self:
        self.poll()
        if self.terminal:
            from rich.console import Console
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

            self._bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("trials; {task.fields[info]}"), TimeElapsedColumn(),
                                 console=Console(file=sys.stdout), refresh_per_second=2)
            self._task = self._bar.add_task(self.study.defn.name, total=self.total, completed=self.stats["done"],
                                            info=self.text())
            self._bar.start()
        else:
            self._last_step = self.stats["done"] * 10 // self.total
            self._last_done = self.stats["done"]
        return self

    def update(self, final: bool = False) -> None:
        try:
            self.poll()
        except Exception:  # noqa: BLE001 - the display must never stop the run (a storage hiccup: next poll)
            if not final:
                return
        s = self.stats
        if self._bar is not None:
            self._bar.update(self._task, completed=s["done"], info=self.text())
            return
        now, step = time.time(), s["done"] * 10 // self.total
        changed = s["done"] != self._last_done
        if (changed and (now - self._last_time >= self.plain_every_s or step > self._last_step)) or (
                final and (changed or not self.lines)):
            line = f"{self.study.defn.name}: {s['done']}/{self.total} trials; {self.text()}"
            self.echo(line)
            self.lines.append(line)
            self._last_time, self._last_step, self._last_done = now, step, s["done"]

    def __exit__(self, *exc) -> bool:
        try:
            self.update(final=True)
        finally:
            if self._bar is not None:
                self._bar.stop()
        return False


def _exit_text(code: int) -> str:
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"was killed by {name} (exit code {code})"
    return f"ended with exit code {code} (its error is printed above)"


class StudyWorkerError(SolverFailure):
    """A worker process of a study run ended with a non-zero exit code (exit code 1 of ``flpee study run``).
    ``failed``: (worker index from 0, pid, exit code) for each; ``summary``: the report of the finished trials."""

    def __init__(self, failed: list[tuple[int, int | None, int]], jobs: int, summary: dict[str, Any] | None = None):
        self.failed, self.summary = failed, summary
        parts = [f"worker process {k + 1} of {jobs} (pid {pid}) {_exit_text(code)}" for k, pid, code in failed]
        counts = (f"; {summary['finished']} of {summary['n_trials']} trials finished, the report is written for "
                  "them" if summary else "")
        super().__init__("design study: " + "; ".join(parts) + counts,
                         hint="rerun the same command to continue: finished trials are kept, a trial the worker "
                              "left running is failed and its design evaluated again")


def _worker_main(path: str, out: str, storage: str | None, deadline: float | None, progress: bool,
                 worker: int = 0) -> None:
    """A worker process: dies with its parent (Linux PR_SET_PDEATHSIG), one evaluator for all its trials."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    try:
        study = Study(path, out, storage)
        study.work(deadline, worker=worker)  # the parent polls the storage for the progress (``progress`` unused)
    except DesignError as exc:  # e.g. the study file edited while the run starts: a message, not a traceback
        print(f"error: worker process {worker + 1}: {exc}", file=sys.stderr, flush=True)
        sys.exit(2)


def _enqueue_retry(study, trial) -> None:
    study.enqueue_trial(dict(trial.params), user_attrs={"retry_of": trial.number, **(
        {"baseline": True} if trial.user_attrs.get("baseline") else {})}, skip_if_exists=False)


def _retry_stale(study, trial) -> None:
    """RDB heartbeat callback: the trial of a dead worker (FAIL by now) is enqueued again."""
    _enqueue_retry(study, trial)


def _fail_stale(study) -> None:
    import warnings

    try:
        from optuna.storages import fail_stale_trials  # public since optuna 2.9 (experimental)
    except ImportError:  # pragma: no cover - older optuna
        from optuna.storages._heartbeat import fail_stale_trials

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # experimental API warning
        fail_stale_trials(study)


@contextlib.contextmanager
def _heartbeat(trial, study):
    """The RDB storage's heartbeat while a trial runs (what study.optimize does; ask/tell does not)."""
    from optuna.storages._heartbeat import get_heartbeat_thread

    with get_heartbeat_thread(trial._trial_id, study._storage):
        yield


HEARTBEAT_INTERVAL_S, GRACE_PERIOD_S = 5, 20


def journal_file(url: str | None, out: Path) -> Path | None:
    """The journal file of a storage (``OUT/journal.log`` by default, ``PATH.log``, ``journal:PATH``), or None
    for an RDB URL."""
    if url is None:
        return Path(out) / JOURNAL
    if url.startswith("journal:") or url.endswith(".log"):
        return Path(url.removeprefix("journal:"))
    return None


def open_storage(url: str | None, out: Path):
    """The Optuna storage: the journal file in ``out`` by default, else an Optuna storage URL (RDB URLs with
    heartbeats); an unreachable or unknown URL is a :class:`StudyFileError` naming it."""
    import optuna
    from optuna.storages.journal import JournalFileBackend, JournalStorage

    file = journal_file(url, out)
    if file is not None:
        file.parent.mkdir(parents=True, exist_ok=True)
        return JournalStorage(JournalFileBackend(str(file)))
    try:
        import inspect
        import warnings

        callback = ("heartbeat_stale_trial_callback" if "heartbeat_stale_trial_callback" in
                    inspect.signature(optuna.storages.RDBStorage).parameters else "failed_trial_callback")
        for attempt in range(4):  # workers starting together on a new database race to create its tables
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # heartbeats are 'experimental'
                    return optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT_INTERVAL_S,
                                                      grace_period=GRACE_PERIOD_S, **{callback: _retry_stale})
            except Exception as exc:
                if attempt == 3 or "duplicate key" not in str(exc) and "already exists" not in str(exc):
                    raise
                time.sleep(0.5 * (attempt + 1))
    except Exception as exc:  # noqa: BLE001 - every failure to open a storage is the URL's problem
        raise StudyFileError(f"--storage: cannot open the storage {url!r}: {type(exc).__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''}") from None


@contextlib.contextmanager
def _file_lock(path: Path, blocking: bool = True, what: str = "", field: str = "--out", hint: str = ""):
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            raise StudyFileError(f"{field}: {what} is in use by another 'flpee study run' (lock {str(path)!r})"
                                 + (f"; {hint}" if hint else "")) from None
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def load_trials(storage, name: str | None = None):
    """The trials of a study in a storage (the only study when ``name`` is None)."""
    import optuna

    summaries = optuna.study.get_all_study_summaries(storage)
    if not summaries:
        raise StudyFileError("no study in the storage")
    if name is None:
        name = summaries[0].study_name
    return optuna.load_study(study_name=name, storage=storage)


__all__ = ["METRICS", "SAMPLERS", "ConstraintSpec", "ObjectiveSpec", "ProgressView", "SamplerSpec", "Study",
           "StudyDefinition", "StudyFileError", "StudySpec", "StudyWorkerError", "TrialOutcome", "build_space",
           "journal_file", "load_study", "metric_value", "open_storage"]


# --------------------------------------------------------------------------------------------------
# the command line: flpee study run | report (registered by flpee_opt/cli.py)
# --------------------------------------------------------------------------------------------------
_STORAGE_SCHEMES = ("postgresql", "postgresql+psycopg2", "postgresql+psycopg", "mysql", "mysql+pymysql", "sqlite",
                    "journal")


def _storage_problem(url: str) -> str | None:
    if url.endswith(".log") and "://" not in url:
        return None
    scheme = url.split("://", 1)[0] if "://" in url else url.split(":", 1)[0] if url.startswith("journal:") else ""
    if scheme not in _STORAGE_SCHEMES:
        return (f"unknown storage (allowed: a journal file PATH.log or journal:PATH, or an Optuna RDB URL "
                f"{', '.join(s + '://...' for s in _STORAGE_SCHEMES if s != 'journal')})")
    return None


def study_run_command(study_file: Path, out: Path | None, jobs: int, storage: str | None, quiet: bool, echo,
                      refine: int = 0) -> int:
    from ..cli_errors import Options

    opts = Options("flpee study run")
    opts.integer("--refine", refine, ge=0, le=100)
    opts.input_file("STUDY", study_file, "a design study file (YAML)")
    opts.output_dir("--out", out)
    opts.integer("--jobs", jobs, ge=1, le=256)
    if storage is not None:
        problem = _storage_problem(storage)
        if problem:
            opts.problem("--storage", problem, storage)
    opts.done()
    study = Study(study_file, out, storage)
    summary = study.run(jobs=jobs, echo=echo, progress=not quiet)
    echo(f"{summary['run_wall_time_s']:.1f} s; Pareto trials {summary['pareto_trials']}; beating the baseline on "
         f"every objective: {summary['pareto_beating_baseline_on_all']}")
    if summary["finished"] < summary["n_trials"]:
        echo(f"note: {summary['finished']} of {summary['n_trials']} trials finished (timeout?); rerun the same "
             "command to continue")
    if refine:
        from .refine import refine_front

        echo(f"refining {refine} Pareto design(s) with the gradient optimiser (epsilon-constraint) ...")
        result = refine_front(study, refine, echo=echo)
        if result["hypervolume_refined"] < result["hypervolume_sampled"] * (1 - 1e-9):
            echo("warning: the refined front's hypervolume is below the sampled front's")
            return 1
    return 0


def study_report_command(folder: Path, storage: str | None, echo) -> int:
    from ..cli_errors import Options

    opts = Options("flpee study report")
    if storage is None:
        if not folder.is_dir():
            opts.problem("DIR", "no such folder, expected the result folder of 'flpee study run'", folder)
        elif not (folder / JOURNAL).is_file():
            opts.problem("DIR", f"holds no study journal ({JOURNAL}); give the folder of 'flpee study run' or "
                         "--storage URL", folder)
    else:
        opts.output_dir("DIR", folder)
        problem = _storage_problem(storage)
        if problem:
            opts.problem("--storage", problem, storage)
    opts.done()
    write_report(open_storage(storage, folder), folder, echo=echo)
    return 0


def write_report(storage, out, name=None, echo=print):
    from .study_report import write_report as _write

    return _write(storage, out, name=name, echo=echo)


def register(app) -> None:
    """``flpee study run`` and ``flpee study report`` (a typer sub-app)."""
    sub = typer.Typer(no_args_is_help=True, help="Design studies from YAML with Optuna: Pareto fronts, resumable, "
                      "parallel.")

    def _fail(exc: Exception) -> None:
        from ..cli import echo_error

        echo_error("error", str(exc))
        raise typer.Exit(2) from None

    @sub.command("run")
    def run(study: Path,
            out: Annotated[Path | None, typer.Option(help="Study folder (journal, report; default "
                                                        "results/<study name>)")] = None,
            jobs: Annotated[int, typer.Option(help="Worker processes")] = 1,
            storage: Annotated[str | None, typer.Option(help="Optuna storage URL (default: the journal file "
                                                             "OUT/journal.log)")] = None,
            quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar (nor progress lines when "
                                                                      "stdout is not a terminal)")] = False,
            refine: Annotated[int, typer.Option(help="Then refine K Pareto designs with the gradient optimiser "
                                                     "(epsilon-constraint; refined.csv, refine.json, "
                                                     "refined_<i>.yaml)")] = 0) -> None:
        """Run (or continue) a design study: every trial through the cycle evaluator; the report at the end."""
        try:
            code = study_run_command(study, out, jobs, storage, quiet, typer.echo, refine)
        except DesignError as exc:
            _fail(exc)
        raise typer.Exit(code)

    @sub.command("worker")
    def worker(study: Path,
               storage: Annotated[str | None, typer.Option(help="The study's shared storage URL (postgresql://...)")]
               = None,
               out: Annotated[Path | None, typer.Option(help="Local folder (lock, report; default "
                                                           "results/<study name>)")] = None,
               jobs: Annotated[int, typer.Option(help="Worker processes")] = 1,
               quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar")] = False) -> None:
        """Add workers to a study in a shared storage (from this or another machine): the same as
        'flpee study run STUDY --storage URL'."""
        if storage is None:
            from ..cli_errors import NO_VALUE, InputError

            message = "a worker needs the study's shared storage (e.g. postgresql://user@host/db)"
            raise InputError([("--storage", message, NO_VALUE)], "invalid options of flpee study worker")
        try:
            code = study_run_command(study, out, jobs, storage, quiet, typer.echo)
        except DesignError as exc:
            _fail(exc)
        raise typer.Exit(code)

    @sub.command("report")
    def report(folder: Annotated[Path, typer.Argument(metavar="DIR", help="The study folder")],
               storage: Annotated[str | None, typer.Option(help="Optuna storage URL (default DIR/journal.log)")]
               = None) -> None:
        """Write the report of a study (trials.csv, pareto.csv, pareto.png, design_<n>.yaml) into DIR."""
        try:
            code = study_report_command(folder, storage, typer.echo)
        except DesignError as exc:
            _fail(exc)
        raise typer.Exit(code)

    app.add_typer(sub, name="study")
