"""Command-line interface: ``flpee check``, ``flpee simulate``, ``flpee verify``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from . import __version__
from .config import ModelError, load_model
from .model import build_engine
from .simulate import SimulationError, Simulator

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="flpee_opt: model, verify, calibrate and optimise Free Liquid Piston Ericsson Engines.")
console = Console()
err_console = Console(stderr=True)

SetOption = Annotated[list[str] | None, typer.Option("--set", help="Override PATH=VALUE, e.g. "
                                                        "--set columns.main.friction.dry_force='1 N'")]
ParamsOption = Annotated[list[Path] | None, typer.Option("--params", help="YAML overlay of parameter values "
                                                            "(e.g. calibrated.yaml)")]


def _version(value: bool) -> None:
    if value:
        console.print(f"flpee_opt {__version__}")
        raise typer.Exit()


@app.callback()
def main(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True)] = False) -> None:
    """flpee_opt command line."""


def _load(model: Path, sets: list[str] | None, params: list[Path] | None):
    try:
        config = load_model(model, sets or [], params or [])
    except ModelError as exc:
        err_console.print(f"[red]error:[/red] {exc}", markup=True, highlight=False)
        raise typer.Exit(2) from None
    return config, build_engine(config)


@app.command()
def check(model: Path, set_: SetOption = None, params: ParamsOption = None) -> None:
    """Validate MODEL and print every resolved parameter with its SI unit."""
    config, engine = _load(model, set_, params)
    table = Table(title=f"{config.name}: {len(engine.parameters)} parameters (SI)")
    table.add_column("parameter")
    table.add_column("value", justify="right")
    table.add_column("unit")
    for info in engine.parameters:
        table.add_row(info.path, f"{info.value:.6g}", info.unit)
    console.print(table)
    console.print(f"states: {', '.join(s.label for s in engine.states)}")
    console.print(f"modes: {', '.join(engine.modes)}")
    console.print(f"[green]{model}: valid[/green]")


@app.command()
def simulate(
    model: Path,
    out: Annotated[Path | None, typer.Option(help="Result folder (default results/<model name>)")] = None,
    t_end: Annotated[float | None, typer.Option("--t-end", help="Simulated time (s)")] = None,
    until_periodic: Annotated[bool, typer.Option("--until-periodic", help="Run to periodic operation")] = False,
    set_: SetOption = None,
    params: ParamsOption = None,
    output_step: Annotated[float | None, typer.Option(help="Output/event-detection step (s)")] = None,
    tolerance: Annotated[float | None, typer.Option(help="Periodicity tolerance (scaled state)")] = None,
    max_cycles: Annotated[int | None, typer.Option(help="Give up after this many cycles")] = None,
    plots: Annotated[bool, typer.Option(help="Write PNG plots")] = True,
    quiet: Annotated[bool, typer.Option("--quiet", "-q")] = False,
) -> None:
    """Simulate MODEL for --t-end seconds or --until-periodic; write timeseries, summary and plots."""
    from .plots import plot_convergence, plot_pv_loops, plot_timeseries
    from .results import prepare_dir, write_common, write_json
    from .summary import cycle_summary

    config, engine = _load(model, set_, params)
    if t_end is not None and until_periodic:
        err_console.print("[red]error:[/red] give either --t-end or --until-periodic, not both")
        raise typer.Exit(2)
    out_dir = prepare_dir(out or Path("results") / config.name)
    sim = Simulator(engine)

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = [TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
               TimeElapsedColumn()]
    with Progress(*columns, console=err_console, disable=quiet, transient=True) as bar:
        total = max_cycles or config.simulation.max_cycles
        task = bar.add_task("cycles" if until_periodic else "simulating", total=total if until_periodic else None,
                            info="")

        def progress(n: int, t: float, estimate: float) -> None:
            bar.update(task, completed=n, info=f"t = {t:.2f} s, distance {estimate:.1e}")

        try:
            result = sim.run(t_end=t_end, until_periodic=until_periodic, output_step=output_step,
                             tolerance=tolerance, max_cycles=max_cycles, progress=progress)
        except SimulationError as exc:
            err_console.print(f"[red]simulation failed:[/red] {exc}")
            raise typer.Exit(1) from None

    summary = cycle_summary(result)
    summary["solver"] = {"integrator": "cvodes (BDF, exact Jacobian)", "rtol": sim.rtol, "atol": sim.atol,
                         "output_step_s": output_step or config.simulation.output_step,
                         "steps": result.n_steps, "integrator_calls": sim.n_calls,
                         "periodic_tolerance": tolerance or config.simulation.periodic_tolerance,
                         "status": result.status, "message": result.message}
    write_common(out_dir, engine, result.p, {"mode": "until_periodic" if until_periodic else "t_end"})
    write_json(out_dir / "summary.json", summary)
    frame = result.frame()
    frame.to_csv(out_dir / "timeseries.csv", index=False, float_format="%.9g")
    _write_cycles(result, out_dir / "cycles.csv")
    if plots and len(result.t):
        y = result.output_array()
        plot_timeseries(engine, result.t, y, out_dir / "timeseries.png", title=f"{config.name}: {result.message}")
        if len(result.sections) >= 2:
            t_a, t_b = result.sections[-2][0], result.sections[-1][0]
            sel = (result.t >= t_a - 1e-12) & (result.t <= t_b + 1e-12)
            works = {k: v.get("indicated_work_j") for k, v in summary["chambers"].items() if "indicated_work_j" in v}
            plot_pv_loops(engine, y[sel], out_dir / "pv_loops.png", works)
        if result.convergence:
            plot_convergence(result.convergence, out_dir / "convergence.png",
                             tolerance or config.simulation.periodic_tolerance)
    _print_summary(summary, out_dir)
    if result.status == "stopped":
        err_console.print(f"[red]run stopped:[/red] {result.message}")
        raise typer.Exit(1)
    if until_periodic and not result.converged:
        err_console.print(f"[yellow]warning:[/yellow] {result.message}")
        raise typer.Exit(1)


def _write_cycles(result, path: Path) -> None:
    import pandas as pd

    if not result.sections:
        return
    engine = result.engine
    rows = []
    for k, (t, x, _) in enumerate(result.sections):
        row = {"cycle": k, "time_s": t,
               "period_s": t - result.sections[k - 1][0] if k else np.nan,
               "distance_estimate": result.convergence[k - 1] if 0 < k <= len(result.convergence) else np.nan}
        for i, s in enumerate(engine.states):
            row[s.label] = x[i] * engine.x_scale[i]
        rows.append(row)
    pd.DataFrame(rows).to_csv(path, index=False, float_format="%.10g")


def _print_summary(summary: dict, out_dir: Path) -> None:
    def fmt(value, unit="", scale=1.0, digits=4):
        return "n/a" if value is None else f"{value * scale:.{digits}g} {unit}".strip()

    table = Table(title=f"{summary['model']}: {summary['message']}", show_header=False)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("period / frequency", f"{fmt(summary['period_s'], 's')} / {fmt(summary['frequency_hz'], 'Hz')}")
    for name, col in summary.get("columns", {}).items():
        table.add_row(f"{name} stroke (top, bottom)",
                      f"{fmt(col['stroke_m'], 'mm', 1e3)} ({fmt(col['x_top_m'], 'mm', 1e3)}, "
                      f"{fmt(col['x_bottom_m'], 'mm', 1e3)})")
    for name, ch in summary.get("chambers", {}).items():
        text = f"{fmt(ch.get('p_min_pa'), 'bar', 1e-5)} .. {fmt(ch.get('p_max_pa'), 'bar', 1e-5)}"
        if "indicated_work_j" in ch:
            text += f", W = {fmt(ch['indicated_work_j'], 'J')}"
        table.add_row(f"{name} pressure", text)
    table.add_row("heat input", fmt(summary.get("heat_input_w"), "W"))
    table.add_row("pneumatic / generator power", f"{fmt(summary.get('pneumatic_power_w'), 'W')} / "
                  f"{fmt(summary.get('generator_power_w'), 'W')}")
    table.add_row("net power", fmt(summary.get("net_power_w"), "W"))
    table.add_row("thermal efficiency", fmt(summary.get("efficiency"), "%", 100, 3))
    table.add_row("delivered mass flow", fmt(summary.get("delivered_mass_flow_kg_s"), "g/s", 1e3))
    bal = summary["balance"]
    table.add_row("mass / energy residual", f"{bal['mass_residual']:.1e} / {bal['energy_residual']:.1e}")
    table.add_row("cycles, wall time", f"{summary['cycles']}, {summary['wall_time_s']:.2f} s")
    console.print(table)
    console.print(f"results in {out_dir}/")


@app.command()
def pss(
    model: Path,
    out: Annotated[Path | None, typer.Option(help="Result folder (default results/<model name>_pss)")] = None,
    set_: SetOption = None,
    params: ParamsOption = None,
    sweep: Annotated[str | None, typer.Option(help="Continuation PATH=START:STOP:N, e.g. "
                                                 "chambers.heater.wall.temperature='200 degC:300 degC:6'")] = None,
    intervals: Annotated[int, typer.Option(help="Collocation intervals per cycle")] = 120,
    degree: Annotated[int, typer.Option(help="Collocation degree")] = 3,
    scheme: Annotated[str, typer.Option(help="radau or legendre")] = "radau",
    floquet: Annotated[bool, typer.Option(help="Floquet multipliers (stability) from the collocation equations")] = True,
    shooting_check: Annotated[bool, typer.Option(help="Cross-check by Newton shooting on the exact flow "
                                                      "(CVODES sensitivities; ~1-3 s more)")] = False,
    plots: Annotated[bool, typer.Option(help="Write PNG plots")] = True,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show the solver's iterations")] = False,
) -> None:
    """Periodic steady state of MODEL by direct collocation (free period, periodicity, stability)."""
    from .periodic.pss import PSSOptions, periodic_steady_state
    from .results import prepare_dir, write_common, write_json

    if scheme not in ("radau", "legendre"):
        err_console.print(f"[red]error:[/red] --scheme {scheme!r}: allowed values are 'radau' and 'legendre'")
        raise typer.Exit(2)
    config, engine = _load(model, set_, params)
    out_dir = prepare_dir(out or Path("results") / f"{config.name}_pss")
    options = PSSOptions(n_intervals=intervals, degree=degree, scheme=scheme, floquet=floquet,
                         shooting_check=shooting_check, verbose=verbose)
    if sweep:
        _pss_sweep(engine, sweep, options, out_dir, plots)
        return
    with console.status("solving for the periodic cycle ..."):
        result = periodic_steady_state(engine, options=options)
    summary = result.summary()
    write_common(out_dir, engine, result.p, {"mode": "pss"})
    write_json(out_dir / "summary.json", summary)
    if result.cycle is not None:
        result.cycle.frame().to_csv(out_dir / "cycle.csv", index=False, float_format="%.9g")
        if plots:
            from .plots import plot_pv_loops, plot_timeseries

            y = result.cycle.output_array()
            plot_timeseries(engine, result.cycle.t, y, out_dir / "cycle.png", title=f"{config.name}: periodic cycle")
            works = {k: v.get("indicated_work_j") for k, v in summary["chambers"].items() if "indicated_work_j" in v}
            plot_pv_loops(engine, y, out_dir / "pv_loops.png", works)
        _print_summary(summary, out_dir)
        stab = summary.get("stability")
        if stab and stab.get("spectral_radius") is not None:
            console.print(f"Floquet: largest |multiplier| {stab['spectral_radius']:.4f} -> "
                          f"{'stable' if stab['stable'] else '[red]UNSTABLE[/red]'}")
    if not result.converged:
        err_console.print(f"[red]{result.verdict}:[/red] {result.message}")
        raise typer.Exit(1)


def _pss_sweep(engine, text: str, options, out_dir: Path, plots: bool) -> None:
    import pandas as pd

    from .periodic.sweep import SweepSpec, pss_sweep, transitions
    from .results import write_common, write_json

    try:
        spec = SweepSpec.parse(engine, text)
    except ValueError as exc:
        err_console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(2) from None

    def progress(k, value, result):
        console.print(f"  {spec.path} = {value:.6g}: {result.verdict}, {result.message}")

    rows, _ = pss_sweep(engine, spec, options, progress=progress)
    frame = pd.DataFrame(rows)
    frame.to_csv(out_dir / "sweep.csv", index=False, float_format="%.9g")
    notes = transitions(rows, spec.path)
    write_common(out_dir, engine, engine.p_values, {"mode": "pss_sweep", "sweep": text})
    write_json(out_dir / "sweep.json", {"path": spec.path, "rows": rows, "transitions": notes})
    if plots:
        from .plots import plot_sweep

        plot_sweep(frame, spec.path, out_dir / "sweep.png")
    for note in notes:
        console.print(f"[yellow]{note}[/yellow]")
    console.print(f"results in {out_dir}/")


@app.command()
def calibrate(
    study: Path,
    out: Annotated[Path, typer.Option(help="Result folder")] = Path("results/calibration"),
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show IPOPT's iterations")] = False,
) -> None:
    """Least-squares fit of model parameters (friction, losses, ...) to experimental records (STUDY.yaml)."""
    try:
        from .calibration import calibrate_command
    except ImportError as exc:  # pragma: no cover - only while the calibration package is incomplete
        err_console.print(f"[red]error:[/red] calibration is not available in this build ({exc})")
        raise typer.Exit(2) from None
    raise typer.Exit(calibrate_command(str(study), str(out), verbose=verbose))


@app.command()
def verify(
    case: Annotated[list[str] | None, typer.Option("--case", help="Run only these cases")] = None,
    json_path: Annotated[Path | None, typer.Option("--json", help="Write results as JSON")] = None,
    plots: Annotated[Path | None, typer.Option("--plots", help="Folder for one PNG per case")] = None,
) -> None:
    """Run the verification suite (the paper's unit tests TUS) against independent references."""
    from . import verify as verification

    code = verification.run_suite(case or None, str(json_path) if json_path else None,
                                  str(plots) if plots else None, echo=typer.echo)
    raise typer.Exit(code)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
