"""What the page shows of a run, computed from the live samples without touching them: the view record
(the calibration module's preprocessing steps applied to a copy), the export of those steps as a study's
``preprocess`` block, the live indicators and the model's cycle for the run's ``set:`` overrides."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import yaml

from ..calibration.records import Record, RecordError, readonly
from .reader import LiveRecord

# preprocessing steps the page offers (the calibration study's names) plus the view-only normalisation
STUDY_STEPS = ("trim", "resample", "lowpass", "remove_offset", "decimate", "exclude", "drop_nan")
VIEW_ONLY = ("normalise",)


def clean_samples(live: LiveRecord) -> tuple[np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Samples usable by :class:`~flpee_opt.calibration.records.Record` (finite, strictly increasing time; a
    sample whose time does not exceed all earlier ones is left out of the view, and flagged elsewhere).
    Returns (t, SI values, indices kept)."""
    t = live.time()
    if len(t) == 0:
        return t, {k: np.zeros(0) for k in live.channels}, np.zeros(0, dtype=int)
    with np.errstate(invalid="ignore"):
        prev_max = np.maximum.accumulate(np.where(np.isfinite(t), t, -np.inf))
        keep = np.isfinite(t)
        keep[1:] &= t[1:] > prev_max[:-1]
    idx = np.flatnonzero(keep)
    values = {k: v[idx] for k, v in live.values_si().items()}
    return t[idx], values, idx


def view_record(live: LiveRecord, steps: list[dict[str, Any]]) -> tuple[Record | None, list[str]]:
    """The run as a calibration :class:`Record` with ``steps`` applied (view-only ``normalise`` excluded: see
    :func:`normalised`).  The live samples are copied: nothing reaches back into the reader.  Non-finite
    samples are masked by ``drop_nan`` first.  Returns (record or None, errors)."""
    if live.meta is None:
        return None, [live.meta_error or "no metadata"]
    missing = live.missing_columns()
    if missing:
        return None, [f"channels declared in {live.yaml_path.name} but not in the CSV header: {missing}"]
    t, values, _ = clean_samples(live)
    if len(t) < 2:
        return None, []
    noise = {k: ch.noise_si for k, ch in live.channels.items()}
    raw = {k: readonly(live.channels[k].to_unit(v)) for k, v in values.items()}  # calibrated, channel unit
    rec = Record(name=live.name, meta=live.meta, source=str(live.csv_path), raw_t=readonly(t), raw=raw,
                 t=np.array(t), values={k: np.array(v) for k, v in values.items()},
                 mask={k: np.ones(len(t), dtype=bool) for k in values}, noise=noise)
    if any(not np.all(np.isfinite(v)) for v in values.values()):
        rec = rec.drop_nan()
        # the masked samples are bridged by linear interpolation (in this copy) so that filters can run; they
        # stay masked, and are drawn as gaps
        bridged = {}
        for k, v in rec.values.items():
            ok = np.isfinite(v)
            bridged[k] = v if ok.all() or ok.sum() < 2 else np.where(ok, v, np.interp(rec.t, rec.t[ok], v[ok]))
        rec = replace(rec, values=bridged)
    errors: list[str] = []
    study_steps = [s for s in steps if next(iter(s)) not in VIEW_ONLY]
    for step in study_steps:  # one at a time, so that one bad step does not hide the others
        try:
            rec = rec.apply([step])
        except (RecordError, ValueError) as exc:
            errors.append(str(exc))
    return rec, errors


def normalised(x: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """View-only normalisation: zero mean and unit standard deviation over the used samples."""
    use = np.isfinite(x) if mask is None else (mask & np.isfinite(x))
    if use.sum() < 2:
        return x * np.nan
    m, s = float(np.mean(x[use])), float(np.std(x[use]))
    return (x - m) / (s if s > 0 else 1.0)


def export_block(steps: list[dict[str, Any]]) -> str:
    """The steps as the ``preprocess`` block of a calibration (or validation) study's record entry."""
    study = [s for s in steps if next(iter(s)) not in VIEW_ONLY]
    text = "# a study record's preprocess block\n"
    text += yaml.safe_dump({"preprocess": study}, sort_keys=False, default_flow_style=None)
    if len(study) < len(steps):
        text += "# (normalise: view only, not a study step)\n"
    return text


# --------------------------------------------------------------------------------------------------
# live indicators (flpee_opt.validation's indicator functions when present)
# --------------------------------------------------------------------------------------------------
def _crossings(t: np.ndarray, x: np.ndarray, level: float, band: float) -> list[float]:
    """Times of upward crossings of ``level`` with hysteresis ``band`` (linear interpolation)."""
    out: list[float] = []
    armed = False
    for k in range(1, len(x)):
        if x[k] < level - band:
            armed = True
        elif armed and x[k - 1] < level <= x[k]:
            out.append(float(t[k - 1] + (level - x[k - 1]) * (t[k] - t[k - 1]) / (x[k] - x[k - 1])))
            armed = False
    return out


def indicators(t: np.ndarray, values: dict[str, np.ndarray], position: str | None, pressures: list[str],
               noise: dict[str, float] | None = None, window: float = 5.0) -> dict[str, float]:
    """Frequency, stroke and end-stroke positions of the ``position`` channel and min/mean/max of each pressure
    channel over the whole cycles of the last ``window`` seconds.  SI; keys ``frequency_hz``, ``stroke``,
    ``top``, ``bottom``, ``<p>.min|mean|max``.

    The indicator functions of :mod:`flpee_opt.validation.indicators` are used when that package is present
    (cycles from its rising mid-level crossings, parabola-vertex extrema, cycle time averages); otherwise
    :func:`_own_indicators`, a plain version (crossings of the mean, largest/smallest samples)."""
    try:
        from ..validation import indicators as vi
    except ImportError:
        return _own_indicators(t, values, position, pressures, noise, window)
    out: dict[str, float] = {}
    if len(t) < 3:
        return out
    sel = t >= t[-1] - window
    bounds = np.zeros(0)
    if position is not None and position in values:
        x, ts = values[position][sel], t[sel]
        ok = np.isfinite(x)
        x, ts = x[ok], ts[ok]
        if len(x) > 5:
            mid, half = vi.mid_level(x)
            hyst = max(3.0 * (noise or {}).get(position, 0.0), 0.1 * half)
            bounds = vi.rising_crossings(ts, x, hyst, mid) if half > 0 else np.zeros(0)
            if len(bounds) >= 2:
                try:
                    pos = vi.position_indicators(ts, x, bounds)
                    out["frequency_hz"] = pos["frequency"].value
                    for k in ("top", "bottom", "stroke"):
                        out[k] = pos[k].value
                except vi.IndicatorError:
                    pass
    for p in pressures:
        v = values.get(p)
        if v is None:
            continue
        v, tp = v[sel], t[sel]
        ok = np.isfinite(v)
        v, tp = v[ok], tp[ok]
        if not len(v):
            continue
        got = False
        if len(bounds) >= 2:
            try:
                sig = vi.signal_indicators(tp, v, bounds)
                for k in ("min", "mean", "max"):
                    out[f"{p}.{k}"] = sig[k].value
                got = True
            except vi.IndicatorError:
                pass
        if not got:  # no cycles: the window's own statistics
            out[f"{p}.min"], out[f"{p}.mean"], out[f"{p}.max"] = float(v.min()), float(v.mean()), float(v.max())
    return out


def indicator_source() -> str:
    """Which indicator functions :func:`indicators` uses."""
    try:
        from ..validation import indicators as _  # noqa: F401
    except ImportError:
        return "the dashboard's own indicator function (flpee_opt.validation is not installed)"
    return "flpee_opt.validation.indicators"


def _own_indicators(t: np.ndarray, values: dict[str, np.ndarray], position: str | None, pressures: list[str],
                    noise: dict[str, float] | None = None, window: float = 5.0) -> dict[str, float]:
    """The fallback of :func:`indicators` (no validation package)."""
    out: dict[str, float] = {}
    if len(t) < 3:
        return out
    sel = t >= t[-1] - window
    lo_t, hi_t = float(t[sel][0]), float(t[-1])
    if position is not None and position in values:
        x = values[position][sel]
        ts = t[sel]
        ok = np.isfinite(x)
        x, ts = x[ok], ts[ok]
        if len(x) > 3:
            span = float(np.max(x) - np.min(x))
            band = max(3.0 * (noise or {}).get(position, 0.0), 0.05 * span)
            ups = _crossings(ts, x, float(np.mean(x)), band)
            if len(ups) >= 2:
                out["frequency_hz"] = (len(ups) - 1) / (ups[-1] - ups[0])
                lo_t, hi_t = ups[0], ups[-1]
                tops, bottoms = [], []
                for a, b in itertools.pairwise(ups):
                    c = (ts >= a) & (ts < b)
                    tops.append(np.max(x[c]))
                    bottoms.append(np.min(x[c]))
                out["top"], out["bottom"] = float(np.mean(tops)), float(np.mean(bottoms))
                out["stroke"] = out["top"] - out["bottom"]
    cyc = (t >= lo_t) & (t <= hi_t)
    for p in pressures:
        v = values.get(p)
        if v is None:
            continue
        v = v[cyc]
        v = v[np.isfinite(v)]
        if len(v):
            out[f"{p}.min"], out[f"{p}.mean"], out[f"{p}.max"] = float(np.min(v)), float(np.mean(v)), float(np.max(v))
    return out


def channel_roles(live: LiveRecord) -> tuple[str | None, list[str]]:
    """(position channel: a column position or else the first branch level; pressure channels)."""
    if live.meta is None:
        return None, []
    position, level, pressures = None, None, []
    for name, ch in live.meta.channels.items():
        m = ch.measures
        if ch.quantity == "pressure":
            pressures.append(name)
        elif ch.quantity == "length" and not isinstance(m, str):
            if m.column is not None and position is None:
                position = name
            elif level is None and (m.branch is not None or (m.output or "").endswith((".level", ".x"))):
                level = name
    return position or level, pressures


# --------------------------------------------------------------------------------------------------
# the model's cycle (--engine)
# --------------------------------------------------------------------------------------------------
@dataclass
class ModelCycle:
    """The engine's periodic cycle for a run's overrides, as SI signals of the run's channels."""

    status: str  # 'cycle', 'no_cycle', 'failed', 'error'
    message: str
    period: float = math.nan
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    signals: dict[str, np.ndarray] = field(default_factory=dict)
    unresolved: dict[str, str] = field(default_factory=dict)


def model_cycle(engine_path: str, overrides: Any, meta) -> ModelCycle:
    """Load ``engine_path`` with the run's ``set:`` overrides, solve its periodic steady state
    (:func:`flpee_opt.periodic.pss.periodic_steady_state`) and map the cycle onto the run's channels
    (:func:`flpee_opt.calibration.records.resolve_channel`).  Slow (seconds): run it off the page's thread."""
    from ..calibration.records import resolve_channel
    from ..config import ModelError, load_model
    from ..model import build_engine
    from ..periodic.pss import periodic_steady_state

    try:
        config = load_model(engine_path, overrides or None)
        engine = build_engine(config)
    except (ModelError, ValueError, OSError) as exc:
        return ModelCycle("error", f"engine {engine_path}: {exc}")
    try:
        result = periodic_steady_state(engine)
    except Exception as exc:  # noqa: BLE001 - any solver failure is shown in the page, not raised
        return ModelCycle("failed", f"periodic steady state failed: {exc}")
    if not result.converged or result.cycle is None:
        return ModelCycle(result.verdict, result.message)
    cyc = result.cycle
    y = cyc.output_array()
    p_amb = engine.param_value("ambient.pressure")
    out = ModelCycle("cycle", result.message, float(cyc.t[-1] - cyc.t[0]), np.asarray(cyc.t - cyc.t[0]))
    for name, ch in (meta.channels.items() if meta is not None else []):
        try:
            rc = resolve_channel(engine, name, ch)
        except RecordError as exc:
            out.unresolved[name] = str(exc)
            continue
        out.signals[name] = y[:, rc.index] - (p_amb if rc.gauge else 0.0)
    return out


def tile_cycle(cycle: ModelCycle, t_anchor: float, t_from: float, t_to: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The model cycle repeated so that one of its starts falls on ``t_anchor``, over [t_from, t_to].  A
    cycle's last sample is the next one's first: it is kept once, at the end (two copies of it, a rounding
    apart, would put the time axis out of order)."""
    if cycle.status != "cycle" or not cycle.period > 0:
        return np.zeros(0), {}
    k0 = math.floor((t_from - t_anchor) / cycle.period)
    k1 = math.ceil((t_to - t_anchor) / cycle.period)
    ts, sig = [], {k: [] for k in cycle.signals}
    for k in range(k0, k1):
        start = t_anchor + k * cycle.period
        end = None if k == k1 - 1 else -1
        ts.append(start + cycle.t[:end])
        for name, v in cycle.signals.items():
            sig[name].append(v[:end])
    if not ts:
        return np.zeros(0), {}
    t = np.concatenate(ts)
    keep = (t >= t_from) & (t <= t_to)
    return t[keep], {k: np.concatenate(v)[keep] for k, v in sig.items()}


def model_anchor(cycle: ModelCycle, position: str | None) -> float:
    """Phase of the model cycle's first upward mean crossing of the position signal (s from the cycle start)."""
    if position is None or position not in cycle.signals or cycle.status != "cycle":
        return 0.0
    x = cycle.signals[position]
    ups = _crossings(np.concatenate([cycle.t, cycle.t + cycle.period]), np.concatenate([x, x]), float(np.mean(x)), 0.0)
    return ups[0] if ups else 0.0
