"""Least-squares estimation of model parameters from one or several records (CasADi + IPOPT): the stages.

The fit runs in two layers (details and measured figures in docs/calibration.md), one module per job:

* :mod:`.problem`    - what the caller states (:class:`FreeParameter`, :class:`ChannelFit`, :class:`RecordFit`,
  :class:`EstimatorOptions`), checked and resolved against the engine and the records (never changed);
* :mod:`.layout`     - the NLP's unknowns: shared and per-record parameters, offsets, float gains, free initial
  states, the node states; bounds and scales;
* :mod:`.shooting`   - **a smooth NLP by multiple shooting** on the Engine with the dry-friction direction
  replaced by a smoothed sign of the velocity (width w), controlled valves held in their ``initially_open``
  state; the samples of a record (plus filler points across gaps) form the integration grid, so jittered time
  stamps are hit exactly; every ``interval`` (0.1 s) a shooting node holds the scaled state as an unknown;
  between grid points classical RK4 with substeps chosen from the model's stiffness (|lambda| h <= 2.5)
  advances the state (:mod:`flpee_opt.numerics`; ``ros3p``/``ros2`` linearly-implicit Rosenbrock methods are
  available for stiff models without dry friction: at a friction reversal they see the stiff Jacobian of the
  smoothed sign and over-damp); objective ``0.5 sum r^2``, ``r = sqrt(weight) (y - y_model) / sigma``, the
  residuals lifted as variables so that IPOPT gets the exact Gauss-Newton Hessian;
* :mod:`.initial`    - initial nodes: the event-driven simulation at the initial guesses, the directly measured
  states (level, velocity) from the smoothed data, the others moved towards the measured outputs;
* :mod:`.exact`      - **Gauss-Newton on the exact model**: the residuals of the event-driven simulator (exact
  stick-slip, exact events) with finite-difference sensitivities, projected on the bounds, with a backtracking
  line search, until the steps are below 1 % of the standard errors;
* :mod:`.statistics` - covariance, correlation, residual whiteness, identifiability warnings, the result.

The stages (:meth:`Estimator.solve`): a continuation at w = 1e-3 m/s (columns frozen, via the Engine's ``stuck``
modes, where the data show them at rest), then one fit at the final width (1e-4 m/s) with the columns frozen
where the event-driven simulation at the continuation estimate is stuck; of the two estimates the one with the
lower exact-model objective goes to the exact-model refinement, and the statistics are those of the exact model
at the refined estimate.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from .exact import ExactModel, refine
from .initial import Initialiser, guess_simulations
from .layout import DecisionLayout
from .problem import (  # noqa: F401  (re-exported: the public names of the calibration)
    CalibrationError,
    CalibrationSolverError,
    ChannelFit,
    EstimatorOptions,
    FreeParameter,
    Problem,
    RecordFit,
)
from .shooting import ShootingNLP, Stage
from .statistics import CalibrationResult, RecordFitResult, analyse  # noqa: F401

# After a continuation the final-width solve only brings the estimate closer for the exact-model refinement, which
# finishes the job: it is capped.  Where it converges (the shipped studies) it takes 8 to 10 iterations; where it
# does not (benchmarks/calibration_speed.py: a cycle of period 8, whatever the substeps, the width or the stuck
# schedule), more iterations bring nothing and its estimate loses against the continuation's.  There the lifted
# Gauss-Newton iteration is locally divergent (IPOPT with the exact Hessian converges in 7 iterations; no line-search,
# scaling or warm-start option of IPOPT stops the cycle), because of the creep the stuck schedule's margin allows
# before the final rest (exact.shrink).
FINAL_STAGE_MAX_ITER = 20


class Estimator:
    """Builds the problem, its unknowns and its NLP once for a set of records; :meth:`solve` runs the stages.
    Usually called via :func:`fit`.  The caller's parameters, channels, records and options are not changed."""

    def __init__(self, engine_path: str | Path, records: list[RecordFit], channels: list[ChannelFit],
                 parameters: list[FreeParameter], options: EstimatorOptions | None = None,
                 sets: dict[str, Any] | None = None) -> None:
        self.problem = pb = Problem(engine_path, records, channels, parameters, options, sets)
        self.options, self.engine = pb.options, pb.engine
        self.layout = DecisionLayout(pb)
        self.nlp = ShootingNLP(pb, self.layout)
        self.exact = ExactModel(pb, self.layout, self.nlp)
        self.guesses = guess_simulations(pb, self.exact)
        self._guess_points = [(pb.guess_p(r), xs) for r, (_, xs) in enumerate(self.guesses)]
        self.substeps = self._substeps(pb.options.velocity_width)
        self._data_schedules: list[np.ndarray] | None = None

    def _substeps(self, width: float, points: list | None = None) -> int:
        """The substeps per sample: the option, else from the stiffness at ``points`` (default: along the
        initial-guess simulations)."""
        if self.options.substeps:
            return self.options.substeps
        if points is None:
            return self.nlp.auto_substeps(width, self._guess_points, key="initial guess")
        return self.nlp.auto_substeps(width, points)

    def initial_guess(self) -> np.ndarray:
        """The initial unknowns (:mod:`.initial`); keeps the stuck schedule seen in the data for the first stage."""
        w0, self._data_schedules = Initialiser(self.problem, self.layout, self.nlp, self.guesses).initial_guess()
        return w0

    def solve(self) -> CalibrationResult:
        """Each stage runs once:

        1. continuation: one loose IPOPT solve per continuation width (default 1e-3 m/s), the columns frozen
           where the data show them at rest (``stick_schedule``);
        2. the final width, with the columns frozen where the event-driven simulation at the current estimate is
           stuck (shrunk by ``exact.STICK_MARGIN``); after a continuation this solve is loose and capped at
           ``FINAL_STAGE_MAX_ITER`` iterations (the exact-model refinement finishes the job), and if it fails the
           continuation estimate is kept;
        3. of the continuation and final-width estimates, the one with the lower exact-model objective;
        4. Gauss-Newton on the exact model from there (:func:`.exact.refine`), and the statistics at its end.

        The stuck schedule is taken once, from the estimate before the final stage; it is not iterated."""
        from ..simulate import SimulationError

        opts, pb, nlp = self.options, self.problem, self.nlp
        wall0 = time.perf_counter()
        w = self.initial_guess()
        t_init = time.perf_counter() - wall0
        widths = opts.continuation_widths()
        stages: list[Stage] = []
        use_schedule = opts.stick_schedule and pb.nc > 0 and pb.may_stick()
        first = self._data_schedules if use_schedule else None
        for width in widths:
            w = nlp.solve(self._substeps(width), w, nlp.pvec(width, first), "continuation", stages, loose=True)
        if widths and not opts.substeps:
            # substeps for the final width from the stiffness at the continuation estimate (not the initial guess)
            p_now = nlp.record_parameters(w)
            self.substeps = self._substeps(opts.velocity_width, [(p_now[:, r], self.layout.nodes(w, r))
                                                                  for r in range(len(pb.records))])
        status = stages[-1].status if stages else ""
        schedules = None
        sched_info: dict[str, Any] = {"used": use_schedule}
        w_prev = w.copy() if widths else None
        try:
            if use_schedule:
                schedules = self.exact.schedules(w)
                sched_info["stuck_steps"] = int(sum(a.sum() for a in schedules))
            w = nlp.solve(self.substeps, w, nlp.pvec(opts.velocity_width, schedules), "final width", stages,
                          loose=w_prev is not None, max_iter=FINAL_STAGE_MAX_ITER if w_prev is not None else None)
            status = stages[-1].status
        except (SimulationError, CalibrationError) as exc:
            if w_prev is None:
                raise
            sched_info["failed"] = str(exc)
        if w_prev is not None and not np.array_equal(w_prev, w):
            try:
                if self.exact.evaluate(w_prev).cost < self.exact.evaluate(w).cost:
                    sched_info["kept"] = "continuation estimate (lower exact-model objective)"
                    w = w_prev
                    status = stages[-2].status
            except SimulationError:
                pass
        solve_time = time.perf_counter() - wall0
        result = self._analyse(w, nlp.pvec(opts.velocity_width, schedules))
        result.solver.update({
            "nlp_solver": "ipopt", "status": status, "success": True, "iterations": sum(s.iterations for s in stages),
            "wall_time_s": solve_time, "initialisation_time_s": t_init, "stages": [s.to_dict() for s in stages],
            "method": "multiple_shooting", "integrator": nlp.integrator, "substeps_per_sample": self.substeps,
            "interval_s": float(pb.M * np.median(np.diff(pb.records[0].grid))), "samples_per_interval": pb.M,
            "velocity_width_m_s": opts.velocity_width, "hessian": "Gauss-Newton (lifted residuals)",
            "stick_schedule": sched_info,
            "n_residuals": self.layout.n_res, "n_unknowns": self.layout.n_w, "n_estimated": self.layout.nq,
            "n_continuity_constraints": nlp.transcription(self.substeps).n_gaps,
        })
        result.solver["total_time_s"] = time.perf_counter() - wall0
        return result

    def _analyse(self, w: np.ndarray, pv: np.ndarray) -> CalibrationResult:
        """The smoothed model's error against the exact one at the NLP solution, the exact-model refinement from
        there, and the statistics at its end."""
        r_smooth = self.nlp.residuals(self.substeps, w, pv)
        model_error = self.exact.model_error(w, self.substeps, pv) if self.options.check_model_error else {}
        refinement = refine(self.exact, w, r_smooth)
        return analyse(self.problem, self.layout, self.nlp, refinement, w, model_error)


def fit(engine_path: str | Path, records: list[RecordFit], channels: list[ChannelFit],
        parameters: list[FreeParameter], options: EstimatorOptions | None = None,
        sets: dict[str, Any] | None = None) -> CalibrationResult:
    """Build and solve the calibration problem (see the module docstring)."""
    return Estimator(engine_path, records, channels, parameters, options, sets).solve()
