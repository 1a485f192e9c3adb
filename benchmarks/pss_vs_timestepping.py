"""Benchmark: periodic steady state by collocation against honest time-stepping.

For each engine (default: the shipped ``u_engine`` and ``w_engine``), in one run:

(a) wall time of ``periodic_steady_state(engine)`` with the default options (initialisation by the
    RRE-accelerated warm-up included, Floquet multipliers from the collocation equations), its timings
    breakdown, and the wall time with the Floquet multipliers switched off
    (``PSSOptions(floquet=False)``);
(b) wall time of time-stepping from the engine's initial state until the full scaled state at the
    Poincare section matches the collocation cycle's start state to 1e-4
    (max |x_section - x_cycle| / max(max |x_cycle|, 1)).  The simulator (``Simulator.run`` with
    ``until_periodic=True``) records ``time.perf_counter()`` in its ``progress`` callback at every
    section; the first matching section gives the elapsed wall time (the construction of the
    ``Simulator`` -- its CVODES integrators -- is included, as ``periodic_steady_state`` builds its own).
    If the simulator stops on its own periodicity test before the match, it is continued from its
    final state and modes with a 10x tighter tolerance (the wall time keeps running).

(b') for information, the same time-stepping with the PSS warm-up's lean simulator
    (``pss.warmup_simulator``: rtol 1e-5, no bookkeeping integrals -- so without the power and
    efficiency figures a user runs time-stepping for);

(c) a continuation step, as in a sweep or a design study: the heater wall temperature is raised by
    ``--step-kelvin`` (default 2 K); the collocation is warm-started from the previous cycle
    (``pss.resolve``, no new warm-up or NLP build, Floquet included) and time-stepping starts from the
    previous cycle's state and runs until it matches the new cycle to 1e-4.

Printed with the ratio: the cycles time-stepping needed (``cycles_to_match``) and the cycles the PSS
warm-up simulated (``warmup_cycles``, with the lean warm-up simulator of ``pss.warmup_simulator``: no
bookkeeping integrals, rtol 1e-6), with the warm-up's share of the PSS time.

The engine is built once per engine, outside the timings.  Every timing is repeated ``--repeat``
times (default 3; the machine may be shared) and the minimum is reported.  Each run is guarded by a
wall-time limit (``--time-limit``): a run that exceeds it is reported as such, never hidden.

Run:  python benchmarks/pss_vs_timestepping.py [--engines u_engine w_engine] [--repeat 3]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from _common import TimeLimit, code_version, time_limit  # benchmarks/ is on sys.path when run as a script

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.periodic import PSSOptions, periodic_steady_state
from flpee_opt.periodic.pss import resolve, warmup_simulator
from flpee_opt.simulate import Simulator

ROOT = Path(__file__).resolve().parents[1]
MATCH_TOLERANCE = 1e-4
def distance(x: np.ndarray, ref: np.ndarray) -> float:
    """Max abs difference of scaled states, relative to max(max |ref|, 1)."""
    return float(np.max(np.abs(np.asarray(x) - ref)) / max(float(np.max(np.abs(ref))), 1.0))


@dataclass
class SteppingRun:
    wall_to_match_s: float | None  # None: never matched
    cycles_to_match: int | None
    simulated_time_to_match_s: float | None
    own_stop_wall_s: float | None  # wall time until the simulator's own periodicity test stopped it
    own_stop_cycles: int | None
    own_stop_distance: float | None  # distance to the collocation start state at that stop
    best_distance: float
    statuses: list[str] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    error: str | None = None


def fastest_match(runs: list[SteppingRun]) -> SteppingRun | None:
    """The run that matched the cycle in the least wall time (None if none matched)."""
    return min((s for s in runs if s.wall_to_match_s is not None), key=lambda s: s.wall_to_match_s, default=None)


def time_stepping(engine, ref: np.ndarray, max_cycles: int, limit_s: float, p: np.ndarray | None = None,
                  x_start: np.ndarray | None = None, u_start: np.ndarray | None = None,
                  lean: bool = False) -> SteppingRun:
    """Honest time-stepping from the initial state (or ``x_start``, ``u_start``) until the section state
    matches ``ref``; ``lean``: with the PSS warm-up's simulator (``pss.warmup_simulator``) instead of the
    engine's own."""
    stamps: list[float] = []
    sections: list[tuple[float, np.ndarray]] = []
    t_offset = 0.0
    statuses, messages = [], []
    own_stop = None
    error = None
    t0 = time.perf_counter()
    try:
        with time_limit(limit_s):
            sim = warmup_simulator(engine, engine.p_values if p is None else p, PSSOptions()) if lean \
                else Simulator(engine, p)
            x0, u0 = x_start, u_start
            tol = None
            while True:
                n_before = len(stamps)
                partial: list[tuple[float, np.ndarray]] = []

                def progress(n, t, estimate):
                    stamps.append(time.perf_counter())

                def observer(record, partial=partial):
                    # the run's sections as they happen, so that they survive a run interrupted by the
                    # wall-time limit
                    if record.kind == "section":
                        partial.append((record.time, record.x))

                remaining = max_cycles - max(len(sections) - 1, 0)
                try:
                    res = sim.run(until_periodic=True, max_cycles=max(remaining, 2), x0=x0, u0=u0, tolerance=tol,
                                  progress=progress, observer=observer)
                except BaseException:
                    sections.extend((t_offset + t, x) for t, x in partial)
                    del stamps[n_before + len(partial):]
                    raise
                statuses.append(res.status)
                messages.append(res.message)
                new = [(t_offset + t, x) for t, x, _ in res.sections]
                if sections and res.sections and res.sections[0][0] < 1e-9:
                    # a continued run started on the section: that section is already recorded
                    new = new[1:]
                    del stamps[n_before]
                sections.extend(new)
                t_offset += res.t_final
                if own_stop is None and res.status == "periodic":
                    own_stop = (stamps[-1] - t0 if stamps else None, len(sections) - 1,
                                distance(sections[-1][1], ref))
                matched = any(distance(x, ref) <= MATCH_TOLERANCE for _, x in sections)
                if matched or res.status != "periodic" or len(sections) - 1 >= max_cycles:
                    break
                # stopped by its own periodicity test before matching: continue with a tighter tolerance
                x0, u0 = res.x_final, res.u_final
                tol = (tol or engine.config.simulation.periodic_tolerance) / 10.0
    except TimeLimit as exc:
        error = str(exc)
    except Exception as exc:  # noqa: BLE001  (a simulator failure is a result of the benchmark)
        error = f"{type(exc).__name__}: {exc}"
    dists = [distance(x, ref) for _, x in sections]
    first = next((j for j, d in enumerate(dists) if d <= MATCH_TOLERANCE), None)
    return SteppingRun(
        wall_to_match_s=None if first is None else stamps[first] - t0,
        cycles_to_match=first,
        simulated_time_to_match_s=None if first is None else sections[first][0],
        own_stop_wall_s=own_stop[0] if own_stop else None,
        own_stop_cycles=own_stop[1] if own_stop else None,
        own_stop_distance=own_stop[2] if own_stop else None,
        best_distance=min(dists) if dists else math.inf,
        statuses=statuses, messages=messages, error=error)


def timed_pss(engine, options: PSSOptions | None, limit_s: float):
    t0 = time.perf_counter()
    try:
        with time_limit(limit_s):
            result = periodic_steady_state(engine, options=options)
    except TimeLimit as exc:
        return None, time.perf_counter() - t0, str(exc)
    except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
        return None, time.perf_counter() - t0, f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
    return result, time.perf_counter() - t0, None


def continuation(engine, previous, args) -> tuple[float | None, float | None, int | None] | None:
    """(c): warm-started collocation vs time-stepping from the previous cycle, after a heater step."""
    if previous is None or previous.verdict != "cycle":
        return None
    path = "chambers.heater.wall.temperature"
    p_new = engine.with_params({path: engine.param_value(path, previous.p) + args.step_kelvin})
    walls, result = [], None
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        result = resolve(previous, p_new, PSSOptions())
        walls.append(time.perf_counter() - t0)
    if result is None or result.verdict != "cycle":
        print(f"  continuation: warm start failed ({getattr(result, 'message', 'left its schedule')}); skipped")
        return None
    print(f"  continuation +{args.step_kelvin:g} K: warm-started collocation {min(walls):.3f} s, {result.collocation.solver} "
          f"{result.collocation.status} in {result.collocation.iterations} iterations, period "
          f"{result.collocation.period * 1e3:.4f} ms (was {previous.collocation.period * 1e3:.4f} ms)", flush=True)
    runs = [time_stepping(engine, result.collocation.x0, args.max_cycles, args.time_limit, p=p_new,
                          x_start=previous.collocation.x0, u_start=previous.collocation.u[0])
            for _ in range(args.repeat)]
    best = fastest_match(runs)
    print(f"  continuation: time-stepping from the previous cycle {fmt(best.wall_to_match_s if best else None, '.2f')} s,"
          f" {fmt(best.cycles_to_match if best else None, 'd')} cycles to match", flush=True)
    return min(walls), best.wall_to_match_s if best else None, best.cycles_to_match if best else None


def fmt(value: float | None, spec: str = ".2f", unit: str = "") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        width = "".join(ch for ch in spec.split(".")[0] if ch.isdigit())
        return "-".rjust(int(width) if width else 1) + (" " * len(unit) if width else "")
    return f"{value:{spec}}{unit}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--engines", nargs="+", default=["u_engine", "w_engine"],
                    help="engine files: names in models/ or paths (default: u_engine w_engine)")
    ap.add_argument("--repeat", type=int, default=3, help="repetitions of every timing; the minimum is kept")
    ap.add_argument("--max-cycles", type=int, default=5000, help="cycle limit of the time-stepping")
    ap.add_argument("--time-limit", type=float, default=900.0, help="wall-time limit of one run (s)")
    ap.add_argument("--step-kelvin", type=float, default=2.0, help="heater temperature step of the continuation")
    args = ap.parse_args(argv)

    print("PSS (collocation) vs time-stepping benchmark")
    print(f"  code: {code_version()}")
    print(f"  match criterion: max|x_section - x_cycle| / max(max|x_cycle|, 1) <= {MATCH_TOLERANCE:g} "
          "(scaled states, full state)")
    print(f"  every timing repeated {args.repeat}x, minimum reported; the engine is built once per engine, "
          "outside the timings;")
    print("  time-stepping time includes the Simulator construction and stops at the first matching section")
    print()
    rows = []
    for name in args.engines:
        path = Path(name) if name.endswith((".yaml", ".yml")) else ROOT / "models" / f"{name}.yaml"
        t0 = time.perf_counter()
        engine = build_engine(load_model(path))
        build_s = time.perf_counter() - t0
        print(f"== {engine.config.name} ({path.relative_to(ROOT) if path.is_relative_to(ROOT) else path}); "
              f"engine built in {build_s:.3f} s (not timed below)", flush=True)

        full, fast, steps, lean_steps = [], [], [], []
        for rep in range(args.repeat):
            r, wall, err = timed_pss(engine, None, args.time_limit)
            full.append((wall, r, err))
            print(f"  [{rep + 1}] PSS default        {wall:8.2f} s  "
                  f"{r.verdict + ': ' + r.message if r else 'ERROR: ' + err}", flush=True)
            r2, wall2, err2 = timed_pss(engine, PSSOptions(floquet=False), args.time_limit)
            fast.append((wall2, r2, err2))
            print(f"  [{rep + 1}] PSS no Floquet     {wall2:8.2f} s  "
                  f"{r2.verdict + ': ' + r2.message if r2 else 'ERROR: ' + err2}", flush=True)
            ok = [x for x in full if x[1] is not None and x[1].verdict == "cycle"]
            if not ok:
                print("  no collocation cycle: no reference state for the time-stepping", flush=True)
                continue
            ref = ok[0][1].collocation.x0
            s = time_stepping(engine, ref, args.max_cycles, args.time_limit)
            steps.append(s)
            print(f"  [{rep + 1}] time-stepping      {fmt(s.wall_to_match_s, '8.2f')} s  to match after "
                  f"{fmt(s.cycles_to_match, 'd')} cycles ({fmt(s.simulated_time_to_match_s, '.1f')} s simulated); "
                  f"best distance {s.best_distance:.2e}; runs: {' | '.join(s.messages)}"
                  f"{'; ERROR: ' + s.error if s.error else ''}", flush=True)
            s = time_stepping(engine, ref, args.max_cycles, args.time_limit, lean=True)
            lean_steps.append(s)
            print(f"  [{rep + 1}] lean time-stepping {fmt(s.wall_to_match_s, '8.2f')} s  to match after "
                  f"{fmt(s.cycles_to_match, 'd')} cycles (the PSS warm-up's simulator; best distance "
                  f"{s.best_distance:.2e}){'; ERROR: ' + s.error if s.error else ''}", flush=True)

        best_lean = fastest_match(lean_steps)
        best_full = min((x for x in full if x[1] is not None), key=lambda x: x[0], default=None)
        best_fast = min((x for x in fast if x[1] is not None), key=lambda x: x[0], default=None)
        best_step = fastest_match(steps)
        cont = continuation(engine, best_full[1] if best_full else None, args) if best_full else None
        rows.append((engine.config.name, build_s, best_full, best_fast, best_step, steps, cont, best_lean))

        if best_full is not None:
            res = best_full[1]
            summ = res.summary()
            print(f"  PSS default (fastest run): verdict {res.verdict}; {res.message}")
            print("    timings breakdown: " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items())
                  + f" (sum {sum(res.timings.values()):.2f} s; wall {best_full[0]:.2f} s); "
                  f"warm-up cycles {res.warmup_cycles}")
            if summ.get("period_s"):
                strokes = ", ".join(f"{c} {v['stroke_m'] * 1e3:.1f} mm" for c, v in summ["columns"].items())
                stab = summ.get("stability", {})
                sh = summ["solver"].get("shooting", {})
                print(f"    period {summ['period_s'] * 1e3:.4f} ms, net power {summ['net_power_w']:.4f} W, "
                      f"stroke {strokes}, spectral radius {fmt(stab.get('spectral_radius'), '.4f')}, "
                      f"shooting vs collocation max state difference {fmt(sh.get('max_state_difference'), '.1e')}")
        if best_fast is not None:
            res = best_fast[1]
            print("  PSS no Floquet (fastest run): timings " + ", ".join(f"{k} {v:.2f}" for k, v in res.timings.items())
                  + f"; wall {best_fast[0]:.2f} s")
            if best_full is not None and res.collocation is not None and best_full[1].collocation is not None:
                print(f"    same cycle as the default run: start-state distance "
                      f"{distance(res.collocation.x0, best_full[1].collocation.x0):.1e}")
        for s in steps[:1]:
            if s.own_stop_wall_s is not None:
                print(f"  time-stepping's own periodicity test (tolerance "
                      f"{engine.config.simulation.periodic_tolerance:g}) stopped it after {s.own_stop_cycles} cycles, "
                      f"{s.own_stop_wall_s:.2f} s wall, at distance {s.own_stop_distance:.2e} from the cycle start")
        print(flush=True)

    print("Summary (minimum over repetitions, wall seconds)")
    head = (f"{'engine':<10} {'build':>7} {'PSS':>8} {'PSS-noFl':>9} {'stepping':>9} {'cycles':>7} {'sim. time':>10} "
            f"{'lean-step':>10}")
    print(head)
    print("-" * len(head))
    for name, build_s, bf, bq, bs, _, _, bl in rows:
        print(f"{name:<10} {build_s:7.3f} {fmt(bf[0] if bf else None, '8.2f')} {fmt(bq[0] if bq else None, '9.2f')} "
              f"{fmt(bs.wall_to_match_s if bs else None, '9.2f')} {fmt(bs.cycles_to_match if bs else None, '7d')} "
              f"{fmt(bs.simulated_time_to_match_s if bs else None, '9.1f', 's')} "
              f"{fmt(bl.wall_to_match_s if bl else None, '10.2f')}")
    print()
    print(f"Ratio time-stepping (to {MATCH_TOLERANCE:g}) / collocation PSS:")
    for name, _, bf, bq, bs, steps, cont, bl in rows:
        if cont is not None:
            wall_c, wall_s, cyc = cont
            ratio = f"{wall_s / wall_c:.1f}x" if wall_c and wall_s else "n/a"
            print(f"  {name} continuation step (+{args.step_kelvin:g} K heater): stepping {fmt(wall_s, '.2f')} s "
                  f"({fmt(cyc, 'd')} cycles) / warm-started collocation {fmt(wall_c, '.3f')} s = {ratio}")
        if bs is None or bf is None:
            why = "; ".join(s.error or f"never matched (best distance {s.best_distance:.2e})" for s in steps) \
                or "no reference cycle"
            print(f"  {name}: n/a ({why})")
            continue
        fast = f", {bs.wall_to_match_s / bq[0]:.2f}x vs PSS without Floquet" if bq else ""
        n_warm = bf[1].warmup_cycles
        share = bf[1].timings.get("warmup_s", 0.0) / bf[0]
        cycles = (f" (time-stepping: {bs.cycles_to_match} cycles; PSS: {n_warm} warm-up cycles of the lean "
                  f"simulator, {100 * share:.0f} % of its time)")
        print(f"  {name}: {bs.wall_to_match_s / bf[0]:.2f}x vs default PSS{fast}{cycles}")
        if bl is not None:
            print(f"  {name}: for information, lean time-stepping (the warm-up's simulator: rtol 1e-5, no bookkeeping "
                  f"integrals, so no power figures) {bl.wall_to_match_s:.2f} s, {bl.cycles_to_match} cycles: "
                  f"{bl.wall_to_match_s / bf[0]:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
