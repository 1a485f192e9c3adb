"""The simulator's fast numeric paths against their plain references.

* ``BufferedFunction`` (calls through bound buffers) returns the values of the plain CasADi call, bit for
  bit, for the engine's root functions, its outputs, a mapped Function with shared inputs and a CVODES
  integrator; a failing integration raises as the plain call does; sparse outputs are refused by name.
* ``hermite_root`` (closed-form cut at the critical points, then safeguarded Newton) finds the known
  roots of cubics given by their Hermite data, and agrees with ``numpy.roots`` on random cubics.
* ``CollocationProblem.guess_by_integration`` (one CVODES call per phase) gives the trajectory of a
  separate integration of every interval (one call each), to the integrator's tolerance.
"""

from __future__ import annotations

import pickle
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.periodic.pss import PeriodicSolver, PSSOptions
from flpee_opt.simulate import Simulator
from flpee_opt.simulation.buffered import BufferedFunction
from flpee_opt.simulation.crossing import hermite_root

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def u_engine():
    return build_engine(load_model(MODELS / "u_engine.yaml"))


def test_buffered_calls_equal_plain_calls(u_engine):
    engine = u_engine
    sim = Simulator(engine)
    x0, u0 = sim.initial()
    p = engine.p_values
    rng = np.random.default_rng(3)
    for f in (engine.roots, engine.outputs, engine.rhs):
        fast = BufferedFunction(f)
        for _ in range(3):
            x = x0 * (1.0 + 1e-2 * rng.standard_normal(x0.size))
            assert np.array_equal(fast(x, u0, p), np.asarray(f(x, u0, p)).ravel())
    # a mapped Function with the modes and parameters shared (not repeated) across its 5 points
    mapped = engine.roots.map("roots5", "serial", 5, [1, 2], [])
    xs = x0[:, None] * (1.0 + 1e-2 * rng.standard_normal((x0.size, 5)))
    fast = BufferedFunction(mapped)
    assert fast(xs, u0, p).shape == (len(engine.root_info), 5)
    assert np.array_equal(fast(xs, u0, p), np.asarray(mapped(xs, u0, p)))
    # results are copies: a later call does not overwrite them
    first = fast(xs, u0, p)
    fast(2.0 * xs, u0, p)
    assert np.array_equal(first, np.asarray(mapped(xs, u0, p)))
    # an integrator, by input name (z0 and the adjoint seeds keep their zeros), before and after pickling
    dae = {"x": engine.x, "p": ca.vertcat(engine.u, engine.p), "ode": engine.rhs(engine.x, engine.u, engine.p)}
    integrator = ca.integrator("flow", "cvodes", dae, 0.0, [0.01, 0.02], {"abstol": 1e-10, "reltol": 1e-10})
    fast = BufferedFunction(integrator)
    reference = np.asarray(integrator(x0=x0, p=np.concatenate([u0, p]))["xf"])
    assert np.array_equal(fast(x0=x0, p=np.concatenate([u0, p]))[0], reference)
    again = pickle.loads(pickle.dumps(fast))
    assert np.array_equal(again(x0=x0, p=np.concatenate([u0, p]))[0], reference)


def test_buffered_call_failures(u_engine):
    engine = u_engine
    sim = Simulator(engine)
    x0, u0 = sim.initial()
    dae = {"x": engine.x, "p": ca.vertcat(engine.u, engine.p), "ode": engine.rhs(engine.x, engine.u, engine.p)}
    integrator = ca.integrator("flow", "cvodes", dae, 0.0, 1.0, {"show_eval_warnings": False,
                                                                 "disable_internal_warnings": True})
    bad = x0.copy()
    bad[:] = -1e3  # negative masses and temperatures: the right-hand side is not finite
    with pytest.raises(RuntimeError) as plain:
        integrator(x0=bad, p=np.concatenate([u0, engine.p_values]))
    with pytest.raises(RuntimeError) as fast:
        BufferedFunction(integrator)(x0=bad, p=np.concatenate([u0, engine.p_values]))
    assert str(fast.value).splitlines()[-1] == str(plain.value).splitlines()[-1]
    x = ca.SX.sym("x", 3)
    sparse = ca.Function("diag", [x], [ca.diag(x)])
    with pytest.raises(ValueError, match=r"output 0 of 'diag' is sparse \(3 of 9 entries\)"):
        BufferedFunction(sparse)


def _hermite_data(coeffs: list[float]) -> tuple[float, float, float, float]:
    """(g0, s0, g1, s1) of the polynomial with ``coeffs`` (highest first) on [0, 1]."""
    poly = np.poly1d(coeffs)
    return poly(0.0), poly.deriv()(0.0), poly(1.0), poly.deriv()(1.0)


def test_hermite_root_known_cubics():
    # (s - 0.3)(s - 0.7)(s + 1): two crossings in (0, 1), the first is returned
    assert hermite_root(*_hermite_data(np.poly([0.3, 0.7, -1.0]))) == pytest.approx(0.3, abs=1e-14)
    # (s - 0.05)(s - 2)(s + 3): one crossing near the left end
    assert hermite_root(*_hermite_data(np.poly([0.05, 2.0, -3.0]))) == pytest.approx(0.05, abs=1e-14)
    # a straight line and a parabola (the cubic's leading coefficients vanish)
    assert hermite_root(*_hermite_data([2.0, -1.2])) == pytest.approx(0.6, abs=1e-14)
    assert hermite_root(*_hermite_data(np.poly([0.45, 1.5]))) == pytest.approx(0.45, abs=1e-14)
    # no sign change in (0, 1): no root (a double root that only touches zero is not a crossing)
    assert hermite_root(*_hermite_data(np.poly([1.5, 2.0, -3.0]))) == -1.0
    assert hermite_root(*_hermite_data(np.poly([0.5, 0.5, -1.0]))) == -1.0


def test_hermite_root_agrees_with_numpy_roots():
    rng = np.random.default_rng(7)
    for _ in range(2000):
        g0, g1 = rng.standard_normal(2)
        s0, s1 = 3.0 * rng.standard_normal(2)
        c = [2 * g0 + s0 - 2 * g1 + s1, -3 * g0 - 2 * s0 + 3 * g1 - s1, s0, g0]
        real = [r.real for r in np.roots(c) if abs(r.imag) < 1e-9 and 0.0 < r.real < 1.0]
        # numpy's smallest simple real root in (0, 1), where the cubic changes sign
        crossing = [r for r in real if np.polyval(c, r - 1e-7) * np.polyval(c, r + 1e-7) < 0]
        found = hermite_root(g0, s0, g1, s1)
        if crossing:
            assert found == pytest.approx(min(crossing), abs=1e-9)
        else:
            assert found == -1.0


def test_guess_by_phase_equals_integration_by_interval(u_engine):
    engine = u_engine
    result = PeriodicSolver(engine, PSSOptions(n_intervals=40, ipopt=False)).solve()
    assert result.verdict == "cycle", result.message
    problem, sol = result.problem, result.collocation
    sim = Simulator(engine, rtol=1e-10, atol=1e-12, bookkeeping=False)
    w = problem.guess_by_integration(sim, sol.x0, sol.durations, result.p)
    # the reference: every interval integrated on its own from the end of the one before
    nx, K, d = problem.nx, problem.K, problem.degree
    grid = np.array(problem.tau[1:], dtype=float)
    starts, _ = problem.mesh_times(sol.durations)
    y = sol.x0.copy()
    X_ref, XC_ref = [y], []
    for k in range(K):
        j = problem.phase_of[k]
        ys = sim.advance_on_grid(y, problem.schedule.modes[j], sol.durations[j] * problem.fractions[k],
                                 starts[k], grid)
        XC_ref += list(ys[:d])
        y = ys[-1]
        X_ref.append(y)
    X = w[: nx * (K + 1)].reshape(K + 1, nx)
    XC = w[nx * (K + 1): nx * (K + 1) + nx * K * d].reshape(K * d, nx)
    assert np.max(np.abs(X - np.array(X_ref))) < 1e-7
    assert np.max(np.abs(XC - np.array(XC_ref))) < 1e-7
    # and the guess from the cycle's own start lies on the cycle (to the collocation's discretisation error)
    assert np.max(np.abs(X[-1] - X[0])) < 1e-3
