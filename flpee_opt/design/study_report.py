"""The report of a design study (``flpee study report DIR``, also written at the end of ``flpee study run``).

``trials.csv``      every trial: number, state, verdict, message, design variables, objectives, feasibility,
                    constraint values, every metric, method, iterations, wall time
``pareto.csv``      the feasible non-dominated trials (same columns)
``pareto.png``      the front of the first two objectives (one objective: its value per trial), infeasible
                    trials grey, the baseline marked
``design_<n>.yaml`` for the n-th Pareto design (in the order of ``pareto.csv``): an overlay of parameter paths to
                    SI values for ``flpee pss MODEL --params design_<n>.yaml``
``hypervolume.csv`` the hypervolume of the feasible trials so far after each finished trial (reference point:
                    the baseline's objectives, else the worst feasible values)
``study.json``      counts, objectives, the Pareto trials' numbers, the final hypervolume, parameter importances
                    (Optuna's default evaluator) per objective
"""

from __future__ import annotations

import csv
import io
import os
import re
from pathlib import Path
from typing import Any

import yaml

from ..results import write_json, write_text
from .space import design_overlay

STATE_NAMES = {"COMPLETE": "complete", "PRUNED": "pruned", "FAIL": "fail", "RUNNING": "running", "WAITING": "waiting"}


def trial_rows(study) -> tuple[list[dict[str, Any]], list[str], list[str]]:
    """One row per trial (all states), the objective metric names and the design variable names."""
    objectives = [o["metric"] for o in study.user_attrs.get("objectives", [])]
    variables = list(study.user_attrs.get("variables", {}))
    rows = []
    for t in study.get_trials(deepcopy=False):
        ua = t.user_attrs
        row: dict[str, Any] = {"trial": t.number, "state": STATE_NAMES.get(t.state.name, t.state.name.lower()),
                               "baseline": bool(ua.get("baseline", False)), "verdict": ua.get("verdict", ""),
                               "feasible": bool(ua.get("feasible", False)) and t.state.name == "COMPLETE"}
        for name in variables:
            row[name] = t.params.get(name)
        for i, metric in enumerate(objectives):
            row[f"objective.{metric}"] = t.values[i] if t.values is not None else None
        cons = ua.get("constraints") if t.state.name == "COMPLETE" else None
        row["constraints"] = ";".join(f"{c:.6g}" for c in cons) if cons else ""
        for key, value in (ua.get("metrics") or {}).items():
            if key not in ("verdict", "message", "method", "iterations", "wall_time_s"):
                row[key] = value
        row.update({"method": ua.get("method", ""), "iterations": ua.get("iterations"),
                    "wall_time_s": ua.get("wall_time_s"), "retry_of": ua.get("retry_of"),
                    "message": ua.get("message", ua.get("failed_reason", ""))})
        rows.append(row)
    return rows, objectives, variables


def pareto_rows(rows: list[dict[str, Any]], objectives: list[str], directions: list[str]) -> list[dict[str, Any]]:
    """The feasible rows that no other feasible row dominates (at least as good in every objective, better
    in one), sorted by the first objective, best first; duplicates of one point are kept once."""
    sign = [1.0 if d == "maximize" else -1.0 for d in directions]
    pts = [(r, [s * float(r[f"objective.{m}"]) for s, m in zip(sign, objectives, strict=True)])
           for r in rows if r["feasible"]]
    front, seen = [], set()
    for r, a in pts:
        dominated = any(all(bi >= ai for ai, bi in zip(a, b, strict=True)) and any(bi > ai for ai, bi in
                                                                                    zip(a, b, strict=True))
                        for _, b in pts)
        if not dominated and tuple(a) not in seen:
            seen.add(tuple(a))
            front.append((r, a))
    front.sort(key=lambda item: -item[1][0])
    return [r for r, _ in front]


def _csv(rows: list[dict[str, Any]]) -> str:
    columns: list[str] = []
    for r in rows:
        columns += [k for k in r if k not in columns]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for r in rows:
        writer.writerow({k: ("" if v is None else repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def write_report(storage, out: str | Path, name: str | None = None, echo=print) -> dict[str, Any]:
    """Write the report of the study in ``storage`` into ``out`` (module docstring); returns the summary."""
    from .study import load_trials

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    study = load_trials(storage, name)
    rows, objectives, _ = trial_rows(study)
    directions = [o["direction"] for o in study.user_attrs.get("objectives", [])]
    front = pareto_rows(rows, objectives, directions)
    write_text(out / "trials.csv", _csv(rows))
    write_text(out / "pareto.csv", _csv(front) if front else "trial\n")
    for old in out.glob("design_*.yaml"):
        if re.fullmatch(r"design_\d+\.yaml", old.name):
            old.unlink()
    ua = study.user_attrs
    for i, r in enumerate(front):
        figures = ", ".join(f"{m} = {r[f'objective.{m}']:.6g}" for m in objectives)
        text = (f"# Pareto design {i} of study {study.study_name!r}: trial {r['trial']}; {figures}\n"
                f"# engine: {study.user_attrs.get('engine', '')}\n"
                f"# usage: flpee pss ENGINE --params {out / f'design_{i}.yaml'}\n"
                + yaml.safe_dump({"parameters": design_overlay(
                    r, ua.get("variables", {}), ua.get("fixed", {}), ua.get("engine_overrides", {}),
                    ua.get("cycle_frequency_paths", []), r.get("period_s"))}, sort_keys=False))
        write_text(out / f"design_{i}.yaml", text)
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["state"]] = counts.get(r["state"], 0) + 1
    verdicts: dict[str, int] = {}
    for r in rows:
        if r["state"] in ("complete", "pruned"):
            verdicts[r["verdict"]] = verdicts.get(r["verdict"], 0) + 1
    baseline = next((r for r in rows if r["baseline"] and r["state"] == "complete"), None)
    summary = {"study": study.study_name, "n_trials": study.user_attrs.get("n_trials"),
               "finished": counts.get("complete", 0) + counts.get("pruned", 0), "states": counts,
               "verdicts": verdicts, "feasible": sum(r["feasible"] for r in rows),
               "objectives": study.user_attrs.get("objectives", []), "pareto_trials": [r["trial"] for r in front],
               "baseline": {m: baseline[f"objective.{m}"] for m in objectives} if baseline else None,
               "pareto_beating_baseline_on_all": _beating(front, baseline, objectives, directions)}
    history, reference = hypervolume_history(rows, objectives, directions, baseline)
    write_text(out / "hypervolume.csv", _csv(history) if history else "trial,hypervolume\n")
    summary["hypervolume"] = {"reference_point": reference, "final": history[-1]["hypervolume"] if history else None,
                              "note": "of the feasible front, in the objectives' units, from the reference point "
                                      "(the baseline's objectives, else the worst feasible values)"}
    summary["importances"] = importances(study, objectives, directions)
    _plot(out / "pareto.png", rows, front, objectives, directions, study.study_name)
    write_json(out / "study.json", summary)
    echo(f"{summary['finished']} trials finished of {summary['n_trials']} ({counts}); {summary['feasible']} feasible; "
         f"{len(front)} on the Pareto front; report in {out}/")
    return summary


def hypervolume(points: list[list[float]], reference: list[float], directions: list[str]) -> float:
    """Hypervolume dominated by ``points`` (objective values) from ``reference`` (points not better than the
    reference in every objective add nothing); Optuna's exact algorithm on the minimisation form."""
    import numpy as np
    from optuna._hypervolume import compute_hypervolume

    sign = np.array([1.0 if d == "maximize" else -1.0 for d in directions])
    ref = -sign * np.asarray(reference, dtype=float)
    loss = np.array([-sign * np.asarray(p, dtype=float) for p in points]).reshape(-1, len(directions))
    loss = loss[np.all(loss < ref, axis=1)]
    return float(compute_hypervolume(loss, ref)) if len(loss) else 0.0


def hypervolume_history(rows, objectives, directions, baseline) -> tuple[list[dict[str, Any]], list[float] | None]:
    """The hypervolume of the feasible trials up to each finished trial (in trial order)."""
    feasible = [r for r in rows if r["feasible"]]
    if not feasible:
        return [], None
    if baseline is not None:
        reference = [float(baseline[f"objective.{m}"]) for m in objectives]
    else:
        reference = [(min if d == "maximize" else max)(float(r[f"objective.{m}"]) for r in feasible)
                     for m, d in zip(objectives, directions, strict=True)]
    history, points = [], []
    for r in sorted(rows, key=lambda r: r["trial"]):
        if r["state"] not in ("complete", "pruned"):
            continue
        if r["feasible"]:
            points.append([float(r[f"objective.{m}"]) for m in objectives])
        history.append({"trial": r["trial"], "hypervolume": hypervolume(points, reference, directions)})
    return history, reference


def importances(study, objectives, directions) -> dict[str, dict[str, float]]:
    """Optuna's parameter importances (its default evaluator) per objective, over the COMPLETE trials."""
    import warnings

    import optuna

    out: dict[str, dict[str, float]] = {}
    for i, (m, d) in enumerate(zip(objectives, directions, strict=True)):
        sign = -1.0 if d == "maximize" else 1.0  # the evaluator rates what gives low target values
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                out[m] = {k: float(v) for k, v in optuna.importance.get_param_importances(
                    study, target=lambda t, i=i, sign=sign: sign * t.values[i]).items()}
        except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # too few trials, one parameter value, ...
            out[m] = {"error": str(exc)}  # type: ignore[dict-item]
    return out


def _beating(front, baseline, objectives, directions) -> list[int]:
    if baseline is None:
        return []
    sign = [1.0 if d == "maximize" else -1.0 for d in directions]
    return [r["trial"] for r in front
            if all(s * r[f"objective.{m}"] > s * baseline[f"objective.{m}"] for s, m in zip(sign, objectives,
                                                                                          strict=True))]


def _plot(path: Path, rows, front, objectives, directions, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    done = [r for r in rows if r["state"] == "complete"]
    feas = [r for r in done if r["feasible"]]
    infeas = [r for r in done if not r["feasible"]]
    base = [r for r in done if r["baseline"]]
    if len(objectives) >= 2:
        x, y = (f"objective.{objectives[0]}", f"objective.{objectives[1]}")
        get = (lambda rs, k: [r[k] for r in rs])
        ax.scatter(get(infeas, x), get(infeas, y), c="0.75", s=18, label=f"infeasible ({len(infeas)})")
        ax.scatter(get(feas, x), get(feas, y), c="tab:blue", s=18, label=f"feasible ({len(feas)})")
        pf = sorted(front, key=lambda r: r[x])
        ax.plot(get(pf, x), get(pf, y), "o-", c="tab:red", ms=6, label=f"Pareto front ({len(front)})")
        if base:
            ax.scatter(get(base, x), get(base, y), marker="*", s=220, c="gold", edgecolors="k", zorder=5,
                       label="baseline")
        ax.set_xlabel(f"{objectives[0]} ({directions[0]})")
        ax.set_ylabel(f"{objectives[1]} ({directions[1]})")
    else:
        k = f"objective.{objectives[0]}"
        ax.scatter([r["trial"] for r in infeas], [r[k] for r in infeas], c="0.75", s=18, label="infeasible")
        ax.scatter([r["trial"] for r in feas], [r[k] for r in feas], c="tab:blue", s=18, label="feasible")
        if base:
            ax.scatter([r["trial"] for r in base], [r[k] for r in base], marker="*", s=220, c="gold",
                       edgecolors="k", zorder=5, label="baseline")
        ax.set_xlabel("trial")
        ax.set_ylabel(f"{objectives[0]} ({directions[0]})")
    n_pruned = sum(r["state"] == "pruned" for r in rows)
    ax.set_title(f"{title}: {len(done)} with a cycle, {n_pruned} without (not shown)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    os.replace(tmp, path)


__all__ = ["pareto_rows", "trial_rows", "write_report"]


