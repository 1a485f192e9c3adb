"""Fixed-step integrator steps as CasADi expressions (for transcriptions that integrate inside an NLP, such as the
calibration's multiple shooting).

* ``rk4``: classical Runge-Kutta, order 4, explicit (stable for |lambda| h <~ 2.8);
* ``ros2``: the linearly-implicit Rosenbrock method of order 2 with gamma = 1 + 1/sqrt(2) (L-stable);
* ``ros3p``: ROS3P (Lang & Verwer, BIT 41, 2001), 3 stages, order 3, A-stable, R(inf) = -0.73.

The Rosenbrock methods need the Jacobian ``jac(x, *args)`` of ``f(x, *args)``; at a dry-friction reversal they
see the stiff Jacobian of a smoothed sign and over-damp, so RK4 is the default of the calibration.
"""

from __future__ import annotations

import math

import casadi as ca

METHODS = ("rk4", "ros2", "ros3p")

ROS2_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)
# ROS3P in the form (I/(h g) - J) k_i = f(x + sum_j a_ij k_j) + sum_j c_ij k_j / h,   x+ = x + sum_i m_i k_i
ROS3P_G = 0.5 + math.sqrt(3.0) / 6.0
ROS3P_A = ((), (1.267949192431123,), (1.267949192431123, 0.0))
ROS3P_C = ((), (-1.607695154586736,), (-3.464101615137755, -1.732050807568877))
ROS3P_M = (2.0, 0.5773502691896258, 0.4226497308103742)


def rk4_step(f: ca.Function, x, h, args: tuple):
    k1 = f(x, *args)
    k2 = f(x + 0.5 * h * k1, *args)
    k3 = f(x + 0.5 * h * k2, *args)
    k4 = f(x + h * k3, *args)
    return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def ros2_step(f: ca.Function, jac: ca.Function, x, h, args: tuple):
    """(I - g h J) k1 = f(x); (I - g h J) k2 = f(x + h k1) - 2 k1; x+ = x + h (1.5 k1 + 0.5 k2)."""
    a = ca.SX.eye(x.numel()) - ROS2_GAMMA * h * jac(x, *args)
    k1 = ca.solve(a, f(x, *args))
    k2 = ca.solve(a, f(x + h * k1, *args) - 2 * k1)
    return x + h * (1.5 * k1 + 0.5 * k2)


def ros3p_step(f: ca.Function, jac: ca.Function, x, h, args: tuple):
    minv = ca.inv(ca.SX.eye(x.numel()) / (h * ROS3P_G) - jac(x, *args))
    ks = []
    for i in range(3):
        xi = x
        rhs = 0
        for j in range(i):
            xi = xi + ROS3P_A[i][j] * ks[j]
            rhs = rhs + ROS3P_C[i][j] * ks[j] / h
        ks.append(ca.mtimes(minv, f(xi, *args) + rhs))
    return x + sum(ROS3P_M[i] * ks[i] for i in range(3))


def integrate(f: ca.Function, jac: ca.Function | None, x, h, nsub: int, method: str, args: tuple):
    """Advance ``x`` by ``h`` with ``nsub`` equal substeps of ``method`` (symbolic); ``args`` follow ``x`` in the
    calls of ``f`` and ``jac``."""
    if method not in METHODS:
        raise ValueError(f"integrator {method!r}: use one of {METHODS}")
    hs = h / nsub
    for _ in range(nsub):
        if method == "rk4":
            x = rk4_step(f, x, hs, args)
        elif method == "ros3p":
            x = ros3p_step(f, jac, x, hs, args)
        else:
            x = ros2_step(f, jac, x, hs, args)
    return x
