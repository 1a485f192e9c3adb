"""Laminar oscillatory wall friction (friction.wall_law: oscillatory): the law against its limits and the
engine file's checks.  The decrement of an open U-tube against the exact Womersley root is the
verification case TUS1c (tests/test_verify.py runs it)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import ModelError, load_model
from flpee_opt.physics.friction import oscillatory_wall_friction
from flpee_opt.verification import womersley_decrement

CASE = Path(__file__).resolve().parents[1] / "flpee_opt" / "data" / "tus" / "tus1c_oscillatory_wall.yaml"


@pytest.mark.parametrize("diameter", [0.02, 0.04, 0.2])
def test_leading_order_is_the_stokes_layer_law(diameter):
    """For Wo >> 1: c = pi D L sqrt(rho mu omega / 2) and m = c / omega, to relative order 1/Wo."""
    rho, mu, omega, length = 998.0, 1e-3, 2 * math.pi * 5.0, 0.8
    area = math.pi * diameter**2 / 4
    c, m = oscillatory_wall_friction(rho, mu, omega, [(length, area)], area)
    stokes = math.pi * diameter * length * math.sqrt(rho * mu * omega / 2)
    wo = diameter / 2 * math.sqrt(omega * rho / mu)
    assert c == pytest.approx(stokes, rel=3.0 / wo)
    assert m == pytest.approx(stokes / omega, rel=3.0 / wo)
    assert abs(c / stokes - 1) > 0.1 / wo  # the second-order term is there (it is what TUS1c needs)


def test_referral_to_the_first_branch_keeps_the_power():
    """A piece of area A_s moves at v A1/A_s: its damping counts (A1/A_s)^2 times, like the other losses."""
    rho, mu, omega = 998.0, 1e-3, 2 * math.pi
    a1, a2 = math.pi * 0.04**2 / 4, math.pi * 0.03**2 / 4
    c_ref, m_ref = oscillatory_wall_friction(rho, mu, omega, [(0.5, a2)], a1)
    c_own, m_own = oscillatory_wall_friction(rho, mu, omega, [(0.5, a2)], a2)
    assert c_ref == pytest.approx(c_own * (a1 / a2) ** 2, rel=1e-12)
    assert m_ref == pytest.approx(m_own * (a1 / a2) ** 2, rel=1e-12)


def test_exact_reference_tends_to_the_inviscid_u_tube():
    """The characteristic-equation root: f -> sqrt(2 g / L) / (2 pi) and the decrement -> 0 as nu -> 0."""
    delta, f = womersley_decrement(0.9, 0.02, 1e-11)
    # what remains is the Stokes layer's added mass, of relative order sqrt(2 nu / omega) / R ~ 1.2e-4
    assert f == pytest.approx(math.sqrt(2 * 9.80665 / 0.9) / (2 * math.pi), rel=3e-4)
    # and the decrement -> its Stokes-layer limit 2 pi zeta, zeta = c / (2 sqrt(k m)), c = pi D L rho sqrt(nu w / 2)
    rho, diameter, length, nu = 1.0, 0.04, 0.9, 1e-11
    area, omega = math.pi * diameter**2 / 4, 2 * math.pi * f
    c = math.pi * diameter * length * rho * math.sqrt(nu * omega / 2)
    zeta = c / (2 * math.sqrt(2 * rho * 9.80665 * area * rho * area * length))
    assert delta == pytest.approx(2 * math.pi * zeta, rel=1e-2)


def test_engine_file_checks_of_the_law():
    with pytest.raises(ModelError, match=r"wall_law 'oscillatory' needs friction.frequency"):
        load_model(CASE, ["columns.u.friction.frequency=null"])
    with pytest.raises(ModelError, match=r"Womersley number .* and 'left' has 1\.[0-9]+"):
        load_model(CASE, ["columns.u.branches.left.diameter=2 mm", "columns.u.friction.frequency=0.2 Hz"])
    with pytest.raises(ModelError, match=r"friction.frequency: .*'3 kg' is not a frequency"):
        load_model(CASE, ["columns.u.friction.frequency=3 kg"])
    cfg = load_model(CASE, ["columns.u.friction.frequency=1.5 Hz"])
    assert cfg.columns[0].friction.frequency == pytest.approx(1.5)


# ---- turbulent wall friction, multipliers ------------------------------------------------------------------
G = 9.80665
RHO, MU = 998.0, 1.0e-3


def _open_u(sets: dict[str, object]) -> tuple[object, object]:
    """The TUS1c open uniform U-tube (40 mm, L = 0.883 m) with only the wall law(s) of ``sets``."""
    from flpee_opt.model import build_engine

    cfg = load_model(CASE, {"columns.u.friction.laminar_wall_friction": False, **sets})
    return cfg, build_engine(cfg)


def _turning_points(engine, t_end: float) -> np.ndarray:
    """|x| at the start and at every top and bottom of the left branch (the column's turning points)."""
    from flpee_opt.simulate import Simulator

    run = Simulator(engine).run(t_end=t_end)
    ix = engine.state_index("u.x")
    x0 = float(engine.param_value("columns.u.initial.displacement", engine.p_values))
    turns = [e.x[ix] * engine.x_scale[ix] for e in run.events if e.kind in ("top", "bottom") and e.label == "left"]
    return np.abs(np.array([x0, *turns]))


def test_darcy_law_is_the_darcy_weisbach_drop_referred_by_the_power():
    """F v = sum dp_s A_s u_s with dp_s = f L_s/D_s rho u_s^2/2, u_s = v A_ref/A_s (pieces of two areas)."""
    from flpee_opt.physics.friction import darcy_wall_damping

    f, v = 0.027, 0.3
    pieces = [(0.25, math.pi * 0.04**2 / 4), (0.4, math.pi * 0.025**2 / 4)]
    a_ref = pieces[0][1]
    power = 0.0
    for length, area in pieces:
        d, u = math.sqrt(4 * area / math.pi), v * a_ref / area
        power += f * length / d * RHO * u * u / 2 * area * u
    assert darcy_wall_damping(RHO, f, pieces, a_ref) * v**2 == pytest.approx(power / v, rel=1e-12)


def test_blasius_factor_is_the_textbook_value():
    """At Re = 1e4 in a smooth pipe the Blasius factor is 0.3164e4^-0.25 = 0.03164 (Moody chart: 0.031);
    with a second piece of another diameter each piece sees its own Reynolds number."""
    from flpee_opt.physics.friction import blasius_wall_coefficient, blasius_wall_force

    d, length = 0.04, 0.9
    area = math.pi * d**2 / 4
    v = 1e4 * (MU / RHO) / d  # Re = 1e4
    force = -float(blasius_wall_force(v, blasius_wall_coefficient(RHO, MU, [(length, area)], area), 0.0))
    assert force / (0.5 * RHO * v * v * length / d * area) == pytest.approx(0.03164, rel=2e-4)
    # a 20 mm piece referred to the 40 mm branch: u = 4 v, Re = 2e4 there, f = 0.3164 (2e4)^-0.25
    a2 = math.pi * 0.02**2 / 4
    f2 = 0.3164 * 2e4**-0.25
    power = f2 * length / 0.02 * RHO * (4 * v) ** 2 / 2 * a2 * (4 * v)
    c2 = blasius_wall_coefficient(RHO, MU, [(length, a2)], area)
    assert -float(blasius_wall_force(v, c2, 0.0)) * v == pytest.approx(power, rel=1e-12)


def test_darcy_free_decay_follows_the_exact_quadratic_damping_law():
    """m x'' + c x'|x'| + k x = 0 (open uniform U: m = rho A L, k = 2 rho g A, c = rho A f L / (2 D)) has the
    exact turning-point map (1 - a X_{n+1}) e^{a X_{n+1}} = (1 + a X_n) e^{-a X_n}, a = 2 c / m (the energy
    equation d(v^2)/dx is linear on each half swing).  With turbulent_multiplier 2 the factor counts twice."""
    from scipy.optimize import brentq

    for multiplier in (1.0, 2.0):
        f = 0.03
        cfg, engine = _open_u({"columns.u.friction.turbulent_wall_law": "darcy", "columns.u.friction.darcy_factor": f,
                               "columns.u.friction.turbulent_multiplier": multiplier})
        d, length = 0.04, 0.883
        a = 2 * (multiplier * RHO * (math.pi * d**2 / 4) * f * length / (2 * d)) / (RHO * (math.pi * d**2 / 4) * length)
        turns = _turning_points(engine, 6.0)
        assert len(turns) >= 8
        ref = [turns[0]]
        for _ in range(len(turns) - 1):
            rhs = (1 + a * ref[-1]) * math.exp(-a * ref[-1])
            ref.append(brentq(lambda x: (1 - a * x) * math.exp(a * x) - rhs, 0.0, ref[-1]))
        assert turns == pytest.approx(np.array(ref), rel=1e-6)
        assert turns[-1] / turns[0] < 0.9  # the friction is there


def test_blasius_free_decay_against_a_separate_scipy_model():
    """m x'' = -C |x'|^0.75 x' - k x integrated by scipy (Radau) with C from the Blasius factor written out:
    the simulated turning points agree (the model's |v| regularisation, 1e-3 m/s, is far below the swing)."""
    from scipy.integrate import solve_ivp

    cfg, engine = _open_u({"columns.u.friction.turbulent_wall_law": "blasius"})
    d, length = 0.04, 0.883
    area = math.pi * d**2 / 4
    m, k = RHO * area * length, 2 * RHO * G * area
    c = 0.5 * RHO * area * 0.3164 * (MU / RHO / d) ** 0.25 * length / d
    x0 = float(engine.param_value("columns.u.initial.displacement", engine.p_values))

    def rhs(_t, y):
        return [y[1], (-c * abs(y[1]) ** 0.75 * y[1] - k * y[0]) / m]

    def turning(_t, y):
        return y[1]

    sol = solve_ivp(rhs, (0.0, 6.0), [x0, 0.0], method="Radau", rtol=1e-11, atol=1e-13, events=turning)
    later = sol.t_events[0] > 1e-9  # not the release itself (v = 0 at t = 0)
    ref = np.abs(np.concatenate([[x0], sol.y_events[0][later, 0]]))
    turns = _turning_points(engine, 6.0)
    n = min(len(ref), len(turns))
    assert n >= 8
    assert turns[:n] == pytest.approx(ref[:n], rel=1e-5)
    assert turns[n - 1] / turns[0] < 0.9


def test_wall_multiplier_of_the_steady_law_is_a_linear_damper():
    """Hagen-Poiseuille times 3: c = 3 * 8 pi mu L in the open uniform U, whose successive tops have the exact
    ratio exp(2 pi zeta / sqrt(1 - zeta^2)), zeta = c / (2 sqrt(k m))."""
    cfg, engine = _open_u({"columns.u.friction.laminar_wall_friction": True, "columns.u.friction.wall_law": "steady",
                           "columns.u.friction.wall_multiplier": 3.0})
    area, length = math.pi * 0.04**2 / 4, 0.883
    m, k = RHO * area * length, 2 * RHO * G * area
    zeta = 3 * 8 * math.pi * MU * length / (2 * math.sqrt(k * m))
    turns = _turning_points(engine, 8.0)
    tops = turns[1::2]  # start at the bottom: tops are the odd turning points
    assert np.log(tops[:-1] / tops[1:]) == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=1e-6)


def test_wall_multiplier_scales_the_oscillatory_shear_damping_and_added_mass():
    """The column's effective mass and the decay carry k * (c_w, m_w) of the law (TUS1c checks k = 1)."""
    k_wall = 1.7
    omega = 2 * math.pi * 0.75
    cfg, engine = _open_u({"columns.u.friction.laminar_wall_friction": True,
                           "columns.u.friction.wall_multiplier": k_wall})
    area, length = math.pi * 0.04**2 / 4, 0.883
    pieces = [(0.25, area), (0.25, area), (0.383, area)]
    c_w, m_w = oscillatory_wall_friction(RHO, MU, omega, pieces, area)
    m, k = RHO * area * length + k_wall * m_w, 2 * RHO * G * area
    x0 = engine.initial_state(engine.p_values)
    outputs = np.asarray(engine.outputs(x0, engine.default_modes(), engine.p_values)).ravel()
    assert outputs[engine.output_index("u.m_eff")] == pytest.approx(m, rel=1e-12)
    zeta = k_wall * c_w / (2 * math.sqrt(k * m))
    tops = _turning_points(engine, 8.0)[1::2]
    assert np.log(tops[:-1] / tops[1:]) == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=1e-6)


def test_multipliers_are_parameters_with_default_one():
    """They are in the parameter table (so a calibration frees them by path) and 1 keeps today's figures."""
    from flpee_opt.config import parameter_table

    cfg = load_model(Path(__file__).resolve().parents[1] / "models" / "u_engine.yaml")
    table = {info.path: info for info in parameter_table(cfg)}
    for name in ("wall_multiplier", "turbulent_multiplier"):
        info = table[f"columns.main.friction.{name}"]
        assert (info.value, info.dimension, info.lower) == (1.0, "dimensionless", 0.0)


def test_engine_file_checks_of_the_turbulent_law():
    with pytest.raises(ModelError, match=r"columns\.u\.friction\.turbulent_wall_law: Input should be 'none', 'darcy' or "
                                         r"'blasius' \(got 'colebrook'\)"):
        load_model(CASE, ["columns.u.friction.turbulent_wall_law=colebrook"])
    with pytest.raises(ModelError, match=r"columns\.u\.friction: .*turbulent_wall_law 'darcy' needs darcy_factor"):
        load_model(CASE, ["columns.u.friction.turbulent_wall_law=darcy"])
    with pytest.raises(ModelError, match=r"darcy_factor 0\.02 only applies to turbulent_wall_law 'darcy' \(got "
                                         r"turbulent_wall_law 'blasius'"):
        load_model(CASE, ["columns.u.friction.turbulent_wall_law=blasius", "columns.u.friction.darcy_factor=0.02"])
    with pytest.raises(ModelError, match=r"columns\.u\.friction\.wall_multiplier: .*greater than or equal to 0 "
                                         r"\(got -1\)"):
        load_model(CASE, ["columns.u.friction.wall_multiplier=-1"])
    with pytest.raises(ModelError, match=r"columns\.u\.friction\.frequency_source: Input should be 'cycle' or "
                                         r"'declared' \(got 'estimated'\)"):
        load_model(CASE, ["columns.u.friction.frequency_source=estimated"])


# ---- the frequency of the oscillatory law in the periodic solve ------------------------------------------------
U_ENGINE = Path(__file__).resolve().parents[1] / "models" / "u_engine.yaml"
U_LAW = ["columns.main.friction.wall_law=oscillatory", "columns.main.friction.frequency=3 Hz"]


@pytest.fixture(scope="module")
def tied_cycle():
    """The U-engine's cycle with the oscillatory law at the cycle's frequency (frequency_source 'cycle')."""
    from flpee_opt.model import build_engine
    from flpee_opt.periodic.pss import periodic_steady_state

    result = periodic_steady_state(build_engine(load_model(U_ENGINE, U_LAW)))
    assert result.verdict == "cycle", result.message
    return result


def test_periodic_solve_uses_the_cycle_frequency(tied_cycle):
    """frequency_source 'cycle': the law's frequency is 1/period of the solved cycle (not the declared 3 Hz),
    and the cycle is the one of the declared law at that frequency (a fixed point: the same period to 1e-9),
    by Newton (the tie as a fixed point around it) and by IPOPT (the tie in the equations) alike."""
    from flpee_opt.model import build_engine
    from flpee_opt.periodic.pss import periodic_steady_state

    sol, i = tied_cycle.collocation, tied_cycle.engine.param_index("columns.main.friction.frequency")
    assert sol.p[i] == pytest.approx(1.0 / sol.period, rel=1e-10) and abs(sol.p[i] - 3.0) > 1.0
    assert sol.p_nlp[i] == sol.p[i]
    declared = periodic_steady_state(build_engine(load_model(U_ENGINE, U_LAW + [
        "columns.main.friction.frequency_source=declared", f"columns.main.friction.frequency={1.0 / sol.period!r}"])))
    assert declared.verdict == "cycle", declared.message
    assert declared.collocation.period == pytest.approx(sol.period, rel=1e-9)
    assert declared.summary()["net_power_w"] == pytest.approx(tied_cycle.summary()["net_power_w"], rel=1e-8)
    again = tied_cycle.problem.solve(tied_cycle.p, sol.w * (1 + 1e-4), method="ipopt")
    assert again.success and again.period == pytest.approx(sol.period, rel=1e-8)


def test_sensitivities_carry_the_frequency_tie(tied_cycle):
    """d(period)/dp and d(net power)/dp of the tied cycle against central differences of warm re-solves
    (each re-solve ties the frequency again); the tie's own derivative matters (0.5 % of dT/dp here)."""
    import casadi as ca

    from flpee_opt.periodic.sensitivity import _function, cycle_sensitivities

    problem, sol, engine = tied_cycle.problem, tied_cycle.collocation, tied_cycle.engine
    sens = cycle_sensitivities(problem, sol)
    rates = [s.name for s in engine.rate_signals]

    def figures(s) -> tuple[float, float]:
        work = s.q[-1][rates.index("pneumatic_work")] + s.q[-1][rates.index("generator_work")]
        return s.period, work / s.period

    for path in ("liquid.density", "columns.main.segments.bend.length"):
        i = engine.param_index(path)
        h = 1e-4 * tied_cycle.p[i]
        (t_plus, p_plus), (t_minus, p_minus) = (figures(problem.solve(tied_cycle.p + sign * h * np.eye(len(sol.p))[i],
                                                                      sol.w)) for sign in (1, -1))
        k = sens.parameters.index(path)
        assert sens.derivatives["period_s"][k] == pytest.approx((t_plus - t_minus) / (2 * h), rel=1e-5)
        assert sens.derivatives["net_power_w"][k] == pytest.approx((p_plus - p_minus) / (2 * h), rel=1e-4)
    # without the tie's derivative (Newton's Jacobian alone) the period's derivative is off by d ln T / d ln f
    w, p = np.asarray(sol.w), np.asarray(sol.p_nlp)
    _, m_w, m_p, g_p = (np.asarray(ca.DM(a)) for a in _function(problem)(w, p))
    _, data = problem._evaluate(w, p)
    k = engine.param_index("liquid.density")
    frozen = (m_p + m_w @ problem._solve_jacobian(data, -g_p))[1, k]
    assert abs(frozen / sens.derivatives["period_s"][k] - 1) > 1e-3


@pytest.mark.parametrize("sets", [
    {"columns.u.friction.turbulent_wall_law": "blasius", "columns.u.friction.laminar_wall_friction": True},
    {"columns.u.friction.turbulent_wall_law": "darcy", "columns.u.friction.darcy_factor": 0.03,
     "columns.u.friction.turbulent_multiplier": 1.5, "columns.u.friction.wall_multiplier": 2.0},
], ids=["oscillatory+blasius", "oscillatory+darcy, multipliers"])
def test_mechanical_energy_lost_is_the_friction_work(sets):
    """E(0) - E(t) of the open column (kinetic with the wall law's added mass, gravity) equals the integrated
    friction power (a bookkeeping state): the new forces are all counted, with their multipliers."""
    from flpee_opt.simulate import Simulator

    cfg, engine = _open_u(sets)
    result = Simulator(engine).run(t_end=4.0)
    energy = np.array([float(engine.energy(x, result.p)) for x in result.x])
    q = result.q[:, [s.name for s in engine.rate_signals].index("friction_work")]
    head = result.q[:, [s.name for s in engine.rate_signals].index("ambient_head_work")]
    lost = energy[0] - energy  # gravity energy measured from the rest level: E(0) is the release's
    assert q[-1] > 0.3 * energy[0]  # the friction takes a real share in 4 s
    assert np.max(np.abs(lost - q + head)) < 1e-6 * energy[0]  # (measured 1e-8)
