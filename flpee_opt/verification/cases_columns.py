"""Verification cases of liquid columns: open U-tubes (TUS1a/b, TUS1c with the oscillatory wall law), columns on
closed adiabatic gas springs (TUS2) with dry, viscous, turbulent friction (TUS3-5) or a linear generator
(TUS21), and the W-tube's coupled normal modes (WTUBE).  The references are closed forms and
:class:`~flpee_opt.verification.references.Mechanics` (scipy)."""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from ..units import to_si
from .measure import build, column_x, energy_terms, extrema, frequency, outputs_at, rate, sample, simulate
from .references import G_STANDARD, Mechanics, area, column_props, require_only, womersley_decrement
from .registry import register
from .results import CaseResult, Check, Curve, Panel

#: large-amplitude run of TUS2: turning point at this fraction of the head clearance of branch 1
LARGE_AMPLITUDE_FRACTION = 0.4

#: W-tube modal runs: largest column amplitude, as a fraction of the smallest head clearance
MODE_AMPLITUDE_FRACTION = 0.01


@register("TUS1a", "tus1a_open_uniform.yaml", "gravity oscillation, open heads, uniform U",
          "f = sqrt(2g/L)/(2 pi) (closed form)", "0.2 %")
@register("TUS1b", "tus1b_open_nonuniform.yaml", "gravity oscillation, open heads, non-uniform U",
          "f = sqrt(g (1/A1+1/A2) / sum L_i/A_i)/(2 pi) (closed form)", "0.2 %")
def open_u(raw: dict[str, Any], case: str) -> CaseResult:
    """Open heads, free gravity oscillation: frequency of the model's tops against the closed form
    f = sqrt(g (1/A1 + 1/A2) / sum L_i/A_i) / (2 pi) (Hz), and for a uniform U against sqrt(2 g / L) / (2 pi)."""
    cfg, engine = build(raw)
    if len(cfg.columns) != 1 or cfg.chambers:
        raise ValueError(f"{case}: one column with both heads open (no chambers) expected")
    col = column_props(cfg, cfg.columns[0])
    require_only(case, col, set())
    column = cfg.columns[0]
    pieces = [(b.rest_level, area(b.diameter)) for b in column.branches]
    pieces += [(s.length, area(s.diameter)) for s in column.segments]
    # closed form: f = sqrt(g (1/A1 + 1/A2) / sum L_i/A_i) / (2 pi)
    f_ref = math.sqrt(G_STANDARD * (1 / col.A1 + 1 / col.A2) / sum(length / a for length, a in pieces)) / (2 * math.pi)
    result = simulate(engine, cfg, 5.0 / f_ref)
    t_top, _ = extrema(result, engine, col.branch1, "top")
    f_model = frequency(t_top)
    checks = [Check(case, "frequency f (Hz)", f_model, f_ref, 2e-3)]
    diameters = {round(d, 12) for d in [b.diameter for b in column.branches] + [s.diameter for s in column.segments]}
    if len(diameters) == 1:  # uniform U: the textbook form sqrt(2 g / L) / (2 pi)
        L = sum(length for length, _ in pieces)
        checks.append(Check(case, "frequency f, uniform: sqrt(2g/L)/2pi (Hz)", f_model,
                            math.sqrt(2 * G_STANDARD / L) / (2 * math.pi), 2e-3))
    w = 2 * math.pi * f_ref
    x_eq = (col.h2 - col.h1) / (1 + col.A1 / col.A2)  # equal free-surface heights
    x0, v0 = column.initial.displacement - x_eq, column.initial.velocity
    t = result.t
    panel = Panel(f"{case}: open heads, free oscillation", "t (s)", f"x of {col.branch1} (mm)", [
        Curve("model", t, 1e3 * sample(result, engine, f"{column.name}.x")),
        Curve(f"reference, f = {f_ref:.4f} Hz", t, 1e3 * (x_eq + x0 * np.cos(w * t) + v0 / w * np.sin(w * t)), "--"),
    ])
    return CaseResult(case, checks, [panel], config=cfg)


@register("TUS1c", "tus1c_oscillatory_wall.yaml",
          "laminar oscillatory wall friction, open uniform U, 2 diameters x 2 lengths",
          "dominant root of the characteristic equation with the exact pipe "
          "impedance (Womersley; scipy Bessel functions)",
          "2 % (decrement), 0.2 % (frequency)")
def oscillatory_wall(raw: dict[str, Any], case: str) -> CaseResult:
    """Open uniform U-tube with the oscillatory wall law at two diameters and two bend lengths."""
    checks, curves = [], []
    column_name = raw["columns"][0]["name"]
    for diameter, bend in ((0.03, 0.2), (0.03, 0.8), (0.05, 0.2), (0.05, 0.8)):
        variant = copy.deepcopy(raw)
        column = variant["columns"][0]
        for branch in column["branches"]:
            branch["diameter"] = diameter
        column["segments"][0].update(diameter=diameter, length=bend)
        length = sum(to_si(b["rest_level"], "length") for b in column["branches"]) + bend
        f0 = math.sqrt(2 * G_STANDARD / length) / (2 * math.pi)
        column["friction"]["frequency"] = f0  # the law's frequency: the column's own (natural) frequency
        cfg, engine = build(variant)
        col = column_props(cfg, cfg.columns[0])
        delta_ref, f_ref = womersley_decrement(length, diameter / 2, cfg.liquid.viscosity / cfg.liquid.density)
        result = simulate(engine, cfg, 6.0 / f0)
        _, x_tops = extrema(result, engine, col.branch1, "top")
        delta = float(np.mean(np.log(x_tops[:-1] / x_tops[1:]))) if len(x_tops) >= 2 else math.nan
        label = f"D {diameter * 1e3:.0f} mm, L {length:.2f} m"
        checks.append(Check(case, f"decrement, {label}, vs exact Womersley root", delta, delta_ref, 2e-2))
        t_tops, _ = extrema(result, engine, col.branch1, "top")
        checks.append(Check(case, f"frequency (Hz), {label}, vs exact root", frequency(t_tops), f_ref, 2e-3))
        curves.append(Curve(label, result.t, 1e3 * sample(result, engine, f"{column_name}.x")))
    panel = Panel(f"{case}: open U-tube, laminar oscillatory wall friction", "t (s)", "x (mm)", curves)
    return CaseResult(case, checks, [panel], config=None)


@register("TUS2", "tus2_gas_spring.yaml", "adiabatic gas springs, closed heads, small and large amplitude",
          "linearised stiffness gamma p A^2/V per side + gravity; nonlinear 1-DOF ODE (scipy DOP853)", "0.5 %")
def gas_spring(raw: dict[str, Any], case: str) -> CaseResult:
    """Closed heads, adiabatic gas springs: small-amplitude frequency against the linearised stiffness
    k = rho g A1 (1 + A1/A2) + gamma A1^2 (p1/V1 + p2/V2), f = sqrt(k/m)/(2 pi); a large swing (turning point
    at ``LARGE_AMPLITUDE_FRACTION`` of the head clearance) against the nonlinear 1-DOF ODE with p V^gamma
    = const (scipy DOP853): frequency, turning point (m), peak head pressure (Pa)."""
    cfg, engine = build(raw)
    mech = Mechanics(cfg)
    col = mech.cols[0]
    require_only(case, col, set())
    column = cfg.columns[0]
    x_eq = mech.equilibrium()
    # closed form, small amplitude: k = rho g A1 (1 + A1/A2) + gamma A1^2 (p1/V1 + p2/V2)
    k = mech.stiffness(x_eq)[0, 0]
    f_small_ref = math.sqrt(k / col.mass) / (2 * math.pi)
    small = simulate(engine, cfg, 5.0 / f_small_ref)
    f_small = frequency(extrema(small, engine, col.branch1, "top")[0])

    # large amplitude: turning point at a fraction of the head clearance, launched from the initial position
    x_top = x_eq[0] + LARGE_AMPLITUDE_FRACTION * (col.H1 - col.h1)
    energy = mech.potential(x_top, mech.x0[0])
    if energy <= 0:
        raise ValueError("large-amplitude run: the initial position is above the requested turning point")
    v0_large = math.sqrt(2 * energy / col.mass)
    cfg_l, engine_l = build(raw, {f"columns.{column.name}.initial.velocity": v0_large})
    large = simulate(engine_l, cfg_l, 5.0 / f_small_ref)
    t_top_l, x_top_l = extrema(large, engine_l, col.branch1, "top")
    f_large = frequency(t_top_l)
    ref = mech.integrate(large.t_final, v0=np.array([v0_large]))
    f_large_ref = frequency(ref.t_events[0])
    # peak pressure above branch 1 at the top of the large swing: adiabatic p0 (V0 / V(x_top))^gamma
    head1 = next(c.name for c in cfg.chambers if col.branch1 in c.branches)
    first_top = next((e for e in large.events if e.kind == "top" and e.label == col.branch1), None)
    p_top_model = outputs_at(engine_l, first_top.x, large.p)[f"{head1}.p"] if first_top else math.nan
    ref_top = ref.y_events[0][0][0] if len(ref.t_events[0]) else math.nan
    p_top_ref = float(mech.pressures(np.array([ref_top]))[[c.name for c in cfg.chambers].index(head1)])
    checks = [
        Check(case, "f, small amplitude (Hz) vs closed form", f_small, f_small_ref, 5e-3),
        Check(case, f"f, large amplitude {1e3 * (x_top - x_eq[0]):.0f} mm (Hz) vs scipy ODE", f_large, f_large_ref,
              5e-3),
        Check(case, "top of the large swing x_top (m) vs scipy ODE", float(np.mean(x_top_l)), ref_top, 5e-3),
        Check(case, f"p in {head1} at the top (Pa) vs adiabatic", p_top_model, p_top_ref, 5e-3),
    ]
    panels = [
        Panel(f"{case}: small amplitude (f_ref = {f_small_ref:.4f} Hz)", "t (s)", "x (mm)", [
            Curve("model", small.t, 1e3 * sample(small, engine, f"{column.name}.x")),
            Curve("linear reference", small.t, 1e3 * (x_eq[0] + mech.v0[0] / (2 * math.pi * f_small_ref)
                                                      * np.sin(2 * math.pi * f_small_ref * small.t)), "--")]),
        Panel(f"{case}: large amplitude", "t (s)", "x (mm)", [
            Curve("model", large.t, 1e3 * sample(large, engine_l, f"{column.name}.x")),
            Curve("scipy nonlinear ODE", ref.t, 1e3 * ref.y[0], "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


@register("TUS3", "tus3_dry_friction.yaml", "dry friction: linear decay, finite stop time, dead band",
          "4F/k per cycle; stick-slip ODE (scipy); |x - x_eq| <= F/k", "0.5 % (rest position: 0.5 % of F/k)")
def dry_friction(raw: dict[str, Any], case: str) -> CaseResult:
    """Dry friction F (N) on the gas spring of stiffness k: amplitude decrement 4F/k (m) per cycle, stop time
    (s) and rest position (m) against the stick-slip ODE (scipy, half-swing by half-swing), rest inside the
    dead band |x - x_eq| <= F/k."""
    cfg, engine = build(raw)
    mech = Mechanics(cfg)
    col = mech.cols[0]
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    F = col.dry
    ref = mech.stick_slip(max(cfg.simulation.t_end, 1e3 * math.sqrt(col.mass / k)))
    result = simulate(engine, cfg, 1.2 * ref["stop_time"] if math.isfinite(ref["stop_time"]) else 0.0)
    _, x_tops = extrema(result, engine, col.branch1, "top")
    sticks = [e for e in result.events if e.kind == "stick"]
    t_stop = sticks[0].time if sticks else math.nan
    x_stop = column_x(engine, column.name, sticks[0].x) if sticks else math.nan
    decrement = float(np.mean(-np.diff(x_tops))) if len(x_tops) >= 2 else math.nan
    period = 2 * math.pi * math.sqrt(col.mass / k)
    checks = []
    pure_dry = col.viscous == 0 and col.turbulent == 0 and col.generator == 0
    if pure_dry and len(ref["turning"]) >= 4:  # 4F/k holds for dry friction alone, with at least two tops
        checks.append(Check(case, "amplitude decrement per cycle (m) vs 4F/k", decrement, 4 * F / k, 5e-3))
    checks += [
        Check(case, "stop time (s) vs scipy stick-slip", t_stop, ref["stop_time"], 5e-3, mode="scaled",
              scale=ref["stop_time"] if ref["stop_time"] > 0 else period),
        Check(case, "rest position (m) vs scipy stick-slip; error / (F/k)", x_stop, ref["stop_x"], 5e-3,
              mode="scaled", scale=F / k),
        Check(case, "|x_rest - x_eq| (m) vs dead band F/k, upper bound", abs(x_stop - x_eq), F / k, 0.0,
              mode="bound"),
    ]
    panel = Panel(f"{case}: dry friction F = {F:g} N", "t (s)", "x (mm)", [
        Curve("model", result.t, 1e3 * sample(result, engine, f"{column.name}.x")),
        Curve("scipy stick-slip reference", ref["t"], 1e3 * ref["x"], "--")],
        hlines=[(1e3 * (x_eq + F / k), "dead band"), (1e3 * (x_eq - F / k), "")])
    return CaseResult(case, checks, [panel], config=cfg)


@register("TUS4", "tus4_viscous.yaml", "viscous friction: exponential decay",
          "delta = 2 pi zeta/sqrt(1-zeta^2), zeta = c/(2 sqrt(k m)); f_d = f_n sqrt(1-zeta^2)", "0.5 %")
def viscous_decay(raw: dict[str, Any], case: str) -> CaseResult:
    """Viscous friction c (N s/m, with the generator's): logarithmic decrement 2 pi zeta / sqrt(1 - zeta^2),
    zeta = c / (2 sqrt(k m)), and damped frequency f_n sqrt(1 - zeta^2) (Hz), closed forms."""
    cfg, engine = build(raw)
    mech = Mechanics(cfg)
    col = mech.cols[0]
    require_only(case, col, {"viscous friction", "generator"})
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    c = col.viscous + col.generator
    zeta = c / (2 * math.sqrt(k * col.mass))
    delta_ref = 2 * math.pi * zeta / math.sqrt(1 - zeta**2)
    wn = math.sqrt(k / col.mass)
    fd_ref = wn * math.sqrt(1 - zeta**2) / (2 * math.pi)
    result = simulate(engine, cfg, 5.0 / fd_ref)
    t_tops, x_tops = extrema(result, engine, col.branch1, "top")
    amp = x_tops - x_eq
    delta = float(np.mean(np.log(amp[:-1] / amp[1:]))) if len(amp) >= 2 else math.nan
    checks = [
        Check(case, "logarithmic decrement vs 2 pi zeta / sqrt(1 - zeta^2)", delta, delta_ref, 5e-3),
        Check(case, "damped frequency (Hz) vs f_n sqrt(1 - zeta^2)", frequency(t_tops), fd_ref, 5e-3),
    ]
    wd = 2 * math.pi * fd_ref
    x0, v0 = mech.x0[0] - x_eq, mech.v0[0]
    t = result.t
    x_ref = x_eq + np.exp(-zeta * wn * t) * (x0 * np.cos(wd * t) + (v0 + zeta * wn * x0) / wd * np.sin(wd * t))
    panel = Panel(f"{case}: viscous friction (zeta = {zeta:.4f})", "t (s)", "x (mm)", [
        Curve("model", t, 1e3 * sample(result, engine, f"{column.name}.x")),
        Curve("closed form", t, 1e3 * x_ref, "--")])
    return CaseResult(case, checks, [panel], config=cfg)


@register("TUS5", "tus5_turbulent.yaml", "turbulent friction: energy dissipated per cycle",
          "(8/3) c w^2 X^3 per cycle; 1/X grows by 8c/(3m) per cycle", "0.5 %")
def turbulent_decay(raw: dict[str, Any], case: str) -> CaseResult:
    """Turbulent friction c v|v| (c in N s^2/m^2): energy dissipated per cycle (8/3) c w^2 X^3 (J), from the
    Poincare sections' friction work, and the hyperbolic decay of 1/X by 8c/(3m) (1/m) per cycle."""
    cfg, engine = build(raw)
    mech = Mechanics(cfg)
    col = mech.cols[0]
    require_only(case, col, {"turbulent friction"})
    column = cfg.columns[0]
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    w = math.sqrt(k / col.mass)
    c = col.turbulent
    result = simulate(engine, cfg, 2 * math.pi * 6 / w)
    # cycle by cycle between successive tops of branch 1 (Poincare sections carry the cumulative integrals)
    kq = [s.name for s in engine.rate_signals].index("friction_work")
    ix = engine.state_index(f"{column.name}.x")
    secs = [(t, xs[ix] * engine.x_scale[ix] - x_eq, q[kq]) for t, xs, q in result.sections]
    if len(secs) < 3:
        raise RuntimeError("TUS5: fewer than 3 cycles simulated")
    amp = np.array([s[1] for s in secs])
    work = np.diff([s[2] for s in secs])
    x_mid = 0.5 * (amp[:-1] + amp[1:])
    e_ref = 8.0 / 3.0 * c * w**2 * x_mid**3
    inv = 1.0 / amp
    slope = float(np.polyfit(np.arange(len(inv)), inv, 1)[0])
    checks = [
        Check(case, "energy dissipated per cycle (J), mean vs (8/3) c w^2 X^3", float(np.mean(work)),
              float(np.mean(e_ref)), 5e-3),
        Check(case, "hyperbolic decay d(1/X)/cycle (1/m) vs 8c/(3m)", slope, 8 * c / (3 * col.mass), 5e-3),
    ]
    n = np.arange(len(amp))
    x_start = math.hypot(mech.x0[0] - x_eq, mech.v0[0] / w)  # harmonic amplitude at the start
    envelope = 1.0 / (1.0 / x_start + 4 * c * w * result.t / (3 * math.pi * col.mass))
    panels = [
        Panel(f"{case}: turbulent friction c = {c:g} N s^2/m^2", "t (s)", "x (mm)", [
            Curve("model", result.t, 1e3 * sample(result, engine, f"{column.name}.x")),
            Curve("envelope 1/X = 1/X0 + 4 c w t / (3 pi m)", result.t, 1e3 * (x_eq + envelope), "--")]),
        Panel(f"{case}: amplitude decay", "cycle", "1/X (1/m)", [
            Curve("model tops", n, inv, "o"),
            Curve("reference slope 8c/(3m)", n, inv[0] + 8 * c / (3 * col.mass) * n, "--")]),
    ]
    return CaseResult(case, checks, panels, config=cfg)


@register("TUS21", "tus21_generator.yaml", "linear generator: power delivered, energy bookkeeping",
          "E(0) - E(t) = W_gen + W_fric; W_gen = c_g/(c_g+c) of the initial mechanical energy",
          "1e-6 (balance); 0.5 % (shares)")
def generator_share(raw: dict[str, Any], case: str) -> CaseResult:
    """Linear generator c_g beside viscous friction c (N s/m): the energy balance E(0) - E(t) = W_gen + W_fric
    (J, to 1e-6) and the generator's share c_g/(c_g+c) of the initial mechanical energy decayed as
    1 - exp(-2 zeta w t)."""
    cfg, engine = build(raw)
    mech = Mechanics(cfg)
    col = mech.cols[0]
    require_only(case, col, {"viscous friction", "generator"})
    x_eq = float(mech.equilibrium()[0])
    k = float(mech.stiffness(np.array([x_eq]))[0, 0])
    zeta = (col.generator + col.viscous) / (2 * math.sqrt(k * col.mass))
    result = simulate(engine, cfg, math.log(1e7) / (2 * zeta * math.sqrt(k / col.mass)) if zeta > 0 else 0.0)
    dE, terms = energy_terms(result, engine)
    w_gen, w_fric = terms["generator_work"], terms["friction_work"]
    # initial mechanical energy above the equilibrium: kinetic + potential of the reduced model
    e_mech = 0.5 * col.mass * mech.v0[0] ** 2 + mech.potential(mech.x0[0], x_eq)
    share = col.generator / (col.generator + col.viscous)
    # energy left at t_end (reference decay of a linear oscillator, zeta from the closed form)
    left = math.exp(-2 * zeta * math.sqrt(k / col.mass) * result.t_final)
    checks = [
        Check(case, "energy: E(0) - E(t) (J) vs W_gen + W_fric", -dE, w_gen + w_fric, 1e-6),
        Check(case, f"generator energy by t = {result.t_final:.3g} s (J) vs c_g/(c_g+c) E_mech (1 - e^-2 zeta w t)",
              w_gen, share * e_mech * (1 - left), 5e-3),
        Check(case, "friction energy (J) vs c/(c_g+c) E_mech (1 - e^-2 zeta w t)", w_fric,
              (1 - share) * e_mech * (1 - left), 5e-3),
    ]
    t = result.t
    q_gen = rate(result, engine, "generator_work", final=False)
    q_fric = rate(result, engine, "friction_work", final=False)
    E = np.asarray(engine.energy.map(len(t))(result.x.T, result.p)).ravel()
    panels = [Panel(f"{case}: energy bookkeeping", "t (s)", "energy (J)", [
        Curve("generator work", t, q_gen), Curve("friction work", t, q_fric),
        Curve("E(0) - E(t)", t, E[0] - E),
        Curve("reference total", t, e_mech * (1 - np.exp(-2 * zeta * math.sqrt(k / col.mass) * t)), "--")])]
    return CaseResult(case, checks, panels, config=cfg)


@register("WTUBE", "wtube_normal_modes.yaml", "W-tube, shared middle chamber: coupled gas springs",
          "normal-mode frequencies from eig(K, M) of the linearised system", "0.5 %")
def w_tube_modes(raw: dict[str, Any], case: str) -> CaseResult:
    """W-tube, two U columns sharing the middle chamber: each normal mode of eig(K, M) (linearised stiffness
    and mass, :meth:`Mechanics.normal_modes`) excited alone at ``MODE_AMPLITUDE_FRACTION`` of the smallest
    clearance; its frequency (Hz) from the model's tops."""
    cfg, _ = build(raw)
    mech = Mechanics(cfg)
    for col in mech.cols:
        require_only(case, col, set())
    freqs, phi, x_eq = mech.normal_modes()
    clearance = min(min(b.cylinder_height - b.rest_level, b.rest_level) for c in cfg.columns for b in c.branches)
    checks, panels = [], []
    for k in range(len(freqs)):
        shape = phi[:, k] / np.max(np.abs(phi[:, k]))
        amp = MODE_AMPLITUDE_FRACTION * clearance * shape  # modal amplitude of each column (m)
        w = 2 * math.pi * freqs[k]
        extra = {f"columns.{c.name}.initial.displacement": float(x_eq[i]) for i, c in enumerate(cfg.columns)}
        extra.update({f"columns.{c.name}.initial.velocity": float(w * amp[i]) for i, c in enumerate(cfg.columns)})
        cfg_k, engine_k = build(raw, extra)
        result = simulate(engine_k, cfg_k)
        i_big = int(np.argmax(np.abs(shape)))
        branch = cfg.columns[i_big].branches[0].name
        f_model = frequency(extrema(result, engine_k, branch, "top")[0])
        label = "in phase" if np.all(shape * np.sign(shape[i_big]) > 0) else "anti-phase"
        checks.append(Check(case, f"mode {k + 1} ({label}) frequency (Hz) vs eig(K, M)", f_model, freqs[k], 5e-3))
        curves = []
        for i, c in enumerate(cfg.columns):
            curves.append(Curve(f"model {c.name}", result.t, 1e3 * sample(result, engine_k, f"{c.name}.x")))
            curves.append(Curve(f"mode shape {c.name}", result.t,
                                1e3 * (x_eq[i] + amp[i] * np.sin(w * result.t)), "--"))
        panels.append(Panel(f"{case}: mode {k + 1}, f_ref = {freqs[k]:.4f} Hz", "t (s)", "x (mm)", curves))
    return CaseResult(case, checks, panels, config=cfg)
