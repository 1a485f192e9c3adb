"""Measurement model shared by the synthetic-record generator and the estimator.

A channel measures one model output ``h(x, u, p)`` (``Engine.outputs``), minus the ambient pressure for
a gauge pressure.  Two sensor effects are part of the model, so that fits stay unbiased:

* a constant sensor **offset** ``o`` (per record and channel): ``y = h + o``;
* the **float artefact** of a lidar that reads the level of a float on the liquid surface (seed paper,
  section 3.4.1: "at the end of the liquid piston's downward stroke, the floating device sinks slightly
  due to inertia").  The float is modelled as quasi-static on its hydrostatic spring: when the surface
  accelerates upwards (the bottom of a stroke) it sinks by ``k_f * max(0, a)``, with ``a`` the
  acceleration of the measured level (m/s^2) and ``k_f`` (s^2) = the float's mass over its hydrostatic
  stiffness (m_f / (rho g A_f)); it does not rise above the surface when ``a < 0``.  Thus
  ``y = h + o - k_f max(0, a)``.  The estimator uses a smoothed ``max`` of width ``ACCEL_WIDTH``.

The acceleration is the second Lie derivative of the output along the model's right-hand side, built
symbolically from the Engine (no physics is re-derived here).
"""

from __future__ import annotations

import casadi as ca

ACCEL_WIDTH = 0.02  # m/s^2: width of the smoothed max(0, a) in the estimator's float model


def output_and_acceleration(engine, index: int, x: ca.SX, u: ca.SX, p: ca.SX) -> tuple[ca.SX, ca.SX]:
    """Output ``index`` and its second time derivative for modes ``u`` (symbolic, SI)."""
    f = engine.rhs(x, u, p)
    h = engine.outputs(x, u, p)[index]
    h1 = ca.mtimes(ca.jacobian(h, x), f)
    h2 = ca.mtimes(ca.jacobian(h1, x), f)
    return h, h2


def smooth_relu(a, width: float = ACCEL_WIDTH):
    """max(0, a) ~ (a + sqrt(a^2 + w^2)) / 2."""
    return 0.5 * (a + ca.sqrt(a * a + width * width))
