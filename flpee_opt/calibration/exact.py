"""The exact (event-driven) model of the records and the Gauss-Newton refinement on it.

:class:`ExactModel` runs the event-driven simulator (exact stick-slip, exact events; built once, CVODES) for a
record at the NLP's unknowns, and gives the residuals in the NLP's order, the stuck schedules of the simulation,
and the smoothed model's error against it.  :func:`refine` is Gauss-Newton on the exact model from the smoothed
model's optimum, with finite-difference sensitivities, projected on the bounds, with a backtracking line search,
until the steps are below 1 % of the standard errors.  This removes the smoothing's bias (a stuck column creeps
at ``v ~ w f / sqrt(F^2 - f^2)``; slow turning points are rounded) and gives the sensitivities of the exact
model for the covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .layout import DecisionLayout
from .problem import CalibrationSolverError, Problem
from .shooting import ShootingNLP, measurement_rows
from .statistics import normalised_inverse

STICK_MARGIN = 1.0  # s
# output steps of the simulations: half a sample period, at most 5 ms (was a quarter, at most 2.5 ms).  On the rigs
# the same events, and the spline's positions at the samples within 1.4e-7 m (TUS1; 6.7e-8 m at 2.5 ms) of those
# from 1.25 ms outputs, 5e-4 of the lidar noise; about 40 % faster, as the simulator's work per output step dominates
OUTPUT_STEP, OUTPUT_PER_SAMPLE = 5e-3, 2
CHUNK = 64  # output steps per CVODES call (Simulator's default: 8); crossings are still looked for at every output step
FD_STEP = 1e-5  # relative forward-difference step of the scaled unknowns
MAX_ITERATIONS = 8
STEP_TOLERANCE = 0.01  # converged when every step is below this fraction of its standard error


def shrink(a: float, b: float) -> tuple[float, float]:
    """A stuck interval shrunk by a margin at both ends.  Freezing a column that should still move (or move
    again) would bias the fit, and lock the schedule onto a wrong stick time; in the margin the smoothed
    friction holds the column, which creeps at ~w (more near the breakaway force: v = w s / sqrt(1 - s^2),
    s = |force| / dry force).  That is not negligible at the final width: on benchmarks/calibration_speed.py
    (w = 1e-4 m/s) the column creeps 0.17 mm (0.6 of the lidar noise) in the 1 s before its final rest is frozen,
    and the final-width solve cycles; a margin bounded by the creep (0.1 s) cures that (4 iterations) but on the
    TUS12a 1 N record locks onto the continuation estimate's inaccurate stick time (the refinement then ends in
    another local minimum, +17 standard errors), so the margin stays (see estimator.FINAL_STAGE_MAX_ITER)."""
    margin = min(STICK_MARGIN, 0.25 * (b - a)) if math.isfinite(b) else STICK_MARGIN
    return a + margin, (b - margin if math.isfinite(b) else b)


@dataclass
class Evaluation:
    """The exact model at some unknowns: residuals (NLP order), measurement-model predictions and bare
    outputs per record and channel (SI, at every sample)."""

    r: np.ndarray
    model: list[dict[str, np.ndarray]]
    bare: list[dict[str, np.ndarray]]

    @property
    def cost(self) -> float:
        return float(self.r @ self.r)


class ExactModel:
    """The event-driven simulation of every record of a problem at the NLP's unknowns (results cached by the
    unknowns that change them)."""

    CACHE = 8  # simulations kept per record

    def __init__(self, problem: Problem, layout: DecisionLayout, nlp: ShootingNLP) -> None:
        import casadi as ca

        self.problem, self.layout, self.nlp = problem, layout, nlp
        eng = problem.engine
        self._sim = None
        x, u, p = ca.SX.sym("x", problem.nx), ca.SX.sym("u", len(eng.modes)), ca.SX.sym("p", len(problem.names))
        rows, _, _ = measurement_rows(problem, x, u, p)  # the NLP's rows (nlp.row_h, nlp.row_a), modes as given
        self.out = ca.Function("y_exact", [x, u, p], [ca.vertcat(*rows)])
        self._maps: dict[int, Any] = {}  # ``out`` mapped over n samples, by n
        self._cache: dict[tuple[bytes, int], tuple[Any, np.ndarray, np.ndarray]] = {}

    def simulator(self, p: np.ndarray):
        """The event-driven simulator of the engine (built once: its CVODES integrators are costly) set to ``p``:
        without the bookkeeping integrals (nothing here reads them) and with ``CHUNK`` output steps per CVODES
        call, which restarts the integrator less often (2.4 to 3 times faster on the rigs, the same events)."""
        from ..simulate import Simulator

        if self._sim is None:
            self._sim = Simulator(self.problem.engine, bookkeeping=False, chunk=CHUNK)
        self._sim.p = np.asarray(p, dtype=float)
        return self._sim

    def simulate(self, w: np.ndarray, r: int, output_step: float | None = None):
        """Event-driven simulation (exact stick-slip) of record ``r`` at the unknowns ``w``, from its initial state."""
        from ..simulate import SimulationError

        pb = self.problem
        rd = pb.records[r]
        p = self.nlp.record_parameters(w)[:, r]
        x0 = self.nlp.record_initial_states(w)[:, r]
        u0 = pb.engine.default_modes()
        nvl = len(pb.engine.controlled_valves)
        u0[:nvl] = rd.valve_open
        for c, col in enumerate(pb.column_names):
            u0[nvl + c] = 1.0 if x0[pb.state_names.index(f"{col}.v")] >= 0 else -1.0
        step = output_step or min(OUTPUT_STEP, float(np.median(np.diff(rd.grid))) / OUTPUT_PER_SAMPLE)
        res = self.simulator(p).run(t_end=float(rd.grid[-1] - rd.grid[0]), x0=x0, u0=u0, output_step=step)
        if res.status == "stopped":
            raise SimulationError(f"record {rd.name!r}: {res.message}")
        return res

    def states(self, w: np.ndarray, r: int):
        """The simulation of record ``r`` at ``w`` and its states (cubic spline) and modes at every sample."""
        from scipy.interpolate import CubicSpline

        key = (w[self.layout.dynamic].tobytes(), r)
        if key in self._cache:
            return self._cache[key]
        rd = self.problem.records[r]
        res = self.simulate(w, r)
        t_rel = rd.record.t - rd.grid[0]
        keep = np.concatenate([np.diff(res.t) > 1e-12, [True]])
        xs = CubicSpline(res.t[keep], res.x[keep], axis=0)(np.clip(t_rel, res.t[0], res.t[-1]))
        left = np.clip(np.searchsorted(res.t, t_rel, side="right") - 1, 0, len(res.t) - 1)
        out = (res, xs, res.u[left])
        if len(self._cache) >= self.CACHE * len(self.problem.records):
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = out
        return out

    def outputs(self, xs: np.ndarray, us: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The NLP's output rows of the exact model at every sample (rows: outputs)."""
        n = len(xs)
        if n not in self._maps:
            self._maps[n] = self.out.map(n)
        return np.asarray(self._maps[n](xs.T, us.T, p))

    def evaluate(self, w: np.ndarray, records: list[int] | None = None, base: Evaluation | None = None) -> Evaluation:
        """Residuals (same order as the NLP's) and measurement-model predictions of the exact model at ``w``;
        the float artefact uses the exact max(0, a).  ``records``: only these are simulated, the others are
        taken from ``base``."""
        pb, lay, nlp = self.problem, self.layout, self.nlp
        est = lay.estimates(w)
        p_rec = nlp.record_parameters(w)
        residuals, models, bares = [], [], []
        for ri, rd in enumerate(pb.records):
            if records is not None and ri not in records:
                a, b = lay.res_slices[ri]
                residuals.append(base.r[a:b])
                models.append(base.model[ri])
                bares.append(base.bare[ri])
                continue
            rec = rd.record
            _, xs, us = self.states(w, ri)
            p = p_rec[:, ri]
            ys = self.outputs(xs, us, p)
            models.append({})
            bares.append({})
            for ci, rc, _gidx, _y, sigma in rd.channels:
                name = pb.channel_list[ci]
                cf = pb.channel_fit[name]
                bare = ys[nlp.row_h[name]].copy()
                if rc.gauge:
                    bare -= p[pb.engine.param_index("ambient.pressure")]
                model = bare.copy()
                if cf.offset == "estimate":
                    model += est[lay.off_k[(ri, name)]]
                else:
                    model += cf.fixed_offset
                if name in pb.float_channels:
                    gain = est[lay.float_k[name]] if cf.float_sink == "estimate" else float(cf.float_sink)
                    model -= gain * np.maximum(ys[nlp.row_a[name]], 0.0)
                used = rec.mask[name] & np.isfinite(rec.values[name])
                residuals.append(math.sqrt(cf.weight) / sigma * (rec.values[name][used] - model[used]))
                models[ri][name], bares[ri][name] = model, bare
        return Evaluation(np.concatenate(residuals), models, bares)

    def jacobian(self, w: np.ndarray, base: Evaluation) -> np.ndarray:
        """d r / d q of the exact model by forward differences (one event-driven simulation per dynamic unknown
        and record it affects; offsets and float gains need no simulation)."""
        lay = self.layout
        S = np.zeros((len(base.r), lay.nq))
        for k in range(lay.nq):
            wk = w.copy()
            h = FD_STEP * max(1.0, abs(w[k]))
            wk[k] += h
            if wk[k] > lay.ubw[k]:
                h = -h
                wk[k] = w[k] + h
            S[:, k] = (self.evaluate(wk, records=lay.records_of(k), base=base).r - base.r) / h
        return S

    def schedule(self, r: int, res) -> np.ndarray:
        """Stuck flags (nc x steps) of record ``r``: a step is stuck if its midpoint lies in a stuck interval of the
        simulation ``res`` (intervals from its exact stick/unstick events, shrunk by ``STICK_MARGIN``)."""
        pb = self.problem
        rd = pb.records[r]
        mid = rd.step_midpoints() - rd.grid[0]
        sched = np.zeros((pb.nc, rd.n_nodes * pb.M))
        for c, name in enumerate(pb.column_names):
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
                a, b = shrink(a, b)
                if b > a:
                    sched[c, (mid >= a) & (mid < b)] = 1.0
        return sched

    def schedules(self, w: np.ndarray) -> list[np.ndarray]:
        """The stuck schedules of every record's simulation at ``w``."""
        return [self.schedule(r, self.states(w, r)[0]) for r in range(len(self.problem.records))]

    def model_error(self, w: np.ndarray, nsub: int, pv: np.ndarray) -> dict[str, dict[str, dict[str, float]]]:
        """The smoothed estimation model (``nsub`` substeps, NLP parameters ``pv``) against the exact model at the
        unknowns ``w``: RMS and largest difference of every channel's model output, also over the noise."""
        pb, nlp = self.problem, self.nlp
        out: dict[str, dict[str, dict[str, float]]] = {}
        p_rec = nlp.record_parameters(w)
        for ri, rd in enumerate(pb.records):
            _, xs, us = self.states(w, ri)
            ys = self.outputs(xs, us, p_rec[:, ri])
            yall = nlp.outputs(nsub, ri, w, pv)
            g = np.minimum(rd.sample_grid_index, yall.shape[1] - 1)
            out[rd.name] = {}
            for ci, _rc, _gidx, _y, sigma in rd.channels:
                name = pb.channel_list[ci]
                used = rd.record.mask[name] & np.isfinite(rd.record.values[name])
                d = (yall[nlp.row_h[name], g] - ys[nlp.row_h[name]])[used]
                rms = float(np.sqrt(np.mean(d ** 2)))
                out[rd.name][name] = {"rms": rms, "max": float(np.max(np.abs(d))), "rms_over_noise": rms / sigma,
                                      "max_over_noise": float(np.max(np.abs(d))) / sigma}
        return out


def projected_step(S: np.ndarray, r: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Gauss-Newton step with the unknowns that sit on a bound and would leave it held fixed."""
    free = np.ones(len(q), dtype=bool)
    tol = 1e-9 * np.maximum(1.0, np.abs(q))
    dq = np.zeros(len(q))
    for _ in range(len(q) + 1):
        dq = np.zeros(len(q))
        if free.any():
            _, _, finv = normalised_inverse(S[:, free])
            dq[free] = -finv @ (S[:, free].T @ r)
        out = free & (((q - lo <= tol) & (dq < 0)) | ((hi - q <= tol) & (dq > 0)))
        if not out.any():
            return dq
        free &= ~out
    return dq


def _standard_errors(S: np.ndarray, cost: float, n: int) -> np.ndarray:
    """Standard errors of the scaled unknowns: sqrt(diag(s^2 (S^T S)^-1)), s^2 = cost / (n - n_q)."""
    _, _, finv = normalised_inverse(S)
    s2 = max(cost / max(n - S.shape[1], 1), 1e-300)
    return np.sqrt(np.maximum(np.diag(finv) * s2, 1e-300))


@dataclass
class Refinement:
    q: np.ndarray  # scaled estimates
    exact: Evaluation  # the exact model there
    S: np.ndarray  # its finite-difference sensitivities
    info: dict[str, Any]  # iterations, convergence, shift over the standard errors, objectives


def refine(exact: ExactModel, w: np.ndarray, r_smooth: np.ndarray) -> Refinement:
    """Gauss-Newton on the exact model from the smoothed model's optimum ``w`` (module docstring)."""
    from ..simulate import SimulationError

    lay = exact.layout
    nq = lay.nq
    lo, hi = lay.lbw[:nq], lay.ubw[:nq]
    wq = w.copy()
    wq[:nq] = np.clip(wq[:nq], lo, hi)  # IPOPT may leave a bound by its tolerance
    q0 = wq[:nq].copy()
    try:
        ev = exact.evaluate(wq)
    except SimulationError as exc:
        raise CalibrationSolverError(f"the event-driven simulation at the estimate failed: {exc}") from None
    cost, n = ev.cost, len(ev.r)
    log: list[dict[str, Any]] = []
    converged = False
    S = exact.jacobian(wq, ev)
    for it in range(MAX_ITERATIONS):
        sigma_q = _standard_errors(S, cost, n)
        dq = projected_step(S, ev.r, wq[:nq], lo, hi)
        rel = float(np.max(np.abs(dq) / sigma_q)) if nq else 0.0
        if rel < STEP_TOLERANCE:
            converged = True
            log.append({"iteration": it + 1, "max_step_over_std_error": rel, "objective": 0.5 * cost})
            break
        step, accepted, c_new, trial = 1.0, False, cost, None
        q = wq[:nq].copy()
        for _ in range(6):
            wt = wq.copy()
            wt[:nq] = np.clip(q + step * dq, lo, hi)
            try:
                trial = exact.evaluate(wt)
            except SimulationError:
                step *= 0.5
                continue
            c_new = trial.cost
            if c_new <= cost:
                accepted = True
                break
            step *= 0.5
        log.append({"iteration": it + 1, "max_step_over_std_error": rel, "step_fraction": step if accepted else 0.0,
                    "objective": 0.5 * (c_new if accepted else cost)})
        if not accepted:
            converged = rel < 0.1
            break
        wq, ev, cost = wt, trial, c_new
        S = exact.jacobian(wq, ev)
    q = wq[:nq]
    sigma_q = _standard_errors(S, cost, n)
    shift = {lay.names[k]: float((q[k] - q0[k]) / sigma_q[k]) for k in range(nq)}
    return Refinement(q, ev, S, {"iterations": log, "converged": converged, "shift_over_std_error": shift,
                                 "objective_smoothed_model": 0.5 * float(r_smooth @ r_smooth),
                                 "objective_exact_model": 0.5 * cost,
                                 "sensitivities": "finite differences of the event-driven simulation"})
