"""Conservation laws checked on short simulations.

* a closed, frictionless, adiabatic engine conserves ``engine.energy`` (gas internal energy + liquid
  kinetic and gravity energy);
* gas mass is conserved through every valve kind: the change of the total mass in the chambers equals
  the integrated exchange with the ambient (``mass_in_ambient``);
* first law for the whole engine: E(t) - E(0) = enthalpy_in_ambient + heat_input - generator_work
  - friction_work + ambient_head_work, every term integrated by the simulator as a bookkeeping state.

The references are the conservation laws themselves, evaluated with quantities computed independently
of each other (states on one side, integrated flows on the other).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.simulate import Simulator

DATA = Path(__file__).parent / "data"
ROOT = Path(__file__).resolve().parents[1]


def energy_series(engine, result) -> np.ndarray:
    return np.array([float(engine.energy(x, result.p)) for x in result.x])


def rates(engine, result) -> dict[str, np.ndarray]:
    return {sig.name: result.q[:, k] for k, sig in enumerate(engine.rate_signals)}


def gas_mass(engine, result) -> np.ndarray:
    idx = [k for k, s in enumerate(engine.states) if s.name.endswith(".m") and s.unit == "kg"]
    return (result.x[:, idx] * engine.x_scale[idx]).sum(axis=1)


# --------------------------------------------------------------------------------------------------
# (a) energy of a closed frictionless engine
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("d2", ["30 mm", "40 mm"], ids=["unequal", "equal"])
def test_closed_frictionless_engine_conserves_energy(d2):
    config = load_model(DATA / "phys_closed_u.yaml", {"columns.u.branches.b2.diameter": d2})
    engine = build_engine(config)
    result = Simulator(engine).run(t_end=3.0)
    assert result.status == "finished", result.message
    E = energy_series(engine, result)
    r = rates(engine, result)
    # nothing is exchanged: every bookkeeping flow stays zero (exactly: their rates are identically 0)
    for name in ("mass_in_ambient", "enthalpy_in_ambient", "heat_input", "friction_work", "generator_work"):
        assert np.all(r[name] == 0.0), name
    m_eff = result.output("u.m_eff")
    kinetic = 0.5 * m_eff * result.output("u.v") ** 2
    assert kinetic.max() > 0.1  # J: a real oscillation exchanging energy between gas, liquid and gravity
    drift = np.abs(E - E[0]).max()
    # 1e-6 of the total energy (brief; measured ~1e-8) ...
    assert drift <= 1e-6 * E[0]
    # ... and, more stringent since E is dominated by the internal energy (~140 J), 1e-4 of the mechanical
    # energy that sloshes back and forth (measured ~1e-5: rtol 1e-8 over ~3000 steps)
    assert drift <= 1e-4 * kinetic.max()
    # the oscillation is that of a gas spring, not a drift: both signs of velocity occur
    assert result.output("u.v").min() < -0.1 and result.output("u.v").max() > 0.1


# --------------------------------------------------------------------------------------------------
# (b) gas mass through every valve kind
# --------------------------------------------------------------------------------------------------
def test_mass_is_conserved_through_every_valve_kind():
    engine = build_engine(load_model(DATA / "phys_valves.yaml"))
    kinds = {type(v).__name__ for v in engine.config.valves}
    assert kinds == {"CheckValve", "ControlledValve", "Orifice"}
    result = Simulator(engine).run(t_end=2.0)
    assert result.status == "finished", result.message
    # every valve carries flow and every controlled valve switches: the balance is not trivially satisfied
    for valve in engine.config.valves:
        assert np.abs(result.output(f"{valve.name}.m_dot")).max() > 1e-4, valve.name  # kg/s
    actions = {(e.kind, e.label) for e in result.events}
    for name in ("admission", "exhaust"):
        assert ("valve_open", name) in actions and ("valve_close", name) in actions
    m = gas_mass(engine, result)
    q = rates(engine, result)
    assert q["mass_abs_ambient"][-1] > 0.2 * m[0]  # the ambient exchange is a sizeable part of the gas
    residual = np.abs((m - m[0]) - q["mass_in_ambient"]).max()
    # 1e-9 of the gas mass (brief): the balance is linear in the states, which BDF conserves to round-off
    # (measured ~1e-14)
    assert residual <= 1e-9 * m[0]


# --------------------------------------------------------------------------------------------------
# (c) first law of the whole engine
# --------------------------------------------------------------------------------------------------
def balance(engine, result) -> tuple[float, float]:
    """Largest residual of E(t) - E(0) - (sum of integrated flows) and the energy throughput."""
    E = energy_series(engine, result)
    q = rates(engine, result)
    supplied = (q["enthalpy_in_ambient"] + q["heat_input"] - q["generator_work"] - q["friction_work"]
                + q["ambient_head_work"])
    residual = np.abs((E - E[0]) - supplied).max()
    throughput = (q["enthalpy_abs_ambient"][-1] + q["heat_abs"][-1] + abs(q["generator_work"][-1])
                  + abs(q["friction_work"][-1]) + np.abs(np.diff(q["ambient_head_work"])).sum())
    return residual, throughput


def test_energy_balance_of_the_u_engine():
    engine = build_engine(load_model(ROOT / "models" / "u_engine.yaml"))
    result = Simulator(engine).run(t_end=1.0)
    assert result.status == "finished", result.message
    residual, throughput = balance(engine, result)
    q = rates(engine, result)
    assert throughput > 100.0  # J in 1 s: enthalpy exchange and heater dominate
    assert q["friction_work"][-1] > 0.5  # J: the column moves (several strokes)
    # 1e-6 of the throughput (brief; measured ~5e-8)
    assert residual <= 1e-6 * throughput


def test_energy_balance_with_generator_and_ambient_head_work():
    """Half-open U: the ambient pressure on the open branch, the generator, dry, viscous and turbulent
    friction, wall heat and an orifice to the ambient all enter the balance."""
    engine = build_engine(load_model(DATA / "phys_half_open.yaml"))
    result = Simulator(engine).run(t_end=1.5)
    assert result.status == "finished", result.message
    q = rates(engine, result)
    for name in ("generator_work", "friction_work", "heat_input"):
        assert abs(q[name][-1]) > 0.01, name  # J: each term is exercised
    assert np.abs(q["ambient_head_work"]).max() > 1.0  # J
    residual, throughput = balance(engine, result)
    # 1e-6 of the throughput (measured ~3e-9)
    assert residual <= 1e-6 * throughput


def test_mechanical_energy_lost_equals_generator_and_friction_work():
    """Open U with a generator and viscous friction, no gas: the drop of kinetic + gravity energy equals
    the integrated generator power c_g v^2 plus friction power c v^2."""
    sets = {"columns.u.generator.damping": "0.8 N*s/m", "columns.u.friction.viscous_coefficient": "0.3 N*s/m",
            "columns.u.initial.displacement": "30 mm"}
    engine = build_engine(load_model(DATA / "phys_open_u.yaml", sets))
    # tight tolerances: at the defaults (rtol 1e-8, atol 1e-9) the integrator adds a numerical damping of
    # ~2e-5 of this small (11 mJ) energy over the run, which would hide the 1e-6 check below
    result = Simulator(engine, rtol=1e-11, atol=1e-12).run(t_end=3.0)
    E = energy_series(engine, result)
    q = rates(engine, result)
    lost = E[0] - E
    assert lost[-1] > 0.5 * E[0]  # most of the initial energy has been dissipated
    # the split follows the coefficients: generator / friction work = 0.8 / 0.3 (same v^2 integral)
    assert q["generator_work"][-1] / q["friction_work"][-1] == pytest.approx(0.8 / 0.3, rel=1e-9)
    # 1e-6 of the initial energy (measured ~3e-8 at rtol 1e-11)
    np.testing.assert_allclose(lost, q["generator_work"] + q["friction_work"], rtol=0, atol=1e-6 * E[0])
