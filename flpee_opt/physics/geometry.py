"""Cross-sections of circular pipes, valves and orifices: A = pi D^2 / 4 and its inverse.

Every branch, segment and valve of the engine file is given by its diameter; these two functions are the
only place where a diameter becomes an area (the assembly) or an area becomes a diameter again (the wall
friction laws of :mod:`.friction`, which take the pieces of a column as (length, area) pairs).
"""

from __future__ import annotations

import math


def circle_area(diameter, coefficient=1.0):
    """A = pi D^2 / 4 (m^2) of a circle of diameter D (m), times ``coefficient`` if given (e.g. a discharge
    coefficient: the effective flow area Cd A of a valve)."""
    return coefficient * math.pi * diameter**2 / 4


def diameter_of(area):
    """D = sqrt(4 A / pi) (m) of the circle of area A (m^2) (the inverse of :func:`circle_area`)."""
    return (4.0 * area / math.pi) ** 0.5
