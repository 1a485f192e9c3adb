"""Damped Newton on the square collocation system, with the exact sparse Jacobian, condensed per interval.

:class:`CondensedNewton` is the solver part of :class:`~flpee_opt.periodic.collocation.CollocationProblem`
(a base class of it): it works on the arrays the transcription builds (``nx``, ``K``, ``degree``,
``schedule``, ``phase_of``, ``T_ref``, ``free_idx``, ``n_g``, ``n_w``, ``lbx``, ``_U_dm``, ``_g_fn``,
``_column_orders``, ``verbose``) and adds the residual/Jacobian evaluation on a fixed sparsity pattern
(``_newton_setup``, ``_evaluate``), the condensed linear solve (the collocation unknowns of every interval
eliminated by batched dense solves, then one sparse LU) and the damped Newton iteration
(``solve_newton``).  A design NLP that extends the transcription inherits it unchanged.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from ..model import Engine


class CondensedNewton:
    """The square solve of a collocation problem (module docstring)."""

    STALL_STEP = 1.0 / 64.0  # a damped Newton step shorter than this makes no real progress
    STALL_ITERATIONS = 3  # consecutive short steps after which Newton gives up (``solve_newton``)
    RESTART_ABOVE = 1e-3  # max|g| after the first step above which Newton restarts (``solve_newton``)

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
        self._f_map = ca.Function("point_f", [xs, us, ps], [f]).map(n_pts)  # residual only (line search)
        # df/d(frequency) of the laws tied to the cycle (summed over the tied parameters, all 1/period): the
        # column of the tie in the exact Jacobian (``_tie_column``)
        tied = list(getattr(self, "tied_idx", []))
        self._fp_map = ca.Function("point_fp", [xs, us, ps], [ca.mtimes(ca.jacobian(f, ca.vertcat(
            *[ps[i] for i in tied])), ca.DM.ones(len(tied)))]).map(n_pts) if tied else None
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
        self._end_g = ca.Function("end_g", [w, P], [end_expr])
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

    def _evaluate(self, w: np.ndarray, p: np.ndarray, jacobian: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual g(w, p) and the nonzeros of dg/dw on the fixed pattern (``_J_indices``, ``_J_indptr``),
        from one mapped evaluation of f and df/dx at the collocation points (square problems); with
        ``jacobian=False`` the residual alone (f only: a rejected line-search trial needs no Jacobian)."""
        nx, K, d = self.nx, self.K, self.degree
        n_X, n_C = nx * (K + 1), nx * K * d
        X = w[:n_X].reshape(K + 1, nx).T
        XC = w[n_X:n_X + n_C].reshape(K * d, nx).T
        theta = w[n_X + n_C:n_X + n_C + self.schedule.n_phases]
        if jacobian:
            F, JF = self._point_map(XC, self._U_dm, p)
        else:
            F = self._f_map(XC, self._U_dm, p)
        F = np.asarray(F)
        h_points = self._h_factor * theta[self._phase_of_point]  # interval length at every point
        X_starts = X[:, :K]
        g_coll = (self._A0_T @ X_starts.T).T + (self._A1_T @ XC.T).T - F * h_points[None, :]
        g_cont = X[:, 1:] - self._D0 * X_starts - (self._D1_T @ XC.T).T
        if jacobian:
            g_end, J_end = self._end_fn(w, p)
        else:
            g_end = self._end_g(w, p)
        g = np.concatenate([g_coll.ravel(order="F"), g_cont.ravel(order="F"), np.asarray(g_end).ravel(),
                            X[:, K] - X[:, 0]])
        if not jacobian:
            return g, None
        jf = np.asarray(JF).ravel(order="F")
        vals = np.concatenate([-np.repeat(h_points, jf.size // h_points.size) * jf,
                               -(F * self._h_factor[None, :]).ravel(order="F"), np.asarray(J_end.nonzeros())])
        data = self._J_data_const + np.bincount(self._J_where_var, weights=vals, minlength=self._J_nnz)
        return g, data

    def _tie_column(self, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """dg/d(frequency) at (w, p) for the frequencies tied to the cycle: the collocation rows -h_i df/df_w
        at every point (the phase-end rows see the tie through their own 1/period expression, already in
        Newton's Jacobian; continuity and periodicity do not depend on it)."""
        nx, K, d = self.nx, self.K, self.degree
        n_X, n_C = nx * (K + 1), nx * K * d
        XC = w[n_X:n_X + n_C].reshape(K * d, nx).T
        theta = w[n_X + n_C:n_X + n_C + self.schedule.n_phases]
        FP = np.asarray(self._fp_map(XC, self._U_dm, p))
        u = np.zeros(self.n_g)
        u[:n_C] = (-FP * (self._h_factor * theta[self._phase_of_point])[None, :]).ravel(order="F")
        return u

    def cycle_parameters(self, p: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``p`` with the tied frequencies (``tied_idx``: frequency_source 'cycle') set to 1/period of ``w``."""
        p = np.array(p, dtype=float)
        if self.tied_idx:
            n = self.nx * (self.K + 1 + self.K * self.degree)
            period = self.T_ref * float(np.sum(np.asarray(w, dtype=float)[n:n + self.schedule.n_phases]))
            p[self.tied_idx] = 1.0 / period
        return p

    def solve_tied(self, data: np.ndarray, rhs: np.ndarray, w: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Solve dg/dw x = rhs with the tie's derivative: Newton's Jacobian (nonzeros ``data``) holds the
        parameters, so with tied frequencies the exact dg/dw is J + u v^T, v = d(1/T)/dw (-T_ref/T^2 on every
        theta), u = dg/d(frequency) (``_tie_column``): Sherman-Morrison on one solve with J of ``rhs`` and
        u together.  Without tied frequencies it is ``_solve_jacobian``.  Newton on a problem with tied
        frequencies steps with it (``solve_newton(..., tied=True)``), and so do the sensitivities; the Floquet
        multipliers keep J (the frequency held at 1/T, as in time-stepping with that declared frequency)."""
        if not self.tied_idx:
            return self._solve_jacobian(data, rhs)
        w = np.asarray(w, dtype=float)
        rhs = np.asarray(rhs, dtype=float)
        n = self.nx * (self.K + 1 + self.K * self.degree)
        cols = n + np.arange(self.schedule.n_phases)
        period = self.T_ref * float(np.sum(w[cols]))
        v = np.zeros(self.n_w)
        v[cols] = -self.T_ref / period**2
        both = self._solve_jacobian(data, np.column_stack([rhs.reshape(rhs.shape[0], -1), self._tie_column(w, p)]))
        y, z = both[:, :-1], both[:, -1]
        y = y - np.outer(z, v @ y) / (1.0 + v @ z)
        return y.reshape(rhs.shape)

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
                     tied: bool = False, restart: Callable[[np.ndarray], np.ndarray | None] | None = None
                     ) -> tuple[np.ndarray, str, int, bool]:
        """Damped Newton on the square system g(w) = 0 with the assembled sparse Jacobian (``_solve_jacobian``).
        With ``tied`` (frequencies tied to the cycle, ``tied_idx``), g is evaluated at the parameters of w's
        own period (``cycle_parameters``) and every step is solved with the tie's derivative (``solve_tied``):
        Newton on the tied system, quadratic as without the tie.

        A step that would take a mass, a temperature or a phase duration through its bound is bent to halve
        the distance to the bound (projection); the step is halved until |g|_2^2 decreases by the Armijo
        condition (at most 20 halvings).  Converged when max|g| <= tol, or when max|g| <= 100 tol stops
        falling (round-off floor of the LU solve).  Stalled (a failure) after ``STALL_ITERATIONS``
        consecutive steps shorter than ``STALL_STEP``: the guess lies outside Newton's region of
        convergence (typically: no cycle with this schedule), and further halved steps only cost time.
        ``restart(w)``: a new iterate made from ``w`` (the periodic solver's: the trajectory integrated again
        from w's start state and durations), taken after the first step when max|g| is still above
        ``RESTART_ABOVE`` (None keeps ``w``).  Returns (w, status, iterations, converged); the status names the
        reason of a failure, and says when Newton restarted.
        """

        w = np.asarray(w0, dtype=float).copy()
        p0 = np.asarray(p, dtype=float)
        tied = tied and bool(self.tied_idx)

        def at(w_: np.ndarray) -> np.ndarray:  # the parameters of the trajectory w_
            return self.cycle_parameters(p0, w_) if tied else p0

        p = at(w)
        g, data = self._evaluate(w, p)
        merit = float(g @ g)  # the Newton step is a descent direction of |g|_2^2 (Armijo line search)
        norm = float(np.max(np.abs(g)))
        lb = self.lbx[: w.size]
        bounded = np.isfinite(lb)
        short_steps = 0
        restarted = ""
        for it in range(max_iter):
            if norm <= tol:
                return w, "Newton_Converged" + restarted, it, True
            try:
                dw = self.solve_tied(data, -g, w, p) if tied else self._solve_jacobian(data, -g)
            except RuntimeError as exc:
                return w, f"Newton_Singular_Jacobian ({exc}){restarted}", it, False
            if not np.all(np.isfinite(dw)):
                return w, "Newton_Nonfinite_Step" + restarted, it, False
            alpha = 1.0
            for trial in range(21):
                # a step beyond a bound (a phase duration or a mass through zero) is bent to halve the
                # distance to that bound instead of cutting the whole step (which would stall Newton)
                w_try = w + alpha * dw
                w_try[bounded] = np.maximum(w_try[bounded], lb[bounded] + 0.5 * (w[bounded] - lb[bounded]))
                # the full step usually passes: evaluate its Jacobian with it; shortened trials residual first
                # (and the last iteration needs no Jacobian at all)
                p_try = at(w_try)
                last = it + 1 == max_iter
                g_try, data_try = self._evaluate(w_try, p_try, jacobian=trial == 0 and not last)
                merit_try = float(g_try @ g_try)
                if np.isfinite(merit_try) and merit_try <= (1.0 - 2e-4 * alpha) * merit:
                    if data_try is None and not last:
                        g_try, data_try = self._evaluate(w_try, p_try)
                    break
                alpha *= 0.5
            else:
                if norm <= 1e3 * tol:  # round-off floor reached
                    return w, "Newton_Converged" + restarted, it, True
                return w, f"Newton_Line_Search_Failed (max|g| {norm:.2e}){restarted}", it, False
            previous = norm
            w, p, g, data, merit = w_try, p_try, g_try, data_try, merit_try
            norm = float(np.max(np.abs(g)))
            if restart is not None and it == 0 and norm > self.RESTART_ABOVE and max_iter > 1:
                fresh = restart(w)
                if fresh is not None and np.all(np.isfinite(fresh)):
                    restarted = f" (restarted after the first step, at max|g| {norm:.1e})"
                    w = fresh
                    p = at(w)
                    g, data = self._evaluate(w, p)
                    merit, norm = float(g @ g), float(np.max(np.abs(g)))
            short_steps = short_steps + 1 if alpha < self.STALL_STEP else 0
            if short_steps >= self.STALL_ITERATIONS and norm > 100.0 * tol:
                return w, (f"Newton_Stalled (max|g| {norm:.2e}, {short_steps} steps shorter than "
                           f"{self.STALL_STEP:g}){restarted}"), it + 1, False
            if norm <= 100.0 * tol and norm > 0.5 * previous:
                # no longer quadratic near 1e-10: the round-off floor of the LU solve (ill-conditioned
                # Jacobian, e.g. symmetric columns reaching their dead centres together)
                return w, f"Newton_Converged (round-off floor, max|g| {norm:.1e}){restarted}", it + 1, True
            if self.verbose:
                print(f"Newton {it + 1:3d}: max|g| {norm:.3e}, step {alpha:.3g}, max|dw| {np.max(np.abs(dw)):.3e}")
        if norm <= tol:
            return w, "Newton_Converged" + restarted, max_iter, True
        if norm <= 100.0 * tol:  # oscillating at the round-off floor of the LU solve
            return w, f"Newton_Converged (round-off floor, max|g| {norm:.1e}){restarted}", max_iter, True
        return w, f"Newton_Maximum_Iterations (max|g| {norm:.2e}){restarted}", max_iter, False
