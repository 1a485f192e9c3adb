"""The report of the verification suite: the text table (safe for rich markup), the JSON rows (one object
per compared quantity: ``case, quantity, model, reference, rel_error, tolerance, passed``) and
:func:`run_suite`, which runs the cases and writes table, JSON and plots."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .plots import plot_case
from .registry import list_cases, spec
from .results import CaseResult


def _fmt(value: float) -> str:
    """A figure of the table: 6 significant digits, ``nan`` when not finite."""
    return "nan" if not math.isfinite(value) else f"{value:.6g}"


def format_table(results: list[CaseResult]) -> list[str]:
    """The table's lines: one row per compared quantity (a case that could not run: one ERROR row), the
    model, its reference, the error as :attr:`Check.rel_error` measures it, the tolerance, pass or FAIL.
    Square brackets in an error text become parentheses (the lines are printed through rich)."""
    rows = [("case", "quantity", "model", "reference", "rel. error", "tolerance", "result")]
    for res in results:
        if res.error:
            text = res.error.replace("[", "(").replace("]", ")").replace("\n", " ")  # no rich markup
            rows.append((res.name, f"ERROR: {text}", "", "", "", "", "FAIL"))
        for chk in res.checks:
            rows.append((chk.case, chk.quantity, _fmt(chk.model), _fmt(chk.reference), f"{chk.rel_error:.2e}",
                         f"{chk.tolerance:.1e}", "pass" if chk.passed else "FAIL"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = []
    for n, row in enumerate(rows):
        lines.append("  ".join(cell.ljust(widths[i]) if i < 2 else cell.rjust(widths[i])
                               for i, cell in enumerate(row)))
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return lines


def json_rows(results: list[CaseResult]) -> list[dict[str, Any]]:
    """The JSON report: :meth:`Check.as_dict` of every check, then one failed row per case that could not run."""
    rows = [c.as_dict() for r in results for c in r.checks]
    rows += [{"case": r.name, "quantity": "error: " + r.error, "model": None, "reference": None,
              "rel_error": None, "tolerance": None, "passed": False} for r in results if r.error]
    return rows


def run_suite(cases: list[str] | None = None, json_path: str | None = None, plots_dir: str | None = None,
              echo: Callable[[str], Any] = print) -> int:
    """Run the verification cases (all by default), print the table, optionally write JSON and plots.

    Returns 0 if every compared quantity is within its tolerance, else 1.
    """
    # the package's run_case, looked up at call time: a replaced ``verification.run_case`` is the one run
    from . import run_case

    names = [spec(c).name for c in cases] if cases else list_cases()
    wall0 = time.perf_counter()
    results: list[CaseResult] = []
    for name in names:
        t0 = time.perf_counter()
        try:
            res = run_case(name)
        except Exception as exc:  # noqa: BLE001 - a case that cannot run is a failed case, the suite goes on
            res = CaseResult(name, [], [], error=f"{type(exc).__name__}: {exc}")
        res.runtime_s = time.perf_counter() - t0
        results.append(res)
        if plots_dir and res.panels:
            Path(plots_dir).mkdir(parents=True, exist_ok=True)
            plot_case(res, Path(plots_dir) / f"{name}.png")
    for line in format_table(results):
        echo(line)
    checks = [c for r in results for c in r.checks]
    n_fail = sum(not c.passed for c in checks) + sum(1 for r in results if r.error)
    total = time.perf_counter() - wall0
    echo(f"{len(checks)} quantities in {len(results)} cases: {len(checks) - sum(not c.passed for c in checks)} "
         f"passed, {n_fail} failed ({total:.1f} s)")
    if json_path:
        Path(json_path).parent.mkdir(parents=True, exist_ok=True)
        Path(json_path).write_text(json.dumps(json_rows(results), indent=2))
    return 0 if n_fail == 0 and results else 1
