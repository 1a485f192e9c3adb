"""Benchmark: verdicts and speed of the cycle evaluator on random designs, against long time-stepping.

N designs are drawn uniformly inside a design space (``benchmarks/design_space_<space>.yaml``, the
design-space schema of ``flpee_opt.design``; every design is checked with the engine file's own rules by
``DesignSpace.check``, no ``--set`` strings).  For every design:

* truth: ``Simulator(engine, p).run(until_periodic=True, max_cycles=--truth-cycles)`` from the engine's
  initial state: 'periodic' -> cycle; 'no_cycle' or 'stopped' (a physical limit) -> no cycle;
  'not_converged' -> ambiguous (counted separately); a simulator exception or a run beyond the
  wall-time limit -> no truth (counted separately).  The truths run first, in ``--jobs`` worker processes;
* evaluator: ONE ``CycleEvaluator(engine, space)`` evaluates all designs in sequence, in the main process
  after the truths (so its timings see a quiet machine): warm starts from the nearest solved design,
  cached simulators and collocation problems, early death detection;
* cold: ``periodic_steady_state(engine, p)`` with its default options (as ``flpee pss``), a fresh solver
  per design, also in sequence in the main process (``--no-cold`` skips it);
* a verdict is right if truth and verdict both say cycle (the evaluator: a stable cycle) with periods
  within 0.2 % and net powers within 1 %, or both say no cycle.  Anything else is wrong.

Printed: every case, then per method the rate of right verdicts, the median and total wall time, and
the ratio of the evaluator's total to the sum of the cold calls; for designs whose truth dies, the
median time of the evaluator's "no self-sustained cycle" verdicts.

Run:  python benchmarks/pss_random_designs.py --space u --n 50 --seed 0 --jobs 2
      python benchmarks/pss_random_designs.py --space w --n 30 --seed 0 --jobs 2
      python benchmarks/pss_random_designs.py --space u_cold --n 12 --seed 0 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _common import code_version, time_limit  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
PERIOD_TOL = 2e-3
POWER_TOL = 1e-2

_STATE: dict[str, Any] = {}  # engine and space of this process (built once, inherited by forked workers)


def _setup(space_file: Path) -> None:
    from flpee_opt.design import space_from_file

    engine, space, raw = space_from_file(space_file)
    _STATE.update(engine=engine, space=space, raw=raw)


def _short(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def truth_case(args: tuple[int, dict[str, float], int, float]) -> dict[str, Any]:
    """Long time-stepping of one design (runs in a worker)."""
    from flpee_opt.simulate import Simulator
    from flpee_opt.summary import cycle_summary

    index, design, truth_cycles, limit_s = args
    engine, space = _STATE["engine"], _STATE["space"]
    case: dict[str, Any] = {"index": index}
    check = space.check(design)
    if not check.valid:
        return {**case, "truth": "invalid", "truth_message": check.message, "truth_wall": 0.0}
    t0 = time.perf_counter()
    try:
        with time_limit(limit_s):
            res = Simulator(engine, check.p).run(until_periodic=True, max_cycles=truth_cycles)
        case.update(truth_status=res.status, truth_message=res.message, truth_cycles=res.cycles,
                    truth={"periodic": "cycle", "no_cycle": "no_cycle", "stopped": "no_cycle"}.get(res.status,
                                                                                                  "ambiguous"))
        if res.status == "periodic":
            s = cycle_summary(res)
            case.update(truth_period=s["period_s"], truth_power=s["net_power_w"],
                        truth_stroke=min(c["stroke_m"] for c in s["columns"].values()))
    except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
        case.update(truth="error", truth_status="error", truth_message=_short(f"{type(exc).__name__}: {exc}"))
    case["truth_wall"] = time.perf_counter() - t0
    return case


def judge(truth: dict[str, Any], verdict: str, period: float | None, power: float | None) -> tuple[bool | None, Any, Any]:
    """(right, period error, power error); right is None when the truth is not usable."""
    kind = truth["truth"]
    if kind in ("ambiguous", "error", "invalid"):
        return None, None, None
    if kind == "cycle" and verdict == "cycle":
        pe = (period - truth["truth_period"]) / truth["truth_period"]
        we = (power - truth["truth_power"]) / max(abs(truth["truth_power"]), 1e-12)
        return abs(pe) <= PERIOD_TOL and abs(we) <= POWER_TOL, pe, we
    return kind == "no_cycle" and verdict == "no_cycle", None, None


def evaluator_verdict(verdict: str) -> str:
    """The evaluator's verdict in the truth's terms: only a stable cycle is one the engine runs on."""
    return {"stable_cycle": "cycle", "no_cycle": "no_cycle"}.get(verdict, verdict)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--space", default="u", help="u, w, u_cold (benchmarks/design_space_<space>.yaml) or a path")
    ap.add_argument("--n", type=int, default=50, help="number of random designs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--truth-cycles", type=int, default=600, help="max_cycles of the time-stepping truth")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes for the truths")
    ap.add_argument("--time-limit", type=float, default=600.0, help="wall-time limit of one run (s)")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold periodic_steady_state calls")
    ap.add_argument("--truth-cache", type=Path, default=None,
                    help="JSON file of truths by engine and design, read and extended (the truths depend only on "
                         "the model: delete the file when the physics changes)")
    args = ap.parse_args(argv)

    space_file = Path(args.space)
    if not space_file.exists():
        space_file = ROOT / "benchmarks" / f"design_space_{args.space}.yaml"
    _setup(space_file)
    engine, space, raw = _STATE["engine"], _STATE["space"], _STATE["raw"]
    designs = space.sample(args.n, args.seed) + [space.complete(d) for d in raw.get("extra_designs", [])]

    import flpee_opt.periodic  # noqa: F401  (imported before the workers fork)
    from flpee_opt.design import CycleEvaluator
    from flpee_opt.periodic import periodic_steady_state

    print(f"Random designs of {engine.config.name} ({space_file.name}): n = {args.n} (+{len(designs) - args.n} "
          f"listed), seed = {args.seed}")
    print(f"code: {code_version()}")
    for v in space.variables:
        print(f"  {v.name:<26} {v.lower:.6g} .. {v.upper:.6g} {v.unit}  -> {', '.join(v.paths)}")
    print(f"truth: time-stepping until periodic, max {args.truth_cycles} cycles ({args.jobs} worker(s)); right: "
          f"both cycle with period within {PERIOD_TOL * 100:g} % and net power within {POWER_TOL * 100:g} %, or both "
          "no cycle", flush=True)

    # ---- truths (in parallel) ------------------------------------------------------------------------
    t_start = time.perf_counter()
    cache: dict[str, Any] = {}
    if args.truth_cache is not None and args.truth_cache.exists():
        cache = json.loads(args.truth_cache.read_text())

    def key(design: dict[str, float]) -> str:
        return f"{engine.config.name}|{args.truth_cycles}|" + ",".join(f"{k}={v:.12g}" for k, v in sorted(design.items()))

    todo = [(i, d, args.truth_cycles, args.time_limit) for i, d in enumerate(designs) if key(d) not in cache]
    if args.jobs > 1 and len(todo) > 1:
        with mp.get_context("fork").Pool(args.jobs) as pool:
            computed = list(pool.imap(truth_case, todo))
    else:
        computed = [truth_case(t) for t in todo]
    for (_, d, _, _), case in zip(todo, computed, strict=True):
        cache[key(d)] = case
    truths = [{**cache[key(d)], "index": i} for i, d in enumerate(designs)]
    if args.truth_cache is not None:
        args.truth_cache.write_text(json.dumps(cache, indent=1))
    print(f"{len(todo)} truths computed, {len(designs) - len(todo)} from the cache", flush=True)
    print(f"truths: {time.perf_counter() - t_start:.0f} s", flush=True)

    # ---- the evaluator, all designs in sequence in one process --------------------------------------------
    evaluator = CycleEvaluator(engine, space)
    evals = []
    for design in designs:
        with time_limit(args.time_limit):
            evals.append(evaluator.evaluate(design))
    # ---- cold periodic_steady_state per design ----------------------------------------------------------
    colds: list[dict[str, Any] | None] = []
    for design in designs:
        if args.no_cold:
            colds.append(None)
            continue
        check = space.check(design)
        if not check.valid:
            colds.append({"verdict": "invalid", "wall": 0.0, "message": check.message})
            continue
        t0 = time.perf_counter()
        try:
            with time_limit(args.time_limit):
                r = periodic_steady_state(engine, check.p)
            s = r.summary() if r.verdict == "cycle" else {}
            verdict = r.verdict if r.verdict != "cycle" or r.stable is not False else "unstable_cycle"
            colds.append({"verdict": verdict, "message": r.message, "period": s.get("period_s"),
                          "power": s.get("net_power_w"), "wall": time.perf_counter() - t0,
                          "fallback": "fallback_s" in r.timings})
        except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
            colds.append({"verdict": "error", "message": _short(f"{type(exc).__name__}: {exc}"),
                          "wall": time.perf_counter() - t0})

    # ---- report ------------------------------------------------------------------------------------------
    rows = []
    for i, (design, truth, m, cold) in enumerate(zip(designs, truths, evals, colds, strict=True)):
        right, pe, we = judge(truth, evaluator_verdict(m.verdict), m.period_s, m.net_power_w)
        row = {"index": i, "truth": truth, "metrics": m, "right": right, "pe": pe, "we": we, "cold": cold}
        if cold is not None:
            row["cold_right"] = judge(truth, cold["verdict"], cold.get("period"), cold.get("power"))[0]
        rows.append(row)
        mark = {True: "RIGHT", False: "WRONG", None: "not judged"}[right]
        print(f"#{i:02d} {mark}: {space.describe(design)}")
        line = f"    truth {truth['truth']} ({truth.get('truth_message', '')}; {truth.get('truth_wall', 0):.1f} s)"
        if truth.get("truth_period"):
            line += (f": period {truth['truth_period'] * 1e3:.4f} ms, net power {truth['truth_power']:.4f} W, "
                     f"stroke {truth['truth_stroke'] * 1e3:.1f} mm")
        print(line)
        line = (f"    evaluator {m.verdict} ({_short(m.message, 200)}; {m.wall_time_s:.2f} s"
                f"{', warm start' if m.warm_start else ''})")
        if m.period_s:
            line += f": period {m.period_s * 1e3:.4f} ms, net power {m.net_power_w:.4f} W, rho {m.spectral_radius:.4f}"
        print(line)
        if pe is not None:
            print(f"    period error {pe * 100:+.4f} %, net power error {we * 100:+.4f} %")
        if cold is not None:
            print(f"    cold PSS {cold['verdict']} ({cold['wall']:.2f} s{', fallback' if cold.get('fallback') else ''})")
    judged = [r for r in rows if r["right"] is not None]
    right = [r for r in judged if r["right"]]
    times = np.array([r["metrics"].wall_time_s for r in rows])
    print()
    print(f"truth counts: " + ", ".join(f"{k}: {sum(1 for r in rows if r['truth']['truth'] == k)}"
                                        for k in ("cycle", "no_cycle", "ambiguous", "error", "invalid")))
    print(f"evaluator verdicts: " + ", ".join(f"{k}: {sum(1 for r in rows if r['metrics'].verdict == k)}"
                                             for k in ("stable_cycle", "unstable_cycle", "no_cycle",
                                                       "invalid_design", "solver_failed")))
    both = [r for r in judged if r["pe"] is not None]
    if both:
        pe = np.array([abs(r["pe"]) for r in both])
        we = np.array([abs(r["we"]) for r in both])
        print(f"both cycle: {len(both)}; |period error| max {pe.max() * 100:.4f} %, |net power error| max "
              f"{we.max() * 100:.4f} % (median {np.median(we) * 100:.4f} %)")
    print(f"warm starts: {sum(1 for r in rows if r['metrics'].warm_start)} of {len(rows)}")
    wrong = [r for r in judged if not r["right"]]
    print(f"wrong verdicts: {len(wrong)}" + "".join(f"\n  #{r['index']:02d}: truth {r['truth']['truth']}, evaluator "
                                                    f"{r['metrics'].verdict}: {_short(r['metrics'].message)}"
                                                    for r in wrong))
    print(f"EVALUATOR: right verdicts {len(right)}/{len(judged)} = {len(right) / max(len(judged), 1) * 100:.1f} %; "
          f"median evaluation {np.median(times):.3f} s, total {times.sum():.2f} s, max {times.max():.2f} s")
    dying = [r for r in rows if r["truth"]["truth"] == "no_cycle"]
    if dying:
        dt = np.array([r["metrics"].wall_time_s for r in dying])
        ok = sum(1 for r in dying if r["metrics"].verdict == "no_cycle")
        print(f"DYING designs (truth no cycle): {len(dying)}; evaluator 'no self-sustained cycle' on {ok}; median "
              f"{np.median(dt):.2f} s, max {dt.max():.2f} s")
    if not args.no_cold:
        cj = [r for r in rows if r.get("cold_right") is not None]
        cold_total = sum(r["cold"]["wall"] for r in rows)
        cold_times = np.array([r["cold"]["wall"] for r in rows])
        print(f"COLD periodic_steady_state: right verdicts {sum(1 for r in cj if r['cold_right'])}/{len(cj)}; "
              f"median {np.median(cold_times):.3f} s, total {cold_total:.2f} s, fallbacks "
              f"{sum(1 for r in rows if r['cold'].get('fallback'))}")
        print(f"RATIO evaluator total / sum of cold calls: {times.sum():.2f} / {cold_total:.2f} = "
              f"{times.sum() / cold_total:.3f} (target <= 1/3)")
    print(f"finished in {time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
