"""The registry of verification cases and the running of one case.

A case is one function ``run(raw, name) -> CaseResult`` (``raw``: the case file's mapping with the
overrides applied; ``name``: the case's name, for the checks and titles) registered with :func:`register`,
which names its engine file in ``flpee_opt/data/tus/`` and the physics, reference and tolerance shown by
:func:`describe_cases`.  One function may serve several cases (stacked decorators, e.g. TUS1a and TUS1b)::

    @register("TUS4", "tus4_viscous.yaml", "viscous friction: exponential decay",
              "delta = 2 pi zeta/sqrt(1-zeta^2), ...", "0.5 %")
    def viscous_decay(raw: dict[str, Any], case: str) -> CaseResult: ...

The suite order is the natural order of the names (TUS1a, TUS1b, ..., TUS2, ..., TUS11a, ..., WTUBE),
whatever module registers a case.
"""

from __future__ import annotations

import copy
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import apply_override, load_raw, override_items
from .results import CaseResult

#: folder of the case files: package data (``flpee_opt/data/tus``; ``models/tus`` in the repository links to it),
#: so that ``flpee verify`` runs from any directory after a normal ``pip install .``
TUS_DIR = Path(__file__).resolve().parent.parent / "data" / "tus"

#: a case: (raw case mapping with the overrides applied, case name) -> result
CaseRunner = Callable[[dict[str, Any], str], CaseResult]


@dataclass(frozen=True)
class CaseSpec:
    """A registered case: name, engine file (in :data:`TUS_DIR`), what it checks, its reference and its
    tolerance (as text, for the docs table), and the function that runs it."""

    name: str
    file: str
    physics: str
    reference: str
    tolerance: str
    run: CaseRunner


#: every registered case by name, in suite order (filled by :func:`register` as the case modules are imported)
CASES: dict[str, CaseSpec] = {}


def _suite_order(name: str) -> list[str | int]:
    """Natural sort key: TUS2 before TUS11a (the digits compare as numbers)."""
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def register(name: str, file: str, physics: str, reference: str, tolerance: str) -> Callable[[CaseRunner], CaseRunner]:
    """Decorator: register the decorated function as the case ``name`` (see the module docstring)."""

    def add(run: CaseRunner) -> CaseRunner:
        if any(known.lower() == name.lower() for known in CASES):
            raise ValueError(f"verification case {name!r} registered twice")
        CASES[name] = CaseSpec(name, file, physics, reference, tolerance, run)
        ordered = sorted(CASES.items(), key=lambda item: _suite_order(item[0]))
        CASES.clear()
        CASES.update(ordered)
        return run

    return add


def list_cases() -> list[str]:
    """Names of the verification cases, in the order of the suite."""
    return list(CASES)


def describe_cases() -> list[dict[str, str]]:
    """Name, engine file, physics checked, reference and tolerance of every case (the docs table)."""
    return [{"case": s.name, "file": f"models/tus/{s.file}", "physics": s.physics, "reference": s.reference,
             "tolerance": s.tolerance} for s in CASES.values()]


def case_file(name: str) -> Path:
    """Engine file of the case ``name`` (any letter case)."""
    return TUS_DIR / spec(name).file


def spec(name: str) -> CaseSpec:
    """The registered case ``name``, whatever its letter case; ValueError naming the known cases otherwise."""
    for candidate in CASES.values():
        if candidate.name.lower() == name.lower():
            return candidate
    raise ValueError(f"unknown verification case {name!r}; known cases: {', '.join(list_cases())}")


def run_case(name: str, overrides: list[str] | dict[str, Any] | None = None) -> CaseResult:
    """Run one case; ``overrides`` as for ``--set`` (``["columns.u.branches.left.diameter=50 mm"]`` or a
    dict).  Model and reference are both computed from the overridden parameters."""
    case = spec(name)
    raw = copy.deepcopy(load_raw(TUS_DIR / case.file))
    for key, value in override_items(overrides):
        apply_override(raw, key, value)
    wall0 = time.perf_counter()
    result = case.run(raw, case.name)
    result.runtime_s = time.perf_counter() - wall0
    return result
