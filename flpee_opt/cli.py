"""Command-line interface: ``flpee check``, ``simulate``, ``pss``, ``calibrate``, ``validate``, ``verify`` here,
and the commands registered by other modules at the end of this file: ``dashboard``
(:mod:`flpee_opt.dashboard.cli`), ``study run`` / ``study worker`` / ``study report``
(:mod:`flpee_opt.design.study`) and ``optimize`` (:mod:`flpee_opt.design.optimize_report`).

Every command checks its options at the boundary (:mod:`flpee_opt.cli_errors`): a bad option, path or input
file ends with exit code 2 and an error that names it, the value and what is allowed; a failed run with exit
code 1, the solver's status and a hint; no Python traceback reaches the user for any input
(``flpee --debug ...`` or ``FLPEE_DEBUG=1`` shows it).  Result folders are written crash-safely
(:class:`flpee_opt.results.ResultFolder`).

A command of another module registers itself with one small block at the end of this file::

    from .dashboard.cli import register as _register_dashboard
    _register_dashboard(app)           # def register(app: typer.Typer) -> None: app.command("dashboard")(...)

The group class below gives such commands the same error handling without further code; they check their
options with :class:`flpee_opt.cli_errors.Options`, load engines with :func:`load_engine` and write result
folders with :class:`flpee_opt.results.ResultFolder`.  Add bad-input cases for a new command to
``tests/test_cli_errors.py`` (its last test lists the commands covered).
"""

from __future__ import annotations

import errno
import os
import re
import sys
import traceback
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.console import Console
from rich.table import Table
from typer.core import TyperGroup

from . import __version__
from .cli_errors import InputError, Options, SolverFailure, input_errors, os_error_message

try:  # typer >= 0.22 carries its own copy of click
    from typer._click import exceptions as _cx
    from typer.exceptions import Abort as _Abort
    from typer.exceptions import Exit as _Exit
except ImportError:  # pragma: no cover - typer 0.12-0.21 (pyproject allows >= 0.12) uses the click package
    from click import exceptions as _cx
    from click.exceptions import Abort as _Abort
    from click.exceptions import Exit as _Exit


_debug = {"on": False}  # set per call of the app by --debug


def _is_debug() -> bool:
    return _debug["on"] or os.environ.get("FLPEE_DEBUG", "").strip().lower() not in ("", "0", "false", "no")


def echo_error(label: str, message: str) -> None:
    """``label: message`` on stderr, without wrapping (one problem per line, as the message has them)."""
    typer.echo(f"{typer.style(label + ':', fg='red')} {message}", err=True)


def _given_value(args: list[str], param: Any) -> str | None:
    """The text given on the command line for an option (``--opt VALUE`` or ``--opt=VALUE``), if any."""
    for opt in getattr(param, "opts", None) or []:
        for i, arg in enumerate(args):
            if arg == opt and i + 1 < len(args):
                return args[i + 1]
            if arg.startswith(opt + "="):
                return arg[len(opt) + 1:]
    return None


def _usage_error_message(exc: _cx.UsageError, args: list[str] | None = None) -> str:
    """A click usage error (wrong type, unknown option, missing argument) in the format of the other errors."""
    ctx = exc.ctx
    command = " ".join(["flpee", *ctx.command_path.split()[1:]]) if ctx is not None else "flpee"
    name, message = "", exc.format_message().rstrip(".")
    if isinstance(exc, _cx.MissingParameter) and exc.param is not None:
        kind = "argument" if exc.param.param_type_name == "argument" else "option"
        name = _param_name(exc.param)
        message = f"missing {kind}"
    elif isinstance(exc, _cx.BadParameter) and exc.param is not None:
        name = _param_name(exc.param)
        message = exc.message.rstrip(".")
        given = _given_value(args or [], exc.param)
        if given is not None and repr(given) not in message:
            message += f" (got {given!r})"
    elif isinstance(exc, _cx.NoSuchOption):
        name, message = exc.option_name, "unknown option"
        if exc.possibilities:
            message += f" (did you mean {', '.join(sorted(exc.possibilities))}?)"
    lines = [f"invalid options of {command}:", f"  - {name}: {message}" if name else f"  - {message}"]
    lines.append(f"  (see '{command} --help')")
    return "\n".join(lines)


def _param_name(param: Any) -> str:
    """``--degree`` for an option, ``MODEL`` for an argument."""
    opts = getattr(param, "opts", None) or []
    if getattr(param, "param_type_name", "") == "option" and opts:
        return max(opts, key=len)
    return str(getattr(param, "name", "") or "").upper()


class FlpeeGroup(TyperGroup):
    """The ``flpee`` command group: the error handling of every command (its own and registered ones).

    * click's usage errors (wrong type, unknown option, missing argument) -> the common format, exit code 2;
    * :class:`InputError` and the package's input errors (engine, unit, record, study) -> exit code 2;
    * unreadable files (missing, a folder, no permission, binary) -> exit code 2;
    * :class:`SolverFailure` -> exit code 1 (status and hint); Ctrl-C -> exit code 130;
    * anything else -> 'internal error', exit code 1, the traceback only with ``--debug``.
    """

    def main(self, args: Any = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        args = list(sys.argv[1:] if args is None else args)
        _debug["on"] = "--debug" in args[: args.index("--") if "--" in args else len(args)]
        if _debug["on"]:  # accepted anywhere on the line, not only before the command
            args.remove("--debug")
        try:
            code = super().main(args, prog_name, complete_var, standalone_mode=False, **extra)
        except _cx.UsageError as exc:
            if type(exc).__name__ != "NoArgsIsHelpError":  # the help is already shown for a bare 'flpee'
                echo_error("error", _usage_error_message(exc, args))
            code = 2
        except _cx.ClickException as exc:
            exc.show()
            code = exc.exit_code
        except _Abort:
            echo_error("aborted", "no results written")
            code = 1
        if not standalone_mode:
            return code
        sys.exit(code if isinstance(code, int) else 0)

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except (_cx.ClickException, _Exit, _Abort):
            raise
        except KeyboardInterrupt:
            echo_error("interrupted", "no new results written (an earlier result in the folder is kept)")
            raise _Exit(130) from None
        except BrokenPipeError:  # 'flpee verify | head': the reader has gone, nothing to say
            try:
                os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            except (OSError, ValueError, AttributeError):  # pragma: no cover - no real stdout (test runners)
                pass
            raise _Exit(1) from None
        except Exception as exc:  # noqa: BLE001 - the one place where every error becomes a message and a code
            raise _Exit(_report(exc)) from None


_PATH_ERRNOS = {errno.ENOENT, errno.EISDIR, errno.ENOTDIR, errno.EACCES, errno.EPERM, errno.EEXIST,
                errno.ENAMETOOLONG, errno.ELOOP, errno.EROFS}  # a path given that cannot be used: bad input


def _report(exc: BaseException) -> int:
    """Print ``exc`` as a user-facing error and return the exit code."""
    if _is_debug():
        traceback.print_exception(exc)
    if isinstance(exc, input_errors()):
        echo_error("error", str(exc))
        return 2
    if isinstance(exc, UnicodeDecodeError) or (isinstance(exc, OSError) and exc.errno in _PATH_ERRNOS):
        echo_error("error", f"cannot read or write a file: {os_error_message(exc)}")
        return 2
    if isinstance(exc, OSError):  # disk full, I/O error, ...: not the input's fault
        echo_error("failed", f"{os_error_message(exc)}\n  hint: no new results were written; check the disk and "
                   "rerun")
        return 1
    if isinstance(exc, SolverFailure):
        echo_error("failed", str(exc))
        return 1
    from .simulate import SimulationError

    if isinstance(exc, SimulationError):
        echo_error("simulation failed", f"{exc}\n  hint: check the engine's initial state and parameters "
                   "('flpee check MODEL'); rerun with --debug for the details")
        return 1
    echo_error("internal error", f"{type(exc).__name__}: {exc}\n  this is a bug or an input the checks missed: "
               "please report it with the command line; rerun with --debug for the traceback")
    return 1


app = typer.Typer(cls=FlpeeGroup, add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="flpee_opt: model, verify, calibrate and optimise Free Liquid Piston Ericsson Engines.")
console = Console()
err_console = Console(stderr=True, soft_wrap=True)

SetOption = Annotated[list[str] | None, typer.Option("--set", help="Override PATH=VALUE, e.g. "
                                                        "--set columns.main.friction.dry_force='1 N'")]
ParamsOption = Annotated[list[Path] | None, typer.Option("--params", help="YAML overlay of parameter values "
                                                            "(e.g. calibrated.yaml)")]


def _note(text: str) -> None:
    typer.echo(typer.style(text, fg="yellow"), err=True)


def _version(value: bool) -> None:
    if value:
        console.print(f"flpee_opt {__version__}")
        raise typer.Exit()


@app.callback()
def main(version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True)] = False,
         debug: Annotated[bool, typer.Option("--debug", help="Show the Python traceback of an error "
                                                               "(also FLPEE_DEBUG=1)")] = False) -> None:
    """flpee_opt command line."""
    if debug:
        _debug["on"] = True


def check_model_inputs(opts: Options, model: Path | None, params: list[Path] | None) -> None:
    """The engine file and ``--params`` overlays must be readable text files (checked before YAML parsing)."""
    opts.input_file("MODEL", model, "an engine file (YAML)")
    for overlay in params or []:
        opts.input_file("--params", overlay, "a parameter overlay (YAML)")


MAX_SAMPLES = 2e7  # output samples of one simulation (a time series of ~10 outputs: a few GB beyond)


def default_out(name: str, suffix: str = "") -> Path:
    """``results/<engine name><suffix>``, the name made safe as one folder name (no '/', no '..')."""
    safe = re.sub(r"[^\w.+-]+", "_", name).strip("._") or "engine"
    return Path("results") / f"{safe}{suffix}"


def _overlay_problems(path: Path) -> list[tuple[str, str, Any]]:
    """A ``--params`` overlay maps parameter paths to values; a list (a whole engine file given as overlay, a
    list of columns ...) would replace a section of the engine silently."""
    import yaml

    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return []  # reported with the file's name by config.load_model
    if not isinstance(data, dict):
        return []
    data = data.get("parameters", data) if isinstance(data.get("parameters", data), dict) else data
    lists: list[str] = []

    def walk(node: dict, prefix: str) -> None:
        for key, value in node.items():
            full = f"{prefix}.{key}" if prefix else str(key)
            if isinstance(value, dict):
                walk(value, full)
            elif isinstance(value, list):
                lists.append(full)

    walk(data, "")
    if not lists:
        return []
    message = (f"{', '.join(lists)}: {'lists' if len(lists) > 1 else 'a list'}, not parameter values (an overlay "
               "maps parameter paths to values, like the calibrated.yaml of 'flpee calibrate'; an engine file?)")
    return [("--params", message, path)]


def load_engine(model: Path, sets: list[str] | None = None, params: list[Path] | None = None):
    """Load, validate and build an engine; errors are :class:`InputError`/``ModelError`` (exit code 2)."""
    from .config import load_model
    from .model import build_engine

    opts = Options("the engine file")
    check_model_inputs(opts, model, params)
    if opts.problems:
        raise InputError(opts.problems, "invalid input files")
    problems = [p for overlay in params or [] for p in _overlay_problems(Path(overlay))]
    if problems:
        raise InputError(problems, "invalid parameter overlay")
    config = load_model(model, sets or [], params or [])
    return config, build_engine(config)


_load = load_engine


@app.command()
def check(model: Path, set_: SetOption = None, params: ParamsOption = None) -> None:
    """Validate MODEL and print every resolved parameter with its SI unit."""
    config, engine = load_engine(model, set_, params)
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
    from .results import ResultFolder, write_common
    from .simulate import Simulator
    from .summary import cycle_summary

    opts = Options("flpee simulate")
    check_model_inputs(opts, model, params)
    opts.number("--t-end", t_end, gt=0)
    opts.number("--output-step", output_step, gt=0)
    opts.number("--tolerance", tolerance, gt=0, lt=1)
    opts.integer("--max-cycles", max_cycles, ge=2)
    opts.output_dir("--out", out)
    opts.conflict(t_end is not None and until_periodic, "--t-end", "--until-periodic")
    opts.requires(tolerance is not None and not until_periodic, "--tolerance", "--until-periodic")
    opts.requires(max_cycles is not None and not until_periodic, "--max-cycles", "--until-periodic")
    opts.done()
    config, engine = load_engine(model, set_, params)
    if until_periodic and not config.columns:
        raise InputError([("MODEL", ("the engine has no liquid column, so no piston cycle to become periodic: "
                                    "use --t-end"), model)], "invalid options of flpee simulate")
    horizon = t_end if t_end is not None else None if until_periodic else config.simulation.t_end
    step = output_step if output_step is not None else config.simulation.output_step
    if output_step is not None and horizon is not None and output_step > horizon:
        raise InputError([("--output-step", f"must not exceed the simulated time {horizon:g} s", output_step)],
                         "invalid options of flpee simulate")
    if until_periodic and max_cycles is not None and max_cycles < config.simulation.min_cycles:
        message = (f"must be at least the engine's simulation.min_cycles {config.simulation.min_cycles} (the periodicity "
                   "test needs that many cycles)")
        raise InputError([("--max-cycles", message, max_cycles)], "invalid options of flpee simulate")
    if horizon is not None and horizon / step > MAX_SAMPLES:
        name, value = ("--output-step", output_step) if output_step is not None else ("--t-end", horizon)
        message = (f"{horizon:g} s at an output step of {step:g} s are {horizon / step:.3g} samples, more than "
                   f"{MAX_SAMPLES:.0e}: give a larger --output-step or a shorter --t-end")
        raise InputError([(name, message, value)], "invalid options of flpee simulate")
    folder = ResultFolder(out or default_out(config.name), echo=_note)
    sim = Simulator(engine)

    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = [TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[info]}"),
               TimeElapsedColumn()]
    with folder:
        with Progress(*columns, console=err_console, disable=quiet, transient=True) as bar:
            total = max_cycles or config.simulation.max_cycles
            task = bar.add_task("cycles" if until_periodic else "simulating",
                                total=total if until_periodic else None, info="")

            def progress(n: int, t: float, estimate: float) -> None:
                bar.update(task, completed=n, info=f"t = {t:.2f} s, distance {estimate:.1e}")

            result = sim.run(t_end=t_end, until_periodic=until_periodic, output_step=output_step,
                             tolerance=tolerance, max_cycles=max_cycles, progress=progress)

        summary = cycle_summary(result)
        summary["solver"] = {"integrator": "cvodes (BDF, exact Jacobian)", "rtol": sim.rtol, "atol": sim.atol,
                             "output_step_s": output_step or config.simulation.output_step,
                             "steps": result.n_steps, "integrator_calls": sim.n_calls,
                             "periodic_tolerance": tolerance or config.simulation.periodic_tolerance,
                             "status": result.status, "message": result.message}
        out_dir = folder.path
        write_common(out_dir, engine, result.p, {"mode": "until_periodic" if until_periodic else "t_end"})
        frame = result.frame()
        frame.to_csv(out_dir / "timeseries.csv", index=False, float_format="%.9g")
        _write_cycles(result, out_dir / "cycles.csv")
        if plots and len(result.t):
            from .plots import plot_convergence, plot_pv_loops, plot_timeseries

            y = result.output_array()
            plot_timeseries(engine, result.t, y, out_dir / "timeseries.png",
                            title=f"{config.name}: {result.message}")
            if len(result.sections) >= 2:
                t_a, t_b = result.sections[-2][0], result.sections[-1][0]
                sel = (result.t >= t_a - 1e-12) & (result.t <= t_b + 1e-12)
                works = {k: v.get("indicated_work_j") for k, v in summary["chambers"].items()
                         if "indicated_work_j" in v}
                plot_pv_loops(engine, y[sel], out_dir / "pv_loops.png", works)
            if result.convergence:
                plot_convergence(result.convergence, out_dir / "convergence.png",
                                 tolerance or config.simulation.periodic_tolerance)
        out_dir = folder.commit(summary)
    _print_summary(summary, out_dir)
    if result.status == "stopped":
        echo_error("run stopped", f"{result.message}\n  hint: the engine left its physical range; check the "
                   "initial state and the valve settings with 'flpee check'")
        raise typer.Exit(1)
    if until_periodic and not result.converged:
        hint = ("the engine does not run on its own: check the heater temperature, the valve settings and the losses"
                if result.status == "no_cycle" else "raise --max-cycles or --tolerance, or look at convergence.png")
        echo_error("not periodic", f"{result.message} (status: {result.status})\n  hint: {hint}")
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


SCHEMES = ("radau", "legendre")
MAX_DEGREE = 9  # CasADi's collocation points exist for degrees 1 to 9
MAX_INTERVALS = 10000


@app.command()
def pss(
    model: Path,
    out: Annotated[Path | None, typer.Option(help="Result folder (default results/<model name>_pss)")] = None,
    set_: SetOption = None,
    params: ParamsOption = None,
    sweep: Annotated[str | None, typer.Option(help="Continuation PATH=START:STOP:N, e.g. "
                                                 "chambers.heater.wall.temperature='200 degC:300 degC:6'")] = None,
    intervals: Annotated[int, typer.Option(help="Collocation intervals per cycle")] = 120,
    degree: Annotated[int, typer.Option(help="Collocation degree (1 to 9)")] = 3,
    scheme: Annotated[str, typer.Option(help="radau or legendre")] = "radau",
    floquet: Annotated[bool, typer.Option(help="Floquet multipliers (stability) from the collocation equations")] = True,
    shooting_check: Annotated[bool, typer.Option(help="Cross-check by Newton shooting on the exact flow "
                                                      "(CVODES sensitivities; ~1-3 s more)")] = False,
    sensitivities: Annotated[bool, typer.Option(help="d(net power, efficiency, period)/d(every parameter) from "
                                                     "one solve of the collocation system: sensitivities.csv "
                                                     "and .png")] = False,
    plots: Annotated[bool, typer.Option(help="Write PNG plots")] = True,
    verbose: Annotated[bool, typer.Option("--verbose", "-v", help="Show the solver's iterations")] = False,
) -> None:
    """Periodic steady state of MODEL by direct collocation (free period, periodicity, stability)."""
    from .periodic.pss import PSSOptions, periodic_steady_state
    from .results import ResultFolder, write_common

    opts = Options("flpee pss")
    check_model_inputs(opts, model, params)
    scheme = opts.choice("--scheme", scheme, SCHEMES)
    opts.integer("--intervals", intervals, ge=1, le=MAX_INTERVALS,
                 why="memory grows with the mesh, ~0.3 GB at 2000 intervals")
    opts.integer("--degree", degree, ge=1, le=MAX_DEGREE, why="degrees of CasADi's collocation points")
    opts.output_dir("--out", out)
    if sweep is not None:
        sweep_syntax(opts, sweep)
        if sensitivities:
            opts.problem("--sensitivities", "is for one cycle, not a --sweep (run it at the point of interest)",
                         sensitivities)
    opts.done()
    config, engine = load_engine(model, set_, params)
    if not config.columns:
        raise InputError([("MODEL", ("the engine has no liquid column, so no piston cycle to solve for: simulate it "
                                    "with 'flpee simulate --t-end'"), model)], "invalid options of flpee pss")
    spec = parse_sweep(engine, sweep, engine_accepts(model, set_, params)) if sweep is not None else None
    folder = ResultFolder(out or default_out(config.name, "_pss"), echo=_note)
    options = PSSOptions(n_intervals=intervals, degree=degree, scheme=scheme, floquet=floquet,
                         shooting_check=shooting_check, verbose=verbose)
    if spec is not None:
        _pss_sweep(engine, spec, sweep, options, folder, plots)
        return
    with folder:
        with console.status("solving for the periodic cycle ..."):
            result = periodic_steady_state(engine, options=options)
        summary = result.summary()
        write_common(folder.path, engine, result.p, {"mode": "pss"})
        if result.cycle is not None:
            result.cycle.frame().to_csv(folder.path / "cycle.csv", index=False, float_format="%.9g")
            if plots:
                from .plots import plot_pv_loops, plot_timeseries

                y = result.cycle.output_array()
                plot_timeseries(engine, result.cycle.t, y, folder.path / "cycle.png",
                                title=f"{config.name}: periodic cycle")
                works = {k: v.get("indicated_work_j") for k, v in summary["chambers"].items()
                         if "indicated_work_j" in v}
                plot_pv_loops(engine, y, folder.path / "pv_loops.png", works)
            if sensitivities:
                _write_sensitivities(result, folder.path, plots)
        out_dir = folder.commit(summary)
    if result.cycle is not None:
        _print_summary(summary, out_dir)
        stab = summary.get("stability")
        if stab and stab.get("spectral_radius") is not None:
            console.print(f"Floquet: largest |multiplier| {stab['spectral_radius']:.4f} -> "
                          f"{'stable' if stab['stable'] else '[red]UNSTABLE[/red]'}")
    else:
        console.print(f"results in {out_dir}/")
    if not result.converged:
        status = (summary.get("solver") or {}).get("status")
        echo_error(result.verdict, f"{result.message}" + (f" (status: {status})" if status else "")
                   + "\n  hint: simulate the engine ('flpee simulate --until-periodic') to see whether it runs; "
                   "more --intervals or a longer warm-up help a cycle the solver misses")
        raise typer.Exit(1)


def _write_sensitivities(result, out_dir: Path, plots: bool) -> None:
    """sensitivities.csv (every parameter: value, derivative and elasticity of net power, efficiency and
    period) and sensitivities.png (the largest elasticities of net power and efficiency)."""
    import pandas as pd

    sens = result.sensitivities()
    pd.DataFrame(sens.rows()).to_csv(out_dir / "sensitivities.csv", index=False, float_format="%.9g")
    if plots:
        from .plots import plot_sensitivities

        plot_sensitivities(sens, out_dir / "sensitivities.png", title=f"{result.engine.config.name}: elasticities")
    table = Table(title="largest elasticities of the net power (relative change per relative change)")
    table.add_column("parameter")
    table.add_column("d ln P / d ln p", justify="right")
    for path, value in sens.largest("net_power_w", 10):
        table.add_row(path, f"{value:+.3f}")
    console.print(table)


def sweep_syntax(opts: Options, text: str) -> None:
    """The form ``PATH=START:STOP:N`` of ``--sweep`` (before the engine is loaded)."""
    example = "e.g. chambers.heater.wall.temperature='200 degC:300 degC:6'"
    if "=" not in text or not text.split("=", 1)[0].strip():
        opts.problem("--sweep", f"expected PATH=START:STOP:N, {example}", text)
        return
    parts = text.split("=", 1)[1].split(":")
    if len(parts) != 3 or not all(part.strip() for part in parts):
        opts.problem("--sweep", f"expected PATH=START:STOP:N with three parts after '=', {example}", text)
        return
    count = parts[2].strip()
    try:
        n = int(count)
    except ValueError:
        opts.problem("--sweep", f"N must be a whole number of points, {example}", count)
        return
    opts.integer("--sweep", n, ge=2, le=1000, why="N, the number of points")


def parse_sweep(engine, text: str, accepts=None):
    """``--sweep PATH=START:STOP:N`` against the engine: a known parameter, START and STOP in its unit, finite
    and within its bounds, START != STOP; ``accepts(path, value)`` (optional) returns why the engine file
    rejects an end value (its cross-field rules, strict bounds), or None.  Returns a
    :class:`~flpee_opt.periodic.sweep.SweepSpec`."""
    from .periodic.sweep import SweepSpec
    from .units import SI_UNITS, UnitError, to_si

    path, rest = (part.strip() for part in text.split("=", 1))
    start, stop, count = (part.strip() for part in rest.split(":"))
    try:
        info = engine.parameters[engine.param_index(path)]
    except KeyError:
        raise InputError([("--sweep", "unknown parameter (see 'flpee check MODEL' for the list)", path)],
                         "invalid options of flpee pss") from None
    unit = SI_UNITS[info.dimension] or "no unit"
    opts = Options("flpee pss")
    values = []
    for which, item in (("START", start), ("STOP", stop)):
        try:
            value = to_si(item, info.dimension)
        except UnitError as exc:
            opts.problem(f"--sweep {which}", f"{exc} ({path} is a {info.dimension}, unit {unit!r})", item)
            continue
        before = len(opts.problems)
        opts.number(f"--sweep {which}", value, **_bounds(info.lower, info.upper),
                    why=f"{path} in SI ({unit}); the engine file's bounds")
        why = accepts(path, value) if accepts is not None and len(opts.problems) == before else None
        if why:
            opts.problem(f"--sweep {which}", f"the engine rejects {path} = {value:.6g} {unit}: {why}", item)
        values.append(value)
    if len(values) == 2 and values[0] == values[1]:
        opts.problem("--sweep", "START and STOP are equal: nothing to sweep", text)
    opts.done()
    return SweepSpec(path, np.linspace(values[0], values[1], int(count)))


def engine_accepts(model: Path, sets: list[str] | None, params: list[Path] | None):
    """``accepts(path, value)`` for :func:`parse_sweep`: loads the engine file with ``path`` set to the SI ``value``
    and returns its first complaint (None when the engine file accepts it)."""
    from .config import ModelError, load_model

    def accepts(path: str, value: float) -> str | None:
        try:
            load_model(model, [*(sets or []), f"{path}={value!r}"], params or [])
        except ModelError as exc:
            lines = [line.strip().removeprefix("- ") for line in str(exc).splitlines()[1:]] or [str(exc)]
            return lines[0].split(" [from --set")[0]
        return None

    return accepts


def _bounds(lower: float, upper: float) -> dict[str, float]:
    """Bounds of a parameter as keyword arguments of :meth:`Options.number` (the parameter table does not say
    which bounds are strict; an excluded end point is left to the solver's checks)."""
    out = {}
    if np.isfinite(lower):
        out["ge"] = lower
    if np.isfinite(upper):
        out["le"] = upper
    return out


def _pss_sweep(engine, spec, text: str, options, folder, plots: bool) -> None:
    import pandas as pd

    from .periodic.sweep import pss_sweep, transitions
    from .results import write_common, write_json

    def progress(k, value, result):
        console.print(f"  {spec.path} = {value:.6g}: {result.verdict}, {result.message}")

    with folder:
        rows, _ = pss_sweep(engine, spec, options, progress=progress)
        frame = pd.DataFrame(rows)
        frame.to_csv(folder.path / "sweep.csv", index=False, float_format="%.9g")
        notes = transitions(rows, spec.path)
        write_common(folder.path, engine, engine.p_values, {"mode": "pss_sweep", "sweep": text})
        write_json(folder.path / "sweep.json", {"path": spec.path, "rows": rows, "transitions": notes})
        if plots:
            from .plots import plot_sweep

            plot_sweep(frame, spec.path, folder.path / "sweep.png")
        verdicts = [row.get("verdict") for row in rows]
        summary = {"model": engine.config.name, "mode": "pss_sweep", "sweep": text, "path": spec.path,
                   "values": spec.values, "points": len(rows),
                   "verdicts": {v: verdicts.count(v) for v in dict.fromkeys(verdicts)}, "transitions": notes}
        out_dir = folder.commit(summary)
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
    from .results import ResultFolder

    opts = Options("flpee calibrate")
    opts.input_file("STUDY", study, "a study file (YAML)")
    opts.output_dir("--out", out)
    opts.done()
    from .calibration import calibrate_command

    folder = ResultFolder(out, echo=_note)
    with folder:
        # the study writes into the staging folder (results.prepare_dir), calibration.json last
        code = calibrate_command(str(study), str(out), verbose=verbose)
        if code != 2 and any(folder.path.iterdir()):
            folder.commit()
    raise typer.Exit(code)


@app.command()
def validate(
    study: Path,
    out: Annotated[Path, typer.Option(help="Result folder")] = Path("results/validation"),
    params: ParamsOption = None,
) -> None:
    """Compare records of a running engine with the model (STUDY.yaml): the paper's indicators, overlays, report.
    Exit code 0 when every indicator is within the study's tolerances, 1 otherwise, 2 for invalid input."""
    opts = Options("flpee validate")
    opts.input_file("STUDY", study, "a validation study (YAML)")
    for overlay in params or []:
        opts.input_file("--params", overlay, "a parameter overlay (YAML)")
    opts.output_dir("--out", out)
    opts.done()
    from .results import ResultFolder
    from .validation.command import validate_command

    folder = ResultFolder(out, echo=_note)
    with folder:  # the report is written into the staging folder (results.prepare_dir), then moved into place
        code = validate_command(str(study), str(out), [str(p) for p in params or []])
        if code != 2 and any(folder.path.iterdir()):
            folder.commit()
    raise typer.Exit(code)


@app.command()
def verify(
    case: Annotated[list[str] | None, typer.Option("--case", help="Run only these cases")] = None,
    json_path: Annotated[Path | None, typer.Option("--json", help="Write results as JSON")] = None,
    plots: Annotated[Path | None, typer.Option("--plots", help="Folder for one PNG per case")] = None,
) -> None:
    """Run the verification suite (the paper's unit tests TUS) against independent references."""
    from . import verification

    opts = Options("flpee verify")
    known = verification.list_cases()
    names = [opts.choice("--case", name, known) for name in case or []]
    opts.output_file("--json", json_path)
    opts.output_dir("--plots", plots)
    opts.done()
    tmp = None
    if json_path is not None:  # written to a temporary name and moved into place
        tmp = json_path.with_name(f".{json_path.name}.tmp-{os.getpid()}")
    try:
        code = verification.run_suite(names or None, str(tmp) if tmp else None,
                                      str(plots) if plots else None, echo=typer.echo)
        if tmp is not None and tmp.exists():
            os.replace(tmp, json_path)
    finally:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
    if code:
        echo_error("verification failed", "some quantities are outside their tolerance (table above)")
    raise typer.Exit(code)


# --------------------------------------------------------------------------------------------------
# commands of other modules register here (one small block each)
# --------------------------------------------------------------------------------------------------
from .dashboard.cli import register as _register_dashboard

_register_dashboard(app)  # flpee dashboard [RECORDS_DIR] [--port P] [--engine MODEL] [--replay RECORD]

from .design.study import register as _register_study

_register_study(app)  # flpee study run STUDY.yaml [--out DIR] [--jobs N] [--storage URL]; flpee study report DIR

from .design.optimize_report import register as _register_optimize

_register_optimize(app)  # flpee optimize STUDY.yaml [--out DIR] [--starts N] [--verify]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
