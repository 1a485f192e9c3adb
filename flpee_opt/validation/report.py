"""The validation report folder.

``report.md``            per record: verdict, the indicator table (measured with its cycle-to-cycle scatter,
                         model, error, relative error, percentage deviation, flags) and the figures
``validation.json``      every indicator with every figure of :func:`~flpee_opt.validation.study.compare`
``overlay_<rec>.png``    time series per channel: experiment solid, model dashed (the paper's style)
``cycle_<rec>.png``      cycle-averaged overlays: the measured cycles folded on their period (mean and
                         +-2 scatter band) against the model's cycle folded by the same code
``pv_<rec>.png``         p-V loops of measurement and model where a chamber's volume is known from levels
``model_resolved.yaml``, ``run.json``  the study's resolved engine, command and versions (``write_common``);
``model_<rec>.yaml``     the resolved engine of each record (its ``set:`` overrides applied)
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..results import json_ready, prepare_dir, resolved_model, write_common, write_json
from . import indicators as ind

_DISPLAY = {"m": ("mm", 1e3), "Pa": ("kPa", 1e-3), "Pa/s": ("kPa/s", 1e-3), "Hz": ("Hz", 1.0), "W": ("W", 1.0),
            "K": ("K", 1.0), "kg/s": ("g/s", 1e3), "W/s": ("W/s", 1.0)}


def display(value: float | None, unit: str, digits: int = 4) -> str:
    if value is None or not math.isfinite(value):
        return "n/a"
    name, scale = _DISPLAY.get(unit, (unit, 1.0))
    return f"{value * scale:.{digits}g} {name}"


def _label(unit: str) -> tuple[str, float]:
    return _DISPLAY.get(unit, (unit, 1.0))


def record_json(rv) -> dict[str, Any]:
    out: dict[str, Any] = {"verdict": rv.verdict, "message": rv.message, "passed": rv.passed,
                           "source": rv.record.source, "prediction": rv.entry.prediction,
                           "record_engine": str(rv.record.engine_path) if rv.record.engine_path else None,
                           "window_s": list(rv.window), "rise_window_s": list(rv.rise_window) if rv.rise_window else None,
                           "set": {k: v for k, v in rv.record.overrides()},
                           "channels": {c.name: {"measures": c.resolved.output, "gauge": c.resolved.gauge,
                                                 "offset_removed_si": c.offset, "float_sink_s2": c.float_sink}
                                        for c in rv.channels},
                           "preprocessing": list(rv.record.history), "timings_s": rv.timings,
                           "indicators": rv.indicators}
    if rv.record.meta.synthetic:
        out["synthetic_truth"] = rv.record.meta.synthetic
    if rv.pss is not None:
        s = rv.pss.summary()
        out["periodic_cycle"] = {k: s.get(k) for k in ("status", "message", "period_s", "frequency_hz", "net_power_w",
                                                       "pneumatic_power_w", "heat_input_w", "efficiency", "columns",
                                                       "chambers", "stability")}
    out["flagged"] = [k for k, v in rv.indicators.items() if v["significant"]]
    out["outside_tolerance"] = [k for k, v in rv.indicators.items() if not v["within_tolerance"]]
    return out


def write_report(result, out: Path, params=None, plots: bool = True, command: list[str] | None = None) -> None:
    out = prepare_dir(out)
    files: list[str] = []
    first = result.records[0]
    write_common(out, first.engine, first.engine.p_values,
                 {"mode": "validate", "study": str(result.path), "params": [str(p) for p in params or []]})
    files += ["model_resolved.yaml", "run.json"]
    if command is not None:
        import json

        run = json.loads((out / "run.json").read_text())
        run["command"] = " ".join(command)
        write_json(out / "run.json", run)
    data: dict[str, Any] = {"study": result.study.name, "description": result.study.description,
                            "study_file": str(result.path), "passed": result.passed,
                            "exit_code": result.exit_code, "params": [str(p) for p in params or []],
                            "records": {}}
    for rv in result.records:
        (out / f"model_{rv.name}.yaml").write_text(yaml.safe_dump(json_ready(resolved_model(rv.engine)), sort_keys=False))
        files.append(f"model_{rv.name}.yaml")
        data["records"][rv.name] = record_json(rv)
        rv_files = []
        if plots and rv.prediction is not None:
            rv_files.append(plot_overlay(rv, out / f"overlay_{rv.name}.png"))
            rv_files.append(plot_cycle(rv, out / f"cycle_{rv.name}.png"))
            pv = plot_pv(rv, out / f"pv_{rv.name}.png")
            if pv:
                rv_files.append(pv)
        data["records"][rv.name]["figures"] = rv_files
        files += rv_files
    files += ["validation.json", "report.md"]
    data["files"] = files
    write_json(out / "validation.json", data)
    (out / "report.md").write_text(markdown(result, data))
    result.out_dir = out
    result.files = files


def markdown(result, data: dict[str, Any]) -> str:
    s = result.study
    lines = [f"# Validation: {s.name}", ""]
    if s.description:
        lines += [s.description, ""]
    lines += [(f"Study `{result.path}`, engine `{s.engine}`.  Verdict: **{'PASS' if result.passed else 'FAIL'}** "
               "(every indicator within the study's tolerance)."), "",
              ("Errors are model - measured.  *scatter*: the measured engine's cycle-to-cycle standard deviation; "
               "*z*: error / combined standard error of the two cycle means; **flag** when |z| > "
               f"{s.analysis.uncertainty_factor:g} (the difference is not the noise); *in scatter*: |error| <= "
               f"{s.analysis.scatter_factor:g} x scatter (the model lies inside the experiment's own spread)."), ""]
    for rv in result.records:
        rj = data["records"][rv.name]
        lines += [f"## {rv.name}", "", f"`{rv.record.source}` ({rv.entry.prediction} prediction): {rv.message}", ""]
        if rv.record.meta.synthetic:
            lines += [("*Synthetic record* (generated from a perturbed model with noise, offsets and the float "
                       f"artefact; truth: `{rv.record.meta.synthetic.get('truth')}`)."), ""]
        if rv.verdict != "compared":
            lines += [f"**{rv.verdict.replace('_', ' ').upper()}**: {rv.message}.  No indicators.", ""]
            continue
        lines += [("| indicator | measured | scatter | model | error | rel. error | % dev. | z | flag | in scatter "
                   "| tolerance | pass |"), "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for key, v in rv.indicators.items():
            u = v["unit"]
            flag = ("**" + v["direction"] + "**") if v["significant"] else ""
            extra = ""
            if "model_without_float_artefact" in v:
                extra = f" ({display(v['model_without_float_artefact'], u)} without float)"
            lines.append(
                f"| {key} | {display(v['measured'], u)} | {display(v['measured_scatter'], u, 2)} | "
                f"{display(v['model'], u)}{extra} | {display(v['error'], u, 3)} | {v['relative_error']:.2%} | "
                f"{v['percentage_deviation']:+.2f} | {v['error_over_std_error']:+.1f} | {flag} | "
                f"{'yes' if v['within_scatter'] else 'no'} | {v['tolerance']} | "
                f"{'yes' if v['within_tolerance'] else '**NO**'} |")
        lines.append("")
        for fig in rj.get("figures", []):
            lines += [f"![{fig}]({fig})", ""]
    return "\n".join(lines) + "\n"


def _colors():
    import matplotlib.pyplot as plt

    return plt.rcParams["axes.prop_cycle"].by_key()["color"]


def plot_overlay(rv, path: Path) -> str:
    """Per channel: experiment solid, model dashed (a transient prediction, or the cycle phased on the first
    measured cycle), over the comparison window; the start-up window of a transient record in full."""
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    chans = rv.channels
    fig, axes = plt.subplots(len(chans), 1, figsize=(9, 2.2 * len(chans) + 0.6), sharex=True, squeeze=False)
    t = rv.record.t
    if rv.entry.prediction == "transient":
        sel = np.ones(len(t), dtype=bool)
    else:
        lo = rv.window[0]
        sel = (t >= lo) & (t <= min(rv.window[1], lo + 10.0 / max(_freq(rv), 1e-3)))
    colors = _colors()
    for k, (ax, c) in enumerate(zip(axes[:, 0], chans)):
        name, scale = _label(c.resolved.unit_si)
        col = colors[k % len(colors)]
        ax.plot(t[sel], scale * rv.measured[c.name][sel], "-", color=col, lw=1.0, label="experiment")
        ax.plot(t[sel], scale * rv.prediction.readings[c.name][sel], "--", color="k", lw=1.0, label="model")
        ax.set_ylabel(f"{c.name} ({name})", fontsize=8)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(loc="upper right", fontsize=8, ncol=2)
    axes[-1, 0].set_xlabel("time (s)")
    save_figure(fig, path, f"{rv.name}: experiment (solid) vs model (dashed, {rv.prediction.kind})")
    return path.name


def _freq(rv) -> float:
    b = rv.bounds_measured
    return 1.0 / float(np.mean(np.diff(b))) if len(b) > 1 else 1.0


def plot_cycle(rv, path: Path) -> str:
    """Cycle-averaged overlays: measured cycles folded on their period (mean, +-2 scatter band) against the
    model folded by the same code, per channel, against the phase; for a transient record also the periodic
    cycle (dotted)."""
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    chans = rv.channels
    ncol = 2 if len(chans) > 2 else 1
    nrow = math.ceil(len(chans) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.2 * ncol, 2.6 * nrow + 0.5), squeeze=False)
    t = rv.record.t
    colors = _colors()
    cyc = None  # a transient record also shows the periodic cycle the engine settles on
    if rv.prediction.kind == "transient" and rv.cycle_prediction is not None:
        cb = ind.rising_crossings(t, rv.cycle_prediction.readings[rv.cycle_channel], rv.hysteresis, level=rv.mid_level)
        cyc = cb[(cb >= rv.window[0]) & (cb <= rv.window[1])]
        cyc = cyc if len(cyc) > 1 else None
    for k, c in enumerate(chans):
        ax = axes[k // ncol, k % ncol]
        name, scale = _label(c.resolved.unit_si)
        col = colors[k % len(colors)]
        phase, rows = ind.fold(t, rv.measured[c.name], rv.bounds_measured)
        _, mrows = ind.fold(t, rv.prediction.readings[c.name], rv.bounds_model)
        mean, std = rows.mean(axis=0), rows.std(axis=0, ddof=1) if len(rows) > 1 else np.zeros(rows.shape[1])
        ax.fill_between(phase, scale * (mean - 2 * std), scale * (mean + 2 * std), color=col, alpha=0.25, lw=0,
                        label="experiment +-2 scatter")
        ax.plot(phase, scale * mean, "-", color=col, lw=1.3, label=f"experiment ({len(rows)} cycles)")
        ax.plot(phase, scale * mrows.mean(axis=0), "--", color="k", lw=1.3, label=f"model ({rv.prediction.kind})")
        if cyc is not None:
            _, crows = ind.fold(t, rv.cycle_prediction.readings[c.name], cyc)
            ax.plot(phase, scale * crows.mean(axis=0), ":", color="0.4", lw=1.3, label="model periodic cycle")
        ax.set_title(c.name, fontsize=9)
        ax.set_ylabel(name, fontsize=8)
        ax.grid(alpha=0.3)
        if k == 0:
            ax.legend(fontsize=7)
    for k in range(len(chans), nrow * ncol):
        axes[k // ncol, k % ncol].axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("phase (cycles from the rising mid-stroke crossing)")
    save_figure(fig, path, f"{rv.name}: cycle-averaged, experiment (solid, band) vs model (dashed)")
    return path.name


def volume_map(engine, channels) -> dict[str, tuple[float, dict[str, float]]]:
    """For each chamber with branches whose columns are all measured by a length channel: V = V0 + sum_k g_k y_k
    with y_k the channel readings.  The linear map comes from the Engine's outputs (V and the measured level
    as functions of the column displacements), not from re-derived geometry."""
    import casadi as ca

    nx = engine.x.numel()
    x = ca.SX.sym("x", nx)
    u = ca.SX.sym("u", len(engine.modes))
    y = engine.outputs(x, u, engine.p)
    x0 = np.asarray(engine.initial_state(engine.p_values)).ravel()
    cols = [c.name for c in engine.config.columns]
    xi = {c: engine.state_index(f"{c}.x") for c in cols}
    for i in xi.values():
        x0[i] = 0.0
    jac = ca.Function("j", [x, u, engine.p], [y, ca.jacobian(y, x)])
    y0, J = jac(x0, np.zeros(len(engine.modes)), engine.p_values)
    y0, J = np.asarray(y0).ravel(), np.asarray(J)
    lengths = [c for c in channels if c.quantity == "length"]
    by_column: dict[str, tuple[str, float]] = {}
    for c in lengths:
        row = J[c.resolved.index]
        hits = [col for col in cols if abs(row[xi[col]]) > 0]
        if len(hits) == 1 and hits[0] not in by_column:
            by_column[hits[0]] = (c.name, float(row[xi[hits[0]]]))  # reading = gain * x_scaled
    out = {}
    for chamber in engine.config.chambers:
        if not chamber.branches:
            continue
        vi = engine.output_index(f"{chamber.name}.V")
        involved = [col for col in cols if abs(J[vi, xi[col]]) > 0]
        if not involved or any(col not in by_column for col in involved):
            continue
        gains = {by_column[col][0]: float(J[vi, xi[col]]) / by_column[col][1] for col in involved}
        out[chamber.name] = (float(y0[vi]), gains)
    return out


def plot_pv(rv, path: Path) -> str | None:
    """p-V loops of measurement (solid, the measured cycles) and model (dashed) for every chamber whose
    pressure is measured and whose volume is known from the measured levels."""
    import matplotlib.pyplot as plt

    from ..plots import save_figure

    vmap = volume_map(rv.engine, rv.channels)
    p_amb = rv.engine.param_value("ambient.pressure")
    pairs = []
    for c in rv.channels:
        out = c.resolved.output
        if c.quantity == "pressure" and out.endswith(".p") and out[:-2] in vmap:
            pairs.append((out[:-2], c))
    if not pairs:
        return None
    fig, axes = plt.subplots(1, len(pairs), figsize=(4.6 * len(pairs), 4), squeeze=False)
    t = rv.record.t
    for ax, (chamber, c) in zip(axes[0], pairs):
        v0, gains = vmap[chamber]
        shift = p_amb if c.resolved.gauge else 0.0
        for source, bounds, style, colour, label in (
                (rv.measured, rv.bounds_measured, "-", "C0", "experiment"),
                (rv.prediction.readings, rv.bounds_model, "--", "k", "model")):
            vol = v0 + sum(g * source[name] for name, g in gains.items())
            sel = (t >= bounds[0]) & (t <= bounds[-1])
            ax.plot(1e6 * vol[sel], 1e-5 * (source[c.name][sel] + shift), style, color=colour, lw=0.8,
                    alpha=0.6 if style == "-" else 1.0, label=label)
        ax.set_title(f"{chamber} ({c.name})", fontsize=10)
        ax.set_xlabel("volume from the levels (cm$^3$)")
        ax.set_ylabel("pressure (bar abs)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path, f"{rv.name}: p-V loops, experiment (solid) vs model (dashed)")
    return path.name
