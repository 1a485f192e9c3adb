"""Benchmark: the gradient optimiser against Optuna (TPE and CMA-ES) on one design study, in one run.

The study (default ``studies/optimize_u_power.yaml``) is solved three ways on this machine, one after the
other in this process:

* gradient: ``flpee_opt.design.optimizer`` (the study's starts, SLSQP with the periodic cycle solved at
  every iterate and exact derivatives);
* TPE and CMA-ES (Optuna 300 trials each by default, seed 0, the baseline enqueued first): every trial is one
  ``CycleEvaluator.evaluate`` of a design drawn in the same design space; a trial's value is the objective
  if its cycle is stable and meets every constraint of the study, else 0 (worse than any running engine
  for a power objective); TPE also gets the constraints through Optuna's constraint API.

Printed: per method the best objective reached, the wall time and the number of cycle evaluations until
the best-so-far first came within 0.5 % of the gradient optimum (or 'never'), and the ratios
sampler / gradient of both.  The acceptance of the design-optimisation issue asks for the gradient
optimum >= the best of 300 TPE trials (less 0.2 %) and a ratio of at least 10 in wall time.

Run:  python benchmarks/design_gradient_vs_optuna.py [--study studies/optimize_u_power.yaml] [--trials 300]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
from _common import code_version  # benchmarks/ is on sys.path when run as a script

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from flpee_opt.design.evaluator import CycleEvaluator
from flpee_opt.design.optimizer import build_optimizer, load_optimization
from flpee_opt.design.study import metric_value


def _within(curve: list[tuple[float, int, float]], target: float, maximize: bool) -> tuple[float, int] | None:
    """(time, evaluations) at which the best-so-far first reached ``target``."""
    for t, n, best in curve:
        if (best >= target) if maximize else (best <= target):
            return t, n
    return None


def run_sampler(name: str, defn, space, engine, trials: int, seed: int) -> dict:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    objective, direction = defn.spec.objective.metric, defn.spec.objective.direction
    maximize = direction == "maximize"
    evaluator = CycleEvaluator(engine, space)
    bounds = defn.constraints

    def violation(metrics, p) -> float:
        if not metrics.feasible:
            return 1.0
        worst = 0.0
        for c in bounds:
            v = metric_value(metrics, c.metric, space, p)
            if v is None:
                return 1.0
            if c.lower is not None:
                worst = max(worst, (c.lower - v) / max(abs(c.lower), 1e-12))
            if c.upper is not None:
                worst = max(worst, (v - c.upper) / max(abs(c.upper), 1e-12))
        return worst

    curve: list[tuple[float, int, float]] = []
    best = -math.inf if maximize else math.inf
    t0 = time.perf_counter()

    def fn(trial):
        nonlocal best
        design = {v.name: trial.suggest_float(v.name, v.lower, v.upper, log=v.log) for v in space.variables}
        metrics = evaluator.evaluate(design)
        check = space.check(design)
        p = check.p if check.valid else None
        bad = violation(metrics, p) if p is not None else 1.0
        value = metric_value(metrics, objective, space, p) if bad <= 0 else None
        trial.set_constraint("feasibility", bad)  # <= 0: feasible (Optuna's constraint API)
        score = value if value is not None else 0.0
        if value is not None:
            best = max(best, value) if maximize else min(best, value)
        curve.append((time.perf_counter() - t0, trial.number + 1, best))
        return score

    if name == "tpe":
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=20, multivariate=True)
    else:
        sampler = optuna.samplers.CmaEsSampler(seed=seed)
    study = optuna.create_study(direction=direction, sampler=sampler)
    study.enqueue_trial(space.baseline)
    study.optimize(fn, n_trials=trials)
    return {"name": name, "best": best, "curve": curve, "wall_time_s": time.perf_counter() - t0}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", default=str(ROOT / "studies" / "optimize_u_power.yaml"))
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--samplers", default="tpe,cmaes")
    args = ap.parse_args()
    print(f"code {code_version()}  study {args.study}  trials {args.trials}")
    defn = load_optimization(args.study)
    optimizer = build_optimizer(defn)
    maximize = defn.spec.objective.direction == "maximize"
    t0 = time.perf_counter()
    result = optimizer.run(defn.spec.starts, seed=defn.spec.seed)
    grad_time = time.perf_counter() - t0
    if not result.design:
        print(f"gradient optimiser failed: {result.message}")
        return 1
    opt = result.objective_value
    target = opt * (1 - 5e-3) if maximize else opt * (1 + 5e-3)
    # the gradient's own curve: its history (every cycle solve), best feasible so far
    curve, best = [], -math.inf if maximize else math.inf
    for n, row in enumerate(result.history, start=1):
        value = row.get(defn.spec.objective.metric)
        if row.get("status") != "failed" and value is not None and row.get("violation", 1) <= 1e-6:
            best = max(best, value) if maximize else min(best, value)
        curve.append((row.get("elapsed_s", grad_time), n, best))
    g_reach = _within(curve, target, maximize) or (grad_time, len(result.history))
    print(f"\ngradient: optimum {opt:.6g} ({result.objective}), {result.cycle_solves} cycle solves, "
          f"{result.schedule_changes} schedule changes, {len(result.optima)} distinct optima, {grad_time:.1f} s; "
          f"within 0.5 % after {g_reach[0]:.1f} s and {g_reach[1]} cycle solves")
    print(f"  design: {optimizer.space.describe(result.design)}")
    rows = []
    for name in [s.strip() for s in args.samplers.split(",") if s.strip()]:
        out = run_sampler(name, defn, optimizer.space, optimizer.engine, args.trials, args.seed)
        reach = _within(out["curve"], target, maximize)
        rows.append((name, out, reach))
        print(f"{name}: best {out['best']:.6g} in {args.trials} trials, {out['wall_time_s']:.1f} s; within 0.5 %: "
              + (f"after {reach[0]:.1f} s and {reach[1]} trials" if reach else "never"))
    print("\nsummary (ratios sampler / gradient; 'never' counts the sampler's whole run as a lower bound):")
    print(f"{'method':8s} {'best':>10s} {'vs grad':>9s} {'t to 0.5%':>10s} {'ratio':>7s} {'evals':>6s} {'ratio':>7s}")
    print(f"{'gradient':8s} {opt:10.5g} {0.0:+9.2%} {g_reach[0]:10.1f} {1.0:7.1f} {g_reach[1]:6d} {1.0:7.1f}")
    for name, out, reach in rows:
        t, n_eval = reach if reach else (out["wall_time_s"], args.trials)
        bound = "" if reach else ">"
        print(f"{name:8s} {out['best']:10.5g} {(out['best'] - opt) / abs(opt):+9.2%} {bound + f'{t:.1f}':>10s} "
              f"{bound + f'{t / g_reach[0]:.1f}':>7s} {bound + str(n_eval):>6s} {bound + f'{n_eval / g_reach[1]:.1f}':>7s}")
    tpe = [r for r in rows if r[0] == "tpe"]
    if tpe:
        ok_best = opt >= tpe[0][1]["best"] * (1 - 2e-3) if maximize else opt <= tpe[0][1]["best"] * (1 + 2e-3)
        print(f"\ngradient optimum >= best of {args.trials} TPE trials (less 0.2 %): {ok_best}")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
