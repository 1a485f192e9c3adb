"""Bad input on the command line: every command and option class gives exit code 2, an error that names the
offending option or field and the value, in the format of engine-file errors, and never a Python traceback.

Each case is one in-process call of the ``flpee`` app (typer's CliRunner).  Extend the battery whenever a
command or an option is added (see ``COMMANDS`` at the end: a command without a case here fails the test).
"""

from __future__ import annotations

import importlib
import re
import shutil
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from flpee_opt.cli import app

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(__file__).parent / "data"
TUS2 = ROOT / "models" / "tus" / "tus2_gas_spring.yaml"  # closed U-tube, gas springs: the smallest engine
U_ENGINE = ROOT / "models" / "u_engine.yaml"
RIG_TUS1 = ROOT / "models" / "rigs" / "tus1_open_u.yaml"

runner = CliRunner()


def flpee(*args, code: int = 2) -> str:
    """Run ``flpee ARGS``; check the exit code and that no traceback is shown; return stdout + stderr."""
    result = runner.invoke(app, [str(a) for a in args])
    text = result.output + (result.stderr if result.stderr and result.stderr not in result.output else "")
    assert result.exit_code == code, f"flpee {' '.join(map(str, args))}: exit {result.exit_code}, not {code}\n{text}"
    assert "Traceback" not in text, text
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    return text


def names(text: str, *fragments: str) -> None:
    for fragment in fragments:
        assert fragment in text, f"{fragment!r} missing from the error message:\n{text}"


def error_lines(text: str) -> list[str]:
    """The lines of the error (from 'error:' on), without the '(see ... --help)' pointer."""
    lines = text.strip().splitlines()
    start = next(i for i, line in enumerate(lines) if "error:" in line)
    return [line for line in lines[start:] if not line.strip().startswith("(see ")]


# --------------------------------------------------------------------------------------------------
# the cases of the issue: one- or two-line errors
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("command", ["simulate", "pss"])
def test_out_is_an_existing_file(tmp_path, command):
    target = tmp_path / "results.txt"
    target.write_text("notes\n")
    text = flpee(command, TUS2, "--out", target)
    names(text, "--out", "is an existing file, expected a folder", "results.txt")
    assert len(error_lines(text)) == 2
    assert target.read_text() == "notes\n"  # untouched


def test_verify_unknown_case_lists_the_known_ones():
    text = flpee("verify", "--case", "TUS99")
    names(text, "--case", "'TUS99'", "allowed:", "TUS1a", "WTUBE")
    assert len(error_lines(text)) == 2


@pytest.mark.parametrize("degree", ["99", "0", "-1", "10"])
def test_pss_degree_out_of_range(tmp_path, degree):
    text = flpee("pss", U_ENGINE, "--degree", degree, "--out", tmp_path / "r")
    names(text, "--degree", "must be between 1 and 9", f"(got {degree})")
    assert len(error_lines(text)) == 2
    assert not (tmp_path / "r").exists()


# --------------------------------------------------------------------------------------------------
# input files: missing, a folder, unreadable, binary, not YAML, not a mapping, empty
# --------------------------------------------------------------------------------------------------
def _bad_file(tmp_path: Path, kind: str) -> tuple[Path, str]:
    path = tmp_path / f"bad_{kind}.yaml"
    if kind == "missing":
        return path, "no such file"
    if kind == "missing_folder":
        return tmp_path / "nowhere" / "x.yaml", "does not exist either"
    if kind == "folder":
        path.mkdir()
        return path, "is a folder"
    if kind == "binary":
        path.write_bytes(b"\x7fELF\x02\x01\x01\x00\x00\x00" + bytes(range(256)))
        return path, "binary"
    if kind == "latin1":
        path.write_bytes(b"name: caf\xe9 \xe9\xe9\xe9\xe9\xe9\xe9\nambient: {}\n")
        return path, "not UTF-8"
    if kind == "not_yaml":
        path.write_text("name: [unclosed\n  - x: {\n")
        return path, "not valid YAML"
    if kind == "list":
        path.write_text("- a\n- b\n")
        return path, "must be a mapping"
    if kind == "empty":
        path.write_text("")
        return path, "must be a mapping"
    raise AssertionError(kind)


FILE_KINDS = ["missing", "missing_folder", "folder", "binary", "latin1", "not_yaml", "list", "empty"]


@pytest.mark.parametrize("kind", FILE_KINDS)
@pytest.mark.parametrize("command", ["check", "simulate", "pss"])
def test_bad_engine_file(tmp_path, command, kind):
    path, why = _bad_file(tmp_path, kind)
    extra = ["--out", tmp_path / "out"] if command != "check" else []
    text = flpee(command, path, *extra)
    names(text, why, path.name)
    if kind in ("missing", "folder", "binary", "latin1"):
        names(text, "MODEL:")
    assert not (tmp_path / "out").exists()


def test_unreadable_engine_file(tmp_path, monkeypatch):
    """Permission denied (faked: the tests may run as root, who reads everything)."""
    from flpee_opt import cli_errors

    real = cli_errors.os.access
    monkeypatch.setattr(cli_errors.os, "access", lambda p, mode: False if str(p) == str(TUS2) else real(p, mode))
    names(flpee("check", TUS2), "MODEL:", "not readable", TUS2.name)


@pytest.mark.parametrize("kind", ["missing", "folder", "binary", "not_yaml", "list"])
def test_bad_params_overlay(tmp_path, kind):
    path, why = _bad_file(tmp_path, kind)
    text = flpee("check", TUS2, "--params", path)
    names(text, why, path.name)
    if kind in ("missing", "folder", "binary"):
        names(text, "--params:")


def test_engine_file_given_as_params_overlay():
    """A whole engine file as --params would silently replace the engine's columns, chambers and valves."""
    text = flpee("check", TUS2, "--params", U_ENGINE)
    names(text, "--params", "columns, chambers, valves: lists, not parameter values", "u_engine.yaml")


def test_default_result_folder_stays_under_results(tmp_path, monkeypatch):
    """An engine named '../../x' writes to results/x, not two folders up."""
    raw = yaml.safe_load(TUS2.read_text())
    raw["name"] = "../../escaped"
    (tmp_path / "work").mkdir()
    path = tmp_path / "work" / "engine.yaml"
    path.write_text(yaml.safe_dump(raw))
    monkeypatch.chdir(tmp_path / "work")
    flpee("simulate", path, "--t-end", "0.01", "--no-plots", "-q", code=0)
    assert (tmp_path / "work" / "results" / "escaped" / "summary.json").exists()
    assert not (tmp_path / "escaped").exists()


def test_params_overlay_with_an_unknown_path(tmp_path):
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("parameters:\n  columns.u.friction.dry_forse: 1 N\n")
    names(flpee("check", TUS2, "--params", overlay), "columns.u.friction.dry_forse", "unknown key")


# --------------------------------------------------------------------------------------------------
# --set: syntax, unknown names, wrong units, wrong types, NaN and infinity
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("item, fragments", [
    ("columns.u.friction.dry_force", ["--set", "expected PATH=VALUE"]),
    ("=1 N", ["--set", "empty path"]),
    ("columns.nope.friction.dry_force=1 N", ["no entry named 'nope'", "names: ['u']"]),
    ("columns.u.friction.dry_forse=1 N", ["columns.u.friction.dry_forse", "unknown key"]),
    ("columns.u.friction.dry_force=1 kg", ["columns.u.friction.dry_force", "is not a force", "'1 kg'"]),
    ("columns.u.friction.dry_force=-1 N", ["columns.u.friction.dry_force", "greater than or equal to 0"]),
    ("columns.u.friction.dry_force=lots", ["columns.u.friction.dry_force", "cannot read 'lots'"]),
    ("columns.u.friction.dry_force=[1, 2]", ["columns.u.friction.dry_force"]),
    ("columns.u.friction.dry_force=true", ["columns.u.friction.dry_force", "boolean"]),
    ("columns.u.initial.velocity=.nan", ["columns.u.initial.velocity", "must be a finite number", "nan"]),
    ("columns.u.branches.left.diameter=.inf", ["columns.u.branches.left.diameter", "must be a finite number"]),
    ("columns.u.branches.left.diameter=1e999 mm", ["columns.u.branches.left.diameter", "must be a finite number"]),
    ("gas=unobtainium", ["gas", "unknown gas 'unobtainium'"]),
    ("simulation.max_cycles=many", ["simulation.max_cycles", "integer"]),
])
def test_bad_set_override(item, fragments):
    text = flpee("check", TUS2, "--set", item)
    names(text, *fragments)


def test_engine_file_errors_keep_their_format(tmp_path):
    raw = yaml.safe_load(TUS2.read_text())
    raw["columns"][0]["branches"][0]["diameter"] = "40 kg"
    raw["chambers"][0]["wall"] = {"temperature": "hot"}
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(raw))
    text = flpee("simulate", path, "--t-end", "0.01", "--out", tmp_path / "out")
    names(text, f"invalid engine definition {path}", "columns.u.branches.left.diameter: '40 kg' is not a length",
          "chambers.head_left.wall.temperature")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------------
# simulate: numbers (type, range, NaN, infinity), contradictions, paths
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, fragments", [
    (["--t-end", "abc"], ["--t-end", "(got 'abc')"]),
    (["--t-end", "nan"], ["--t-end", "must be a finite number", "(got nan)"]),
    (["--t-end", "inf"], ["--t-end", "must be a finite number", "(got inf)"]),
    (["--t-end", "-inf"], ["--t-end", "must be a finite number"]),
    (["--t-end", "0"], ["--t-end", "must be > 0", "(got 0.0)"]),
    (["--t-end", "-1"], ["--t-end", "must be > 0", "(got -1.0)"]),
    (["--output-step", "0"], ["--output-step", "must be > 0"]),
    (["--output-step", "nan"], ["--output-step", "finite"]),
    (["--t-end", "0.1", "--output-step", "1"], ["--output-step", "must not exceed the simulated time 0.1 s"]),
    (["--until-periodic", "--tolerance", "2"], ["--tolerance", "must be > 0 and < 1", "(got 2.0)"]),
    (["--until-periodic", "--tolerance", "-1e-5"], ["--tolerance", "must be > 0"]),
    (["--until-periodic", "--max-cycles", "1"], ["--max-cycles", "must be >= 2", "(got 1)"]),
    (["--until-periodic", "--max-cycles", "2.5"], ["--max-cycles"]),
    (["--until-periodic", "--max-cycles", "5"], ["--max-cycles", "simulation.min_cycles 10", "(got 5)"]),
    (["--t-end", "100", "--output-step", "1e-6"], ["--output-step", "1e+08 samples", "larger --output-step"]),
    (["--t-end", "1e7"], ["--t-end", "samples", "shorter --t-end"]),
    (["--t-end", "1", "--until-periodic"], ["--t-end and --until-periodic", "give one of them, not both"]),
    (["--tolerance", "1e-5"], ["--tolerance", "only applies with --until-periodic"]),
    (["--max-cycles", "10"], ["--max-cycles", "only applies with --until-periodic"]),
    (["--t-end", "0.1", "--frobnicate"], ["--frobnicate", "unknown option"]),
    (["--t-end"], ["--t-end"]),
])
def test_simulate_bad_options(tmp_path, args, fragments):
    text = flpee("simulate", TUS2, *args, "--out", tmp_path / "out")
    names(text, "invalid options of flpee simulate", *fragments)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args", [["pss"], ["simulate", "--until-periodic"]])
def test_engine_without_a_column_has_no_cycle(tmp_path, args):
    tank = ROOT / "models" / "tus" / "tus11a_tank_heating.yaml"
    text = flpee(args[0], tank, *args[1:], "--out", tmp_path / "out")
    names(text, "MODEL:", "no liquid column", "tus11a_tank_heating.yaml")
    assert not (tmp_path / "out").exists()


def test_all_problems_are_reported_at_once(tmp_path):
    text = flpee("simulate", TUS2, "--t-end", "nan", "--output-step", "-1", "--max-cycles", "5",
                 "--out", tmp_path / "out")
    names(text, "--t-end: must be a finite number", "--output-step: must be > 0", "--max-cycles: only applies")
    assert len(error_lines(text)) == 4


def test_missing_model_argument():
    names(flpee("simulate"), "MODEL", "missing argument", "flpee simulate --help")


def test_unknown_command():
    names(flpee("simulat"), "simulat")


# --------------------------------------------------------------------------------------------------
# result folders: a file where a folder is expected, under a file, a foreign folder; and the reverse
# --------------------------------------------------------------------------------------------------
def test_out_under_a_file(tmp_path):
    (tmp_path / "a_file").write_text("x")
    text = flpee("simulate", TUS2, "--t-end", "0.01", "--out", tmp_path / "a_file" / "sub")
    names(text, "--out", "is a file, so no folder can be created under it")


def test_out_folder_with_foreign_files_is_not_replaced(tmp_path):
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "notes.txt").write_text("my notes")
    (folder / "engine.yaml").write_text("name: x")
    text = flpee("simulate", TUS2, "--t-end", "0.01", "--out", folder)
    names(text, "--out", "not an earlier flpee result", "notes.txt", "give a new or empty folder")
    assert sorted(p.name for p in folder.iterdir()) == ["engine.yaml", "notes.txt"]


def test_out_is_the_current_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "summary.json").write_text("{}")
    names(flpee("simulate", TUS2, "--t-end", "0.01", "--out", "."), "--out", "current folder")
    assert (tmp_path / "summary.json").exists()


def test_verify_json_path_is_a_folder(tmp_path):
    names(flpee("verify", "--case", "TUS1a", "--json", tmp_path), "--json", "is a folder, expected a file name")


def test_verify_json_under_a_file(tmp_path):
    (tmp_path / "f").write_text("x")
    names(flpee("verify", "--case", "TUS1a", "--json", tmp_path / "f" / "v.json"), "--json", "is a file")


def test_verify_plots_is_a_file(tmp_path):
    (tmp_path / "plots").write_text("x")
    names(flpee("verify", "--case", "TUS1a", "--plots", tmp_path / "plots"), "--plots", "is an existing file")


def test_verify_several_unknown_cases_and_a_known_one():
    text = flpee("verify", "--case", "tus1a", "--case", "TUS0", "--case", "")
    names(text, "(got 'TUS0')", "(got '')")
    assert "'tus1a'" not in text  # case-insensitive names are fine


# --------------------------------------------------------------------------------------------------
# pss: ranges, allowed values, sweep syntax and sweep values against the engine
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("args, fragments", [
    (["--intervals", "0"], ["--intervals", "must be between 1 and 10000", "(got 0)"]),
    (["--intervals", "100000"], ["--intervals", "must be between 1 and 10000", "memory", "(got 100000)"]),
    (["--intervals", "-5"], ["--intervals", "(got -5)"]),
    (["--intervals", "ten"], ["--intervals", "(got 'ten')"]),
    (["--degree", "abc"], ["--degree", "(got 'abc')"]),
    (["--degree=2.5"], ["--degree", "(got '2.5')"]),
    (["--scheme", "gauss"], ["--scheme", "allowed: radau, legendre", "(got 'gauss')"]),
    (["--scheme", ""], ["--scheme", "(got '')"]),
    (["--sweep", "nonsense"], ["--sweep", "expected PATH=START:STOP:N", "(got 'nonsense')"]),
    (["--sweep", "=1:2:3"], ["--sweep", "expected PATH=START:STOP:N"]),
    (["--sweep", "a.b=1:2"], ["--sweep", "three parts"]),
    (["--sweep", "a.b=1:2:3:4"], ["--sweep", "three parts"]),
    (["--sweep", "a.b=1::3"], ["--sweep", "three parts"]),
    (["--sweep", "a.b=1:2:three"], ["--sweep", "N must be a whole number", "(got 'three')"]),
    (["--sweep", "a.b=1:2:1"], ["--sweep", "must be between 2 and 1000", "(got 1)"]),
    (["--sweep", "a.b=1:2:nan"], ["--sweep", "N must be a whole number"]),
    (["--sweep", "a.b=1:2:3", "--sensitivities"], ["--sensitivities", "not a --sweep"]),
])
def test_pss_bad_options(tmp_path, args, fragments):
    text = flpee("pss", U_ENGINE, *args, "--out", tmp_path / "out")
    names(text, "invalid options of flpee pss", *fragments)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("sweep, fragments", [
    ("columns.main.friction.dry_forse=0 N:1 N:3", ["--sweep", "unknown parameter", "dry_forse"]),
    ("chambers.heater.wall.temperature=200 kg:300 degC:3", ["--sweep START", "is not a temperature", "'200 kg'"]),
    ("chambers.heater.wall.temperature=200 degC:hot:3", ["--sweep STOP", "cannot read 'hot'"]),
    ("chambers.heater.wall.temperature=200 degC:1e999 degC:3", ["--sweep STOP", "must be a finite number"]),
    ("valves.discharge.diameter=-1 mm:5 mm:3", ["--sweep START", "must be >= 0", "(got -0.001)"]),
    ("valves.discharge.discharge_coefficient=0.5:1.5:3", ["--sweep STOP", "must be between 0 and 1", "(got 1.5)"]),
    ("chambers.heater.wall.temperature=250 degC:250 degC:3", ["--sweep", "START and STOP are equal"]),
    ("valves.discharge.diameter=0 mm:5 mm:3", ["--sweep START", "the engine rejects valves.discharge.diameter = 0 m",
                                              "greater than 0"]),
    ("columns.main.branches.cold.rest_level=100 mm:5 m:3", ["--sweep STOP", "must be below cylinder_height"]),
])
def test_pss_sweep_against_the_engine(tmp_path, sweep, fragments):
    text = flpee("pss", U_ENGINE, "--sweep", sweep, "--out", tmp_path / "out")
    names(text, *fragments)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------------
# calibrate: study files, records (empty or corrupt CSV rows), result folder
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["missing", "folder", "binary", "not_yaml", "list", "empty"])
def test_calibrate_bad_study_file(tmp_path, kind):
    path, why = _bad_file(tmp_path, kind)
    text = flpee("calibrate", path, "--out", tmp_path / "out")
    names(text, why, path.name)
    assert not (tmp_path / "out").exists()


def _study_with_record(tmp_path: Path, csv_text: str | None) -> Path:
    """A study of one TUS1 record whose CSV is ``csv_text`` (None: the shipped CSV)."""
    meta = yaml.safe_load((DATA / "calib_tus1_run1.yaml").read_text())
    meta["engine"] = str(RIG_TUS1)
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(meta))
    csv = tmp_path / "run.csv"
    if csv_text is None:
        shutil.copy(DATA / "calib_tus1_run1.csv", csv)
    else:
        csv.write_text(csv_text)
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "name": "bad", "engine": str(RIG_TUS1), "records": [{"file": str(csv)}], "channels": {"lidar": {}},
        "parameters": {"columns.main.friction.dry_force": {"initial": "0.05 N", "lower": "0 N", "upper": "1 N"}}}))
    return study


@pytest.mark.parametrize("csv_text, fragments", [
    ("", ["run.csv"]),
    ("time_s,lidar\n", ["run.csv", "fewer than 2 samples"]),
    ("time_s,lidar\n0.0,1.0\n0.01,abc\n0.02,1.2\n", ["run.csv", "lidar", "non-numeric entry 'abc'", "row 3"]),
    ("time_s,lidar\n0.0,1.0\n0.01,\n0.02,1.2\n", ["run.csv", "lidar", "missing/NaN"]),
    ("time_s,lidar\n0.0,1.0\nxx,1.1\n0.02,1.2\n", ["run.csv", "time_s", "non-numeric"]),
    ("time_s,lidar\n0.0,1.0\n0.02,1.1\n0.01,1.2\n", ["run.csv", "not strictly increasing"]),
    ("t,lidar\n0.0,1.0\n0.01,1.1\n", ["run.csv", "no time column 'time_s'"]),
    ("time_s,other\n0.0,1.0\n0.01,1.1\n", ["run.csv", "lidar"]),
])
def test_calibrate_corrupt_record(tmp_path, csv_text, fragments):
    study = _study_with_record(tmp_path, csv_text)
    text = flpee("calibrate", study, "--out", tmp_path / "out")
    names(text, *fragments)
    assert not (tmp_path / "out").exists()


def test_calibrate_record_csv_is_binary(tmp_path):
    study = _study_with_record(tmp_path, None)
    (tmp_path / "run.csv").write_bytes(b"\x00\x01\x02\xff" * 64)
    text = flpee("calibrate", study, "--out", tmp_path / "out")
    names(text, "run.csv")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("kind, fragments", [("binary", ["not a text file", "record metadata"]),
                                             ("folder", ["cannot be read as record metadata"])])
def test_calibrate_record_metadata_unreadable(tmp_path, kind, fragments):
    study = _study_with_record(tmp_path, None)
    meta = tmp_path / "run.yaml"
    meta.unlink()
    if kind == "binary":
        meta.write_bytes(b"\x00\xff\xfe" * 50)
    else:
        meta.mkdir()
    names(flpee("calibrate", study, "--out", tmp_path / "out"), "run.yaml", *fragments)
    assert not (tmp_path / "out").exists()


def test_calibrate_out_is_a_file(tmp_path):
    study = _study_with_record(tmp_path, None)
    (tmp_path / "out").write_text("x")
    names(flpee("calibrate", study, "--out", tmp_path / "out"), "--out", "is an existing file")


# --------------------------------------------------------------------------------------------------
# validate: study files, overlays, result folder
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["missing", "folder", "binary", "not_yaml", "list", "empty"])
def test_validate_bad_study_file(tmp_path, kind):
    path, why = _bad_file(tmp_path, kind)
    text = flpee("validate", path, "--out", tmp_path / "out")
    names(text, why, path.name)
    assert not (tmp_path / "out").exists()


def test_validate_bad_params_and_out(tmp_path):
    study = ROOT / "studies" / "validate_u.yaml"
    names(flpee("validate", study, "--params", tmp_path / "none.yaml", "--out", tmp_path / "o"), "--params",
          "no such file")
    (tmp_path / "o").write_text("x")
    names(flpee("validate", study, "--out", tmp_path / "o"), "--out", "is an existing file")


def test_validate_study_with_an_unknown_key(tmp_path):
    raw = yaml.safe_load((ROOT / "studies" / "validate_u.yaml").read_text())
    raw["engine"] = str(U_ENGINE)
    raw["records"] = [{**raw["records"][0], "file": str(ROOT / "studies" / raw["records"][0]["file"])}]
    raw["tolerances"]["frequenzy"] = "2 %"
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump(raw))
    text = flpee("validate", study, "--out", tmp_path / "out")
    names(text, "frequenzy")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------------
# dashboard (its checks live in flpee_opt.dashboard.command; every case fails before a server starts)
# --------------------------------------------------------------------------------------------------
def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, fragments", [
    (["--port", "0"], ["--port", "1..65535"]),
    (["--port", "70000"], ["--port", "1..65535"]),
    (["--port", "http"], ["--port", "(got 'http')"]),
    (["--speed", "-1"], ["--speed", "positive"]),
    (["--speed", "nan"], ["--speed", "positive"]),
    (["--speed", "inf"], ["--speed", "finite"]),
])
def test_dashboard_bad_options(tmp_path, args, fragments):
    names(flpee("dashboard", tmp_path, *args), *fragments)


def test_dashboard_bad_paths(tmp_path):
    port = str(_free_port())
    names(flpee("dashboard", tmp_path / "nowhere", "--port", port), "RECORDS_DIR", "does not exist")
    (tmp_path / "f.csv").write_text("time_s\n")
    names(flpee("dashboard", tmp_path / "f.csv", "--port", port), "RECORDS_DIR", "is not a folder")
    names(flpee("dashboard", "--port", port), "RECORDS_DIR", "--replay")
    names(flpee("dashboard", tmp_path, "--port", port, "--engine", tmp_path / "none.yaml"), "--engine",
          "no such engine file")


# --------------------------------------------------------------------------------------------------
# study (flpee_opt.design.study): options and study files, every case before any trial runs
# --------------------------------------------------------------------------------------------------
def _study_file(tmp_path, **changes):
    data = {"engine": str(U_ENGINE), "design": {"variables": {"diameter": {
        "paths": ["columns.main.branches.cold.diameter"], "lower": "30 mm", "upper": "50 mm"}}},
        "objectives": [{"metric": "net_power_w", "direction": "maximize"}], "n_trials": 2, **changes}
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("args, fragments", [
    (["--jobs", "0"], ["--jobs", "must be between 1 and 256", "(got 0)"]),
    (["--jobs", "two"], ["--jobs", "'two'"]),
    (["--storage", "redis://host/0"], ["--storage", "unknown storage", "postgresql://", "(got 'redis://host/0')"]),
])
def test_study_run_bad_options(tmp_path, args, fragments):
    text = flpee("study", "run", _study_file(tmp_path), "--out", tmp_path / "out", *args)
    names(text, *fragments)
    assert not (tmp_path / "out").exists()


def test_study_run_bad_paths(tmp_path):
    (tmp_path / "notes.txt").write_text("x\n")
    text = flpee("study", "run", tmp_path / "none.yaml", "--out", tmp_path / "notes.txt")
    names(text, "STUDY", "no such file", "--out", "is an existing file, expected a folder")
    assert len(error_lines(text)) == 3


@pytest.mark.parametrize("changes, fragments", [
    ({"objectives": [{"metric": "power", "direction": "maximize"}]}, ["objectives.[0].metric", "unknown metric 'power'"]),
    ({"n_trials": -3}, ["n_trials", "(got -3)"]),
    ({"engine": "missing.yaml"}, ["engine", "no such engine file"]),
    ({"design": {"variables": {"d": {"paths": ["columns.main.nope"], "lower": 1, "upper": 2}}}},
     ["variables.d.paths", "unknown parameter 'columns.main.nope'"]),
])
def test_study_run_bad_study_file(tmp_path, changes, fragments):
    text = flpee("study", "run", _study_file(tmp_path, **changes), "--out", tmp_path / "out")
    names(text, *fragments)


def test_study_unreachable_storage_and_worker_without_storage(tmp_path):
    url = "postgresql://nobody@127.0.0.1:1/flpee"
    text = flpee("study", "run", _study_file(tmp_path), "--out", tmp_path / "out", "--storage", url)
    names(text, "--storage", "cannot open the storage", url)
    names(flpee("study", "worker", _study_file(tmp_path)), "--storage", "shared storage")


def test_study_report_bad_folder(tmp_path):
    names(flpee("study", "report", tmp_path / "nowhere"), "DIR", "no such folder")
    names(flpee("study", "report", tmp_path), "DIR", "holds no study journal")
    names(flpee("study", "report", tmp_path, "--storage", "ftp://x"), "--storage", "unknown storage")


# --------------------------------------------------------------------------------------------------
# failures that are not bad input: exit code 1 with a status and a hint; unexpected errors without traceback
# --------------------------------------------------------------------------------------------------
def test_run_that_does_not_become_periodic_is_exit_1_with_status_and_hint(tmp_path):
    text = flpee("simulate", TUS2, "--until-periodic", "--max-cycles", "2", "--set", "simulation.min_cycles=2",
                 "--no-plots", "-q",
                 "--out", tmp_path / "out", code=1)
    names(text, "status:", "hint:")
    assert (tmp_path / "out" / "summary.json").exists()  # the run is recorded, with its status


def test_unexpected_error_is_reported_without_traceback(tmp_path, monkeypatch):
    model = importlib.import_module("flpee_opt.model")

    def broken(*args, **kwargs):
        raise ZeroDivisionError("an error nobody planned for")

    monkeypatch.setattr(model, "build_engine", broken)
    text = flpee("check", TUS2, code=1)
    names(text, "internal error", "ZeroDivisionError: an error nobody planned for", "--debug")
    debug = runner.invoke(app, ["check", str(TUS2), "--debug"])
    assert debug.exit_code == 1 and "Traceback" in debug.output + (debug.stderr or "")


def test_simulation_error_is_exit_1_with_a_hint(monkeypatch):
    simulate = importlib.import_module("flpee_opt.simulate")  # the package's 'simulate' is the API function

    def failing(self, *args, **kwargs):
        raise simulate.SimulationError("CVODES failed at t = 0.01 s: CV_CONV_FAILURE")

    monkeypatch.setattr(simulate.Simulator, "run", failing)
    text = flpee("simulate", TUS2, "--t-end", "0.01", code=1)
    names(text, "simulation failed", "CV_CONV_FAILURE", "hint:")


def test_pss_solver_failure_is_exit_1_with_status_and_hint(tmp_path, monkeypatch):
    """A collocation that fails: exit code 1, the solver's status, a hint, and the run recorded in summary.json."""
    from types import SimpleNamespace

    pss = importlib.import_module("flpee_opt.periodic.pss")

    def failed(engine, options=None, **kwargs):
        summary = {"model": engine.config.name, "status": "failed", "converged": False,
                   "message": "collocation failed", "solver": {"status": "Maximum_Iterations_Exceeded"}}
        return SimpleNamespace(verdict="failed", message="collocation failed", converged=False, cycle=None,
                               p=engine.p_values, summary=lambda: summary)

    monkeypatch.setattr(pss, "periodic_steady_state", failed)
    text = flpee("pss", TUS2, "--out", tmp_path / "out", code=1)
    names(text, "failed: collocation failed", "(status: Maximum_Iterations_Exceeded)", "hint:")
    assert (tmp_path / "out" / "summary.json").exists()


def test_options_helpers_for_other_commands():
    """The checks that command modules reuse (flpee_opt.cli_errors)."""
    from flpee_opt.cli_errors import InputError, Options, number_problem

    assert number_problem(3, ge=1, le=9) is None
    assert number_problem(float("nan"), gt=0) == "must be a finite number"
    assert number_problem(0, gt=0) == "must be > 0"
    assert number_problem(True) == "must be a number"
    opts = Options("flpee demo")
    assert opts.choice("--mode", "FAST", ["fast", "slow"]) == "fast"
    opts.choice("--mode", "quick", ["fast", "slow"])
    opts.quantity("--temperature", "300 kg", "temperature")
    assert opts.quantity("--temperature", "27 degC", "temperature") == pytest.approx(300.15)
    opts.conflict(True, "--a", "--b")
    with pytest.raises(InputError) as info:
        opts.done()
    assert str(info.value).splitlines() == [
        "invalid options of flpee demo:",
        "  - --mode: unknown value (allowed: fast, slow) (got 'quick')",
        "  - --temperature: '300 kg' is not a temperature (expected units convertible to 'K') (got '300 kg')",
        "  - --a and --b: contradict each other: give one of them, not both"]


def test_error_values_are_shown_like_engine_errors():
    """'  - NAME: message (got VALUE)', the format of flpee_opt.config's errors."""
    text = flpee("pss", U_ENGINE, "--degree", "42")
    assert re.search(r"^  - --degree: must be between 1 and 9 .*\(got 42\)$", text, re.MULTILINE), text


# --------------------------------------------------------------------------------------------------
# optimize (flpee_opt.design.optimizer): options and study files, every case before any cycle is solved
# --------------------------------------------------------------------------------------------------
def _optimize_file(tmp_path, **changes):
    data = {"engine": str(U_ENGINE), "design": {"variables": {"diameter": {
        "paths": ["columns.main.branches.cold.diameter"], "lower": "30 mm", "upper": "50 mm"}}},
        "objective": {"metric": "net_power_w", "direction": "maximize"}, **changes}
    path = tmp_path / "optimize.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_optimize_bad_options_and_paths(tmp_path):
    names(flpee("optimize", _optimize_file(tmp_path), "--starts", "0"), "--starts", "between 1 and 200", "(got 0)")
    names(flpee("optimize", tmp_path / "none.yaml"), "STUDY", "no such file")
    (tmp_path / "notes.txt").write_text("x\n")
    names(flpee("optimize", _optimize_file(tmp_path), "--out", tmp_path / "notes.txt"), "--out",
          "is an existing file, expected a folder")


@pytest.mark.parametrize("changes, fragments", [
    ({"objective": {"metric": "power", "direction": "maximize"}}, ["objective.metric", "unknown metric 'power'"]),
    ({"objective": {"metric": "spectral_radius", "direction": "minimize"}}, ["objective.metric", "max_spectral_radius"]),
    ({"starts": 0}, ["starts", "(got 0)"]),
    ({"engine": "missing.yaml"}, ["engine", "no such engine file"]),
    ({"design": {"variables": {"d": {"paths": ["columns.main.nope"], "lower": 1, "upper": 2}}}},
     ["variables.d.paths", "unknown parameter 'columns.main.nope'"]),
    ({"constraints": [{"metric": "min_clearance_m", "min": "2 bar"}]}, ["constraints.[0]", "min_clearance_m"]),
    ({"options": {"max_iterations": 0}}, ["options.max_iterations", "(got 0)"]),
])
def test_optimize_bad_study_file(tmp_path, changes, fragments):
    names(flpee("optimize", _optimize_file(tmp_path, **changes), "--out", tmp_path / "out"), *fragments)
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------------------
# every command has a case here
# --------------------------------------------------------------------------------------------------
COVERED = {"check", "simulate", "pss", "calibrate", "verify", "dashboard", "validate", "study", "optimize"}


def test_every_command_is_covered_by_the_battery():
    """A new command needs bad-input cases in this battery: add them, then list the command in COVERED."""
    import typer.main

    commands = set(typer.main.get_command(app).commands)
    assert {"check", "simulate", "pss", "calibrate", "verify"} <= commands
    assert not commands - COVERED, f"commands without bad-input cases: {sorted(commands - COVERED)}"
