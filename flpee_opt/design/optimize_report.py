"""``flpee optimize STUDY.yaml --out DIR``: run a gradient design optimisation and write its result folder.

Files written (``DIR``): ``optimum.yaml`` (an overlay of parameter paths for ``flpee pss --params`` and
``flpee simulate --params``), ``optimization.json`` (objective, design, constraint values and multipliers,
KKT residual, SLSQP status per start, iterations, cycle solves, schedule changes, wall time, the
confirmation on the ``flpee pss`` mesh and, with ``--verify``, by time-stepping), ``history.csv`` (every
trial design), ``comparison.csv`` (baseline against optimum, every metric), ``cycle.png`` and
``pv_loops.png`` (both cycles), ``sensitivities.csv``/``.png`` at the optimum, ``model_resolved.yaml``
(the optimum's parameters, with units) and ``run.json`` (command, versions).
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
import yaml

from ..results import ResultFolder, json_ready, write_common, write_json, write_text
from .optimizer import OptimizationResult, build_optimizer, load_optimization
from .space import DesignError


def comparison_rows(result: OptimizationResult) -> list[dict[str, Any]]:
    """Baseline against optimum: every design variable and scalar metric."""
    rows = []
    base = result.baseline.to_row() if result.baseline is not None else {}
    best = (result.confirmed or result.metrics).to_row() if (result.confirmed or result.metrics) else {}
    for key in list(dict.fromkeys(list(base) + list(best))):
        a, b = base.get(key), best.get(key)
        if isinstance(a, str) or isinstance(b, str) or key in ("iterations", "wall_time_s", "warm_start"):
            continue
        change = (b - a) / abs(a) if isinstance(a, float) and isinstance(b, float) and a else None
        rows.append({"quantity": key, "baseline": a, "optimum": b, "relative_change": change})
    return rows


def plot_comparison(result: OptimizationResult, out: Path) -> None:
    """cycle.png (levels and pressures over one cycle, baseline dashed) and pv_loops.png (both loops)."""
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    pairs = [("baseline", result.baseline_result, "--"), ("optimum", result.result, "-")]
    pairs = [(name, r, style) for name, r, style in pairs if r is not None and r.cycle is not None]
    if not pairs:
        return
    engine = pairs[0][1].engine
    fig, axes = plt.subplots(2, 1, figsize=(9, 6.4), sharex=False)
    for name, r, style in pairs:
        y, t = r.cycle.output_array(), r.cycle.t
        for column in engine.config.columns:
            for b in column.branches:
                axes[0].plot(t, 1e3 * y[:, engine.output_index(f"{b.name}.level")], style, label=f"{b.name} ({name})")
        for c in engine.config.chambers:
            axes[1].plot(t, 1e-5 * y[:, engine.output_index(f"{c.name}.p")], style, label=f"{c.name} ({name})")
    axes[0].set_ylabel("level from rest (mm)")
    axes[1].set_ylabel("pressure (bar abs)")
    axes[1].set_xlabel("time in the cycle (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=2, loc="upper right")
    save_figure(fig, out / "cycle.png", f"{engine.config.name}: baseline (dashed) and optimum")
    chambers = [c for c in engine.config.chambers if c.branches]
    if not chambers:
        return
    fig, axes = plt.subplots(1, len(chambers), figsize=(4.5 * len(chambers), 4), squeeze=False)
    for ax, c in zip(axes[0], chambers, strict=True):
        for name, r, style in pairs:
            y = r.cycle.output_array()
            ax.plot(1e6 * y[:, engine.output_index(f"{c.name}.V")], 1e-5 * y[:, engine.output_index(f"{c.name}.p")],
                    style, label=name)
        ax.set_title(c.name, fontsize=10)
        ax.set_xlabel("volume (cm$^3$)")
        ax.set_ylabel("pressure (bar abs)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, out / "pv_loops.png")


def write_result(result: OptimizationResult, optimizer, out: Path, study: Path | None, plots: bool = True) -> None:
    """Every file of the module docstring into ``out``."""
    import pandas as pd

    space, engine = optimizer.space, optimizer.engine
    if result.design:
        header = (f"# optimum of {study.name if study else 'a design optimisation'}: {result.objective} "
                  f"{result.objective_value:.6g} (baseline {result.baseline_value})\n"
                  f"# use with: flpee pss {engine.source or 'ENGINE'} --params optimum.yaml\n")
        body = {"parameters": space.overlay(result.design, result.metrics.period_s if result.metrics else None)}
        write_text(out / "optimum.yaml", header + yaml.safe_dump(body, sort_keys=False))
    data = result.to_dict()
    data["study"] = str(study) if study else None
    data["variables"] = {v.name: {"paths": list(v.paths), "lower": v.lower, "upper": v.upper, "unit": v.unit,
                                  "log": v.log} for v in space.variables}
    write_json(out / "optimization.json", json_ready(data))
    pd.DataFrame(result.history).to_csv(out / "history.csv", index=False, float_format="%.9g")
    pd.DataFrame(comparison_rows(result)).to_csv(out / "comparison.csv", index=False, float_format="%.9g")
    p = result.parameters if result.parameters is not None else engine.p_values
    write_common(out, engine, np.asarray(p), {"mode": "optimize", "study": str(study) if study else None})
    if result.result is not None and result.result.verdict == "cycle":
        sens = result.result.sensitivities()
        pd.DataFrame(sens.rows()).to_csv(out / "sensitivities.csv", index=False, float_format="%.9g")
        if plots:
            from ..plots import plot_sensitivities

            plot_sensitivities(sens, out / "sensitivities.png", title=f"{engine.config.name} optimum: elasticities")
    if plots:
        plot_comparison(result, out)


def optimize_command(study: Path, out: Path | None, starts: int | None, verify: bool, plots: bool, verbose: bool,
                     echo, jobs: int = 1) -> int:
    """Run the study and write the folder; 0 when the optimum is confirmed, 1 otherwise."""
    defn = load_optimization(study)
    optimizer = build_optimizer(defn)
    optimizer.options.verbose = verbose
    if verify:
        optimizer.options.verify_time_stepping = True
    n_starts = defn.spec.starts if starts is None else starts
    folder = ResultFolder(out or Path("results") / defn.name, echo=echo)
    with folder:
        echo(f"optimising {defn.spec.objective.metric} ({defn.spec.objective.direction}) of {defn.engine_path.name} "
             f"over {len(optimizer.space.variables)} variables from {n_starts} start(s) ...")
        result = optimizer.run(n_starts, seed=defn.spec.seed, jobs=jobs)
        write_result(result, optimizer, folder.path, study, plots)
        out_dir = folder.commit({"success": result.success, "message": result.message})
    echo(result.message)
    if result.design:
        echo("optimum: " + optimizer.space.describe(result.design))
        for c in result.constraint_values:
            echo(f"  {c['metric']}: {c['value']:.6g} (min {c['min']}, max {c['max']}), multiplier {c['multiplier']:.4g}")
        echo(f"  KKT residual {result.kkt_residual:.2e}; {result.cycle_solves} cycle solves, "
             f"{result.schedule_changes} schedule changes, {result.wall_time_s:.1f} s")
        if result.time_stepping:
            ts = result.time_stepping
            if ts.get("net_power_w") is None:
                echo(f"  time-stepping: {ts.get('message', ts.get('status'))}")
            else:
                echo(f"  time-stepping from the {ts['start']}: {ts['net_power_w']:.6g} W "
                     f"({ts.get('net_power_difference', float('nan')):+.2e}), smallest clearance "
                     f"{ts['min_clearance_m'] * 1e3:.2f} mm, {ts['cycles']} cycles" + (f" ({ts['note']})" if ts['note']
                                                                                       else ""))
    echo(f"results in {out_dir}/")
    return 0 if result.success else 1


def register(app) -> None:
    """``flpee optimize STUDY.yaml`` (a command of the ``flpee`` group)."""

    @app.command("optimize")
    def optimize(study: Annotated[Path, typer.Argument(help="Optimisation study file (YAML)")],
                 out: Annotated[Path | None, typer.Option(help="Result folder (default results/<study name>)")] = None,
                 starts: Annotated[int | None, typer.Option(help="Starts of the multi-start (default: the study's)")]
                 = None,
                 jobs: Annotated[int, typer.Option(help="Worker processes for the starts")] = 1,
                 verify: Annotated[bool, typer.Option("--verify", help="Confirm the optimum by time-stepping to a "
                                                                       "periodic cycle too")] = False,
                 plots: Annotated[bool, typer.Option(help="Write the plots")] = True,
                 verbose: Annotated[bool, typer.Option("--verbose", "-v", help="A line per trial design")] = False,
                 ) -> None:
        """Gradient design optimisation: the design that maximises (or minimises) a cycle metric, the periodic
        cycle solved at every iterate with exact derivatives; optimum.yaml for --params."""
        from ..cli import echo_error
        from ..cli_errors import InputError

        problems = []
        if starts is not None and not 1 <= starts <= 200:
            problems.append(("--starts", "must be between 1 and 200", starts))
        if not 1 <= jobs <= 64:
            problems.append(("--jobs", "must be between 1 and 64", jobs))
        if not study.is_file():
            problems.append(("STUDY", "no such file" if not study.exists() else "is not a file", study))
        if problems:
            raise InputError(problems, "invalid options of flpee optimize")
        try:
            code = optimize_command(study, out, starts, verify, plots, verbose, typer.echo, jobs)
        except DesignError as exc:
            echo_error("error", str(exc))
            raise typer.Exit(2) from None
        if code:
            echo_error("not confirmed", "the optimum was not confirmed (see optimization.json: starts and status)")
        raise typer.Exit(code)


__all__ = ["comparison_rows", "optimize_command", "register", "write_result"]
