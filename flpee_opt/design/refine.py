"""Refinement of a sampled Pareto front by the gradient optimiser (``flpee study run --refine K``).

A sampler's front lies near, not on, the true front.  Each of K Pareto designs of a study (spread along
the front: the extremes and evenly in between, ordered by the first objective) is refined by the
epsilon-constraint method: the first objective is optimised with the gradient optimiser
(:mod:`flpee_opt.design.optimizer`, from that design) while every other objective is held at least at the
design's value (at most, for a minimised one), with the study's constraints that have exact derivatives
(the others, e.g. ``spectral_radius``, are covered by the optimiser's stability rule or reported as left
out).  The refined design therefore dominates or equals its sampled design.  Each refined design is
confirmed by time-stepping to a periodic cycle (the engine's own simulator): both objectives within
0.5 % of the optimiser's figures.

Written into the study folder: ``refined.csv`` (per refined design: the sampled and refined objectives,
the design, the time-stepping figures and their differences), ``refined_<i>.yaml`` overlays for
``--params``, ``refine.json`` with the hypervolume of the sampled front and of the front with the
refined designs (same reference point as ``hypervolume.csv``).
"""

from __future__ import annotations

import csv
import math
import time
from pathlib import Path
from typing import Any

import yaml

from ..results import write_json, write_text
from .figures import metric_problem
from .optimizer import Constraint, DesignOptimizer, OptimizerOptions
from .study_report import hypervolume, hypervolume_history, pareto_rows

TIME_STEPPING_FIGURES = ("net_power_w", "efficiency", "period_s")


def pick(front: list[dict[str, Any]], objective: str, k: int) -> list[dict[str, Any]]:
    """K designs spread along the front (sorted by ``objective``): both ends and evenly in between."""
    ordered = sorted(front, key=lambda r: float(r[f"objective.{objective}"]))
    if k >= len(ordered):
        return ordered
    if k == 1:
        return [ordered[-1]]
    idx = sorted({round(i * (len(ordered) - 1) / (k - 1)) for i in range(k)})
    return [ordered[i] for i in idx]


def refine_front(study, k: int, echo=print, verify: bool = True) -> dict[str, Any]:
    """Refine K designs of the front of ``study`` (a :class:`~flpee_opt.design.study.Study`, its trials in its
    storage; module docstring); the files go into ``study.out``; returns the summary."""
    from .study import build_space, load_trials
    from .study_report import trial_rows

    defn, out = study.defn, Path(study.out)
    t0 = time.perf_counter()
    engine, space = build_space(defn)
    names, directions = defn.objective_names, defn.directions
    rows = trial_rows(load_trials(study.storage(), defn.name))[0]
    front = pareto_rows(rows, names, directions)
    if not front:
        raise ValueError(f"{out}: no Pareto design to refine (run the study first)")
    first, others = names[0], names[1:]
    constraints, left_out = [], []
    for metric, lo, hi in defn.constraint_bounds:
        if metric_problem(metric, engine):
            left_out.append(metric)
        else:
            constraints.append(Constraint(metric, lo, hi))
    optimizer = DesignOptimizer(engine, space, first, directions[0], constraints, OptimizerOptions())
    refined = []
    for i, row in enumerate(pick(front, first, k)):
        design = {v.name: float(row[v.name]) for v in space.variables}
        eps = [Constraint(m, float(row[f"objective.{m}"]), None) if d == "maximize"
               else Constraint(m, None, float(row[f"objective.{m}"])) for m, d in zip(others, directions[1:],
                                                                                      strict=True)]
        optimizer.constraints = constraints + eps
        optimizer.metrics = list(dict.fromkeys([first] + [c.metric for c in optimizer.constraints]))
        result = optimizer.run([design])
        entry: dict[str, Any] = {"index": i, "trial": int(row["trial"]), "success": result.success,
                                 "message": result.message}
        for m in names:
            entry[f"sampled.{m}"] = float(row[f"objective.{m}"])
        if result.design:
            from .study import metric_value

            best = result.confirmed if result.confirmed is not None and result.confirmed.feasible else result.metrics
            for m in names:
                entry[f"refined.{m}"] = metric_value(best, m, space, result.parameters)
            entry.update({f"design.{n}": v for n, v in result.design.items()})
            if verify and result.parameters is not None:
                ts = optimizer.time_stepping_check(result.parameters, best, result.result)
                for m in names:
                    if m in TIME_STEPPING_FIGURES and ts.get(m) is not None and entry.get(f"refined.{m}"):
                        entry[f"time_stepping.{m}"] = ts[m]
                        entry[f"time_stepping_difference.{m}"] = (ts[m] - entry[f"refined.{m}"]) / abs(
                            entry[f"refined.{m}"])
                entry["time_stepping.min_clearance_m"] = ts.get("min_clearance_m")
                entry["time_stepping.converged"] = ts["converged"]
                entry["time_stepping.start"] = ts.get("start", ts.get("message"))
            figures = ", ".join(f"{m} = {entry[f'refined.{m}']:.6g}" for m in names if entry.get(f"refined.{m}"))
            body = {"parameters": space.overlay(result.design, result.metrics.period_s)}
            write_text(out / f"refined_{i}.yaml", f"# refined Pareto design {i} (from trial {entry['trial']}): "
                       f"{figures}\n" + yaml.safe_dump(body, sort_keys=False))
        refined.append(entry)
        echo(f"refined design {i} (trial {entry['trial']}): " + ", ".join(
            f"{m} {entry[f'sampled.{m}']:.5g} -> {entry.get(f'refined.{m}', float('nan')):.5g}" for m in names))
    # hypervolume of the sampled front and with the refined designs, from the reference point of
    # hypervolume.csv (dominated points add nothing to a hypervolume: no second front is needed)
    baseline = next((r for r in rows if r.get("baseline") and r.get("state") == "complete"), None)
    _, reference = hypervolume_history(rows, names, directions, baseline)
    sampled = [[float(r[f"objective.{m}"]) for m in names] for r in front]
    points = sampled + [[e[f"refined.{m}"] for m in names] for e in refined
                        if all(isinstance(e.get(f"refined.{m}"), float) and math.isfinite(e[f"refined.{m}"])
                               for m in names)]
    hv_before = hypervolume(sampled, reference, directions)
    hv_after = hypervolume(points, reference, directions)
    keys = list(dict.fromkeys(k for e in refined for k in e))
    with (out / "refined.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=keys)
        writer.writeheader()
        writer.writerows(refined)
    summary = {"k": k, "objective_refined": first, "held": others, "constraints": [c.metric for c in constraints],
               "constraints_left_out": left_out, "hypervolume_sampled": hv_before, "hypervolume_refined": hv_after,
               "reference_point": reference, "refined": refined, "wall_time_s": time.perf_counter() - t0}
    write_json(out / "refine.json", summary)
    echo(f"hypervolume: sampled front {hv_before:.6g}, with the {len(refined)} refined designs {hv_after:.6g} "
         f"({time.perf_counter() - t0:.1f} s)")
    return summary


__all__ = ["pick", "refine_front"]
