"""Regularised versions of the non-smooth laws of the model.

Each function takes a ``width`` w > 0 in the units of its argument; as w -> 0 it tends to the sharp law.
The same expressions serve the time-stepping simulator (small width) and collocation (larger width,
then continuation towards small width).  All are C-infinity for w > 0.
"""

from __future__ import annotations

import casadi as ca


def smooth_abs(x, width):
    """|x| ~ sqrt(x^2 + w^2)  (exceeds |x| by at most w)."""
    return ca.sqrt(x * x + width * width)


def smooth_sign(x, width):
    """sign(x) ~ x / sqrt(x^2 + w^2)."""
    return x / ca.sqrt(x * x + width * width)


def smooth_step(x, width):
    """Heaviside(x) ~ (1 + smooth_sign(x, w)) / 2."""
    return 0.5 * (1.0 + smooth_sign(x, width))


def smooth_clip01(s, width):
    """min(max(s, 0), 1) ~ (sqrt(s^2+w^2) - sqrt((s-1)^2+w^2) + 1) / 2  (always inside (0, 1))."""
    return 0.5 * (ca.sqrt(s * s + width * width) - ca.sqrt((s - 1.0) * (s - 1.0) + width * width) + 1.0)


def signed_sqrt(z, width):
    """sign(z) sqrt(|z|) ~ z / (z^2 + w^2)^(1/4): linear for |z| << w, so the slope at 0 stays finite."""
    return z / (z * z + width * width) ** 0.25
