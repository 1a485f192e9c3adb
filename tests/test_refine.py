"""``flpee study run --refine K`` (flpee_opt.design.refine): a sampled front refined by the gradient optimiser.

References: the refined design must dominate or equal its sampled design (the epsilon-constraint holds the
second objective at least at the sampled value), the hypervolume of the front with the refined designs is
at least the sampled front's, and each refined design is confirmed by time-stepping to a periodic cycle
(the engine's own simulator, a second method) within 0.5 % in both objectives.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def test_refined_front_dominates_and_is_confirmed_by_time_stepping(tmp_path):
    data = yaml.safe_load((ROOT / "studies" / "pareto_u_power_efficiency.yaml").read_text())
    data.update(engine=str(ROOT / "models" / "u_engine.yaml"), n_trials=8, name="refine_test")
    data["sampler"] = {"name": "random", "seed": 3}
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump(data))
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "flpee_opt.cli", "study", "run", str(study), "--out", str(out), "-q",
                          "--refine", "1"], capture_output=True, text=True, timeout=900, check=False)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "WARNING" not in run.stdout + run.stderr  # no CasADi warning per failed trial integration
    summary = json.loads((out / "refine.json").read_text())
    assert summary["hypervolume_refined"] >= summary["hypervolume_sampled"]
    (row,) = list(csv.DictReader((out / "refined.csv").open()))
    assert row["success"] == "True"
    for m, held in (("net_power_w", False), ("efficiency", True)):
        sampled, refined = float(row[f"sampled.{m}"]), float(row[f"refined.{m}"])
        # the refined objective improves; the held one stays at least at its sampled value (solver tolerance)
        assert refined >= sampled * (1 - 1e-6) if held else refined > sampled
        assert abs(float(row[f"time_stepping_difference.{m}"])) < 5e-3
    assert row["time_stepping.converged"] == "True"
    assert float(row["time_stepping.min_clearance_m"]) >= 0.005 - 1e-4  # the study's 5 mm margin
    overlay = yaml.safe_load((out / "refined_0.yaml").read_text())["parameters"]
    assert overlay["columns.main.branches.hot.diameter"] == float(row["design.diameter"])
