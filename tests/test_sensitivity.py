"""Parametric sensitivities of the cycle (one solve of the collocation system) against central finite
differences of the cycle evaluator (a second method: full nonlinear solves at p +- h), on 12 parameters of
the U-engine: geometry, friction, heat exchange, valves, timing and the heat source."""

from __future__ import annotations

from pathlib import Path

import pytest

import flpee_opt as fl

ROOT = Path(__file__).resolve().parents[1]

PARAMETERS = [
    "chambers.heater.wall.temperature", "chambers.heater.wall.conductance", "columns.main.friction.viscous_coefficient",
    "columns.main.friction.dry_force", "columns.main.branches.hot.diameter", "columns.main.segments.bend.length",
    "columns.main.branches.cold.rest_level", "valves.discharge.cracking_pressure", "valves.admission.diameter",
    "valves.admission.close.level", "valves.exhaust.close.level", "chambers.tank.volume",
]


def test_sensitivities_match_central_differences_of_the_evaluator():
    engine = fl.load_engine(ROOT / "models" / "u_engine.yaml")
    variables = {path: {"paths": [path], "lower": -1e9, "upper": 1e9} for path in PARAMETERS}
    space = fl.DesignSpace.from_spec(engine, {"variables": variables})
    evaluator = fl.CycleEvaluator(engine, space, fl.EvaluatorOptions(warm_start=False))
    base = evaluator.evaluate(space.baseline)
    assert base.verdict == "stable_cycle", base.message
    sens = evaluator.last_result.sensitivities()
    assert sens.values["net_power_w"] == pytest.approx(base.net_power_w, rel=1e-12)
    assert sens.values["efficiency"] == pytest.approx(base.efficiency, rel=1e-12)
    checked = 0
    for path in PARAMETERS:
        value = space.baseline[path]
        h = 1e-3 * abs(value) if value != 0 else 1e-4  # the level triggers may sit at 0 m
        plus = evaluator.evaluate({**space.baseline, path: value + h})
        minus = evaluator.evaluate({**space.baseline, path: value - h})
        assert plus.verdict == minus.verdict == "stable_cycle", (path, plus.message, minus.message)
        i = space.engine.param_index(path)  # the space's engine: with the geometric friction laws
        for figure, attr in (("net_power_w", "net_power_w"), ("efficiency", "efficiency"), ("period_s", "period_s")):
            fd = (getattr(plus, attr) - getattr(minus, attr)) / (2 * h)
            derivative = sens.derivatives[figure][i]
            scale = abs(sens.values[figure]) / abs(value if value != 0 else 1.0)  # d m / d p of elasticity 1
            # 1 % of the derivative, or 1e-3 of the elasticity scale for a figure insensitive to the parameter
            assert abs(derivative - fd) <= 1e-2 * abs(fd) + 1e-3 * scale, (path, figure, derivative, fd)
        checked += 1
    assert checked >= 10
