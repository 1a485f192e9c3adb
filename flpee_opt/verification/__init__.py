"""Verification suite: the unit tests TUS of the seed paper (Table 1) against independent references.

Each case is a small engine file in ``flpee_opt/data/tus/`` (``models/tus/``) plus a reference computed *from that
case's parameters* (read from the validated configuration, never typed in): a closed form where one exists,
otherwise a second, separately written method -- a reduced ODE integrated by scipy.  Nothing here
uses :mod:`flpee_opt.physics` or the CasADi model for the references; the model is only run through
the public simulator API and its results are compared with the references.

==========  =====================================================================================
case        what is checked
==========  =====================================================================================
TUS1a/b     open heads: gravity oscillation frequency, uniform and non-uniform U
TUS2        closed heads: adiabatic gas-spring frequency (small amplitude, closed form) and the
            amplitude dependence at large stroke (scipy integration of the nonlinear 1-DOF ODE)
TUS3        TUS2 + dry friction: linear amplitude decay 4F/k per cycle, finite stop time and rest
            position (scipy stick-slip integration), rest inside the dead band |x - x_eq| <= F/k
TUS4        TUS2 + viscous friction: logarithmic decrement, damped frequency
TUS5        TUS2 + turbulent friction: energy dissipated per cycle (8/3) c w^2 X^3, hyperbolic decay
TUS11a/b    heating of the buffer tank: exponential temperature rise; with a discharge orifice, the
            outflow it drives (scipy tank ODE with the sharp Saint-Venant-Wantzel law)
TUS12a/b    blowdown of the tank: choked isentropic / isothermal closed forms, subsonic phase (scipy)
TUS12c      the tank driving a U column through one head (paper Fig. 9): first swing (scipy model),
            closed-form final equilibrium, energy bookkeeping
TUS13       isothermal expansion of the tank into the discharge valve: polytropic exponent 1 and the
            wall heat Q = V (p0 - p)
TUS21       closed heads with a linear generator: energy bookkeeping to 1e-6, generator share
WTUBE       W-tube, shared middle chamber: both normal-mode frequencies (eigenvalues of K, M)
==========  =====================================================================================

Entry points: :func:`list_cases`, :func:`run_case` (one case, optional ``--set``-style overrides) and
:func:`run_suite` (table, JSON, plots, exit code).

Layout (adding a case = one function decorated with :func:`register` in a ``cases_*`` module, and its engine
file in ``flpee_opt/data/tus/``):

==================  =================================================================================
module              holds
==================  =================================================================================
``results``         :class:`Check` (one compared quantity, its error modes), :class:`Curve`,
                    :class:`Panel`, :class:`CaseResult`
``references``      the independent references: closed-form helpers, :class:`Mechanics` (columns on
                    polytropic gas springs), :class:`Tank` (orifice discharge, Saint-Venant-Wantzel),
                    :func:`womersley_decrement`
``measure``         building and running a case's engine, measurements on the model's results
``registry``        :func:`register`, :data:`CASES`, :func:`list_cases`, :func:`describe_cases`,
                    :func:`case_file`, :func:`run_case`
``cases_columns``   TUS1a/b/c, TUS2, TUS3, TUS4, TUS5, TUS21, WTUBE
``cases_tank``      TUS11a/b, TUS12a/b, TUS13
``cases_coupled``   TUS12c
``report``          :func:`format_table`, :func:`json_rows`, :func:`run_suite`
``plots``           :func:`plot_case`
==================  =================================================================================
"""

from __future__ import annotations

# the case modules register their cases on import (the suite needs all of them)
from . import cases_columns, cases_coupled, cases_tank  # noqa: F401
from .cases_columns import LARGE_AMPLITUDE_FRACTION, MODE_AMPLITUDE_FRACTION
from .plots import plot_case
from .references import G_STANDARD, womersley_decrement
from .registry import CASES, TUS_DIR, CaseSpec, case_file, describe_cases, list_cases, register, run_case
from .report import format_table, json_rows, run_suite
from .results import CaseResult, Check, Curve, Panel

__all__ = [
    "CASES",
    "G_STANDARD",
    "LARGE_AMPLITUDE_FRACTION",
    "MODE_AMPLITUDE_FRACTION",
    "TUS_DIR",
    "CaseResult",
    "CaseSpec",
    "Check",
    "Curve",
    "Panel",
    "case_file",
    "describe_cases",
    "format_table",
    "json_rows",
    "list_cases",
    "plot_case",
    "register",
    "run_case",
    "run_suite",
    "womersley_decrement",
]
