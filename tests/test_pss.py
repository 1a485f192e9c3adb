"""Periodic steady state by collocation, against independent references.

* the converged time-stepping cycle of the same engine (a second method): period, strokes, end-stroke
  positions and net power within 0.2 %;
* Newton shooting with exact integrator sensitivities at tight tolerance (a second method): the
  collocation error falls at the order of the Radau scheme as the event-aligned mesh is refined;
* the decay of a small perturbation simulated by time-stepping: its rate equals the largest Floquet
  multiplier of the cycle (taken from the collocation equations);
* the monodromy matrix of the exact flow (CVODES sensitivities through the schedule, a second method):
  its multipliers equal the collocation ones;
* an engine without heat input: the verdict is "no self-sustained cycle", never the resting solution.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.periodic.collocation import CollocationProblem
from flpee_opt.periodic.pss import PSSOptions, periodic_steady_state
from flpee_opt.periodic.shooting import CycleShooting
from flpee_opt.periodic.sweep import SweepSpec, pss_sweep
from flpee_opt.simulate import Simulator
from flpee_opt.summary import cycle_summary

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module", params=["u_engine", "w_engine"])
def engine_cycles(request):
    engine = build_engine(load_model(MODELS / f"{request.param}.yaml"))
    stepping = Simulator(engine).run(until_periodic=True, tolerance=1e-7)
    pss = periodic_steady_state(engine)
    return request.param, engine, stepping, pss


def test_collocation_matches_time_stepping(engine_cycles):
    name, engine, stepping, pss = engine_cycles
    assert stepping.status == "periodic", stepping.message
    assert pss.verdict == "cycle", pss.message
    ref, got = cycle_summary(stepping), pss.summary()
    rel = 2e-3  # acceptance: 0.2 %
    assert got["period_s"] == pytest.approx(ref["period_s"], rel=rel)
    assert got["net_power_w"] == pytest.approx(ref["net_power_w"], rel=rel)
    for col, values in ref["columns"].items():
        stroke = values["stroke_m"]
        assert got["columns"][col]["stroke_m"] == pytest.approx(stroke, rel=rel)
        # end-stroke positions: 0.2 % of the stroke
        assert got["columns"][col]["x_top_m"] == pytest.approx(values["x_top_m"], abs=rel * stroke)
        assert got["columns"][col]["x_bottom_m"] == pytest.approx(values["x_bottom_m"], abs=rel * stroke)
    for chamber, values in ref["chambers"].items():
        if "indicated_work_j" in values:
            assert got["chambers"][chamber]["indicated_work_j"] == pytest.approx(values["indicated_work_j"], rel=5e-3)
    # the solver reports what it did, and the cycle is a stable one
    # (the status says so when Newton restarted from the re-integrated trajectory: "Newton_Converged (restarted ...)")
    assert got["solver"]["status"].startswith("Newton_Converged") and got["solver"]["nlp_solver"] == "newton"
    assert got["solver"]["max_collocation_defect"] < 1e-8
    assert got["stability"]["stable"] is True
    # the cycle conserves mass exactly (linear invariant of the scheme) and energy to the truncation error
    assert abs(got["balance"]["mass_residual"]) < 1e-9
    assert abs(got["balance"]["energy_residual"]) < 1e-5


def test_mean_pressures_are_time_averages_of_both_methods(engine_cycles):
    """The cycle-mean chamber pressures of the summary are time averages: the collocation cycle (graded mesh)
    and the time-stepping cycle (samples dense at events) agree, as two methods of one integral."""
    name, engine, stepping, pss = engine_cycles
    ref, got = cycle_summary(stepping), pss.summary()
    for chamber, values in ref["chambers"].items():
        assert got["chambers"][chamber]["p_mean_pa"] == pytest.approx(values["p_mean_pa"], rel=2e-4), chamber
        assert values["p_min_pa"] < values["p_mean_pa"] < values["p_max_pa"]


def test_floquet_multiplier_matches_perturbation_decay(engine_cycles):
    name, engine, _, pss = engine_cycles
    if name != "u_engine":
        pytest.skip("one engine suffices for this check")
    radius = pss.spectral_radius
    x_cycle = pss.collocation.x0
    sim = Simulator(engine, rtol=1e-10, atol=1e-12)
    x_pert = x_cycle.copy()
    x_pert[engine.state_index("tank.m")] *= 1.01  # a 1 % slug of extra mass in the buffer tank
    run = sim.run(until_periodic=True, x0=x_pert, u0=pss.collocation.u[0], max_cycles=45, tolerance=1e-14,
                  keep_cycles=1)
    dist = np.array([np.max(np.abs(s[1] - x_cycle)) for s in run.sections])
    k = np.arange(len(dist))
    sel = (k >= 20) & (k <= 40)  # past the faster modes (next multiplier ~0.84: (0.84/0.95)^20 < 0.1)
    rate = math.exp(np.polyfit(k[sel], np.log(dist[sel]), 1)[0])
    assert rate == pytest.approx(radius, rel=1e-2)


def test_newton_jacobian_and_solution_match_casadi_and_ipopt(engine_cycles):
    """The assembled sparse Jacobian of the Newton solver equals CasADi's automatic derivative of the same
    constraints (at the solution and at a perturbed point), and IPOPT from the same guess reaches the same
    cycle (a second solver)."""
    import casadi as ca
    import scipy.sparse.linalg as spla

    name, engine, _, pss = engine_cycles
    problem, col = pss.problem, pss.collocation
    nlp = problem._nlp
    autodiff = ca.Function("J", [nlp["x"], nlp["p"]], [ca.jacobian(nlp["g"], nlp["x"])])
    rng = np.random.default_rng(1)
    for w in (col.w, col.w * (1.0 + 1e-3 * rng.standard_normal(col.w.size))):
        ref = autodiff(w, pss.p).sparse()
        assert abs(problem.jacobian(w, pss.p) - ref).max() <= 1e-12 * abs(ref).max()
        # Newton's residual (numpy, from the same constant matrices) is the CasADi constraint vector
        g_ref = problem.residual(w, pss.p)
        g, data = problem._evaluate(w, pss.p)
        assert np.max(np.abs(g - g_ref)) <= 1e-13 * max(np.max(np.abs(g_ref)), 1.0)
        # the condensed Newton step (collocation unknowns eliminated per interval) solves the full system
        # as the sparse LU of the whole Jacobian does
        step = problem._condensed_solve(data, -g)
        ref_step = spla.splu(ref.tocsc()).solve(-g)
        assert np.max(np.abs(step - ref_step)) <= 1e-9 * np.max(np.abs(ref_step))
    # the monodromy from the condensed solve of the full Jacobian (periodicity rows included) equals the
    # one from a sparse LU of the Jacobian without the periodicity rows (implicit differentiation with
    # x_0 fixed): two factorisations of different matrices, measured 5e-14 apart
    assert np.max(np.abs(col.monodromy - problem.monodromy(col.w, pss.p))) < 1e-10
    x_start = col.x0.copy()
    x_start[engine.state_index("tank.m")] *= 1.001  # the exact trajectory from a slightly wrong start
    guess = problem.guess_by_integration(Simulator(engine), x_start, col.durations, pss.p)
    by_ipopt = problem.solve(pss.p, guess, method="ipopt")
    by_newton = problem.solve(pss.p, guess, method="newton")
    assert by_ipopt.success and by_newton.success, (by_ipopt.status, by_newton.status)
    # both stop at max|g| ~1e-10; the W-engine's Jacobian (two columns at their dead centres together) is
    # ill-conditioned enough to turn that into ~4e-9 of the period: 1e-7 is far below the discretisation
    # error (~1e-4) and far above what two solvers of the same equations may differ by
    assert by_newton.period == pytest.approx(by_ipopt.period, rel=1e-7)
    assert np.max(np.abs(by_newton.x0 - by_ipopt.x0)) < 1e-6


def test_newton_restart_reaches_the_same_cycle(engine_cycles):
    """Newton's restart from the re-integrated trajectory (``PSSOptions.reintegrate``, the default) against
    Newton without it, from the same warm-up: the same cycle (two runs of one solver, stopped at max|g|
    ~1e-10: 1e-9 relative), in fewer iterations."""
    name, engine, _, pss = engine_cycles
    plain = periodic_steady_state(engine, options=PSSOptions(reintegrate=False))
    assert plain.verdict == "cycle", plain.message
    assert "restarted" in pss.collocation.status and "restarted" not in plain.collocation.status
    assert pss.collocation.period == pytest.approx(plain.collocation.period, rel=1e-9)
    assert pss.summary()["net_power_w"] == pytest.approx(plain.summary()["net_power_w"], rel=1e-7)
    assert np.max(np.abs(pss.collocation.x0 - plain.collocation.x0)) < 1e-7
    assert pss.collocation.iterations < plain.collocation.iterations, name


def test_collocation_multipliers_match_exact_flow(engine_cycles):
    """Floquet multipliers from the collocation equations against the monodromy matrix of the exact flow
    (CVODES forward sensitivities at rtol 1e-10, implicit differentiation of the phase-end conditions)."""
    name, engine, _, pss = engine_cycles
    col = pss.collocation
    assert col.multipliers.size == engine.x.numel()
    shooting = CycleShooting(engine, pss.schedule)
    _, exact = shooting.floquet(np.concatenate([col.x0, col.durations / shooting.T_ref]), pss.p)
    got, ref = np.sort(np.abs(col.multipliers))[::-1], np.sort(np.abs(exact))[::-1]
    # the slow modes that decide stability to 1e-4 (measured ~5e-6 on U); the section direction is ~0
    assert got[:3] == pytest.approx(ref[:3], abs=1e-4)
    assert got[-1] < 1e-6 and ref[-1] < 1e-6
    assert pss.summary()["stability"]["spectral_radius"] == pytest.approx(ref[0], abs=1e-4)


def test_cycle_map_newton_step_and_section_start(engine_cycles):
    """The warm-up's tools against the converged cycle and against plain simulation.

    * ``start_on_section``: one cycle from a section state ends at the same state and time as the first
      cycle of a plain run from that state (which needs two periods to see two sections);
    * the lean warm-up simulator (no bookkeeping integrals) integrates the same states as the full one;
    * a Newton step on the cycle map from 3 simulated cycles shrinks the distance to the cycle far more
      than a simulated cycle does (that shrinks it by the largest multiplier, ~0.95)."""
    from flpee_opt.periodic.pss import map_newton_step, warmup_simulator

    _name, engine, _, pss = engine_cycles
    col = pss.collocation
    full = Simulator(engine)
    plain = full.run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1, x0=col.x0, u0=col.u[0])
    start = full.run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1, x0=col.x0, u0=col.u[0],
                     start_on_section=True)
    assert start.sections[0][0] == 0.0 and len(start.sections) == 2
    assert start.sections[1][0] == pytest.approx(plain.sections[0][0], abs=1e-12)
    assert np.max(np.abs(start.sections[1][1] - plain.sections[0][1])) < 1e-12
    lean = Simulator(engine, bookkeeping=False).run(until_periodic=True, max_cycles=1, min_cycles=1, keep_cycles=1,
                                                    x0=col.x0, u0=col.u[0], start_on_section=True)
    assert lean.q.shape[1] == 0
    assert np.max(np.abs(lean.sections[1][1] - start.sections[1][1])) < 1e-6  # rtol 1e-8, a different error control
    options = PSSOptions()
    sim = warmup_simulator(engine, pss.p, options)
    run = sim.run(until_periodic=True, max_cycles=3, min_cycles=2, keep_cycles=1)
    before = np.max(np.abs(run.sections[-2][1] - col.x0))
    x_new, _ = map_newton_step(engine, sim, run, pss.p, options, {})
    after = np.max(np.abs(x_new - col.x0))
    assert after < 0.2 * before, (before, after)


@pytest.mark.parametrize("sharpness, min_order", [(0.02, 3.0), (1.0, 2.0)])
def test_mesh_refinement_converges_at_scheme_order(sharpness, min_order):
    # both smoothing widths divided by ``sharpness`` (defaults 20 Pa and 1 mm/s)
    """Radau IIA degree 3 on the event-aligned mesh against exact shooting (CVODES at rtol 1e-12)."""
    engine = build_engine(load_model(MODELS / "u_engine.yaml", [f"smoothing.pressure_width={20.0 / sharpness}",
                                                                 f"smoothing.velocity_width={1e-3 / sharpness}"]))
    base = periodic_steady_state(engine, options=PSSOptions(floquet=False, shooting_check=False))
    assert base.converged, base.message
    exact = CycleShooting(engine, base.schedule, rtol=1e-12, atol=1e-14).solve(
        base.collocation.x0, base.collocation.durations, engine.p_values, tol=1e-9)
    assert exact.success, exact.message
    sim = Simulator(engine)
    errors = []
    for n in (40, 80, 160):
        problem = CollocationProblem(engine, base.schedule, n_intervals=n)
        sol = problem.solve(engine.p_values, problem.guess_by_integration(sim, exact.x0, exact.durations,
                                                                          engine.p_values))
        assert sol.success, sol.status
        errors.append(np.max(np.abs(sol.x0 - exact.x0)))
    assert errors[0] > errors[1] > errors[2]
    order = math.log2(errors[1] / errors[2])
    assert order >= min_order, f"observed order {order:.2f} (errors {errors})"


def test_engine_without_heat_has_no_cycle():
    engine = build_engine(load_model(MODELS / "u_engine.yaml", ["chambers.heater.wall.temperature=20 degC",
                                                                 "chambers.heater.initial.temperature=20 degC",
                                                                 "chambers.expansion.initial.temperature=20 degC",
                                                                 "chambers.tank.initial.pressure=1.25 bar",
                                                                 "chambers.heater.initial.pressure=1.25 bar"]))
    result = periodic_steady_state(engine, options=PSSOptions(floquet=False))
    assert result.verdict == "no_cycle"
    assert "no self-sustained cycle" in result.message
    assert result.collocation is None or result.cycle is None


def test_sweep_warm_start_equals_cold_solve():
    """A continuation point equals an independent cold solve at the same parameter value."""
    engine = build_engine(load_model(MODELS / "u_engine.yaml"))
    spec = SweepSpec.parse(engine, "chambers.heater.wall.temperature=245 degC:255 degC:2")
    assert spec.values == pytest.approx([518.15, 528.15])
    rows, results = pss_sweep(engine, spec, PSSOptions(floquet=False, shooting_check=False))
    assert [r["verdict"] for r in rows] == ["cycle", "cycle"]
    assert rows[1]["warm_start"] is True
    cold = periodic_steady_state(engine, engine.with_params({spec.path: spec.values[1]}),
                                 PSSOptions(floquet=False, shooting_check=False))
    assert results[1].collocation.period == pytest.approx(cold.collocation.period, rel=1e-6)
    assert rows[1]["net_power_w"] == pytest.approx(cold.summary()["net_power_w"], rel=1e-5)


def test_unstable_cycle_is_flagged_and_perturbations_grow_at_its_multiplier():
    """An engine whose cycle is unstable: the U-engine with a fixed discharge orifice (sized so that the
    cycle sits near the shipped engine's), whose tank equilibrium is unstable (surplus air ~linear in the
    overpressure, orifice flow ~sqrt).  Started from the shipped engine's cycle, the PSS finds the cycle and
    flags it UNSTABLE; the independent check is time-stepping from that cycle with a 1e-4 tank-mass
    perturbation, whose deviation from the cycle grows per cycle at the largest Floquet multiplier."""
    shipped = build_engine(load_model(MODELS / "u_engine.yaml"))
    start = periodic_steady_state(shipped)
    engine = build_engine(load_model(Path(__file__).parent / "data" / "u_engine_fixed_orifice.yaml"))
    # same states; the modes lack the relief valve's regime (the last entry)
    result = periodic_steady_state(engine, options=PSSOptions(fallback_cycles=0), x_start=start.collocation.x0,
                                   u_start=start.collocation.u[0][:-1])
    assert result.verdict == "cycle", result.message
    assert result.stable is False and result.spectral_radius > 1.0
    assert "UNSTABLE" in result.message and "UNSTABLE" in result.summary()["stability"]["warning"]
    x_cycle = result.collocation.x0
    x_pert = x_cycle.copy()
    x_pert[engine.state_index("tank.m")] *= 1.0 + 1e-4
    run = Simulator(engine, rtol=1e-10, atol=1e-12).run(until_periodic=True, x0=x_pert, u0=result.collocation.u[0],
                                                       max_cycles=60, tolerance=1e-14, keep_cycles=1)
    # the two slowest modes (1.009 growing, 0.956 decaying) are both excited and the second decays too slowly
    # to wait for, so fit the two-term recurrence e_{k+2} = c1 e_{k+1} + c0 e_k to the signed deviations of
    # all states from cycle 20 on (the faster modes, <= 0.85, have decayed below 4 %): its roots are the two
    # multipliers as time-stepping sees them
    E = np.array([s[1] - x_cycle for s in run.sections])[20:]
    A = np.column_stack([E[1:-1].ravel(), E[:-2].ravel()])
    c1, c0 = np.linalg.lstsq(A, E[2:].ravel(), rcond=None)[0]
    seen = np.sort(np.abs(np.roots([1.0, -c1, -c0])))[::-1]
    expected = np.sort(np.abs(result.multipliers))[::-1][:2]
    assert seen[0] > 1.0
    assert seen[0] == pytest.approx(expected[0], abs=5e-4)  # measured 1.00904 vs 1.00909
    assert seen[1] == pytest.approx(expected[1], abs=5e-3)  # measured 0.9543 vs 0.9560
