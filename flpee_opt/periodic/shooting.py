"""Newton shooting on the multi-phase cycle map, with exact integrator sensitivities, and Floquet analysis.

Unknowns z = (x_0, T_1..T_M): the scaled state at the cycle start and the phase durations.  With
Phi_j the exact flow of phase j (CVODES, modes u_j) and x_j = Phi_j(x_{j-1}, T_j), the residuals are

    C_j(x_0, T) = 0      the condition ending phase j (an event root or a delay, see ``schedule``)
    x_M - x_0  = 0      periodicity

Their Jacobian comes from CasADi's forward sensitivities of the integrator (no finite differences).  At
the solution the implicit-function theorem gives the linearised Poincare map on the section

    dP/dx_0 = dx_M/dx_0 - dx_M/dT (dC/dT)^-1 dC/dx_0,

which already contains the saltation of the vector field at every switch (the switching times move
with the state through C).  Its eigenvalues are the Floquet multipliers of the cycle; one of them is ~0
(the direction along the flow, removed by the section); the cycle is stable when all others lie inside
the unit circle.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..model import Engine
from .schedule import CycleSchedule


@dataclass
class ShootingSolution:
    success: bool
    message: str
    iterations: int
    wall_time_s: float
    x0: np.ndarray  # scaled state at the cycle start
    durations: np.ndarray
    residual: float
    multipliers: np.ndarray = field(default_factory=lambda: np.zeros(0))
    monodromy: np.ndarray | None = None

    @property
    def period(self) -> float:
        return float(np.sum(self.durations))

    @property
    def spectral_radius(self) -> float:
        return float(np.max(np.abs(self.multipliers))) if self.multipliers.size else float("nan")

    @property
    def stable(self) -> bool:
        return bool(self.multipliers.size) and self.spectral_radius < 1.0


class CycleShooting:
    """Residual and Jacobian of the multi-phase cycle map for one schedule (built once)."""

    def __init__(self, engine: Engine, schedule: CycleSchedule, rtol: float = 1e-10, atol: float = 1e-12,
                 verbose: bool = False) -> None:
        self.engine = engine
        self.verbose = verbose
        self.schedule = schedule
        nx = engine.x.numel()
        self.nx = nx
        M = schedule.n_phases
        self.M = M
        xs = ca.SX.sym("x", nx)
        tau = ca.SX.sym("tau")
        params = ca.vertcat(tau, engine.u, engine.p)
        dae = {"x": xs, "p": params, "ode": tau * engine.rhs(xs, engine.u, engine.p)}
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 100000, "disable_internal_warnings": True}
        self.flow = ca.integrator("phase_flow", "cvodes", dae, 0.0, 1.0, opts)

        X0 = ca.MX.sym("x0", nx)
        T = ca.MX.sym("T", M)
        P = ca.MX.sym("p", engine.p.numel())
        self.T_ref = schedule.period
        x = X0
        x_ends, durations = [], []
        for j in range(M):
            Tj = T[j] * self.T_ref
            x = self.flow(x0=x, p=ca.vertcat(Tj, ca.DM(schedule.modes[j]), P))["xf"]
            x_ends.append(x)
            durations.append(Tj)
        conditions = schedule.phase_end_conditions(engine, x_ends, durations, P, self.T_ref)
        residual = ca.vertcat(*conditions, x - X0)
        z = ca.vertcat(X0, T)
        self.F = ca.Function("cycle_residual", [z, P], [residual])
        self.J = ca.Function("cycle_jacobian", [z, P], [ca.jacobian(residual, z)])
        self.end_state = ca.Function("cycle_end", [z, P], [x])

    def solve(self, x0: np.ndarray, durations: np.ndarray, p: np.ndarray, tol: float = 1e-10,
              max_iter: int = 30) -> ShootingSolution:
        """Damped Newton from (x0, durations); returns the cycle and its Floquet multipliers."""
        t0 = time.perf_counter()
        z = np.concatenate([x0, np.asarray(durations) / self.T_ref])
        message = "maximum iterations reached"
        success = False
        res = np.asarray(self.F(z, p)).ravel()
        norm = float(np.max(np.abs(res)))
        it = 0
        J = None
        for it in range(1, max_iter + 1):
            J = np.asarray(self.J(z, p))
            try:
                step = np.linalg.solve(J, -res)
            except np.linalg.LinAlgError:
                message = "singular Jacobian of the cycle map"
                break
            alpha = 1.0
            while alpha > 1e-4:
                z_try = z + alpha * step
                if np.all(z_try[self.nx:] > 0):
                    try:
                        res_try = np.asarray(self.F(z_try, p)).ravel()
                    except RuntimeError:
                        res_try = None
                    if res_try is not None and np.all(np.isfinite(res_try)):
                        norm_try = float(np.max(np.abs(res_try)))
                        if norm_try < (1.0 - 0.5 * alpha) * norm or norm_try < tol:
                            break
                alpha *= 0.5
            else:
                message = f"line search failed at residual {norm:.2e}"
                break
            z, res, norm = z_try, res_try, norm_try
            J = None
            if self.verbose:
                print(f"shooting {it}: residual {norm:.3e}, step {alpha:g}")
            if norm < tol:
                success, message = True, f"converged, residual {norm:.1e}"
                break
        sol = ShootingSolution(success=success, message=message, iterations=it,
                               wall_time_s=time.perf_counter() - t0, x0=z[: self.nx].copy(),
                               durations=z[self.nx:] * self.T_ref, residual=norm)
        if success:
            sol.monodromy, sol.multipliers = self.floquet(z, p)
        return sol

    def floquet(self, z: np.ndarray, p: np.ndarray, J: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Linearised Poincare map and its non-trivial eigenvalues (Floquet multipliers), by modulus."""
        J = np.asarray(self.J(z, p)) if J is None else J
        M, n = self.M, self.nx
        dC_dx, dC_dT = J[:M, :n], J[:M, n:]
        dxM_dx = J[M:, :n] + np.eye(n)
        dxM_dT = J[M:, n:]
        P = dxM_dx - dxM_dT @ np.linalg.solve(dC_dT, dC_dx)
        eig = np.linalg.eigvals(P)
        order = np.argsort(-np.abs(eig))
        eig = eig[order]
        return P, eig[:-1]  # drop the ~0 multiplier of the direction along the flow
