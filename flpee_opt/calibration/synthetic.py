"""Synthetic experiments: records generated from the model with known parameters, for tests and demos.

The truth is simulated by the event-driven simulator (:mod:`flpee_opt.simulate`: exact stick-slip dry
friction, exact events) at tolerances 100 times tighter than the engine's (``TRUTH_RTOL``, ``TRUTH_ATOL``),
on a fine output grid (0.5 ms), and interpolated linearly at the sample instants (interpolation error
< 1e-7 m and < 0.1 Pa for the shipped rigs).  At the engine's default tolerances (rtol 1e-8) the
integration error of the 0.5 ms grid's CVODES restarts grows to 3.6 um RMS over a 30 s TUS1 record
(0.012 of the 0.3 mm lidar noise), enough to shift a noise-free fit of dry and viscous friction by
+0.06-0.07 standard errors; at rtol 1e-10 it is 0.05 um, at the same cost.  On top of the model output
the generator adds, per channel:

* white Gaussian sensor noise of standard deviation ``noise``;
* a constant sensor ``offset``;
* for level channels read by a lidar on a float, the float artefact ``float_sink * max(0, a)`` (see
  :mod:`.measurement`);

(``add_noise: false`` keeps the stated noise in the metadata, for the fit's weights, but adds none to the
samples: a noise-free twin of a record, for bias checks), and per record a sample-time ``jitter``
(standard deviation, s): the sample instants are
``t_k = k / rate + e_k``, e_k ~ N(0, jitter) clipped to +-0.4/rate.  With ``timestamps: actual`` (default)
the CSV holds the true instants (a DAQ that logs its clock); with ``timestamps: nominal`` it holds
``k / rate`` while the samples were taken at the jittered instants (an unmodelled timing error).

The sidecar metadata records the truth (parameters, offsets, float gain, seed) under ``synthetic:``.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ..config import load_model
from ..model import build_engine
from ..simulate import Simulator
from ..units import to_si
from .measurement import output_and_acceleration
from .records import (
    ChannelMeta,
    Measures,
    Record,
    RecordMeta,
    difference_in_unit,
    dump_metadata,
    record_from_arrays,
    resolve_channel,
    unit_factor,
)

TRUTH_RTOL = 1e-10  # integrator tolerances of the truth simulation (the engine's defaults: 1e-8, 1e-9)
TRUTH_ATOL = 1e-11


@dataclass
class SyntheticChannel:
    """A channel of a synthetic record.  ``noise`` and ``offset`` are in ``unit``; ``float_sink`` in s^2."""

    name: str
    measures: dict[str, Any] | str
    quantity: str
    unit: str
    noise: float
    offset: float = 0.0
    float_sink: float = 0.0
    sensor: str = ""

    @classmethod
    def from_dict(cls, name: str, data: dict[str, Any]) -> SyntheticChannel:
        known = {"measures", "quantity", "unit", "noise", "offset", "float_sink", "sensor"}
        extra = set(data) - known
        if extra:
            raise ValueError(f"synthetic channel {name!r}: unknown keys {sorted(extra)} (known: {sorted(known)})")
        data = dict(data)
        for key in ("noise", "offset"):
            if isinstance(data.get(key), str):
                data[key] = difference_in_unit(data[key], data["unit"], data["quantity"])
        if isinstance(data.get("float_sink"), str):
            data["float_sink"] = to_si(data["float_sink"], "time_squared")
        return cls(name=name, **data)


@dataclass
class SyntheticSpec:
    engine: str
    channels: list[SyntheticChannel]
    truth: dict[str, Any] = field(default_factory=dict)
    set: dict[str, Any] = field(default_factory=dict)
    t_end: float = 30.0
    rate: float = 100.0
    jitter: float = 0.0
    timestamps: str = "actual"
    seed: int = 0
    name: str = "synthetic"
    notes: str = ""
    add_noise: bool = True  # False: the metadata states the noise (the fit's weights), the samples carry none


def generate(spec: SyntheticSpec, x0: np.ndarray | None = None,
             u0: np.ndarray | None = None) -> tuple[np.ndarray, dict[str, np.ndarray], RecordMeta]:
    """Simulate the truth and return (CSV time column, CSV channel columns in channel units, metadata).

    ``x0``/``u0`` (scaled state and modes of the truth engine, as ``Simulator.run`` takes them) start the
    truth from a given state instead of the engine's initial one, e.g. a state of its periodic cycle for a
    record of an engine already running."""
    overrides = dict(spec.set)
    overrides.update(spec.truth)
    config = load_model(spec.engine, overrides)
    engine = build_engine(config)
    rng = np.random.default_rng(spec.seed)
    rate = float(spec.rate)
    dt = 1.0 / rate
    n = math.floor(spec.t_end * rate + 1e-9) + 1
    t_nom = dt * np.arange(n)
    jitter = float(spec.jitter)
    if jitter > 0:
        e = np.clip(rng.normal(0.0, jitter, n), -0.4 * dt, 0.4 * dt)
        e[0] = abs(e[0])
        t_true = np.clip(t_nom + e, 0.0, None)
    else:
        t_true = t_nom.copy()
    tol = config.simulation
    sim = Simulator(engine, rtol=min(tol.rtol, TRUTH_RTOL), atol=min(tol.atol, TRUTH_ATOL))
    result = sim.run(t_end=float(t_true[-1]) + 2 * dt, output_step=min(5e-4, dt / 10), x0=x0, u0=u0)
    if result.status == "stopped":
        raise RuntimeError(f"synthetic record {spec.name!r}: the simulation stopped: {result.message}")
    # states by linear interpolation, modes of the left sample
    ts = result.t
    order = np.argsort(ts, kind="stable")
    ts, xs, us = ts[order], result.x[order], result.u[order]
    X = np.column_stack([np.interp(t_true, ts, xs[:, j]) for j in range(xs.shape[1])])
    left = np.clip(np.searchsorted(ts, t_true, side="right") - 1, 0, len(ts) - 1)
    U = us[left]
    p = engine.p_values
    x_sym, u_sym = ca.SX.sym("x", engine.x.numel()), ca.SX.sym("u", len(engine.modes))
    metas: dict[str, Any] = {}
    columns: dict[str, np.ndarray] = {}
    truth_channels: dict[str, Any] = {}
    p_amb = engine.param_value("ambient.pressure")
    for ch in spec.channels:
        measures = ch.measures if isinstance(ch.measures, dict) else {"output": ch.measures}
        meta = ChannelMeta(quantity=ch.quantity, unit=ch.unit, measures=Measures(**measures), noise=ch.noise,
                           sensor=ch.sensor)
        rc = resolve_channel(engine, ch.name, meta)
        h, a = output_and_acceleration(engine, rc.index, x_sym, u_sym, engine.p)
        fn = ca.Function("ha", [x_sym, u_sym, engine.p], [h, a]).map(n)
        hv, av = (np.asarray(v).ravel() for v in fn(X.T, U.T, p))
        if rc.gauge:
            hv = hv - p_amb
        physical = hv - (ch.float_sink * np.maximum(av, 0.0) if ch.float_sink else 0.0)
        scale, shift = unit_factor(ch.unit, ch.quantity)
        draws = rng.standard_normal(n)  # drawn either way: a noise-free record has the same jitter as its noisy twin
        reading = (physical - shift) / scale + ch.offset + (ch.noise * draws if spec.add_noise else 0.0)
        columns[ch.name] = reading
        metas[ch.name] = {"quantity": ch.quantity, "unit": ch.unit, "measures": measures, "noise": ch.noise,
                          "sensor": ch.sensor or "synthetic"}
        truth_channels[ch.name] = {"offset": ch.offset, "float_sink_s2": ch.float_sink, "noise": ch.noise}
    t_csv = t_true if spec.timestamps == "actual" else t_nom
    meta = RecordMeta.model_validate({
        "record": spec.name,
        "engine": str(spec.engine),
        "set": {k: v for k, v in spec.set.items()},
        "date": _dt.date.today().isoformat(),
        "acquisition_rate": f"{rate:g} Hz",
        "notes": spec.notes or "synthetic record generated by flpee_opt.calibration.synthetic",
        "channels": metas,
        "synthetic": {"truth": {k: v for k, v in spec.truth.items()},
                      "truth_si": {k: engine.param_value(k) for k in spec.truth},
                      "channels": truth_channels, "seed": spec.seed, "jitter_s": jitter, "noise_added": spec.add_noise,
                      "timestamps": spec.timestamps, "t_end_s": spec.t_end,
                      "simulation": result.message},
    })
    return t_csv, columns, meta


def write_record(t: np.ndarray, columns: dict[str, np.ndarray], meta: RecordMeta, csv_path: str | Path) -> Path:
    """Write RUN.csv and RUN.yaml; the engine path in the metadata is made relative to the YAML."""
    import pandas as pd

    csv_path = Path(csv_path)
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    if meta.engine:
        relative = os.path.relpath(Path(meta.engine).resolve(), csv_path.parent.resolve())
        meta = meta.model_copy(update={"engine": relative})
    pd.DataFrame({meta.time_column: t, **columns}).to_csv(csv_path, index=False, float_format="%.9g")
    csv_path.with_suffix(".yaml").write_text(dump_metadata(meta))
    return csv_path


def synthetic_record(spec: SyntheticSpec) -> Record:
    """Generate a record in memory (validated exactly like a record read from files)."""
    t, columns, meta = generate(spec)
    meta = meta.model_copy(update={"engine": str(Path(spec.engine).resolve())})
    rec = record_from_arrays(spec.name, t, columns, meta, source=f"<synthetic {spec.name}>")
    return rec


def spec_from_dict(data: dict[str, Any], base: Path | None = None) -> SyntheticSpec:
    """A :class:`SyntheticSpec` from a study entry ``synthetic: {...}`` (paths relative to ``base``)."""
    data = dict(data)
    engine = data.pop("engine")
    if base is not None and not Path(engine).is_absolute():
        engine = str((base / engine).resolve())
    chans = [SyntheticChannel.from_dict(k, v) for k, v in (data.pop("channels") or {}).items()]
    for key in ("t_end", "jitter"):
        if isinstance(data.get(key), str):
            data[key] = to_si(data[key], "time")
    if isinstance(data.get("rate"), str):
        data["rate"] = to_si(data["rate"], "frequency")
    known = set(SyntheticSpec.__dataclass_fields__) - {"engine", "channels"}
    extra = set(data) - known
    if extra:
        raise ValueError(f"synthetic record: unknown keys {sorted(extra)} (known: {sorted(known)})")
    return SyntheticSpec(engine=engine, channels=chans, **data)


# --------------------------------------------------------------------------------------------------
# the shipped example records (tests/data/calib_*)
# --------------------------------------------------------------------------------------------------
def example_specs(models_dir: Path) -> list[SyntheticSpec]:
    """The synthetic records shipped in tests/data (regenerate with ``python -m flpee_opt.calibration.synthetic``).

    TUS1: open U released from about -80 mm and -50 mm (the true releases differ from the nominal ones in the
    metadata, as they would on a rig), 30 s at 100 Hz, lidar on the left float: noise 0.3 mm, offset +1.5 mm,
    float sink 1e-3 s^2, sample-time jitter 1 ms.  Truth: dry 0.02 N, viscous 0.1 N s/m.
    TUS12a: tank over one branch discharged through a 10 mm orifice, 15 s at 100 Hz, gauge pressure (noise 20 Pa,
    offset +0.15 kPa) and lidar (noise 0.5 mm, offset +3 mm, float sink 2e-3 s^2).  Truth: Cd 0.65 and dry
    friction 0.5 N (run1) or 1 N (dry1), the two values of the paper's Figure 9.
    The shipped files were made before the truth was integrated at ``TRUTH_RTOL`` (at rtol 1e-8); they are kept
    as a fixed dataset (regenerating keeps the noise draws and changes the truth by micrometres).
    """
    tus1 = str(models_dir / "rigs" / "tus1_open_u.yaml")
    tus12 = str(models_dir / "rigs" / "tus12a_tank_u.yaml")
    lidar1 = SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.3, offset=1.5, float_sink=1e-3,
                              sensor="lidar on a float (left branch)")
    friction1 = {"columns.main.friction.dry_force": "0.02 N", "columns.main.friction.viscous_coefficient": "0.1 N*s/m"}
    p_tank = SyntheticChannel("p_tank", {"chamber": "tank", "quantity": "pressure", "reference": "gauge"}, "pressure",
                              "kPa", 0.02, offset=0.15, sensor="piezoresistive gauge, 0-20 kPa")
    lidar12 = SyntheticChannel("lidar", {"branch": "tank_side"}, "length", "mm", 0.5, offset=3.0, float_sink=2e-3,
                               sensor="lidar on a float (tank-side branch)")
    truth12 = {"valves.discharge.discharge_coefficient": 0.65}
    return [
        SyntheticSpec(tus1, [lidar1], truth={**friction1, "columns.main.initial.displacement": "-78.6 mm"},
                      set={"columns.main.initial.displacement": "-80 mm"}, t_end=30, rate=100, jitter=1e-3,
                      seed=11, name="calib_tus1_run1", notes="TUS1 free oscillation, released from about -80 mm"),
        SyntheticSpec(tus1, [lidar1], truth={**friction1, "columns.main.initial.displacement": "-51.3 mm"},
                      set={"columns.main.initial.displacement": "-50 mm"}, t_end=30, rate=100, jitter=1e-3,
                      seed=12, name="calib_tus1_run2", notes="TUS1 free oscillation, released from about -50 mm"),
        SyntheticSpec(tus12, [p_tank, lidar12], truth={**truth12, "columns.main.friction.dry_force": "0.5 N"},
                      t_end=15, rate=100, jitter=1e-3, seed=21, name="calib_tus12a_run1",
                      notes="TUS12a depressurisation through the discharge orifice (dry friction 0.5 N)"),
        SyntheticSpec(tus12, [p_tank, lidar12], truth={**truth12, "columns.main.friction.dry_force": "1 N"},
                      t_end=15, rate=100, jitter=1e-3, seed=22, name="calib_tus12a_dry1",
                      notes="TUS12a depressurisation through the discharge orifice (dry friction 1 N)"),
    ]


def make_examples(out_dir: str | Path, models_dir: str | Path) -> list[Path]:
    paths = []
    for spec in example_specs(Path(models_dir)):
        t, cols, meta = generate(spec)
        paths.append(write_record(t, cols, meta, Path(out_dir) / f"{spec.name}.csv"))
    return paths


if __name__ == "__main__":  # pragma: no cover
    root = Path(__file__).resolve().parents[2]
    for path in make_examples(root / "tests" / "data", root / "models"):
        print(path)
