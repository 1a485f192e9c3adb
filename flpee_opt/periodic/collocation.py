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

Without design variables the system is square: it is solved by damped Newton with the exact sparse
Jacobian (assembled from the mapped per-point derivatives df/dx and the constant linear relations; each
linear system condensed onto the interval-start states and durations, then SuperLU), and by IPOPT (zero
objective) if Newton fails.  With design variables and an objective IPOPT solves the NLP.  The NLP is
built once per schedule and mesh and reused for new parameter values (continuation) and new guesses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from ..model import Engine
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


class CollocationProblem:
    """NLP of the periodic cycle for one schedule and mesh (built once, solved many times)."""

    STALL_STEP = 1.0 / 64.0  # a damped Newton step shorter than this makes no real progress
    STALL_ITERATIONS = 3  # consecutive short steps after which Newton gives up (``solve_newton``)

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
        p_used = ca.vertcat(*entries)

        U = np.concatenate([np.tile(schedule.modes[phase_of[k]][:, None], (1, degree)) for k in range(K)], axis=1)
        self.U = U
        self._U_dm = ca.DM(U)
        # interval k of phase j spans the fractions phi(i/N_j)..phi((i+1)/N_j) of T_j, phi(s) = s^grading:
        # short intervals right after each switch, where the gas spaces equalise quickly
        fractions = []
        for j in range(M):
            edges = np.linspace(0.0, 1.0, counts[j] + 1) ** grading
            fractions += list(np.diff(edges))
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

    # --- Newton on the square system -------------------------------------------------------------------
    def _newton_setup(self, engine: Engine, S: np.ndarray, A0: sps.csr_matrix, A1: sps.csr_matrix,
                      D1: sps.csr_matrix, D0: float, g_end: list, w, P) -> None:
        """Pieces of the exact constraint Jacobian dg/dw: a constant sparse part (the linear collocation,
        continuity and periodicity relations) plus the state-dependent blocks -h_i df/dx at every collocation
        point, -f_i dh_i/dtheta, and the phase-end rows (small CasADi function).  ``jacobian`` assembles it;
        tests check it against CasADi's automatic derivative of the same g."""

        nx, K, d, M = self.nx, self.K, self.degree, self.schedule.n_phases
        n_pts = K * d
        xs, us, ps = ca.SX.sym("x", nx), ca.SX.sym("u", engine.u.numel()), ca.SX.sym("p", engine.p.numel())
        f = engine.rhs(xs, us, ps)
        jac = ca.jacobian(f, xs)
        # the Jacobian's nonzeros as a dense column (column-major order of its sparsity): the mapped output
        # is then a dense matrix, cheap to hand to numpy
        point = ca.Function("point", [xs, us, ps], [f, ca.vertcat(*jac.nonzeros())])
        self._point_map = point.map(n_pts)
        rows_b, cols_b = jac.sparsity().get_triplet()
        rows_b, cols_b = np.asarray(rows_b), np.asarray(cols_b)
        nnz_b = rows_b.size
        i_pts = np.repeat(np.arange(n_pts), nnz_b)
        n_X = nx * (K + 1)
        self._jf_rows = i_pts * nx + np.tile(rows_b, n_pts)
        self._jf_cols = n_X + i_pts * nx + np.tile(cols_b, n_pts)
        k_of_point = np.repeat(np.arange(K), d)
        j_of_point = self.phase_of[k_of_point]
        self._h_factor = self.T_ref * S[k_of_point, j_of_point]  # dh_i/dtheta_j of the point's interval
        self._phase_of_point = j_of_point
        theta0 = n_X + nx * n_pts
        self._th_rows = (np.arange(n_pts)[:, None] * nx + np.arange(nx)[None, :]).ravel()
        self._th_cols = np.repeat(theta0 + j_of_point, nx)

        def kron_eye(A: sps.csr_matrix) -> sps.csr_matrix:  # vec(X A) = (A^T kron I) vec(X)
            return sps.kron(A.T, sps.identity(nx), format="csr")

        n_coll, n_cont = nx * n_pts, nx * K
        eye_K = sps.identity(nx * K, format="csr")
        shift = sps.hstack([sps.csr_matrix((nx * K, nx)), eye_K])
        first = sps.hstack([eye_K, sps.csr_matrix((nx * K, nx))])
        blocks = [
            [sps.hstack([kron_eye(A0), sps.csr_matrix((n_coll, nx))]), kron_eye(A1), None],
            [shift - D0 * first, -kron_eye(D1), None],
            [sps.csr_matrix((M, n_X)), None, sps.csr_matrix((M, M))],
            [sps.hstack([-sps.identity(nx), sps.csr_matrix((nx, nx * (K - 1))), sps.identity(nx)]), None, None],
        ]
        self._J_const = sps.bmat(blocks, format="csr", dtype=float)
        assert self._J_const.shape == (self.n_g, self.n_w - len(self.free_idx))
        self._end_row0 = n_coll + n_cont
        end_expr = ca.vertcat(*g_end)
        end_jac = ca.jacobian(end_expr, w)
        self._end_fn = ca.Function("end", [w, P], [end_expr, end_jac])
        # the residual in numpy from the same constant matrices (``residual`` is the CasADi reference)
        self._A0_T, self._A1_T, self._D1_T = (A.T.tocsr() for A in (A0, A1, D1))
        self._D0 = D0
        # the Jacobian's fixed sparsity pattern (CSC): constant part and variable triplets, duplicates summed
        if self.free_idx:
            return
        const = self._J_const.tocoo()
        end_rows, end_cols = (np.asarray(a) for a in end_jac.sparsity().get_triplet())
        rows = np.concatenate([const.row, self._jf_rows, self._th_rows, self._end_row0 + end_rows])
        cols = np.concatenate([const.col, self._jf_cols, self._th_cols, end_cols])
        n_rows, n_cols = self._J_const.shape
        keys, where = np.unique(cols.astype(np.int64) * n_rows + rows, return_inverse=True)
        self._J_shape = (n_rows, n_cols)
        self._J_indices = (keys % n_rows).astype(np.int32)
        self._J_indptr = np.concatenate([[0], np.cumsum(np.bincount(keys // n_rows, minlength=n_cols))]).astype(np.int32)
        self._J_nnz = keys.size
        self._J_where_var = where[const.nnz:]
        self._J_data_const = np.bincount(where[:const.nnz], weights=const.data, minlength=keys.size)
        self._condensing = self._condensing_plan()

    def _evaluate(self, w: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residual g(w, p) and the nonzeros of dg/dw on the fixed pattern (``_J_indices``, ``_J_indptr``),
        from one mapped evaluation of f and df/dx at the collocation points (square problems)."""
        nx, K, d = self.nx, self.K, self.degree
        n_X, n_C = nx * (K + 1), nx * K * d
        X = w[:n_X].reshape(K + 1, nx).T
        XC = w[n_X:n_X + n_C].reshape(K * d, nx).T
        theta = w[n_X + n_C:n_X + n_C + self.schedule.n_phases]
        F, JF = self._point_map(XC, self._U_dm, p)
        F = np.asarray(F)
        h_points = self._h_factor * theta[self._phase_of_point]  # interval length at every point
        X_starts = X[:, :K]
        g_coll = (self._A0_T @ X_starts.T).T + (self._A1_T @ XC.T).T - F * h_points[None, :]
        g_cont = X[:, 1:] - self._D0 * X_starts - (self._D1_T @ XC.T).T
        g_end, J_end = self._end_fn(w, p)
        g = np.concatenate([g_coll.ravel(order="F"), g_cont.ravel(order="F"), np.asarray(g_end).ravel(),
                            X[:, K] - X[:, 0]])
        jf = np.asarray(JF).ravel(order="F")
        vals = np.concatenate([-np.repeat(h_points, jf.size // h_points.size) * jf,
                               -(F * self._h_factor[None, :]).ravel(order="F"), np.asarray(J_end.nonzeros())])
        data = self._J_data_const + np.bincount(self._J_where_var, weights=vals, minlength=self._J_nnz)
        return g, data

    def _csc(self, data: np.ndarray) -> sps.csc_matrix:
        return sps.csc_matrix((data, self._J_indices, self._J_indptr), shape=self._J_shape)

    def jacobian(self, w: np.ndarray, p: np.ndarray):
        """Exact dg/dw at (w, p) as a scipy CSC matrix (square problems: no design variables)."""
        if self.free_idx:
            raise ValueError("the assembled Jacobian is for square problems (no free parameters)")
        return self._csc(self._evaluate(np.asarray(w, dtype=float).ravel(), p)[1])

    def _condensing_plan(self) -> dict[str, Any] | None:
        """Index maps that condense the Newton system onto the interval-start states and the durations.

        The unknowns of interval k at its collocation points, XC_k (nx d of them), appear only in the
        collocation equations of interval k (block B_k, with X_k and theta_j(k) as the other unknowns:
        block E_k) and in its continuity equation (block G_k).  Eliminating them,

            XC_k = B_k^-1 (b_k - E_k [X_k; theta_j]),

        leaves the system of the continuity, phase-end and periodicity equations in (X, theta),
        S = R - sum_k G_k B_k^-1 E_k, of size nx (K+1) + M instead of nx (K+1) + nx K d + M: batched dense
        algebra on the K blocks plus one small sparse LU.  Returns None if the pattern does not have this
        structure (the full sparse LU is used then)."""
        nx, K, d = self.nx, self.K, self.degree
        nd, n_X, n_C = nx * d, nx * (K + 1), nx * K * d
        rr = self._J_indices.astype(np.int64)
        cc = np.repeat(np.arange(self._J_shape[1], dtype=np.int64), np.diff(self._J_indptr))
        c_row, c_col = rr < n_C, (cc >= n_X) & (cc < n_X + n_C)
        # B: collocation rows x collocation unknowns, block diagonal
        sel_B = np.flatnonzero(c_row & c_col)
        if np.any(rr[sel_B] // nd != (cc[sel_B] - n_X) // nd):
            return None
        pos_B = (rr[sel_B] // nd) * nd * nd + (rr[sel_B] % nd) * nd + (cc[sel_B] - n_X) % nd
        # E: collocation rows x (X_k, theta_j(k)) -> (K, nd, nx + 1)
        sel_E = np.flatnonzero(c_row & ~c_col)
        kE, cE = rr[sel_E] // nd, cc[sel_E]
        in_X = cE < n_X
        col_E = np.where(in_X, cE - kE * nx, nx)
        if np.any(in_X & ((col_E < 0) | (col_E >= nx))) or np.any(~in_X & (cE - n_X - n_C != self.phase_of[kE])):
            return None
        pos_E = kE * nd * (nx + 1) + (rr[sel_E] % nd) * (nx + 1) + col_E
        # G: continuity rows x collocation unknowns -> (K, nx, nd); no other equation has collocation unknowns
        sel_G = np.flatnonzero(~c_row & c_col)
        rG = rr[sel_G] - n_C
        if np.any(rG >= nx * K) or np.any(rG // nx != (cc[sel_G] - n_X) // nd):
            return None
        pos_G = (rG // nx) * nx * nd + (rG % nx) * nd + (cc[sel_G] - n_X) % nd
        # S = R - sum_k G_k B_k^-1 E_k on the union pattern of R and the (continuity k) x (X_k, theta_j) blocks
        n_R = self._J_shape[0] - n_C
        sel_R = np.flatnonzero(~c_row & ~c_col)
        r_cols = np.where(cc < n_X, cc, cc - n_C)  # column in (X, theta)
        ks = np.arange(K)
        blk_rows = (ks[:, None, None] * nx + np.arange(nx)[None, :, None]).repeat(nx + 1, axis=2)
        blk_cols = np.concatenate([(ks[:, None] * nx + np.arange(nx)[None, :]),
                                   (n_X + self.phase_of)[:, None]], axis=1)[:, None, :].repeat(nx, axis=1)
        rows = np.concatenate([rr[sel_R] - n_C, blk_rows.ravel()])
        cols = np.concatenate([r_cols[sel_R], blk_cols.ravel()])
        keys, where = np.unique(cols * n_R + rows, return_inverse=True)
        return {
            "sel_B": sel_B, "pos_B": pos_B, "sel_E": sel_E, "pos_E": pos_E, "sel_G": sel_G, "pos_G": pos_G,
            "sel_R": sel_R, "where_R": where[:sel_R.size], "where_blk": where[sel_R.size:], "nnz_S": keys.size,
            "S_indices": (keys % n_R).astype(np.int32),
            "S_indptr": np.concatenate([[0], np.cumsum(np.bincount(keys // n_R, minlength=n_R))]).astype(np.int32),
            "n_R": n_R, "col_X": ks[:, None] * nx + np.arange(nx)[None, :], "col_theta": n_X + self.phase_of,
        }

    def _condensed_solve(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solution of J x = rhs for the Jacobian with nonzeros ``data``, by condensing (see
        ``_condensing_plan``); ``rhs`` has one or several columns.  One batched LU of the K collocation
        blocks gives both W = B^-1 E and B^-1 rhs_C."""
        plan = self._condensing
        nx, K, d = self.nx, self.K, self.degree
        nd, n_X, n_C = nx * d, nx * (K + 1), nx * K * d
        B = np.zeros(K * nd * nd)
        B[plan["pos_B"]] = data[plan["sel_B"]]
        E = np.zeros(K * nd * (nx + 1))
        E[plan["pos_E"]] = data[plan["sel_E"]]
        G = np.zeros(K * nx * nd)
        G[plan["pos_G"]] = data[plan["sel_G"]]
        B, E, G = B.reshape(K, nd, nd), E.reshape(K, nd, nx + 1), G.reshape(K, nx, nd)
        rhs = np.asarray(rhs, dtype=float)
        b2 = rhs.reshape(rhs.shape[0], -1)
        try:
            BE = np.linalg.solve(B, np.concatenate([E, b2[:n_C].reshape(K, nd, -1)], axis=2))
        except np.linalg.LinAlgError as exc:
            raise RuntimeError(f"singular collocation block: {exc}") from exc
        W, y = BE[:, :, : nx + 1], BE[:, :, nx + 1:]  # -d XC_k / d (X_k, theta_j); B^-1 rhs_C
        S_data = np.bincount(plan["where_R"], weights=data[plan["sel_R"]], minlength=plan["nnz_S"])
        S_data -= np.bincount(plan["where_blk"], weights=(G @ W).ravel(), minlength=plan["nnz_S"])
        n_R = plan["n_R"]
        S = sps.csc_matrix((S_data, plan["S_indices"], plan["S_indptr"]), shape=(n_R, n_R))
        r = b2[n_C:].copy()
        r[: nx * K] -= (G @ y).reshape(nx * K, -1)
        x_R = self._factor(S, "S")(r)
        z = np.concatenate([x_R[plan["col_X"]], x_R[plan["col_theta"]][:, None, :]], axis=1)  # (K, nx + 1, m)
        x_C = (y - W @ z).reshape(n_C, -1)
        x = np.concatenate([x_R[:n_X], x_C, x_R[n_X:]])
        return x.reshape(rhs.shape)

    def _solve_jacobian(self, data: np.ndarray, rhs: np.ndarray) -> np.ndarray:
        """Solution of J x = rhs for the Jacobian with nonzeros ``data``: by condensing when the pattern
        allows it, else by the sparse LU of the whole Jacobian (``_factor``)."""
        if self._condensing is not None:
            return self._condensed_solve(data, rhs)
        return self._factor(self._csc(data), "J")(rhs)

    def residual(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The constraint vector g(w, p) of the NLP."""
        return np.asarray(self._g_fn(w, p)).ravel()

    def _factor(self, A, key: str):
        """Sparse LU (SuperLU) of ``A``; returns its solve function.  The fill-reducing column order
        (COLAMD) of the first factorisation of each ``key`` is kept and reused: the sparsity pattern is
        fixed by the mesh, and the ordering is about a third of the cost of a factorisation."""

        order = self._column_orders.get(key)
        if order is None:
            lu = spla.splu(A.tocsc())
            self._column_orders[key] = np.argsort(lu.perm_c)
            return lu.solve
        lu = spla.splu(A[:, order].tocsc(), permc_spec="NATURAL")

        def solve(b: np.ndarray) -> np.ndarray:
            y = lu.solve(b)
            x = np.empty_like(y)
            x[order] = y  # column i of A[:, order] is column order[i] of A
            return x

        return solve

    def solve_newton(self, p: np.ndarray, w0: np.ndarray, max_iter: int = 15, tol: float = 1e-10,
                     ) -> tuple[np.ndarray, str, int, bool]:
        """Damped Newton on the square system g(w) = 0 with the assembled sparse Jacobian (``_solve_jacobian``).

        A step that would take a mass, a temperature or a phase duration through its bound is bent to halve
        the distance to the bound (projection); the step is halved until |g|_2^2 decreases by the Armijo
        condition (at most 20 halvings).  Converged when max|g| <= tol, or when max|g| <= 100 tol stops
        falling (round-off floor of the LU solve).  Stalled (a failure) after ``STALL_ITERATIONS``
        consecutive steps shorter than ``STALL_STEP``: the guess lies outside Newton's region of
        convergence (typically: no cycle with this schedule), and further halved steps only cost time.
        Returns (w, status, iterations, converged); the status names the reason of a failure.
        """

        w = np.asarray(w0, dtype=float).copy()
        p = np.asarray(p, dtype=float)
        g, data = self._evaluate(w, p)
        merit = float(g @ g)  # the Newton step is a descent direction of |g|_2^2 (Armijo line search)
        norm = float(np.max(np.abs(g)))
        lb = self.lbx[: w.size]
        bounded = np.isfinite(lb)
        short_steps = 0
        for it in range(max_iter):
            if norm <= tol:
                return w, "Newton_Converged", it, True
            try:
                dw = self._solve_jacobian(data, -g)
            except RuntimeError as exc:
                return w, f"Newton_Singular_Jacobian ({exc})", it, False
            if not np.all(np.isfinite(dw)):
                return w, "Newton_Nonfinite_Step", it, False
            alpha = 1.0
            for _ in range(21):
                # a step beyond a bound (a phase duration or a mass through zero) is bent to halve the
                # distance to that bound instead of cutting the whole step (which would stall Newton)
                w_try = w + alpha * dw
                w_try[bounded] = np.maximum(w_try[bounded], lb[bounded] + 0.5 * (w[bounded] - lb[bounded]))
                g_try, data_try = self._evaluate(w_try, p)
                merit_try = float(g_try @ g_try)
                if np.isfinite(merit_try) and merit_try <= (1.0 - 2e-4 * alpha) * merit:
                    break
                alpha *= 0.5
            else:
                if norm <= 1e3 * tol:  # round-off floor reached
                    return w, "Newton_Converged", it, True
                return w, f"Newton_Line_Search_Failed (max|g| {norm:.2e})", it, False
            previous = norm
            w, g, data, merit = w_try, g_try, data_try, merit_try
            norm = float(np.max(np.abs(g)))
            short_steps = short_steps + 1 if alpha < self.STALL_STEP else 0
            if short_steps >= self.STALL_ITERATIONS and norm > 100.0 * tol:
                return w, f"Newton_Stalled (max|g| {norm:.2e}, {short_steps} steps shorter than {self.STALL_STEP:g})", \
                    it + 1, False
            if norm <= 100.0 * tol and norm > 0.5 * previous:
                # no longer quadratic near 1e-10: the round-off floor of the LU solve (ill-conditioned
                # Jacobian, e.g. symmetric columns reaching their dead centres together)
                return w, f"Newton_Converged (round-off floor, max|g| {norm:.1e})", it + 1, True
            if self.verbose:
                print(f"Newton {it + 1:3d}: max|g| {norm:.3e}, step {alpha:.3g}, max|dw| {np.max(np.abs(dw)):.3e}")
        if norm <= tol:
            return w, "Newton_Converged", max_iter, True
        if norm <= 100.0 * tol:  # oscillating at the round-off floor of the LU solve
            return w, f"Newton_Converged (round-off floor, max|g| {norm:.1e})", max_iter, True
        return w, f"Newton_Maximum_Iterations (max|g| {norm:.2e})", max_iter, False

    def floquet(self, sol: CollocationSolution) -> tuple[np.ndarray, np.ndarray]:
        """Monodromy matrix and Floquet multipliers of a solved cycle, from the collocation equations.

        With the start state x_0 held fixed, the collocation, continuity and phase-end equations
        G(z; x_0) = 0 (all but periodicity) define the discrete flow through the schedule, z being every
        other unknown (states on the mesh, phase durations).  The implicit-function theorem gives

            dz/dx_0 = -(dG/dz)^-1 dG/dx_0,      M = dX_K/dx_0 = rows of dz/dx_0 at the cycle end,

        the linearised Poincare map of the discretised cycle (the switching times move with x_0 through the
        phase-end equations, so the saltation at every switch is included).  Its eigenvalues converge to the
        Floquet multipliers as the mesh is refined; one is ~0 (the direction along the flow, removed by the
        section).  Same construction as ``CycleShooting.floquet`` on the exact flow; here it costs one
        sparse LU of the constraint Jacobian (``jacobian``; IPOPT's for design problems).  Design variables
        are held fixed.
        """
        monodromy = self._monodromy_full_jacobian(sol) if not self.free_idx else None
        if monodromy is None:
            monodromy = self.monodromy(sol.w, sol.p_nlp)
        return monodromy, np.linalg.eigvals(monodromy)

    def _monodromy_full_jacobian(self, sol: CollocationSolution) -> np.ndarray | None:
        """M from the full Jacobian J at the solution (``_solve_jacobian``): with w = (x_0, z) and the
        periodicity rows X_K - x_0 last, the solution A of J A = [0; I] has (M - I)^-1 as its first nx rows,
        so M = I + (A[:nx])^-1.  None if M - I is singular (a multiplier at 1).  A fresh Jacobian, not
        Newton's last one: the right-hand side has kinks on the section (v = 0), so a Jacobian 1e-9 away may
        differ by O(1) there."""
        if sol.p_nlp is None:
            return None
        _, data = self._evaluate(np.asarray(sol.w, dtype=float), np.asarray(sol.p_nlp, dtype=float))
        nx = self.nx
        rhs = np.zeros((self.n_g, nx))
        rhs[self.n_g - nx:, :] = np.eye(nx)
        try:
            A = self._solve_jacobian(data, rhs)[:nx, :]
            return np.eye(nx) + np.linalg.inv(A)
        except (np.linalg.LinAlgError, RuntimeError):
            return None

    def monodromy(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dX_K/dx_0 of the discretised flow through the schedule at the trajectory ``w`` (see ``floquet``);
        ``w`` need not be periodic (the linearised Poincare map of a trajectory near the cycle)."""

        if self.free_idx:
            J = self.solver.get_function("nlp_jac_g")(w, p)[-1]
            J = J.tocsc() if hasattr(J, "tocsc") else sps.csc_matrix(J)
        else:
            J = self.jacobian(w, p)
        nx, K = self.nx, self.K
        n_z_free = len(self.free_idx)
        rows = np.arange(self.n_g - nx)  # every equation but periodicity (the last nx)
        Jr = J[rows, :]
        Jz = Jr[:, nx:self.n_w - n_z_free].tocsc()
        Jx0 = Jr[:, :nx].toarray()
        try:
            dz = -self._factor(Jz, "Jz")(Jx0)
        except RuntimeError as exc:  # singular: e.g. an event condition that does not depend on the state
            raise RuntimeError(f"collocation Jacobian is singular, no monodromy matrix: {exc}") from exc
        end = np.arange(nx * K, nx * (K + 1)) - nx  # X[:, K] in z (z starts after x_0)
        return dz[end, :]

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
        """Initial guess: the exact trajectory from ``x0`` through the schedule, integrated interval by
        interval (one CVODES call per interval, output at its collocation points and its end)."""
        d, nx = self.degree, self.nx
        grid = np.array(self.tau[1:], dtype=float)
        if grid[-1] < 1.0 - 1e-12:  # Gauss-Legendre: the interval end is not a collocation point
            grid = np.append(grid, 1.0)
        starts, _ = self.mesh_times(durations)
        Xg = np.zeros((nx, self.K + 1))
        XCg = np.zeros((nx, self.K * d))
        y = np.concatenate([x0, np.zeros(simulator.nq)])
        Xg[:, 0] = x0
        for k in range(self.K):
            j = self.phase_of[k]
            h = durations[j] * self.fractions[k]
            ys = simulator.advance_on_grid(y, self.schedule.modes[j], h, starts[k], grid)
            XCg[:, k * d:(k + 1) * d] = ys[:d, :nx].T
            y = ys[-1]
            Xg[:, k + 1] = y[:nx]
        return self._pack(Xg, XCg, durations, p)

    def guess_from_trajectory(self, times: np.ndarray, states: np.ndarray, durations: np.ndarray,
                              p: np.ndarray) -> np.ndarray:
        """Initial guess from a trajectory (times from the cycle start, scaled states), phase durations."""
        pts_x, pts_c = self.mesh_times(durations)

        def interp(ts):
            return np.array([np.interp(ts, times, states[:, i]) for i in range(self.nx)])

        Xg, XCg = interp(np.array(pts_x)), interp(np.array(pts_c))
        return self._pack(Xg, XCg, durations, p)

    def solve(self, p: np.ndarray, w0: np.ndarray, lam_g0: np.ndarray | None = None,
              method: str = "auto") -> CollocationSolution:
        """Solve for the cycle from the guess ``w0``.

        ``method``: 'newton' (square problems: damped Newton with the exact sparse Jacobian), 'ipopt', or
        'auto' (Newton for square problems, IPOPT if Newton fails or for design problems).  The result's
        ``status`` names the solver that produced it and, after a fallback, why Newton failed.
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
            w, status, iterations, ok = self.solve_newton(p, w0)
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
        p_used = p.copy()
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
            objective=objective_value, p_nlp=np.asarray(p, dtype=float).copy(),
        )
