"""Gradient design optimisation (flpee_opt.design.figures, flpee_opt.design.optimizer, ``flpee optimize``).

References: the exact derivatives against central finite differences of solved cycles on the same mesh;
the metrics against the cycle evaluator's; one-variable optima against a brute-force scan with the evaluator
(a second method) and an active clearance constraint against the root of clearance(design) = margin found
by bisection with the evaluator; bad study files against the messages they must give.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from scipy.optimize import brentq

import flpee_opt as fl
from flpee_opt.design.figures import DesignFigures
from flpee_opt.design.optimizer import Constraint, DesignOptimizer, load_optimization
from flpee_opt.design.space import DesignError, DesignSpace
from flpee_opt.design.study import StudyFileError, metric_value

ROOT = Path(__file__).resolve().parents[1]
STUDY = ROOT / "studies" / "optimize_u_power.yaml"
METRICS = ["net_power_w", "efficiency", "heat_input_w", "period_s", "min_clearance_m", "stroke_m.main",
           "pressure_max_pa.tank", "pressure_min_pa.expansion", "swept_volume_m3", "water_volume_m3",
           "delivered_mass_flow_kg_s"]


@pytest.fixture(scope="module")
def engine():
    return fl.load_engine(ROOT / "models" / "u_engine.yaml")


@pytest.fixture(scope="module")
def space(engine):
    return DesignSpace.from_spec(engine, yaml.safe_load(STUDY.read_text())["design"])


@pytest.fixture(scope="module")
def baseline(engine, space):
    evaluator = fl.CycleEvaluator(engine, space)
    metrics = evaluator.evaluate(space.baseline)
    assert metrics.verdict == "stable_cycle"
    return evaluator, metrics, evaluator.last_result


def test_figures_equal_the_evaluator_metrics(space, baseline):
    _, metrics, result = baseline
    figures = DesignFigures(space).evaluate(result, space.baseline, METRICS)
    for name in METRICS:
        ref = metric_value(metrics, name, space, result.p)
        assert figures[name].value == pytest.approx(ref, rel=1e-9, abs=1e-15), name


def test_exact_gradients_match_central_differences(space, baseline):
    """d(metric)/d(design) by the implicit-function theorem against central differences of the cycle solved by
    Newton on the same schedule and mesh (step 1e-4 of each variable's range): agreement to 1e-4 relative
    (the difference quotient's truncation error) on 6 variables x 6 metrics."""
    from flpee_opt.periodic.pss import PSSOptions, resolve

    _, _, result = baseline
    figures = DesignFigures(space)
    names = ["net_power_w", "efficiency", "period_s", "min_clearance_m", "stroke_m.main", "pressure_max_pa.tank"]
    at = figures.evaluate(result, space.baseline, names)
    u0 = space.to_unit(space.baseline)
    h = 1e-4
    checked = 0
    for j, v in enumerate(space.variables):
        values = []
        for sign in (1, -1):
            u = u0.copy()
            u[j] += sign * h
            design = space.from_unit(u)
            other = resolve(result, space.check(design).p, PSSOptions(n_intervals=60))
            assert other is not None and other.converged
            values.append(figures.evaluate(other, design, names))
        for name in names:
            fd = (values[0][name].value - values[1][name].value) / (2 * h)
            exact = at[name].value_gradient[j]
            assert exact == pytest.approx(fd, rel=1e-4, abs=1e-6 * abs(at[name].value)), (v.name, name)
            checked += 1
    assert checked == 36


def _one_variable(engine, name: str, lower: str, upper: str, paths: list[str]) -> DesignSpace:
    return DesignSpace.from_spec(engine, {"variables": {name: {"paths": paths, "lower": lower, "upper": upper}}})


REST = ["columns.main.branches.cold.rest_level", "columns.main.branches.hot.rest_level"]


def test_one_variable_optimum_matches_a_scalar_search(engine):
    """Net power over the water level alone has an interior maximum (~3.39 W near 195 mm: a lower level
    lightens the column, a too low one shortens the compression stroke).  The gradient optimum agrees with
    a bounded scalar search (Brent, ``scipy.optimize.minimize_scalar``) on the cycle evaluator, a second
    method: power within 1e-3 relative (the evaluator's mesh noise is ~6e-4), level within 3 mm (a flat
    maximum), the confirmation on the 120-interval mesh within 2e-3.  (The optimum lies near a change of the
    event order, where the discretised objective has a step of the order of the mesh error: the KKT residual
    is reported, not asserted.)"""
    from scipy.optimize import minimize_scalar

    space = _one_variable(engine, "rest_level", "150 mm", "300 mm", REST)
    result = DesignOptimizer(engine, space, "net_power_w").run(1)
    assert result.success, result.message
    evaluator = fl.CycleEvaluator(engine, space)
    ref = minimize_scalar(lambda x: -evaluator.evaluate({"rest_level": x}).net_power_w, bounds=(0.15, 0.30),
                          method="bounded", options={"xatol": 5e-4})
    assert result.objective_value >= -ref.fun * (1 - 1e-3)
    assert result.design["rest_level"] == pytest.approx(ref.x, abs=3e-3)
    assert 0.16 < result.design["rest_level"] < 0.28  # interior: no bound active
    assert result.confirmed.net_power_w == pytest.approx(result.objective_value, rel=2e-3)


def test_active_clearance_constraint_sits_on_its_root(engine):
    """Efficiency over the water level with the hot head clearance >= 110 mm: efficiency grows with the level
    (3.6 % at 150 mm, 5.4 % at 300 mm), so the optimum is where the clearance reaches 110 mm.  That level,
    found by bisection (``brentq``) on the evaluator's clearance, is the reference; the constraint holds with
    equality and its multiplier (the efficiency lost per metre of extra margin) is positive."""
    space = _one_variable(engine, "rest_level", "150 mm", "300 mm", REST)
    margin = 0.11
    result = DesignOptimizer(engine, space, "efficiency",
                             constraints=[Constraint("clearance_head_m.hot", margin)]).run(1)
    assert result.success, result.message
    evaluator = fl.CycleEvaluator(engine, space)
    root = brentq(lambda x: evaluator.evaluate({"rest_level": x}).clearance_head_m["hot"] - margin, 0.25, 0.30,
                  xtol=1e-6)
    assert result.design["rest_level"] == pytest.approx(root, abs=1e-4)
    (con,) = result.constraint_values
    assert con["value"] == pytest.approx(margin, abs=1e-6)
    assert con["multiplier"] > 0


def _write(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(STUDY.read_text())
    data["engine"] = str(ROOT / "models" / "u_engine.yaml")
    edit(data)
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("edit, expected", [
    (lambda d: d["design"]["variables"]["diameter"].update(paths=["columns.main.branches.cold.diamter"]),
     "columns.main.branches.cold.diamter"),
    (lambda d: d["design"]["variables"]["diameter"].update(lower="60 mm", upper="30 mm"), "is above upper"),
    (lambda d: d["design"]["variables"]["rest_level"].update(lower="2 bar"), "rest_level.lower"),
    (lambda d: d.update(objective={"metric": "spectral_radius", "direction": "maximize"}), "max_spectral_radius"),
    (lambda d: d.update(objective={"metric": "net_power", "direction": "maximize"}), "unknown metric 'net_power'"),
    (lambda d: d.update(objective={"metric": "net_power_w", "direction": "up"}), "objective.direction"),
    (lambda d: d["constraints"].append({"metric": "pressure_max_pa.tank", "max": "3 mm"}), "constraints.[2]"),
    (lambda d: d["constraints"].append({"metric": "stroke_m.nowhere", "min": "1 mm"}), "stroke_m.<name>"),
])
def test_bad_study_files_name_the_field(tmp_path, edit, expected):
    from flpee_opt.design.optimizer import build_optimizer

    path = _write(tmp_path, edit)
    with pytest.raises((StudyFileError, DesignError)) as info:
        build_optimizer(load_optimization(path))
    assert expected in str(info.value)


def test_infeasible_start_is_reported_not_raised(engine):
    """A start on which the engine dies (heater wall at 40 degC) is skipped with its verdict; with no other
    start the result says so, keeps no design and is not a success."""
    space = DesignSpace.from_spec(engine, {"variables": {"admission_close_level": {
        "paths": ["valves.admission.close.level"], "lower": "0 mm", "upper": "40 mm"}},
        "fixed": {"chambers.heater.wall.temperature": "40 degC"}})
    result = DesignOptimizer(engine, space, "net_power_w").run(1)
    assert not result.success
    assert result.design == {}
    assert result.starts[0].start_verdict == "no_cycle"
    assert "no start reached a feasible design" in result.message


def test_cli_optimum_overlay_reproduces_through_flpee_pss(tmp_path):
    """``flpee optimize`` on a two-variable study, two starts in two worker processes, writes optimum.yaml;
    ``flpee pss --params`` on it gives the confirmed objective within 5e-4 (both on 120 intervals, but each
    lays its mesh out from its own warm-up's schedule: the confirmation starts from the optimum's cycle,
    flpee pss from the engine file's start; measured 5e-5); both starts are reported and the history has the
    trials of both."""
    import json

    def edit(d):
        keep = ("admission_close_level", "exhaust_close_level")
        d["design"]["variables"] = {k: v for k, v in d["design"]["variables"].items() if k in keep}
        d["starts"] = 2
    study = _write(tmp_path, edit)
    out = tmp_path / "opt"
    run = subprocess.run([sys.executable, "-m", "flpee_opt.cli", "optimize", str(study), "--out", str(out),
                          "--no-plots", "--jobs", "2"], capture_output=True, text=True, timeout=600, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    for name in ("optimum.yaml", "optimization.json", "history.csv", "comparison.csv", "model_resolved.yaml",
                 "run.json", "sensitivities.csv"):
        assert (out / name).is_file(), name
    report = json.loads((out / "optimization.json").read_text())
    assert report["confirmed"]["net_power_w"] > report["baseline"]["net_power_w"]
    assert [s["index"] for s in report["starts"]] == [0, 1]
    import pandas as pd

    assert set(pd.read_csv(out / "history.csv")["start"]) == {0, 1}
    pss = subprocess.run([sys.executable, "-m", "flpee_opt.cli", "pss", str(ROOT / "models" / "u_engine.yaml"),
                          "--params", str(out / "optimum.yaml"), "--out", str(tmp_path / "pss")],
                         capture_output=True, text=True, timeout=600, check=False)
    assert pss.returncode == 0, pss.stdout + pss.stderr
    summary = json.loads((tmp_path / "pss" / "summary.json").read_text())
    assert summary["net_power_w"] == pytest.approx(report["confirmed"]["net_power_w"], rel=5e-4)


@pytest.mark.slow
def test_u_study_optimum_confirmed_by_time_stepping():
    """The shipped U study: the optimum by time-stepping to a periodic cycle (``flpee simulate
    --until-periodic`` semantics) within 0.5 % in net power, every clearance >= its 10 mm margin less
    0.1 mm of mesh error, stable."""
    from flpee_opt.design.optimizer import build_optimizer

    defn = load_optimization(STUDY)
    optimizer = build_optimizer(defn)
    optimizer.options.verify_time_stepping = True
    result = optimizer.run(defn.spec.starts, seed=defn.spec.seed)
    assert result.success, result.message
    ts = result.time_stepping
    assert ts["converged"]
    assert abs(ts["net_power_difference"]) < 5e-3
    assert ts["min_clearance_m"] >= 0.01 - 1e-4
    assert result.confirmed.spectral_radius < 1
