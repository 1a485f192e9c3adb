"""The laws that moved into flpee_opt.physics with the split of ``model.build_engine`` (issue 16): circular
cross-sections, the check-valve opening, the expansion power of the delivered gas, the whole column loss
force (Blasius term included), continuity of the column, internal and kinetic energy.  Each figure is
compared with a closed form or a second route written out here; the tolerance is stated next to it."""

from __future__ import annotations

import math

import pytest
from scipy.integrate import quad

from flpee_opt.gas import GAS_LIBRARY
from flpee_opt.physics.column import kinetic_energy, second_branch_level
from flpee_opt.physics.friction import blasius_wall_coefficient, column_loss_force
from flpee_opt.physics.gas_space import expansion_power, internal_energy
from flpee_opt.physics.geometry import circle_area, diameter_of
from flpee_opt.physics.orifice import check_valve_opening


# ---- geometry ----------------------------------------------------------------------------------------------
def test_circle_area_and_its_inverse():
    # a 40 mm pipe: 1.2566370614359173e-3 m^2 (pi * 0.02^2); round-off only (1e-15)
    assert circle_area(0.04) == pytest.approx(1.2566370614359173e-3, rel=1e-15)
    assert circle_area(0.025, 0.7) == pytest.approx(0.7 * math.pi * 0.0125**2, rel=1e-15)  # Cd A of a valve
    for d in (1e-3, 0.04, 0.5):
        assert diameter_of(circle_area(d)) == pytest.approx(d, rel=1e-15)


# ---- check valve -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("lift", [-0.4, 0.0, 0.3, 0.8, 1.0, 1.7])
def test_check_valve_opening_per_regime(lift):
    """Regime 0 shut, 1 the ramp max(s, 0), 2 fully open: exact (the Lagrange selection at integer nodes)."""
    width = 1e-3
    assert float(check_valve_opening(lift, 0.0, width)) == pytest.approx(0.0, abs=1e-15)
    assert float(check_valve_opening(lift, 1.0, width)) == pytest.approx(max(lift, 0.0), abs=1e-15)
    assert float(check_valve_opening(lift, 2.0, width)) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("lift, sharp", [(-0.5, 0.0), (0.3, 0.3), (0.5, 0.5), (1.5, 1.0)])
def test_check_valve_smoothed_law_tends_to_the_clip(lift, sharp):
    """Regime -1: min(max(s, 0), 1) regularised; away from the kinks (|s|, |s - 1| >= 0.3) it differs from the
    sharp law by w^2 / (4 d) at distance d from a kink, i.e. < 1e-6 at w = 1e-3."""
    assert float(check_valve_opening(lift, -1.0, 1e-3)) == pytest.approx(sharp, abs=1e-6)


# ---- expansion power ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("gas", ["air", "helium"])
def test_expansion_power_is_the_isentropic_technical_work(gas):
    """P = m_dot * integral of v dp along the isentrope p v^gamma = const from p_a to p (the technical work
    of a reversible adiabatic expansion), integrated numerically here (quad, 1e-10)."""
    g = GAS_LIBRARY[gas]
    m_dot, p, temperature, p_a = 0.012, 3.2e5, 450.0, 1.0e5
    v1 = g.gas_constant * temperature / p  # m^3/kg at the upstream state
    work, _ = quad(lambda q: v1 * (p / q) ** (1.0 / g.gamma), p_a, p, epsabs=0.0, epsrel=1e-12)
    assert float(expansion_power(m_dot, p, temperature, p_a, g.gamma, g.gas_constant)) == pytest.approx(
        m_dot * work, rel=1e-10)


def test_expansion_power_of_air_against_the_outlet_temperature():
    """Air, 3 bar and 400 K to 1 bar: T_out = 400 (1/3)^(0.4/1.4) = 292.240 K, P = m cp (T - T_out) with
    cp = 1.4 * 287 / 0.4 = 1004.5 J/(kg K): 0.01 * 1004.5 * 107.760 = 1082.45 W (to 1e-5 of the rounded
    figure)."""
    assert float(expansion_power(0.01, 3e5, 400.0, 1e5, 1.4, 287.0)) == pytest.approx(1082.45, rel=1e-5)
    # gas below ambient pressure delivers nothing (the bracket is clipped)
    assert float(expansion_power(0.01, 0.8e5, 400.0, 1e5, 1.4, 287.0)) == 0.0


# ---- column loss force ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("v", [-0.9, 0.35, 1.6])
def test_column_loss_force_includes_the_blasius_term(v):
    """F = -(F_dry s + c v + c_t v|v|) - C_B |v|^0.75 v, written out (width 0: the sharp law; 1e-12)."""
    dry, c, c_t, c_b = 0.5, 0.2, 0.7, 0.3
    s = math.copysign(1.0, v)
    expected = -(dry * s + c * v + c_t * v * abs(v)) - c_b * abs(v) ** 0.75 * v
    assert float(column_loss_force(v, dry, s, c, c_t, c_b, 0.0)) == pytest.approx(expected, rel=1e-12)
    # without the Blasius coefficient the law is the one of before (dry, viscous, turbulent)
    assert float(column_loss_force(v, dry, s, c, c_t)) == pytest.approx(expected + c_b * abs(v) ** 0.75 * v,
                                                                        rel=1e-12)


def test_blasius_term_of_a_40mm_water_column():
    """A 40 mm, 0.88 m column of water at 1 m/s: Re = 4e4, f_D = 0.3164 Re^-1/4 = 0.02237, the Darcy-Weisbach
    drop f_D (L/D) rho v^2 / 2 = 246.1 Pa on A = 1.2566e-3 m^2: 0.3093 N (to 1e-3 of the rounded figure)."""
    rho, mu, d, length = 1000.0, 1e-3, 0.04, 0.88
    area = math.pi * d**2 / 4
    coefficient = blasius_wall_coefficient(rho, mu, [(length, area)], area)
    assert -float(column_loss_force(1.0, 0.0, 0.0, 0.0, 0.0, coefficient, 0.0)) == pytest.approx(0.3093, rel=1e-3)


# ---- continuity and energies -----------------------------------------------------------------------------------
def test_second_branch_level_keeps_the_liquid_volume():
    a1, a2, x = circle_area(0.04), circle_area(0.025), 0.037
    z2 = second_branch_level(x, a1, a2)
    assert a1 * x + a2 * z2 == pytest.approx(0.0, abs=1e-18)  # m^3: the volume that left branch 1 is in branch 2
    assert z2 == pytest.approx(-0.037 * (0.04 / 0.025) ** 2, rel=1e-14)


def test_internal_and_kinetic_energy():
    # air: cv = 287 / 0.4 = 717.5 J/(kg K); 1 g at 300 K holds 215.25 J
    assert internal_energy(1e-3, 300.0, 1.4, 287.0) == pytest.approx(215.25, rel=1e-14)
    assert kinetic_energy(2.5, -0.8) == pytest.approx(0.8, rel=1e-15)  # 0.5 * 2.5 kg * (0.8 m/s)^2


# ---- the assembly applies the whole loss law in the motion and in the drive force ------------------------------
@pytest.mark.parametrize("law", ["blasius", "darcy"])
def test_drive_force_is_the_net_force_without_dry_friction(law):
    """F_drive (the force a stuck column's dry friction must hold) = F_p + F_g + F_loss + F_dry s + F_gen, and
    m_eff dv/dt = F_p + F_g + F_loss + F_gen, with the turbulent wall law in F_loss (1e-12: round-off)."""
    from pathlib import Path

    import numpy as np

    from flpee_opt.config import load_model
    from flpee_opt.model import build_engine

    case = Path(__file__).resolve().parents[1] / "flpee_opt" / "data" / "tus" / "tus1c_oscillatory_wall.yaml"
    sets = {"columns.u.friction.turbulent_wall_law": law, "columns.u.friction.dry_force": 0.4}
    if law == "darcy":
        sets["columns.u.friction.darcy_factor"] = 0.03
    engine = build_engine(load_model(case, sets))
    x = np.asarray(engine.initial_state(engine.p_values)).ravel()
    x[engine.state_index("u.v")] = 0.7 / engine.x_scale[engine.state_index("u.v")]
    u = engine.default_modes()
    y = np.asarray(engine.outputs(x, u, engine.p_values)).ravel()
    out = {s.name: y[i] for i, s in enumerate(engine.output_signals)}
    dry = 0.4 * u[engine.layout.direction_of(0)]
    drive = out["u.F_pressure"] + out["u.F_gravity"] + out["u.F_loss"] + dry + out["u.F_generator"]
    assert out["u.F_drive"] == pytest.approx(drive, rel=1e-12, abs=1e-12 * abs(out["u.F_loss"]))
    accel = float(np.asarray(engine.rhs(x, u, engine.p_values)).ravel()[engine.state_index("u.v")])
    accel *= engine.x_scale[engine.state_index("u.v")]
    assert out["u.m_eff"] * accel == pytest.approx(drive - dry, rel=1e-12, abs=1e-12 * abs(out["u.F_loss"]))
    # the wall law is in F_loss: against the same column without it, the Darcy-Weisbach drop on the 0.883 m,
    # 40 mm liquid column, f (L/D) rho v^2/2 A, with f = 0.03 or Blasius' 0.3164 Re^-1/4 (Re = v D / nu); the
    # model's |v| ~ sqrt(v^2 + w^2), w = 1e-3 m/s (the default velocity_width), changes the Blasius term by
    # 0.375 (w/v)^2 ~ 8e-7 (hence 2e-6)
    base = build_engine(load_model(case, {"columns.u.friction.dry_force": 0.4}))
    y0 = np.asarray(base.outputs(x, u, base.p_values)).ravel()
    loss0 = y0[[s.name for s in base.output_signals].index("u.F_loss")]
    v, d, length, rho, nu = 0.7, 0.04, 0.883, 998.0, 1.0e-3 / 998.0
    factor = 0.03 if law == "darcy" else 0.3164 * (v * d / nu) ** -0.25
    wall = factor * length / d * rho * v**2 / 2 * math.pi * d**2 / 4
    assert loss0 - out["u.F_loss"] == pytest.approx(wall, rel=2e-6)
