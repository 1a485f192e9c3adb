"""Experimental records: a CSV of samples plus a sidecar YAML of metadata, validated on load.

A record is one run of a rig.  ``RUN.csv`` holds a ``time_s`` column and one column per measured
channel; ``RUN.yaml`` (same stem) describes it::

    record: tus12a_run03                       # name (default: the file stem)
    engine: ../../models/rigs/tus12a_tank_u.yaml   # the engine file of the rig (relative to this YAML)
    set: {chambers.tank.initial.pressure: 1.04 bar}  # --set overrides that describe this run
    date: 2025-03-14
    acquisition_rate: 100 Hz
    notes: free text
    channels:
      p_tank:                                  # the CSV column (or give `column:`)
        quantity: pressure                     # a dimension of flpee_opt.units.SI_UNITS
        unit: kPa                              # unit of the numbers in the CSV
        measures: {chamber: tank, quantity: pressure, reference: gauge}
        noise: 20 Pa                           # standard deviation of the sensor noise
        calibration: {gain: 1.0, offset: 0 kPa, reference: "cert. 2291, 2025-01-10"}
      lidar:
        quantity: length
        unit: mm
        measures: {branch: tank_side}          # level of a branch; {column: main} = column position
        noise: 0.5 mm
        sensor: lidar on a float               # a float sinks slightly at the bottom of the stroke

``measures`` names the model output a channel measures: ``{output: NAME}`` (any output of the engine,
see ``Engine.output_signals``), ``{branch: B}`` (level of branch B from its rest level),
``{column: C}`` (column position; ``quantity: velocity`` for its velocity), ``{chamber: C,
quantity: pressure|temperature}`` (``reference: gauge`` for a pressure relative to the ambient), or
the plain string of an output name.  The ``calibration`` converts readings to physical values:
``physical = gain * reading + offset`` (both in the channel unit).

Preprocessing never changes the raw data: every step (``trim``, ``resample``, ``lowpass``,
``remove_offset``, ``exclude``, ``decimate``) returns a new :class:`Record` whose ``history`` lists all
steps applied so far with their settings and effect; ``raw_t`` and ``raw`` are read-only arrays.
"""

from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator, model_validator

from .. import units
from ..config import ModelError, override_items
from ..schema import Strict, format_pydantic_errors, read_yaml_mapping
from ..units import SI_UNITS, UnitError, difference_to_si, to_si


class RecordError(ValueError):
    """A record (CSV or metadata) is invalid; the message names the file, the channel and the problem."""


# --------------------------------------------------------------------------------------------------
# metadata schema
# --------------------------------------------------------------------------------------------------
class Measures(Strict):
    """What a channel measures in the model."""

    output: str | None = None
    branch: str | None = None
    column: str | None = None
    chamber: str | None = None
    quantity: Literal["position", "velocity", "level", "pressure", "temperature"] | None = None
    reference: Literal["absolute", "gauge"] = "absolute"

    @model_validator(mode="after")
    def _one_target(self) -> Measures:
        given = [k for k in ("output", "branch", "column", "chamber") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError("give exactly one of 'output', 'branch', 'column' or 'chamber' "
                             f"(got {given or 'none'})")
        if self.chamber is not None and self.quantity not in ("pressure", "temperature"):
            raise ValueError("a chamber channel needs 'quantity: pressure' or 'quantity: temperature'")
        if self.reference == "gauge" and not (self.chamber is not None and self.quantity == "pressure"
                                              or self.output is not None):
            raise ValueError("'reference: gauge' only applies to pressures")
        return self


class Calibration(Strict):
    """physical = gain * reading + offset (offset in the channel unit)."""

    gain: float = 1.0
    offset: float | str = 0.0
    reference: str = ""  # certificate, date, ...


class ChannelMeta(Strict):
    column: str | None = None  # CSV column (default: the channel name)
    quantity: str
    unit: str
    measures: Measures | str
    noise: float | str  # standard deviation, number in the channel unit or string with a unit
    calibration: Calibration = Calibration()
    sensor: str = ""
    notes: str = ""
    range: list[float | str] | None = None  # sensor range [low, high] (channel unit or with units; dashboard)
    steady: bool | float | str | None = None  # should hold steady: true, or the allowed drift (dashboard)

    @field_validator("quantity")
    @classmethod
    def _known_quantity(cls, value: str) -> str:
        if value not in SI_UNITS:
            raise ValueError(f"unknown quantity {value!r}; use one of {sorted(SI_UNITS)}")
        return value

    @field_validator("measures", mode="before")
    @classmethod
    def _measures(cls, value: Any) -> Any:
        if isinstance(value, str):
            return {"output": value}
        return value


class RecordMeta(Strict):
    record: str | None = None
    engine: str | None = None
    set: dict[str, Any] | list[str] = Field(default_factory=dict)
    date: str | _dt.date | _dt.datetime | None = None
    acquisition_rate: float | str | None = None
    time_column: str = "time_s"
    notes: str = ""
    operator: str = ""
    channels: dict[str, ChannelMeta]
    synthetic: dict[str, Any] | None = None  # the truth of a generated record (see calibration.synthetic)

    @field_validator("channels")
    @classmethod
    def _some_channels(cls, value: dict[str, ChannelMeta]) -> dict[str, ChannelMeta]:
        if not value:
            raise ValueError("a record needs at least one channel")
        return value


def value_to_si(value: float | str, unit: str, dimension: str, what: str) -> float:
    """A number in ``unit`` (or a string with its own unit) as an SI value of ``dimension``."""
    if isinstance(value, str):
        try:
            return to_si(value, dimension)
        except UnitError as exc:
            raise RecordError(f"{what}{exc}") from None
    scale, shift = unit_factor(unit, dimension, what)
    return float(value) * scale + shift


def difference_in_unit(value: float | str, unit: str, dimension: str) -> float:
    """A difference (noise level, offset) given as a number in ``unit`` or a string with its own unit,
    expressed in ``unit`` (temperature differences convert by scale only: 1 degC = 1 K)."""
    if not isinstance(value, str):
        return float(value)
    try:
        return difference_to_si(value, dimension, unit) / unit_factor(unit, dimension)[0]
    except UnitError as exc:
        raise RecordError(str(exc)) from None


def unit_factor(unit: str, dimension: str, what: str = "") -> tuple[float, float]:
    """(scale, shift) with SI = scale * value + shift for a value in ``unit`` of ``dimension``
    (:func:`flpee_opt.units.unit_factor`; a :class:`RecordError` prefixed by ``what``)."""
    try:
        return units.unit_factor(unit, dimension)
    except UnitError as exc:
        raise RecordError(f"{what}{exc}") from None


# --------------------------------------------------------------------------------------------------
# channels resolved against an engine
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ResolvedChannel:
    """A channel tied to a model output: ``y_model = outputs[index] - (p_amb if gauge)`` (SI)."""

    name: str
    output: str
    index: int
    gauge: bool
    unit_si: str
    is_level: bool  # a branch level (e.g. a lidar on a float): the float artefact may apply


def resolve_channel(engine, name: str, meta: ChannelMeta, where: str = "") -> ResolvedChannel:
    """Find the model output a channel measures and check that its quantity matches."""
    m = meta.measures
    assert isinstance(m, Measures)
    config = engine.config
    branch_names = [b.name for c in config.columns for b in c.branches]
    column_names = [c.name for c in config.columns]
    chamber_names = [c.name for c in config.chambers]
    prefix = f"{where}channel {name!r}: "
    gauge = m.reference == "gauge"
    if m.output is not None:
        output = m.output
        if output.startswith("gauge:"):
            output, gauge = output.removeprefix("gauge:"), True
    elif m.branch is not None:
        if m.branch not in branch_names:
            raise RecordError(f"{prefix}unknown branch {m.branch!r} (branches of {config.name!r}: {branch_names})")
        output = f"{m.branch}.level"
    elif m.column is not None:
        if m.column not in column_names:
            raise RecordError(f"{prefix}unknown column {m.column!r} (columns of {config.name!r}: {column_names})")
        output = f"{m.column}.v" if m.quantity == "velocity" else f"{m.column}.x"
    else:
        if m.chamber not in chamber_names:
            raise RecordError(f"{prefix}unknown chamber {m.chamber!r} (chambers of {config.name!r}: "
                              f"{chamber_names})")
        output = f"{m.chamber}.{'p' if m.quantity == 'pressure' else 'T'}"
    names = [s.name for s in engine.output_signals]
    if output not in names:
        raise RecordError(f"{prefix}the engine {config.name!r} has no output {output!r} (outputs: {', '.join(names)})")
    index = names.index(output)
    unit_si = engine.output_signals[index].unit
    expected = SI_UNITS[meta.quantity]
    if unit_si != expected:
        raise RecordError(f"{prefix}unit mismatch: quantity {meta.quantity!r} ({expected or 'no unit'}) but the "
                          f"model output {output!r} is in {unit_si or 'no unit'!r}")
    is_level = output.endswith(".level") or (output.endswith(".x") and output[:-2] in column_names)
    return ResolvedChannel(name, output, index, gauge, unit_si, is_level)


# --------------------------------------------------------------------------------------------------
# the record
# --------------------------------------------------------------------------------------------------
def readonly(a: np.ndarray) -> np.ndarray:
    """A read-only float copy of ``a`` (a record's samples are never changed in place)."""
    a = np.array(a, dtype=float, copy=True)
    a.flags.writeable = False
    return a


@dataclass(frozen=True)
class Record:
    """One experiment: raw samples (read-only, in channel units), the current processed samples (SI),
    per-channel masks of samples to use, noise levels (SI) and the history of preprocessing steps."""

    name: str
    meta: RecordMeta
    source: str
    raw_t: np.ndarray
    raw: dict[str, np.ndarray]
    t: np.ndarray
    values: dict[str, np.ndarray]  # SI, after calibration and preprocessing
    mask: dict[str, np.ndarray]  # True: sample is used
    noise: dict[str, float]  # SI standard deviations
    history: tuple[dict[str, Any], ...] = ()
    engine_path: Path | None = None
    warnings: tuple[str, ...] = ()

    @property
    def channels(self) -> list[str]:
        return list(self.values)

    @property
    def sample_period(self) -> float:
        return float(np.median(np.diff(self.t))) if len(self.t) > 1 else math.nan

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    def overrides(self) -> list[tuple[str, Any]]:
        """The metadata's ``set:`` as (dotted path, value) pairs (a mapping, or ``PATH=VALUE`` strings)."""
        try:
            return override_items(self.meta.set)
        except ModelError as exc:
            raise RecordError(f"{self.source}: set: {exc}") from None

    # ---- preprocessing ------------------------------------------------------------------------------
    def _step(self, entry: dict[str, Any], **changes: Any) -> Record:
        return replace(self, history=self.history + (entry,), **changes)

    def trim(self, start: float | None = None, end: float | None = None, rebase: bool = False) -> Record:
        """Keep samples with start <= t <= end (s); ``rebase`` shifts time so that the first kept sample is 0."""
        lo = -math.inf if start is None else float(start)
        hi = math.inf if end is None else float(end)
        keep = (self.t >= lo - 1e-12) & (self.t <= hi + 1e-12)
        if keep.sum() < 2:
            raise RecordError(f"{self.name}: trim [{start}, {end}] s keeps {int(keep.sum())} samples "
                              f"(record spans {self.t[0]:.4g} .. {self.t[-1]:.4g} s)")
        t = self.t[keep]
        shift = float(t[0]) if rebase else 0.0
        return self._step({"step": "trim", "start": start, "end": end, "rebase": rebase, "time_shift_s": shift,
                           "samples_before": len(self.t), "samples_after": int(keep.sum())},
                          t=t - shift, values={k: v[keep] for k, v in self.values.items()},
                          mask={k: m[keep] for k, m in self.mask.items()})

    def resample(self, rate: float) -> Record:
        """Linear interpolation onto a uniform grid at ``rate`` (Hz) within the record's span.  Masked samples
        are not used; a new sample is masked if it falls between masked samples.  The noise of the
        interpolated values is no longer independent when ``rate`` exceeds the original rate."""
        dt = 1.0 / float(rate)
        n = math.floor((self.t[-1] - self.t[0]) / dt + 1e-9) + 1
        t_new = self.t[0] + dt * np.arange(n)
        values, mask = {}, {}
        for k, v in self.values.items():
            ok = self.mask[k] & np.isfinite(v)
            values[k] = np.interp(t_new, self.t[ok], v[ok])
            near = np.interp(t_new, self.t, self.mask[k].astype(float))
            mask[k] = near > 0.999
        warn = ()
        if dt < 0.9 * self.sample_period:
            warn = ((f"{self.name}: resampled at {rate:g} Hz, above the original rate: neighbouring samples are "
                     "correlated and the standard errors are optimistic"),)
        return self._step({"step": "resample", "rate_hz": float(rate), "samples_before": len(self.t),
                           "samples_after": n}, t=t_new, values=values, mask=mask, warnings=self.warnings + warn)

    def decimate(self, factor: int) -> Record:
        """Keep every ``factor``-th sample (no filtering: the noise stays white)."""
        factor = int(factor)
        sel = slice(None, None, factor)
        return self._step({"step": "decimate", "factor": factor, "samples_before": len(self.t),
                           "samples_after": len(self.t[sel])}, t=self.t[sel],
                          values={k: v[sel] for k, v in self.values.items()},
                          mask={k: m[sel] for k, m in self.mask.items()})

    def lowpass(self, cutoff: float, order: int = 4, channels: list[str] | None = None) -> Record:
        """Zero-phase Butterworth low-pass (``cutoff`` in Hz).  Needs near-uniform sampling.  The filtered noise
        is coloured: the residuals will not be white and the standard errors are optimistic; the noise level
        used for the weights is scaled by the filter's noise gain."""
        from scipy.signal import butter, sosfiltfilt, sosfreqz

        fs = 1.0 / self.sample_period
        if not 0 < cutoff < fs / 2:
            raise RecordError(f"{self.name}: lowpass cutoff {cutoff:g} Hz must lie in (0, {fs / 2:g}) Hz (Nyquist)")
        jitter = float(np.std(np.diff(self.t)) / self.sample_period)
        sos = butter(order, cutoff, fs=fs, output="sos")
        # noise gain of the two-pass filter: sqrt(mean |H|^4) over the band
        _, h = sosfreqz(sos, worN=4096, fs=fs)
        gain = float(np.sqrt(np.mean(np.abs(h) ** 4)))
        values, noise = dict(self.values), dict(self.noise)
        targets = channels or list(self.values)
        for k in targets:
            v = values[k]
            if not np.all(np.isfinite(v)):
                raise RecordError(f"{self.name}: lowpass on channel {k!r} with non-finite samples; drop or exclude "
                                  "them first")
            values[k] = sosfiltfilt(sos, v)
            noise[k] = self.noise[k] * gain
        warn = ((f"{self.name}: low-pass filtered ({cutoff:g} Hz): filtered noise is coloured, standard errors "
                 "are optimistic"),)
        return self._step({"step": "lowpass", "cutoff_hz": float(cutoff), "order": order, "channels": targets,
                           "noise_gain": gain, "relative_time_jitter": jitter},
                          values=values, noise=noise, warnings=self.warnings + warn)

    def remove_offset(self, channel: str, start: float, end: float, value: float = 0.0) -> Record:
        """Subtract a constant from ``channel`` so that its mean over [start, end] (s) equals ``value`` (SI):
        for a window where the true value is known (e.g. a gauge pressure of 0 once the tank is empty)."""
        self._need(channel)
        sel = (self.t >= start) & (self.t <= end) & self.mask[channel] & np.isfinite(self.values[channel])
        if sel.sum() < 1:
            raise RecordError(f"{self.name}: remove_offset window [{start}, {end}] s holds no samples of {channel!r}")
        offset = float(np.mean(self.values[channel][sel]) - value)
        std_err = self.noise[channel] / math.sqrt(sel.sum())
        values = dict(self.values)
        values[channel] = self.values[channel] - offset
        return self._step({"step": "remove_offset", "channel": channel, "window_s": [start, end],
                           "reference_value_si": value, "offset_removed_si": offset,
                           "offset_std_error_si": std_err, "samples": int(sel.sum())}, values=values)

    def exclude(self, start: float, end: float, channels: list[str] | None = None, reason: str = "") -> Record:
        """Mask the samples in [start, end] (s) of some or all channels (kept in the data, not fitted)."""
        targets = channels or list(self.values)
        mask = dict(self.mask)
        sel = (self.t >= start) & (self.t <= end)
        n = 0
        for k in targets:
            self._need(k)
            n += int((sel & mask[k]).sum())
            mask[k] = mask[k] & ~sel
        return self._step({"step": "exclude", "window_s": [start, end], "channels": targets, "reason": reason,
                           "samples_masked": n}, mask=mask)

    def drop_nan(self) -> Record:
        """Mask non-finite samples (explicit: by default non-finite samples are an error at load time)."""
        mask = {k: self.mask[k] & np.isfinite(v) for k, v in self.values.items()}
        n = int(sum((~np.isfinite(v)).sum() for v in self.values.values()))
        return self._step({"step": "drop_nan", "samples_masked": n}, mask=mask)

    def apply(self, steps: list[dict[str, Any]] | None) -> Record:
        """Apply preprocessing steps given as ``[{trim: {start: 1, end: 30}}, {lowpass: {cutoff: 10}}, ...]``;
        values may carry units (``"2 s"``, ``"0 kPa"``)."""
        rec = self
        for entry in steps or []:
            if not isinstance(entry, dict) or len(entry) != 1:
                raise RecordError(f"{self.name}: a preprocessing step is a mapping with one key, e.g. "
                                  f"{{trim: {{start: 0.5, end: 30}}}} (got {entry!r})")
            (kind, args), = entry.items()
            args = dict(args or {})
            fn = {"trim": rec.trim, "resample": rec.resample, "lowpass": rec.lowpass, "filter": rec.lowpass,
                  "remove_offset": rec.remove_offset, "exclude": rec.exclude, "decimate": rec.decimate,
                  "drop_nan": rec.drop_nan}.get(kind)
            if fn is None:
                raise RecordError(f"{self.name}: unknown preprocessing step {kind!r} (known: trim, resample, lowpass, "
                                  "remove_offset, exclude, decimate, drop_nan)")
            for key in ("start", "end"):
                if isinstance(args.get(key), str):
                    args[key] = to_si(args[key], "time")
            if "window" in args:
                args["start"], args["end"] = (to_si(v, "time") if isinstance(v, str) else float(v)
                                              for v in args.pop("window"))
            for key in ("rate", "cutoff"):
                if isinstance(args.get(key), str):
                    args[key] = value_to_si(args[key], "Hz", "frequency", f"{self.name}: {kind}.{key}: ")
            if kind == "remove_offset" and "value" in args:
                ch = args.get("channel")
                rec._need(ch)
                meta = rec.meta.channels[ch]
                args["value"] = value_to_si(args["value"], meta.unit, meta.quantity, f"{rec.name}: ")
            try:
                rec = fn(**args)
            except TypeError as exc:
                raise RecordError(f"{self.name}: preprocessing step {kind!r}: {exc}") from None
        return rec

    def _need(self, channel: str | None) -> None:
        if channel not in self.values:
            raise RecordError(f"{self.name}: no channel {channel!r} (channels: {self.channels})")

    def frame(self):
        """pandas DataFrame of the processed samples (SI), masked samples as NaN."""
        import pandas as pd

        data = {"time_s": self.t}
        for k, v in self.values.items():
            data[k] = np.where(self.mask[k], v, np.nan)
        return pd.DataFrame(data)


# --------------------------------------------------------------------------------------------------
# loading
# --------------------------------------------------------------------------------------------------
def load_metadata(path: str | Path) -> RecordMeta:
    """Read and validate a record's YAML metadata (errors: :class:`RecordError`, one line per problem)."""
    raw = read_yaml_mapping(path, "record metadata", RecordError, missing_hint="a record is RUN.csv plus RUN.yaml",
                            not_mapping="the metadata must be a mapping")
    return validate_strict(RecordMeta, raw, f"invalid record metadata {path}", RecordError)


def validate_strict(schema: type[BaseModel], raw: dict[str, Any], title: str, error: type[Exception]) -> Any:
    """``schema.model_validate(raw)``; a validation error becomes ``error`` with the engine loader's message
    format (:func:`flpee_opt.schema.format_pydantic_errors`)."""
    try:
        return schema.model_validate(raw)
    except ValidationError as exc:
        raise error(format_pydantic_errors(raw, exc, title)) from None


def load_record(csv_path: str | Path, meta_path: str | Path | None = None, engine=None,
                allow_nan: bool = False) -> Record:
    """Read and validate a record.  ``meta_path`` defaults to the CSV path with suffix ``.yaml``.

    With ``engine`` (an :class:`~flpee_opt.model.Engine`) every channel is also resolved against the model
    outputs.  ``allow_nan`` keeps missing samples as NaN (to be masked by the ``drop_nan`` step) instead of
    failing.  Errors (:class:`RecordError`) name the file and the channel: missing time column or channel
    columns, non-numeric entries, NaNs, non-monotonic or repeated times, unit mismatches, unknown outputs.
    """
    import pandas as pd

    csv_path = Path(csv_path)
    meta_path = Path(meta_path) if meta_path is not None else csv_path.with_suffix(".yaml")
    meta = load_metadata(meta_path)
    if not csv_path.exists():
        raise RecordError(f"record data {str(csv_path)!r} does not exist")
    try:
        df = pd.read_csv(csv_path, comment="#")
    except Exception as exc:  # noqa: BLE001 - any parser error is reported with the file name
        raise RecordError(f"{csv_path}: cannot read as CSV: {exc}") from None
    df.columns = [str(c).strip() for c in df.columns]
    src = str(csv_path)
    if meta.time_column not in df.columns:
        raise RecordError(f"{src}: no time column {meta.time_column!r} (columns: {list(df.columns)})")
    t = pd.to_numeric(df[meta.time_column], errors="coerce").to_numpy(dtype=float)
    if not np.all(np.isfinite(t)):
        bad = int(np.argmax(~np.isfinite(t)))
        raise RecordError(f"{src}: time column {meta.time_column!r} has a missing or non-numeric entry at row {bad + 2} "
                          f"({df[meta.time_column].iloc[bad]!r})")
    if len(t) < 2:
        raise RecordError(f"{src}: fewer than 2 samples")
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0))
        kind = "repeated" if dt[k] == 0 else "decreasing"
        raise RecordError(f"{src}: time is not strictly increasing: {kind} time at row {k + 3} "
                          f"(t = {t[k]:.6g} s followed by {t[k + 1]:.6g} s); sort the samples or fix the clock")
    raw: dict[str, np.ndarray] = {}
    values: dict[str, np.ndarray] = {}
    noise: dict[str, float] = {}
    missing = []
    for name, ch in meta.channels.items():
        col = ch.column or name
        if col not in df.columns:
            missing.append(f"{name!r} (column {col!r})" if col != name else repr(name))
    if missing:
        cols = [c for c in df.columns if c != meta.time_column]
        raise RecordError(f"{src}: channel{'s' if len(missing) > 1 else ''} {', '.join(missing)} declared in "
                          f"{meta_path.name} but missing from the CSV (data columns: {cols})")
    for name, ch in meta.channels.items():
        col = ch.column or name
        where = f"{src}: channel {name!r}: "
        series = pd.to_numeric(df[col], errors="coerce")
        v = series.to_numpy(dtype=float)
        nonnum = series.isna() & df[col].notna()
        if nonnum.any():
            k = int(np.argmax(nonnum.to_numpy()))
            raise RecordError(f"{where}non-numeric entry {df[col].iloc[k]!r} at row {k + 2}")
        if not allow_nan and not np.all(np.isfinite(v)):
            bad = np.where(~np.isfinite(v))[0]
            raise RecordError(f"{where}{len(bad)} missing/NaN sample{'s' if len(bad) > 1 else ''}, first at row "
                              f"{bad[0] + 2} (t = {t[bad[0]]:.6g} s); repair the file, or list the preprocessing step "
                              "'drop_nan' for this record (it masks them) if they are known dropouts")
        scale, shift = unit_factor(ch.unit, ch.quantity, where)
        cal = ch.calibration
        try:
            cal_offset = difference_in_unit(cal.offset, ch.unit, ch.quantity)
        except RecordError as exc:
            raise RecordError(f"{where}calibration.offset: {exc}") from None
        physical = cal.gain * v + cal_offset
        raw[name] = readonly(v)
        values[name] = scale * physical + shift
        try:
            sigma = difference_in_unit(ch.noise, ch.unit, ch.quantity) * scale
        except RecordError as exc:
            raise RecordError(f"{where}noise: {exc}") from None
        if not sigma > 0:
            raise RecordError(f"{where}noise must be a positive standard deviation (got {ch.noise!r})")
        noise[name] = float(sigma)
    engine_path = None
    if meta.engine:
        engine_path = (meta_path.parent / meta.engine).resolve()
    rec = Record(name=meta.record or csv_path.stem, meta=meta, source=src, raw_t=readonly(t), raw=raw,
                 t=np.array(t), values=values, mask={k: np.ones(len(t), dtype=bool) for k in values},
                 noise=noise, engine_path=engine_path)
    if engine is not None:
        for name, ch in meta.channels.items():
            resolve_channel(engine, name, ch, where=f"{src}: ")
    return rec


def record_from_arrays(name: str, t: np.ndarray, data: dict[str, np.ndarray], meta: RecordMeta,
                       source: str = "<memory>") -> Record:
    """A record from arrays in channel units (as in the CSV), validated like a file."""
    import tempfile

    import pandas as pd

    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / f"{name}.csv"
        pd.DataFrame({meta.time_column: t, **data}).to_csv(csv, index=False, float_format="%.10g")
        (Path(tmp) / f"{name}.yaml").write_text(yaml.safe_dump(meta.model_dump(mode="json", exclude_none=True),
                                                               sort_keys=False))
        rec = load_record(csv)
    return replace(rec, source=source)


def dump_metadata(meta: RecordMeta) -> str:
    data = meta.model_dump(mode="json", exclude_none=True)
    for ch in data.get("channels", {}).values():
        if isinstance(ch.get("measures"), dict):
            ch["measures"] = {k: v for k, v in ch["measures"].items() if not (k == "reference" and v == "absolute")}
    return yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
