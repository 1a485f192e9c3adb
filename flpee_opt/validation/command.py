"""``flpee validate STUDY.yaml --out DIR [--params FILE]``: exit code 0 when every indicator of every record is
within the study's tolerances, 1 otherwise (or when an engine does not run), 2 for invalid input."""

from __future__ import annotations

import sys
from pathlib import Path

from ..calibration.records import RecordError
from ..config import ModelError
from ..periodic.pss import PeriodicSolveError
from ..simulate import SimulationError
from .indicators import IndicatorError
from .report import display
from .study import ValidationStudyError, validate


def validate_command(study_path: str, out_dir: str, params: list[str] | None = None) -> int:
    """Run the study, print one table per record and the verdict; return the exit code."""
    from rich.console import Console
    from rich.table import Table

    console = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160)
    err = Console(stderr=True, soft_wrap=True)
    for p in params or []:
        if not Path(p).exists():
            err.print(f"[red]error:[/red] --params {p!r}: no such file", markup=True, highlight=False)
            return 2
    try:
        result = validate(study_path, out_dir, params=params)
    except (ValidationStudyError, RecordError, ModelError) as exc:
        err.print(f"[red]error:[/red] {exc}", markup=True, highlight=False)
        return 2
    except (IndicatorError, PeriodicSolveError, SimulationError) as exc:
        err.print(f"[red]validation failed:[/red] {exc}", markup=True, highlight=False)
        return 1
    for rv in result.records:
        if rv.verdict != "compared":
            err.print(f"[red]{rv.name}: {rv.verdict.replace('_', ' ')}:[/red] {rv.message}", markup=True,
                      highlight=False)
            continue
        table = Table(title=f"{rv.name}: {rv.message}")
        for col in ("indicator", "measured", "scatter", "model", "error", "% dev.", "z", "flag", "tolerance", "pass"):
            table.add_column(col, justify="left" if col in ("indicator", "flag") else "right")
        for key, v in rv.indicators.items():
            u = v["unit"]
            table.add_row(key, display(v["measured"], u), display(v["measured_scatter"], u, 2),
                          display(v["model"], u), display(v["error"], u, 3), f"{v['percentage_deviation']:+.2f}",
                          f"{v['error_over_std_error']:+.1f}", v["direction"] if v["significant"] else "",
                          v["tolerance"], "yes" if v["within_tolerance"] else "[red]NO[/red]")
        console.print(table)
    verdict = "[green]PASS[/green]" if result.passed else "[red]FAIL[/red]"
    console.print(f"{result.study.name}: {verdict}; report in {Path(out_dir)}/report.md")
    return result.exit_code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(validate_command(sys.argv[1], sys.argv[2], sys.argv[3:]))
