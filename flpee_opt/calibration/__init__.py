"""Calibration of model parameters (friction, losses, discharge coefficients, heat transfer, ...) against
experimental records, by least squares (see docs/calibration.md).

* :mod:`.records`     - record files (CSV + YAML metadata), validation, non-destructive preprocessing
* :mod:`.synthetic`   - records generated from the model with known truth, noise, offset, jitter, float artefact
* :mod:`.measurement` - the measurement model (offset, float artefact of a lidar on a float)
* :mod:`.estimator`   - the fit's stages (:class:`Estimator`, :func:`fit`), built on
  :mod:`.problem` (what to fit, checked), :mod:`.layout` (the unknowns), :mod:`.shooting` (the multiple-shooting
  NLP, IPOPT), :mod:`.initial` (initial guess), :mod:`.exact` (exact-model refinement), :mod:`.statistics`
* :mod:`.study`       - study files and the result folder (``flpee calibrate``)
* :mod:`.plots`       - measured (solid) against model (dashed), with residuals
"""

from __future__ import annotations

import sys
from pathlib import Path

from .estimator import (  # noqa: F401
    CalibrationError,
    CalibrationResult,
    CalibrationSolverError,
    ChannelFit,
    Estimator,
    EstimatorOptions,
    FreeParameter,
    RecordFit,
    fit,
)
from .records import Record, RecordError, load_record  # noqa: F401
from .synthetic import SyntheticChannel, SyntheticSpec, synthetic_record  # noqa: F401


def calibrate_command(study_path: str, out_dir: str, verbose: bool = False) -> int:
    """``flpee calibrate STUDY.yaml --out DIR``.  Exit code 0: fitted, identifiable, residuals white at the stated
    noise level; 1: fitted, but some parameters are not identifiable (then no calibrated.yaml is written) or the
    residuals are not white noise at the sensor level (calibrated.yaml is written), or the solver failed (its
    status and a hint); 2: invalid study, record or engine."""
    from rich.console import Console
    from rich.table import Table

    from ..config import ModelError
    from .study import StudyError, run_study

    console = Console(soft_wrap=True, width=None if sys.stdout.isatty() else 160)
    err = Console(stderr=True, soft_wrap=True)
    try:
        result, summary = run_study(study_path, out_dir, verbose=verbose)
    except CalibrationSolverError as exc:
        err.print(f"[red]solver failed:[/red] {exc}", markup=True, highlight=False)
        return 1
    except (StudyError, RecordError, ModelError, CalibrationError) as exc:
        err.print(f"[red]error:[/red] {exc}", markup=True, highlight=False)
        return 2
    table = Table(title=f"{summary['study']}: {len(summary['records'])} record(s), "
                        f"{result.solver['n_residuals']} residuals")
    for col in ("parameter", "estimate", "std error", "rel.", "initial", "unit"):
        table.add_column(col, justify="left" if col in ("parameter", "unit") else "right")
    for path, e in result.parameters.items():
        table.add_row(path, f"{e['estimate']:.6g}", f"{e['std_error']:.3g}", f"{e['relative_std_error']:.2%}",
                      f"{e['initial']:.6g}", e["unit"])
    for rec, entries in result.per_record.items():
        for path, e in entries.items():
            table.add_row(f"{path} @ {rec}", f"{e['estimate']:.6g}", f"{e['std_error']:.3g}",
                          f"{e['relative_std_error']:.2%}", f"{e['initial']:.6g}", e["unit"])
    for name, e in result.nuisance.items():
        table.add_row(f"[dim]{name}[/dim]", f"{e['estimate']:.6g}", f"{e['std_error']:.3g}", "", "", e["unit"])
    console.print(table)
    for ch, rms in result.residual_rms.items():
        console.print(f"residual RMS {ch}: {rms:.4g}")
    s = result.solver
    console.print(f"IPOPT {s['status']} in {s['iterations']} iterations; exact-model refinement "
                  f"{len(result.information['exact_refinement']['iterations'])} step(s); {s['total_time_s']:.2f} s "
                  f"({s['integrator']}, {s['substeps_per_sample']} substeps/sample)")
    if "synthetic_truth" in summary:
        for path, t in summary["synthetic_truth"].items():
            console.print(f"synthetic truth {path} = {t['truth']:.6g}: error {t['error_over_std_error']:+.2f} "
                          "standard errors")
    for w in result.warnings:
        err.print(f"[yellow]warning:[/yellow] {w}", markup=True, highlight=False)
    console.print(f"results in {Path(out_dir)}/ ({', '.join(summary.get('files', []))})")
    if not result.identifiable:
        err.print("[red]not identifiable:[/red] no calibrated.yaml written; see the warnings above", markup=True)
        return 1
    poor = [f"{rec}/{ch}" for rec, chans in result.residuals.items() for ch, st in chans.items()
            if not st["white"] or not 0.67 <= st["rms_over_noise"] <= 1.5]
    if poor:
        err.print(f"[yellow]fit quality:[/yellow] the solver converged, but the residuals of {', '.join(poor)} are not "
                  "white noise at the stated sensor level: calibrated.yaml is written, check the fit plots",
                  markup=True, highlight=False)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(calibrate_command(sys.argv[1], sys.argv[2], "-v" in sys.argv))
