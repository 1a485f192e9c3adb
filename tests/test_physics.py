"""Unit tests of the physical laws (flpee_opt.physics) and of their assembly in short simulations.

Every figure is compared with an independent reference written out in the test: a closed-form result
from the textbooks (Saint-Venant-Wantzel flow, U-tube manometer oscillation, Coulomb- and viscously
damped oscillators, adiabatic blow-down of a tank, Newton cooling), a second route to the same quantity
(kinetic energy of the liquid pieces, centre-of-mass potential energy, Hagen-Poiseuille dissipation) or
a finite difference.  The tolerance of each assertion is stated and justified next to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import build_model, load_model
from flpee_opt.gas import GAS_LIBRARY
from flpee_opt.model import build_engine
from flpee_opt.physics.column import effective_mass, gravity_force, gravity_potential, pressure_force
from flpee_opt.physics.friction import column_loss_force, laminar_damping, minor_loss_damping
from flpee_opt.physics.gas_space import gas_pressure, gas_space_rates
from flpee_opt.physics.heat import wall_heat_flow
from flpee_opt.physics.orifice import critical_pressure_ratio, orifice_flow
from flpee_opt.physics.smoothing import signed_sqrt, smooth_abs, smooth_clip01, smooth_sign, smooth_step
from flpee_opt.simulate import Simulator

DATA = Path(__file__).parent / "data"
OPEN_U = DATA / "phys_open_u.yaml"
G = 9.80665  # m/s^2, standard gravity (the value the model uses; CGPM 1901)
RHO = 998.0  # kg/m^3, the water of the fixtures


def disc(d: float) -> float:
    return math.pi * d * d / 4.0


# ==================================================================================================
# orifice (Saint-Venant-Wantzel)
# ==================================================================================================
GASES = [pytest.param(name, id=name) for name in ("air", "helium")]


def sharp_mass_flow(cd_a: float, p_u: float, T_u: float, p_d: float, gamma: float, r: float) -> float:
    """Textbook isentropic nozzle flow, written independently of flpee_opt.physics.orifice."""
    ratio = p_d / p_u
    r_crit = (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))
    if ratio <= r_crit:  # choked: sonic throat
        return cd_a * p_u * math.sqrt(gamma / (r * T_u)) * (2.0 / (gamma + 1.0)) ** (
            (gamma + 1.0) / (2.0 * (gamma - 1.0)))
    return cd_a * p_u * math.sqrt(
        2.0 * gamma / ((gamma - 1.0) * r * T_u) * (ratio ** (2.0 / gamma) - ratio ** ((gamma + 1.0) / gamma)))


CD_A = 0.7 * disc(4e-3)  # m^2
P_UP, T_UP, T_DOWN = 3.0e5, 500.0, 300.0  # Pa, K, K
WIDTH = 1.0  # Pa: regularisation width, far below every pressure difference used (>= 15 kPa)


@pytest.mark.parametrize("gas", GASES)
@pytest.mark.parametrize("ratio", [0.1, 0.3, 0.6, 0.8, 0.95])
def test_orifice_matches_saint_venant_wantzel(gas, ratio):
    g = GAS_LIBRARY[gas]
    m_dot, _ = orifice_flow(CD_A, P_UP, T_UP, ratio * P_UP, T_DOWN, g.gamma, g.gas_constant, WIDTH)
    ref = sharp_mass_flow(CD_A, P_UP, T_UP, ratio * P_UP, g.gamma, g.gas_constant)
    # 1e-3 relative (brief); the regularisation changes the law by ~(width/dp)^2 ~ 1e-8 here
    assert float(m_dot) == pytest.approx(ref, rel=1e-3)


@pytest.mark.parametrize("gas", GASES)
def test_choked_flow_is_independent_of_downstream_pressure(gas):
    g = GAS_LIBRARY[gas]
    flows = [float(orifice_flow(CD_A, P_UP, T_UP, R * P_UP, T_DOWN, g.gamma, g.gas_constant, WIDTH)[0])
             for R in (0.05, 0.2, 0.3, 0.45)]
    # below R_c the throat is sonic: the flow must not depend on p_d (1e-9: round-off only)
    assert max(flows) - min(flows) <= 1e-9 * max(flows)


@pytest.mark.parametrize("gas", GASES)
def test_flow_function_is_continuous_at_the_critical_ratio(gas):
    g = GAS_LIBRARY[gas]
    rc = (2.0 / (g.gamma + 1.0)) ** (g.gamma / (g.gamma - 1.0))
    below = float(orifice_flow(CD_A, P_UP, T_UP, rc * (1 - 1e-6) * P_UP, T_DOWN, g.gamma, g.gas_constant, WIDTH)[0])
    above = float(orifice_flow(CD_A, P_UP, T_UP, rc * (1 + 1e-6) * P_UP, T_DOWN, g.gamma, g.gas_constant, WIDTH)[0])
    # the flow function has its maximum at R_c (zero slope): a 1e-6 step in R changes it by O(1e-12)
    assert above == pytest.approx(below, rel=1e-9)


@pytest.mark.parametrize("gas", GASES)
@pytest.mark.parametrize("ratio", [0.3, 0.8, 0.95])
def test_reverse_flow_is_antisymmetric_and_carries_upstream_enthalpy(gas, ratio):
    g = GAS_LIBRARY[gas]
    cp = g.gamma * g.gas_constant / (g.gamma - 1.0)  # ideal gas cp = gamma r / (gamma - 1)
    p_low = ratio * P_UP
    m_ab, h_ab = orifice_flow(CD_A, P_UP, T_UP, p_low, T_DOWN, g.gamma, g.gas_constant, WIDTH)
    m_ba, h_ba = orifice_flow(CD_A, p_low, T_DOWN, P_UP, T_UP, g.gamma, g.gas_constant, WIDTH)
    m_ab, h_ab, m_ba, h_ba = map(float, (m_ab, h_ab, m_ba, h_ba))
    assert m_ab > 0 and m_ba < 0
    # swapping the two reservoirs reverses the flow exactly (1e-12: round-off)
    assert m_ba == pytest.approx(-m_ab, rel=1e-12)
    assert h_ba == pytest.approx(-h_ab, rel=1e-12)
    # the gas leaving a reservoir carries its stagnation enthalpy cp T_upstream; the downwind part of the
    # blend weighs ~(width/dp)^2 ~ 1e-8, hence 1e-6
    assert h_ab == pytest.approx(cp * T_UP * m_ab, rel=1e-6)
    # and the upwind temperature is the one of the high-pressure side, whatever side that is
    m_rev, h_rev = orifice_flow(CD_A, p_low, 350.0, P_UP, 650.0, g.gamma, g.gas_constant, WIDTH)
    assert float(h_rev) == pytest.approx(cp * 650.0 * float(m_rev), rel=1e-6)


def test_orifice_flow_vanishes_at_equal_pressures_and_is_linear_within_the_width():
    g = GAS_LIBRARY["air"]
    w = 20.0  # Pa
    m0, h0 = orifice_flow(CD_A, 1e5, 300.0, 1e5, 400.0, g.gamma, g.gas_constant, w)
    assert float(m0) == 0.0 and float(h0) == 0.0  # exactly: the blend of two zero flows
    # within |dp| << w the law is linear: m(2 dp) = 2 m(dp) to O((dp/w)^2) = 1e-6 for dp = w/1000
    m1 = float(orifice_flow(CD_A, 1e5 + 0.02, 300.0, 1e5, 300.0, g.gamma, g.gas_constant, w)[0])
    m2 = float(orifice_flow(CD_A, 1e5 + 0.04, 300.0, 1e5, 300.0, g.gamma, g.gas_constant, w)[0])
    assert m1 > 0
    assert m2 == pytest.approx(2.0 * m1, rel=1e-5)


@pytest.mark.parametrize("gamma, expected", [(1.4, 0.5283), (5.0 / 3.0, 0.4871), (1.3, 0.5457)])
def test_critical_pressure_ratio(gamma, expected):
    # tabulated p*/p0 at M = 1 (isentropic-flow tables, e.g. NACA 1135), 4 decimals
    assert float(critical_pressure_ratio(gamma)) == pytest.approx(expected, abs=5e-5)


def test_choked_blowdown_of_a_tank_follows_the_adiabatic_closed_form():
    """A 1 L tank at 10 bar discharging through a 3 mm orifice: while choked (p > p_amb / R_c) the
    remaining gas expands isentropically and p/p0 = (1 + (gamma-1)/2 (Cd A / V) sqrt(gamma r T0)
    (2/(gamma+1))^((gamma+1)/(2(gamma-1))) t)^(-2 gamma/(gamma-1))  (e.g. Saad, Compressible Fluid Flow,
    discharge of a vessel).  Exercises orifice law, gas-space energy balance and the integrator."""
    raw = {
        "name": "blowdown",
        "chambers": [{"name": "tank", "volume": "1 L", "initial": {"pressure": "10 bar", "temperature": "300 K"}}],
        "valves": [{"name": "nozzle", "kind": "orifice", "from": "tank", "to": "ambient", "diameter": "3 mm",
                    "discharge_coefficient": 0.7}],
    }
    engine = build_engine(build_model(raw))
    result = Simulator(engine).run(t_end=1.0, output_step=0.01)
    assert result.status == "finished"
    gamma, r, T0, V = 1.4, GAS_LIBRARY["air"].gas_constant, 300.0, 1e-3
    rate = (gamma - 1) / 2 * 0.7 * disc(3e-3) / V * math.sqrt(gamma * r * T0) * (2 / (gamma + 1)) ** (
        (gamma + 1) / (2 * (gamma - 1)))
    pi = (1.0 + rate * result.t) ** (-2 * gamma / (gamma - 1))
    p, T = result.output("tank.p"), result.output("tank.T")
    assert p[-1] / 101325.0 > 1.0 / 0.5283  # still choked at the end: the closed form holds throughout
    assert pi[-1] < 0.35  # and the pressure has fallen substantially (the test is not vacuous)
    # 1e-5 relative: integration tolerance 1e-8 plus the regularisation (width 20 Pa vs dp > 1 bar)
    np.testing.assert_allclose(p / 10e5, pi, rtol=1e-5)
    np.testing.assert_allclose(T / T0, pi ** ((gamma - 1) / gamma), rtol=1e-5)  # isentropic T-p relation


# ==================================================================================================
# smoothing: tends to the sharp laws as the width goes to zero, within stated bounds
# ==================================================================================================
X_GRID = np.concatenate([-np.logspace(-6, 1, 200), [0.0], np.logspace(-6, 1, 200)])
WIDTHS = [1e-1, 1e-2, 1e-3, 1e-5]


def ev(fn, *args) -> np.ndarray:
    return np.array([float(fn(float(x), *args)) for x in X_GRID])


@pytest.mark.parametrize("w", WIDTHS)
def test_smooth_abs_bound(w):
    err = ev(smooth_abs, w) - np.abs(X_GRID)
    # sqrt(x^2 + w^2) - |x| lies in [0, w] (largest at x = 0); 1e-15 slack for round-off
    assert err.min() >= -1e-15 and err.max() <= w * (1 + 1e-12)
    assert err.max() == pytest.approx(w, rel=1e-12)  # the bound is attained at x = 0


@pytest.mark.parametrize("w", WIDTHS)
def test_smooth_sign_and_step_bounds(w):
    away = np.abs(X_GRID) > 0
    x = X_GRID[away]
    s_err = np.abs(ev(smooth_sign, w)[away] - np.sign(x))
    h_err = np.abs(ev(smooth_step, w)[away] - (x > 0))
    # 1 - |x|/sqrt(x^2+w^2) <= w^2 / (2 x^2): the error decays quadratically away from the switch
    assert np.all(s_err <= np.minimum(1.0, w * w / (2 * x * x)) + 1e-15)
    assert np.all(h_err <= np.minimum(0.5, w * w / (4 * x * x)) + 1e-15)
    assert float(smooth_sign(0.0, w)) == 0.0 and float(smooth_step(0.0, w)) == 0.5  # odd / centred


@pytest.mark.parametrize("w", WIDTHS)
def test_smooth_clip01_bound(w):
    s = np.linspace(-2.0, 3.0, 1001)
    smooth = np.array([float(smooth_clip01(float(v), w)) for v in s])
    sharp = np.clip(s, 0.0, 1.0)
    # clip(s) = (|s| - |s-1| + 1)/2 and each smoothed |.| exceeds |.| by a number in [0, w]: error <= w/2
    assert np.abs(smooth - sharp).max() <= w / 2 * (1 + 1e-12)
    assert smooth.min() > 0.0 and smooth.max() < 1.0  # strictly inside (0, 1) (docstring)


@pytest.mark.parametrize("w", WIDTHS)
def test_signed_sqrt_bound(w):
    err = np.abs(ev(signed_sqrt, w) - np.sign(X_GRID) * np.sqrt(np.abs(X_GRID)))
    # |z| <= w: both sides are below sqrt(w); |z| > w: sqrt|z| (1 - (1 + w^2/z^2)^(-1/4)) <= sqrt(w)/4
    assert err.max() <= math.sqrt(w) * (1 + 1e-12)
    far = np.abs(X_GRID) >= 100 * w  # far from the switch the relative error is <= w^2/(4 z^2) <= 2.5e-5
    assert np.all(err[far] <= 2.5e-5 * np.sqrt(np.abs(X_GRID[far])) * (1 + 1e-9))


# ==================================================================================================
# column: effective mass, gravity, friction laws, gas space, heat
# ==================================================================================================
# branch 1: 40 mm, rest 0.25 m; branch 2: 25 mm, rest 0.30 m; segments 0.383 m x 35 mm, 0.1 m x 20 mm
A1, A2 = disc(0.040), disc(0.025)
H1, H2 = 0.25, 0.30
SEGMENTS = [(0.383, disc(0.035)), (0.100, disc(0.020))]
PIECES = [(H1, A1), (H2, A2), *SEGMENTS]


def test_effective_mass_equals_kinetic_energy_of_the_liquid_pieces():
    v = 0.37  # m/s in branch 1
    # continuity: u_s = v A1 / A_s in every piece; KE = sum 1/2 rho (A_s L_s) u_s^2
    ke = sum(0.5 * RHO * a * length * (v * A1 / a) ** 2 for length, a in PIECES)
    assert float(effective_mass(RHO, PIECES, A1)) == pytest.approx(2 * ke / v**2, rel=1e-12)
    # equal diameters: m_eff is simply the liquid mass rho A L (textbook U-tube manometer)
    same = [(0.25, A1), (0.25, A1), (0.383, A1)]
    assert float(effective_mass(RHO, same, A1)) == pytest.approx(RHO * A1 * 0.883, rel=1e-12)


@pytest.mark.parametrize("x", [-0.08, -0.01, 0.0, 0.013, 0.05])
def test_gravity_force_is_minus_the_gradient_of_the_potential(x):
    dx = 1e-5
    def pe(xx: float) -> float:
        return float(gravity_potential(RHO, A1, A2, H1, H2, xx))

    fd = -(pe(x + dx) - pe(x - dx)) / (2 * dx)
    # the potential is quadratic in x, so the central difference is exact up to round-off (~1e-9 rel)
    assert float(gravity_force(RHO, A1, A2, H1, H2, x)) == pytest.approx(fd, rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("x", [-0.08, 0.013, 0.05])
def test_gravity_potential_from_the_centres_of_mass(x):
    # a liquid column of height L in a branch of area A has its centre of mass at L/2: PE = rho g A L^2/2;
    # the connecting segments stay full, so only the two branches change their potential energy
    z2 = -x * A1 / A2
    def pe(h: float, a: float) -> float:
        return RHO * G * a * h * h / 2

    ref = pe(H1 + x, A1) + pe(H2 + z2, A2) - pe(H1, A1) - pe(H2, A2)
    assert float(gravity_potential(RHO, A1, A2, H1, H2, x)) == pytest.approx(ref, rel=1e-12)


def test_pressure_force_work_equals_gas_expansion_work():
    # raising branch 1 by dx compresses the gas over branch 1 by A1 dx and expands the gas over branch 2
    # by A2 |dz2| = A1 dx: the work done by the gases on the column is p1 dV1 + p2 dV2
    p1, p2, dx = 1.3e5, 0.9e5, 1e-3
    work = p1 * (-A1 * dx) + p2 * (A2 * (dx * A1 / A2))
    assert float(pressure_force(A1, p1, p2)) * dx == pytest.approx(work, rel=1e-12)


def test_laminar_damping_equals_hagen_poiseuille_dissipation():
    mu, v = 1.0e-3, 0.2
    # Hagen-Poiseuille: dp = 32 mu L u / D^2 in a pipe of diameter D; dissipated power dp * Q
    power = 0.0
    for length, a in PIECES:
        d = math.sqrt(4 * a / math.pi)
        u = v * A1 / a
        power += 32 * mu * length * u / d**2 * (a * u)
    assert float(laminar_damping(mu, PIECES, A1)) * v**2 == pytest.approx(power, rel=1e-12)


def test_minor_loss_damping_equals_loss_coefficient_dissipation():
    v = 0.6
    ks = [(0.3, SEGMENTS[0][1]), (1.2, SEGMENTS[1][1]), (0.5, A1)]
    # a loss coefficient K at area A_s: dp = K rho u^2 / 2, power dp * A_s u
    power = sum(k * RHO * (v * A1 / a) ** 2 / 2 * a * (v * A1 / a) for k, a in ks)
    assert float(minor_loss_damping(RHO, ks, A1)) * v**3 == pytest.approx(power, rel=1e-12)


@pytest.mark.parametrize("v", [-0.4, 0.25])
def test_loss_force_always_dissipates(v):
    f = float(column_loss_force(v, 0.5, math.copysign(1.0, v), 0.2, 0.7))
    # F v = -(F_dry |v| + c v^2 + c_t |v|^3), written out
    assert f * v == pytest.approx(-(0.5 * abs(v) + 0.2 * v * v + 0.7 * abs(v) ** 3), rel=1e-12)


def test_ideal_gas_density_of_air():
    # dry air at 20 degC, 1 atm: 1.2041 kg/m^3 (CRC Handbook / Engineering Toolbox), 4 significant digits
    r = GAS_LIBRARY["air"].gas_constant
    p = float(gas_pressure(1.2041, 293.15, 1.0, r))
    assert p == pytest.approx(101325.0, rel=5e-4)


def test_gas_library_heat_capacities():
    # cp of air 1005 J/(kg K) and of helium 5193 J/(kg K) near 300 K (NIST WebBook), 0.2 %
    assert GAS_LIBRARY["air"].cp == pytest.approx(1005.0, rel=2e-3)
    assert GAS_LIBRARY["helium"].cp == pytest.approx(5193.0, rel=2e-3)


@pytest.mark.parametrize("gas", GASES)
def test_adiabatic_closed_compression_keeps_T_V_gamma_minus_1(gas):
    g = GAS_LIBRARY[gas]
    m, T, V, dV = 1.2e-3, 320.0, 1.1e-3, -0.04  # kg, K, m^3, m^3/s
    p = float(gas_pressure(m, T, V, g.gas_constant))
    dm, dT = gas_space_rates(m, T, p, dV, 0.0, 0.0, 0.0, g.gamma, g.gas_constant)
    # d(T V^(gamma-1))/dt = 0  =>  dT/dt = -(gamma - 1) T dV/dt / V  (isentropic ideal gas)
    assert float(dm) == 0.0
    assert float(dT) == pytest.approx(-(g.gamma - 1) * T * dV / V, rel=1e-12)


@pytest.mark.parametrize("gas", GASES)
def test_filling_a_rigid_tank(gas):
    g = GAS_LIBRARY[gas]
    cp = g.gamma * g.gas_constant / (g.gamma - 1)
    m, T, m_dot, T_in = 2e-3, 300.0, 1e-3, 450.0
    p = float(gas_pressure(m, T, 1e-3, g.gas_constant))
    dm, dT = gas_space_rates(m, T, p, 0.0, m_dot, cp * T_in * m_dot, 0.0, g.gamma, g.gas_constant)
    # textbook charging of a rigid tank: m dT/dt = (gamma T_in - T) m_dot
    assert float(dm) == pytest.approx(m_dot, rel=1e-12)
    assert float(dT) == pytest.approx((g.gamma * T_in - T) * m_dot / m, rel=1e-12)


def test_newton_heating_of_a_closed_rigid_chamber():
    """Closed 1 L chamber at 300 K, wall at 450 K, G = 1 W/K: T = Tw + (T0 - Tw) exp(-G t/(m cv))."""
    raw = {"name": "heating",
           "chambers": [{"name": "box", "volume": "1 L", "wall": {"conductance": "1 W/K", "temperature": "450 K"},
                         "initial": {"pressure": "1 bar", "temperature": "300 K"}}]}
    engine = build_engine(build_model(raw))
    result = Simulator(engine).run(t_end=1.0, output_step=0.01)
    air = GAS_LIBRARY["air"]
    m = 1e5 * 1e-3 / (air.gas_constant * 300.0)
    tau = m * air.cv / 1.0
    ref = 450.0 + (300.0 - 450.0) * np.exp(-result.t / tau)
    assert ref[-1] > 400.0  # more than one time constant covered
    np.testing.assert_allclose(result.output("box.T"), ref, rtol=1e-6)  # integration tolerance 1e-8
    # heat input integral equals the internal energy rise m cv (T - T0) (first law, rigid closed box)
    q = result.q[:, [s.name for s in engine.rate_signals].index("heat_input")]
    np.testing.assert_allclose(q, m * air.cv * (result.output("box.T") - 300.0), rtol=1e-6, atol=1e-9)
    assert float(wall_heat_flow(1.0, 450.0, 300.0)) == 150.0  # heat flows from hot wall into cold gas


# ==================================================================================================
# column dynamics in short simulations
# ==================================================================================================
def open_u(d2_mm: float = 40.0, **overrides):
    sets = {"columns.u.branches.b2.diameter": f"{d2_mm} mm", **overrides}
    return load_model(OPEN_U, sets)


def open_u_frequency(config) -> float:
    """sqrt(g (1/A1 + 1/A2) / sum L_i/A_i) / (2 pi): manometer frequency of a U of unequal branches."""
    column = config.columns[0]
    b1, b2 = column.branches
    a1, a2 = disc(b1.diameter), disc(b2.diameter)
    inertia = b1.rest_level / a1 + b2.rest_level / a2 + sum(s.length / disc(s.diameter) for s in column.segments)
    return math.sqrt(G * (1 / a1 + 1 / a2) / inertia) / (2 * math.pi)


def zero_crossing_times(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    k = np.where(np.sign(x[1:]) * np.sign(x[:-1]) < 0)[0]
    return t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k])  # linear interpolation (x'' = 0 there)


@pytest.mark.parametrize("d2_mm", [40.0, 25.0], ids=["equal", "unequal"])
@pytest.mark.parametrize("start", ["displacement", "velocity"])
def test_open_u_frequency(d2_mm, start):
    initial = ({"columns.u.initial.displacement": "1 mm"} if start == "displacement"
               else {"columns.u.initial.displacement": 0, "columns.u.initial.velocity": "5 mm/s"})
    config = open_u(d2_mm, **initial)
    engine = build_engine(config)
    result = Simulator(engine).run(t_end=4.0)
    f_ref = open_u_frequency(config)  # 0.750 Hz (equal), 0.834 Hz (unequal)
    assert result.status == "finished", result.message
    tops = np.array([e.time for e in result.events if e.kind == "top" and e.label == "b1"])
    assert len(tops) >= 3
    f_tops = 1.0 / np.mean(np.diff(tops))
    crossings = zero_crossing_times(result.t, result.output("b1.level"))
    assert len(crossings) >= 5
    f_zero = 1.0 / (2.0 * np.mean(np.diff(crossings)))
    # 0.2 % (brief); measured ~-8e-6, the integrator's phase error (the equal-branch U is exactly linear;
    # for unequal branches the neglected dm_eff/dx effect is second order in the 1 mm amplitude)
    assert f_tops == pytest.approx(f_ref, rel=2e-3)
    assert f_zero == pytest.approx(f_ref, rel=2e-3)


def test_open_u_dry_friction_decrement():
    """Coulomb friction F on a linear oscillator of stiffness k: each half swing loses 2F/k of amplitude,
    and the column sticks at the first turning point where k|x| <= F (Den Hartog, Mechanical Vibrations)."""
    F, x0 = 0.5, 0.1
    config = open_u(40.0, **{"columns.u.friction.dry_force": f"{F} N", "columns.u.initial.displacement": x0})
    engine = build_engine(config)
    result = Simulator(engine).run(t_end=3.0)
    k = RHO * G * A1 * 2  # N/m: rho g A1^2 (1/A1 + 1/A2) for equal branches of 40 mm
    scale = engine.x_scale[engine.state_index("u.x")]
    turns = [e.x[engine.state_index("u.x")] * scale for e in result.events if e.label == "b1"]
    # the start at rest (x0 = 0.1 m) is not a crossing, so the turning points are the next two
    expected = [-(x0 - 2 * F / k), x0 - 4 * F / k]  # -0.0593, 0.0187 m
    assert len(turns) == 2
    # 1e-3 of the per-swing decrement 2F/k = 41 mm, i.e. 41 um (event location and rtol 1e-8)
    np.testing.assert_allclose(turns, expected, atol=1e-3 * 2 * F / k)
    assert k * abs(expected[-1]) <= F  # so the column must stick there ...
    stick = [e for e in result.events if e.kind == "stick"]
    assert len(stick) == 1 and stick[0].time == pytest.approx(result.events[-1].time)
    x_end = result.x[-1, engine.state_index("u.x")] * scale
    assert x_end == pytest.approx(expected[-1], abs=1e-3 * 2 * F / k)  # ... and stay


@pytest.mark.parametrize("source", ["generator", "laminar"])
def test_open_u_viscous_decrement(source):
    """Linear damping c on the open U: successive tops of branch 1 decay by exp(-2 pi zeta/sqrt(1-zeta^2))
    with zeta = c / (2 sqrt(k m)), and the period is 2 pi / (omega_n sqrt(1 - zeta^2))."""
    if source == "generator":
        c = 1.0  # N s/m
        sets = {"columns.u.generator.damping": f"{c} N*s/m"}
    else:
        mu = 1.0e-3
        c = 8 * math.pi * mu * 0.883  # Hagen-Poiseuille, equal 40 mm pieces of total length 0.883 m
        sets = {"columns.u.friction.laminar_wall_friction": True, "liquid.viscosity": f"{mu} Pa*s"}
    config = open_u(40.0, **sets, **{"columns.u.initial.displacement": "20 mm"})
    engine = build_engine(config)
    # tight tolerances: at the default rtol 1e-8 / atol 1e-9 the integrator itself damps the oscillation
    # by ~1.7e-5 of the amplitude per cycle (measured on the frictionless U), which would be 1e-3 of the
    # small laminar decrement; at 1e-11 that numerical damping is ~1e-9 per cycle
    result = Simulator(engine, rtol=1e-11, atol=1e-12).run(t_end=5.5)  # tops at 1.34, 2.68, 4.02, 5.36 s
    k = RHO * G * A1 * 2
    m = RHO * A1 * 0.883
    zeta = c / (2 * math.sqrt(k * m))
    omega_d = math.sqrt(k / m) * math.sqrt(1 - zeta**2)
    ix = engine.state_index("u.x")
    tops = [(e.time, e.x[ix] * engine.x_scale[ix]) for e in result.events if e.kind == "top" and e.label == "b1"]
    assert len(tops) >= 3
    times, heights = np.array(tops).T
    ratio = heights[1:] / heights[:-1]
    # the ratio of successive maxima of a damped linear oscillator is exactly exp(-zeta omega_n T_d)
    assert ratio == pytest.approx(math.exp(-2 * math.pi * zeta / math.sqrt(1 - zeta**2)), rel=1e-5)
    assert np.diff(times) == pytest.approx(2 * math.pi / omega_d, rel=1e-5)  # event timing ~1e-10 s
