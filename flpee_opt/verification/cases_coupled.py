"""Verification case of gas and liquid together: a tank discharging through an orifice into the closed head
of one branch drives a U column (TUS12c, the seed paper's Figure 9).  References: a separately written
tank + orifice + head + column ODE (scipy Radau) for the first swing, the closed-form final equilibrium, and
the energy balance of the model's own bookkeeping."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .measure import build, column_x, energy_terms, extrema, outputs_at, sample, simulate
from .references import G_STANDARD, area, column_props, initial_gas_state, require_only, svw_mass_flow
from .registry import register
from .results import CaseResult, Check, Curve, Panel


@register("TUS12c", "tus12c_tank_drives_u.yaml", "tank discharging into one branch drives the column (Fig. 9)",
          "tank + orifice + head + column ODE (scipy Radau); closed-form final equilibrium; energy balance",
          "0.5 %; energy balance 1e-6 of the turnover")
def tank_drives_column(raw: dict[str, Any], case: str) -> CaseResult:
    """Tank discharging through an orifice into the head of one branch: the first turning point (m, s)
    against the separately written tank + orifice + head + column ODE (scipy Radau); the final displacement (m)
    and head gauge pressure (Pa) against the closed-form equilibrium (mass conserved, each gas at its wall
    temperature, pressure balancing gravity); the energy balance E(t) - E(0) = Q + W_amb - W_fric (J) to 1e-6
    of the turnover."""
    cfg, engine = build(raw)
    if len(cfg.columns) != 1:
        raise ValueError(f"{case}: one column expected")
    column = cfg.columns[0]
    col = column_props(cfg, column)
    require_only(case, col, {"viscous friction", "turbulent friction", "generator"})  # no dead band
    heads = [c for c in cfg.chambers if c.branches]
    tanks = [c for c in cfg.chambers if not c.branches]
    if len(heads) != 1 or len(tanks) != 1 or len(cfg.valves) != 1 or len(heads[0].branches) != 1 \
            or {cfg.valves[0].from_, cfg.valves[0].to} != {heads[0].name, tanks[0].name}:
        raise ValueError(f"{case}: expected one tank, one head over one branch, one valve between them")
    head, tank, valve = heads[0], tanks[0], cfg.valves[0]
    j = [b.name for b in column.branches].index(head.branches[0])
    br = column.branches[j]
    sgn = -1.0 if j == 0 else 1.0  # dV_head/dx
    p_amb = cfg.ambient.pressure
    g, r, rho = cfg.gas.gamma, cfg.gas.gas_constant, cfg.liquid.density
    cv, cp = r / (g - 1), g * r / (g - 1)
    cd_area = valve.discharge_coefficient * area(valve.diameter)
    V_t = tank.volume

    def V_h(x):
        return head.dead_volume + area(br.diameter) * (br.cylinder_height - br.rest_level) + sgn * col.A1 * x

    ph0, Th0 = initial_gas_state(cfg, head)
    pt0, Tt0 = initial_gas_state(cfg, tank)
    x0, v0 = column.initial.displacement, column.initial.velocity
    mh0, mt0 = ph0 * V_h(x0) / (r * Th0), pt0 * V_t / (r * Tt0)

    def wall(ch, T):
        return ch.wall.conductance * (ch.wall.temperature - T) if ch.wall else 0.0

    def rhs(_t, y):
        x, v, mt, Ut, mh, Uh = y
        Tt, Th = Ut / (mt * cv), Uh / (mh * cv)
        pt, ph = mt * r * Tt / V_t, mh * r * Th / V_h(x)
        if pt >= ph:  # tank -> head
            md = svw_mass_flow(cd_area, pt, Tt, ph, g, r)
            H = cp * Tt * md
        else:
            md = -svw_mass_flow(cd_area, ph, Th, pt, g, r)
            H = cp * Th * md
        dVh = sgn * col.A1 * v
        p1, p2 = (ph, p_amb) if j == 0 else (p_amb, ph)
        force = col.A1 * (p2 - p1) - rho * G_STANDARD * col.A1 * ((col.h1 + x) - (col.h2 - x * col.A1 / col.A2))
        acc = (force - col.viscous * v - col.turbulent * v * abs(v) - col.generator * v) / col.mass
        return [v, acc, -md, -H + wall(tank, Tt), md, H - ph * dVh + wall(head, Th)]

    # settle to the closed-form equilibrium: the viscous envelope decays as exp(-c t / (2 m)) whatever the
    # stiffness (the orifice adds damping): run for a 1e-4 decay at least
    c_lin = col.viscous + col.generator
    result = simulate(engine, cfg, 2 * col.mass * math.log(1e4) / c_lin if c_lin > 0 else 0.0)
    # reference over the first swings: one period of the softest spring (gravity + isothermal head and tank
    # together), an upper bound of the time to the first turning point
    k_soft = col.k_gravity + p_amb * col.A1**2 / (V_t + V_h(x0))
    t_ref_end = min(result.t_final, 2 * math.pi * math.sqrt(col.mass / k_soft))
    y0 = [x0, v0, mt0, mt0 * cv * Tt0, mh0, mh0 * cv * Th0]
    ref = solve_ivp(rhs, (0.0, t_ref_end), y0, method="Radau", rtol=1e-10,
                    atol=[1e-12, 1e-12, 1e-14 * mt0, 1e-10, 1e-14 * mh0, 1e-10], dense_output=True, max_step=2e-3)
    if not ref.success:
        raise RuntimeError(f"{case}: reference integration failed: {ref.message}")
    fine = np.linspace(0.0, t_ref_end, 100001)
    x_fine, v_fine = ref.sol(fine)[:2]
    flips = np.where(np.sign(v_fine[1:]) * np.sign(v_fine[:-1]) < 0)[0]  # true reversals, not the start at rest
    if flips.size:
        i1 = int(flips[0])
        t_first_ref = float(brentq(lambda tt: ref.sol(tt)[1], fine[i1], fine[i1 + 1], xtol=1e-13))
        x_first_ref = float(ref.sol(t_first_ref)[0])
    else:
        t_first_ref = x_first_ref = math.nan
    # first extremum of the model in the direction the head pushes the column (events at the start skipped)
    push_kind = "bottom" if j == 0 else "top"
    t_ext, x_ext = extrema(result, engine, col.branch1, push_kind)
    keep = t_ext > 0.1 * t_first_ref if math.isfinite(t_first_ref) else t_ext > 0
    t_ext, x_ext = t_ext[keep], x_ext[keep]

    # closed-form final state: walls hold each gas at its wall temperature; pressures equal; gravity balance
    M = mt0 + mh0
    Tw_t = tank.wall.temperature if tank.wall else Tt0
    Tw_h = head.wall.temperature if head.wall else Th0

    def p_final(x):
        return M * r / (V_t / Tw_t + V_h(x) / Tw_h)

    def balance(x):
        p1, p2 = (p_final(x), p_amb) if j == 0 else (p_amb, p_final(x))
        return col.A1 * (p2 - p1) - rho * G_STANDARD * col.A1 * ((col.h1 + x) - (col.h2 - x * col.A1 / col.A2))

    x_f = brentq(balance, -0.999 * col.h1, 0.999 * (col.H1 - col.h1), xtol=1e-15)
    x_model_final = column_x(engine, column.name, result.x_final)
    out_final = outputs_at(engine, result.x_final, result.p)
    dE, terms = energy_terms(result, engine)
    supplied = terms["heat_input"] + terms["ambient_head_work"] + terms["enthalpy_in_ambient"] \
        - terms["friction_work"] - terms["generator_work"]
    turnover = sum(abs(v) for v in terms.values())
    checks = [
        Check(case, f"first {push_kind} of {col.branch1}: x (m) vs scipy model",
              float(x_ext[0]) if len(x_ext) else math.nan, x_first_ref, 5e-3),
        Check(case, f"first {push_kind}: time (s) vs scipy model", float(t_ext[0]) if len(t_ext) else math.nan,
              t_first_ref, 5e-3),
        Check(case, f"final displacement at t = {result.t_final:.3g} s (m) vs closed-form equilibrium",
              x_model_final, x_f, 5e-3),
        Check(case, "final head gauge pressure (Pa) vs closed-form equilibrium",
              out_final[f"{head.name}.p"] - p_amb, p_final(x_f) - p_amb, 5e-3),
        Check(case, "energy: E(t) - E(0) (J) vs Q + W_amb - W_fric; error / turnover", dE, supplied, 1e-6,
              mode="scaled", scale=turnover),
    ]
    panels = [Panel(f"{case}: tank discharging into the head of {br.name}", "t (s)", "x (mm)", [
        Curve("model", result.t, 1e3 * sample(result, engine, f"{column.name}.x")),
        Curve("scipy model (first swings)", fine[::100], 1e3 * x_fine[::100], "--")],
        hlines=[(1e3 * x_f, "closed-form equilibrium")])]
    return CaseResult(case, checks, panels, config=cfg)
