"""Unit handling at the input boundary.

Every physical quantity in an engine file or on the command line may be given as a string with a
unit (``"40 mm"``, ``"1.8 bar"``, ``"250 degC"``) or as a bare number, which is taken to be already in
SI units.  Inside the package everything is SI (m, kg, s, K, Pa, W, J).

The parsing is done by `pint <https://pint.readthedocs.io>`_; this module only adds the check that
the quantity has the dimension the field expects, and an error message that names the field.
"""

from __future__ import annotations

import re
from functools import cache

import pint

ureg = pint.UnitRegistry()
ureg.define("percent = 0.01 = %")

_NUMBER_UNIT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(.*?)\s*$")

#: SI unit string used internally for each dimension name understood by :func:`to_si`.
SI_UNITS: dict[str, str] = {
    "dimensionless": "",
    "length": "m",
    "area": "m^2",
    "volume": "m^3",
    "mass": "kg",
    "time": "s",
    "temperature": "K",
    "pressure": "Pa",
    "velocity": "m/s",
    "force": "N",
    "density": "kg/m^3",
    "dynamic_viscosity": "Pa*s",
    "damping": "N*s/m",
    "quadratic_damping": "N*s^2/m^2",
    "conductance": "W/K",
    "specific_gas_constant": "J/(kg*K)",
    "power": "W",
    "energy": "J",
    "mass_flow": "kg/s",
    "frequency": "1/s",
    "time_squared": "s^2",  # a float's sink gain (m per m/s^2: s^2), calibration and validation files
}


class UnitError(ValueError):
    """A value could not be read as a quantity of the expected dimension."""


@cache
def _si_unit(dimension: str) -> pint.Unit:
    return ureg.Unit(SI_UNITS[dimension]) if SI_UNITS[dimension] else ureg.dimensionless


def to_si(value: object, dimension: str) -> float:
    """Convert ``value`` (number or ``"<number> <unit>"`` string) to a float in SI units.

    Parameters
    ----------
    value:
        A bare number (taken as SI) or a string such as ``"40 mm"``.
    dimension:
        One of the keys of :data:`SI_UNITS`.

    Raises
    ------
    UnitError
        If the string cannot be parsed or its dimension does not match.
    """
    if dimension not in SI_UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")
    number, unit_text = _number_and_unit(value, f"{dimension} quantity")
    if not unit_text:
        return number
    return _convert(number, unit_text, dimension, repr(value))


def _number_and_unit(value: object, kind: str) -> tuple[float, str]:
    """(number, unit text) of a bare number (unit "") or of a string ``"<number> <unit>"``; a boolean, another
    type or an unreadable string is a :class:`UnitError` (``kind``: what was expected, for the message)."""
    if isinstance(value, bool):
        raise UnitError(f"expected a {kind}, got the boolean {value!r}")
    if isinstance(value, (int, float)):
        return float(value), ""
    if not isinstance(value, str):
        raise UnitError(f"expected a number or a string with a unit, got {type(value).__name__} {value!r}")
    match = _NUMBER_UNIT.match(value)
    if match is None:
        raise UnitError(f"cannot read {value!r} as '<number> <unit>' (e.g. '40 mm', '1.8 bar')")
    return float(match.group(1)), match.group(2)


def _convert(number: float, unit: str, dimension: str, shown: str = "") -> float:
    """``number`` in ``unit`` converted to the SI unit of ``dimension`` by pint; :class:`UnitError` naming
    ``shown`` (the value as the user wrote it) for another dimension or an unknown unit (without ``shown``:
    "unit mismatch: 'bar' is not a length ...", "unknown unit 'xyz' ...")."""
    try:
        return float(ureg.Quantity(number, unit).to(_si_unit(dimension)).magnitude)
    except pint.errors.DimensionalityError:
        allowed = SI_UNITS[dimension] or "no unit"
        raise UnitError(f"{shown or f'unit mismatch: {unit!r}'} is not a {dimension} (expected units convertible "
                        f"to {allowed!r})") from None
    except (pint.errors.UndefinedUnitError, AttributeError, TypeError, ValueError, AssertionError) as exc:
        raise UnitError(f"unknown unit {unit!r}{f' in {shown}' if shown else ''} ({exc})") from None


def unit_factor(unit: str, dimension: str) -> tuple[float, float]:
    """(scale, shift) with SI = scale * value + shift for a value in ``unit`` of ``dimension`` (the shift is
    non-zero for temperatures only: degC, degF); :class:`UnitError` for an unknown unit or another dimension."""
    if dimension not in SI_UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")
    zero = _convert(0.0, unit, dimension) if dimension == "temperature" else 0.0
    return _convert(1.0, unit, dimension) - zero, zero


def difference_to_si(value: object, dimension: str, unit: str = "") -> float:
    """A difference of ``dimension`` (an offset, a noise level) in SI: a bare number is in ``unit`` (SI when
    ``unit`` is empty), a string ``"<number> <unit>"`` in its own unit.  Differences convert by the scale
    only (1 degC = 1 K of difference)."""
    number, own = _number_and_unit(value, f"{dimension} difference")
    return number * unit_factor(own or unit, dimension)[0] if (own or unit) else number


def format_si(value: float, dimension: str) -> str:
    """Format an SI value with its unit, e.g. ``"0.04 m"``."""
    unit = SI_UNITS[dimension]
    return f"{value:.6g} {unit}".rstrip()
