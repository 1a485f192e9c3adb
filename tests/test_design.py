"""Design layer: the public API, design spaces and the cycle evaluator, against independent references.

* the README's Python example runs as written (a documentation test);
* a design's parameter vector equals the one the engine file gives with the same values as ``--set``
  strings (a second route through the YAML loader);
* designs that break a bound or an engine-file rule get the verdict ``invalid_design`` with a message
  naming the variable and the rule, and no exception; bad design spaces are errors naming the field;
* the evaluator's cycle equals ``periodic_steady_state`` (the ``flpee pss`` pipeline, a cold solve) on
  the same designs, for the first design and for warm-started ones;
* clearances from the collocation points equal those from the cycle's dead-centre events;
* a dying design (heater wall at 30 degC) gets "no self-sustained cycle", as long time-stepping finds.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import flpee_opt as fl
from flpee_opt.config import load_model
from flpee_opt.design import DesignError, load_design_spec
from flpee_opt.model import build_engine
from flpee_opt.periodic.pss import periodic_steady_state, warmup_simulator

ROOT = Path(__file__).resolve().parents[1]
U_ENGINE = ROOT / "models" / "u_engine.yaml"

SPEC = {
    "variables": {
        "diameter": {"paths": ["columns.main.branches.cold.diameter", "columns.main.branches.hot.diameter",
                               "columns.main.segments.bend.diameter"], "lower": "30 mm", "upper": "50 mm"},
        "rest_level": {"paths": ["columns.main.branches.cold.rest_level", "columns.main.branches.hot.rest_level"],
                       "lower": "200 mm", "upper": "440 mm"},
        "heater_temperature": {"paths": ["chambers.heater.wall.temperature"], "lower": "20 degC",
                               "upper": "300 degC"},
        "exhaust_open_delay": {"paths": ["valves.exhaust.open.delay"], "lower": "0 ms", "upper": "10 ms"},
    },
    "fixed": {"columns.main.friction.dry_force": "0.3 N"},
}


@pytest.fixture(scope="module")
def engine():
    return fl.load_engine(U_ENGINE)


@pytest.fixture(scope="module")
def space(engine):
    return fl.DesignSpace.from_spec(engine, SPEC)


def test_readme_python_example_runs(tmp_path, monkeypatch):
    text = (ROOT / "README.md").read_text()
    section = text.split("## Python API", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)
    monkeypatch.chdir(ROOT)
    printed: list[tuple] = []
    exec(compile(code, "README.md", "exec"), {"print": lambda *a: printed.append(a)})  # noqa: S102
    # first line: the cycle at 240 degC; then three designs, the last outside its bounds
    assert printed[0][0] == "cycle" and printed[0][2] is True and 2.0 < printed[0][1] < 4.0
    assert [p[0] for p in printed[1:]] == ["stable_cycle", "stable_cycle", "invalid_design"]
    assert "rest_level" in printed[3][3] and "outside its bounds" in printed[3][3]


def test_design_parameters_equal_the_yaml_route(engine, space):
    design = {"diameter": 0.0437, "rest_level": 0.262, "heater_temperature": 501.0, "exhaust_open_delay": 0.004}
    check = space.check(design)
    assert check.valid, check.message
    # the space's engine overrides (the geometric friction laws: diameter and rest level are variables)
    sets = ["columns.main.friction.dry_force=0.3 N"] + [f"{k}={v!r}" for k, v in space.engine_overrides.items()]
    for var in space.variables:
        sets += [f"{path}={design[var.name]!r}" for path in var.paths]
    reference = build_engine(load_model(U_ENGINE, sets)).p_values
    np.testing.assert_allclose(check.p, reference, rtol=1e-15, atol=0.0)
    # the baseline is the engine file itself (with the geometric friction laws), with the fixed values
    base = space.check(space.baseline)
    assert base.valid
    expected = space.engine.with_params({"columns.main.friction.dry_force": 0.3})
    np.testing.assert_allclose(base.p, expected, rtol=1e-15)


def test_invalid_designs_get_the_rule_and_the_variable(engine, space):
    evaluator = fl.CycleEvaluator(engine, space)
    # inside the bounds, but more water than the 450 mm cylinder holds with the initial displacement
    m = evaluator.evaluate({**space.baseline, "rest_level": 0.435})
    assert m.verdict == "invalid_design"
    assert "rest_level=0.435 m" in m.message and "above its cylinder head" in m.message, m.message
    m = evaluator.evaluate({**space.baseline, "diameter": 0.07})
    assert m.verdict == "invalid_design" and "'diameter' = 0.07 m is outside its bounds [0.03, 0.05] m" in m.message
    for bad, words in (({**space.baseline, "diameter": float("nan")}, "not finite"),
                       ({"diameter": 0.04}, "not given"),
                       ({**space.baseline, "colour": 1.0}, "unknown design variable")):
        m = evaluator.evaluate(bad)
        assert m.verdict == "invalid_design" and words in m.message, m.message
    assert evaluator.n_evaluations == 5


@pytest.mark.parametrize(("change", "words"), [
    ({"paths": ["columns.main.branches.cold.diametre"]}, "variables.diameter.paths: unknown parameter"),
    ({"lower": "60 mm"}, "variables.diameter: lower '60 mm' is above upper '50 mm'"),
    ({"lower": "30 kg"}, "variables.diameter.lower: '30 kg' is not a length"),
    ({"paths": ["columns.main.branches.cold.diameter", "valves.exhaust.open.delay"]}, "different dimensions"),
])
def test_bad_design_spaces_name_the_field(engine, change, words):
    spec = {"variables": {"diameter": {**SPEC["variables"]["diameter"], **change}}}
    with pytest.raises(DesignError, match=re.escape(words)):
        fl.DesignSpace.from_spec(engine, spec)


def test_design_schema_errors_name_the_field():
    with pytest.raises(DesignError, match=r"variables.d.upper: required field is missing"):
        load_design_spec({"variables": {"d": {"paths": ["a.b"], "lower": 1}}})
    with pytest.raises(DesignError, match=r"already set by variable 'd'"):
        load_design_spec({"variables": {"d": {"paths": ["a.b"], "lower": 1, "upper": 2},
                                        "e": {"paths": ["a.b"], "lower": 1, "upper": 2}}})


DESIGNS = [{"diameter": 0.04, "rest_level": 0.25, "heater_temperature": 523.15, "exhaust_open_delay": 0.0},
           {"diameter": 0.043, "rest_level": 0.24, "heater_temperature": 530.0, "exhaust_open_delay": 0.003},
           {"diameter": 0.037, "rest_level": 0.26, "heater_temperature": 515.0, "exhaust_open_delay": 0.006}]


def test_evaluator_agrees_with_the_cold_pipeline(engine, space):
    """With the mesh of ``flpee pss`` the evaluator's cycle is the cold pipeline's (same equations, cached
    problems reused across designs); with its default 60-interval mesh it agrees to the mesh error."""
    evaluator = fl.CycleEvaluator(engine, space, fl.EvaluatorOptions(pss=fl.PSSOptions(ipopt=False,
                                                                                       early_death=True)))
    default = fl.CycleEvaluator(engine, space)
    rows = []
    for design in DESIGNS:
        m = evaluator.evaluate(design)
        assert m.verdict == "stable_cycle", m.message
        cold = periodic_steady_state(space.engine, space.check(design).p)
        ref = cold.summary()
        assert cold.verdict == "cycle" and cold.stable
        # a cached problem keeps the mesh laid out for the first design of its schedule structure: the
        # figures differ by the difference of two mesh errors (~1e-6 here), not by solver tolerances
        assert m.period_s == pytest.approx(ref["period_s"], rel=1e-6)
        assert m.net_power_w == pytest.approx(ref["net_power_w"], rel=1e-5)
        assert m.heat_input_w == pytest.approx(ref["heat_input_w"], rel=1e-5)
        assert m.stroke_m["main"] == pytest.approx(ref["columns"]["main"]["stroke_m"], rel=1e-6)
        assert m.spectral_radius == pytest.approx(cold.spectral_radius, abs=1e-4)
        coarse = default.evaluate(design)
        assert coarse.verdict == "stable_cycle", coarse.message
        assert coarse.period_s == pytest.approx(ref["period_s"], rel=1e-4)
        assert coarse.net_power_w == pytest.approx(ref["net_power_w"], rel=5e-3)
        assert m.efficiency == pytest.approx(m.net_power_w / m.heat_input_w, rel=1e-12)
        # clearances from the collocation points against the dead-centre positions of the summary (cold
        # branch = the column's first branch, whose level is the column displacement x)
        col = evaluator.last_result.summary()["columns"]["main"]
        height = engine.param_value("columns.main.branches.cold.cylinder_height")
        assert m.clearance_head_m["cold"] == pytest.approx(height - design["rest_level"] - col["x_top_m"], abs=1e-9)
        assert m.clearance_bottom_m["cold"] == pytest.approx(design["rest_level"] + col["x_bottom_m"], abs=1e-9)
        assert m.pressure_max_pa["tank"] == pytest.approx(ref["chambers"]["tank"]["p_max_pa"], rel=1e-6)
        rows.append(m.to_row())
    frame = pd.DataFrame(rows)
    assert list(frame["verdict"]) == ["stable_cycle"] * 3
    assert {"diameter", "net_power_w", "clearance_head_m.hot", "stroke_m.main"} <= set(frame.columns)


def test_dying_design_is_no_cycle_like_time_stepping(engine, space):
    design = {**space.baseline, "heater_temperature": 303.15}
    evaluator = fl.CycleEvaluator(engine, space)
    m = evaluator.evaluate(design)
    assert m.verdict == "no_cycle", m.message
    assert m.message.startswith("no self-sustained cycle") and m.net_power_w is None
    # the reference: plain time-stepping from the engine's start runs down and stops
    p = space.check(design).p
    run = warmup_simulator(space.engine, p, fl.PSSOptions()).run(until_periodic=True, max_cycles=600)
    assert run.status == "no_cycle", run.message


def test_load_engine_overlays_and_sets_like_the_command_line(tmp_path):
    overlay = tmp_path / "calibrated.yaml"
    overlay.write_text("parameters:\n  columns.main.friction.dry_force: 0.7 N\n  chambers:\n    tank:\n      volume: 2 L\n")
    engine = fl.load_engine(U_ENGINE, set=["valves.exhaust.open.delay=3 ms"], params=overlay)
    reference = build_engine(load_model(U_ENGINE, ["valves.exhaust.open.delay=3 ms"], [overlay]))
    np.testing.assert_array_equal(engine.p_values, reference.p_values)
    assert engine.param_value("columns.main.friction.dry_force") == 0.7
    assert engine.param_value("chambers.tank.volume") == pytest.approx(2e-3, rel=1e-12)
    assert engine.source == U_ENGINE.resolve() and len(engine.overrides) == 3
