"""The linearised cycle map of a collocation problem: monodromy matrix and Floquet multipliers.

:class:`CycleLinearisation` is a base class of
:class:`~flpee_opt.periodic.collocation.CollocationProblem`: by implicit differentiation of the
collocation equations with the start state held fixed (one condensed solve, ``CondensedNewton``), it
gives the linearised Poincare map of the discretised cycle, switching times included.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sps

if TYPE_CHECKING:
    from .collocation import CollocationSolution


class CycleLinearisation:
    """Monodromy and Floquet multipliers of a collocation problem (module docstring)."""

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
