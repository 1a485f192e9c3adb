"""The shipped engines run as real engines, and the periodic stop test does not fool itself.

References: the acceptance figures of the engine-model issue (self-sustained cycle, net power > 0,
tank pressure 1.4-2 bar abs, W-engine slower than the U-engine, balances closed to < 1e-6 of the
throughput) and, for the stop test, a second, much longer run of the same engine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.simulate import Simulator
from flpee_opt.summary import cycle_summary

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def periodic_runs():
    runs = {}
    for name in ("u_engine", "w_engine"):
        engine = build_engine(load_model(MODELS / f"{name}.yaml"))
        sim = Simulator(engine)
        result = sim.run(until_periodic=True)
        runs[name] = (engine, sim, result, cycle_summary(result))
    return runs


@pytest.mark.parametrize("name", ["u_engine", "w_engine"])
def test_shipped_engine_reaches_self_sustained_cycle(periodic_runs, name):
    engine, _, result, summary = periodic_runs[name]
    assert result.status == "periodic", result.message
    assert summary["net_power_w"] > 0.0
    tank = summary["chambers"]["tank"]
    assert 1.4e5 <= tank["p_min_pa"] and tank["p_max_pa"] <= 2.0e5
    for column in summary["columns"].values():
        assert column["stroke_m"] > 0.05  # a working stroke, not a decayed oscillation
    # balances close to the integration tolerance: < 1e-6 of the throughput
    assert abs(summary["balance"]["mass_residual"]) < 1e-6
    assert abs(summary["balance"]["energy_residual"]) < 1e-6
    assert abs(summary["cycle_mass_residual"]) < 1e-6
    # energy of the cycle: indicated work of the cylinders = friction + generator dissipation + nothing
    # stored (periodic): sum of p dV over all cylinder chambers equals the column losses per cycle
    indicated = sum(ch["indicated_work_j"] for ch in summary["chambers"].values() if "indicated_work_j" in ch)
    losses = (summary["friction_power_w"] + summary["generator_power_w"]) * summary["period_s"]
    assert indicated == pytest.approx(losses, rel=1e-3)


def test_w_engine_is_slower_than_u_engine(periodic_runs):
    assert periodic_runs["w_engine"][3]["frequency_hz"] < periodic_runs["u_engine"][3]["frequency_hz"]


def test_periodic_stop_test_is_honest(periodic_runs):
    """The reported cycle's full state matches a much longer run to 1e-4 (scaled state, ~relative)."""
    engine, sim, result, _ = periodic_runs["u_engine"]
    reported = result.sections[-1][1]
    n_reported = result.cycles
    longer = sim.run(t_end=2.0 * result.t_final, x0=result.x_final, u0=result.u_final, keep_cycles=2)
    assert longer.cycles > n_reported  # more than twice as many cycles in all
    reference = longer.sections[-1][1]
    scale = np.maximum(np.abs(reference), 1.0)  # states are scaled to order one
    assert np.max(np.abs(reported - reference) / scale) < 1e-4
    # and the naive test (successive difference < 1e-4) would have stopped too early: at that cycle the
    # state was still further than 1e-4 from the cycle. This is what the contraction estimate is for.
    states = [s[1] for s in result.sections]
    naive = next(k for k in range(1, len(states)) if np.max(np.abs(states[k] - states[k - 1])) < 1e-4)
    assert np.max(np.abs(states[naive] - reference) / scale) > 1e-4
    assert naive < n_reported


@pytest.mark.parametrize("output_step", [2e-3, 5e-3])
def test_coarse_output_step_gives_the_same_trajectory(output_step):
    """The output step only decides where roots are checked: with 2 and 5 ms (instead of 1 ms) the
    U-engine's state after 2 s (~11 cycles, 129 events) equals a reference run at rtol 1e-10 to 1e-4.
    (Before the check-valve opening was clipped at zero lift, CVODES failed within the first 0.1 s at
    2 ms: past the closing event a negative lift meant a negative area.)"""
    engine = build_engine(load_model(MODELS / "u_engine.yaml"))
    ref = Simulator(engine, rtol=1e-10).run(t_end=2.0, output_step=1e-3)
    run = Simulator(engine).run(t_end=2.0, output_step=output_step)
    assert run.status == "finished"
    assert len(run.events) == len(ref.events)
    assert np.max(np.abs(run.x_final - ref.x_final)) < 1e-4
