"""The smooth least-squares NLP by multiple shooting (CasADi, IPOPT).

The Engine with the dry-friction direction replaced by a smoothed sign of the velocity (``Engine.smooth_modes``,
width w) and the ``stuck`` modes of the columns taken from a schedule (a parameter of the NLP: 1 where a column
is frozen), controlled valves held in their ``initially_open`` state.  Between the grid points of a record
(:class:`~.problem.RecordData`) fixed substeps of :mod:`flpee_opt.numerics` advance the scaled state; every
``interval`` a shooting node holds the state as an unknown (:class:`~.layout.DecisionLayout`).  Objective
``0.5 sum r^2`` with ``r = sqrt(weight) (y - y_model) / sigma``; the residuals are lifted as variables so that
IPOPT gets the exact Gauss-Newton Hessian ``diag(0, I)`` and one Jacobian per iteration.  That Jacobian is
assembled by the chain rule through the intervals: each interval's outputs are differentiated only with respect to
its start state and the estimated parameters (:meth:`ShootingNLP._interval_map`).

The symbolic model is built once (:class:`ShootingNLP`); a transcription (integrator map, residuals, IPOPT
solvers) is built per number of substeps, on first use, and kept (:meth:`ShootingNLP.transcription`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from .. import numerics
from .layout import DecisionLayout
from .measurement import output_and_acceleration, smooth_relu
from .problem import CalibrationError, CalibrationSolverError, Problem

LOOSE = {"tol": 1e-3, "acceptable_tol": 1e-2, "acceptable_iter": 3, "max_iter": 50}  # the intermediate stages
_HINTS = {
    "Maximum_Iterations_Exceeded": "raise estimator.max_iter, improve the initial guesses, or free fewer "
                                   "parameters (an unidentifiable parameter can stall the solver)",
    "Infeasible_Problem_Detected": "the continuity constraints cannot be met: check the bounds of the "
                                   "parameters and the initial state (estimator.verbose: true shows the iterations)",
    "Restoration_Failed": "the solver lost feasibility: try better initial guesses, a shorter interval "
                          "(estimator.interval) or initial: free for the records",
    "Invalid_Number_Detected": "the model produced NaN/inf during the iterations: tighten the bounds "
                               "(e.g. keep friction and discharge coefficients positive)",
}


def smoothed_parameters(engine, p, width):
    """The parameter vector with the smoothing width of the dry-friction sign (``smoothing.velocity_width``,
    m/s) set to ``width``."""
    i_w = engine.param_index("smoothing.velocity_width")
    if isinstance(p, np.ndarray):
        out = p.copy()
        out[i_w] = width
        return out
    return ca.vertcat(*[width if i == i_w else p[i] for i in range(p.numel())])


def measurement_rows(problem: Problem, x, u, p) -> tuple[list, dict[str, int], dict[str, int]]:
    """The model outputs the channels read, in the order of the NLP's output rows: per channel its output h,
    and for a float channel its branch acceleration a (``row_h``, ``row_a``: row of each channel)."""
    rows, row_h, row_a = [], {}, {}
    for name in problem.channel_list:
        h, a = output_and_acceleration(problem.engine, problem.resolved[name].index, x, u, p)
        row_h[name] = len(rows)
        rows.append(h)
        if name in problem.float_channels:
            row_a[name] = len(rows)
            rows.append(a)
    return rows, row_h, row_a


@dataclass
class Transcription:
    """The NLP with ``nsub`` integrator substeps per sample interval."""

    nsub: int
    rfun: ca.Function  # (W, P) -> residuals
    yall_fns: list[ca.Function]  # per record: (W, P) -> outputs at every grid point (ny, grid points)
    n_gaps: int
    nlp: dict[str, Any]
    hess: ca.Function
    jac: ca.Function  # (V, P) -> (g, dg/dV): the chain rule through the intervals (ShootingNLP._transcribe)
    solvers: dict[tuple, ca.Function] = field(default_factory=dict)  # by (loose, max_iter), built on first use


@dataclass
class Stage:
    """One IPOPT solve of the NLP."""

    label: str
    width: float
    status: str
    iterations: int
    objective: float
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        return {"stage": self.label, "velocity_width_m_s": self.width, "status": self.status,
                "iterations": self.iterations, "objective": self.objective, "wall_time_s": self.wall_time_s}


class ShootingNLP:
    """The symbolic model of a problem and its transcriptions."""

    def __init__(self, problem: Problem, layout: DecisionLayout) -> None:
        self.problem, self.layout = pb, lay = problem, layout
        eng = pb.engine
        nx, nc, npar = pb.nx, pb.nc, len(pb.names)
        self.integrator = "rk4" if pb.options.integrator == "auto" else pb.options.integrator
        x, p, w = ca.SX.sym("x", nx), ca.SX.sym("p", npar), ca.SX.sym("w")
        vo, st = ca.SX.sym("vo", len(eng.controlled_valves)), ca.SX.sym("st", nc)
        p_eff = smoothed_parameters(eng, p, w)
        u_smooth = eng.smooth_modes(x, p_eff, vo)
        stuck_idx = [eng.modes.index(f"{c}.stuck") for c in pb.column_names]
        u = ca.vertcat(*[st[stuck_idx.index(i)] if i in stuck_idx else u_smooth[i] for i in range(len(eng.modes))])
        xdot = eng.rhs(x, u, p_eff)
        args = [x, p, w, vo, st]
        self.f = ca.Function("f", args, [xdot])
        self.jac = ca.Function("J", args, [ca.jacobian(xdot, x)])
        rows, self.row_h, self.row_a = measurement_rows(pb, x, u, p_eff)
        self.ny = len(rows)
        y = ca.vertcat(*rows)
        self.yfun = ca.Function("y", args, [y])
        self.hjac = ca.Function("hjac", args, [y, ca.jacobian(y, x)])  # outputs and their state Jacobian
        self._sym = (x, p, w, vo)
        # unknowns and NLP parameters: [smoothing width; stuck schedule of every record (nc x steps)]
        self.W = W = ca.MX.sym("W", lay.n_w)
        self.sched_slices = []
        pos = 1
        for rd in pb.records:
            n = nc * rd.n_nodes * pb.M
            self.sched_slices.append((pos, pos + n))
            pos += n
        self.P = ca.MX.sym("P", pos)
        self.nP = pos
        q = W[: lay.nq]
        self.p_expr, self.x0_expr = [], []
        for r, rd in enumerate(pb.records):
            entries = []
            for i, name in enumerate(pb.names):
                k = lay.shared_k.get(name, lay.per_k.get((r, name)))
                entries.append(q[k] * lay.q_scale[k] if k is not None else ca.MX(float(rd.p_base[i])))
            p_r = ca.vertcat(*entries)
            self.p_expr.append(p_r)
            x0_model = eng.initial_state(p_r)
            self.x0_expr.append(ca.vertcat(*[q[lay.x0_k[(r, s)]] if (r, s) in lay.x0_k else x0_model[s]
                                             for s in range(nx)]))
        # the entries of the parameter vectors that the unknowns set (the same in every record)
        self.free = sorted({pb.names.index(path) for path in lay.shared_k}
                           | {pb.names.index(path) for _, path in lay.per_k})
        self.pfun = ca.Function("p_rec", [W], [ca.horzcat(*self.p_expr)])
        self.x0fun = ca.Function("x0_rec", [W], [ca.horzcat(*self.x0_expr)])
        self._transcriptions: dict[int, Transcription] = {}
        self._stiffness: dict[Any, float] = {}

    # ---- NLP parameters and integrator substeps ---------------------------------------------------
    def pvec(self, width: float, schedules: list[np.ndarray] | None = None) -> np.ndarray:
        """The NLP parameter vector: smoothing width and the stuck schedules (nc x steps per record)."""
        pv = np.zeros(self.nP)
        pv[0] = width
        if schedules is not None:
            for (a, b), sched in zip(self.sched_slices, schedules):
                pv[a:b] = sched.ravel(order="F")
        return pv

    def stiffness(self, width: float, points: list[tuple[np.ndarray, np.ndarray]], key: Any = None) -> float:
        """Largest |eigenvalue| of the smoothed model's Jacobian at the states ``points`` (per record: its
        parameter vector and states), with the column velocities also set to zero (where the smoothed dry
        friction is stiffest).  ``key``: cache the figure under it."""
        if key is not None and (key, width) in self._stiffness:
            return self._stiffness[(key, width)]
        pb = self.problem
        vel = [i for i, n in enumerate(pb.state_names) if n.endswith(".v")]
        lam = 0.0
        nx = pb.nx
        for rd, (p, xs) in zip(pb.records, points):
            pts = xs[:: max(1, len(xs) // 400)]
            still = pts.copy()
            still[:, vel] = 0.0
            states = np.vstack([pts, still])
            n = len(states)
            jms = np.asarray(self.jac.map(n)(states.T, p, width, rd.valve_open, np.zeros(pb.nc)))  # (nx, n nx)
            jms = jms.reshape(nx, n, nx).transpose(1, 0, 2)
            finite = np.all(np.isfinite(jms), axis=(1, 2))
            if finite.any():
                lam = max(lam, float(np.max(np.abs(np.linalg.eigvals(jms[finite])))))
        if key is not None:
            self._stiffness[(key, width)] = lam
        return lam

    def auto_substeps(self, width: float, points: list[tuple[np.ndarray, np.ndarray]], key: Any = None) -> int:
        """Substeps per sample interval: RK4 needs |lambda| h <= 2.5 (stability) at the states ``points``;
        ROS2 (L-stable) takes steps of at most 1 ms, ROS3P of at most 2.5 ms, for accuracy."""
        dt = max(float(np.max(rd.dts)) for rd in self.problem.records)
        if self.integrator == "ros2":
            return int(min(40, max(2, math.ceil(dt / 1e-3 - 1e-9))))
        if self.integrator == "ros3p":
            return int(min(40, max(2, math.ceil(dt / 2.5e-3 - 1e-9))))
        lam = self.stiffness(width, points, key)
        return int(min(64, max(2, math.ceil(dt * lam / 2.5))))

    # ---- transcription --------------------------------------------------------------------------
    def transcription(self, nsub: int) -> Transcription:
        """The NLP with ``nsub`` substeps (built on first use, then kept)."""
        if nsub not in self._transcriptions:
            self._transcriptions[nsub] = self._transcribe(nsub)
        return self._transcriptions[nsub]

    def _interval_map(self, nsub: int) -> tuple[ca.Function, ca.Function]:
        """One shooting interval, ``phi``: (start state x, estimated parameters th, parameter vector pf, step lengths,
        width, valves, stuck flags per step) -> o = [end state; outputs at the start of every step (ny x M, by
        column)], the parameter vector being ``pf`` with ``th`` in the estimated entries (:attr:`free`); and
        ``dphi``: (the same) -> (o, d o / d [x; th]).

        The NLP differentiates through ``dphi`` only with respect to what can vary (the start state and the
        estimated parameters): CasADi's own forward derivatives of ``phi`` would carry tangents through every
        parameter, the step lengths and the stuck flags (on the speed benchmark 2.4x the operations and 2.4x the time
        of a Jacobian: 66 ms against 28 ms)."""
        pb = self.problem
        x, p, w, vo = self._sym
        th, dts = ca.SX.sym("th", len(self.free)), ca.SX.sym("dts", pb.M)
        sts = ca.SX.sym("sts", pb.nc, pb.M)
        slot = {i: j for j, i in enumerate(self.free)}
        p_th = ca.vertcat(*[th[slot[i]] if i in slot else p[i] for i in range(p.numel())])
        xk, ys = x, []
        for m in range(pb.M):
            ys.append(self.yfun(xk, p_th, w, vo, sts[:, m]))
            xk = numerics.integrate(self.f, self.jac, xk, dts[m], nsub, self.integrator, (p_th, w, vo, sts[:, m]))
        o = ca.vertcat(xk, ca.vec(ca.horzcat(*ys)))
        args = [x, th, p, dts, w, vo, sts]
        phi = ca.Function("phi", args, [o])
        dphi = ca.Function("dphi", args, [o, ca.jacobian(o, ca.vertcat(x, th))])
        return phi, dphi

    def _transcribe(self, nsub: int) -> Transcription:
        """The NLP, its residuals and a Jacobian of the constraints by the chain rule through the intervals: the
        constraints are cheap functions (selections, offsets, float gains) of W and of the interval outputs
        O_r = phi(U_r), U_r = [start states; th] per interval; their Jacobian is dg/dW + sum_r dg/dO_r
        blockdiag(dphi) dU_r/dW."""
        pb, lay = self.problem, self.layout
        eng, nx, M, W, P = pb.engine, pb.nx, pb.M, self.W, self.P
        q = W[: lay.nq]
        phi, dphi = self._interval_map(nsub)
        no = nx + self.ny * M
        sp_d = dphi.sparsity_out(1)  # of d o / d [x; th] (no x nu)
        residuals, gaps, yall_exprs, O_syms, calls = [], [], [], [], []
        for r, rd in enumerate(pb.records):
            p_r, x0 = self.p_expr[r], self.x0_expr[r]
            N = rd.n_nodes
            s0, s1 = lay.node_slices[r]
            nodes = ca.reshape(W[s0:s1], nx, N)
            starts = ca.horzcat(x0, nodes[:, : N - 1]) if N > 1 else x0
            U = ca.vertcat(starts, ca.repmat(p_r[self.free], 1, N))  # (nu, N): what the intervals depend on
            vo_r = ca.DM(rd.valve_open) if len(rd.valve_open) else ca.DM(0, 1)
            a, b = self.sched_slices[r]
            sched = ca.reshape(P[a:b], pb.nc, N * M)
            fixed = (ca.repmat(p_r, 1, N), ca.DM(rd.dts), P[0], ca.repmat(vo_r, 1, N), sched)
            calls.append((N, U, fixed))
            O = ca.MX.sym(f"O{r}", no, N)
            O_syms.append(O)
            xe, yk = O[:nx, :], ca.reshape(O[nx:, :], self.ny, N * M)
            y_last = self.yfun(nodes[:, N - 1], p_r, P[0], vo_r, sched[:, N * M - 1])
            gaps.append(ca.vec(xe - nodes))
            y_grid = ca.horzcat(yk, y_last)  # (ny, grid points)
            yall_exprs.append(y_grid)
            yall = ca.vec(y_grid)
            p_amb = p_r[eng.param_index("ambient.pressure")]
            for ci, rc, gidx, y, sigma in rd.channels:
                name = pb.channel_list[ci]
                cf = pb.channel_fit[name]
                gidx = np.where(gidx >= N * M, N * M, gidx)
                model = yall[list(gidx * self.ny + self.row_h[name])]
                if rc.gauge:
                    model = model - p_amb
                if cf.offset == "estimate":
                    k = lay.off_k[(r, name)]
                    model = model + q[k] * lay.q_scale[k]
                else:
                    model = model + cf.fixed_offset
                if name in pb.float_channels:
                    acc = yall[list(gidx * self.ny + self.row_a[name])]
                    gain = q[lay.float_k[name]] * lay.q_scale[lay.float_k[name]] if cf.float_sink == "estimate" \
                        else float(cf.float_sink)
                    model = model - gain * smooth_relu(acc)
                residuals.append(math.sqrt(cf.weight) / sigma * (ca.DM(y) - model))
        R, G = ca.vertcat(*residuals), ca.vertcat(*gaps)
        assert R.numel() == lay.n_res
        # lifted residuals: V = [W; Rv], Rv = R(W), objective 0.5 |Rv|^2, Gauss-Newton Hessian diag(0, I)
        Rv = ca.MX.sym("Rv", lay.n_res)
        V = ca.vertcat(W, Rv)
        g_of_o = ca.vertcat(G, Rv - R)
        threads = max(1, pb.options.threads)

        def mapped(f: ca.Function, N: int) -> ca.Function:
            return f.map(N, "thread", threads) if N > 1 else f

        outs = [mapped(phi, N)(U[:nx, :], U[nx:, :], *fixed) for N, U, fixed in calls]
        g = ca.substitute([g_of_o], O_syms, outs)[0]
        # the Jacobian in terms of symbols for the interval outputs and their derivatives, then both replaced by the
        # outputs of one dphi call per record (substituting them one at a time would copy the call)
        jac, syms, vals = ca.jacobian(g_of_o, V), list(O_syms), []
        for (N, U, fixed), O in zip(calls, O_syms):
            J = ca.MX.sym(f"J{O.name()}", ca.horzcat(*[sp_d] * N))  # as the mapped dphi gives it
            blocks = ca.sparsity_cast(J, ca.diagcat(*[sp_d] * N))
            jac = jac + ca.mtimes(ca.jacobian(g_of_o, ca.vec(O)), ca.mtimes(blocks, ca.jacobian(ca.vec(U), V)))
            syms.append(J)
            vals.append(mapped(dphi, N)(U[:nx, :], U[nx:, :], *fixed))
        g_j, jac = ca.substitute([g_of_o, jac], syms, [v[0] for v in vals] + [v[1] for v in vals])
        jac_fn = ca.Function("nlp_jac_g", [V, P], [g_j, jac], ["x", "p"], ["g", "jac_g_x"])
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", G.numel() + lay.n_res)
        hess = ca.diagcat(ca.MX(lay.n_w, lay.n_w), lam_f * ca.MX.eye(lay.n_res))
        hess_fn = ca.Function("nlp_hess_l", [V, P, lam_f, lam_g], [ca.triu(hess)],
                              ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        nlp = {"x": V, "p": P, "f": 0.5 * ca.sumsqr(Rv), "g": g}
        R_w, *yall_w = ca.substitute([R, *yall_exprs], O_syms, outs)
        yall_fns = [ca.Function(f"yall{r}", [W, P], [y]) for r, y in enumerate(yall_w)]
        return Transcription(nsub, ca.Function("r", [W, P], [R_w]), yall_fns, G.numel(), nlp, hess_fn, jac_fn)

    def _solver(self, tr: Transcription, loose: bool, max_iter: int | None) -> ca.Function:
        key = (loose, max_iter)
        if key not in tr.solvers:
            opts = self.problem.options
            ipopt = {"print_level": 5 if opts.verbose else 0, "sb": "yes", "max_iter": opts.max_iter, "tol": opts.tol,
                     "acceptable_tol": 1e-4, "acceptable_iter": 5, "mu_strategy": "adaptive"}
            if loose:
                ipopt.update(LOOSE, max_iter=min(opts.max_iter, LOOSE["max_iter"]))
            if max_iter is not None:
                ipopt["max_iter"] = min(ipopt["max_iter"], max_iter)
            tr.solvers[key] = ca.nlpsol("calibration_warmstart" if loose else "calibration", "ipopt", tr.nlp,
                                        {"hess_lag": tr.hess, "jac_g": tr.jac, "ipopt": ipopt,
                                         "print_time": bool(opts.verbose)})
        return tr.solvers[key]

    # ---- solve ----------------------------------------------------------------------------------
    def solve(self, nsub: int, w: np.ndarray, pv: np.ndarray, label: str, stages: list[Stage],
              loose: bool = False, max_iter: int | None = None) -> np.ndarray:
        """IPOPT from ``w``: the new unknowns; the stage's record is appended to ``stages`` (also when it fails).
        A loose solve (an intermediate stage) stops at tolerance 1e-3 or after 50 iterations (or ``max_iter``),
        and its last iterate is accepted; a failure raises :class:`CalibrationSolverError` with IPOPT's status
        and a hint."""
        lay = self.layout
        tr = self.transcription(nsub)
        lbv = np.concatenate([lay.lbw, np.full(lay.n_res, -np.inf)])
        ubv = np.concatenate([lay.ubw, np.full(lay.n_res, np.inf)])
        r0 = np.asarray(tr.rfun(w, pv)).ravel()
        if not np.all(np.isfinite(r0)):
            raise CalibrationError(
                "the model gives non-finite outputs at the initial guess (check the initial guesses and bounds: a "
                "chamber may empty or a level leave its cylinder)")
        t0 = time.perf_counter()
        solver = self._solver(tr, loose, max_iter)
        sol = solver(x0=np.concatenate([w, r0]), p=pv, lbx=lbv, ubx=ubv, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        status = stats["return_status"]
        stages.append(Stage(label, float(pv[0]), status, int(stats["iter_count"]), float(sol["f"]),
                            time.perf_counter() - t0))
        ok = ("Solve_Succeeded", "Solved_To_Acceptable_Level") + (("Maximum_Iterations_Exceeded",) if loose else ())
        x = np.asarray(sol["x"]).ravel()
        if status not in ok or not np.all(np.isfinite(x)):
            hint = _HINTS.get(status, "run with estimator.verbose: true to see the IPOPT log")
            raise CalibrationSolverError(
                f"IPOPT failed with status {status!r} after {sum(s.iterations for s in stages)} iterations "
                f"(stage {label}, smoothing width {pv[0]:g} m/s): {hint}")
        return x[: lay.n_w]

    def residuals(self, nsub: int, w: np.ndarray, pv: np.ndarray) -> np.ndarray:
        return np.asarray(self.transcription(nsub).rfun(w, pv)).ravel()

    def outputs(self, nsub: int, r: int, w: np.ndarray, pv: np.ndarray) -> np.ndarray:
        """The smoothed model's output rows at every grid point of record ``r``, shape (ny, grid points)."""
        return np.asarray(self.transcription(nsub).yall_fns[r](w, pv))

    def record_parameters(self, w: np.ndarray) -> np.ndarray:
        """Parameter vectors of the records at ``w``, shape (n_params, n_records)."""
        return np.asarray(self.pfun(w))

    def record_initial_states(self, w: np.ndarray) -> np.ndarray:
        """Scaled initial states of the records at ``w``, shape (nx, n_records)."""
        return np.asarray(self.x0fun(w))
