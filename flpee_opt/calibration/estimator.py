"""Least-squares estimation of model parameters from one or several records (CasADi + IPOPT).

The fit runs in two layers (details and measured figures in docs/calibration.md):

1. **A smooth NLP by multiple shooting** (CasADi, IPOPT) on the Engine with the dry-friction direction
   replaced by a smoothed sign of the velocity (``Engine.smooth_modes``, width w), controlled valves held
   in their ``initially_open`` state (the calibration rigs have none).  The samples of a record (plus
   filler points across gaps) form the integration grid, so jittered time stamps are hit exactly; every
   ``interval`` (0.1 s) a shooting node holds the scaled state as an unknown; between grid points
   classical RK4 with substeps chosen from the model's stiffness (|lambda| h <= 2.5) advances the state
   (``ros3p``/``ros2`` linearly-implicit Rosenbrock methods are available for stiff models without dry
   friction: at a friction reversal they see the stiff Jacobian of the smoothed sign and over-damp).
   Unknowns: shared parameters (any numeric parameter of the engine, by dotted path), per-record
   parameters (e.g. ``columns.main.initial.displacement``), free initial states, per-record sensor offsets,
   per-channel float-sink gains (:mod:`.measurement`) and the node states.  Objective ``0.5 sum r^2``, with
   ``r = sqrt(weight) (y - y_model) / sigma`` (weights from the sensor noise); the residuals are lifted as
   variables so that IPOPT gets the exact Gauss-Newton Hessian ``diag(0, I)`` and one Jacobian per iteration.
   Stages: a continuation at w = 1e-3 m/s (columns frozen, via the Engine's ``stuck`` modes, where the data
   show them at rest), then the final width (1e-4 m/s) with the columns frozen where the event-driven
   simulation at the current estimate is stuck; the better of the two estimates (exact-model objective) is
   kept.  Initial nodes: the event-driven simulation at the initial guesses, the directly measured states
   (level, velocity) from the smoothed data, the others moved towards the measured outputs.
2. **Gauss-Newton on the exact model**: the residuals of the event-driven simulator (exact stick-slip,
   exact events) with finite-difference sensitivities, projected on the bounds, with a backtracking line
   search, until the steps are below 1 % of the standard errors.  This removes the smoothing's bias (a stuck
   column creeps at ``v ~ w f / sqrt(F^2 - f^2)``; slow turning points are rounded), which is not negligible
   against the standard errors of a long, precise record.

*Statistics* (of the exact model at the estimate): covariance ``s^2 (S^T S)^-1`` with the residual variance
``s^2 = sum r^2 / (n - n_q)`` (Gauss-Newton covariance scaled by the residual variance), correlation matrix,
residual RMS per channel, Ljung-Box whiteness test, the smoothed model's error against the exact one, and
warnings for unidentifiable setups (near-singular normalised information matrix, |correlation| > 0.95,
relative standard error > 50 %, estimate on a bound) and for non-white residuals (IPOPT converging is not the
same as a good fit).
"""

from __future__ import annotations

import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..config import ModelError, load_model, parameter_table
from ..model import Engine, build_engine
from .measurement import output_and_acceleration, smooth_relu
from .records import Record, RecordError, resolve_channel


class CalibrationError(RuntimeError):
    """The estimation problem is ill-posed or the solver failed; the message says why and what to try."""


class CalibrationSolverError(CalibrationError):
    """The problem was well posed but the solver failed (IPOPT's status, or the simulation at the estimate):
    ``flpee calibrate`` exits 1 for it, 2 for the other calibration errors (bad input)."""


# --------------------------------------------------------------------------------------------------
# problem description
# --------------------------------------------------------------------------------------------------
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
    method: str = "multiple_shooting"
    interval: float = 0.1  # s between shooting nodes
    integrator: str = "rk4"  # rk4 (default, also 'auto') | ros3p | ros2: see the module docstring
    substeps: int | None = None  # per sample interval; None: automatic
    velocity_width: float = 1e-4  # m/s, final smoothing width of the dry-friction sign
    continuation: list[float] | bool = True  # widths before the final one; True: [1e-3]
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


# --------------------------------------------------------------------------------------------------
# result
# --------------------------------------------------------------------------------------------------
@dataclass
class RecordFitResult:
    name: str
    t: np.ndarray
    data: dict[str, np.ndarray]  # SI, NaN where masked
    model: dict[str, np.ndarray]  # measurement model (with offset and float) at every sample
    residual: dict[str, np.ndarray]  # data - model (SI), NaN where masked
    bare: dict[str, np.ndarray]  # the model output alone (no offset, no float artefact)
    noise: dict[str, float]
    units: dict[str, str]
    x0: np.ndarray  # estimated scaled initial state
    p: np.ndarray  # parameter vector of the record at the estimates


@dataclass
class CalibrationResult:
    parameters: dict[str, dict[str, Any]]
    per_record: dict[str, dict[str, dict[str, Any]]]
    nuisance: dict[str, dict[str, Any]]
    correlation: dict[str, Any]
    residual_rms: dict[str, float]
    residuals: dict[str, dict[str, dict[str, Any]]]
    identifiable: bool
    warnings: list[str]
    solver: dict[str, Any]
    model_error: dict[str, dict[str, dict[str, float]]]
    information: dict[str, Any]
    fits: list[RecordFitResult]
    engine: Engine

    def estimate(self, path: str) -> float:
        return self.parameters[path]["estimate"]

    def std_error(self, path: str) -> float:
        return self.parameters[path]["std_error"]

    def to_dict(self) -> dict[str, Any]:
        return {"parameters": self.parameters, "per_record": self.per_record, "nuisance": self.nuisance,
                "correlation": self.correlation, "residual_rms": self.residual_rms, "residuals": self.residuals,
                "identifiable": self.identifiable, "warnings": self.warnings, "solver": self.solver,
                "model_error": self.model_error, "information": self.information}


# --------------------------------------------------------------------------------------------------
# integrators
# --------------------------------------------------------------------------------------------------
_ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
# ROS3P (Lang & Verwer, BIT 41, 2001): 3 stages, order 3, A-stable, R(inf) = -0.73; form
#   (I/(h g) - J) k_i = f(x + sum_j a_ij k_j) + sum_j c_ij k_j / h,   x+ = x + sum_i m_i k_i
_ROS3P_G = 0.5 + math.sqrt(3.0) / 6.0
_ROS3P_A = ((), (1.267949192431123,), (1.267949192431123, 0.0))
_ROS3P_C = ((), (-1.607695154586736,), (-3.464101615137755, -1.732050807568877))
_ROS3P_M = (2.0, 0.5773502691896258, 0.4226497308103742)


def _step_expr(f: ca.Function, jac: ca.Function | None, x, h, nsub: int, method: str, args: tuple):
    """Advance ``x`` by ``h`` with ``nsub`` substeps of RK4 or ROS2 (symbolic)."""
    hs = h / nsub
    for _ in range(nsub):
        if method == "rk4":
            k1 = f(x, *args)
            k2 = f(x + 0.5 * hs * k1, *args)
            k3 = f(x + 0.5 * hs * k2, *args)
            k4 = f(x + hs * k3, *args)
            x = x + hs / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        elif method == "ros3p":
            minv = ca.inv(ca.SX.eye(x.numel()) / (hs * _ROS3P_G) - jac(x, *args))
            ks = []
            for i in range(3):
                xi = x
                rhs = 0
                for j in range(i):
                    xi = xi + _ROS3P_A[i][j] * ks[j]
                    rhs = rhs + _ROS3P_C[i][j] * ks[j] / hs
                ks.append(ca.mtimes(minv, f(xi, *args) + rhs))
            x = x + sum(_ROS3P_M[i] * ks[i] for i in range(3))
        else:  # ros2: (I - g h J) k1 = f(x); (I - g h J) k2 = f(x + h k1) - 2 k1; x+ = x + h (1.5 k1 + 0.5 k2)
            a = ca.SX.eye(x.numel()) - _ROS2_GAMMA * hs * jac(x, *args)
            k1 = ca.solve(a, f(x, *args))
            k2 = ca.solve(a, f(x + hs * k1, *args) - 2 * k1)
            x = x + hs * (1.5 * k1 + 0.5 * k2)
    return x


# --------------------------------------------------------------------------------------------------
# the estimator
# --------------------------------------------------------------------------------------------------
@dataclass
class _RecordData:
    fit: RecordFit
    name: str
    p_base: np.ndarray
    valve_open: np.ndarray
    grid: np.ndarray
    dts: np.ndarray  # (M, N)
    n_nodes: int
    channels: list[tuple[int, Any, np.ndarray, np.ndarray, float]]  # (global channel idx, resolved, grid idx, y, sigma)
    free_states: list[int]
    sample_grid_index: np.ndarray


class Estimator:
    """Builds the NLP once for a set of records; :meth:`solve` runs it.  Usually called via :func:`fit`."""

    def __init__(self, engine_path: str | Path, records: list[RecordFit], channels: list[ChannelFit],
                 parameters: list[FreeParameter], options: EstimatorOptions | None = None,
                 sets: dict[str, Any] | None = None) -> None:
        self.options = opts = options or EstimatorOptions()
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
        self.state_names = [s.name for s in engine.states]
        self.records_in = records
        self.setup_warnings: list[str] = []
        if engine.controlled_valves:
            self.setup_warnings.append(
                f"the engine has controlled valves ({', '.join(v.name for v in engine.controlled_valves)}): the smooth "
                "NLP holds them in their initial state, only the exact-model refinement switches them; calibrate on "
                "rig configurations without valve events where possible")
        self.channels_in = channels
        self.parameters = parameters
        self._check_parameters()
        self._prepare_channels()
        self._prepare_records()
        self._record_initials()
        self._build()

    # ---- checks and data -------------------------------------------------------------------------
    def _check_parameters(self) -> None:
        infos = {info.path: info for info in self.engine.parameters}
        seen = set()
        for fp in self.parameters:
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
            fp.lower = max(fp.lower, info.lower)
            fp.upper = min(fp.upper, info.upper)
            if fp.initial is None:
                if not fp.per_record:
                    raise CalibrationError(f"parameter {fp.path!r}: an initial guess is required (only per-record "
                                           "parameters may take each record's own value)")
                continue
            if not fp.lower <= fp.initial <= fp.upper:
                raise CalibrationError(f"parameter {fp.path!r}: initial guess {fp.initial:.6g} {info.unit} lies outside "
                                       f"its bounds [{fp.lower:.6g}, {fp.upper:.6g}]")

    def _record_initials(self) -> None:
        """Initial guesses and scales of per-record parameters that take each record's own value."""
        self.per_record_initial: dict[tuple[int, str], float] = {}
        for fp in self.parameters:
            i = self.names.index(fp.path)
            for r, rd in enumerate(self.rdata):
                value = rd.p_base[i] if fp.initial is None else fp.initial
                if not fp.lower <= value <= fp.upper:
                    raise CalibrationError(f"parameter {fp.path!r}: the initial value {value:.6g} of record {rd.name!r} "
                                           f"lies outside the bounds [{fp.lower:.6g}, {fp.upper:.6g}]")
                self.per_record_initial[(r, fp.path)] = float(value)
            if fp.scale is None:
                ref = max(abs(self.per_record_initial[(r, fp.path)]) for r in range(len(self.rdata)))
                span = fp.upper - fp.lower
                fp.scale = ref if ref > 0 else (span if math.isfinite(span) and span > 0 else 1.0)

    def _prepare_channels(self) -> None:
        self.channel_fit = {c.name: c for c in self.channels_in}
        if not self.channel_fit:
            raise CalibrationError("no channels to fit")
        present = set()
        self.resolved: dict[str, Any] = {}
        for rf in self.records_in:
            rec = rf.record
            for name in self.channel_fit:
                if name in rec.values:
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
        self.float_channels = []
        for name in self.channel_list:
            cf = self.channel_fit[name]
            if cf.float_sink not in ("none", None, 0, 0.0):
                if not self.resolved[name].is_level:
                    raise CalibrationError(f"channel {name!r}: float_sink applies to level channels (a lidar on a float), "
                                           f"not to {self.resolved[name].output}")
                self.float_channels.append(name)
            if cf.offset not in ("none", "estimate", None) and not isinstance(cf.offset, (int, float)):
                raise CalibrationError(f"channel {name!r}: offset must be 'estimate', 'none' or a number")

    def _prepare_records(self) -> None:
        opts = self.options
        self.rdata: list[_RecordData] = []
        names = [rf.record.name for rf in self.records_in]
        if len(set(names)) != len(names):
            raise CalibrationError(f"record names must be unique (got {names})")
        for rf in self.records_in:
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
            # grid = sample times + fillers across gaps wider than 1.5 dt (and from t = 0 to the first sample)
            tt = np.concatenate([[t_start], t]) if t[0] > t_start + 1e-12 else t
            pts = [tt[:1]]
            for a, b in itertools.pairwise(tt):
                if b - a > 1.5 * dt_nom:
                    k = math.ceil((b - a) / dt_nom)
                    pts.append(np.linspace(a, b, k + 1)[1:])
                else:
                    pts.append(np.array([b]))
            grid = np.concatenate(pts)
            idx_of_sample = np.searchsorted(grid, t)
            steps = np.diff(grid)
            m = max(1, round(opts.interval / dt_nom))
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
            if rf.initial == "model":
                free_states: list[int] = []
            elif rf.initial == "free":
                free_states = list(range(self.nx))
            else:
                free_states = []
                for s in rf.initial:
                    if s not in self.state_names:
                        raise CalibrationError(f"record {rec.name!r}: unknown state {s!r} in 'initial' "
                                               f"(states: {self.state_names})")
                    free_states.append(self.state_names.index(s))
            self.rdata.append(_RecordData(rf, rec.name, p_base, valve_open, grid, padded.reshape(n_nodes, m).T,
                                          n_nodes, chans, free_states, idx_of_sample))
        self.M = self.rdata[0].dts.shape[0]
        for rd in self.rdata:
            if rd.dts.shape[0] != self.M:
                raise CalibrationError(f"records sample at different rates ({rd.name!r}: {rd.dts.shape[0]} samples per "
                                       f"interval, {self.rdata[0].name!r}: {self.M}); resample them to one rate")

    # ---- symbolic problem --------------------------------------------------------------------------
    def _build(self) -> None:
        eng, opts = self.engine, self.options
        nx, npar = self.nx, len(self.names)
        nv = len(eng.controlled_valves)
        x = ca.SX.sym("x", nx)
        p = ca.SX.sym("p", npar)
        w = ca.SX.sym("w")
        vo = ca.SX.sym("vo", nv)
        nc = self.nc
        st = ca.SX.sym("st", nc)
        i_w, i_s = eng.param_index("smoothing.velocity_width"), eng.param_index("smoothing.sharpness")
        p_eff = ca.vertcat(*[w * p[i_s] if i == i_w else p[i] for i in range(npar)])
        u_smooth = eng.smooth_modes(x, p_eff, vo)
        stuck_idx = [eng.modes.index(f"{c.name}.stuck") for c in eng.config.columns]
        u = ca.vertcat(*[st[stuck_idx.index(i)] if i in stuck_idx else u_smooth[i] for i in range(len(eng.modes))])
        xdot = eng.rhs(x, u, p_eff)
        self.f = ca.Function("f", [x, p, w, vo, st], [xdot])
        jac = ca.Function("J", [x, p, w, vo, st], [ca.jacobian(xdot, x)])
        rows, self.row_h, self.row_a = [], {}, {}
        for name in self.channel_list:
            h, a = output_and_acceleration(eng, self.resolved[name].index, x, u, p_eff)
            self.row_h[name] = len(rows)
            rows.append(h)
            if name in self.float_channels:
                self.row_a[name] = len(rows)
                rows.append(a)
        self.ny = len(rows)
        self.yfun = ca.Function("y", [x, p, w, vo, st], [ca.vertcat(*rows)])
        # the same rows for the exact model: modes as given (the event-driven simulation's)
        u_any = ca.SX.sym("u", len(eng.modes))
        exact_rows = []
        for name in self.channel_list:
            h, a = output_and_acceleration(eng, self.resolved[name].index, x, u_any, p)
            exact_rows.append(h)
            if name in self.float_channels:
                exact_rows.append(a)
        self.exact_out = ca.Function("y_exact", [x, u_any, p], [ca.vertcat(*exact_rows)])
        self._exact_maps: dict[int, ca.Function] = {}  # exact_out mapped over n samples, by n
        self._jac = jac
        self._sym = (x, p, w, vo, st)
        self._guess_sims = self._guess_simulations()
        self.integrator = "rk4" if opts.integrator == "auto" else opts.integrator
        self.substeps = opts.substeps or self._auto_substeps(jac, opts.velocity_width)

        # ---- decision vector layout ----
        shared = [fp for fp in self.parameters if not fp.per_record]
        per_rec = [fp for fp in self.parameters if fp.per_record]
        layout: list[tuple[str, Any]] = []  # (kind, info) per entry of q
        q_names: list[str] = []
        q_scale: list[float] = []
        q_lb, q_ub, q_init = [], [], []
        for fp in shared:
            layout.append(("shared", fp))
            q_names.append(fp.path)
            q_scale.append(fp.scale)
            q_lb.append(fp.lower / fp.scale)
            q_ub.append(fp.upper / fp.scale)
            q_init.append(fp.initial / fp.scale)
        for r, rd in enumerate(self.rdata):
            for fp in per_rec:
                layout.append(("per_record", (r, fp)))
                q_names.append(f"{fp.path}@{rd.name}")
                q_scale.append(fp.scale)
                q_lb.append(fp.lower / fp.scale)
                q_ub.append(fp.upper / fp.scale)
                q_init.append(self.per_record_initial[(r, fp.path)] / fp.scale)
        for r, rd in enumerate(self.rdata):
            for ci, rc, *_ in rd.channels:
                name = self.channel_list[ci]
                if self.channel_fit[name].offset == "estimate":
                    layout.append(("offset", (r, name)))
                    q_names.append(f"offset.{rd.name}.{name}")
                    q_scale.append(rd.fit.record.noise[name] * 10.0)
                    q_lb.append(-math.inf)
                    q_ub.append(math.inf)
                    q_init.append(0.0)
        for name in self.float_channels:
            if self.channel_fit[name].float_sink == "estimate":
                layout.append(("float", name))
                q_names.append(f"float_sink.{name}")
                q_scale.append(1e-3)
                q_lb.append(-math.inf)
                q_ub.append(math.inf)
                q_init.append(0.0)
        for r, rd in enumerate(self.rdata):
            for s in rd.free_states:
                layout.append(("x0", (r, s)))
                q_names.append(f"initial.{rd.name}.{self.state_names[s]}")
                q_scale.append(1.0)
                q_lb.append(0.0 if self._positive_state(s) else -math.inf)
                q_ub.append(math.inf)
                q_init.append(math.nan)  # set at initialisation
        self.layout, self.q_names = layout, q_names
        self._dynamic_q = np.array([k for k, (kind, _) in enumerate(layout) if kind in ("shared", "per_record", "x0")],
                                   dtype=int)
        self.q_scale = np.array(q_scale)
        nq = len(layout)
        n_nodes_total = sum(rd.n_nodes * nx for rd in self.rdata)
        self.nq, self.nz = nq, n_nodes_total
        W = ca.MX.sym("W", nq + n_nodes_total)
        self.sched_slices = []
        pos = 1
        for rd in self.rdata:
            n = nc * rd.n_nodes * self.M
            self.sched_slices.append((pos, pos + n))
            pos += n
        P = ca.MX.sym("P", pos)  # [smoothing width; stuck schedule of every record (nc x steps)]
        self.nP = pos
        q = W[:nq]
        shared_k = {fp.path: k for k, (kind, fp) in enumerate(layout) if kind == "shared"}
        per_k = {(info[0], info[1].path): k for k, (kind, info) in enumerate(layout) if kind == "per_record"}
        off_k = {info: k for k, (kind, info) in enumerate(layout) if kind == "offset"}
        float_k = {info: k for k, (kind, info) in enumerate(layout) if kind == "float"}
        x0_k = {info: k for k, (kind, info) in enumerate(layout) if kind == "x0"}
        self._ctx = {"nx": nx, "nc": nc, "q": q, "W": W, "P": P, "nq": nq, "shared_k": shared_k, "per_k": per_k,
                     "off_k": off_k, "float_k": float_k, "x0_k": x0_k}
        self._nlps: dict[int, dict[str, Any]] = {}
        self._activate(self.substeps)
        nW = W.numel()
        # bounds
        lb = np.full(nW, -np.inf)
        ub = np.full(nW, np.inf)
        lb[:nq], ub[:nq] = q_lb, q_ub
        for r, rd in enumerate(self.rdata):
            s0, s1 = self.node_slices[r]
            for s in range(nx):
                if self._positive_state(s):
                    lb[s0 + s: s1: nx] = 1e-3
        self.lbw, self.ubw = lb, ub
        self.q_init = np.array(q_init)

    _ACTIVE = ("phi", "rfun", "pfun", "x0fun", "yall_fns", "solver", "solver_loose", "n_gaps", "n_res",
               "p_expr",
               "x0_expr", "node_slices", "res_slices")

    def _activate(self, nsub: int) -> None:
        """Make the NLP with ``nsub`` integrator substeps per sample the active one (built on first use)."""
        if nsub not in self._nlps:
            self._assemble(nsub)
            self._nlps[nsub] = {k: getattr(self, k) for k in self._ACTIVE}
        for k, v in self._nlps[nsub].items():
            setattr(self, k, v)
        self._active_substeps = nsub

    def _assemble(self, nsub: int) -> None:
        opts, eng = self.options, self.engine
        c = self._ctx
        nx, nc, q, W, P, nq = c["nx"], c["nc"], c["q"], c["W"], c["P"], c["nq"]
        shared_k, per_k, off_k, float_k, x0_k = c["shared_k"], c["per_k"], c["off_k"], c["float_k"], c["x0_k"]
        x, p, w, vo, _ = self._sym
        dts = ca.SX.sym("dts", self.M)
        sts = ca.SX.sym("sts", nc, self.M)
        xk = x
        ys = []
        for m in range(self.M):
            ys.append(self.yfun(xk, p, w, vo, sts[:, m]))
            xk = _step_expr(self.f, self._jac, xk, dts[m], nsub, self.integrator, (p, w, vo, sts[:, m]))
        self.phi = ca.Function("phi", [x, p, dts, w, vo, sts], [xk, ca.horzcat(*ys)])
        residuals, gaps, yall_fns = [], [], []
        self.node_slices, self.res_slices = [], []
        self.p_expr: list[ca.MX] = []
        self.x0_expr: list[ca.MX] = []
        offset_pos = nq
        res_count = 0
        for r, rd in enumerate(self.rdata):
            # parameter vector of the record
            entries = []
            for i, name in enumerate(self.names):
                if name in shared_k:
                    k = shared_k[name]
                    entries.append(q[k] * self.q_scale[k])
                elif (r, name) in per_k:
                    k = per_k[(r, name)]
                    entries.append(q[k] * self.q_scale[k])
                else:
                    entries.append(ca.MX(float(rd.p_base[i])))
            p_r = ca.vertcat(*entries)
            self.p_expr.append(p_r)
            x0_model = eng.initial_state(p_r)
            x0 = ca.vertcat(*[q[x0_k[(r, s)]] if (r, s) in x0_k else x0_model[s] for s in range(nx)])
            self.x0_expr.append(x0)
            N = rd.n_nodes
            nodes = ca.reshape(W[offset_pos: offset_pos + nx * N], nx, N)
            self.node_slices.append((offset_pos, offset_pos + nx * N))
            offset_pos += nx * N
            starts = ca.horzcat(x0, nodes[:, : N - 1]) if N > 1 else x0
            xe, yk, y_last = self._shoot(r, starts, nodes, p_r, P)
            gaps.append(ca.vec(xe - nodes))
            y_grid = ca.horzcat(ca.reshape(yk, self.ny, N * self.M), y_last)  # (ny, grid points)
            yall_fns.append(ca.Function(f"yall{r}", [W, P], [y_grid]))
            yall = ca.vec(y_grid)
            p_amb = p_r[eng.param_index("ambient.pressure")]
            start = res_count
            for ci, rc, gidx, y, sigma in rd.channels:
                name = self.channel_list[ci]
                cf = self.channel_fit[name]
                gidx = np.where(gidx >= N * self.M, N * self.M, gidx)
                model = yall[list(gidx * self.ny + self.row_h[name])]
                if rc.gauge:
                    model = model - p_amb
                if cf.offset == "estimate":
                    k = off_k[(r, name)]
                    model = model + q[k] * self.q_scale[k]
                elif isinstance(cf.offset, (int, float)):
                    model = model + float(cf.offset)
                if name in self.float_channels:
                    acc = yall[list(gidx * self.ny + self.row_a[name])]
                    gain = q[float_k[name]] * 1e-3 if cf.float_sink == "estimate" else float(cf.float_sink)
                    model = model - gain * smooth_relu(acc)
                wt = math.sqrt(cf.weight) / sigma
                residuals.append(wt * (ca.DM(y) - model))
                res_count += len(y)
            self.res_slices.append((start, res_count))
        Rexpr = ca.vertcat(*residuals)
        Gexpr = ca.vertcat(*gaps)
        self.n_res = res_count
        self.W, self.P = W, P
        self.rfun = ca.Function("r", [W, P], [Rexpr])
        self.pfun = ca.Function("p_rec", [W], [ca.horzcat(*self.p_expr)])
        self.x0fun = ca.Function("x0_rec", [W], [ca.horzcat(*self.x0_expr)])
        self.yall_fns = yall_fns

        # lifted NLP
        Rv = ca.MX.sym("Rv", self.n_res)
        V = ca.vertcat(W, Rv)
        G = ca.vertcat(Gexpr, Rv - Rexpr)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", G.numel())
        nW = W.numel()
        hess = ca.diagcat(ca.MX(nW, nW), lam_f * ca.MX.eye(self.n_res))
        hess_fn = ca.Function("nlp_hess_l", [V, P, lam_f, lam_g], [ca.triu(hess)],
                              ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        ipopt = {"print_level": 5 if opts.verbose else 0, "sb": "yes", "max_iter": opts.max_iter, "tol": opts.tol,
                 "acceptable_tol": 1e-4, "acceptable_iter": 5, "mu_strategy": "adaptive"}
        nlp = {"x": V, "p": P, "f": 0.5 * ca.sumsqr(Rv), "g": G}
        self.solver = ca.nlpsol("calibration", "ipopt", nlp,
                                {"hess_lag": hess_fn, "ipopt": ipopt, "print_time": bool(opts.verbose)})
        loose = dict(ipopt, tol=1e-3, acceptable_tol=1e-2, acceptable_iter=3, max_iter=min(opts.max_iter, 50))
        self.solver_loose = ca.nlpsol("calibration_warmstart", "ipopt", nlp,
                                      {"hess_lag": hess_fn, "ipopt": loose, "print_time": bool(opts.verbose)})
        self.n_gaps = Gexpr.numel()

    def _shoot(self, r: int, starts, nodes, p_r, P):
        """Mapped shooting over the intervals of record ``r``: (end states, outputs at the step starts, outputs at
        the last grid point)."""
        rd = self.rdata[r]
        N, nc, nv = rd.n_nodes, self.nc, len(self.engine.controlled_valves)
        fmap = self.phi.map(N, "thread", max(1, self.options.threads)) if N > 1 else self.phi
        vo_r = ca.DM(rd.valve_open) if nv else ca.DM(0, 1)
        a, b = self.sched_slices[r]
        sched = ca.reshape(P[a:b], nc, N * self.M)
        xe, yk = fmap(starts, ca.repmat(p_r, 1, N), ca.DM(rd.dts), P[0], ca.repmat(vo_r, 1, N), sched)
        y_last = self.yfun(nodes[:, N - 1], p_r, P[0], vo_r, sched[:, N * self.M - 1])
        return xe, yk, y_last

    def _positive_state(self, s: int) -> bool:
        name = self.state_names[s]
        return name.endswith((".m", ".T"))

    def _simulator(self, p: np.ndarray):
        """The event-driven simulator of the engine (built once: its CVODES integrators are costly) set to ``p``."""
        from ..simulate import Simulator

        sim = self.__dict__.get("_event_sim")
        if sim is None:
            sim = self._event_sim = Simulator(self.engine)
        sim.p = np.asarray(p, dtype=float)
        return sim

    def _guess_simulations(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Event-driven simulation of every record at the initial guesses: (times, scaled states)."""
        from ..simulate import SimulationError

        out = []
        for rd in self.rdata:
            p = self._guess_p(rd)
            x0 = np.asarray(self.engine.initial_state(p)).ravel()
            t_rel_end = float(rd.grid[-1] - rd.grid[0])
            try:
                res = self._simulator(p).run(t_end=max(t_rel_end, 1e-3), x0=x0, output_step=min(
                    5e-3, float(np.median(np.diff(rd.grid)))))
                out.append((res.t + rd.grid[0], res.x))
            except SimulationError:
                out.append((np.array([rd.grid[0]]), x0[None, :]))
        return out

    def _stiffness(self, jac: ca.Function, width: float, points: list | None = None) -> float:
        """Largest |eigenvalue| of the smoothed model's Jacobian along the initial-guess trajectories, with the
        column velocities also set to zero (where the smoothed dry friction is stiffest)."""
        cache = self.__dict__.setdefault("_stiffness_cache", {})
        if points is None and width in cache:
            return cache[width]
        vel = [i for i, n in enumerate(self.state_names) if n.endswith(".v")]
        lam = 0.0
        if points is None:
            points = [(self._guess_p(rd), xs) for rd, (ts, xs) in zip(self.rdata, self._guess_sims)]
        for rd, (p, xs) in zip(self.rdata, points):
            pts = xs[:: max(1, len(xs) // 400)]
            still = pts.copy()
            still[:, vel] = 0.0
            for s in np.vstack([pts, still]):
                jm = np.asarray(jac(s, p, width, rd.valve_open, np.zeros(self.nc)))
                if np.all(np.isfinite(jm)):
                    lam = max(lam, float(np.max(np.abs(np.linalg.eigvals(jm)))))
        if points is None:
            cache[width] = lam
        return lam

    def _auto_substeps(self, jac: ca.Function, width: float, points: list | None = None) -> int:
        """Substeps per sample interval: RK4 needs |lambda| h <= 2.5 (stability) along the initial-guess
        trajectory; ROS2 (L-stable) takes steps of at most 1 ms for accuracy."""
        dt = max(float(np.max(rd.dts)) for rd in self.rdata)
        if self.integrator == "ros2":
            return int(min(40, max(2, math.ceil(dt / 1e-3 - 1e-9))))
        if self.integrator == "ros3p":
            return int(min(40, max(2, math.ceil(dt / 2.5e-3 - 1e-9))))
        lam = self._stiffness(jac, width, points)
        return int(min(64, max(2, math.ceil(dt * lam / 2.5))))

    def _guess_p(self, rd: _RecordData) -> np.ndarray:
        p = rd.p_base.copy()
        r = next(i for i, x in enumerate(self.rdata) if x is rd)
        for fp in self.parameters:
            p[self.names.index(fp.path)] = self.per_record_initial[(r, fp.path)]
        return p

    # ---- initialisation ---------------------------------------------------------------------------
    def initial_guess(self) -> np.ndarray:
        """Node states from the event-driven simulation at the initial guesses; states that a channel measures
        directly (a level or position, and its derivative the velocity) are taken from the smoothed data."""
        from scipy.signal import savgol_coeffs, savgol_filter

        nx = self.nx
        w0 = np.zeros(self.W.numel())
        w0[: self.nq] = self.q_init
        self._data_sched = []
        for r, rd in enumerate(self.rdata):
            sched = np.zeros((self.nc, rd.n_nodes * self.M))
            steps = rd.dts.ravel(order="F")
            mid = rd.grid[0] + np.concatenate([[0.0], np.cumsum(steps)[:-1]]) + 0.5 * steps
            p = self._guess_p(rd)
            x0 = np.asarray(self.engine.initial_state(p)).ravel()
            node_t = rd.grid[np.minimum(np.arange(1, rd.n_nodes + 1) * self.M, len(rd.grid) - 1)]
            ts, xs = self._guess_sims[r]
            nodes = np.column_stack([np.interp(node_t, ts, xs[:, j]) for j in range(nx)])  # (N, nx)
            x0_data = x0.copy()
            fixed: set[int] = set()
            linear_channels: set[int] = set()
            # data-based states from linear single-state channels
            for ci, rc, gidx, y, sigma in rd.channels:
                lin = self._linear_state(rc, p, rd.valve_open)
                if lin is None:
                    continue
                (i, alpha, beta), deriv = lin
                name = self.channel_list[ci]
                off = self.channel_fit[name].offset
                y = y - (float(off) if isinstance(off, (int, float)) else 0.0)
                if rc.gauge:
                    continue
                tk = rd.grid[gidx]
                if len(tk) < 15:
                    continue
                dt = float(np.median(np.diff(tk)))
                win = max(7, round(0.15 / dt) | 1)
                win = min(win, (len(tk) // 2) * 2 - 1)
                ys = savgol_filter(y, win, 3)
                nodes[:, i] = (np.interp(node_t, tk, ys) - beta) / alpha
                x0_data[i] = (np.interp(rd.grid[0], tk, ys) - beta) / alpha
                fixed.add(i)
                linear_channels.add(ci)
                if deriv is not None:
                    j, gamma, delta = deriv
                    yd = savgol_filter(y, win, 3, deriv=1, delta=dt)
                    nodes[:, j] = (np.interp(node_t, tk, yd) - delta) / gamma
                    x0_data[j] = (np.interp(rd.grid[0], tk, yd) - delta) / gamma
                    fixed.add(j)
                    # stuck intervals seen in the data: the measured level at rest (|dy/dt| below the noise level
                    # of the smoothed derivative) for at least 2 s
                    vname = self.state_names[j]
                    cols = [c.name for c in self.engine.config.columns]
                    if vname.endswith(".v") and vname[:-2] in cols:
                        c = cols.index(vname[:-2])
                        sd = sigma * float(np.linalg.norm(savgol_coeffs(win, 3, deriv=1, delta=dt)))
                        still = np.abs(yd) < 1.0 * sd
                        k = 0
                        while k < len(still):
                            if still[k]:
                                e = k
                                while e + 1 < len(still) and still[e + 1]:
                                    e += 1
                                if tk[e] - tk[k] >= 2.0:
                                    a, b = self._shrink(tk[k], tk[e] if e < len(still) - 1 else math.inf)
                                    sched[c, (mid >= a) & (mid <= b)] = 1.0
                                k = e + 1
                            else:
                                k += 1
            self._data_sched.append(sched)
            others = [ch for ch in rd.channels if ch[0] not in linear_channels]
            if others:
                nodes = self._invert_outputs(rd, p, nodes, node_t, others, fixed)
            s0, s1 = self.node_slices[r]
            w0[s0:s1] = nodes.ravel()
            for k, (kind, info) in enumerate(self.layout):
                if kind == "x0" and info[0] == r:
                    w0[k] = x0_data[info[1]]
        lo, hi = self.lbw, self.ubw
        return np.clip(w0, np.where(np.isfinite(lo), lo, -np.inf), np.where(np.isfinite(hi), hi, np.inf))

    def _invert_outputs(self, rd: _RecordData, p: np.ndarray, nodes: np.ndarray, node_t: np.ndarray,
                        channels: list, fixed: set[int]) -> np.ndarray:
        """Move the node states towards the measurements of the channels that are not a single state (e.g. a
        chamber pressure): a few Gauss-Newton steps on sum ((y - h(x)) / sigma)^2 + sum ((x - x_guess) / s)^2,
        with a tight prior (s = 1e-4) on states already taken from the data and a loose one (s = 0.05) on the
        others (scaled states)."""
        if not hasattr(self, "_hjac"):
            x, pp, w, vo, st = self._sym
            y = self.yfun(x, pp, w, vo, st)
            self._hjac = ca.Function("hjac", [x, pp, w, vo, st], [y, ca.jacobian(y, x)])
        rows = [self.row_h[self.channel_list[ch[0]]] for ch in channels]
        sig = np.array([ch[4] for ch in channels])
        p_amb = p[self.engine.param_index("ambient.pressure")]
        meas = []
        for ci, rc, gidx, y, sigma in channels:
            name = self.channel_list[ci]
            off = self.channel_fit[name].offset
            yy = y - (float(off) if isinstance(off, (int, float)) else 0.0) + (p_amb if rc.gauge else 0.0)
            meas.append(np.interp(node_t, rd.grid[gidx], yy))
        meas = np.array(meas).T  # (N, nch)
        prior = np.array([1e-4 if i in fixed else 5e-2 for i in range(self.nx)])
        out = nodes.copy()
        for j in range(len(out)):
            xg = out[j].copy()
            xj = xg.copy()
            for _ in range(4):
                yv, jv = self._hjac(xj, p, 1e-3, rd.valve_open, np.zeros(self.nc))
                yv = np.asarray(yv).ravel()[rows]
                jv = np.asarray(jv)[rows]
                if not (np.all(np.isfinite(yv)) and np.all(np.isfinite(jv))):
                    break
                a = (jv / sig[:, None])
                lhs = a.T @ a + np.diag(1.0 / prior ** 2)
                rhs = a.T @ ((meas[j] - yv) / sig) - (xj - xg) / prior ** 2
                step = np.linalg.solve(lhs, rhs)
                xj = xj + step
                if np.max(np.abs(step)) < 1e-10:
                    break
            if np.all(np.isfinite(xj)):
                out[j] = xj
        return out

    def _linear_state(self, rc, p: np.ndarray, vo: np.ndarray):
        """If channel output = alpha * x_i + beta and its time derivative = gamma * x_j + delta (scaled states),
        return ((i, alpha, beta), (j, gamma, delta) or None); else None."""
        x = ca.SX.sym("x", self.nx)
        w = self.options.velocity_width
        eng = self.engine
        i_w, i_s = eng.param_index("smoothing.velocity_width"), eng.param_index("smoothing.sharpness")
        pe = p.copy()
        pe[i_w] = w * pe[i_s]
        u = eng.smooth_modes(x, ca.DM(pe), ca.DM(vo) if len(vo) else ca.DM(0, 1))
        h = eng.outputs(x, u, pe)[rc.index]
        jh = ca.jacobian(h, x)
        if ca.depends_on(jh, x):
            return None
        jv = np.asarray(ca.evalf(ca.densify(jh))).ravel()
        nz = np.where(np.abs(jv) > 1e-14)[0]
        if len(nz) != 1:
            return None
        i = int(nz[0])
        beta = float(ca.evalf(ca.substitute(h, x, ca.DM.zeros(self.nx))))
        h1 = ca.mtimes(jh, eng.rhs(x, u, pe))
        j1 = ca.jacobian(h1, x)
        deriv = None
        if not ca.depends_on(j1, x):
            jv1 = np.asarray(ca.evalf(ca.densify(j1))).ravel()
            nz1 = np.where(np.abs(jv1) > 1e-14)[0]
            if len(nz1) == 1:
                delta = float(ca.evalf(ca.substitute(h1, x, ca.DM.zeros(self.nx))))
                deriv = (int(nz1[0]), float(jv1[nz1[0]]), delta)
        return (i, float(jv[i]), beta), deriv

    # ---- solve ------------------------------------------------------------------------------------
    def _pvec(self, width: float, schedules: list[np.ndarray] | None = None) -> np.ndarray:
        pv = np.zeros(self.nP)
        pv[0] = width
        for r, (a, b) in enumerate(self.sched_slices):
            if schedules is not None:
                pv[a:b] = schedules[r].ravel(order="F")
        return pv

    def _simulate(self, w: np.ndarray, r: int, output_step: float | None = None):
        """Event-driven simulation (exact stick-slip) of record ``r`` at the unknowns ``w``, from its initial state."""
        from ..simulate import SimulationError

        rd = self.rdata[r]
        p = np.asarray(self.pfun(w))[:, r]
        x0 = np.asarray(self.x0fun(w))[:, r]
        u0 = self.engine.default_modes()
        nvl = len(self.engine.controlled_valves)
        u0[:nvl] = rd.valve_open
        for c, col in enumerate(self.engine.config.columns):
            vi = self.state_names.index(f"{col.name}.v")
            u0[nvl + c] = 1.0 if x0[vi] >= 0 else -1.0
        step = output_step or min(2.5e-3, float(np.median(np.diff(rd.grid))) / 4)
        res = self._simulator(p).run(t_end=float(rd.grid[-1] - rd.grid[0]), x0=x0, u0=u0, output_step=step)
        if res.status == "stopped":
            raise SimulationError(f"record {rd.name!r}: {res.message}")
        return res

    def _schedule(self, r: int, res) -> np.ndarray:
        """Stuck flags (nc x steps) of record ``r``: a step is stuck if its midpoint lies in a stuck interval of the
        simulation ``res`` (intervals from its exact stick/unstick events)."""
        rd = self.rdata[r]
        n_steps = rd.n_nodes * self.M
        steps = rd.dts.ravel(order="F")
        starts = rd.grid[0] + np.concatenate([[0.0], np.cumsum(steps)[:-1]])
        mid = starts + 0.5 * steps
        sched = np.zeros((self.nc, n_steps))
        names = [c.name for c in self.engine.config.columns]
        for c, name in enumerate(names):
            intervals, t_on = [], None
            for ev in res.events:
                if ev.label != name:
                    continue
                if ev.kind == "stick" and t_on is None:
                    t_on = ev.time
                elif ev.kind == "unstick" and t_on is not None:
                    intervals.append((t_on, ev.time))
                    t_on = None
            if t_on is not None:
                intervals.append((t_on, math.inf))
            for a, b in intervals:
                a, b = self._shrink(a, b)
                if b > a:
                    sched[c, (mid - rd.grid[0] >= a) & (mid - rd.grid[0] < b)] = 1.0
        return sched

    STICK_MARGIN = 1.0  # s

    def _shrink(self, a: float, b: float) -> tuple[float, float]:
        """A stuck interval shrunk by a margin at both ends.  Freezing a column that should still move (or move
        again) would bias the fit, and lock the schedule iteration onto a wrong stick time; leaving it to the
        smoothed friction for a moment longer costs nothing (it creeps at ~w: micrometres)."""
        margin = min(self.STICK_MARGIN, 0.25 * (b - a)) if math.isfinite(b) else self.STICK_MARGIN
        return a + margin, (b - margin if math.isfinite(b) else b)

    def _ipopt(self, w: np.ndarray, pv: np.ndarray, label: str, stages: list, iters: list,
               loose: bool = False) -> np.ndarray:
        lbv = np.concatenate([self.lbw, np.full(self.n_res, -np.inf)])
        ubv = np.concatenate([self.ubw, np.full(self.n_res, np.inf)])
        r0 = np.asarray(self.rfun(w, pv)).ravel()
        if not np.all(np.isfinite(r0)):
            raise CalibrationError(
                "the model gives non-finite outputs at the initial guess (check the initial guesses and bounds: a "
                "chamber may empty or a level leave its cylinder)")
        t0 = time.perf_counter()
        solver = self.solver_loose if loose else self.solver
        sol = solver(x0=np.concatenate([w, r0]), p=pv, lbx=lbv, ubx=ubv, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        status = stats["return_status"]
        iters.append(int(stats["iter_count"]))
        stages.append({"stage": label, "velocity_width_m_s": float(pv[0]), "status": status,
                       "iterations": int(stats["iter_count"]), "objective": float(sol["f"]),
                       "wall_time_s": time.perf_counter() - t0})
        ok = ("Solve_Succeeded", "Solved_To_Acceptable_Level") + (("Maximum_Iterations_Exceeded",) if loose else ())
        if status not in ok or not np.all(np.isfinite(np.asarray(sol["x"]))):
            hint = {
                "Maximum_Iterations_Exceeded": "raise estimator.max_iter, improve the initial guesses, or free fewer "
                                               "parameters (an unidentifiable parameter can stall the solver)",
                "Infeasible_Problem_Detected": "the continuity constraints cannot be met: check the bounds of the "
                                               "parameters and the initial state (estimator.verbose: true shows "
                                               "the iterations)",
                "Restoration_Failed": "the solver lost feasibility: try better initial guesses, a shorter interval "
                                      "(estimator.interval) or initial: free for the records",
                "Invalid_Number_Detected": "the model produced NaN/inf during the iterations: tighten the bounds "
                                           "(e.g. keep friction and discharge coefficients positive)",
            }.get(status, "run with estimator.verbose: true to see the IPOPT log")
            raise CalibrationSolverError(f"IPOPT failed with status {status!r} after {sum(iters)} iterations (stage {label}, "
                                   f"smoothing width {pv[0]:g} m/s): {hint}")
        self._status = status
        return np.asarray(sol["x"]).ravel()[: self.W.numel()]

    def solve(self) -> CalibrationResult:
        """Continuation in the smoothing width without stuck intervals, then fits at the final width with the stuck
        intervals of the event-driven simulation at the current estimate, repeated until they no longer change."""
        from ..simulate import SimulationError

        opts = self.options
        wall0 = time.perf_counter()
        w = self.initial_guess()
        t_init = time.perf_counter() - wall0
        if opts.continuation is True:
            widths = [1e-3] if opts.velocity_width < 1e-3 else []
        elif opts.continuation is False:
            widths = []
        else:
            widths = [float(v) for v in opts.continuation]
        widths = [v for v in widths if v > opts.velocity_width]
        stages: list[dict[str, Any]] = []
        iters: list[int] = []
        use_schedule = opts.stick_schedule and self.nc > 0 and self._may_stick()
        first = self._data_sched if use_schedule else None
        for width in widths:
            self._activate(opts.substeps or self._auto_substeps(self._jac, width))
            w = self._ipopt(w, self._pvec(width, first), "continuation", stages, iters, loose=True)
        if widths and not opts.substeps:
            # substeps for the final width from the stiffness at the continuation estimate (not the initial guess)
            p_now = np.asarray(self.pfun(w))
            pts = [(p_now[:, r], w[a:b].reshape(-1, self.nx)) for r, (a, b) in enumerate(self.node_slices)]
            self.substeps = self._auto_substeps(self._jac, opts.velocity_width, pts)
        self._activate(self.substeps)
        schedules = None
        sched_info: dict[str, Any] = {"used": use_schedule}
        w_prev = w.copy() if widths else None
        try:
            if use_schedule:
                # the final width with the columns frozen where the event-driven simulation at the current estimate
                # is stuck (shrunk by STICK_MARGIN)
                sims = [self._simulate(w, r) for r in range(len(self.rdata))]
                self._sims = (w.copy(), sims)
                schedules = [self._schedule(r, sims[r]) for r in range(len(self.rdata))]
                sched_info["stuck_steps"] = int(sum(a.sum() for a in schedules))
            # after a continuation this stage only needs to bring the estimate close: the exact-model refinement
            # finishes the job, so its iterations are capped (loose) and the better of the two estimates is kept
            w = self._ipopt(w, self._pvec(opts.velocity_width, schedules), "final width", stages, iters,
                            loose=w_prev is not None)
        except (SimulationError, CalibrationError) as exc:
            if w_prev is None:
                raise
            sched_info["failed"] = str(exc)
        if w_prev is not None and not np.array_equal(w_prev, w):
            try:
                c_new = float(np.sum(self._exact_eval(w)["r"] ** 2))
                c_old = float(np.sum(self._exact_eval(w_prev)["r"] ** 2))
                if c_old < c_new:
                    sched_info["kept"] = "continuation estimate (lower exact-model objective)"
                    w = w_prev
                    self._status = stages[-2]["status"]
            except SimulationError:
                pass
        pv = self._pvec(opts.velocity_width, schedules)
        self._last_schedules = schedules
        solve_time = time.perf_counter() - wall0
        result = self._analyse(w, pv)
        result.solver.update({
            "nlp_solver": "ipopt", "status": self._status, "success": True, "iterations": sum(iters),
            "wall_time_s": solve_time, "initialisation_time_s": t_init, "stages": stages,
            "method": "multiple_shooting", "integrator": self.integrator, "substeps_per_sample": self.substeps,
            "interval_s": float(self.M * np.median(np.diff(self.rdata[0].grid))), "samples_per_interval": self.M,
            "velocity_width_m_s": opts.velocity_width, "hessian": "Gauss-Newton (lifted residuals)",
            "stick_schedule": sched_info,
            "n_residuals": self.n_res, "n_unknowns": int(self.W.numel()), "n_estimated": self.nq,
            "n_continuity_constraints": self.n_gaps,
        })
        result.solver["total_time_s"] = time.perf_counter() - wall0
        return result

    def _may_stick(self) -> bool:
        free = {fp.path for fp in self.parameters}
        for col in self.engine.config.columns:
            path = f"columns.{col.name}.friction.dry_force"
            i = self.names.index(path)
            if path in free or any(rd.p_base[i] > 0 for rd in self.rdata):
                return True
        return False

    # ---- statistics -------------------------------------------------------------------------------
    def _analyse(self, w: np.ndarray, pv: np.ndarray) -> CalibrationResult:
        from scipy.stats import chi2

        opts = self.options
        nq = self.nq
        r_smooth = np.asarray(self.rfun(w, pv)).ravel()
        # smoothed-model error at the NLP solution, then Gauss-Newton on the exact model
        model_error = self._model_error(w) if opts.check_model_error else {}
        q, exact, S, correction = self._exact_refinement(w, r_smooth)
        w = w.copy()
        w[:nq] = q
        r = exact["r"]
        n_res = len(r)
        dof = max(n_res - nq, 1)
        evals, evecs, fisher_inv = _normalised_inverse(S)
        lam_max = max(float(evals[-1]), 1e-300) if nq else 1.0
        s2 = float(r @ r) / dof
        cov_scaled = s2 * fisher_inv
        std_scaled = np.sqrt(np.maximum(np.diag(cov_scaled), 0.0))
        null = evals < 1e-12 * lam_max
        if np.any(null):
            std_scaled[np.abs(evecs[:, null]).max(axis=1) > 0.1] = math.inf
        sd = np.where(std_scaled > 0, std_scaled, 1.0)
        corr = cov_scaled / np.outer(sd, sd)
        np.fill_diagonal(corr, 1.0)
        est = q * self.q_scale
        se = std_scaled * self.q_scale
        warnings: list[str] = list(self.setup_warnings)
        identifiable = True

        def label(k: int) -> str:
            return self.q_names[k]

        # ---- identifiability ----
        cond = lam_max / max(float(evals[0]), 1e-300)
        if evals[0] < 1e-8 * lam_max:
            identifiable = False
            v = evecs[:, 0]
            top = np.argsort(-np.abs(v))[:3]
            combo = " + ".join(f"{v[k]:+.2f} {label(k)}" for k in top if abs(v[k]) > 0.05)
            warnings.append(f"NOT IDENTIFIABLE: the information matrix is near-singular (condition number {cond:.2e}); "
                            f"the data do not determine the combination {combo} (normalised directions)")
        core = [k for k, (kind, _) in enumerate(self.layout) if kind in ("shared", "per_record", "float", "offset")]
        for a_i, a in enumerate(core):
            for b in core[a_i + 1:]:
                if abs(corr[a, b]) > opts.correlation_limit:
                    identifiable = False
                    warnings.append(f"NOT IDENTIFIABLE: {label(a)} and {label(b)} are correlated (rho = {corr[a, b]:+.3f}, "
                                    f"|rho| > {opts.correlation_limit}): the data determine only a combination of them; fix "
                                    "one, or add a record that separates them")
        for k, (kind, info) in enumerate(self.layout):
            if kind in ("shared", "per_record"):
                fp = info if kind == "shared" else info[1]
                rel = se[k] / abs(est[k]) if est[k] != 0 else math.inf
                if not math.isfinite(se[k]) or rel > opts.relative_error_limit:
                    identifiable = False
                    warnings.append(f"NOT IDENTIFIABLE: {label(k)} is poorly determined (estimate {est[k]:.4g} +- "
                                    f"{se[k]:.3g}, relative standard error {rel:.0%} > "
                                    f"{opts.relative_error_limit:.0%})")
                lo, hi = fp.lower, fp.upper
                tol = 1e-6 * max(abs(est[k]), fp.scale)
                if (math.isfinite(lo) and est[k] - lo < tol) or (math.isfinite(hi) and hi - est[k] < tol):
                    warnings.append(f"{label(k)} = {est[k]:.6g} lies on its bound [{lo:.6g}, {hi:.6g}]: the standard "
                                    "error assumes an interior optimum and is not meaningful; widen the bound or fix the "
                                    "parameter")
        # ---- residuals per record and channel ----
        residual_stats: dict[str, dict[str, dict[str, Any]]] = {}
        per_channel_sq: dict[str, list[float]] = {}
        fits: list[RecordFitResult] = []
        p_rec = np.asarray(self.pfun(w))
        x0_rec = np.asarray(self.x0fun(w))
        white_fail = []
        for ri, rd in enumerate(self.rdata):
            rec = rd.fit.record
            s0, _ = self.res_slices[ri]
            pos = s0
            residual_stats[rd.name] = {}
            fit_model, fit_res, fit_data, fit_bare = {}, {}, {}, {}
            for ci, rc, gidx, y, sigma in rd.channels:
                name = self.channel_list[ci]
                cf = self.channel_fit[name]
                n = len(y)
                rn = r[pos: pos + n] / math.sqrt(cf.weight)  # normalised residual (data - model) / sigma
                pos += n
                res_si = rn * sigma
                rms = float(np.sqrt(np.mean(res_si ** 2)))
                per_channel_sq.setdefault(name, []).extend((res_si ** 2).tolist())
                m_lags = int(min(20, max(1, n // 5)))
                rc_ = rn - rn.mean()
                denom = float(rc_ @ rc_) or 1.0
                acf = np.array([float(rc_[:-k] @ rc_[k:]) / denom for k in range(1, m_lags + 1)])
                qlb = float(n * (n + 2) * np.sum(acf ** 2 / (n - np.arange(1, m_lags + 1))))
                pval = float(chi2.sf(qlb, m_lags))
                white = pval >= opts.whiteness_alpha
                residual_stats[rd.name][name] = {
                    "rms": rms, "rms_over_noise": rms / sigma, "mean": float(res_si.mean()), "noise": sigma,
                    "samples": n, "lag1_autocorrelation": float(acf[0]) if len(acf) else 0.0,
                    "ljung_box_q": qlb, "ljung_box_lags": m_lags, "ljung_box_p": pval, "white": white,
                    "unit": rc.unit_si,
                }
                if not white:
                    white_fail.append(f"{rd.name}/{name} (lag-1 autocorrelation {acf[0]:+.2f}, Ljung-Box p = {pval:.1e})")
                if rms / sigma > 1.5 or rms / sigma < 0.67:
                    warnings.append(f"record {rd.name!r}, channel {name!r}: residual RMS is {rms / sigma:.2f} x the stated "
                                    f"sensor noise ({sigma:.3g} {rc.unit_si}): the noise level in the metadata "
                                    f"{'is underestimated or the model misses something' if rms > sigma else 'is overestimated'}")
                model = exact["model"][ri][name]
                data = np.where(rec.mask[name], rec.values[name], np.nan)
                fit_model[name], fit_data[name], fit_res[name] = model, data, data - model
                fit_bare[name] = exact["bare"][ri][name]
            fits.append(RecordFitResult(rd.name, rec.t.copy(), fit_data, fit_model, fit_res, fit_bare,
                                        {k: rec.noise[k] for k in fit_model},
                                        {k: self.resolved[k].unit_si for k in fit_model}, x0_rec[:, ri].copy(),
                                        p_rec[:, ri].copy()))
        if white_fail:
            warnings.append("IPOPT converged, but the residuals are not white in " + "; ".join(white_fail) + ": the model "
                            "misses a systematic effect (or the noise is coloured), so the fit is not as good as the "
                            "solver status suggests and the standard errors are optimistic")
        residual_rms = {k: float(np.sqrt(np.mean(v))) for k, v in per_channel_sq.items()}

        # ---- tables ----
        def entry(k: int, initial: float, unit: str, lower: float, upper: float) -> dict[str, Any]:
            e, s = float(est[k]), float(se[k])
            return {"estimate": e, "std_error": s, "initial": initial, "unit": unit, "lower": lower, "upper": upper,
                    "relative_std_error": s / abs(e) if e != 0 else math.inf}

        units = {info.path: info.unit for info in self.engine.parameters}
        params, per_record, nuisance = {}, {}, {}
        for k, (kind, info) in enumerate(self.layout):
            if kind == "shared":
                params[info.path] = entry(k, info.initial, units[info.path], info.lower, info.upper)
            elif kind == "per_record":
                rr, fp = info
                per_record.setdefault(self.rdata[rr].name, {})[fp.path] = entry(
                    k, self.per_record_initial[(rr, fp.path)], units[fp.path], fp.lower, fp.upper)
            elif kind == "offset":
                rr, name = info
                nuisance[self.q_names[k]] = entry(k, 0.0, self.resolved[name].unit_si, -math.inf, math.inf)
            elif kind == "float":
                nuisance[self.q_names[k]] = entry(k, 0.0, "s^2", -math.inf, math.inf)
            else:
                rr, s = info
                sig = self.engine.states[s]
                e = entry(k, math.nan, sig.unit, -math.inf, math.inf)
                e["estimate"] *= float(self.engine.x_scale[s])
                e["std_error"] *= float(self.engine.x_scale[s])
                nuisance[self.q_names[k]] = e
        information = {"eigenvalues_normalised": evals.tolist(), "condition_number": cond,
                       "residual_variance": s2, "degrees_of_freedom": dof}
        result = CalibrationResult(
            parameters=params, per_record=per_record, nuisance=nuisance,
            correlation={"names": list(self.q_names), "matrix": corr.tolist()},
            residual_rms=residual_rms, residuals=residual_stats, identifiable=identifiable, warnings=warnings,
            solver={"objective": 0.5 * float(r @ r)}, model_error={}, information=information, fits=fits,
            engine=self.engine)
        result.model_error = model_error
        result.information["exact_refinement"] = correction
        if not correction.get("converged", True):
            result.warnings.append("the Gauss-Newton refinement on the exact stick-slip model did not converge (see "
                                   "information.exact_refinement): the estimate may sit where the column makes one swing "
                                   "more or less before sticking; check the fit plots")
        return result

    # ---- the exact model -------------------------------------------------------------------------
    def _exact_states(self, w: np.ndarray, r: int, cache: bool = True):
        """Event-driven simulation of record ``r`` at ``w`` and its states and modes at every sample instant."""
        from scipy.interpolate import CubicSpline

        rd = self.rdata[r]
        dyn = self._dynamic_q
        key = (w[dyn].tobytes(), r)
        store = self.__dict__.setdefault("_exact_cache", {})
        if cache and key in store:
            return store[key]
        cached = getattr(self, "_sims", None)
        if cached is not None and np.array_equal(cached[0][dyn], w[dyn]):
            res = cached[1][r]
        else:
            res = self._simulate(w, r)
        t_rel = rd.fit.record.t - rd.grid[0]
        keep = np.concatenate([np.diff(res.t) > 1e-12, [True]])
        xs = CubicSpline(res.t[keep], res.x[keep], axis=0)(np.clip(t_rel, res.t[0], res.t[-1]))
        left = np.clip(np.searchsorted(res.t, t_rel, side="right") - 1, 0, len(res.t) - 1)
        out = (res, xs, res.u[left])
        if cache:
            if len(store) > 4 * len(self.rdata) + 8:
                store.pop(next(iter(store)))
            store[key] = out
        return out

    def _exact_outputs(self, xs: np.ndarray, us: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``exact_out`` at every sample (rows: outputs); the mapped Function is built once per sample count."""
        n = len(xs)
        if n not in self._exact_maps:
            self._exact_maps[n] = self.exact_out.map(n)
        return np.asarray(self._exact_maps[n](xs.T, us.T, p))

    def _exact_eval(self, w: np.ndarray, records: list[int] | None = None,
                    base: dict[str, Any] | None = None) -> dict[str, Any]:
        """Residuals (same order as the NLP's) and measurement-model predictions of the exact (event-driven) model
        at the unknowns ``w``; the float artefact uses the exact max(0, a)."""
        q = w[: self.nq]
        est = q * self.q_scale
        p_rec = np.asarray(self.pfun(w))
        residuals, models, bares = [], [], []
        for ri, rd in enumerate(self.rdata):
            if records is not None and ri not in records:
                a, b = self.res_slices[ri]
                residuals.append(base["r"][a:b])
                models.append(base["model"][ri])
                bares.append(base["bare"][ri])
                continue
            rec = rd.fit.record
            _, xs, us = self._exact_states(w, ri)
            p = p_rec[:, ri]
            ys = self._exact_outputs(xs, us, p)
            models.append({})
            bares.append({})
            for ci, rc, gidx, y, sigma in rd.channels:
                name = self.channel_list[ci]
                cf = self.channel_fit[name]
                bare = ys[self.row_h[name]].copy()
                if rc.gauge:
                    bare -= p[self.engine.param_index("ambient.pressure")]
                model = bare.copy()
                if cf.offset == "estimate":
                    model += est[self.q_names.index(f"offset.{rd.name}.{name}")]
                elif isinstance(cf.offset, (int, float)):
                    model += float(cf.offset)
                if name in self.float_channels:
                    gain = est[self.q_names.index(f"float_sink.{name}")] if cf.float_sink == "estimate" else \
                        float(cf.float_sink)
                    model -= gain * np.maximum(ys[self.row_a[name]], 0.0)
                used = rec.mask[name] & np.isfinite(rec.values[name])
                residuals.append(math.sqrt(cf.weight) / sigma * (rec.values[name][used] - model[used]))
                models[ri][name], bares[ri][name] = model, bare
        return {"r": np.concatenate(residuals), "model": models, "bare": bares}

    def _fd_jacobian(self, w: np.ndarray, base: dict[str, Any]) -> np.ndarray:
        """d r / d q of the exact model by forward differences (one event-driven simulation per dynamic unknown and
        record it affects; offsets and float gains need no simulation)."""
        nq = self.nq
        S = np.zeros((len(base["r"]), nq))
        for k in range(nq):
            wk = w.copy()
            h = 1e-5 * max(1.0, abs(w[k]))
            wk[k] += h
            if wk[k] > self.ubw[k]:
                h = -h
                wk[k] = w[k] + h
            S[:, k] = (self._exact_eval(wk, records=self._records_of(k), base=base)["r"] - base["r"]) / h
        return S

    @staticmethod
    def _projected_step(S: np.ndarray, r: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Gauss-Newton step with the unknowns that sit on a bound and would leave it held fixed."""
        free = np.ones(len(q), dtype=bool)
        tol = 1e-9 * np.maximum(1.0, np.abs(q))
        for _ in range(len(q) + 1):
            dq = np.zeros(len(q))
            if free.any():
                _, _, finv = _normalised_inverse(S[:, free])
                dq[free] = -finv @ (S[:, free].T @ r)
            out = free & (((q - lo <= tol) & (dq < 0)) | ((hi - q <= tol) & (dq > 0)))
            if not out.any():
                return dq
            free &= ~out
        return dq

    def _records_of(self, k: int) -> list[int] | None:
        kind, info = self.layout[k]
        if kind in ("per_record", "offset", "x0"):
            return [info[0]]
        return None

    def _exact_refinement(self, w: np.ndarray, r_smooth: np.ndarray
                          ) -> tuple[np.ndarray, dict[str, Any], np.ndarray, dict[str, Any]]:
        """Gauss-Newton on the exact (event-driven, stick-slip) model from the smoothed model's optimum, with
        finite-difference sensitivities and a backtracking line search, until the steps are below 1 % of the
        standard errors.  This removes the bias of the smoothing (a stuck column creeps, turning points are
        rounded) and gives the sensitivities of the exact model for the covariance."""
        from ..simulate import SimulationError

        nq = self.nq
        lo, hi = self.lbw[:nq], self.ubw[:nq]
        wq = w.copy()
        wq[:nq] = np.clip(wq[:nq], lo, hi)  # IPOPT may leave a bound by its tolerance
        q0 = wq[:nq].copy()
        try:
            exact = self._exact_eval(wq)
        except SimulationError as exc:
            raise CalibrationSolverError(f"the event-driven simulation at the estimate failed: {exc}") from None
        cost = float(exact["r"] @ exact["r"])
        n = len(exact["r"])
        log: list[dict[str, Any]] = []
        converged = False
        S = self._fd_jacobian(wq, exact)
        for it in range(8):
            _, _, finv = _normalised_inverse(S)
            s2 = max(cost / max(n - nq, 1), 1e-300)
            sigma_q = np.sqrt(np.maximum(np.diag(finv) * s2, 1e-300))
            dq = self._projected_step(S, exact["r"], wq[:nq], lo, hi)
            rel = float(np.max(np.abs(dq) / sigma_q)) if nq else 0.0
            if rel < 0.01:
                converged = True
                log.append({"iteration": it + 1, "max_step_over_std_error": rel, "objective": 0.5 * cost})
                break
            step, accepted = 1.0, False
            q = wq[:nq].copy()
            for _ in range(6):
                wt = wq.copy()
                wt[:nq] = np.clip(q + step * dq, lo, hi)
                try:
                    trial = self._exact_eval(wt)
                except SimulationError:
                    step *= 0.5
                    continue
                c_new = float(trial["r"] @ trial["r"])
                if c_new <= cost:
                    accepted = True
                    break
                step *= 0.5
            log.append({"iteration": it + 1, "max_step_over_std_error": rel, "step_fraction": step if accepted else 0.0,
                        "objective": 0.5 * (c_new if accepted else cost)})
            if not accepted:
                converged = rel < 0.1
                break
            wq, exact, cost = wt, trial, c_new
            S = self._fd_jacobian(wq, exact)
        q = wq[:nq]
        _, _, finv = _normalised_inverse(S)
        s2 = max(cost / max(n - nq, 1), 1e-300)
        sigma_q = np.sqrt(np.maximum(np.diag(finv) * s2, 1e-300))
        shift = {self.q_names[k]: float((q[k] - q0[k]) / sigma_q[k]) for k in range(nq)}
        return q, exact, S, {"iterations": log, "converged": converged, "shift_over_std_error": shift,
                             "objective_smoothed_model": 0.5 * float(r_smooth @ r_smooth),
                             "objective_exact_model": 0.5 * cost,
                             "sensitivities": "finite differences of the event-driven simulation"}

    def _model_error(self, w: np.ndarray) -> dict[str, dict[str, dict[str, float]]]:
        """The smoothed estimation model against the exact (event-driven) model at the NLP solution ``w``."""
        out: dict[str, dict[str, dict[str, float]]] = {}
        pv = self._pvec(self.options.velocity_width, self._last_schedules)
        p_rec = np.asarray(self.pfun(w))
        for ri, rd in enumerate(self.rdata):
            _, xs, us = self._exact_states(w, ri)
            p = p_rec[:, ri]
            ys = self._exact_outputs(xs, us, p)
            yall = np.asarray(self.yall_fns[ri](w, pv))
            g = np.minimum(rd.sample_grid_index, yall.shape[1] - 1)
            out[rd.name] = {}
            for ci, rc, gidx, y, sigma in rd.channels:
                name = self.channel_list[ci]
                used = rd.fit.record.mask[name] & np.isfinite(rd.fit.record.values[name])
                d = (yall[self.row_h[name], g] - ys[self.row_h[name]])[used]
                rms = float(np.sqrt(np.mean(d ** 2)))
                out[rd.name][name] = {"rms": rms, "max": float(np.max(np.abs(d))), "rms_over_noise": rms / sigma,
                                      "max_over_noise": float(np.max(np.abs(d))) / sigma}
        return out


def _normalised_inverse(S: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues/vectors of the normalised information matrix D^-1/2 S^T S D^-1/2 and (S^T S)^-1 computed from
    them (eigenvalues floored at 1e-14 of the largest, so that a singular matrix gives huge, not failing, errors)."""
    fisher = S.T @ S
    if fisher.size == 0:
        return np.zeros(0), np.zeros((0, 0)), np.zeros((0, 0))
    d = np.sqrt(np.maximum(np.diag(fisher), 1e-300))
    evals, evecs = np.linalg.eigh(fisher / np.outer(d, d))
    floor = 1e-14 * max(float(evals[-1]), 1e-300)
    inv = (evecs / np.maximum(evals, floor)) @ evecs.T
    return evals, evecs, inv / np.outer(d, d)


def fit(engine_path: str | Path, records: list[RecordFit], channels: list[ChannelFit],
        parameters: list[FreeParameter], options: EstimatorOptions | None = None,
        sets: dict[str, Any] | None = None) -> CalibrationResult:
    """Build and solve the calibration problem (see the module docstring)."""
    est = Estimator(engine_path, records, channels, parameters, options, sets)
    return est.solve()
