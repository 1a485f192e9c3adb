"""Crash safety of result folders: a run killed with SIGKILL at any point leaves either no result folder or a
complete one (the earlier result on a rerun, or the new one), never a mixture or a half-written file.

The kill points are injected with ``FLPEE_KILL_AT`` (``flpee_opt.results._fault_point``: while writing a file,
before the summary, before and during the move into place, after it); a few runs are also killed after a delay
from outside.  Each run is a real ``python -m flpee_opt.cli`` process of the smallest engine (~1-2 s).
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from flpee_opt.cli import app

ROOT = Path(__file__).resolve().parents[1]
TUS2 = ROOT / "models" / "tus" / "tus2_gas_spring.yaml"
FILES = {"summary.json", "run.json", "model_resolved.yaml", "timeseries.csv", "cycles.csv"}


def run_flpee(out: Path, t_end: float, kill_at: str | None = None, kill_after: float | None = None
              ) -> subprocess.CompletedProcess | int:
    env = {**os.environ, "FLPEE_KILL_AT": kill_at or ""}
    cmd = [sys.executable, "-m", "flpee_opt.cli", "simulate", str(TUS2), "--t-end", str(t_end), "--no-plots", "-q",
           "--out", str(out)]
    if kill_after is None:
        return subprocess.run(cmd, check=False, env=env, capture_output=True, text=True, timeout=120)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(kill_after)
    proc.send_signal(signal.SIGKILL)
    return proc.wait(timeout=60)


def assert_complete(out: Path) -> float:
    """A complete result folder: every file, each readable, all from one run.  Returns its t_end."""
    names = {p.name for p in out.iterdir()}
    assert names == FILES, f"{out}: {sorted(names)}"
    summary = json.loads((out / "summary.json").read_text())
    meta = json.loads((out / "run.json").read_text())
    frame = pd.read_csv(out / "timeseries.csv")
    t_end = float(meta["command"].split("--t-end ")[1].split()[0])
    assert abs(frame["time_s"].iloc[-1] - t_end) < 1e-9, "time series of another run than run.json"
    assert f"t_end = {t_end:g} s" in summary["message"], "summary of another run than run.json"
    return t_end


def leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


POINTS = ["staging", "write:model_resolved.yaml", "write:run.json", "before-summary", "write:summary.json",
          "before-commit", "committed"]


@pytest.mark.parametrize("point", POINTS)
def test_killed_first_run_leaves_no_folder_or_a_complete_one(tmp_path, point):
    out = tmp_path / "results" / "run"
    proc = run_flpee(out, 0.05, kill_at=point)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    if point == "committed":
        assert_complete(out)
    else:
        assert not out.exists(), f"killed at {point}: {sorted(p.name for p in out.iterdir())}"
    if point not in ("write:run.json", "before-commit"):
        return
    # the next run cleans up after the killed one and writes a complete folder
    proc = run_flpee(out, 0.05)
    assert proc.returncode == 0, proc.stderr
    assert_complete(out)
    assert leftovers(out) == []


@pytest.fixture(scope="module")
def earlier_result(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("earlier") / "run"
    assert run_flpee(out, 0.05).returncode == 0
    return out


@pytest.mark.parametrize("point", ["write:summary.json", "before-commit", "moved-aside", "committed"])
def test_killed_rerun_keeps_the_earlier_result_or_writes_the_new_one(tmp_path, earlier_result, point):
    out = tmp_path / "run"
    shutil.copytree(earlier_result, out)
    proc = run_flpee(out, 0.08, kill_at=point)
    assert proc.returncode == -signal.SIGKILL
    if point == "moved-aside":  # killed between the two renames: no folder; the next run puts the old one back
        assert not out.exists()
    else:
        assert assert_complete(out) == (0.08 if point == "committed" else 0.05)
    if point not in ("moved-aside", "before-commit"):
        return
    proc = run_flpee(out, 0.06)
    assert proc.returncode == 0, proc.stderr
    assert "holds an earlier result" in proc.stderr and "replaced the earlier result" in proc.stderr
    assert assert_complete(out) == 0.06
    assert leftovers(out) == []


@pytest.mark.parametrize("delay", [0.3, 1.0])
def test_killed_from_outside_after_a_delay(tmp_path, delay):
    out = tmp_path / "run"
    code = run_flpee(out, 0.2, kill_after=delay)
    assert code in (-signal.SIGKILL, 0)
    if out.exists():  # the run finished before the kill: complete, no temporary files inside
        assert_complete(out)
    else:
        assert code == -signal.SIGKILL


# --------------------------------------------------------------------------------------------------
# in-process: errors and Ctrl-C while writing; the rerun note
# --------------------------------------------------------------------------------------------------
runner = CliRunner()


def test_error_while_writing_leaves_the_earlier_result(tmp_path, monkeypatch):
    out = tmp_path / "run"
    assert runner.invoke(app, ["simulate", str(TUS2), "--t-end", "0.05", "--no-plots", "-q", "--out", str(out)]
                         ).exit_code == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    from flpee_opt import cli

    def broken(result, path):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(cli, "_write_cycles", broken)
    result = runner.invoke(app, ["simulate", str(TUS2), "--t-end", "0.08", "--no-plots", "-q", "--out", str(out)])
    assert result.exit_code == 1 and "no space left on device" in result.output and "Traceback" not in result.output
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert leftovers(out) == []


def test_ctrl_c_leaves_no_folder(tmp_path, monkeypatch):
    simulate = importlib.import_module("flpee_opt.simulate")  # the package's 'simulate' is the API function

    def interrupted(self, *args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulate.Simulator, "run", interrupted)
    out = tmp_path / "run"
    result = runner.invoke(app, ["simulate", str(TUS2), "--t-end", "0.05", "-q", "--out", str(out)])
    assert result.exit_code == 130 and "interrupted" in result.output and "Traceback" not in result.output
    assert not out.exists() and leftovers(out) == []


def test_rerun_says_what_it_replaces(tmp_path):
    out = tmp_path / "run"
    args = ["simulate", str(TUS2), "--t-end", "0.05", "--no-plots", "-q", "--out", str(out)]
    first = runner.invoke(app, args)
    assert first.exit_code == 0 and "earlier result" not in first.output
    second = runner.invoke(app, args)
    assert second.exit_code == 0
    assert f"--out {out} holds an earlier result" in second.output
    assert "5 files: cycles.csv, model_resolved.yaml, run.json, summary.json, timeseries.csv" in second.output
    assert f"replaced the earlier result in {out}" in second.output
    assert {p.name for p in out.iterdir()} == FILES and leftovers(out) == []


def test_folder_that_changed_during_the_run_is_not_replaced(tmp_path, monkeypatch):
    """A file put into the result folder while the run goes on is kept; the new result goes beside it."""
    from flpee_opt import cli

    out = tmp_path / "run"
    real = cli._write_cycles

    def meanwhile(result, path):
        out.mkdir(exist_ok=True)
        (out / "notes.txt").write_text("mine")
        real(result, path)

    monkeypatch.setattr(cli, "_write_cycles", meanwhile)
    result = runner.invoke(app, ["simulate", str(TUS2), "--t-end", "0.05", "--no-plots", "-q", "--out", str(out)])
    assert result.exit_code == 2 and "changed during the run" in result.output and "notes.txt" in result.output
    assert (out / "notes.txt").read_text() == "mine"
    kept = [p for p in tmp_path.iterdir() if p.name.startswith("run.new-")]
    assert len(kept) == 1 and {p.name for p in kept[0].iterdir()} == FILES
