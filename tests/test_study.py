"""Design studies (flpee_opt.design.study, ``flpee study``): the study file schema, trial figures against a second
evaluation, the Pareto set against a brute-force filter, infeasible designs, SIGKILL resume with exact trial
accounting, and the design overlays of the Pareto front reproduced by ``flpee pss --params`` / solve_cycle.

A tiny study (2 design variables, 14 trials) is run once per module (a few seconds)."""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

import flpee_opt as fl
from flpee_opt.design import CycleEvaluator, DesignSpace, load_design_spec
from flpee_opt.design.study import Study, StudyFileError, load_study, open_storage

ROOT = Path(__file__).resolve().parents[1]
U_ENGINE = ROOT / "models" / "u_engine.yaml"
CLEARANCE = 0.005

TINY = {
    "engine": str(U_ENGINE),
    "name": "tiny",
    "design": {"variables": {
        "diameter": {"paths": ["columns.main.branches.cold.diameter", "columns.main.branches.hot.diameter",
                               "columns.main.segments.bend.diameter"], "lower": "30 mm", "upper": "50 mm"},
        "rest_level": {"paths": ["columns.main.branches.cold.rest_level", "columns.main.branches.hot.rest_level"],
                       "lower": "200 mm", "upper": "440 mm"}}},
    "objectives": [{"metric": "net_power_w", "direction": "maximize"},
                   {"metric": "efficiency", "direction": "maximize"}],
    "constraints": [{"metric": "min_clearance_m", "min": "5 mm"}],
    "sampler": {"name": "tpe", "seed": 3, "options": {"n_startup_trials": 6}},
    "n_trials": 14,
    "trial_timeout": "120 s",
}
INVALID = {"diameter": 0.04, "rest_level": 0.44}  # the initial hot level (+40 mm) above the 450 mm cylinder head


def write_study(folder: Path, **changes) -> Path:
    data = {**TINY, **changes}
    path = folder / "study.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def num(text: str) -> float | None:
    return None if text in ("", "None") else float(text)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tiny")
    path = write_study(folder)
    out = folder / "out"
    study = Study(path, out)
    study.prepare()  # the baseline is trial 0; the invalid design trial 1
    study.optuna_study().enqueue_trial(INVALID, user_attrs={"test": "invalid"})
    t0 = time.perf_counter()
    summary = study.run(jobs=1, echo=lambda s: None, progress=False)
    return {"path": path, "out": out, "summary": summary, "study": study, "wall": time.perf_counter() - t0}


# --------------------------------------------------------------------------------------------------
# the schema
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("changes, fragments", [
    ({"objectives": [{"metric": "net_power", "direction": "maximize"}]},
     ["objectives.[0].metric", "unknown metric 'net_power'", "net_power_w"]),
    ({"objectives": [{"metric": "efficiency", "direction": "up"}]}, ["objectives.[0].direction", "'up'"]),
    ({"objectives": []}, ["objectives"]),
    ({"n_trials": 0}, ["n_trials", "greater than or equal to 1"]),
    ({"sampler": {"name": "annealing"}}, ["sampler.name", "'annealing'"]),
    ({"sampler": {"name": "cmaes"}}, ["sampler.name", "cmaes"]),
    ({"samplr": {"name": "tpe"}}, ["samplr", "unknown key"]),
    ({"engine": "nowhere.yaml"}, ["engine", "no such engine file", "nowhere.yaml"]),
    ({"timeout": "10 kg"}, ["timeout", "10 kg"]),
    ({"trial_timeout": -1}, ["trial_timeout", "positive"]),
    ({"constraints": [{"metric": "min_clearance_m"}]}, ["constraints.[0]", "give min, max or both"]),
    ({"constraints": [{"metric": "min_clearance_m", "min": "5 kg"}]}, ["constraints.[0]", "5 kg"]),
    ({"design": {"variables": {}}}, ["design.variables"]),
    ({"design": {"variables": {"d": {"paths": ["x"], "lower": 1, "upper": 2, "lgo": True}}}},
     ["design.variables.d.lgo", "unknown key"]),
])
def test_bad_study_files_name_the_field(tmp_path, changes, fragments):
    path = write_study(tmp_path, **changes)
    with pytest.raises(StudyFileError) as info:
        load_study(path)
    text = str(info.value)
    assert text.startswith(f"invalid study file {path}")
    for fragment in fragments:
        assert fragment in text, f"{fragment!r} not in:\n{text}"


def test_unknown_design_path_is_named(tmp_path):
    design = {"variables": {"d": {"paths": ["columns.main.branches.cold.diametre"], "lower": "30 mm",
                                  "upper": "50 mm"}}}
    study = Study(write_study(tmp_path, design=design), tmp_path / "out")
    with pytest.raises(StudyFileError) as info:
        study.space  # noqa: B018 - binding the design space to the engine raises
    assert "variables.d.paths" in str(info.value) and "diametre" in str(info.value)


# --------------------------------------------------------------------------------------------------
# a run: figures, Pareto set, infeasible designs
# --------------------------------------------------------------------------------------------------
def test_run_counts_and_timing(tiny_run):
    s = tiny_run["summary"]
    assert s["finished"] == 14 and s["states"].get("fail", 0) == 0
    assert tiny_run["wall"] < 40
    rows = read_csv(tiny_run["out"] / "trials.csv")
    assert len(rows) == 14 and sorted(int(r["trial"]) for r in rows) == list(range(14))
    assert rows[0]["baseline"] == "True"


def test_trial_figures_equal_a_second_evaluation(tiny_run):
    """Every trial's figures against fresh CycleEvaluators: fed the designs in the trials' order (the same warm
    starts: the same figures to 1e-9), and in reverse order (other warm starts: the figures agree to the
    discretisation error of the 60-interval event-aligned mesh, whose phases follow the warm-up; up to ~6e-4
    relative seen, so 2e-3 here)."""
    rows = read_csv(tiny_run["out"] / "trials.csv")
    engine = fl.load_engine(U_ENGINE)
    space = DesignSpace.from_spec(engine, load_design_spec(TINY["design"]))
    for order, rel in ((rows, 1e-9), (list(reversed(rows)), 2e-3)):
        evaluator = CycleEvaluator(engine, space)
        checked = 0
        for r in order:
            m = evaluator.evaluate({"diameter": float(r["diameter"]), "rest_level": float(r["rest_level"])})
            assert m.verdict == r["verdict"], (r["trial"], m.message, r["message"])
            if m.has_cycle:
                for key in ("net_power_w", "efficiency", "frequency_hz", "heat_input_w", "min_clearance_m"):
                    assert num(r[key]) == pytest.approx(getattr(m, key), rel=rel), (r["trial"], key, rel)
                assert num(r["objective.net_power_w"]) == pytest.approx(m.net_power_w, rel=rel)
                assert num(r["objective.efficiency"]) == pytest.approx(m.efficiency, rel=rel)
                # the derived swept volume: stroke times the branch area
                assert num(r["swept_volume_m3"]) == pytest.approx(
                    m.stroke_m["main"] * math.pi * float(r["diameter"]) ** 2 / 4, rel=rel)
                checked += 1
        assert checked >= 8


def test_pareto_set_equals_a_brute_force_filter(tiny_run):
    rows = read_csv(tiny_run["out"] / "trials.csv")
    # feasibility from the figures: a stable cycle and the clearance >= 5 mm
    feasible = [r for r in rows if r["verdict"] == "stable_cycle" and float(r["min_clearance_m"]) >= CLEARANCE]
    assert {r["trial"] for r in feasible} == {r["trial"] for r in rows if r["feasible"] == "True"}
    points = {r["trial"]: (float(r["net_power_w"]), float(r["efficiency"])) for r in feasible}
    expected = {t for t, (p, e) in points.items()
                if not any(p2 >= p and e2 >= e and (p2 > p or e2 > e) for p2, e2 in points.values())}
    pareto = read_csv(tiny_run["out"] / "pareto.csv")
    assert {r["trial"] for r in pareto} == expected
    assert expected
    assert (tiny_run["out"] / "pareto.png").stat().st_size > 10_000
    summary = json.loads((tiny_run["out"] / "study.json").read_text())
    assert sorted(summary["pareto_trials"]) == sorted(int(t) for t in expected)


def test_hypervolume_history_against_a_rectangle_sum(tiny_run):
    """The final hypervolume (reference: the baseline) against the union of rectangles of the feasible points,
    computed by a sweep over the first objective; the history never decreases."""
    rows = read_csv(tiny_run["out"] / "trials.csv")
    base = next(r for r in rows if r["baseline"] == "True")
    p0, e0 = float(base["net_power_w"]), float(base["efficiency"])
    pts = sorted(((float(r["net_power_w"]), float(r["efficiency"])) for r in rows if r["feasible"] == "True"),
                 reverse=True)
    area, best_e = 0.0, e0
    for i, (p, e) in enumerate(pts):  # strips between consecutive powers, height = best efficiency to the right
        best_e = max(best_e, e)
        nxt = pts[i + 1][0] if i + 1 < len(pts) else p0
        area += max(0.0, min(p, max(p0, p)) - max(nxt, p0)) * (best_e - e0)
    history = read_csv(tiny_run["out"] / "hypervolume.csv")
    values = [float(h["hypervolume"]) for h in history]
    assert len(history) == 14 and all(b >= a for a, b in itertools.pairwise(values))
    assert values[-1] == pytest.approx(area, rel=1e-9, abs=1e-15)
    assert area > 0
    summary = json.loads((tiny_run["out"] / "study.json").read_text())
    assert set(summary["importances"]["net_power_w"]) == {"diameter", "rest_level"}


def test_infeasible_design_is_recorded_with_its_verdict(tiny_run):
    rows = read_csv(tiny_run["out"] / "trials.csv")
    row = rows[1]
    assert (float(row["diameter"]), float(row["rest_level"])) == (INVALID["diameter"], INVALID["rest_level"])
    assert row["state"] == "pruned" and row["verdict"] == "invalid_design" and row["feasible"] == "False"
    assert "rest_level" in row["message"]
    # the same verdict from the design space's own check (independent of the study)
    engine = fl.load_engine(U_ENGINE)
    assert not DesignSpace.from_spec(engine, load_design_spec(TINY["design"])).check(INVALID).valid
    # in the storage: a pruned trial with its verdict and reason
    study = Study(tiny_run["path"], tiny_run["out"]).optuna_study()
    trial = study.trials[1]
    assert trial.state.name == "PRUNED" and trial.user_attrs["verdict"] == "invalid_design"


def test_trial_time_limit_prunes_and_the_next_trial_runs(tmp_path):
    study = Study(write_study(tmp_path, trial_timeout=0.02), tmp_path / "out")
    slow = study.evaluate_trial({"diameter": 0.035, "rest_level": 0.22})
    assert slow.state == "pruned" and slow.attrs["verdict"] == "trial_timeout"
    assert 0.02 <= slow.attrs["wall_time_s"] < 5
    study.defn.trial_timeout_s = None
    ok = study.evaluate_trial({"diameter": 0.04, "rest_level": 0.25})
    reference = CycleEvaluator(study.space.engine, study.space).evaluate({"diameter": 0.04, "rest_level": 0.25})
    assert ok.state == "complete" and ok.values[0] == pytest.approx(reference.net_power_w, rel=1e-6)


def test_pareto_overlay_reproduces_the_net_power(tiny_run, tmp_path):
    """design_0.yaml with solve_cycle and with 'flpee pss --params': the net power of the design evaluated
    from a cold start within 1e-6 (the overlay holds the design and the space's friction laws), and the
    trial's within 1e-3 (the trial ran on the cached mesh of an earlier design of its schedule: the
    difference of two 60-interval mesh errors, up to 6e-4 in docs/design_studies.md)."""
    from typer.testing import CliRunner

    from flpee_opt.cli import app

    pareto = read_csv(tiny_run["out"] / "pareto.csv")
    overlay = tiny_run["out"] / "design_0.yaml"
    design = {"diameter": float(pareto[0]["diameter"]), "rest_level": float(pareto[0]["rest_level"])}
    space = tiny_run["study"].space
    target = CycleEvaluator(space.engine, space, fl.EvaluatorOptions(warm_start=False)).evaluate(design).net_power_w
    assert float(pareto[0]["net_power_w"]) == pytest.approx(target, rel=1e-3)
    data = yaml.safe_load(overlay.read_text())["parameters"]
    assert data["columns.main.segments.bend.diameter"] == float(pareto[0]["diameter"])
    engine = fl.load_engine(U_ENGINE, params=[overlay])
    cycle = fl.solve_cycle(engine, n_intervals=60, ipopt=False, early_death=True)
    assert cycle.summary()["net_power_w"] == pytest.approx(target, rel=1e-6)
    result = CliRunner().invoke(app, ["pss", str(U_ENGINE), "--params", str(overlay), "--intervals", "60",
                                      "--no-plots", "--out", str(tmp_path / "pss")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "pss" / "summary.json").read_text())
    assert summary["net_power_w"] == pytest.approx(target, rel=1e-6)


def test_report_command_rewrites_the_same_report(tiny_run):
    from typer.testing import CliRunner

    from flpee_opt.cli import app

    before = (tiny_run["out"] / "pareto.csv").read_text()
    (tiny_run["out"] / "pareto.csv").unlink()
    result = CliRunner().invoke(app, ["study", "report", str(tiny_run["out"])])
    assert result.exit_code == 0, result.output
    assert (tiny_run["out"] / "pareto.csv").read_text() == before


# --------------------------------------------------------------------------------------------------
# SIGKILL and resume
# --------------------------------------------------------------------------------------------------
def _finished(out: Path, name: str = "tiny"):
    import optuna

    study = optuna.load_study(study_name=name, storage=open_storage(None, out))
    return study.get_trials(deepcopy=True)


def test_sigkill_and_resume_lose_and_repeat_no_trial(tmp_path):
    n_trials = 16
    design = {"variables": {**TINY["design"]["variables"], "rest_level": {
        **TINY["design"]["variables"]["rest_level"], "upper": "300 mm"}}}  # no slow dying designs (13 s at 409 mm)
    path = write_study(tmp_path, n_trials=n_trials, sampler={"name": "random", "seed": 5}, design=design)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "flpee_opt.cli", "study", "run", str(path), "--out", str(out), "--jobs", "2", "-q"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:
            time.sleep(0.05)
            if (out / "journal.log").exists():
                done = [t for t in _finished(out) if t.state.name in ("COMPLETE", "PRUNED")]
                if len(done) >= 4:
                    break
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    time.sleep(1.0)
    before = {t.number: t for t in _finished(out)}
    time.sleep(1.0)  # the workers died with the parent: nothing more is written
    assert {t.number: t.state for t in _finished(out)} == {n: t.state for n, t in before.items()}
    done_before = {n: t for n, t in before.items() if t.state.name in ("COMPLETE", "PRUNED")}
    running_before = [n for n, t in before.items() if t.state.name == "RUNNING"]
    assert 4 <= len(done_before) < n_trials

    rerun = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    after = {t.number: t for t in _finished(out)}
    finished = {n: t for n, t in after.items() if t.state.name in ("COMPLETE", "PRUNED")}
    assert len(finished) == n_trials  # the exact total
    for n, t in done_before.items():  # no finished trial lost or changed
        assert after[n].state == t.state and after[n].params == t.params and after[n].values == t.values
    variables = set(design["variables"])
    for n in running_before:  # the killed trials: failed and retried with the same design
        assert after[n].state.name == "FAIL"
        retries = [t for t in finished.values() if t.user_attrs.get("retry_of") == n]
        assert len(retries) == 1 and set(retries[0].params) == variables
        # Optuna stores a trial's values one suggestion at a time: a trial killed between two suggestions has
        # only some of them, and its retry keeps those and draws the rest (the design was never complete)
        assert after[n].params.items() <= retries[0].params.items()
    assert all(t.state.name in ("COMPLETE", "PRUNED", "FAIL") for t in after.values())
    assert sum(t.state.name == "FAIL" for t in after.values()) == len(running_before)
    designs = [tuple(sorted(t.params.items())) for t in finished.values()]
    assert len(set(designs)) == len(designs)  # no design evaluated twice
    rows = read_csv(out / "trials.csv")
    assert len(rows) == len(after)
    assert sum(r["state"] in ("complete", "pruned") for r in rows) == n_trials


# --------------------------------------------------------------------------------------------------
# two workers (two 'flpee study run', as on two machines) on one PostgreSQL storage
# --------------------------------------------------------------------------------------------------
def _pg_bin(name: str) -> str | None:
    import glob
    import shutil

    found = shutil.which(name)
    if found:
        return found
    candidates = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}"))
    return candidates[-1] if candidates else None


@pytest.fixture(scope="module")
def postgres_url():
    """A throw-away PostgreSQL server on a free local port (Debian's postgresql package; as the 'postgres' user
    when the tests run as root), stopped at the end."""
    import importlib.util
    import shutil
    import socket
    import tempfile

    initdb, pg_ctl = _pg_bin("initdb"), _pg_bin("pg_ctl")
    driver = next((d for d in ("psycopg", "psycopg2") if importlib.util.find_spec(d)), None)
    if initdb is None or pg_ctl is None or driver is None:
        pytest.skip("needs the PostgreSQL server (Debian package postgresql) and psycopg or psycopg2")
    root = Path(tempfile.mkdtemp(prefix="flpee-pg-"))
    data = root / "data"
    prefix: list[str] = []
    if os.geteuid() == 0:
        import pwd

        try:
            user = pwd.getpwnam("postgres")
        except KeyError:
            pytest.skip("running as root without a 'postgres' user: the server refuses to run as root")
        os.chown(root, user.pw_uid, user.pw_gid)
        prefix = ["runuser", "-u", "postgres", "--"]
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    subprocess.run([*prefix, initdb, "-D", str(data), "-A", "trust", "-U", "postgres"], check=True,
                   capture_output=True)
    subprocess.run([*prefix, pg_ctl, "-D", str(data), "-l", str(root / "log"), "-w", "-o",
                    f"-p {port} -k {root} -c listen_addresses=127.0.0.1", "start"], check=True, capture_output=True)
    try:
        yield f"postgresql+{driver}://postgres@127.0.0.1:{port}/postgres"
    finally:
        subprocess.run([*prefix, pg_ctl, "-D", str(data), "-m", "immediate", "stop"], check=False,
                       capture_output=True)
        shutil.rmtree(root, ignore_errors=True)


def test_two_workers_on_postgresql_share_one_exact_total(tmp_path, postgres_url):
    import optuna

    n_trials = 12
    path = write_study(tmp_path, n_trials=n_trials, sampler={"name": "random", "seed": 7})
    cmds = [[sys.executable, "-m", "flpee_opt.cli", "study", "run", str(path), "--out", str(tmp_path / f"m{k}"),
             "--storage", postgres_url, "-q"] for k in (1, 2)]
    procs = [subprocess.Popen(c, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for c in cmds]
    outputs = [p.communicate(timeout=180)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outputs
    study = optuna.load_study(study_name="tiny", storage=open_storage(postgres_url, tmp_path))
    trials = study.get_trials(deepcopy=False)
    finished = [t for t in trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) == n_trials and len(trials) == n_trials  # exact, no FAIL, nothing left RUNNING
    designs = [tuple(sorted(t.params.items())) for t in finished]
    assert len(set(designs)) == n_trials  # no design twice (each worker its own random stream)
    assert sum(bool(t.user_attrs.get("baseline")) for t in trials) == 1
    assert len({t.user_attrs["pid"] for t in finished}) == 2  # both workers took trials
    for k in (1, 2):  # each machine's report has every trial
        assert len(read_csv(tmp_path / f"m{k}" / "trials.csv")) >= len(finished) - 2


def test_a_trial_left_running_is_failed_and_retried_with_its_design(tmp_path):
    """Deterministic companion of the SIGKILL test: a trial taken and never told (its process died)."""
    path = write_study(tmp_path, n_trials=3, sampler={"name": "random", "seed": 2})
    out = tmp_path / "out"
    first = Study(path, out)
    first.prepare()
    stuck = first.optuna_study().ask(first.distributions())  # the baseline, taken and never told
    assert stuck.number == 0
    second = Study(path, out)
    summary = second.run(jobs=1, echo=lambda s: None, progress=False)
    assert summary["finished"] == 3
    trials = second.optuna_study().get_trials(deepcopy=False)
    assert trials[0].state.name == "FAIL" and "died" in trials[0].user_attrs["failed_reason"]
    retry = [t for t in trials if t.user_attrs.get("retry_of") == 0]
    assert len(retry) == 1 and retry[0].params == trials[0].params and retry[0].user_attrs["baseline"]
    assert retry[0].values[0] == pytest.approx(CycleEvaluator(second.space.engine, second.space).evaluate(
        second.space.baseline).net_power_w, rel=1e-9)
    assert sum(t.state.name in ("COMPLETE", "PRUNED") for t in trials) == 3 and len(trials) == 4


# --------------------------------------------------------------------------------------------------
# bad design spaces, an edited study file, deprecated Optuna API
# --------------------------------------------------------------------------------------------------
def _flpee(*args: str) -> list[str]:
    return [sys.executable, "-m", "flpee_opt.cli", *args]


def test_a_bad_design_space_is_a_clean_cli_error(tmp_path):
    """DesignError is bad input (exit code 2) wherever it is raised; `flpee study run` with reversed bounds
    names the variable, in a subprocess without a traceback."""
    from flpee_opt.cli import _report
    from flpee_opt.cli_errors import input_errors
    from flpee_opt.design import DesignError

    assert DesignError in input_errors() and issubclass(StudyFileError, input_errors())
    assert _report(DesignError("invalid design space:\n  - variables.x: bad")) == 2
    variables = {**TINY["design"]["variables"], "diameter": {**TINY["design"]["variables"]["diameter"],
                                                             "lower": "60 mm"}}
    path = write_study(tmp_path, design={"variables": variables})
    result = subprocess.run(_flpee("study", "run", str(path), "--out", str(tmp_path / "out")), check=False,
                            capture_output=True, text=True, timeout=120)
    text = result.stdout + result.stderr
    assert result.returncode == 2, text
    assert "variables.diameter" in result.stderr and "'60 mm' is above upper" in result.stderr, text
    assert "Traceback" not in text


def test_resuming_with_an_edited_study_file_is_a_clean_error(tmp_path):
    """The design space is checked by the run (not first in each worker process), and a study in the storage
    continued with other design variables is refused: exit code 2, the field named, no traceback."""
    path = write_study(tmp_path)
    out = tmp_path / "out"
    Study(path, out).prepare()  # the study exists in the journal
    variables = TINY["design"]["variables"]
    bad = {**variables, "diameter": {**variables["diameter"], "paths": ["columns.main.branches.cold.diametre"]}}
    other = {"diameter": variables["diameter"]}
    for design, fragments in ((bad, ["variables.diameter.paths", "diametre"]),
                              (other, ["other design variables", "another name"])):
        write_study(tmp_path, design={"variables": design})
        result = subprocess.run(_flpee("study", "run", str(path), "--out", str(out), "--jobs", "2"), check=False,
                                capture_output=True, text=True, timeout=120)
        text = result.stdout + result.stderr
        assert result.returncode == 2, text
        assert all(f in result.stderr for f in fragments) and "Traceback" not in text, text
    assert len(_finished(out)) == 1  # nothing ran: the baseline is still waiting


@pytest.mark.filterwarnings("error::FutureWarning")
def test_no_deprecated_optuna_api_and_constraints_on_every_trial(tmp_path):
    """With FutureWarning an error (Optuna 5 deprecates constraints_func and failed_trial_callback): every
    sampler is built, an RDB storage (sqlite) opened with heartbeats, and a run of a feasible and an invalid
    design; the constraints reach the sampler through Trial.set_constraint (Optuna >= 5): the design's values
    on the COMPLETE trial, every constraint violated (1) on the PRUNED one, as a constraints_func gave before."""
    import importlib.util

    import optuna

    from flpee_opt.design.study import make_sampler

    path = write_study(tmp_path, n_trials=2, sampler={"name": "random", "seed": 1})
    defn = load_study(path)
    for name in ("tpe", "nsga2", "nsga3", "random", "qmc", "gp", "cmaes"):
        if name in ("gp", "cmaes") and importlib.util.find_spec({"gp": "torch", "cmaes": "cmaes"}[name]) is None:
            continue
        defn.spec = defn.spec.model_copy(update={"sampler": defn.spec.sampler.model_copy(update={"name": name})})
        make_sampler(defn, stream=3)
    study = Study(path, tmp_path / "out", storage=f"sqlite:///{tmp_path / 'study.db'}")
    study.prepare()
    study.optuna_study().enqueue_trial(INVALID)
    summary = study.run(jobs=1, echo=lambda s: None, progress=False)
    assert summary["finished"] == 2
    trials = study.optuna_study().get_trials(deepcopy=False)
    names = ["min_clearance_m >= 0.005", "stable cycle"]
    assert [t.state.name for t in trials] == ["COMPLETE", "PRUNED"]
    if hasattr(optuna.trial.Trial, "set_constraint"):
        assert list(trials[0].constraints) == names
        assert trials[0].constraints["min_clearance_m >= 0.005"] == pytest.approx(
            CLEARANCE - trials[0].user_attrs["metrics"]["min_clearance_m"])
        assert trials[0].constraints["stable cycle"] == 0.0
        assert trials[1].constraints == dict.fromkeys(names, 1.0)


# --------------------------------------------------------------------------------------------------
# the progress while a study runs
# --------------------------------------------------------------------------------------------------
def test_progress_view_counts_and_best_values(tiny_run):
    """The figures of the progress display, polled from the storage, against trials.csv."""
    from flpee_opt.design.study import ProgressView

    rows = read_csv(tiny_run["out"] / "trials.csv")
    feasible = [r for r in rows if r["feasible"] == "True"]
    lines: list[str] = []
    with ProgressView(Study(tiny_run["path"], tiny_run["out"]), echo=lines.append, terminal=False) as view:
        stats = view.poll()
    assert stats["done"] == 14 and stats["running"] == 0 and stats["feasible"] == len(feasible)
    assert stats["best"] == {"net_power_w": max(float(r["net_power_w"]) for r in feasible),
                             "efficiency": max(float(r["efficiency"]) for r in feasible)}
    assert len(lines) == 1 and lines[0].startswith("tiny: 14/14 trials; ") and "ETA -" in lines[0]


def test_progress_bar_in_a_terminal_with_two_workers(tmp_path):
    """`flpee study run --jobs 2` on a pseudo-terminal: a rich progress bar (redrawn in place) with the count,
    the feasible trials, the best value of each objective and the ETA; no line per trial."""
    import pty

    path = write_study(tmp_path, n_trials=6, sampler={"name": "random", "seed": 4})
    master, slave = pty.openpty()
    env = {**os.environ, "TERM": "xterm", "COLUMNS": "220"}
    env.pop("FORCE_COLOR", None)
    proc = subprocess.Popen(_flpee("study", "run", str(path), "--out", str(tmp_path / "out"), "--jobs", "2"),
                            stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 65536)
        except OSError:  # the terminal is closed when the process has ended
            break
        if not data:
            break
        chunks.append(data)
    os.close(master)
    assert proc.wait(timeout=120) == 0
    text = b"".join(chunks).decode(errors="replace")
    assert "\x1b[" in text and "\r" in text  # escape codes and redraws: a live display
    assert "6/6" in text and "feasible" in text and "best net_power_w" in text and "efficiency" in text
    assert "ETA" in text and " running" in text  # polled while the workers ran
    assert "trial 3:" not in text
    assert (tmp_path / "out" / "pareto.csv").is_file()


# --------------------------------------------------------------------------------------------------
# one run per journal file; a worker process that fails
# --------------------------------------------------------------------------------------------------
def test_a_second_run_on_the_same_journal_is_refused(tmp_path):
    """While a run uses a journal file (its default OUT/journal.log), a run with another --out on the same
    journal (--storage) is refused (exit code 2, naming the journal): it would fail the first run's running
    trials as a killed run's.  The first run (stopped with SIGSTOP meanwhile) finishes with plain progress
    lines in its log; afterwards the second command continues the finished study (nothing to run)."""
    path = write_study(tmp_path, n_trials=6, sampler={"name": "random", "seed": 6})
    first_out, journal = tmp_path / "a", tmp_path / "a" / "journal.log"
    first = subprocess.Popen(_flpee("study", "run", str(path), "--out", str(first_out)), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    second = _flpee("study", "run", str(path), "--out", str(tmp_path / "b"), "--storage", str(journal))
    try:
        deadline = time.time() + 60
        while not journal.exists() and time.time() < deadline:
            time.sleep(0.05)
        assert journal.exists()
        os.killpg(first.pid, signal.SIGSTOP)
        try:
            refused = subprocess.run(second, check=False, capture_output=True, text=True, timeout=120)
        finally:
            os.killpg(first.pid, signal.SIGCONT)
        assert refused.returncode == 2, refused.stdout + refused.stderr
        assert "--storage: the journal file" in refused.stderr and str(journal) in refused.stderr
        assert "in use by another 'flpee study run'" in refused.stderr and "Traceback" not in refused.stderr
        stdout, stderr = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    assert first.returncode == 0, stdout + stderr
    trials = _finished(first_out)
    assert len(trials) == 6 and all(t.state.name in ("COMPLETE", "PRUNED") for t in trials)  # nothing failed
    progress = [line for line in stdout.splitlines() if line.startswith("tiny: ")]
    assert progress and progress[-1].startswith("tiny: 6/6 trials; ") and len(progress) <= 11
    assert "\x1b[" not in stdout and "trial 3:" not in stdout  # plain lines, not one per trial
    again = subprocess.run(second, check=False, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "6 of 6 trials already finished" in again.stdout, again.stdout + again.stderr
    assert len(read_csv(tmp_path / "b" / "trials.csv")) == 6 and len(_finished(first_out)) == 6


def test_a_killed_worker_fails_the_run_naming_it(tmp_path):
    """One of two worker processes killed (SIGKILL) during its trial: the other finishes, the report is written,
    then the run fails (exit code 1) naming the worker, its pid and the signal; the same command continues:
    the killed trial is failed and retried, the total exact."""
    n_trials = 12
    path = write_study(tmp_path, n_trials=n_trials, sampler={"name": "random", "seed": 8})
    out = tmp_path / "out"
    cmd = _flpee("study", "run", str(path), "--out", str(out), "--jobs", "2", "-q")
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    victim = None
    try:
        deadline = time.time() + 90
        while victim is None and time.time() < deadline and proc.poll() is None:
            time.sleep(0.05)
            if (out / "journal.log").exists():
                done = [t for t in _finished(out) if t.state.name in ("COMPLETE", "PRUNED")]
                running = [t for t in _finished(out) if t.state.name == "RUNNING" and "pid" in t.user_attrs]
                if len(done) >= 2 and running:
                    victim = running[0].user_attrs["pid"]
                    os.kill(victim, signal.SIGKILL)
        assert victim is not None and victim != proc.pid
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1, stdout + stderr
    assert "failed: design study: worker process" in stderr and f"(pid {victim}) was killed by SIGKILL" in stderr
    assert "rerun the same command" in stderr and "Traceback" not in stderr
    rows = read_csv(out / "trials.csv")  # the report of the finished trials
    # the worker's trial is left running (unless it was killed in the moment between two trials)
    killed = [int(r["trial"]) for r in rows if r["state"] == "running"]
    assert len(killed) <= 1 and len(rows) == n_trials
    rerun = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=120)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    after = _finished(out)
    assert sum(t.state.name in ("COMPLETE", "PRUNED") for t in after) == n_trials
    for n in killed:
        assert after[n].state.name == "FAIL" and [t.user_attrs.get("retry_of") for t in after].count(n) == 1


def test_a_worker_that_cannot_start_fails_the_run_with_its_error(tmp_path):
    """The study file broken while the run starts (the run process stopped with SIGSTOP once it has opened its
    journal, before its workers read the file): each worker prints its error (no traceback) and exits with
    code 2; the run fails with exit code 1 naming both workers and their exit codes."""
    path = write_study(tmp_path, n_trials=4, sampler={"name": "random", "seed": 9})
    out = tmp_path / "out"
    proc = subprocess.Popen(_flpee("study", "run", str(path), "--out", str(out), "--jobs", "2"),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 60
        while not (out / "journal.log").exists() and time.time() < deadline:
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGSTOP)
        variables = TINY["design"]["variables"]
        write_study(tmp_path, design={"variables": {**variables, "diameter": {
            **variables["diameter"], "paths": ["columns.main.branches.cold.diametre"]}}})
        os.killpg(proc.pid, signal.SIGCONT)
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, stdout + stderr
    for k in (1, 2):
        assert f"error: worker process {k}: " in stderr and f"worker process {k} of 2 (pid " in stderr
    assert stderr.count("ended with exit code 2 (its error is printed above)") == 2
    assert "diametre" in stderr and "Traceback" not in stderr + stdout
    assert (out / "trials.csv").is_file()  # the report (of no trial) is written all the same
