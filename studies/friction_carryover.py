"""The friction carry-over study of issue 17 (docs/friction.md): a wall-friction multiplier fitted on a
40 mm rig record predicts the free decay of a 30 mm rig of another length.

* ``write_record()`` writes ``studies/data/friction_carryover_u40.csv`` (+ ``.yaml``): the free decay of the
  open 40 mm U-tube of ``studies/data/friction_carryover_u.yaml`` (L = 0.883 m) computed from the exact
  laminar solution -- the dominant root lambda = sigma + i omega of the U-tube's characteristic equation with
  the exact pipe impedance (Womersley; ``flpee_opt.verification.womersley_decrement``, scipy Bessel
  functions), x(t) = X0 exp(sigma t) cos(omega t) -- plus Gaussian sensor noise (0.1 mm, seeded);
* ``studies/calibrate_friction_carryover.yaml`` fits ``columns.u.friction.wall_multiplier`` (and the release
  state) to that record with the calibration API;
* ``predict(multiplier)`` runs the model with that multiplier at the second geometry (D = 30 mm, 2 x 200 mm
  branches + 300 mm bend: L = 0.70 m, the law's frequency its own natural frequency) and compares its
  logarithmic decrement with the exact root's there.

    python studies/friction_carryover.py            # fit + prediction, prints the figures
    python studies/friction_carryover.py --record   # rewrite the record first (same seed: same file)
    python studies/friction_carryover.py --contrast # + the steady law and an absolute coefficient carried over
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent
ENGINE = HERE / "data" / "friction_carryover_u.yaml"
RECORD = HERE / "data" / "friction_carryover_u40.csv"
STUDY = HERE / "calibrate_friction_carryover.yaml"
G = 9.80665  # m/s^2, as flpee_opt (standard gravity)

# the fitted geometry (as the engine file) and the predicted one
FIT_GEOMETRY = {"diameter": 0.040, "rest_level": 0.250, "bend": 0.383}
PREDICT_GEOMETRY = {"diameter": 0.030, "rest_level": 0.200, "bend": 0.300}
RELEASE = -0.060  # m, left branch held low, then released
NOISE = 1e-4  # m, sensor noise (standard deviation)
RATE, DURATION, SEED = 100.0, 20.0, 17


def liquid_length(geometry: dict[str, float]) -> float:
    return 2 * geometry["rest_level"] + geometry["bend"]


def natural_frequency(geometry: dict[str, float]) -> float:
    """sqrt(2 g / L) / (2 pi) (Hz): the inviscid open U-tube's, the oscillatory law's declared frequency."""
    return math.sqrt(2 * G / liquid_length(geometry)) / (2 * math.pi)


def geometry_overrides(geometry: dict[str, float], multiplier: float | None = None) -> dict[str, object]:
    """--set overrides of the engine file for a geometry (and a wall multiplier)."""
    d = geometry["diameter"]
    sets: dict[str, object] = {"columns.u.segments.bend.diameter": d, "columns.u.segments.bend.length": geometry["bend"],
                               "columns.u.friction.frequency": natural_frequency(geometry)}
    for branch in ("left", "right"):
        sets[f"columns.u.branches.{branch}.diameter"] = d
        sets[f"columns.u.branches.{branch}.rest_level"] = geometry["rest_level"]
    if multiplier is not None:
        sets["columns.u.friction.wall_multiplier"] = multiplier
    return sets


def exact_root(geometry: dict[str, float]) -> tuple[float, float]:
    """(logarithmic decrement, frequency in Hz) of the exact laminar solution (water, 998 kg/m^3, 1 mPa s)."""
    from flpee_opt.verification import womersley_decrement

    return womersley_decrement(liquid_length(geometry), geometry["diameter"] / 2, 1.0e-3 / 998.0)


def write_record(csv: Path = RECORD) -> Path:
    """The record of the exact dominant mode plus noise (CSV in mm and its metadata YAML)."""
    delta, f = exact_root(FIT_GEOMETRY)
    sigma, omega = -delta * f, 2 * math.pi * f
    t = np.arange(int(round(DURATION * RATE)) + 1) / RATE
    x = RELEASE * np.exp(sigma * t) * np.cos(omega * t)
    x_meas = x + NOISE * np.random.default_rng(SEED).standard_normal(t.size)
    lines = ["time_s,lidar"] + [f"{ti:.4f},{xi * 1e3:.6f}" for ti, xi in zip(t, x_meas)]
    csv.write_text("\n".join(lines) + "\n")
    meta = {
        "record": "friction_carryover_u40",
        "engine": "friction_carryover_u.yaml",
        "date": "2026-12-17",
        "acquisition_rate": f"{RATE:g} Hz",
        "time_column": "time_s",
        "notes": ("free decay of the open 40 mm U-tube (L = 0.883 m) from the EXACT laminar solution: dominant root "
                  "of lambda^2 L + 2 g (1 - 2 I1(qR)/(qR I0(qR))) = 0, q = sqrt(lambda/nu), x = X0 exp(sigma t) "
                  "cos(omega t), plus Gaussian noise; written by studies/friction_carryover.py"),
        "channels": {"lidar": {"quantity": "length", "unit": "mm", "measures": {"branch": "left"},
                               "noise": NOISE * 1e3, "sensor": "level of the left branch (exact solution + noise)"}},
        "synthetic": {"source": "exact Womersley root (flpee_opt.verification.womersley_decrement)",
                      "decrement": float(delta), "frequency_hz": float(f), "sigma_per_s": float(sigma),
                      "release_m": RELEASE, "noise_m": NOISE, "seed": SEED},
    }
    csv.with_suffix(".yaml").write_text("# generated by studies/friction_carryover.py --record (do not edit)\n"
                                        + yaml.safe_dump(meta, sort_keys=False))
    return csv


def model_decrement(geometry: dict[str, float], multiplier: float, cycles: float = 6.0) -> tuple[float, float]:
    """(logarithmic decrement, frequency in Hz) of the model's free decay at ``geometry``: the mean log ratio of
    successive tops of the left branch over ``cycles`` cycles of time-stepping (as ``flpee verify`` TUS1c)."""
    from flpee_opt.config import load_model
    from flpee_opt.model import build_engine
    from flpee_opt.simulate import Simulator

    cfg = load_model(ENGINE, geometry_overrides(geometry, multiplier))
    engine = build_engine(cfg)
    run = Simulator(engine).run(t_end=cycles / natural_frequency(geometry))
    ix = engine.state_index("u.x")
    tops = [(e.time, e.x[ix] * engine.x_scale[ix]) for e in run.events if e.kind == "top" and e.label == "left"]
    t_top = np.array([t for t, _ in tops])
    x_top = np.array([x for _, x in tops])
    return float(np.mean(np.log(x_top[:-1] / x_top[1:]))), float(1.0 / np.mean(np.diff(t_top)))


def predict(multiplier: float) -> dict[str, float]:
    """The model's decrement at the second geometry with ``multiplier`` against the exact root's."""
    delta, f = model_decrement(PREDICT_GEOMETRY, multiplier)
    delta_ref, f_ref = exact_root(PREDICT_GEOMETRY)
    return {"multiplier": multiplier, "decrement": delta, "decrement_exact": delta_ref,
            "decrement_error": delta / delta_ref - 1.0, "frequency_hz": f, "frequency_exact_hz": f_ref}


def contrast() -> dict[str, dict[str, float]]:
    """What a law that does not follow the geometry carries over: the same record fitted (calibration API)
    with (a) the steady Hagen-Poiseuille law's multiplier, (b) an absolute viscous coefficient (N s/m, no
    wall law), each then predicting the 30 mm decrement."""
    import flpee_opt as fl
    from flpee_opt.calibration import ChannelFit, EstimatorOptions, FreeParameter, RecordFit, load_record

    start = [FreeParameter("columns.u.initial.displacement", -0.05, -0.15, 0.15),
             FreeParameter("columns.u.initial.velocity", 0.0, -1.0, 1.0)]
    cases = {"steady law, wall_multiplier": (["columns.u.friction.wall_law=steady"],
                                             FreeParameter("columns.u.friction.wall_multiplier", 2.0, 0.1, 100.0)),
             "absolute viscous_coefficient": (["columns.u.friction.laminar_wall_friction=false"],
                                              FreeParameter("columns.u.friction.viscous_coefficient", 0.1, 0.0, 10.0))}
    out = {}
    for label, (sets, free) in cases.items():
        result = fl.calibrate(fl.load_engine(ENGINE, set=sets), records=[RecordFit(load_record(RECORD))],
                              channels=[ChannelFit("lidar")], parameters=[free, *start],
                              options=EstimatorOptions(interval=0.1))
        value = result.parameters[free.path]["estimate"]
        overrides = {**geometry_overrides(PREDICT_GEOMETRY), **dict(s.split("=", 1) for s in sets), free.path: value}
        from flpee_opt.config import load_model
        from flpee_opt.model import build_engine
        from flpee_opt.simulate import Simulator

        engine = build_engine(load_model(ENGINE, overrides))
        run = Simulator(engine).run(t_end=6.0 / natural_frequency(PREDICT_GEOMETRY))
        ix = engine.state_index("u.x")
        x_top = np.array([e.x[ix] for e in run.events if e.kind == "top" and e.label == "left"])
        delta = float(np.mean(np.log(x_top[:-1] / x_top[1:])))
        out[label] = {"fitted": value, "decrement": delta, "decrement_error": delta / exact_root(PREDICT_GEOMETRY)[0] - 1}
    return out


def main(argv: list[str]) -> int:
    import flpee_opt as fl

    if "--record" in argv:
        print(f"wrote {write_record()}")
    result = fl.calibrate(str(STUDY))
    est = result.parameters["columns.u.friction.wall_multiplier"]
    print(f"fitted wall_multiplier = {est['estimate']:.5f} +- {est['std_error']:.5f} (40 mm, L 0.883 m)")
    out = predict(est["estimate"])
    print(f"30 mm, L 0.70 m: model decrement {out['decrement']:.5f}, exact {out['decrement_exact']:.5f} "
          f"({out['decrement_error']:+.3%}); frequency {out['frequency_hz']:.4f} Hz, exact {out['frequency_exact_hz']:.4f} Hz")
    if "--contrast" in argv:
        for label, c in contrast().items():
            print(f"contrast, {label} = {c['fitted']:.5g}: 30 mm decrement {c['decrement']:.5f} "
                  f"({c['decrement_error']:+.1%} against the exact root)")
    return 0 if abs(out["decrement_error"]) < 0.02 else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
