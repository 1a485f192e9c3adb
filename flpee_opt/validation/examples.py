"""The synthetic running-engine records of the shipped validation studies and of the tests.

They are **synthetic**: made by :mod:`flpee_opt.calibration.synthetic` from a model whose parameters differ
slightly from the nominal engine file (the "truth", kept in each record's metadata under ``synthetic:``),
with sensor noise, sensor offsets and the float artefact of the lidar.  A record of an engine already
running starts its truth from a state of the truth's own periodic cycle (0.3 periods after its Poincare
section); a start-up record starts from the engine's initial state with the record's ``set:``.

Regenerate with ``python -m flpee_opt.validation.examples`` (writes ``studies/data/validate_*`` and
``tests/data/validate_*``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..calibration.synthetic import SyntheticChannel, SyntheticSpec, generate, write_record
from ..config import load_model
from ..model import build_engine
from ..periodic.pss import periodic_steady_state

W_MODIFIED = {  # Figure 7b: higher water level, lower heater temperature, smaller buffer
    "columns.left.branches.cold_left.rest_level": "380 mm", "columns.left.branches.hot_left.rest_level": "380 mm",
    "columns.right.branches.cold_right.rest_level": "380 mm",
    "columns.right.branches.hot_right.rest_level": "380 mm",
    "chambers.heater.wall.temperature": "200 degC", "chambers.tank.volume": "5 L",
    "chambers.tank.initial.pressure": "1.4 bar", "chambers.heater.initial.pressure": "1.4 bar",
    "chambers.expansion.initial.pressure": "1.4 bar",
}


@dataclass
class ExampleRecord:
    spec: SyntheticSpec
    running: bool  # True: the truth starts on its periodic cycle; False: from the initial state (start-up)
    folder: str  # 'studies/data' or 'tests/data'


def running_start(spec: SyntheticSpec, phase: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A state (scaled) and modes of the truth's periodic cycle, ``phase`` periods after its section."""
    overrides = dict(spec.set)
    overrides.update(spec.truth)
    engine = build_engine(load_model(spec.engine, overrides))
    result = periodic_steady_state(engine)
    if not result.converged:
        raise RuntimeError(f"{spec.name}: the truth has no periodic cycle: {result.message}")
    cycle = result.cycle
    k = int(np.searchsorted(cycle.t, cycle.t[0] + phase * (cycle.t[-1] - cycle.t[0])))
    return cycle.x[k].copy(), cycle.u[k].copy()


def _lidar(name: str, branch: str, noise: float, offset: float, float_sink: float) -> SyntheticChannel:
    return SyntheticChannel(name, {"branch": branch}, "length", "mm", noise, offset=offset, float_sink=float_sink,
                            sensor=f"lidar on a float ({branch} branch)" if float_sink else f"lidar ({branch})")


def _pressure(name: str, chamber: str, gauge: bool, noise_kpa: float, offset_kpa: float = 0.0) -> SyntheticChannel:
    measures = {"chamber": chamber, "quantity": "pressure", "reference": "gauge" if gauge else "absolute"}
    return SyntheticChannel(name, measures, "pressure", "kPa", noise_kpa, offset=offset_kpa,
                            sensor="piezoresistive " + ("gauge" if gauge else "absolute") + " transducer")


def example_records(root: Path) -> list[ExampleRecord]:
    """The shipped records (see docs/validation.md for what each reproduces)."""
    w = str(root / "models" / "w_engine.yaml")
    u = str(root / "models" / "u_engine.yaml")
    power = SyntheticChannel("power", {"output": "pneumatic_power"}, "power", "W", 1.0,
                             sensor="flow meter x isentropic work of the discharged air")
    w_truth = {"columns.left.friction.dry_force": "1.1 N", "columns.right.friction.dry_force": "1.1 N",
               "chambers.heater.wall.conductance": "140 W/K"}
    u_truth = {"columns.main.friction.dry_force": "0.55 N", "columns.main.friction.viscous_coefficient": "0.22 N*s/m",
               "chambers.heater.wall.conductance": "19 W/K"}
    out = [
        ExampleRecord(SyntheticSpec(
            w, [_lidar("lidar_left", "hot_left", 0.5, 3.0, 1e-4), _lidar("lidar_right", "hot_right", 0.5, -2.0, 1e-4),
                _pressure("p_expansion", "expansion", False, 0.2), _pressure("p_compression", "compression_left", True,
                                                                             0.2, 0.3),
                _pressure("p_tank", "tank", True, 0.1, 0.15), power],
            truth=w_truth, t_end=8.0, rate=500, jitter=2e-4, seed=101, name="validate_w_hot",
            notes="SYNTHETIC: W-engine hot running, heater 250 degC (paper Fig. 7a), engine already running"),
            True, "studies/data"),
        ExampleRecord(SyntheticSpec(
            w, [_lidar("lidar_left", "hot_left", 0.5, 0.0, 0.0), _pressure("p_expansion", "expansion", False, 0.2),
                _pressure("p_tank", "tank", True, 0.1, 0.0)],
            truth=dict(w_truth), set=dict(W_MODIFIED), t_end=10.0, rate=500, jitter=2e-4, seed=102,
            name="validate_w_modified",
            notes="SYNTHETIC: W-engine without float, water level +30 mm, heater 200 degC, buffer 5 L, started "
                  "with the tank at 1.4 bar (paper Fig. 7b)"), False, "studies/data"),
        ExampleRecord(SyntheticSpec(
            u, [_lidar("lidar", "hot", 0.3, 1.5, 5e-5), _pressure("p_compression", "compression", True, 0.1),
                _pressure("p_expansion", "expansion", False, 0.1), _pressure("p_tank", "tank", True, 0.05, 0.1),
                power],
            truth=u_truth, t_end=5.0, rate=500, jitter=2e-4, seed=103, name="validate_u",
            notes="SYNTHETIC: small U-engine running (paper Fig. 7c)"), True, "studies/data"),
    ]
    test_channels = [_lidar("lidar", "hot", 0.3, 0.0, 0.0), _pressure("p_compression", "compression", False, 0.1),
                     _pressure("p_tank", "tank", True, 0.05), power]
    for name, truth, seed in (("validate_test_u_nominal", {}, 201),
                              ("validate_test_u_dry2", {"columns.main.friction.dry_force": "1 N"}, 202),
                              ("validate_test_u_cold20", {"chambers.heater.wall.temperature": "230 degC"}, 203)):
        out.append(ExampleRecord(SyntheticSpec(u, list(test_channels), truth=truth, t_end=4.0, rate=500, jitter=2e-4,
                                               seed=seed, name=name,
                                               notes=f"SYNTHETIC test record, truth {truth or 'nominal'}"),
                                 True, "tests/data"))
    return out


def make(root: Path, names: list[str] | None = None, out: Path | None = None) -> list[Path]:
    """Generate the records named ``names`` (default: all) from the engine files under ``root``; write them to
    ``out/<folder>`` (default ``root``)."""
    out = root if out is None else Path(out)
    paths = []
    for ex in example_records(root):
        if names and ex.spec.name not in names:
            continue
        x0 = u0 = None
        if ex.running:
            x0, u0 = running_start(ex.spec)
        t, cols, meta = generate(ex.spec, x0=x0, u0=u0)
        if ex.running:
            meta.synthetic["start"] = "periodic cycle of the truth, 0.3 periods after its section"
        else:
            meta.synthetic["start"] = "the engine's initial state with the record's set:"
        paths.append(write_record(t, cols, meta, out / ex.folder / f"{ex.spec.name}.csv"))
    return paths


if __name__ == "__main__":  # pragma: no cover
    import sys

    here = Path(__file__).resolve().parents[2]
    for p in make(here, sys.argv[1:] or None):
        print(p, f"{p.stat().st_size / 1e3:.0f} kB")
