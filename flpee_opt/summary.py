"""Cycle summary and balance residuals of a simulation.

The cycle is the interval between the last two Poincare sections.  Cycle integrals come from the
bookkeeping integrals that the simulator integrates with the state (``Engine.rate_signals``), so they
are exact to the integration tolerance:

* indicated work of a cylinder chamber W_i = closed integral of p dV (J; > 0 when the gas does work);
* heat input = heat from walls hotter than the ambient (W, cycle mean); heat rejected = the rest;
* generator power = cycle mean of c_g v^2;
* pneumatic output power = cycle mean of m_dot cp T_u (1 - (p_amb/p_u)^((gamma-1)/gamma)) over the
  output valves: the ideal (isentropic) expansion work of the discharged air from its upstream state
  to ambient pressure;
* net power = pneumatic output + generator power; thermal efficiency = net power / heat input.

Balance residuals over the whole run (relative to the throughput):

    mass:   (M(t1) - M(t0) - integral of m_dot_ambient) / (M(t0) + integral |m_dot_ambient|)
    energy: (E(t1) - E(t0) - [H_ambient + Q - W_gen - W_friction + W_ambient heads]) /
            (E_gas(t0) + integral |H_ambient| + integral |Q| + W_gen + W_friction)

with E the stored energy (gas internal energy + column kinetic and potential energy).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .simulate import SimulationResult


def _rate(result: SimulationResult, name: str) -> int:
    return [s.name for s in result.engine.rate_signals].index(name)


def balance_residuals(result: SimulationResult) -> dict[str, float]:
    """Mass and energy balance residuals of the whole run (see module docstring)."""
    engine = result.engine
    x0, x1 = result.x_initial, result.x_final
    q1 = result.q_final
    q0 = np.zeros_like(q1)
    dq = q1 - q0
    mass_idx = [i for i, s in enumerate(engine.states) if s.name.endswith(".m")]
    scale = engine.x_scale
    m0 = float(np.sum(x0[mass_idx] * scale[mass_idx]))
    m1 = float(np.sum(x1[mass_idx] * scale[mass_idx]))
    mass_res = (m1 - m0 - dq[_rate(result, "mass_in_ambient")]) / max(m0 + dq[_rate(result, "mass_abs_ambient")], 1e-300)
    e0 = float(engine.energy(x0, result.p))
    e1 = float(engine.energy(x1, result.p))
    flows = (dq[_rate(result, "enthalpy_in_ambient")] + dq[_rate(result, "heat_input")]
             - dq[_rate(result, "generator_work")] - dq[_rate(result, "friction_work")]
             + dq[_rate(result, "ambient_head_work")])
    throughput = (abs(e0) + dq[_rate(result, "enthalpy_abs_ambient")] + dq[_rate(result, "heat_abs")]
                  + abs(dq[_rate(result, "generator_work")]) + abs(dq[_rate(result, "friction_work")]))
    energy_res = (e1 - e0 - flows) / max(throughput, 1e-300)
    return {"mass_residual": float(mass_res), "energy_residual": float(energy_res),
            "mass_change_kg": m1 - m0, "energy_change_j": e1 - e0}


def is_heat_source(engine, chamber: str, p) -> bool:
    """A walled gas space whose wall is hotter than the ambient: its heat counts as heat input (the rest is
    heat rejected).  The one rule of the summary, the sensitivities and the design figures."""
    return engine.param_value(f"chambers.{chamber}.wall.temperature", p) > engine.param_value("ambient.temperature", p)


def cycle_summary(result: SimulationResult) -> dict[str, Any]:
    """Summary of the last complete cycle of ``result`` (keys as in ``summary.json``)."""
    engine = result.engine
    config = engine.config
    out: dict[str, Any] = {
        "model": config.name,
        "status": result.status,
        "message": result.message,
        "converged": result.converged,
        "cycles": result.cycles,
        "wall_time_s": result.wall_time_s,
        "simulated_time_s": result.t_final,
        "integrator_steps": result.n_steps,
    }
    out["balance"] = balance_residuals(result)
    if len(result.sections) < 2:
        out.update({"period_s": None, "frequency_hz": None, "net_power_w": None, "heat_input_w": None,
                    "efficiency": None, "columns": {}, "chambers": {}})
        return out
    (t_a, x_a, q_a), (t_b, x_b, q_b) = result.sections[-2], result.sections[-1]
    period = t_b - t_a
    dq = q_b - q_a
    rate = {s.name: dq[i] / period for i, s in enumerate(engine.rate_signals)}
    heat_in, heat_out = 0.0, 0.0
    for chamber in config.chambers:
        if chamber.wall is None:
            continue
        q = rate[f"{chamber.name}.heat"]
        if is_heat_source(engine, chamber.name, result.p):
            heat_in += q
        else:
            heat_out += q
    generator = rate["generator_work"]
    pneumatic = rate["pneumatic_work"]
    net = pneumatic + generator
    out.update({
        "period_s": period,
        "frequency_hz": 1.0 / period,
        "net_power_w": net,
        "pneumatic_power_w": pneumatic,
        "generator_power_w": generator,
        "friction_power_w": rate["friction_work"],
        "heat_input_w": heat_in,
        "heat_rejected_w": heat_out,
        "efficiency": net / heat_in if heat_in > 0 else None,
        "delivered_mass_flow_kg_s": rate["delivered_mass"],
        "cycle_mass_residual": (rate["mass_in_ambient"] * period - _total_mass(engine, x_b) + _total_mass(engine, x_a))
        / max(_total_mass(engine, x_a), 1e-300),
    })
    # columns: end-stroke positions from the top/bottom events of the cycle
    columns: dict[str, Any] = {}
    for column in config.columns:
        b1 = column.branches[0].name
        ix = engine.state_index(f"{column.name}.x")
        s = engine.x_scale[ix]
        in_cycle = [e for e in result.events if t_a - 1e-12 <= e.time <= t_b + 1e-12 and e.label == b1]
        tops = [e.x[ix] * s for e in in_cycle if e.kind == "top"]
        bottoms = [e.x[ix] * s for e in in_cycle if e.kind == "bottom"]
        if not tops or not bottoms:
            samples = _cycle_samples(result, t_a, t_b)
            xs = result.x[samples, ix] * s
            tops, bottoms = [float(xs.max())], [float(xs.min())]
        x_top, x_bottom = max(tops), min(bottoms)
        columns[column.name] = {"stroke_m": x_top - x_bottom, "x_top_m": x_top, "x_bottom_m": x_bottom,
                                "reference_branch": b1}
    out["columns"] = columns
    chambers: dict[str, Any] = {}
    samples = _cycle_samples(result, t_a, t_b)
    y = result.output_array()[samples] if samples.size else None
    t_samples = result.t[samples]
    for chamber in config.chambers:
        entry: dict[str, Any] = {}
        if y is not None:
            pk = engine.output_index(f"{chamber.name}.p")
            tk = engine.output_index(f"{chamber.name}.T")
            # the time average over the cycle (trapezoidal: the samples are unevenly spaced, dense after
            # every event and on the graded collocation mesh), not the mean of the samples
            entry.update({"p_min_pa": float(y[:, pk].min()), "p_max_pa": float(y[:, pk].max()),
                          "p_mean_pa": float(np.trapezoid(y[:, pk], t_samples) / period),
                          "T_min_k": float(y[:, tk].min()), "T_max_k": float(y[:, tk].max())})
        if chamber.branches:
            entry["indicated_work_j"] = float(dq[_rate(result, f"{chamber.name}.pdV")])
            entry["indicated_power_w"] = entry["indicated_work_j"] / period
        if chamber.wall is not None:
            entry["heat_w"] = rate[f"{chamber.name}.heat"]
        chambers[chamber.name] = entry
    out["chambers"] = chambers
    return out


def _cycle_samples(result: SimulationResult, t_a: float, t_b: float) -> np.ndarray:
    return np.where((result.t >= t_a - 1e-12) & (result.t <= t_b + 1e-12))[0]


def _total_mass(engine, x: np.ndarray) -> float:
    idx = [i for i, s in enumerate(engine.states) if s.name.endswith(".m")]
    return float(np.sum(x[idx] * engine.x_scale[idx]))
