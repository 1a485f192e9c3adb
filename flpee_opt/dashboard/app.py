"""The dashboard's Bokeh server application.

One :class:`Bench` per server follows the records folder (one :class:`~flpee_opt.dashboard.reader.LiveRecord`
and one :class:`~flpee_opt.dashboard.anomalies.AnomalyMonitor` per run, polled every ``poll_s`` on the server's
IO loop); each browser session gets a :class:`BenchPage` that redraws from the bench's state.  The page is
served with Bokeh's own JavaScript from the local server (``resources="server"``): nothing is loaded from
the internet.
"""

from __future__ import annotations

import html
import math
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .anomalies import AnomalyMonitor, Flag, channel_limits, engine_config_for
from .reader import LiveRecord, find_runs
from .view import (
    ModelCycle,
    channel_roles,
    clean_samples,
    export_block,
    indicator_source,
    indicators,
    model_anchor,
    model_cycle,
    normalised,
    tile_cycle,
    view_record,
)

MAX_POINTS = 20000  # points per line sent to the page (longer records are thinned for display only)
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#17becf")


# --------------------------------------------------------------------------------------------------
# server-side state
# --------------------------------------------------------------------------------------------------
@dataclass
class Run:
    live: LiveRecord
    monitor: AnomalyMonitor | None = None
    setup_error: str = ""
    version: int = 0  # bumped when samples, metadata or flags change
    meta_seen: Any = None
    model: ModelCycle | None = None
    model_future: Future | None = None


@dataclass
class Bench:
    folder: Path
    engine: str | None = None
    poll_s: float = 0.5
    runs: dict[str, Run] = field(default_factory=dict)  # by CSV path, in order of appearance
    version: int = 0
    pool: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(max_workers=1))
    _lock: threading.Lock = field(default_factory=threading.Lock)
    last_poll: float = 0.0

    def poll(self) -> None:
        with self._lock:
            for path in find_runs(self.folder):
                key = str(path)
                if key not in self.runs:
                    self.runs[key] = Run(LiveRecord(path))
                    self.version += 1
            for run in self.runs.values():
                self._poll_run(run)
            self.last_poll = time.time()

    def _poll_run(self, run: Run) -> None:
        live = run.live
        n = live.poll()
        if live.meta is not run.meta_seen:  # metadata (re)loaded: new limits, flags from scratch
            run.meta_seen = live.meta
            run.monitor, run.setup_error = None, ""
            if live.meta is not None:
                config, why = engine_config_for(live.meta, live.yaml_path)
                try:
                    limits = channel_limits(live.meta, live.channels, config)
                except Exception as exc:  # noqa: BLE001 - shown in the page
                    run.setup_error = str(exc)
                    limits = {}
                rate = live.meta.acquisition_rate
                period = None
                if rate is not None:
                    from ..units import UnitError, to_si
                    try:
                        period = 1.0 / to_si(rate, "frequency")
                    except (UnitError, ZeroDivisionError):
                        period = None
                run.monitor = AnomalyMonitor(limits, live.time_column, period)
                if config is None and why:
                    run.setup_error = (run.setup_error + "; " if run.setup_error else "") + \
                        f"cylinder rule off: {why}"
                if self.engine:
                    run.model = None
                    run.model_future = self.pool.submit(model_cycle, self.engine, live.meta.set, live.meta)
            n = max(n, 1)
        if n != 0 and run.monitor is not None and live.meta is not None and not live.missing_columns():
            if n < 0:
                run.monitor.reset()
            run.monitor.update(live.time(), live.values_si())
        if run.model_future is not None and run.model_future.done():
            try:
                run.model = run.model_future.result()
            except Exception as exc:  # noqa: BLE001
                run.model = ModelCycle("failed", str(exc))
            run.model_future = None
            n = max(n, 1)
        if n != 0:
            run.version += 1
            self.version += 1


# --------------------------------------------------------------------------------------------------
# HTML fragments
# --------------------------------------------------------------------------------------------------
def _e(x: Any) -> str:
    return html.escape(str(x))


def _table(rows: list[list[Any]], head: list[str], cls: str) -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}" style="border-collapse:collapse;font-size:12px">' \
           f'<tr style="text-align:left;background:#eee">{h}</tr>{body}</table>'


def _fmt(x: float, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:.4g} {unit}".strip()


def meta_html(run: Run) -> str:
    live = run.live
    if live.meta is None:
        return f'<b>{_e(live.csv_path.name)}</b><br><span style="color:#b00">{_e(live.meta_error)}</span>'
    m = live.meta
    t = live.time()
    fin = t[np.isfinite(t)]
    rows = [["record", _e(live.name)], ["file", _e(live.csv_path.name)], ["engine", _e(m.engine or "-")],
            ["set", _e(m.set or "{}")], ["date", _e(m.date or "-")], ["acquisition rate", _e(m.acquisition_rate or "-")],
            ["operator", _e(m.operator or "-")], ["notes", _e(m.notes or "-")],
            ["samples", f"{len(t)}" + (f" ({live.n_bad_lines} short lines)" if live.n_bad_lines else "")],
            ["span", f"{fin.min():.4g} .. {fin.max():.4g} s" if len(fin) else "-"]]
    text = _table(rows, ["run", ""], "run-meta")
    if run.setup_error:
        text += f'<div style="color:#a60">{_e(run.setup_error)}</div>'
    missing = live.missing_columns()
    if missing:
        text += f'<div style="color:#b00">columns missing from the CSV: {_e(missing)}</div>'
    return text


def channels_html(run: Run) -> str:
    live = run.live
    if live.meta is None:
        return ""
    rows = []
    for name, ch in live.meta.channels.items():
        sc = live.channels[name]
        cal = ch.calibration
        last = "-"
        if len(live) and sc.column in live.header:
            v = live.reading(name)
            fin = v[np.isfinite(v)]
            if len(fin):
                last = _fmt(float(sc.to_unit(sc.to_si(fin[-1:]))[0]), ch.unit)
        measures = ch.measures if isinstance(ch.measures, str) else ", ".join(
            f"{k}: {v}" for k, v in ch.measures.model_dump(exclude_none=True).items() if not (k == "reference" and v == "absolute"))
        rows.append([f"<b>{_e(name)}</b>", _e(sc.column), _e(ch.quantity), _e(ch.unit), _e(measures), _e(ch.sensor or "-"),
                     _e(ch.noise), _e(f"gain {cal.gain:g}, offset {cal.offset}" + (f" ({cal.reference})" if cal.reference else "")),
                     _e(ch.range if ch.range is not None else "-"), _e("-" if ch.steady is None else ch.steady), last])
    return _table(rows, ["channel", "column", "quantity", "unit", "measures", "sensor", "noise", "calibration",
                         "range", "steady", "last"], "channel-meta")


def flags_html(flags: list[Flag], limit: int = 200) -> str:
    if not flags:
        return '<div class="anomalies-none" style="color:#070">no anomaly flagged</div>'
    counts: dict[str, int] = {}
    for f in flags:
        counts[f.rule] = counts.get(f.rule, 0) + 1
    head = f'<div><b>{len(flags)} flag{"s" if len(flags) > 1 else ""}</b>: ' + \
        ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + "</div>"
    rows = [[f"{f.t:.4g}" + ("" if f.t_end == f.t else f" .. {f.t_end:.4g}"), f"<b>{_e(f.channel)}</b>",
             f'<span style="color:#b00">{_e(f.rule)}</span>', _e(f.message)] for f in reversed(flags[-limit:])]
    return head + _table(rows, ["t (s)", "channel", "rule", "detail"], "anomalies")


# --------------------------------------------------------------------------------------------------
# one browser session
# --------------------------------------------------------------------------------------------------
def _thin(n: int) -> slice:
    step = max(1, math.ceil(n / MAX_POINTS))
    return slice(None, None, step)


class BenchPage:
    def __init__(self, bench: Bench, doc) -> None:
        from bokeh.layouts import column, row
        from bokeh.models import Button, Checkbox, CustomJS, Div, PreText, Select, TextInput

        self.bench, self.doc = bench, doc
        self.current: str | None = None
        self.seen_version = -1
        self.known_runs = 0
        self.run_version = -1
        self.steps: list[dict[str, Any]] = []
        self.figs: dict[str, Any] = {}
        self.sources: dict[str, dict[str, Any]] = {}
        self.header = Div(name="header", text="", sizing_mode="stretch_width")
        self.status = Div(name="status", text="waiting for records ...")
        self.select = Select(name="run_select", title="run", options=[], width=320)
        self.follow = Checkbox(name="follow", label="follow the newest run", active=True)
        self.meta = Div(name="run_meta", width=320)
        self.channels = Div(name="channels", sizing_mode="stretch_width")
        self.anomalies = Div(name="anomalies", sizing_mode="stretch_width")
        self.indicators = Div(name="indicators", width=320)
        # transforms (view only)
        self.trim_start = TextInput(name="trim_start", title="trim from (s)", width=150)
        self.trim_end = TextInput(name="trim_end", title="trim to (s)", width=150)
        self.lowpass = TextInput(name="lowpass", title="low-pass cutoff (Hz)", width=150)
        self.resample = TextInput(name="resample", title="resample rate (Hz)", width=150)
        self.offset_channel = Select(name="offset_channel", title="remove offset of", options=["-"], value="-", width=150)
        self.offset_window = TextInput(name="offset_window", title="window a, b (s)", width=150)
        self.offset_value = TextInput(name="offset_value", title="true value there (unit)", value="0", width=150)
        self.normalise = Checkbox(name="normalise", label="normalise (z-score, view only)")
        self.apply = Button(name="apply", label="apply to the view", button_type="primary", width=150)
        self.clear = Button(name="clear", label="raw view", width=150)
        self.steps_div = Div(name="steps", width=320)
        self.export = PreText(name="export", text=export_block([]), width=320, styles={"overflow-x": "auto"})
        self.download = Button(label="download preprocess.yaml", width=200)
        self.download.js_on_click(CustomJS(args={"pre": self.export}, code="""
            const blob = new Blob([pre.text], {type: 'text/yaml'});
            const a = document.createElement('a'); a.href = URL.createObjectURL(blob);
            a.download = 'preprocess.yaml'; a.click();"""))
        self.apply.on_click(self._on_apply)
        self.clear.on_click(self._on_clear)
        self.select.on_change("value", lambda attr, old, new: self._switch(new))
        self.plots = column(name="plots", sizing_mode="stretch_width")
        transforms = column(Div(text="<b>Transforms</b> (view only; the files are never changed)"),
                            row(self.trim_start, self.trim_end), row(self.lowpass, self.resample),
                            row(self.offset_channel, self.offset_window), row(self.offset_value),
                            self.normalise, row(self.apply, self.clear), self.steps_div, self.export, self.download)
        side = column(self.select, self.follow, self.status, self.meta, self.indicators, transforms, width=340)
        main = column(self.channels, Div(text="<b>Anomalies</b>"), self.anomalies, self.plots,
                      sizing_mode="stretch_width")
        doc.add_root(column(self.header, row(side, main, sizing_mode="stretch_width"), sizing_mode="stretch_width"))
        doc.title = "flpee dashboard"
        self.refresh()
        doc.add_periodic_callback(self.refresh, int(bench.poll_s * 1000))

    # ---- transforms -----------------------------------------------------------------------------------
    def _on_apply(self) -> None:
        steps: list[dict[str, Any]] = []
        errors = []
        def num(w, what):
            try:
                return float(w.value) if w.value.strip() else None
            except ValueError:
                errors.append(f"{what}: {w.value!r} is not a number")
                return None
        a, b = num(self.trim_start, "trim from"), num(self.trim_end, "trim to")
        if a is not None or b is not None:
            steps.append({"trim": {"start": a, "end": b}})
        if self.offset_channel.value != "-":
            try:
                lo, hi = (float(v) for v in self.offset_window.value.replace(";", ",").split(","))
                run = self.bench.runs.get(self.current or "")
                unit = run.live.meta.channels[self.offset_channel.value].unit if run and run.live.meta else ""
                value = self.offset_value.value.strip() or "0"
                steps.append({"remove_offset": {"channel": self.offset_channel.value, "window": [lo, hi],
                                                "value": f"{float(value):g} {unit}".strip()}})
            except ValueError:
                errors.append(f"remove offset: window {self.offset_window.value!r} must be 'a, b' (s) and the value a number")
        r = num(self.resample, "resample")
        if r is not None:
            steps.append({"resample": {"rate": r}})
        c = num(self.lowpass, "low-pass")
        if c is not None:
            steps.append({"lowpass": {"cutoff": c}})
        if self.normalise.active:
            steps.append({"normalise": {}})
        self.steps = steps
        self.step_errors = errors
        self.export.text = export_block(steps)
        self.run_version = -1
        self.refresh()

    def _on_clear(self) -> None:
        for w in (self.trim_start, self.trim_end, self.lowpass, self.resample, self.offset_window):
            w.value = ""
        self.offset_channel.value = "-"
        self.normalise.active = False
        self._on_apply()

    # ---- runs ------------------------------------------------------------------------------------------
    def _switch(self, key: str) -> None:
        if key == self.current or key not in self.bench.runs:
            return
        self.current = key
        self.run_version = -1
        self._build_plots()
        self.refresh()

    def _build_plots(self) -> None:
        from bokeh.models import ColumnDataSource, HoverTool
        from bokeh.plotting import figure

        run = self.bench.runs.get(self.current or "")
        self.figs, self.sources = {}, {}
        if run is None or run.live.meta is None:
            self.plots.children = []
            return
        self.offset_channel.options = ["-", *run.live.meta.channels]
        x_range = None
        children = []
        for i, (name, ch) in enumerate(run.live.meta.channels.items()):
            src = {"raw": ColumnDataSource({"t": [], "y": [], "row": [], "reading": []}, name=f"raw_{name}"),
                   "view": ColumnDataSource({"t": [], "y": []}, name=f"view_{name}"),
                   "model": ColumnDataSource({"t": [], "y": []}, name=f"model_{name}"),
                   "flags": ColumnDataSource({"t0": [], "t1": []}, name=f"flags_{name}")}
            kw = {"x_range": x_range} if x_range is not None else {}
            fig = figure(height=210, sizing_mode="stretch_width", title=f"{name}: {ch.quantity} ({ch.unit})"
                         f" - {ch.sensor or 'sensor ?'}, noise {ch.noise}", x_axis_label="time (s)",
                         y_axis_label=ch.unit, tools="pan,xwheel_zoom,box_zoom,reset,save", name=f"fig_{name}", **kw)
            x_range = fig.x_range
            fig.vstrip(x0="t0", x1="t1", source=src["flags"], fill_color="#ff0000", fill_alpha=0.18, line_alpha=0)
            raw_line = fig.line("t", "y", source=src["raw"], color="#999999", line_width=1, alpha=0.6,
                                legend_label="raw")
            fig.line("t", "y", source=src["view"], color=COLOURS[i % len(COLOURS)], line_width=1.6,
                     legend_label="experiment (view)")
            fig.line("t", "y", source=src["model"], color="black", line_dash="dashed", line_width=1.4,
                     legend_label="model cycle")
            cal = ch.calibration
            fig.add_tools(HoverTool(renderers=[raw_line], mode="vline", tooltips=[
                ("CSV line", "@row"), ("t", "@t{0.0000} s"), ("reading", f"@reading {ch.unit}"),
                ("calibrated", f"@y {ch.unit} (gain {cal.gain:g}, offset {cal.offset})"),
                ("sensor", ch.sensor or "-"), ("noise", str(ch.noise))]))
            legend = fig.legend[0]
            legend.orientation, legend.label_text_font_size = "horizontal", "9px"
            legend.padding, legend.margin, legend.spacing = 2, 0, 12
            fig.add_layout(legend, "above")
            self.figs[name], self.sources[name] = fig, src
            children.append(fig)
        self.plots.children = children

    def refresh(self) -> None:
        bench = self.bench
        keys = list(bench.runs)
        if bench.version != self.seen_version:
            self.seen_version = bench.version
            options = [(k, f"{bench.runs[k].live.name} ({Path(k).name})") for k in keys]
            if list(self.select.options) != options:
                self.select.options = options
            grew = len(keys) > self.known_runs  # a new run appeared: follow it (unless unticked)
            self.known_runs = len(keys)
            if keys and (self.current is None or (grew and self.follow.active and self.current != keys[-1])):
                self.select.value = keys[-1]
                self._switch(keys[-1])
        stamp = time.strftime("%H:%M:%S", time.localtime(bench.last_poll)) if bench.last_poll else "-"
        self.header.text = (f'<h3 style="margin:4px 0">flpee dashboard <span style="font-weight:normal;font-size:13px">'
                            f'{_e(bench.folder)} - {len(keys)} run{"s" if len(keys) != 1 else ""} - polled {stamp}'
                            f'{" - model " + _e(Path(bench.engine).name) if bench.engine else ""}</span></h3>')
        run = bench.runs.get(self.current or "")
        if run is None:
            self.status.text = f"waiting for records in {_e(bench.folder)} ..."
            return
        if run.version == self.run_version:
            return
        self.run_version = run.version
        if run.live.meta is not None and not self.figs:
            self._build_plots()
        self._draw(run)

    def _draw(self, run: Run) -> None:
        live = run.live
        self.meta.text = meta_html(run)
        self.channels.text = channels_html(run)
        flags = run.monitor.flags if run.monitor is not None else []
        self.anomalies.text = flags_html(flags)
        t_all = live.time()
        fin = t_all[np.isfinite(t_all)]
        last = f"{fin[-1]:.4g} s" if len(fin) else "-"
        self.status.text = (f'<span class="live-status">samples: <b class="n-samples">{len(t_all)}</b> - last t = '
                            f'<b class="last-t">{last}</b> - flags: <b class="n-flags">{len(flags)}</b></span>')
        if live.meta is None or not self.sources:
            return
        rec, errors = view_record(live, self.steps)
        errors = list(getattr(self, "step_errors", [])) + errors
        normalise = any(next(iter(s)) == "normalise" for s in self.steps)
        hist = rec.history if rec is not None else ()
        lines = [f"<li>{_e(h.get('step'))}: " + _e(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                        for k, v in h.items() if k != "step")) + "</li>" for h in hist]
        if normalise:
            lines.append("<li>normalise (view only)</li>")
        self.steps_div.text = ("<b>applied to the view</b><ul style='margin:2px;padding-left:16px'>" +
                               ("".join(lines) or "<li>none (raw)</li>") + "</ul>" +
                               "".join(f'<div style="color:#b00">{_e(e)}</div>' for e in errors))
        raw_v = live.values_si()
        for name, src in self.sources.items():
            sc = live.channels.get(name)
            if sc is None:
                continue
            y = sc.to_unit(raw_v[name])
            sl = _thin(len(t_all))
            rows = np.arange(2, len(t_all) + 2)  # CSV line of each sample (line 1: the header)
            src["raw"].data = {"t": t_all[sl], "y": y[sl], "row": rows[sl], "reading": live.reading(name)[sl]}
            if rec is not None and name in rec.values:
                vy = sc.to_unit(rec.values[name])
                vy = np.where(rec.mask[name], vy, np.nan)
                if normalise:
                    vy = normalised(vy, rec.mask[name])
                sl = _thin(len(rec.t))
                src["view"].data = {"t": rec.t[sl], "y": vy[sl]}
            else:
                src["view"].data = {"t": [], "y": []}
            mine = [f for f in flags if f.channel == name or f.channel == live.time_column]
            src["flags"].data = {"t0": [f.t for f in mine], "t1": [max(f.t_end, f.t + 0.02) for f in mine]}
            self.figs[name].yaxis.axis_label = "normalised" if normalise else sc.meta.unit
        self._draw_model(run)

    def _draw_model(self, run: Run) -> None:
        live = run.live
        position, pressures = channel_roles(live)
        t, values, _ = clean_samples(live)
        exp = indicators(t, values, position, pressures, {k: c.noise_si for k, c in live.channels.items()})
        model = run.model
        mod: dict[str, float] = {}
        if model is not None and model.status == "cycle":
            tm = np.concatenate([model.t + k * model.period for k in range(4)])
            vm = {k: np.tile(v, 4) for k, v in model.signals.items()}
            mod = indicators(tm, vm, position, pressures, window=3.5 * model.period)
        units = {k: live.channels[k] for k in live.channels}
        def show(key: str, d: dict[str, float]) -> str:
            if key not in d:
                return "-"
            if key == "frequency_hz":
                return _fmt(d[key], "Hz")
            ch = position if key in ("stroke", "top", "bottom") else key.split(".")[0]
            sc = units.get(ch)
            if sc is None:
                return _fmt(d[key])
            if key == "stroke":
                return _fmt(d[key] / sc.scale, sc.meta.unit)
            return _fmt(float(sc.to_unit(np.array([d[key]]))[0]), sc.meta.unit)
        keys = ["frequency_hz", "stroke", "top", "bottom"] + [f"{p}.{s}" for p in pressures for s in ("min", "mean", "max")]
        names = {"frequency_hz": "frequency", "stroke": f"stroke ({position})", "top": "end-stroke top",
                 "bottom": "end-stroke bottom"}
        rows = [[_e(names.get(k, k)), show(k, exp), show(k, mod)] for k in keys]
        note = f"indicators over the whole cycles of the last 5 s ({_e(indicator_source())})"
        if self.bench.engine:
            if model is None:
                note += "<br>model: solving the periodic cycle ..."
            elif model.status != "cycle":
                note += f'<br><span style="color:#a60">model: {_e(model.status)}: {_e(model.message)}</span>'
            else:
                note += f"<br>model: periodic cycle {model.period:.4g} s ({1 / model.period:.4g} Hz), dashed"
                if model.unresolved:
                    note += "<br>" + "<br>".join(_e(v) for v in model.unresolved.values())
        self.indicators.text = _table(rows, ["indicator", "experiment", "model" if self.bench.engine else "(no --engine)"],
                                      "indicators") + f'<div style="font-size:11px">{note}</div>'
        if model is None or model.status != "cycle" or not len(t):
            for src in self.sources.values():
                if src["model"].data.get("t"):
                    src["model"].data = {"t": [], "y": []}
            return
        # anchor: the experiment's last upward mean crossing of the position channel meets the model's
        anchor = float(t[-1])
        if position is not None and position in values:
            sel = t >= t[-1] - 5.0
            x = values[position][sel]
            ok = np.isfinite(x)
            if ok.sum() > 3:
                from .view import _crossings
                span = float(np.nanmax(x) - np.nanmin(x))
                ups = _crossings(t[sel][ok], x[ok], float(np.mean(x[ok])), 0.05 * span)
                if ups:
                    anchor = ups[-1] - model_anchor(model, position)
        tm, sig = tile_cycle(model, anchor, max(float(t[0]), float(t[-1]) - 3 * model.period), float(t[-1]))
        for name, src in self.sources.items():
            if name in sig:
                src["model"].data = {"t": tm, "y": live.channels[name].to_unit(sig[name])}


# --------------------------------------------------------------------------------------------------
# serving
# --------------------------------------------------------------------------------------------------
def make_server(folder: Path, port: int, engine: str | None = None, address: str = "127.0.0.1", poll_s: float = 0.5):
    """A Bokeh server (not started) for ``folder``; returns (server, bench)."""
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server
    from tornado.ioloop import PeriodicCallback

    bench = Bench(Path(folder), engine, poll_s)
    bench.poll()

    def make_doc(doc) -> None:
        BenchPage(bench, doc)

    origins = [f"localhost:{port}", f"127.0.0.1:{port}", f"{address}:{port}"]
    server = Server({"/": Application(FunctionHandler(make_doc))}, port=port, address=address,
                    allow_websocket_origin=origins, use_index=True)
    server._flpee_poller = PeriodicCallback(bench.poll, int(poll_s * 1000))
    return server, bench


def serve(folder: Path, port: int, engine: str | None = None, address: str = "127.0.0.1", poll_s: float = 0.5,
          on_start=None) -> None:
    server, bench = make_server(folder, port, engine, address, poll_s)
    server.start()
    server._flpee_poller.start()
    if on_start is not None:
        on_start(server, bench)
    try:
        server.io_loop.start()
    except KeyboardInterrupt:  # pragma: no cover - interactive stop
        pass
    finally:
        bench.pool.shutdown(wait=False, cancel_futures=True)
