"""Benchmark: verdicts of ``periodic_steady_state`` on random U-engine designs against long time-stepping.

N designs are drawn uniformly inside the bounds of ``benchmarks/design_bounds.yaml`` (geometry, water
level, valve timing) and applied as ``load_model`` overrides, so that the engine file's validation runs.
For every design:

* truth: ``Simulator(engine).run(until_periodic=True, max_cycles=--truth-cycles)`` from the engine's
  initial state: 'periodic' -> cycle; 'no_cycle' or 'stopped' (a physical limit) -> no cycle;
  'not_converged' -> ambiguous (counted separately); a simulator exception or a run beyond the
  wall-time limit -> no truth (counted separately);
* verdict: ``periodic_steady_state(engine)`` with its default options;
* the verdict is right if both say cycle and the periods agree within 0.2 % and the net powers within
  1 %, or both say no cycle.  A 'failed' verdict or an exception of the solver is wrong.

Every case is printed (parameters, truth, verdict, figures, IPOPT status and messages of failures),
then the list of wrong verdicts and, last, the rate of right verdicts.

Run:  python benchmarks/pss_random_designs.py --n 50 --seed 0 [--jobs 2]
"""

from __future__ import annotations

import argparse
import math
import multiprocessing as mp
import sys
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from _common import code_version, time_limit  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
PERIOD_TOL = 2e-3
POWER_TOL = 1e-2
def load_bounds(path: Path) -> dict[str, Any]:
    data = yaml.safe_load(path.read_text())
    for entry in data["parameters"]:
        if not entry["low"] <= entry["high"]:
            raise ValueError(f"{path}: bound {entry['name']}: low > high")
    return data


def draw_designs(bounds: dict[str, Any], n: int, seed: int) -> list[dict[str, float]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        out.append({e["name"]: float(rng.uniform(e["low"], e["high"])) for e in bounds["parameters"]})
    return out


def overrides_of(bounds: dict[str, Any], design: dict[str, float]) -> list[str]:
    items = []
    for entry in bounds["parameters"]:
        for path in entry["paths"]:
            items.append(f"{path}={design[entry['name']]:.6g} {entry['unit']}")
    return items


def _short(text: str, limit: int = 400) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def run_case(args: tuple[int, dict[str, float], dict[str, Any], int, float]) -> dict[str, Any]:
    """Truth by time-stepping and verdict by periodic_steady_state for one design (runs in a worker)."""
    index, design, bounds, truth_cycles, limit_s = args
    from flpee_opt.config import load_model
    from flpee_opt.model import build_engine
    from flpee_opt.periodic import periodic_steady_state
    from flpee_opt.simulate import Simulator
    from flpee_opt.summary import cycle_summary

    case: dict[str, Any] = {"index": index, "design": design}
    try:
        engine = build_engine(load_model(ROOT / bounds["engine"], overrides_of(bounds, design)))
    except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
        case.update(truth="invalid", truth_message=_short(f"{type(exc).__name__}: {exc}"), verdict="invalid",
                    message="design rejected by the engine file's validation")
        return case

    # ---- truth: long time-stepping ---------------------------------------------------------------------
    t0 = time.perf_counter()
    try:
        with time_limit(limit_s):
            res = Simulator(engine).run(until_periodic=True, max_cycles=truth_cycles)
        case["truth_status"] = res.status
        case["truth_message"] = res.message
        case["truth_cycles"] = res.cycles
        case["truth"] = {"periodic": "cycle", "no_cycle": "no_cycle", "stopped": "no_cycle"}.get(
            res.status, "ambiguous")
        if res.status == "periodic":
            s = cycle_summary(res)
            case["truth_period"] = s["period_s"]
            case["truth_power"] = s["net_power_w"]
            case["truth_stroke"] = min((c["stroke_m"] for c in s["columns"].values()), default=None)
    except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
        case["truth"] = "error"
        case["truth_status"] = "error"
        case["truth_message"] = _short(f"{type(exc).__name__}: {exc}")
    case["truth_wall"] = time.perf_counter() - t0

    # ---- verdict: periodic_steady_state -----------------------------------------------------------------
    t0 = time.perf_counter()
    try:
        with time_limit(limit_s):
            r = periodic_steady_state(engine)
        case["verdict"] = r.verdict
        case["message"] = r.message
        case["timings"] = dict(r.timings)
        case["fallback"] = "fallback_s" in r.timings
        col = r.collocation
        if col is not None:
            case["solver"] = col.solver
            case["solver_status"] = col.status
            case["solver_iterations"] = col.iterations
            case["max_defect"] = col.max_defect
        if r.verdict == "cycle":
            s = r.summary()
            case["period"] = s["period_s"]
            case["power"] = s["net_power_w"]
            case["stroke"] = min((c["stroke_m"] for c in s["columns"].values()), default=None)
            case["spectral_radius"] = (s.get("stability") or {}).get("spectral_radius")
    except Exception as exc:  # noqa: BLE001  (reported as a result, never hidden)
        case["verdict"] = "error"
        case["message"] = _short(f"{type(exc).__name__}: {exc} | {traceback.format_exc().splitlines()[-3]}")
    case["pss_wall"] = time.perf_counter() - t0
    judge(case)
    return case


def judge(case: dict[str, Any]) -> None:
    truth, verdict = case["truth"], case["verdict"]
    case["period_error"] = case["power_error"] = None
    if truth in ("ambiguous", "error", "invalid"):
        case["right"] = None
        return
    if truth == "cycle" and verdict == "cycle":
        case["period_error"] = (case["period"] - case["truth_period"]) / case["truth_period"]
        case["power_error"] = (case["power"] - case["truth_power"]) / max(abs(case["truth_power"]), 1e-12)
        case["right"] = abs(case["period_error"]) <= PERIOD_TOL and abs(case["power_error"]) <= POWER_TOL
    else:
        case["right"] = truth == "no_cycle" and verdict == "no_cycle"


def describe_design(bounds: dict[str, Any], design: dict[str, float]) -> str:
    return ", ".join(f"{e['name']}={design[e['name']]:.4g} {e['unit']}" for e in bounds["parameters"])


def case_lines(case: dict[str, Any], bounds: dict[str, Any]) -> list[str]:
    mark = {True: "RIGHT", False: "WRONG", None: "not judged"}[case.get("right")]
    lines = [f"#{case['index']:02d} {mark}: {describe_design(bounds, case['design'])}"]
    truth = f"truth {case['truth']} ({case.get('truth_status')}; {case.get('truth_message', '')}"
    truth += f"; {case.get('truth_wall', 0):.1f} s)"
    if case.get("truth_period"):
        truth += (f": period {case['truth_period'] * 1e3:.4f} ms, net power {case['truth_power']:.4f} W, "
                  f"stroke {case['truth_stroke'] * 1e3:.1f} mm")
    lines.append("    " + truth)
    pss = f"PSS   {case['verdict']} ({case.get('message', '')}; {case.get('pss_wall', 0):.1f} s"
    if case.get("fallback"):
        pss += "; time-stepping fallback used"
    if case.get("timings"):
        pss += "; " + " ".join(f"{k.removesuffix('_s')} {v:.1f}" for k, v in case["timings"].items())
    pss += ")"
    if case.get("period"):
        rho = case.get("spectral_radius")
        pss += (f": period {case['period'] * 1e3:.4f} ms, net power {case['power']:.4f} W, "
                f"stroke {case['stroke'] * 1e3:.1f} mm, spectral radius {rho:.4f}" if rho is not None else
                f": period {case['period'] * 1e3:.4f} ms, net power {case['power']:.4f} W")
    lines.append("    " + pss)
    if case["verdict"] not in ("cycle", "no_cycle") and "solver_status" in case:
        lines.append(f"    {case['solver']} status {case['solver_status']} after {case['solver_iterations']} iterations, "
                     f"max defect {case['max_defect']:.2e}")
    if case.get("period_error") is not None:
        lines.append(f"    period error {case['period_error'] * 100:+.4f} % (tol {PERIOD_TOL * 100:g} %), "
                     f"net power error {case['power_error'] * 100:+.4f} % (tol {POWER_TOL * 100:g} %)")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50, help="number of random designs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--bounds", default=str(ROOT / "benchmarks" / "design_bounds.yaml"))
    ap.add_argument("--truth-cycles", type=int, default=600, help="max_cycles of the time-stepping truth")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (cases in parallel)")
    ap.add_argument("--time-limit", type=float, default=600.0, help="wall-time limit of one run (s)")
    args = ap.parse_args(argv)

    bounds = load_bounds(Path(args.bounds))
    designs = draw_designs(bounds, args.n, args.seed)
    import flpee_opt.periodic  # noqa: F401  (imported before the workers fork: one code version for all)

    print(f"Random designs of {bounds['engine']}: n = {args.n}, seed = {args.seed}, bounds {args.bounds}")
    print(f"code: {code_version()}")
    for e in bounds["parameters"]:
        print(f"  {e['name']:<22} {e['low']:g} .. {e['high']:g} {e['unit']}  -> {', '.join(e['paths'])}")
    print(f"truth: time-stepping until periodic, max {args.truth_cycles} cycles; right verdict: both cycle with "
          f"period within {PERIOD_TOL * 100:g} % and net power within {POWER_TOL * 100:g} %, or both no cycle")
    print(f"{args.jobs} worker process(es); every case is printed when it finishes", flush=True)
    print()

    tasks = [(i, d, bounds, args.truth_cycles, args.time_limit) for i, d in enumerate(designs)]
    t_start = time.perf_counter()
    cases: list[dict[str, Any]] = []

    def report(case: dict[str, Any]) -> None:
        cases.append(case)
        elapsed = time.perf_counter() - t_start
        print(f"[{len(cases)}/{args.n}, {elapsed:.0f} s]", *case_lines(case, bounds), sep="\n", flush=True)

    if args.jobs > 1:
        with mp.get_context("fork").Pool(args.jobs) as pool:
            for case in pool.imap_unordered(run_case, tasks):
                report(case)
    else:
        for task in tasks:
            report(run_case(task))
    cases.sort(key=lambda c: c["index"])
    total = time.perf_counter() - t_start

    judged = [c for c in cases if c["right"] is not None]
    right = [c for c in judged if c["right"]]
    wrong = [c for c in judged if not c["right"]]
    ambiguous = [c for c in cases if c["truth"] == "ambiguous"]
    no_truth = [c for c in cases if c["truth"] in ("error", "invalid")]
    print()
    print(f"Finished {len(cases)} designs in {total:.0f} s "
          f"(truth {sum(c.get('truth_wall', 0) for c in cases):.0f} s, PSS {sum(c.get('pss_wall', 0) for c in cases):.0f} s "
          "of worker time)")
    both = [c for c in judged if c["period_error"] is not None]
    if both:
        pe = np.array([abs(c["period_error"]) for c in both])
        we = np.array([abs(c["power_error"]) for c in both])
        print(f"both cycle: {len(both)}; |period error| max {pe.max() * 100:.4f} %, median {np.median(pe) * 100:.4f} %; "
              f"|net power error| max {we.max() * 100:.4f} %, median {np.median(we) * 100:.4f} %")
    counts: dict[tuple[str, str], int] = {}
    for c in cases:
        counts[(c["truth"], c["verdict"])] = counts.get((c["truth"], c["verdict"]), 0) + 1
    print("truth -> verdict counts: " + "; ".join(f"{t} -> {v}: {k}" for (t, v), k in sorted(counts.items())))
    print(f"fallback (time-stepping inside PSS) used in {sum(1 for c in cases if c.get('fallback'))} case(s)")
    if ambiguous:
        print(f"ambiguous truth (not periodic after {args.truth_cycles} cycles), not judged: "
              + ", ".join(f"#{c['index']:02d} (PSS {c['verdict']})" for c in ambiguous))
    if no_truth:
        print("no truth (simulator error / time limit / invalid design), not judged:")
        for c in no_truth:
            print(f"  #{c['index']:02d}: {c.get('truth_message')} (PSS {c['verdict']}: {c.get('message')})")
    print(f"wrong verdicts: {len(wrong)}")
    for c in wrong:
        for line in case_lines(c, bounds):
            print("  " + line)
    rate = len(right) / len(judged) if judged else math.nan
    print(f"RATE OF RIGHT VERDICTS: {len(right)}/{len(judged)} = {rate * 100:.1f} % "
          f"(of {len(cases)} designs; {len(ambiguous)} ambiguous and {len(no_truth)} without truth not judged)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
