"""Stepping: CVODES integration of the augmented state between events, with the modes held constant.

The augmented state y is the scaled engine state x followed by the bookkeeping integrals q (none with
``bookkeeping=False``).  The integrator solves dy/ds = tau f(y, u, p) on s in [0, 1], so one compiled
CVODES integrator (BDF, exact Jacobian) serves every step length tau; one is built per output grid and
kept.  A chunk is ``chunk`` output steps in one CVODES call, without restarting the integrator at each
output point; the root functions are evaluated at every point of the chunk for the crossing test.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..model import Engine
from .buffered import BufferedFunction
from .results import SimulationError


class Stepper:
    """The time-scaled CVODES integrators of one engine (tolerances ``rtol``, ``atol``) and the chunked
    stepping of a run; ``n_calls`` counts the CVODES calls."""

    def __init__(self, engine: Engine, rtol: float, atol: float, bookkeeping: bool, chunk: int) -> None:
        if chunk < 1:
            raise ValueError(f"chunk = {chunk}: the output steps per integrator call must be >= 1")
        nx, nq = engine.x.numel(), len(engine.rate_signals) if bookkeeping else 0
        self.nx, self.nq = nx, nq
        y = ca.SX.sym("y", nx + nq)
        tau = ca.SX.sym("tau")
        xs = y[:nx]
        f_aug = engine.rhs(xs, engine.u, engine.p)
        if bookkeeping:
            f_aug = ca.vertcat(f_aug, engine.rates(xs, engine.u, engine.p))
        params = ca.vertcat(tau, engine.u, engine.p)
        # no CasADi warning per non-finite right-hand side (a trial design or a Newton trial state beyond a
        # physical limit): the failure reaches the caller as a SimulationError with its message
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 200000, "disable_internal_warnings": True,
                "show_eval_warnings": False}
        # dy/ds = tau f(y), s in [0, 1]: one integrator serves every step length tau
        self._dae, self._opts = {"x": y, "p": params, "ode": tau * f_aug}, opts
        self._integrators: dict[tuple[float, ...], BufferedFunction] = {}
        self.chunk = int(chunk)
        self.grid = np.linspace(0.0, 1.0, self.chunk + 1)[1:]  # output points of a chunk, fractions of it
        # the roots at every point of a chunk: x mapped, the modes u and parameters p shared
        self._g_chunk = BufferedFunction(engine.roots.map("roots_chunk", "serial", self.chunk, [1, 2], []))
        self.n_calls = 0

    def integrator(self, grid) -> BufferedFunction:
        """The time-scaled CVODES integrator with output at the fractions ``grid`` of each call's length
        (built once per grid and kept; called through bound buffers, :mod:`.buffered`)."""
        key = tuple(float(g) for g in grid)
        integrator = self._integrators.get(key)
        if integrator is None:
            integrator = BufferedFunction(ca.integrator(f"cvodes_grid{len(self._integrators)}", "cvodes", self._dae,
                                                        0.0, list(key), self._opts))
            self._integrators[key] = integrator
        return integrator

    def integrate(self, grid, y: np.ndarray, u: np.ndarray, tau: float, t: float, p: np.ndarray) -> np.ndarray:
        """States at t + tau * grid, shape (len(grid), ny), in one CVODES call with modes ``u``; a solver
        failure or a non-finite state becomes a SimulationError naming the time."""
        self.n_calls += 1
        try:
            xf = self.integrator(grid)(x0=y, p=np.concatenate([[tau], u, p]))[0]  # output 0 of an integrator: xf
        except RuntimeError as exc:
            raise SimulationError(
                f"CVODES failed between t = {t:.6g} s and {t + tau:.6g} s: {str(exc).splitlines()[-1]} "
                "(hint: a chamber may be emptying or a valve too large for its volume; try a smaller "
                "output_step or check the parameters)"
            ) from None
        ys = xf.reshape(len(y), -1, order="F").T  # xf: (ny, len(grid))
        finite = np.all(np.isfinite(ys), axis=1)
        if not np.all(finite):
            bad = int(np.argmin(finite))
            raise SimulationError(f"non-finite state near t = {t + tau * grid[bad]:.6g} s "
                                  "(check the model's parameters)")
        return ys

    def advance(self, y: np.ndarray, u: np.ndarray, tau: float, t: float, p: np.ndarray) -> np.ndarray:
        """Exact integration of the augmented state over ``tau`` seconds with modes ``u``."""
        return self.integrate((1.0,), y, u, tau, t, p)[-1]

    def step(self, y: np.ndarray, u: np.ndarray, t: float, t_next: float,
             p: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, float]:
        """One chunk from ``y`` at ``t`` towards ``t_next``: (states, root functions, tau, end time) with
        the states and roots at the chunk's points t + tau * grid, shapes (chunk, ny) and (chunk, ng).

        If CVODES fails inside the chunk (typically the modes became invalid past an event that lies in
        it: a check valve still open after its flow reversed, a chamber emptying), the chunk is retried
        up to three times, 8 times shorter each time, so that the crossing test sees the event before
        the failure; the end time is then t + tau."""
        tau = t_next - t
        for attempt in range(4):
            try:
                ys = self.integrate(self.grid, y, u, tau, t, p)
                break
            except SimulationError:
                if attempt == 3:
                    raise
                tau /= 8.0
                t_next = t + tau
        gs = self._g_chunk(ys[:, : self.nx].T, u, p)
        return ys, gs.reshape(-1, self.chunk, order="F").T, tau, t_next
