"""Verification cases of a fixed-volume tank: wall heating (TUS11a), heating driving a discharge flow
(TUS11b), choked then subsonic blowdown, adiabatic or isothermal (TUS12a/b), isothermal expansion into the
discharge valve (TUS13).  The references are closed forms and
:class:`~flpee_opt.verification.references.Tank` (scipy Radau, sharp Saint-Venant-Wantzel law)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from .measure import build, parabolic_peak, rate, sample, simulate
from .references import Tank, svw_mass_flow
from .registry import register
from .results import CaseResult, Check, Curve, Panel


@register("TUS11a", "tus11a_tank_heating.yaml", "wall heating of a closed tank",
          "T = Tw + (T0-Tw) exp(-G t/(m cv)), p = m r T/V (closed form)", "0.1 %")
def tank_heating(raw: dict[str, Any], case: str) -> CaseResult:
    """Closed tank heated by its wall (conductance G, W/K): time constant m cv / G (s), temperature rise
    T = Tw + (T0 - Tw) exp(-t/tau) (K) and pressure p = m r T / V (Pa) at half the run, closed forms."""
    cfg, engine = build(raw)
    tank = Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    tau = tank.m0 * tank.cv / tank.G  # time constant m cv / G

    def T_ref(t):
        return tank.Tw + (tank.T0 - tank.Tw) * np.exp(-np.asarray(t) / tau)

    def p_ref(t):
        return tank.m0 * tank.r * T_ref(t) / tank.V

    result = simulate(engine, cfg, 2.2 * tau)
    t = result.t
    T_model, p_model = sample(result, engine, f"{name}.T"), sample(result, engine, f"{name}.p")
    # time constant of the model: the time at which T has covered 1 - 1/e of its rise
    rise = (T_model - tank.T0) / (tank.Tw - tank.T0)
    k = int(np.argmax(rise >= 1 - math.exp(-1)))
    tau_model = float(np.interp(1 - math.exp(-1), rise[k - 1:k + 1], t[k - 1:k + 1])) if k > 0 else math.nan
    t1 = 0.5 * result.t_final  # a fixed time of the run
    checks = [
        Check(case, "time constant: T reaches 63.2 % of its rise (s) vs m cv / G", tau_model, tau, 1e-3),
        Check(case, f"T - T0 at t = {t1:.3g} s (K) vs exponential", float(np.interp(t1, t, T_model)) - tank.T0,
              float(T_ref(t1)) - tank.T0, 1e-3),
        Check(case, f"p at t = {t1:.3g} s (Pa) vs m r T / V", float(np.interp(t1, t, p_model)), float(p_ref(t1)),
              1e-3),
    ]
    panels = [
        Panel(f"{case}: tank temperature (tau = {tau:.3g} s)", "t (s)", "T (K)", [
            Curve("model", t, T_model), Curve("closed form", t, T_ref(t), "--")]),
        Panel(f"{case}: tank pressure", "t (s)", "p (kPa)", [
            Curve("model", t, 1e-3 * p_model), Curve("closed form", t, 1e-3 * p_ref(t), "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


@register("TUS11b", "tus11b_tank_heating_discharge.yaml", "heating drives a discharge flow",
          "tank mass + energy ODE with the sharp Saint-Venant-Wantzel law (scipy Radau)", "0.5 %")
def heating_discharge(raw: dict[str, Any], case: str) -> CaseResult:
    """Heated tank with a discharge orifice: peak gauge pressure (Pa), its time (s), mass discharged (kg) and
    the flow at the peak (kg/s) against the tank mass and energy ODE with the sharp Saint-Venant-Wantzel law
    (:class:`Tank`, scipy Radau)."""
    cfg, engine = build(raw)
    tank = Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    tau = tank.m0 * tank.cv / tank.G if tank.G > 0 else cfg.simulation.t_end
    probe = tank.integrate(max(cfg.simulation.t_end, 5 * tau))
    grid = np.linspace(0.0, probe.t[-1], 5001)
    t_peak_probe = float(grid[int(np.argmax(tank.state(probe, grid)[2]))])
    result = simulate(engine, cfg, 2.0 * t_peak_probe)
    ref = tank.integrate(result.t_final)
    t = result.t
    p_model, m_model = sample(result, engine, f"{name}.p"), sample(result, engine, f"{name}.m")
    m_ref, T_ref, p_ref = tank.state(ref, t)
    # peak of the model: parabola through the largest sample and its neighbours; of the reference: maximum
    # of its dense output
    i_pk = int(np.argmax(p_model))
    t_pk, p_pk = parabolic_peak(t, p_model, i_pk)
    fine = np.linspace(0.0, result.t_final, 20001)
    j_pk = int(np.argmax(tank.state(ref, fine)[2]))
    opt = minimize_scalar(lambda tt: -float(tank.state(ref, tt)[2]), bounds=(fine[max(j_pk - 1, 0)],
                          fine[min(j_pk + 1, len(fine) - 1)]), method="bounded", options={"xatol": 1e-10})
    t_pk_ref, p_pk_ref = float(opt.x), -float(opt.fun)
    valve = next(v for v in cfg.valves)
    m_dot_model = sample(result, engine, f"{valve.name}.m_dot")
    m_dot_ref = np.array([svw_mass_flow(tank.cd_area, pp, TT, tank.p_amb, tank.gamma, tank.r)
                          for pp, TT in zip(p_ref, T_ref)])
    checks = [
        Check(case, "peak gauge pressure (Pa) vs scipy tank ODE", p_pk - tank.p_amb, p_pk_ref - tank.p_amb, 5e-3),
        Check(case, "time of the peak (s) vs scipy tank ODE", t_pk, t_pk_ref, 5e-3),
        Check(case, f"mass discharged by t = {result.t_final:.3g} s (kg) vs scipy tank ODE",
              tank.m0 - float(m_model[-1]), tank.m0 - float(m_ref[-1]), 5e-3),
        Check(case, "discharge flow at the peak (kg/s) vs scipy tank ODE", float(m_dot_model[i_pk]),
              float(m_dot_ref[i_pk]), 5e-3),
    ]
    panels = [
        Panel(f"{case}: heated tank with discharge", "t (s)", "p - p_amb (kPa)", [
            Curve("model", t, 1e-3 * (p_model - tank.p_amb)),
            Curve("scipy tank ODE", t, 1e-3 * (p_ref - tank.p_amb), "--")]),
        Panel(f"{case}: discharge flow", "t (s)", "m_dot (g/s)", [
            Curve("model", t, 1e3 * m_dot_model), Curve("scipy tank ODE", t, 1e3 * m_dot_ref, "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


@register("TUS12a", "tus12a_blowdown_adiabatic.yaml", "adiabatic blowdown, choked then subsonic",
          "p/p0 = (1 + (gamma-1)/2 K t)^(-2gamma/(gamma-1)) while choked; tank ODE (scipy) after", "0.5 %")
@register("TUS12b", "tus12b_blowdown_isothermal.yaml", "isothermal blowdown (strong wall exchange)",
          "p = p0 exp(-K t) while choked; tank ODE (scipy) after", "0.5 %")
def blowdown(raw: dict[str, Any], case: str) -> CaseResult:
    """Blowdown: adiabatic (no wall) or isothermal (strong wall) -- chosen by the case file's wall.  While choked,
    p/p0 = (1 + (gamma-1)/2 K t)^(-2 gamma/(gamma-1)), T/T0 = (...)^(-2) (adiabatic) or p = p0 exp(-K t)
    (isothermal), K = Cd A sqrt(gamma r T) (2/(gamma+1))^((gamma+1)/(2(gamma-1))) / V (1/s); the subsonic
    phase (time to 5 % of the choked-end gauge, s) against the tank ODE (:class:`Tank`, scipy Radau)."""
    cfg, engine = build(raw)
    tank = Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    isothermal = tank.G > 0
    g = tank.gamma
    # end of the choked phase: p = p_amb / R_c
    ratio_c = tank.p_amb / tank.critical_ratio / tank.p0
    if ratio_c >= 1:
        raise ValueError(f"{case}: the initial pressure is too low for a choked phase")
    if isothermal:
        K = tank.K(tank.Tw)
        t_c = -math.log(ratio_c) / K

        def p_closed(t):
            return tank.p0 * np.exp(-K * np.asarray(t))

        def T_closed(t):
            return np.full_like(np.asarray(t, dtype=float), tank.Tw)
    else:
        K = tank.K(tank.T0)
        t_c = (ratio_c ** (-(g - 1) / (2 * g)) - 1) / ((g - 1) / 2 * K)

        def p_closed(t):
            return tank.p0 * (1 + (g - 1) / 2 * K * np.asarray(t)) ** (-2 * g / (g - 1))

        def T_closed(t):
            return tank.T0 * (1 + (g - 1) / 2 * K * np.asarray(t)) ** (-2.0)

    # the subsonic phase: the time at which the gauge pressure falls to 5 % of its value at the end of choking
    gauge_c = tank.p0 * ratio_c - tank.p_amb
    target = tank.p_amb + 0.05 * gauge_c
    ref = tank.integrate(cfg.simulation.t_end + 100 * t_c, stop_gauge=0.01 * gauge_c)
    t_ref5 = brentq(lambda tt: float(tank.state(ref, tt)[2]) - target, t_c, float(ref.t[-1]), xtol=1e-12)
    result = simulate(engine, cfg, 1.1 * t_ref5)
    t = result.t
    p_model, T_model = sample(result, engine, f"{name}.p"), sample(result, engine, f"{name}.T")
    _, T_ref, p_ref = tank.state(ref, t)
    t_half = 0.5 * t_c
    k = int(np.argmax(p_model <= target))  # first sample below the target (the run goes past it)
    t_mod5 = float(np.interp(target, [p_model[k], p_model[k - 1]], [t[k], t[k - 1]])) if k > 0 else math.nan
    checks = [
        Check(case, f"p at t_c/2 = {t_half:.3g} s (Pa) vs closed form", float(np.interp(t_half, t, p_model)),
              float(p_closed(t_half)), 5e-3),
        Check(case, f"p at end of choking t_c = {t_c:.3g} s (Pa) vs closed form",
              float(np.interp(t_c, t, p_model)), float(p_closed(t_c)), 5e-3),
        Check(case, "T at t_c (K) vs closed form", float(np.interp(t_c, t, T_model)), float(T_closed(t_c)), 5e-3),
        Check(case, "subsonic: time to 5 % of the choked-end gauge (s) vs scipy tank ODE", t_mod5, t_ref5, 5e-3),
    ]
    tc_mask = t <= t_c
    panels = [
        Panel(f"{case}: {'isothermal' if isothermal else 'adiabatic'} blowdown", "t (s)", "p (bar)", [
            Curve("model", t, 1e-5 * p_model),
            Curve("closed form (choked)", t[tc_mask], 1e-5 * p_closed(t[tc_mask]), "--"),
            Curve("scipy tank ODE", t, 1e-5 * p_ref, ":")], hlines=[(1e-5 * tank.p_amb, "ambient")]),
        Panel(f"{case}: tank temperature", "t (s)", "T (K)", [
            Curve("model", t, T_model), Curve("closed form (choked)", t[tc_mask], T_closed(t[tc_mask]), "--"),
            Curve("scipy tank ODE", t, T_ref, ":")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


@register("TUS13", "tus13_isothermal_expansion.yaml", "isothermal expansion of the tank into the valve",
          "p/m = r T_w/V (n = 1); wall heat Q = V (p0 - p), p = p0 exp(-K t)", "0.5 %")
def isothermal_expansion(raw: dict[str, Any], case: str) -> CaseResult:
    """Isothermal expansion of the tank (strong wall) into the discharge valve, up to the end of choking:
    polytropic exponent ln(p0/p)/ln(m0/m) = 1, p/m = r T_w / V (Pa/kg), and the wall heat Q = V (p0 - p) (J)
    with p = p0 exp(-K t) (K: :meth:`Tank.K`)."""
    cfg, engine = build(raw)
    tank = Tank.from_config(cfg)
    name = next(c.name for c in cfg.chambers if not c.branches)
    if tank.G <= 0:
        raise ValueError(f"{case}: the tank needs a wall exchange")
    K = tank.K(tank.Tw)
    t_c = -math.log(tank.p_amb / tank.critical_ratio / tank.p0) / K
    result = simulate(engine, cfg, 1.05 * t_c)
    t_chk = t_c
    t = result.t
    p_model, m_model = sample(result, engine, f"{name}.p"), sample(result, engine, f"{name}.m")
    heat = rate(result, engine, "heat_input", final=False)
    p1 = float(np.interp(t_chk, t, p_model))
    m1 = float(np.interp(t_chk, t, m_model))
    m0 = float(m_model[0])
    n_poly = math.log(tank.p0 / p1) / math.log(m0 / m1)
    p_iso = tank.p0 * math.exp(-K * t_chk)
    checks = [
        Check(case, "polytropic exponent ln(p0/p)/ln(m0/m) vs isothermal: 1", n_poly, 1.0, 5e-3),
        Check(case, f"p/m at t = {t_chk:.3g} s (Pa/kg) vs r T_wall / V", p1 / m1, tank.r * tank.Tw / tank.V, 5e-3),
        Check(case, f"wall heat Q by t = {t_chk:.3g} s (J) vs V (p0 - p0 exp(-K t))",
              float(np.interp(t_chk, t, heat)), tank.V * (tank.p0 - p_iso), 5e-3),
    ]
    mask = t <= t_chk
    panels = [
        Panel(f"{case}: isothermal expansion of the tank", "t (s)", "heat from the wall (J)", [
            Curve("model", t[mask], heat[mask]),
            Curve("V (p0 - p(t)), p closed form", t[mask], tank.V * tank.p0 * (1 - np.exp(-K * t[mask])), "--")]),
        Panel(f"{case}: state path", "m/m0", "p/p0", [
            Curve("model", m_model / m0, p_model / tank.p0),
            Curve("isothermal p ~ m", m_model / m0, m_model / m0, "--"),
            Curve("adiabatic p ~ m^gamma", m_model / m0, (m_model / m0) ** tank.gamma, ":")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)
