"""The calibration problem as the caller states it, and as the estimator resolves it.

The caller's side: :class:`FreeParameter`, :class:`ChannelFit`, :class:`RecordFit`, :class:`EstimatorOptions`.
:class:`Problem` checks them against the engine and the records and keeps its own resolved copies
(:class:`ResolvedParameter`: bounds intersected with the engine's, a scale chosen; :class:`RecordData`: the
integration grid of a record, its shooting intervals, its fitted channels).  The caller's objects are read,
never changed: a list of ``FreeParameter`` can be passed to several fits.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..config import ModelError, load_model, parameter_table
from ..model import build_engine
from .records import Record, RecordError, ResolvedChannel, resolve_channel


class CalibrationError(RuntimeError):
    """The estimation problem is ill-posed or the solver failed; the message says why and what to try."""


class CalibrationSolverError(CalibrationError):
    """The problem was well posed but the solver failed (IPOPT's status, or the simulation at the estimate):
    ``flpee calibrate`` exits 1 for it, 2 for the other calibration errors (bad input)."""


@dataclass
class FreeParameter:
    """A parameter to estimate (SI values).  ``per_record``: one value per record (e.g. initial states); its
    ``initial`` may then be None: each record's own value (engine file and the record's overrides)."""

    path: str
    initial: float | None
    lower: float = -math.inf
    upper: float = math.inf
    scale: float | None = None
    per_record: bool = False


@dataclass
class ChannelFit:
    """How a channel enters the fit.

    ``offset``: ``"estimate"`` (a constant sensor offset per record is estimated), ``"none"`` or a fixed
    value (SI).  ``float_sink``: ``"estimate"`` (one float gain k_f in s^2 for the channel), ``"none"`` or a
    fixed value (s^2); only for level channels.  ``weight`` multiplies the noise-based weight 1/sigma^2.
    """

    name: str
    weight: float = 1.0
    offset: str | float = "none"
    float_sink: str | float = "none"

    @property
    def fixed_offset(self) -> float:
        """The fixed sensor offset (SI): 0 unless a number is given."""
        return float(self.offset) if isinstance(self.offset, (int, float)) else 0.0


@dataclass
class RecordFit:
    """A record in a fit.  ``initial``: ``"model"`` (the engine's initial state, possibly with per-record
    free parameters), ``"free"`` (every state at the first sample is an unknown) or a list of state names
    (``main.x``, ``tank.m``, ...) that are unknown.  ``set``: extra overrides for this record."""

    record: Record
    initial: str | list[str] = "model"
    set: dict[str, Any] = field(default_factory=dict)


@dataclass
class EstimatorOptions:
    """How the estimator runs; the single definition of the ``estimator:`` block of a study file too
    (:mod:`.study` builds its schema from these fields).  A field with a ``dimension`` in its metadata is a
    quantity (SI here; a number in SI units or a string with units in a study file); ``auto``: the study file
    writes ``auto`` for None."""

    method: str = "multiple_shooting"
    interval: float = field(default=0.1, metadata={"dimension": "time"})  # s between shooting nodes
    integrator: str = "rk4"  # rk4 (default, also 'auto') | ros3p | ros2: see the estimator's module docstring
    substeps: int | None = field(default=None, metadata={"auto": True})  # per sample interval; None: automatic
    velocity_width: float = field(default=1e-4, metadata={"dimension": "velocity"})  # m/s, final width of the
    # smoothed dry-friction sign
    continuation: bool | list[float] = True  # widths before the final one; True: [1e-3]
    stick_schedule: bool = True  # take the stuck intervals from the event-driven simulation (see module doc)
    max_iter: int = 300
    tol: float = 1e-6
    verbose: bool = False
    threads: int = 2
    check_model_error: bool = True
    model_error_limit: float = 0.25  # warn when the smoothed-model error RMS exceeds this fraction of sigma
    correlation_limit: float = 0.95
    relative_error_limit: float = 0.5
    whiteness_alpha: float = 0.01

    def continuation_widths(self) -> list[float]:
        """The smoothing widths of the continuation stages, widest first (all wider than the final one)."""
        if self.continuation is True:
            widths = [1e-3] if self.velocity_width < 1e-3 else []
        elif self.continuation is False:
            widths = []
        else:
            widths = [float(v) for v in self.continuation]
        return [v for v in widths if v > self.velocity_width]


@dataclass(frozen=True)
class ResolvedParameter:
    """The problem's copy of a :class:`FreeParameter`: bounds intersected with the engine's, scale chosen
    (the caller's value, else the largest initial value, else the span of the bounds, else 1)."""

    path: str
    initial: float | None
    lower: float
    upper: float
    scale: float
    per_record: bool
    unit: str


@dataclass
class RecordData:
    """A record on its integration grid: the sample times plus fillers across gaps wider than 1.5 sample
    periods (and from t = 0 to the first sample), cut into shooting intervals of ``M`` steps."""

    fit: RecordFit
    name: str
    p_base: np.ndarray  # the record's parameter vector (engine file, study set, record overrides)
    valve_open: np.ndarray  # initial state of the controlled valves (held in the smooth NLP)
    grid: np.ndarray
    dts: np.ndarray  # (M, n_nodes): the step lengths of every interval (zero-padded at the end)
    n_nodes: int
    channels: list[tuple[int, ResolvedChannel, np.ndarray, np.ndarray, float]]  # (channel idx, resolved, grid idx, y, sigma)
    free_states: list[int]
    sample_grid_index: np.ndarray

    @property
    def record(self) -> Record:
        return self.fit.record

    def step_midpoints(self) -> np.ndarray:
        """Midpoints (record clock) of every integration step, in the order of the stuck schedules."""
        steps = self.dts.ravel(order="F")
        return self.grid[0] + np.concatenate([[0.0], np.cumsum(steps)[:-1]]) + 0.5 * steps

    def node_times(self, M: int) -> np.ndarray:
        """The times of the shooting nodes (the end of every interval)."""
        return self.grid[np.minimum(np.arange(1, self.n_nodes + 1) * M, len(self.grid) - 1)]


class Problem:
    """The validated problem: the engine, the free parameters (resolved copies), the channels, the records on
    their grids.  Raises :class:`CalibrationError` naming what is wrong and what to do."""

    def __init__(self, engine_path: str | Path, records: list[RecordFit], channels: list[ChannelFit],
                 parameters: list[FreeParameter], options: EstimatorOptions | None = None,
                 sets: dict[str, Any] | None = None) -> None:
        self.options = opts = replace(options) if options is not None else EstimatorOptions()
        if opts.method not in ("multiple_shooting", "shooting"):
            raise CalibrationError(
                f"estimator method {opts.method!r} is not available: use 'multiple_shooting'.  (Direct collocation on "
                "the sample grid cannot resolve the dry-friction switches inside a sample interval; see "
                "docs/calibration.md.)")
        if opts.integrator not in ("auto", "rk4", "ros2", "ros3p"):
            raise CalibrationError(f"integrator {opts.integrator!r}: use 'auto', 'rk4', 'ros3p' or 'ros2'")
        if not records:
            raise CalibrationError("no records to fit")
        if not parameters:
            raise CalibrationError("no free parameters: name at least one parameter path to estimate")
        self.engine_path = Path(engine_path)
        self.sets = dict(sets or {})
        try:
            config = load_model(self.engine_path, self.sets)
        except ModelError as exc:
            raise CalibrationError(str(exc)) from None
        self.engine = engine = build_engine(config)
        self.names = engine.param_names
        self.nx = engine.x.numel()
        self.nc = len(config.columns)
        self.column_names = [c.name for c in config.columns]
        self.state_names = [s.name for s in engine.states]
        self.setup_warnings: list[str] = []
        if engine.controlled_valves:
            self.setup_warnings.append(
                f"the engine has controlled valves ({', '.join(v.name for v in engine.controlled_valves)}): the smooth "
                "NLP holds them in their initial state, only the exact-model refinement switches them; calibrate on "
                "rig configurations without valve events where possible")
        self.records_in = list(records)
        self.channel_fit = {c.name: c for c in channels}
        checked = self._check_parameters(parameters)
        self._prepare_channels()
        self.records = self._prepare_records()
        self.M = self.records[0].dts.shape[0]
        for rd in self.records:
            if rd.dts.shape[0] != self.M:
                raise CalibrationError(f"records sample at different rates ({rd.name!r}: {rd.dts.shape[0]} samples per "
                                       f"interval, {self.records[0].name!r}: {self.M}); resample them to one rate")
        self.per_record_initial: dict[tuple[int, str], float] = {}
        self.parameters = tuple(self._resolve(fp, lower, upper) for fp, lower, upper in checked)

    # ---- parameters -----------------------------------------------------------------------------
    def _check_parameters(self, parameters: list[FreeParameter]) -> list[tuple[FreeParameter, float, float]]:
        """Known, distinct, physical paths with an initial guess inside the bounds (intersected with the
        engine's); returns (parameter, lower, upper)."""
        infos = {info.path: info for info in self.engine.parameters}
        seen, out = set(), []
        for fp in parameters:
            if fp.path not in infos:
                close = [n for n in self.names if fp.path.split(".")[-1] in n][:8]
                raise CalibrationError(f"unknown parameter {fp.path!r}" + (f" (similar: {close})" if close else "")
                                       + "; `flpee check ENGINE` lists every parameter path")
            if fp.path in seen:
                raise CalibrationError(f"parameter {fp.path!r} is listed twice")
            if fp.path.startswith("smoothing."):
                raise CalibrationError(f"{fp.path!r} is a numerical setting, not a physical parameter")
            seen.add(fp.path)
            info = infos[fp.path]
            lower, upper = max(fp.lower, info.lower), min(fp.upper, info.upper)
            if fp.initial is None:
                if not fp.per_record:
                    raise CalibrationError(f"parameter {fp.path!r}: an initial guess is required (only per-record "
                                           "parameters may take each record's own value)")
            elif not lower <= fp.initial <= upper:
                raise CalibrationError(f"parameter {fp.path!r}: initial guess {fp.initial:.6g} {info.unit} lies outside "
                                       f"its bounds [{lower:.6g}, {upper:.6g}]")
            out.append((fp, lower, upper))
        return out

    def _resolve(self, fp: FreeParameter, lower: float, upper: float) -> ResolvedParameter:
        """Each record's initial value (``per_record_initial``) and the scale of one parameter."""
        i = self.names.index(fp.path)
        for r, rd in enumerate(self.records):
            value = rd.p_base[i] if fp.initial is None else fp.initial
            if not lower <= value <= upper:
                raise CalibrationError(f"parameter {fp.path!r}: the initial value {value:.6g} of record {rd.name!r} "
                                       f"lies outside the bounds [{lower:.6g}, {upper:.6g}]")
            self.per_record_initial[(r, fp.path)] = float(value)
        scale = fp.scale
        if scale is None:
            ref = max(abs(self.per_record_initial[(r, fp.path)]) for r in range(len(self.records)))
            span = upper - lower
            scale = ref if ref > 0 else (span if math.isfinite(span) and span > 0 else 1.0)
        unit = next(info.unit for info in self.engine.parameters if info.path == fp.path)
        return ResolvedParameter(fp.path, fp.initial, lower, upper, float(scale), fp.per_record, unit)

    def guess_p(self, r: int) -> np.ndarray:
        """The parameter vector of record ``r`` at the initial guesses."""
        p = self.records[r].p_base.copy()
        for fp in self.parameters:
            p[self.names.index(fp.path)] = self.per_record_initial[(r, fp.path)]
        return p

    def may_stick(self) -> bool:
        """Whether a column has dry friction (or its dry friction is estimated), so that it may stick."""
        free = {fp.path for fp in self.parameters}
        for col in self.column_names:
            path = f"columns.{col}.friction.dry_force"
            i = self.names.index(path)
            if path in free or any(rd.p_base[i] > 0 for rd in self.records):
                return True
        return False

    def positive_state(self, s: int) -> bool:
        """Masses and temperatures: kept positive."""
        return self.state_names[s].endswith((".m", ".T"))

    # ---- channels --------------------------------------------------------------------------------
    def _prepare_channels(self) -> None:
        if not self.channel_fit:
            raise CalibrationError("no channels to fit")
        present = set()
        self.resolved: dict[str, ResolvedChannel] = {}
        for rf in self.records_in:
            rec = rf.record
            for name in self.channel_fit:
                if name not in rec.values:
                    continue
                present.add(name)
                try:
                    rc = resolve_channel(self.engine, name, rec.meta.channels[name], where=f"{rec.name}: ")
                except RecordError as exc:
                    raise CalibrationError(str(exc)) from None
                if name in self.resolved and (self.resolved[name].output, self.resolved[name].gauge) != \
                        (rc.output, rc.gauge):
                    raise CalibrationError(f"channel {name!r} measures {rc.output} in record {rec.name!r} but "
                                           f"{self.resolved[name].output} in another record: rename one")
                self.resolved[name] = rc
        missing = [n for n in self.channel_fit if n not in present]
        if missing:
            raise CalibrationError(f"channel{'s' if len(missing) > 1 else ''} {missing} to fit appear in no record "
                                   f"(record channels: {sorted({c for rf in self.records_in for c in rf.record.channels})})")
        self.channel_list = list(self.channel_fit)
        self.float_channels: list[str] = []
        for name in self.channel_list:
            cf = self.channel_fit[name]
            if cf.float_sink not in ("none", None, 0, 0.0):
                if not self.resolved[name].is_level:
                    raise CalibrationError(f"channel {name!r}: float_sink applies to level channels (a lidar on a float), "
                                           f"not to {self.resolved[name].output}")
                self.float_channels.append(name)
            if cf.offset not in ("none", "estimate", None) and not isinstance(cf.offset, (int, float)):
                raise CalibrationError(f"channel {name!r}: offset must be 'estimate', 'none' or a number")

    # ---- records ---------------------------------------------------------------------------------
    def _prepare_records(self) -> list[RecordData]:
        names = [rf.record.name for rf in self.records_in]
        if len(set(names)) != len(names):
            raise CalibrationError(f"record names must be unique (got {names})")
        return [self._record_data(rf) for rf in self.records_in]

    def _record_data(self, rf: RecordFit) -> RecordData:
        rec = rf.record
        items = list(self.sets.items()) + rec.overrides() + list(rf.set.items())
        if rec.engine_path is not None and rec.engine_path.resolve() != self.engine_path.resolve():
            self.setup_warnings.append(
                f"record {rec.name!r} names the engine {rec.engine_path.name!r} in its metadata, but the fit uses "
                f"{self.engine_path.name!r} (the record's overrides are applied to the latter)")
        try:
            cfg = load_model(self.engine_path, dict(items) if items else None)
        except ModelError as exc:
            raise CalibrationError(f"record {rec.name!r}: {exc}") from None
        table = parameter_table(cfg)
        if [i.path for i in table] != self.names:
            raise CalibrationError(f"record {rec.name!r}: its overrides change the structure of the engine "
                                   "(different parameter list); give it its own study")
        p_base = np.array([i.value for i in table])
        valve_open = np.array([1.0 if v.initially_open else 0.0 for v in self.engine.controlled_valves])
        t = rec.t
        if len(t) < 3:
            raise CalibrationError(f"record {rec.name!r}: fewer than 3 samples after preprocessing")
        dt_nom = float(np.median(np.diff(t)))
        # the model starts at t = 0 of the record clock from the engine's initial state (initial: model or
        # some states free); with initial: free at the first sample
        t_start = float(t[0]) if rf.initial == "free" else 0.0
        if t[0] < t_start - 1e-12:
            raise CalibrationError(
                f"record {rec.name!r} has samples before t = 0 (first at {t[0]:.6g} s), where the model starts from "
                "the engine's initial state: trim them (preprocess: [{trim: {start: 0}}]) or use initial: free")
        grid = _grid(t, t_start, dt_nom)
        idx_of_sample = np.searchsorted(grid, t)
        steps = np.diff(grid)
        m = max(1, round(self.options.interval / dt_nom))
        n_nodes = math.ceil(len(steps) / m)
        padded = np.zeros(n_nodes * m)
        padded[: len(steps)] = steps
        chans = []
        for name in self.channel_list:
            if name not in rec.values:
                continue
            y = rec.values[name]
            use = rec.mask[name] & np.isfinite(y)
            if use.sum() == 0:
                continue
            chans.append((self.channel_list.index(name), self.resolved[name], idx_of_sample[use], y[use],
                          rec.noise[name]))
        if not chans:
            raise CalibrationError(f"record {rec.name!r} has none of the fitted channels {self.channel_list}")
        return RecordData(rf, rec.name, p_base, valve_open, grid, padded.reshape(n_nodes, m).T, n_nodes, chans,
                          self._free_states(rf), idx_of_sample)

    def _free_states(self, rf: RecordFit) -> list[int]:
        if rf.initial == "model":
            return []
        if rf.initial == "free":
            return list(range(self.nx))
        out = []
        for s in rf.initial:
            if s not in self.state_names:
                raise CalibrationError(f"record {rf.record.name!r}: unknown state {s!r} in 'initial' "
                                       f"(states: {self.state_names})")
            out.append(self.state_names.index(s))
        return out


def _grid(t: np.ndarray, t_start: float, dt_nom: float) -> np.ndarray:
    """Sample times + fillers across gaps wider than 1.5 dt (and from ``t_start`` to the first sample)."""
    tt = np.concatenate([[t_start], t]) if t[0] > t_start + 1e-12 else t
    pts = [tt[:1]]
    for a, b in itertools.pairwise(tt):
        if b - a > 1.5 * dt_nom:
            k = math.ceil((b - a) / dt_nom)
            pts.append(np.linspace(a, b, k + 1)[1:])
        else:
            pts.append(np.array([b]))
    return np.concatenate(pts)
