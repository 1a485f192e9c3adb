"""Calibration studies: a YAML file that names the engine, the records, the channels to fit and the free
parameters; :func:`run_study` fits them and writes the result folder.

Study file (paths relative to the study file; numbers may carry units)::

    name: tus12a_dry_cd
    engine: ../models/rigs/tus12a_tank_u.yaml
    set: {}                                  # overrides for every record (optional)
    records:
      - file: ../tests/data/calib_tus12a_run1.csv      # + calib_tus12a_run1.yaml (metadata)
        preprocess:
          - remove_offset: {channel: p_tank, window: [12 s, 15 s], value: 0 kPa}
        initial: model                       # model | free | [main.x, main.v, ...]
        set: {}                              # extra overrides for this record
      - synthetic: {...}                     # or a record generated on the fly (calibration.synthetic)
        name: run_b
    channels:
      p_tank: {}
      lidar: {offset: estimate, float_sink: estimate, weight: 1}
    parameters:
      columns.main.friction.dry_force: {initial: 0.8 N, lower: 0 N, upper: 5 N}
      valves.discharge.discharge_coefficient: {initial: 0.5, lower: 0.05, upper: 1}
      columns.main.initial.displacement: {initial: -190 mm, lower: -300 mm, upper: 0 mm, per_record: true}
    estimator: {interval: 0.1 s, integrator: auto, velocity_width: 1e-4 m/s, verbose: false}

Result folder: ``calibration.json`` (estimates, standard errors, correlation, residual statistics, solver,
warnings), ``calibrated.yaml`` (an overlay of the fitted shared parameters for ``flpee simulate --params``;
written only when the parameters are identifiable), ``model_resolved.yaml`` (every parameter with its SI value
and unit at the fitted shared parameters, the study's ``set`` applied, and the engine's structure:
``results.write_common``, as ``flpee pss`` writes it; per-record parameters keep the engine's value there, their
estimates are in ``calibration.json``), ``run.json``, ``fit_<record>.png`` (measured solid, model dashed,
residuals) and ``fit_<record>.csv``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import typing
from dataclasses import replace
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, create_model, model_validator

from ..config import ModelError, load_model, parameter_table
from ..schema import Strict, read_yaml_mapping
from ..units import UnitError, to_si
from .estimator import (
    CalibrationResult,
    ChannelFit,
    EstimatorOptions,
    FreeParameter,
    RecordFit,
    fit,
)
from .records import load_record, validate_strict
from .synthetic import spec_from_dict, synthetic_record


class StudyError(ValueError):
    """The study file is invalid."""


class RecordEntry(Strict):
    file: str | None = None
    metadata: str | None = None
    synthetic: dict[str, Any] | None = None
    name: str | None = None
    preprocess: list[dict[str, Any]] = Field(default_factory=list)
    initial: Literal["model", "free"] | list[str] = "model"
    set: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _source(self) -> RecordEntry:
        if (self.file is None) == (self.synthetic is None):
            raise ValueError("a record needs exactly one of 'file' (a CSV with its YAML metadata) or 'synthetic'")
        return self


class ChannelEntry(Strict):
    weight: float = Field(default=1.0, gt=0)
    offset: Literal["estimate", "none"] | float | str = "none"
    float_sink: Literal["estimate", "none"] | float | str = "none"


class ParameterEntry(Strict):
    initial: float | str  # 'record': each record's own value (per-record parameters)
    lower: float | str | None = None
    upper: float | str | None = None
    scale: float | str | None = None
    per_record: bool = False


def _estimator_entry() -> type[Strict]:
    """The ``estimator:`` block of a study file: the fields of :class:`EstimatorOptions` (the one definition),
    quantities as numbers or strings with units (converted by :func:`estimator_options`), ``auto`` for the
    fields whose None means automatic."""
    hints = typing.get_type_hints(EstimatorOptions)
    entries: dict[str, Any] = {}
    for f in dataclasses.fields(EstimatorOptions):
        if "dimension" in f.metadata:
            entries[f.name] = (float | str, f.default)
        elif f.metadata.get("auto"):
            kept = tuple(a for a in typing.get_args(hints[f.name]) if a is not type(None))
            entries[f.name] = (typing.Union[(*kept, Literal["auto"])], "auto")
        else:
            entries[f.name] = (hints[f.name], f.default)
    return create_model("EstimatorEntry", __base__=Strict, __doc__=_estimator_entry.__doc__, **entries)


EstimatorEntry = _estimator_entry()


def estimator_options(entry: Any) -> EstimatorOptions:
    """The options of a validated ``estimator:`` block: quantities in SI (an error names the field), ``auto`` as
    None."""
    values: dict[str, Any] = {}
    for f in dataclasses.fields(EstimatorOptions):
        value = getattr(entry, f.name)
        if "dimension" in f.metadata:
            value = _si(value, f.metadata["dimension"], f"estimator.{f.name}")
        elif f.metadata.get("auto") and value == "auto":
            value = None
        values[f.name] = value
    return EstimatorOptions(**values)


class StudyModel(Strict):
    name: str
    description: str = ""
    engine: str
    set: dict[str, Any] = Field(default_factory=dict)
    records: list[RecordEntry]
    channels: dict[str, ChannelEntry | None]
    parameters: dict[str, ParameterEntry]
    estimator: EstimatorEntry = EstimatorEntry()
    plots: bool = True


def load_study(path: str | Path) -> tuple[StudyModel, Path]:
    path = Path(path)
    raw = read_yaml_mapping(path, "study file", StudyError, not_mapping="the top level must be a mapping")
    return validate_strict(StudyModel, raw, f"invalid study {path}", StudyError), path.parent.resolve()


def _si(value: Any, dimension: str, what: str) -> float:
    try:
        return to_si(value, dimension) if isinstance(value, str) else float(value)
    except UnitError as exc:
        raise StudyError(f"{what}: {exc}") from None


def build_problem(study: StudyModel, base: Path) -> dict[str, Any]:
    """Records, channels, parameters and options of a study (records loaded and preprocessed)."""
    engine_path = (base / study.engine).resolve()
    try:
        config = load_model(engine_path, study.set or None)
    except ModelError as exc:
        raise StudyError(str(exc)) from None
    infos = {info.path: info for info in parameter_table(config)}
    records = []
    for k, entry in enumerate(study.records):
        if entry.file is not None:
            csv = (base / entry.file).resolve()
            meta = (base / entry.metadata).resolve() if entry.metadata else None
            rec = load_record(csv, meta, allow_nan=any("drop_nan" in step for step in entry.preprocess))
        else:
            data = dict(entry.synthetic)
            data.setdefault("engine", str(engine_path))
            data.setdefault("name", entry.name or f"synthetic_{k + 1}")
            try:
                spec = spec_from_dict(data, base)
            except (ValueError, TypeError) as exc:
                raise StudyError(f"records[{k}].synthetic: {exc}") from None
            rec = synthetic_record(spec)
        if entry.name:
            rec = replace(rec, name=entry.name)
        rec = rec.apply(entry.preprocess)
        records.append(RecordFit(rec, initial=entry.initial, set=dict(entry.set)))
    channels = []
    for name, ch in study.channels.items():
        ch = ch or ChannelEntry()
        offset = ch.offset
        if isinstance(offset, str) and offset not in ("estimate", "none"):
            raise StudyError(f"channels.{name}.offset: use 'estimate', 'none' or a number in SI units (got {offset!r})")
        fs = ch.float_sink
        if isinstance(fs, str) and fs not in ("estimate", "none"):
            try:
                fs = to_si(fs, "time_squared")
            except UnitError:
                raise StudyError(f"channels.{name}.float_sink: use 'estimate', 'none' or a gain in s^2 (got {fs!r})") from None
        channels.append(ChannelFit(name, weight=ch.weight, offset=offset, float_sink=fs))
    params = []
    for path, pe in study.parameters.items():
        if path not in infos:
            close = [n for n in infos if path.split(".")[-1] in n][:8]
            raise StudyError(f"parameters: unknown parameter {path!r}" + (f" (similar: {close})" if close else "")
                             + "; `flpee check ENGINE` lists every parameter path")
        dim = infos[path].dimension
        params.append(FreeParameter(
            path=path, initial=None if pe.initial == "record" else _si(pe.initial, dim, f"parameters.{path}.initial"),
            lower=-math.inf if pe.lower is None else _si(pe.lower, dim, f"parameters.{path}.lower"),
            upper=math.inf if pe.upper is None else _si(pe.upper, dim, f"parameters.{path}.upper"),
            scale=None if pe.scale is None else _si(pe.scale, dim, f"parameters.{path}.scale"),
            per_record=pe.per_record))
    options = estimator_options(study.estimator)
    return {"engine": engine_path, "records": records, "channels": channels, "parameters": params,
            "options": options, "units": {p: infos[p].unit for p in infos}}


def run_study(study_path: str | Path, out_dir: str | Path | None = None, verbose: bool | None = None
              ) -> tuple[CalibrationResult, dict[str, Any]]:
    """Load, fit and (with ``out_dir``) write a study.  Returns the result and the JSON summary."""
    study, base = load_study(study_path)
    problem = build_problem(study, base)
    if verbose is not None:
        problem["options"].verbose = verbose
    result = fit(problem["engine"], problem["records"], problem["channels"], problem["parameters"],
                 problem["options"], study.set or None)
    summary = summarise(study, problem, result, Path(study_path))
    if out_dir is not None:
        write_results(Path(out_dir), study, problem, result, summary)
    return result, summary


def summarise(study: StudyModel, problem: dict[str, Any], result: CalibrationResult, study_path: Path) -> dict[str, Any]:
    data = result.to_dict()
    records = []
    truth: dict[str, Any] = {}
    for rf in problem["records"]:
        rec = rf.record
        records.append({"name": rec.name, "source": rec.source, "samples": len(rec.t),
                        "span_s": [float(rec.t[0]), float(rec.t[-1])], "date": str(rec.meta.date or ""),
                        "acquisition_rate": rec.meta.acquisition_rate, "notes": rec.meta.notes,
                        "set": rec.meta.set, "initial": rf.initial, "preprocessing": list(rec.history),
                        "warnings": list(rec.warnings),
                        "channels": {k: {"quantity": c.quantity, "unit": c.unit, "noise_si": rec.noise.get(k),
                                         "sensor": c.sensor} for k, c in rec.meta.channels.items()}})
        syn = rec.meta.synthetic or {}
        for path, value in (syn.get("truth_si") or {}).items():
            if path in result.parameters:
                entry = truth.setdefault(path, {"truth": value, "records": []})
                entry["records"].append(rec.name)
    for path, entry in truth.items():
        est = result.parameters[path]
        entry["error_over_std_error"] = (est["estimate"] - entry["truth"]) / est["std_error"]
        entry["relative_error"] = (est["estimate"] - entry["truth"]) / entry["truth"] if entry["truth"] else None
    out = {"study": study.name, "description": study.description, "study_file": str(study_path),
           "engine": str(problem["engine"]), "date": _dt.datetime.now().isoformat(timespec="seconds"),
           **data, "records": records}
    if truth:
        out["synthetic_truth"] = truth
    return out


def overlay_text(study: StudyModel, result: CalibrationResult, units: dict[str, str]) -> str:
    """``calibrated.yaml``: the fitted shared parameters as an overlay for ``flpee simulate --params``."""
    lines = [f"# calibrated parameters of study {study.name!r} ({_dt.date.today().isoformat()})",
             "# use: flpee simulate ENGINE --params calibrated.yaml",
             "# estimate +- standard error (Gauss-Newton covariance scaled by the residual variance)",
             "parameters:"]
    for path, e in result.parameters.items():
        unit = units.get(path, "")
        value = f"{e['estimate']:.8g} {unit}" if unit else f"{e['estimate']:.8g}"
        lines.append(f"  {path}: {value}   # +- {e['std_error']:.3g}{' ' + unit if unit else ''} "
                     f"(initial {e['initial']:.6g})")
    return "\n".join(lines) + "\n"


def write_results(out: Path, study: StudyModel, problem: dict[str, Any], result: CalibrationResult,
                  summary: dict[str, Any]) -> None:
    import pandas as pd

    from ..results import prepare_dir, write_common, write_json
    from .plots import plot_record_fit

    out = prepare_dir(out)
    # the engine at the fitted shared parameters, and command, versions and date, as every result folder of the
    # toolkit carries them
    write_common(out, result.engine, result.parameter_vector(),
                 {"study": study.name, "engine": str(problem["engine"]), "solver": summary.get("solver")})
    files = ["calibration.json", "model_resolved.yaml", "run.json"]
    overlay = out / "calibrated.yaml"
    if result.identifiable:
        overlay.write_text(overlay_text(study, result, problem["units"]))
        files.append("calibrated.yaml")
    elif overlay.exists():
        overlay.unlink()
    for fit_ in result.fits:
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in fit_.name)
        data = {"time_s": fit_.t}
        for ch in fit_.data:
            unit = fit_.units[ch]
            data[f"{ch}.measured[{unit}]"] = fit_.data[ch]
            data[f"{ch}.model[{unit}]"] = fit_.model[ch]
            data[f"{ch}.residual[{unit}]"] = fit_.residual[ch]
        pd.DataFrame(data).to_csv(out / f"fit_{safe}.csv", index=False, float_format="%.9g")
        files.append(f"fit_{safe}.csv")
        if study.plots:
            plot_record_fit(fit_, out / f"fit_{safe}.png", title=f"{study.name}: {fit_.name}")
            files.append(f"fit_{safe}.png")
    summary["files"] = files
    write_json(out / "calibration.json", summary)
