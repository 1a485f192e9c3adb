"""Result types of the verification suite: one compared quantity (:class:`Check`), the curves of a figure
(:class:`Curve`, :class:`Panel`) and the outcome of one case (:class:`CaseResult`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..config import EngineModel


@dataclass
class Check:
    """One compared quantity.

    ``mode`` says how the error is measured:

    * ``rel``: ``|model - reference| / |reference|``;
    * ``scaled``: ``|model - reference| / scale`` (for quantities whose reference may be ~0, e.g. a
      rest position measured against the dead band, or a balance residual against the energy turnover);
    * ``bound``: ``max(0, model / reference - 1)``, the model must not exceed the reference.
    """

    case: str
    quantity: str
    model: float
    reference: float
    tolerance: float
    mode: str = "rel"
    scale: float | None = None
    note: str = ""

    @property
    def rel_error(self) -> float:
        """The error as ``mode`` measures it (dimensionless); inf when model or reference is not finite."""
        m, r = float(self.model), float(self.reference)
        if not (math.isfinite(m) and math.isfinite(r)):
            return math.inf
        if self.mode == "bound":
            return max(0.0, m / r - 1.0) if r != 0 else (0.0 if m <= 0 else math.inf)
        scale = abs(self.scale) if self.mode == "scaled" and self.scale else abs(r)
        if scale == 0:
            return 0.0 if m == r else math.inf
        return abs(m - r) / scale

    @property
    def passed(self) -> bool:
        """The error within the tolerance."""
        return bool(self.rel_error <= self.tolerance)

    def as_dict(self) -> dict[str, Any]:
        """The JSON row: case, quantity, model, reference, rel_error, tolerance, passed (NaN and inf as null)."""

        def num(v: float) -> float | None:
            v = float(v)
            return v if math.isfinite(v) else None

        return {
            "case": self.case,
            "quantity": self.quantity,
            "model": num(self.model),
            "reference": num(self.reference),
            "rel_error": num(self.rel_error),
            "tolerance": self.tolerance,
            "passed": self.passed,
        }


@dataclass
class Curve:
    """One curve of a panel: ``y`` against ``x`` (already in the panel's display units), drawn with the
    matplotlib format string ``style``."""

    label: str
    x: np.ndarray
    y: np.ndarray
    style: str = "-"  # matplotlib format string


@dataclass
class Panel:
    """One axes of a case's figure: model and reference curves, optional horizontal lines (y, label)."""

    title: str
    xlabel: str
    ylabel: str
    curves: list[Curve] = field(default_factory=list)
    hlines: list[tuple[float, str]] = field(default_factory=list)


@dataclass
class CaseResult:
    """Outcome of one case: its checks, the panels of its figure, the wall time, the validated configuration
    (None for a case run at several variants) and, for a case that could not run, the error."""

    name: str
    checks: list[Check]
    panels: list[Panel]
    runtime_s: float = 0.0
    config: EngineModel | None = None
    error: str = ""

    @property
    def passed(self) -> bool:
        """Every check within its tolerance, at least one check, no error."""
        return not self.error and bool(self.checks) and all(c.passed for c in self.checks)
