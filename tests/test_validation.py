"""Experimental validation of running engines (flpee_opt.validation): indicators against hand-computed values,
nominal and perturbed synthetic records, the shipped studies, verdicts and input errors."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from flpee_opt.calibration.records import RecordError
from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.periodic.pss import periodic_steady_state
from flpee_opt.validation import indicators as ind
from flpee_opt.validation import validate
from flpee_opt.validation.command import validate_command
from flpee_opt.validation.study import StudyModel, ValidationStudyError, parse_tolerance

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
U_ENGINE = ROOT / "models" / "u_engine.yaml"


# --------------------------------------------------------------------------------------------------
# indicators on a synthetic sinusoid plus noise (hand-computed references)
# --------------------------------------------------------------------------------------------------
def _sinusoid(f=2.0, amp=0.05, centre=0.01, sigma=3e-4, rate=500.0, t_end=10.0, seed=1):
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_end, 1.0 / rate)
    y = centre + amp * np.sin(2 * np.pi * f * t) + sigma * rng.standard_normal(len(t))
    return t, y


def test_position_indicators_of_a_sinusoid_plus_noise():
    """y = c + A sin(2 pi f t) + noise: frequency f, top c + A, bottom c - A, stroke 2A.  Tolerances: the noise
    (0.3 mm) moves a crossing by sigma / (2 pi f A) = 0.5 ms, so the mean period of 19 cycles by < 0.1 ms
    (frequency to 1e-3 relative); a parabola vertex over +-0.05 T of a sine is low by A (2 pi 0.05)^4 / 280 = 1.7 um,
    and its noise averages to ~0.02 mm over 19 cycles: top/bottom/stroke within 0.1 mm."""
    f, amp, centre, sigma = 2.0, 0.05, 0.01, 3e-4
    t, y = _sinusoid(f, amp, centre, sigma)
    mid, _ = ind.mid_level(y)
    bounds = ind.rising_crossings(t, y, hysteresis=4 * sigma, level=mid)
    # rising crossings of the centre level are at t = k / f (the sine starts rising through c at t = 0)
    assert len(bounds) == 19  # k = 1..19 (the one at t = 0 has no armed "below" before it)
    assert np.allclose(bounds, np.arange(1, 20) / f, atol=2e-3)
    res = ind.position_indicators(t, y, bounds, extremum_window=0.05)
    assert res["frequency"].value == pytest.approx(f, rel=1e-3)
    assert res["top"].value == pytest.approx(centre + amp, abs=1e-4)
    assert res["bottom"].value == pytest.approx(centre - amp, abs=1e-4)
    assert res["stroke"].value == pytest.approx(2 * amp, abs=1e-4)
    assert res["top"].n == 18
    # the scatter is the noise's: a few tenths of sigma per cycle, far below the stroke
    assert 0.05 * sigma < res["top"].scatter < sigma
    # the largest sample is biased by the noise, the parabola vertex is not
    assert np.max(y) - (centre + amp) > 2 * sigma


def test_signal_indicators_and_rate_of_rise_of_a_ramp_plus_sinusoid():
    """p = p0 + r t + B sin(2 pi f t) + noise: the cycle mean over whole periods is p0 + r t_mid, so the rate of rise
    is r (to the regression's standard error, ~0.1 % here) and the cycle means rise by r / f per cycle; min / max of
    a pure sinusoid on a constant are p0 -+ B (tolerance: 0.5 % of B for the vertex and noise)."""
    f, rate = 2.0, 500.0
    t = np.arange(0.0, 10.0, 1.0 / rate)
    rng = np.random.default_rng(3)
    x = 0.05 * np.sin(2 * np.pi * f * t)
    bounds = ind.rising_crossings(t, x, hysteresis=1e-3)
    p0, r, B, sigma = 1.0e5, 2.0e3, 5.0e3, 50.0
    p = p0 + r * t + B * np.sin(2 * np.pi * f * t) + sigma * rng.standard_normal(len(t))
    rise = ind.rate_of_rise(t, p, bounds, (1.0, 6.0))
    assert rise.value == pytest.approx(r, rel=5e-3)
    assert rise.std_error < 0.01 * r
    assert abs(rise.value - r) < 4 * rise.std_error + 1e-9 * r
    flat = p0 + B * np.sin(2 * np.pi * f * t) + sigma * rng.standard_normal(len(t))
    sig = ind.signal_indicators(t, flat, bounds, extremum_window=0.06)
    assert sig["max"].value == pytest.approx(p0 + B, abs=0.005 * B)
    assert sig["min"].value == pytest.approx(p0 - B, abs=0.005 * B)
    assert sig["mean"].value == pytest.approx(p0, abs=5.0)  # noise 50 Pa averaged over 250 samples x 18 cycles


def test_no_crossings_without_a_swing():
    t, y = _sinusoid(amp=0.0, sigma=3e-4)
    assert len(ind.rising_crossings(t, y, hysteresis=4 * 3e-4)) == 0
    with pytest.raises(ind.IndicatorError):
        ind.frequency(np.array([1.0]))


# --------------------------------------------------------------------------------------------------
# synthetic records of the U-engine: nominal and perturbed models
# --------------------------------------------------------------------------------------------------
def _study(record: str, **extra) -> StudyModel:
    data = {"name": "test", "engine": str(U_ENGINE), "records": [{"file": f"{record}.csv"}]}
    data.update(extra)
    return StudyModel.model_validate(data)


@pytest.fixture(scope="module")
def nominal():
    return validate(_study("validate_test_u_nominal"), base=DATA)


def test_nominal_record_agrees_within_the_noise(nominal):
    """A record generated from the nominal model (noise only): every indicator within 3.5 combined standard
    errors of the cycle means (11 indicators; the threshold leaves a chance false alarm of ~0.5 %) and every
    one within the default tolerances; the frequency to 1e-4, the stroke to 0.1 mm."""
    rv = nominal.records[0]
    assert rv.verdict == "compared"
    assert set(rv.indicators) >= {"lidar.frequency", "lidar.top", "lidar.bottom", "lidar.stroke", "p_compression.min",
                                  "p_compression.max", "p_compression.mean", "p_tank.mean", "power.mean"}
    for key, v in rv.indicators.items():
        assert abs(v["error_over_std_error"]) < 3.5, (key, v)
        assert not v["significant"], key
        assert v["within_tolerance"], key
    assert rv.indicators["lidar.frequency"]["relative_error"] < 1e-4
    assert rv.indicators["lidar.stroke"]["absolute_error"] < 1e-4
    assert nominal.exit_code == 0


def _reference(sets: list[str]) -> dict[str, float]:
    """The indicators' reference values straight from the periodic cycle (no validation code): frequency and
    pneumatic power from its summary, extremes and time averages (trapezoidal over the collocation points)
    of its outputs."""
    engine = build_engine(load_model(U_ENGINE, sets))
    res = periodic_steady_state(engine)
    s = res.summary()
    cyc = res.cycle
    period = cyc.t[-1] - cyc.t[0]
    p_amb = engine.param_value("ambient.pressure")
    level, comp, tank = cyc.output("hot.level"), cyc.output("compression.p"), cyc.output("tank.p") - p_amb
    out = {"lidar.frequency": s["frequency_hz"], "lidar.top": level.max(), "lidar.bottom": level.min(),
           "lidar.stroke": level.max() - level.min(), "power.mean": s["pneumatic_power_w"]}
    for name, y in (("p_compression", comp), ("p_tank", tank)):
        out.update({f"{name}.min": y.min(), f"{name}.max": y.max(),
                    f"{name}.mean": np.trapezoid(y, cyc.t) / period})
    return {k: float(v) for k, v in out.items()}


@pytest.mark.parametrize("record, sets, must_flag", [
    ("validate_test_u_dry2", ["columns.main.friction.dry_force=1 N"],
     {"lidar.frequency", "lidar.stroke", "lidar.top", "lidar.bottom", "p_tank.mean", "power.mean"}),
    ("validate_test_u_cold20", ["chambers.heater.wall.temperature=230 degC"],
     {"lidar.stroke", "p_tank.mean", "p_compression.max", "power.mean"}),
])
def test_perturbed_records_are_flagged_with_the_right_sign(record, sets, must_flag):
    """Records from a perturbed model (dry friction doubled; heater 20 K colder) compared with the nominal model:
    every indicator that the perturbation moves by more than 5 combined standard errors (reference: the
    periodic cycles of the perturbed and the nominal model, without the validation code) is flagged, and the
    error model - measured has the sign of nominal - perturbed."""
    result = validate(_study(record), base=DATA)
    rv = result.records[0]
    ref_nom, ref_pert = _reference([]), _reference(sets)
    checked = set()
    for key, v in rv.indicators.items():
        move = ref_pert[key] - ref_nom[key]
        if abs(move) > 5 * v["combined_std_error"]:
            checked.add(key)
            assert v["significant"], (key, move, v)
            assert math.copysign(1, v["error"]) == -math.copysign(1, move), (key, move, v["error"])
            # the error is the move, to the noise and a 10 % model-to-reference difference
            assert abs(v["error"] + move) < 4 * v["combined_std_error"] + 0.1 * abs(move), (key, move, v["error"])
    assert must_flag <= checked, (must_flag - checked)
    assert {k for k, v in rv.indicators.items() if v["significant"]} >= must_flag


# --------------------------------------------------------------------------------------------------
# the shipped studies, the report folder, verdicts
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("study", ["validate_w_hot", "validate_w_modified", "validate_u"])
def test_shipped_studies_run_and_write_the_report(study, tmp_path):
    out = tmp_path / study
    code = validate_command(str(ROOT / "studies" / f"{study}.yaml"), str(out))
    assert code == 0
    data = json.loads((out / "validation.json").read_text())
    assert data["passed"] and data["exit_code"] == 0
    for name in data["files"]:
        assert (out / name).exists(), name
    run = json.loads((out / "run.json").read_text())
    assert "flpee_opt_version" in run and "command" in run
    assert "parameters" in yaml.safe_load((out / "model_resolved.yaml").read_text())
    (rec,) = data["records"].values()
    assert rec["synthetic_truth"]["truth"]  # the records are synthetic and say so
    assert "Synthetic record" in (out / "report.md").read_text()
    inds = rec["indicators"]
    for v in inds.values():
        assert v["within_tolerance"]
        for key in ("absolute_error", "relative_error", "percentage_deviation", "measured_scatter"):
            assert key in v
    if study == "validate_w_hot":
        # the paper's gap at the bottom of the stroke is the float: the model without it misses by > 3 mm,
        # with the float model it agrees within 0.5 mm (the truth differs slightly from the model)
        b = inds["lidar_left.bottom"]
        assert b["model_without_float_artefact"] - b["measured"] > 3e-3
        assert b["absolute_error"] < 5e-4
        assert {"pv_validate_w_hot.png", "cycle_validate_w_hot.png", "overlay_validate_w_hot.png"} <= set(data["files"])
    if study == "validate_w_modified":
        r = inds["p_tank.rate_of_rise"]
        assert r["unit"] == "Pa/s" and 2e3 < r["measured"] < 5e3  # the tank rises ~3 kPa/s during start-up
        assert rec["prediction"] == "transient"


def test_model_that_does_not_run_gets_a_verdict(tmp_path):
    study = _study("validate_test_u_nominal", set={"chambers.heater.wall.temperature": "20 degC"})
    result = validate(study, tmp_path, base=DATA)
    rv = result.records[0]
    assert rv.verdict == "model_does_not_run" and "no self-sustained cycle" in rv.message
    assert rv.indicators == {} and result.exit_code == 1
    data = json.loads((tmp_path / "validation.json").read_text())
    assert data["records"][rv.name]["verdict"] == "model_does_not_run"
    assert "MODEL DOES NOT RUN" in (tmp_path / "report.md").read_text()


def test_measured_engine_that_does_not_run_gets_a_verdict(tmp_path):
    """A record of an engine at rest (constant level and pressures plus noise): no indicators, exit code 1,
    and the model is not even asked."""
    meta = yaml.safe_load((DATA / "validate_test_u_nominal.yaml").read_text())
    meta["engine"] = str(U_ENGINE)
    rng = np.random.default_rng(5)
    t = np.arange(0, 2.0, 0.002)
    cols = {"lidar": 0.3 * rng.standard_normal(len(t)), "p_compression": 101.3 + 0.1 * rng.standard_normal(len(t)),
            "p_tank": 60 + 0.05 * rng.standard_normal(len(t)), "power": rng.standard_normal(len(t))}
    import pandas as pd

    pd.DataFrame({"time_s": t, **cols}).to_csv(tmp_path / "rest.csv", index=False)
    (tmp_path / "rest.yaml").write_text(yaml.safe_dump(meta))
    result = validate(_study("rest"), base=tmp_path)
    rv = result.records[0]
    assert rv.verdict == "engine_does_not_run" and "does not run" in rv.message
    assert rv.pss is None and result.exit_code == 1


# --------------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------------
def _write_study(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _base_study() -> dict:
    return {"name": "bad", "engine": str(U_ENGINE), "records": [{"file": str(DATA / "validate_test_u_nominal.csv")}]}


def test_bad_study_errors_name_the_field_the_value_and_what_is_allowed(tmp_path):
    data = _base_study()
    data["records"][0]["prediction"] = "steady"
    with pytest.raises(ValidationStudyError) as exc:
        validate(_write_study(tmp_path, data))
    msg = str(exc.value)
    assert "records" in msg and "prediction" in msg and "steady" in msg and "periodic" in msg
    data = _base_study()
    data["tolerances"] = {"strok": "5 %"}
    with pytest.raises(ValidationStudyError, match=r"tolerances\.strok.*allowed.*stroke"):
        validate(_write_study(tmp_path, data))
    with pytest.raises(ValidationStudyError, match=r"tolerances\.top.*'2 kg'.*'m'"):
        parse_tolerance("2 kg", "m", "tolerances.top")
    data = _base_study()
    data["channels"] = {"p_tank": {"float_sink": "1e-4 s^2"}}
    with pytest.raises(ValidationStudyError, match=r"channels\.p_tank\.float_sink.*not a level"):
        validate(_write_study(tmp_path, data))
    data = _base_study()
    data["channels"] = {"lidr": {}}
    with pytest.raises(ValidationStudyError, match=r"lidr.*its channels"):
        validate(_write_study(tmp_path, data))
    data = _base_study()
    data["records"][0]["window"] = ["3 s", "1 s"]
    with pytest.raises(ValidationStudyError, match=r"records\.validate_test_u_nominal\.window: \[3, 1\] s must be an interval"):
        validate(_write_study(tmp_path, data))
    assert validate_command(str(_write_study(tmp_path, {"name": "x"})), str(tmp_path / "out")) == 2


def test_bad_records_get_the_loaders_errors(tmp_path):
    shutil.copy(DATA / "validate_test_u_nominal.yaml", tmp_path / "run.yaml")
    meta = yaml.safe_load((tmp_path / "run.yaml").read_text())
    meta["engine"] = str(U_ENGINE)
    (tmp_path / "run.yaml").write_text(yaml.safe_dump(meta))
    lines = (DATA / "validate_test_u_nominal.csv").read_text().splitlines()[:200]
    fields = lines[50].split(",")
    fields[1] = "nan"
    lines[50] = ",".join(fields)
    (tmp_path / "run.csv").write_text("\n".join(lines) + "\n")
    data = {"name": "bad", "engine": str(U_ENGINE), "records": [{"file": str(tmp_path / "run.csv")}]}
    with pytest.raises(RecordError, match=r"run\.csv: channel 'lidar': 1 missing/NaN sample, first at row 51"):
        validate(_write_study(tmp_path, data))
    assert validate_command(str(tmp_path / "study.yaml"), str(tmp_path / "out")) == 2


def test_params_overlay_validates_a_calibrated_model(tmp_path):
    """--params: the dry-friction record against the model with the overlay dry_force = 1 N (its truth): the
    flags of the nominal comparison disappear, every indicator within 3.5 combined standard errors."""
    overlay = tmp_path / "calibrated.yaml"
    overlay.write_text("parameters:\n  columns.main.friction.dry_force: 1 N\n")
    result = validate(_study("validate_test_u_dry2"), base=DATA, params=[overlay])
    rv = result.records[0]
    assert rv.engine.param_value("columns.main.friction.dry_force") == pytest.approx(1.0)
    for key, v in rv.indicators.items():
        assert abs(v["error_over_std_error"]) < 3.5, (key, v)


def test_cli_exit_codes(tmp_path):
    from typer.testing import CliRunner

    from flpee_opt.cli import app

    runner = CliRunner()
    data = _base_study()
    data["plots"] = False
    study = _write_study(tmp_path, data)
    ok = runner.invoke(app, ["validate", str(study), "--out", str(tmp_path / "ok")])
    assert ok.exit_code == 0, ok.output
    assert (tmp_path / "ok" / "report.md").exists() and (tmp_path / "ok" / "validation.json").exists()
    # a tolerance the noise alone exceeds (the nominal record's power is off by 0.6 %): exit code 1
    data["tolerances"] = {"power": "0.1 %"}
    tight = _write_study(tmp_path, data)
    fail = runner.invoke(app, ["validate", str(tight), "--out", str(tmp_path / "tight")])
    assert fail.exit_code == 1, fail.output
    report = json.loads((tmp_path / "tight" / "validation.json").read_text())
    assert report["records"]["validate_test_u_nominal"]["outside_tolerance"] == ["power.mean"]
    bad = runner.invoke(app, ["validate", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "m")])
    assert bad.exit_code == 2


@pytest.mark.slow
def test_shipped_test_record_is_reproduced_by_the_generator(tmp_path):
    """``python -m flpee_opt.validation.examples`` regenerates the shipped nominal test record: same instants and
    samples to the CSV's 9 significant digits (1e-6 relative), same metadata apart from the date (~8 s)."""
    import pandas as pd

    from flpee_opt.validation.examples import make

    (path,) = make(ROOT, ["validate_test_u_nominal"], out=tmp_path)
    new, old = pd.read_csv(path), pd.read_csv(DATA / "validate_test_u_nominal.csv")
    assert list(new.columns) == list(old.columns) and len(new) == len(old)
    for col in old.columns:
        assert np.allclose(new[col], old[col], rtol=1e-6, atol=1e-9 * max(1.0, float(np.abs(old[col]).max()))), col
    meta_new, meta_old = (yaml.safe_load(p.with_suffix(".yaml").read_text())
                          for p in (path, DATA / "validate_test_u_nominal.csv"))
    meta_new.pop("date"), meta_old.pop("date")
    meta_new.pop("engine"), meta_old.pop("engine")
    assert meta_new == meta_old


def test_sensor_offset_and_float_model_matter():
    """The shipped U record's lidar reads +1.5 mm too high and its float sinks at the bottom (k_f 5e-5 s^2):
    without the offset the top and bottom errors move by -1.5 mm (to 0.05 mm) and are flagged, the stroke does not
    move; the model without the float artefact sits > 2 mm above its bottom with it, which agrees within 0.5 mm."""
    study = yaml.safe_load((ROOT / "studies" / "validate_u.yaml").read_text())
    study["engine"] = str(ROOT / "models" / "u_engine.yaml")
    study["plots"] = False
    full = validate(StudyModel.model_validate(study), base=ROOT / "studies").records[0].indicators
    study["channels"]["lidar"] = {"float_sink": "5e-5 s^2"}
    no_offset = validate(StudyModel.model_validate(study), base=ROOT / "studies").records[0].indicators
    for key in ("lidar.top", "lidar.bottom"):
        assert no_offset[key]["error"] - full[key]["error"] == pytest.approx(-1.5e-3, abs=5e-5)
        assert no_offset[key]["significant"]
    assert no_offset["lidar.stroke"]["error"] == pytest.approx(full["lidar.stroke"]["error"], abs=5e-5)
    sink = full["lidar.bottom"]["model_without_float_artefact"] - full["lidar.bottom"]["model"]
    assert sink > 2e-3
    assert abs(full["lidar.bottom"]["error"]) < 0.5e-3  # with the float model the bottom agrees
