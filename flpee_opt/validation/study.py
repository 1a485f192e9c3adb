"""Validation studies: a YAML file naming an engine, records of the running engine, the channels to
compare with their sensor models, and the tolerances; :func:`validate` compares and writes the report.

Study file (paths relative to the study file; numbers may carry units)::

    name: w_engine_hot_running
    engine: ../models/w_engine.yaml
    set: {}                                   # overrides for every record (optional)
    records:
      - file: data/validate_w_hot.csv         # + validate_w_hot.yaml (the record's metadata, its set:)
        prediction: periodic                  # periodic (running engine) | transient (from rest / a change)
        window: [1 s, 8 s]                    # cycles used for the cycle indicators (default: all)
        rise_window: [0 s, 5 s]               # transient: start-up window of the rate of rise (default: 1st half)
        preprocess: []                        # the records module's steps (trim, lowpass, ...)
        set: {}                               # extra overrides for this record
    channels:                                 # compared channels (default: every channel of the record)
      lidar_left: {float_sink: 2e-3 s^2, offset: 3 mm}   # sensor model: float artefact, known offset
      p_tank: {rate_of_rise: true}            # rate of rise of this pressure during start-up
    cycle_channel: lidar_left                 # position channel that delimits the cycles (default: 1st length)
    analysis: {extremum_window: 0.05, pressure_extremum_window: 0.06, hysteresis: auto}
    tolerances: {frequency: 2 %, stroke: 5 %, top: 5 mm, bottom: 5 mm, pressure_max: 3 kPa, power: 20 %}
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from ..calibration.records import Record, RecordError, load_record, resolve_channel, validate_strict
from ..config import ModelError, load_model
from ..model import build_engine
from ..schema import Strict, read_yaml_mapping
from ..units import UnitError, difference_to_si, to_si, ureg
from . import indicators as ind
from .prediction import Prediction, SensorChannel, periodic_cycle, tile_cycle, transient


class ValidationStudyError(ValueError):
    """The validation study file (or a value in it) is invalid; the message names the field, the value and
    what is allowed."""


# SI unit of each indicator kind per channel quantity
_RATE_UNIT = "Pa/s"
DEFAULT_TOLERANCES: dict[str, str] = {
    "frequency": "2 %", "stroke": "5 %", "top": "5 mm", "bottom": "5 mm",
    "pressure_min": "3 kPa", "pressure_max": "3 kPa", "pressure_mean": "3 kPa",
    "rate_of_rise": "30 %", "power": "20 %",
    "temperature_min": "5 K", "temperature_max": "5 K", "temperature_mean": "5 K",
}


class RecordEntry(Strict):
    file: str
    metadata: str | None = None
    name: str | None = None
    prediction: Literal["periodic", "transient"] = "periodic"
    window: list[float | str] | None = None
    rise_window: list[float | str] | None = None
    preprocess: list[dict[str, Any]] = Field(default_factory=list)
    set: dict[str, Any] = Field(default_factory=dict)

    @field_validator("window", "rise_window")
    @classmethod
    def _pair(cls, value):
        if value is not None and len(value) != 2:
            raise ValueError(f"a window is [start, end] (two times), got {value!r}")
        return value


class ChannelEntry(Strict):
    compare: bool = True
    offset: float | str = 0.0  # known sensor offset (in the channel's unit or with a unit), removed
    float_sink: float | str = 0.0  # s^2: float artefact of a lidar on a float, applied to the model
    rate_of_rise: bool | None = None  # default: pressure channels of fixed-volume chambers, transient records
    tolerances: dict[str, float | str] = Field(default_factory=dict)


class AnalysisEntry(Strict):
    extremum_window: float = Field(default=0.05, gt=0, lt=0.5)  # fraction of the period, positions
    pressure_extremum_window: float = Field(default=0.06, gt=0, lt=0.5)  # fraction of the period, others
    hysteresis: float | str = "auto"  # of the cycle detection (length), auto = max(4 noise, 10 % half range)
    min_stroke: float | str = "1 mm"  # a measured stroke below this: the engine does not run
    min_cycles: int = Field(default=3, ge=2)
    uncertainty_factor: float = Field(default=3.0, gt=0)  # significant: |error| > factor x combined std error
    scatter_factor: float = Field(default=2.0, gt=0)  # inside the experiment's scatter: |error| <= factor x scatter


class StudyModel(Strict):
    name: str
    description: str = ""
    engine: str
    set: dict[str, Any] = Field(default_factory=dict)
    records: list[RecordEntry] = Field(min_length=1)
    channels: dict[str, ChannelEntry | None] = Field(default_factory=dict)
    cycle_channel: str | None = None
    analysis: AnalysisEntry = AnalysisEntry()
    tolerances: dict[str, float | str] = Field(default_factory=dict)
    plots: bool = True


def load_study(path: str | Path) -> tuple[StudyModel, Path]:
    """Read and validate a study file (errors: :class:`ValidationStudyError`, one line per problem)."""
    path = Path(path)
    raw = read_yaml_mapping(path, "validation study", ValidationStudyError,
                            not_mapping="the top level must be a mapping")
    study = validate_strict(StudyModel, raw, f"invalid validation study {path}", ValidationStudyError)
    for key in study.tolerances:
        _check_tolerance_key(key, "tolerances")
    for name, entry in study.channels.items():
        for key in (entry.tolerances if entry else {}):
            _check_tolerance_key(key, f"channels.{name}.tolerances")
    return study, path.parent.resolve()


def _check_tolerance_key(key: str, where: str) -> None:
    if key not in DEFAULT_TOLERANCES:
        raise ValidationStudyError(f"{where}.{key}: unknown indicator {key!r} (allowed: "
                                   f"{', '.join(sorted(DEFAULT_TOLERANCES))})")


@dataclass(frozen=True)
class Tolerance:
    """|model - measured| allowed: ``relative`` (fraction of |measured|) or ``absolute`` (SI)."""

    text: str
    relative: float | None = None
    absolute: float | None = None

    def allowed(self, measured: float) -> float:
        return self.relative * abs(measured) if self.relative is not None else float(self.absolute)


def _check_window(win: tuple[float, float], t: np.ndarray, where: str) -> None:
    """A time window (s) must be an interval that overlaps the record's span ``t``."""
    if not (win[0] < win[1] and win[0] < t[-1] and win[1] > t[0]):
        raise ValidationStudyError(f"{where}: [{win[0]:g}, {win[1]:g}] s must be an interval (start < end) that "
                                   f"overlaps the record's span [{t[0]:.4g}, {t[-1]:.4g}] s")


def parse_tolerance(value: float | str, unit_si: str, where: str) -> Tolerance:
    """``"2 %"`` (relative) or a quantity with a unit of ``unit_si`` (``"3 kPa"``, ``"0.05 Hz"``); a bare number
    is SI."""
    text = str(value).strip()
    relative = text.endswith("%")
    try:
        if relative:
            number = float(text[:-1]) / 100.0
        else:
            q = ureg.Quantity(text) if isinstance(value, str) else ureg.Quantity(float(value), unit_si or "")
            number = float(q.to(unit_si or "dimensionless").magnitude) if isinstance(value, str) else float(value)
    except Exception:  # noqa: BLE001 - float() and pint raise several error types
        raise ValidationStudyError(f"{where}: cannot read {value!r} as a percentage (e.g. '2 %')" if relative else
                                   f"{where}: {value!r} is not a tolerance in {unit_si!r} (give '<number> %' or a "
                                   f"quantity convertible to {unit_si!r}, e.g. '2 %')") from None
    if not number > 0:
        raise ValidationStudyError(f"{where}: {value!r}: a tolerance must be positive")
    return Tolerance(text, relative=number) if relative else Tolerance(text, absolute=number)


def _time(value: float | str, where: str) -> float:
    try:
        return to_si(value, "time")
    except UnitError as exc:
        raise ValidationStudyError(f"{where}: {exc}") from None


def _difference_si(value: float | str, unit: str, quantity: str, where: str) -> float:
    """An offset in the channel unit (bare number) or with its own unit, as an SI difference."""
    try:
        return difference_to_si(value, quantity, unit)
    except UnitError as exc:
        raise ValidationStudyError(f"{where}: {exc}") from None


# --------------------------------------------------------------------------------------------------
# one record
# --------------------------------------------------------------------------------------------------
@dataclass
class RecordValidation:
    """Everything the report needs about one record."""

    name: str
    entry: RecordEntry
    record: Record
    engine: Any
    verdict: str  # 'compared', 'model_does_not_run', 'engine_does_not_run'
    message: str
    channels: list[SensorChannel] = field(default_factory=list)
    window: tuple[float, float] = (0.0, 0.0)
    rise_window: tuple[float, float] | None = None
    bounds_measured: np.ndarray = field(default_factory=lambda: np.zeros(0))
    bounds_model: np.ndarray = field(default_factory=lambda: np.zeros(0))
    measured: dict[str, np.ndarray] = field(default_factory=dict)  # corrected measurement (SI)
    prediction: Prediction | None = None
    cycle_prediction: Prediction | None = None  # the periodic cycle (also for a transient record)
    pss: Any = None
    indicators: dict[str, dict[str, Any]] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    cycle_channel: str = ""
    mid_level: float = 0.0  # of the cycle detection (SI), shared by measurement and model
    hysteresis: float = 0.0

    @property
    def passed(self) -> bool:
        return self.verdict == "compared" and all(v["within_tolerance"] for v in self.indicators.values())


def _tolerance_key(quantity: str, kind: str) -> str:
    if kind == "rate_of_rise":
        return "rate_of_rise"
    if quantity == "length":
        return kind
    if quantity == "power" and kind == "mean":
        return "power"
    return f"{quantity}_{kind}"


def compare(measured: ind.Indicator, model: ind.Indicator, tolerance: Tolerance, uncertainty_factor: float = 3.0,
            scatter_factor: float = 2.0) -> dict[str, Any]:
    """The paper's quantitative indicators for one quantity, with ``error = model - measured``:

    * ``absolute_error`` = |model - measured|;
    * ``relative_error`` = |model - measured| / |measured|;
    * ``percentage_deviation`` = 100 (model - measured) / measured (signed);
    * ``combined_std_error`` = sqrt(se_measured^2 + se_model^2), the standard errors of the cycle means;
    * ``significant`` = |error| > ``uncertainty_factor`` x combined standard error: the difference is not
      explained by the noise and the finite number of cycles (the report flags it, with its sign);
    * ``within_scatter`` = |error| <= ``scatter_factor`` x the measured cycle-to-cycle scatter: the model lies
      inside the experiment's own spread;
    * ``within_tolerance`` = |error| <= the study's tolerance (the exit code).
    """
    err = model.value - measured.value
    se = math.sqrt(sum(v ** 2 for v in (measured.std_error, model.std_error) if math.isfinite(v)))
    rel = abs(err) / abs(measured.value) if measured.value != 0 else math.inf
    allowed = tolerance.allowed(measured.value)
    scatter = measured.scatter
    return {
        "unit": measured.unit,
        "measured": measured.value,
        "model": model.value,
        "error": err,
        "absolute_error": abs(err),
        "relative_error": rel,
        "percentage_deviation": 100.0 * err / measured.value if measured.value != 0 else math.inf,
        "measured_scatter": scatter,
        "measured_std_error": measured.std_error,
        "model_std_error": model.std_error,
        "combined_std_error": se,
        "n_cycles_measured": measured.n,
        "n_cycles_model": model.n,
        "error_over_std_error": err / se if se > 0 else math.inf,
        "significant": bool(abs(err) > uncertainty_factor * se) if se > 0 else bool(err != 0),
        "within_scatter": bool(abs(err) <= scatter_factor * scatter) if math.isfinite(scatter) else None,
        "tolerance": tolerance.text,
        "tolerance_si": allowed,
        "within_tolerance": bool(abs(err) <= allowed),
        "direction": "model higher" if err > 0 else ("model lower" if err < 0 else "equal"),
    }


def channel_indicators(quantity: str, t: np.ndarray, y: np.ndarray, bounds: np.ndarray, analysis: AnalysisEntry,
                       rise: tuple[float, float] | None, unit: str) -> dict[str, ind.Indicator]:
    """The indicators of one channel (the same call for the measurement and the model)."""
    if quantity == "length":
        out = ind.position_indicators(t, y, bounds, analysis.extremum_window, unit)
    elif quantity in ("power", "mass_flow"):
        out = ind.signal_indicators(t, y, bounds, analysis.pressure_extremum_window, unit, which=("mean",))
    else:
        out = ind.signal_indicators(t, y, bounds, analysis.pressure_extremum_window, unit)
    if rise is not None:
        out["rate_of_rise"] = ind.rate_of_rise(t, y, bounds, rise, f"{unit}/s")
    return out


def _within(t: np.ndarray, bounds: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    return bounds[(bounds >= window[0] - 1e-12) & (bounds <= window[1] + 1e-12)]


def validate_record(study: StudyModel, base: Path, entry: RecordEntry, params: list[str | Path] | None = None
                    ) -> RecordValidation:
    """Predict one record with the model and compare the indicators (see the module docstrings)."""
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    csv = (base / entry.file).resolve()
    meta = (base / entry.metadata).resolve() if entry.metadata else None
    rec = load_record(csv, meta)
    rec = rec.apply(entry.preprocess)
    name = entry.name or rec.name
    overrides: list[tuple[str, Any]] = list(study.set.items()) + rec.overrides() + list(entry.set.items())
    engine_path = (base / study.engine).resolve()
    config = load_model(engine_path, dict(overrides), [Path(p) for p in params or []])
    engine = build_engine(config)
    p = engine.p_values.copy()
    timings["load_s"] = time.perf_counter() - t0
    # channels and their sensor models
    chans: list[SensorChannel] = []
    for ch_name in rec.channels:
        if study.channels and ch_name not in study.channels:
            continue
        ce = study.channels.get(ch_name) or ChannelEntry()
        if not ce.compare:
            continue
        cm = rec.meta.channels[ch_name]
        rc = resolve_channel(engine, ch_name, cm, where=f"{rec.source}: ")
        where = f"channels.{ch_name}"
        offset = _difference_si(ce.offset, cm.unit, cm.quantity, f"{where}.offset")
        try:
            k_f = to_si(ce.float_sink, "time_squared")
        except UnitError:
            raise ValidationStudyError(f"{where}.float_sink: {ce.float_sink!r} is not a time squared "
                                       "(e.g. '2e-3 s^2')") from None
        if k_f < 0:
            raise ValidationStudyError(f"{where}.float_sink: {ce.float_sink!r} must be >= 0 s^2")
        if k_f and not rc.is_level:
            raise ValidationStudyError(f"{where}.float_sink: channel {ch_name!r} measures {rc.output!r}, not a level: "
                                       "the float artefact applies to a lidar on a float only")
        chans.append(SensorChannel(ch_name, rc, cm.quantity, offset, k_f))
    missing = [c for c in study.channels if c not in rec.channels]
    if missing:
        raise ValidationStudyError(f"channels: {missing} not in record {rec.source} (its channels: {rec.channels})")
    lengths = [c for c in chans if c.quantity == "length"]
    cycle_name = study.cycle_channel or (lengths[0].name if lengths else None)
    if cycle_name is None or cycle_name not in [c.name for c in lengths]:
        raise ValidationStudyError(f"cycle_channel: {cycle_name!r} is not a compared length channel of record "
                                   f"{rec.source} (allowed: {[c.name for c in lengths]})")
    t = rec.t
    measured = {}
    for c in chans:
        m = rec.mask[c.name]
        if not m.all():
            raise ValidationStudyError(f"record {name}: channel {c.name!r} has masked samples; validation needs "
                                       "complete channels (trim the record instead)")
        measured[c.name] = rec.values[c.name] - c.offset
    window = (float(t[0]), float(t[-1]))
    if entry.window is not None:
        window = tuple(_time(v, f"records.{name}.window") for v in entry.window)
    _check_window(window, t, f"records.{name}.window")
    rise = None
    if entry.prediction == "transient":
        rise = (float(t[0]), float(t[0] + 0.5 * (t[-1] - t[0])))
        if entry.rise_window is not None:
            rise = tuple(_time(v, f"records.{name}.rise_window") for v in entry.rise_window)
            _check_window(rise, t, f"records.{name}.rise_window")
    result = RecordValidation(name, entry, rec, engine, "compared", "", chans, window, rise, measured=measured,
                              timings=timings)
    an = study.analysis
    # the measured cycles
    y_cyc = measured[cycle_name]
    mid, half = ind.mid_level(y_cyc[(t >= window[0]) & (t <= window[1])])
    noise = rec.noise[cycle_name]
    if an.hysteresis == "auto":
        hyst = max(4.0 * noise, 0.1 * half)
    else:
        hyst = _difference_si(an.hysteresis, rec.meta.channels[cycle_name].unit, "length", "analysis.hysteresis")
    min_stroke = _difference_si(an.min_stroke, "m", "length", "analysis.min_stroke")
    result.cycle_channel, result.mid_level, result.hysteresis = cycle_name, mid, hyst
    all_bounds = ind.rising_crossings(t, y_cyc, hyst, level=mid)
    bounds = _within(t, all_bounds, window)
    if 2 * half < min_stroke or len(bounds) < an.min_cycles + 1:
        result.verdict = "engine_does_not_run"
        result.message = (f"the measured engine does not run in [{window[0]:.3g}, {window[1]:.3g}] s: "
                          f"{len(bounds) - 1 if len(bounds) else 0} cycle(s) of {cycle_name!r}, swing "
                          f"{2e3 * half:.3g} mm (a running engine needs >= {an.min_cycles} cycles and a stroke "
                          f">= {1e3 * min_stroke:.3g} mm)")
        return result
    result.bounds_measured = bounds
    # the model: transient (for transient records), periodic cycle (always; from the transient's end state)
    pred = None
    x_start = u_start = None
    if entry.prediction == "transient":
        t1 = time.perf_counter()
        pred = transient(engine, p, chans, t)
        timings["transient_s"] = time.perf_counter() - t1
        if not pred.readings:
            result.verdict, result.message = "model_does_not_run", f"the model's transient: {pred.message}"
            return result
        x_start, u_start = pred.run.x_final, pred.run.u_final
    t1 = time.perf_counter()
    pss, dense = periodic_cycle(engine, p, x_start=x_start, u_start=u_start)
    result.pss = pss
    timings["periodic_s"] = time.perf_counter() - t1
    if pss.converged and dense is not None:
        result.cycle_prediction = tile_cycle(engine, p, chans, dense, float(pss.cycle.t[-1] - pss.cycle.t[0]), t,
                                             t_align=float(bounds[0]), align_channel=cycle_name, hysteresis=hyst)
    if pred is None:
        pred = result.cycle_prediction
        if pred is None:
            result.verdict = "model_does_not_run"
            result.message = f"the model's engine does not run for this record: {pss.verdict}: {pss.message}"
            return result
    result.prediction = pred
    y_mod = pred.readings[cycle_name]
    mb = _within(t, ind.rising_crossings(t, y_mod, hyst, level=mid), window)
    if len(mb) < an.min_cycles + 1:
        result.verdict = "model_does_not_run"
        result.message = (f"the model's engine does not run in the window: {max(len(mb) - 1, 0)} cycle(s) of "
                          f"{cycle_name!r} ({pred.message})")
        return result
    result.bounds_model = mb
    # indicators, the same code for both
    mb_all = ind.rising_crossings(t, y_mod, hyst, level=mid)
    for c in chans:
        unit = c.resolved.unit_si
        ce = study.channels.get(c.name) or ChannelEntry()
        rise_c = None
        if rise is not None:
            default = (c.quantity == "pressure" and c.resolved.output.endswith(".p")
                       and not _has_branches(engine, c.resolved.output[:-2]))
            rise_c = rise if (default if ce.rate_of_rise is None else ce.rate_of_rise) else None
        meas = channel_indicators(c.quantity, t, measured[c.name], bounds, an, None, unit)
        mod = channel_indicators(c.quantity, t, pred.readings[c.name], mb, an, None, unit)
        if rise_c is not None:
            meas["rate_of_rise"] = ind.rate_of_rise(t, measured[c.name], all_bounds, rise_c, f"{unit}/s")
            mod["rate_of_rise"] = ind.rate_of_rise(t, pred.readings[c.name], mb_all, rise_c, f"{unit}/s")
        phys = None
        if c.float_sink and c.quantity == "length":
            phys = channel_indicators(c.quantity, t, pred.physical[c.name], mb, an, None, unit)
        for kind, mi in meas.items():
            key = _tolerance_key(c.quantity, kind)
            unit_k = mi.unit
            text = ce.tolerances.get(key, study.tolerances.get(key, DEFAULT_TOLERANCES.get(key, "5 %")))
            where = f"channels.{c.name}.tolerances.{key}" if key in ce.tolerances else f"tolerances.{key}"
            tol = parse_tolerance(text, unit_k, where)
            entry_out = compare(mi, mod[kind], tol, an.uncertainty_factor, an.scatter_factor)
            entry_out["channel"] = c.name
            entry_out["indicator"] = kind
            entry_out["measures"] = c.resolved.output + (" (gauge)" if c.resolved.gauge else "")
            if phys is not None and kind in phys:
                entry_out["model_without_float_artefact"] = phys[kind].value
            result.indicators[f"{c.name}.{kind}"] = entry_out
    timings["total_s"] = time.perf_counter() - t0
    result.message = (f"{len(result.indicators)} indicators, {len(bounds) - 1} measured cycles in "
                      f"[{window[0]:.3g}, {window[1]:.3g}] s, model: {pred.kind} ({pred.message})")
    return result


def _has_branches(engine, chamber: str) -> bool:
    for c in engine.config.chambers:
        if c.name == chamber:
            return bool(c.branches)
    return True


# --------------------------------------------------------------------------------------------------
# the study
# --------------------------------------------------------------------------------------------------
@dataclass
class ValidationResult:
    study: StudyModel
    path: Path
    records: list[RecordValidation]
    out_dir: Path | None = None
    files: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return all(r.passed for r in self.records)

    @property
    def exit_code(self) -> int:
        return 0 if self.passed else 1


def validate(study_or_path: str | Path | StudyModel, out_dir: str | Path | None = None,
             params: list[str | Path] | None = None, base: str | Path | None = None, plots: bool | None = None,
             command: list[str] | None = None) -> ValidationResult:
    """Run a validation study: for each record the model's prediction (periodic cycle, and the transient for
    a ``prediction: transient`` record), the indicators of both by the same code, their comparison; with
    ``out_dir`` the report folder (``report.md``, ``validation.json``, figures, ``model_resolved.yaml``,
    ``run.json``).  ``params``: calibrated overlays (``--params``).  Errors: :class:`ValidationStudyError`,
    :class:`~flpee_opt.calibration.records.RecordError`, :class:`~flpee_opt.config.ModelError`."""
    if isinstance(study_or_path, StudyModel):
        study, path = study_or_path, Path(base or ".").resolve() / "<study>"
        base_dir = Path(base or ".").resolve()
    else:
        study, base_dir = load_study(study_or_path)
        path = Path(study_or_path)
    records = []
    for entry in study.records:
        records.append(validate_record(study, base_dir, entry, params))
    result = ValidationResult(study, path, records)
    if out_dir is not None:
        from .report import write_report

        write_report(result, Path(out_dir), params=params, plots=study.plots if plots is None else plots,
                     command=command)
    return result


__all__ = ["DEFAULT_TOLERANCES", "ModelError", "RecordError", "RecordValidation", "ValidationResult",
           "ValidationStudyError", "compare", "load_study", "parse_tolerance", "validate"]
