"""Periodic steady state by direct collocation on a multi-phase, event-aligned mesh.

The cycle of :class:`~flpee_opt.periodic.schedule.CycleSchedule` is split into its phases; phase j of
duration T_j = T_ref * theta_j (theta_j a decision variable, so the period is free) gets N_j intervals
of equal length h = T_j / N_j, each with ``degree`` collocation points (Radau IIA by default, or
Gauss-Legendre).  Because valve switches and dead centres lie on phase boundaries, no switch falls
inside an interval, and refinement converges at the order of the scheme.

Unknowns: the (scaled) states at interval starts and collocation points, theta, and optionally some
parameters (design variables).  Equations, with f the engine's right-hand side in the phase's modes:

    sum_s C[s, r] X_{k,s} = h_k f(X_{k,r}, u_j, p)         collocation, r = 1..degree
    X_{k+1} = sum_s D[s] X_{k,s}                           continuity
    g_end(X at the end of phase j) = 0  or  tau_j - tau_i = delay      phase ends (events)
    X_K = X_0                                              periodicity (all states)

A column with the oscillatory wall law and ``friction.frequency_source: cycle`` sees the cycle's own frequency:
its ``friction.frequency`` parameter is replaced by 1/period in the equations (``tied_idx``; the declared value
is only the starting point, and what time-stepping uses).

Without design variables the system is square: it is solved by damped Newton with the exact sparse
Jacobian (assembled from the mapped per-point derivatives df/dx and the constant linear relations; each
linear system condensed onto the interval-start states and durations, then SuperLU), and by IPOPT (zero
objective) if Newton fails.  With design variables and an objective IPOPT solves the NLP.  The NLP is
built once per schedule and mesh and reused for new parameter values (continuation) and new guesses.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sps

from ..config import cycle_frequency_paths
from ..model import Engine
from .floquet import CycleLinearisation
from .newton import CondensedNewton
from .schedule import CycleSchedule


def collocation_coefficients(degree: int, scheme: str = "radau") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Points tau (with 0 first), derivative matrix C, continuity weights D and quadrature weights B.

    B integrates over the interval with the collocation points only (Radau IIA / Gauss weights), so cycle
    integrals share the order of the scheme.
    """
    pts = np.array(ca.collocation_points(degree, scheme))
    tau = np.concatenate([[0.0], pts])
    n = degree + 1
    C = np.zeros((n, n))
    D = np.zeros(n)
    for j in range(n):
        poly = np.poly1d([1.0])
        for r in range(n):
            if r != j:
                poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = poly(1.0)
        der = np.polyder(poly)
        for r in range(n):
            C[j, r] = der(tau[r])
    vander = np.vander(pts, degree, increasing=True).T  # rows: k, columns: points
    B = np.linalg.solve(vander, 1.0 / np.arange(1, degree + 1))
    return tau, C, D, np.concatenate([[0.0], B])


@dataclass
class CollocationSolution:
    success: bool
    status: str
    iterations: int
    wall_time_s: float
    durations: np.ndarray  # per phase (s)
    t: np.ndarray  # times of all mesh and collocation points (s), increasing
    x: np.ndarray  # scaled states at those points, shape (n_points, nx)
    u: np.ndarray  # modes at those points
    q: np.ndarray  # cumulative cycle integrals of Engine.rates at those points
    x0: np.ndarray  # scaled state at the cycle start
    max_defect: float
    p: np.ndarray
    w: np.ndarray  # raw NLP solution (warm start)
    lam_g: np.ndarray
    mesh: dict[str, Any] = field(default_factory=dict)
    free_values: dict[str, float] = field(default_factory=dict)
    objective: float = 0.0
    solver: str = "ipopt"  # 'newton' or 'ipopt': which solver produced the solution
    p_nlp: np.ndarray | None = None  # the NLP parameter vector of the solve (all parameter values)
    monodromy: np.ndarray | None = None  # linearised Poincare map of the discretised cycle (scaled states)
    multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0))  # its eigenvalues (Floquet)

    @property
    def period(self) -> float:
        return float(np.sum(self.durations))


class CollocationProblem(CondensedNewton, CycleLinearisation):
    """NLP of the periodic cycle for one schedule and mesh (built once, solved many times).

    This class is the transcription (mesh, unknowns, equations, bounds, IPOPT, guesses, the solution
    in time order); the square solve by condensed Newton comes from :class:`.newton.CondensedNewton`
    and the linearised cycle map (monodromy, Floquet multipliers) from
    :class:`.floquet.CycleLinearisation`, which work on the arrays built here.
    """

    def __init__(self, engine: Engine, schedule: CycleSchedule, n_intervals: int = 120, degree: int = 3,
                 scheme: str = "radau", free_params: dict[str, tuple[float, float]] | None = None,
                 objective: str | None = None, min_intervals_per_phase: int = 2, grading: float = 2.0,
                 ipopt_options: dict[str, Any] | None = None, verbose: bool = False, symbolic: str = "MX") -> None:
        self.engine = engine
        self.schedule = schedule
        self.verbose = verbose
        self.degree = degree
        self.scheme = scheme
        nx, npar = engine.x.numel(), engine.p.numel()
        self.nx = nx
        M = schedule.n_phases
        self.T_ref = schedule.period
        share = schedule.durations / schedule.period
        # half of the intervals in proportion to the phase durations, half shared equally: every phase
        # starts with a fast transient (a valve just switched) that needs resolution however short it is
        counts = np.maximum(min_intervals_per_phase,
                            np.round(0.5 * n_intervals * share + 0.5 * n_intervals / M)).astype(int)
        self.counts = counts
        K = int(counts.sum())
        self.K = K
        tau, C, D, B = collocation_coefficients(degree, scheme)
        self.tau, self.B = tau, B
        phase_of = np.repeat(np.arange(M), counts)
        self.phase_of = phase_of

        sym = ca.SX if symbolic == "SX" else ca.MX
        X = sym.sym("X", nx, K + 1)
        XC = sym.sym("XC", nx, K * degree)
        theta = sym.sym("theta", M)
        P = sym.sym("P", npar)
        self.free = dict(free_params or {})
        free_idx = [engine.param_index(path) for path in self.free]
        Z = sym.sym("Z", len(free_idx))
        self.free_idx = free_idx
        self.free_scale = np.array([max(abs(engine.p_values[i]), 1e-12) for i in free_idx])
        entries = [P[i] for i in range(npar)]
        for j, i in enumerate(free_idx):
            entries[i] = Z[j] * self.free_scale[j]
        # the oscillatory wall law at the cycle's own frequency (friction.frequency_source 'cycle'): its
        # frequency parameter is 1/period, the period being an unknown (theta); time-stepping keeps the declared one
        self.tied_idx = [engine.param_index(path) for path in cycle_frequency_paths(engine.config)]
        if set(self.tied_idx) & set(free_idx):
            raise ValueError("a friction.frequency with frequency_source 'cycle' is 1/period in the periodic solve, "
                             "not a design variable (use frequency_source 'declared' to vary it)")
        for i in self.tied_idx:
            entries[i] = 1.0 / (self.T_ref * ca.sum1(theta))
        p_used = ca.vertcat(*entries)

        U = np.concatenate([np.tile(schedule.modes[phase_of[k]][:, None], (1, degree)) for k in range(K)], axis=1)
        self.U = U
        self._U_dm = ca.DM(U)
        # interval k of phase j spans the fractions phi(i/N_j)..phi((i+1)/N_j) of T_j, phi(s) = s^grading:
        # short intervals right after each switch, where the gas spaces equalise quickly
        fractions = []
        # the output points of the guess's integration, per phase: collocation points and interval ends
        # as fractions of the phase (the last is 1.0, the phase end)
        out_tau = np.array(self.tau[1:], dtype=float)
        if out_tau[-1] < 1.0 - 1e-12:  # Gauss-Legendre: the interval end is not a collocation point
            out_tau = np.append(out_tau, 1.0)
        self._phase_grids = []
        for j in range(M):
            edges = np.linspace(0.0, 1.0, counts[j] + 1) ** grading
            fractions += list(np.diff(edges))
            self._phase_grids.append((edges[:-1, None] + np.diff(edges)[:, None] * out_tau[None, :]).ravel())
        self.fractions = np.array(fractions)
        self.grading = grading
        S = np.zeros((K, M))
        for k in range(K):
            S[k, phase_of[k]] = self.fractions[k]
        H = self.T_ref * ca.mtimes(ca.DM(S), theta)  # interval lengths (K)

        # all intervals at once, with sparse constant matrices (a Python loop over K small blocks makes a
        # large expression graph whose derivatives are slow to build and to evaluate):
        #   X_k C[0, r] + sum_s XC_{k,s} C[s, r] - h_k F_{k,r} = 0,   X_{k+1} - X_k D[0] - sum_s XC_{k,s} D[s] = 0
        F = engine.rhs.map(K * degree)(XC, ca.DM(U), p_used)  # (nx, K*degree)
        R = engine.rates.map(K * degree)(XC, ca.DM(U), p_used)  # (nq, K*degree)
        # block-diagonal constant matrices, sparse from the start (dense (K d)^2 arrays are slow to convert)
        eye_K = sps.identity(K, format="csr")
        A0 = sps.kron(eye_K, C[0:1, 1:], format="csr")  # (K, K*degree)
        A1 = sps.kron(eye_K, C[1:, 1:], format="csr")  # (K*degree, K*degree)
        D1 = sps.kron(eye_K, D[1:, None], format="csr")  # (K*degree, K)

        def dm(A) -> ca.DM:  # CasADi DM with the sparsity of a scipy matrix
            A = sps.csc_matrix(A)
            A.sort_indices()
            return ca.DM(ca.Sparsity(A.shape[0], A.shape[1], A.indptr.tolist(), A.indices.tolist()), A.data.tolist())

        spread = dm(sps.kron(eye_K, np.ones((1, degree))))  # (K, K*degree)
        H_points = ca.mtimes(H.T, spread)  # interval length at every collocation point (1, K*degree)
        X_starts = X[:, :K]
        g_coll = ca.vec(ca.mtimes(X_starts, dm(A0)) + ca.mtimes(XC, dm(A1)) - F * ca.repmat(H_points, nx, 1))
        g_cont = ca.vec(X[:, 1:] - D[0] * X_starts - ca.mtimes(XC, dm(D1)))
        Bq = dm(sps.kron(eye_K, B[1:, None]))  # (K*degree, K)
        q_intervals = ca.mtimes(R, Bq) * ca.repmat(H.T, R.size1(), 1)  # (nq, K): integral over each interval
        q_cycle = ca.sum2(q_intervals)

        ends = np.cumsum(counts)  # boundary j (1..M) is at X[:, ends[j-1]]
        durations = [self.T_ref * theta[j] for j in range(M)]
        period = sum(durations)
        g_end = schedule.phase_end_conditions(engine, [X[:, ends[j]] for j in range(M)], durations, p_used, self.T_ref)
        g_per = X[:, K] - X[:, 0]

        w = ca.vertcat(ca.vec(X), ca.vec(XC), theta, Z)
        g = ca.vertcat(g_coll, g_cont, *g_end, g_per)
        self.n_w, self.n_g = w.numel(), g.numel()
        rate_names = [s.name for s in engine.rate_signals]
        if objective is None:
            f = sym(0.0)
        elif objective == "net_power":
            net = q_cycle[rate_names.index("pneumatic_work")] + q_cycle[rate_names.index("generator_work")]
            f = -net / period  # maximise the cycle-mean net power (W)
        else:
            raise ValueError(f"unknown objective {objective!r} (allowed: None, 'net_power')")
        self.objective = objective
        opts = {"ipopt.print_level": 5 if verbose else 0, "print_time": verbose, "ipopt.sb": "yes",
                "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 300,
                "ipopt.mu_strategy": "adaptive"}
        if objective is None:
            # square root-finding problem: the primal Newton step is fixed by the constraint Jacobian,
            # so the Lagrangian Hessian is not needed (and not generated, which keeps the build fast)
            opts["ipopt.hessian_approximation"] = "limited-memory"
        opts.update(ipopt_options or {})
        self._nlp = {"x": w, "g": g, "f": f, "p": P}
        self._ipopt_options = opts
        self._ipopt: ca.Function | None = None  # built on first use (Newton solves square problems without it)
        self._column_orders: dict[str, np.ndarray] = {}  # fill-reducing column orders of the sparse LUs
        self._unpack = ca.Function("unpack", [w], [X, XC, theta, Z])
        self._q = ca.Function("q", [w, P], [q_intervals])
        self._g_fn = ca.Function("g", [w, P], [g])
        # the symbolic NLP pieces that the parametric sensitivities differentiate (``sensitivity.py``)
        self._sym = {"w": w, "P": P, "g": g, "q_cycle": q_cycle, "period": period}
        self._sensitivity_fn: ca.Function | None = None
        self._newton_setup(engine, S, A0, A1, D1, D[0], g_end, w, P)

        # bounds: durations non-negative, masses and temperatures positive, free parameters in range
        lbx = -np.inf * np.ones(self.n_w)
        ubx = np.inf * np.ones(self.n_w)
        n_xa = nx * (K + 1 + K * degree)
        positive = [i for i, s in enumerate(engine.states) if s.name.endswith(".m") or s.name.endswith(".T")]
        lbx[:n_xa].reshape(-1, nx)[:, positive] = 1e-8  # every mesh and collocation point
        lbx[n_xa:n_xa + M] = 0.0
        ubx[n_xa:n_xa + M] = 20.0
        for j, (path, (lo, hi)) in enumerate(self.free.items()):
            lbx[n_xa + M + j] = lo / self.free_scale[j]
            ubx[n_xa + M + j] = hi / self.free_scale[j]
        self.lbx, self.ubx = lbx, ubx
        self.lbg = np.zeros(self.n_g)
        self.ubg = np.zeros(self.n_g)
        self.mesh = {"scheme": scheme, "degree": degree, "intervals": K, "intervals_per_phase": counts.tolist(),
                     "phases": M}

    @property
    def solver(self) -> ca.Function:
        """The IPOPT solver of the NLP (built on first use)."""
        if self._ipopt is None:
            self._ipopt = ca.nlpsol("pss", "ipopt", self._nlp, self._ipopt_options)
        return self._ipopt

        # ---------------------------------------------------------------------------------------------
    def mesh_times(self, durations: np.ndarray) -> tuple[list[float], list[float]]:
        """Times of the interval starts (K+1, with the cycle end) and of the collocation points (K*degree)."""
        tb = np.concatenate([[0.0], np.cumsum(durations)])
        starts, points = [], []
        t_k = 0.0
        for k in range(self.K):
            j = self.phase_of[k]
            if k == 0 or self.phase_of[k - 1] != j:
                t_k = tb[j]
            h = durations[j] * self.fractions[k]
            starts.append(t_k)
            points += [t_k + tr * h for tr in self.tau[1:]]
            t_k += h
        starts.append(tb[-1])
        return starts, points

    def _pack(self, Xg: np.ndarray, XCg: np.ndarray, durations: np.ndarray, p: np.ndarray) -> np.ndarray:
        """NLP vector from states at the interval starts and collocation points, durations and the design
        variables' values in ``p`` (scaled)."""
        z0 = np.array([p[i] / s for i, s in zip(self.free_idx, self.free_scale)])
        return np.concatenate([Xg.ravel(order="F"), XCg.ravel(order="F"), durations / self.T_ref, z0])

    def guess_by_integration(self, simulator, x0: np.ndarray, durations: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Initial guess: the exact trajectory from ``x0`` through the schedule, integrated phase by phase
        (one CVODES call per phase, output at the collocation points and the end of each of its intervals)."""
        d, nx = self.degree, self.nx
        Xg = np.zeros((nx, self.K + 1))
        XCg = np.zeros((nx, self.K * d))
        y = np.concatenate([x0, np.zeros(simulator.nq)])
        Xg[:, 0] = x0
        tb = np.concatenate([[0.0], np.cumsum(durations)])
        first = 0
        for j, grid in enumerate(self._phase_grids):
            states = simulator.advance_on_grid(y, self.schedule.modes[j], durations[j], tb[j], grid)
            y = states[-1]
            n = int(np.sum(self.phase_of == j))  # intervals of phase j
            xs = states[:, :nx].reshape(n, -1, nx)  # (interval, output point, state)
            XCg[:, first * d:(first + n) * d] = xs[:, :d, :].reshape(n * d, nx).T
            Xg[:, first + 1:first + n + 1] = xs[:, -1, :].T
            first += n
        return self._pack(Xg, XCg, durations, p)

    def reintegrated(self, simulator, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The guess by integration (``guess_by_integration``) from the start state and the phase durations
        of the NLP vector ``w``."""
        X, _, theta, _ = (np.asarray(a) for a in self._unpack(w))
        return self.guess_by_integration(simulator, X[:, 0], theta.ravel() * self.T_ref, p)

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              method: str = "auto", restart: Callable[[np.ndarray], np.ndarray | None] | None = None
              ) -> CollocationSolution:
        """Solve for the cycle from the guess ``w0``.

        ``method``: 'newton' (square problems: damped Newton with the exact sparse Jacobian), 'ipopt', or
        'auto' (Newton for square problems, IPOPT if Newton fails or for design problems).  ``restart``:
        Newton's restart (``solve_newton``).  The result's ``status`` names the solver that produced it and,
        after a fallback, why Newton failed.
        """
        if method not in ("auto", "newton", "ipopt"):
            raise ValueError(f"method {method!r}: allowed values are 'auto', 'newton' and 'ipopt'")
        square = not self.free_idx and self.objective is None
        if method == "newton" and not square:
            raise ValueError("method 'newton' needs a square problem (no free parameters, no objective)")
        t0 = time.perf_counter()
        newton_note = ""
        solved = None
        if square and method in ("auto", "newton"):
            w, status, iterations, ok = self.solve_newton(p, w0, tied=True, restart=restart)
            if ok or method == "newton":
                solved = (w, status, iterations, ok, np.zeros(self.n_g), "newton", 0.0)
            else:
                newton_note = f" (after Newton: {status} in {iterations} iterations)"
        if solved is None:
            args = {"x0": w0, "p": p, "lbx": self.lbx, "ubx": self.ubx, "lbg": self.lbg, "ubg": self.ubg}
            if lam_g0 is not None:
                args["lam_g0"] = lam_g0
            sol = self.solver(**args)
            stats = self.solver.stats()
            solved = (np.asarray(sol["x"]).ravel(), stats.get("return_status", "unknown") + newton_note,
                      int(stats.get("iter_count", -1)), bool(stats.get("success", False)),
                      np.asarray(sol["lam_g"]).ravel(), "ipopt", float(sol["f"]))
        w, status, iterations, converged, lam_g, solver_name, objective_value = solved
        wall = time.perf_counter() - t0
        X, XC, theta, Z = (np.asarray(a) for a in self._unpack(w))
        durations = theta.ravel() * self.T_ref
        defect = float(np.max(np.abs(np.asarray(self._g_fn(w, p)).ravel())))
        p_used = self.cycle_parameters(p, w)
        for j, i in enumerate(self.free_idx):
            p_used[i] = float(Z.ravel()[j]) * self.free_scale[j]
        # points in time order: interval start, then its collocation points
        tb = np.concatenate([[0.0], np.cumsum(durations)])
        starts, _ = self.mesh_times(durations)
        q_int = np.asarray(self._q(w, p)).T  # (K, nq): integral over each interval
        ts, xs, us, qs = [], [], [], []
        q_acc = np.zeros(q_int.shape[1])
        for k in range(self.K):
            j = self.phase_of[k]
            h = durations[j] * self.fractions[k]
            t_k = starts[k]
            ts.append(t_k)
            xs.append(X[:, k])
            us.append(self.schedule.modes[j])
            qs.append(q_acc.copy())
            for r in range(1, self.degree + 1):
                if self.scheme == "radau" and r == self.degree:
                    continue  # equals the next interval start
                ts.append(t_k + self.tau[r] * h)
                xs.append(XC[:, k * self.degree + r - 1])
                us.append(self.schedule.modes[j])
                qs.append(q_acc + self.tau[r] * q_int[k])  # for plotting only
            q_acc = q_acc + q_int[k]
        ts.append(tb[-1])
        xs.append(X[:, self.K])
        us.append(self.schedule.modes[-1])
        qs.append(q_acc.copy())
        success = converged and defect < 1e-6
        return CollocationSolution(
            success=success, status=status, iterations=iterations, wall_time_s=wall, solver=solver_name,
            durations=durations, t=np.array(ts), x=np.array(xs), u=np.array(us), q=np.array(qs),
            x0=X[:, 0].copy(), max_defect=defect, p=p_used, w=w, lam_g=lam_g,
            mesh=dict(self.mesh), free_values={path: float(p_used[i]) for path, i in zip(self.free, self.free_idx)},
            objective=objective_value, p_nlp=self.cycle_parameters(p, w),
        )
