"""Calibration fits on synthetic records with known truth (the acceptance figures of the calibration issue).

References: the truth the records were generated with (stored in their metadata), the realistic sensor noise
they carry, and statistical tolerances stated per test (2 standard errors and 3 %).  The records are made by
the event-driven simulator with exact stick-slip friction; the estimator fits a smoothed model and refines on
the exact one, so these tests also check that the smoothing does not bias the estimates.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from flpee_opt.calibration import (
    CalibrationError,
    ChannelFit,
    EstimatorOptions,
    FreeParameter,
    RecordFit,
    SyntheticChannel,
    SyntheticSpec,
    calibrate_command,
    fit,
    load_record,
    synthetic_record,
)
from flpee_opt.config import load_model

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
STUDIES = ROOT / "studies"
TUS1 = ROOT / "models" / "rigs" / "tus1_open_u.yaml"
TUS12A = ROOT / "models" / "rigs" / "tus12a_tank_u.yaml"
DRY = "columns.main.friction.dry_force"
VISC = "columns.main.friction.viscous_coefficient"
TURB = "columns.main.friction.turbulent_coefficient"
CD = "valves.discharge.discharge_coefficient"


def _truth(name: str) -> dict[str, float]:
    return yaml.safe_load((DATA / f"{name}.yaml").read_text())["synthetic"]["truth_si"]


def _assert_recovers(entry: dict, truth: float, label: str) -> None:
    err = entry["estimate"] - truth
    assert abs(err) <= 2.0 * entry["std_error"], f"{label}: {entry['estimate']:.6g} vs truth {truth:.6g} is " \
                                                 f"{err / entry['std_error']:+.2f} standard errors away"
    assert abs(err) <= 0.03 * abs(truth), f"{label}: relative error {err / truth:+.2%}"


# --------------------------------------------------------------------------------------------------
# TUS12a: the paper's two dry-friction values from depressurisation records (flpee calibrate end to end)
# --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tus12a_runs(tmp_path_factory):
    out = {}
    for study in ("calibrate_tus12a", "calibrate_tus12a_dry1"):
        folder = tmp_path_factory.mktemp(study)
        code = calibrate_command(str(STUDIES / f"{study}.yaml"), str(folder))
        out[study] = (code, folder, json.loads((folder / "calibration.json").read_text()))
    return out


def test_tus12a_fit_recovers_truth_and_writes_the_result_folder(tus12a_runs):
    code, folder, result = tus12a_runs["calibrate_tus12a"]
    assert code == 0
    truth = _truth("calib_tus12a_run1")
    for path in (DRY, CD):
        entry = result["parameters"][path]
        assert set(entry) >= {"estimate", "std_error", "initial"}
        _assert_recovers(entry, truth[path], path)
    assert result["identifiable"] and not result["warnings"]
    # residuals: white, at the stated noise level (20 Pa, 0.5 mm)
    assert result["residual_rms"]["p_tank"] == pytest.approx(20.0, rel=0.1)
    assert result["residual_rms"]["lidar"] == pytest.approx(5e-4, rel=0.1)
    assert all(ch["white"] for ch in result["residuals"]["calib_tus12a_run1"].values())
    # the lidar's sensor offset (+3 mm) and float gain (2e-3 s^2) are part of the measurement model
    meta = yaml.safe_load((DATA / "calib_tus12a_run1.yaml").read_text())["synthetic"]["channels"]["lidar"]
    off = result["nuisance"]["offset.calib_tus12a_run1.lidar"]
    assert off["estimate"] == pytest.approx(1e-3 * meta["offset"], abs=3 * off["std_error"])
    fl = result["nuisance"]["float_sink.lidar"]
    assert fl["estimate"] == pytest.approx(meta["float_sink_s2"], abs=3 * fl["std_error"])
    # correlation matrix: symmetric, unit diagonal
    corr = np.array(result["correlation"]["matrix"])
    np.testing.assert_allclose(corr, corr.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert result["solver"]["status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    assert result["solver"]["iterations"] > 0
    assert result["solver"]["wall_time_s"] > 0
    # the smoothed estimation model is far closer to the exact stick-slip model than the noise
    for ch in result["model_error"]["calib_tus12a_run1"].values():
        assert ch["rms_over_noise"] < 0.25
    # plots, the run record and the overlay exist; the overlay flows into the engine loader (--params)
    assert (folder / "fit_calib_tus12a_run1.png").stat().st_size > 10_000
    run = json.loads((folder / "run.json").read_text())
    assert run["study"] == "tus12a_dry_cd" and run["command"]
    assert run["flpee_opt_version"] and run["solver"]["iterations"] == result["solver"]["iterations"]
    model = load_model(TUS12A, params_files=[folder / "calibrated.yaml"])
    assert model.columns[0].friction.dry_force == pytest.approx(result["parameters"][DRY]["estimate"], rel=1e-6)
    assert model.valves[0].discharge_coefficient == pytest.approx(result["parameters"][CD]["estimate"], rel=1e-6)


def test_tus12a_dry_friction_values_of_the_paper_are_told_apart(tus12a_runs):
    """Figure 9 of the paper: dry friction 0.5 or 1.  Each record's estimate is within 2 standard errors and 3 %
    of its truth, and excludes the other value by more than 50 standard errors."""
    half = tus12a_runs["calibrate_tus12a"][2]["parameters"][DRY]
    one = tus12a_runs["calibrate_tus12a_dry1"][2]["parameters"][DRY]
    _assert_recovers(half, 0.5, "dry friction, 0.5 N record")
    _assert_recovers(one, 1.0, "dry friction, 1 N record")
    assert abs(half["estimate"] - 1.0) / half["std_error"] > 50
    assert abs(one["estimate"] - 0.5) / one["std_error"] > 50
    separation = abs(one["estimate"] - half["estimate"]) / math.hypot(one["std_error"], half["std_error"])
    assert separation > 100


# --------------------------------------------------------------------------------------------------
# TUS1: dry + viscous friction from free oscillations
# --------------------------------------------------------------------------------------------------
def test_tus1_two_release_records_recover_dry_and_viscous_friction(tmp_path):
    code = calibrate_command(str(STUDIES / "calibrate_tus1.yaml"), str(tmp_path))
    result = json.loads((tmp_path / "calibration.json").read_text())
    assert code == 0, result["warnings"]
    truth = _truth("calib_tus1_run1")
    # dry and viscous friction are strongly correlated (rho ~ -0.92), so their errors are judged jointly: the
    # Mahalanobis distance of (dry, viscous) from the truth lies inside the 95 % ellipse (chi2, 2 dof < 5.99);
    # each is within 3 standard errors and 3 %.  This is a regression check on a fixed dataset: the shipped
    # records' errors are +2.04 and -2.2 standard errors along the correlated direction (chi2 = 4.9, p = 0.09).
    # That draw is chance, not bias: the noise-free twins of these records are fitted to -0.02 / +0.01
    # standard errors, and over fresh seeds the z-scores have mean ~0 and the 2-sigma rate of N(0, 1) (both
    # tested below, slow).
    names = result["correlation"]["names"]
    z = np.array([(result["parameters"][p]["estimate"] - truth[p]) / result["parameters"][p]["std_error"]
                  for p in (DRY, VISC)])
    rho = result["correlation"]["matrix"][names.index(DRY)][names.index(VISC)]
    chi2 = (z[0] ** 2 - 2 * rho * z[0] * z[1] + z[1] ** 2) / (1 - rho ** 2)
    assert chi2 < 5.99
    for path, zk in zip((DRY, VISC), z):
        assert abs(zk) < 3.0
        assert abs(result["parameters"][path]["estimate"] - truth[path]) <= 0.03 * truth[path]
    # per-record release heights: the true ones (-78.6 and -51.3 mm), not the nominal ones in the metadata
    for name, true_x0 in (("calib_tus1_run1", -0.0786), ("calib_tus1_run2", -0.0513)):
        entry = result["per_record"][name]["columns.main.initial.displacement"]
        assert entry["initial"] in (-0.08, -0.05)
        assert entry["estimate"] == pytest.approx(true_x0, abs=3 * entry["std_error"])
    # two release heights separate dry from viscous friction below the 0.95 correlation limit
    assert abs(rho) < 0.95


def test_record_cut_from_a_run_with_free_initial_state():
    """A 15 s window cut out of the middle of a run: the state at its first sample is unknown (initial: free)."""
    rec = load_record(DATA / "calib_tus1_run1.csv").trim(5.0, 20.0)
    res = fit(TUS1, [RecordFit(rec, initial="free")], [ChannelFit("lidar", offset="estimate", float_sink="estimate")],
              [FreeParameter(DRY, 0.05, 0, 1), FreeParameter(VISC, 0.3, 0, 5)], sets=dict(rec.overrides()))
    truth = _truth("calib_tus1_run1")
    for path in (DRY, VISC):
        _assert_recovers(res.parameters[path], truth[path], path)
    assert {"initial.calib_tus1_run1.main.x", "initial.calib_tus1_run1.main.v"} <= set(res.nuisance)
    assert res.identifiable


# --------------------------------------------------------------------------------------------------
# honesty: unidentifiable setups, non-white residuals, solver failures
# --------------------------------------------------------------------------------------------------
TINY = {"columns.main.friction.dry_force": "0 N", "columns.main.initial.displacement": "-3 mm"}


def test_viscous_and_turbulent_from_one_tiny_record_are_flagged_not_identifiable(tmp_path):
    """At 3 mm amplitude the turbulent loss (c_t v|v|, v < 15 mm/s) is invisible next to the viscous one: the
    fit must say so (correlation > 0.95 or huge standard error) instead of returning confident numbers."""
    rec = synthetic_record(SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.3)],
                                         set=TINY, truth={TURB: "0.5 N*s^2/m^2"}, t_end=10.0, seed=7, name="tiny"))
    res = fit(TUS1, [RecordFit(rec)], [ChannelFit("lidar")],
              [FreeParameter(VISC, 0.2, 0.0, 5.0), FreeParameter(TURB, 1.0, 0.0, 100.0)], sets=TINY)
    assert not res.identifiable
    text = " ".join(res.warnings)
    assert "NOT IDENTIFIABLE" in text and TURB in text
    assert res.parameters[TURB]["std_error"] > 0.5 * 0.5  # the truth (0.5) is far inside the uncertainty
    # the same setup through a study: exit code 1 and no calibrated.yaml to feed into simulations
    csv = tmp_path / "tiny.csv"
    from flpee_opt.calibration.synthetic import generate, write_record

    t, cols, meta = generate(SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm",
                                                                        0.3)], set=TINY, truth={TURB: 0.5}, t_end=10.0,
                                           seed=7, name="tiny"))
    write_record(t, cols, meta, csv)
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "name": "tiny", "engine": str(TUS1), "records": [{"file": str(csv), "set": TINY}],
        "channels": {"lidar": {}},
        "parameters": {VISC: {"initial": 0.2, "lower": 0, "upper": 5}, TURB: {"initial": 1.0, "lower": 0, "upper": 100}}}))
    code = calibrate_command(str(study), str(tmp_path / "out"))
    assert code == 1
    assert not (tmp_path / "out" / "calibrated.yaml").exists()
    assert not json.loads((tmp_path / "out" / "calibration.json").read_text())["identifiable"]


def test_missing_float_artefact_gives_non_white_residual_warning():
    """A model without the float artefact converges, but its residuals are not white: the fit says so."""
    rec = load_record(DATA / "calib_tus1_run1.csv").trim(0.0, 12.0)
    res = fit(TUS1, [RecordFit(rec)], [ChannelFit("lidar", offset="estimate")],
              [FreeParameter(DRY, 0.05, 0, 1), FreeParameter(VISC, 0.3, 0, 5)],
              EstimatorOptions(check_model_error=False), sets=dict(rec.overrides()))
    stats = res.residuals["calib_tus1_run1"]["lidar"]
    assert not stats["white"] and stats["ljung_box_p"] < 1e-6
    assert any("not white" in w and "IPOPT converged" in w for w in res.warnings)


def test_solver_failure_is_a_clear_error():
    rec = load_record(DATA / "calib_tus1_run1.csv")
    with pytest.raises(CalibrationError, match=r"IPOPT failed with status 'Maximum_Iterations_Exceeded' .*raise "
                                               r"estimator.max_iter"):
        fit(TUS1, [RecordFit(rec)], [ChannelFit("lidar")], [FreeParameter(DRY, 0.05, 0, 1)],
            EstimatorOptions(max_iter=2, continuation=False, stick_schedule=False))


def test_bad_study_inputs_are_clear_errors(tmp_path, capsys):
    study = tmp_path / "bad.yaml"
    base = {"name": "bad", "engine": str(TUS1), "records": [{"file": str(DATA / "calib_tus1_run1.csv")}],
            "channels": {"lidar": {}}, "parameters": {DRY: {"initial": "0.05 N"}}}
    study.write_text(yaml.safe_dump({**base, "parameters": {"columns.main.friction.dry_forces": {"initial": 0.1}}}))
    assert calibrate_command(str(study), str(tmp_path / "o1")) == 2
    assert "unknown parameter 'columns.main.friction.dry_forces'" in capsys.readouterr().err
    study.write_text(yaml.safe_dump({**base, "channels": {"pressure": {}}}))
    assert calibrate_command(str(study), str(tmp_path / "o2")) == 2
    assert "channel ['pressure'] to fit appear in no record" in capsys.readouterr().err
    study.write_text(yaml.safe_dump({**base, "parameters": {DRY: {"initial": "0.05 bar"}}}))
    assert calibrate_command(str(study), str(tmp_path / "o3")) == 2
    assert "is not a force" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------------
# statistical coverage over fresh seeds (slow)
# --------------------------------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("seed", range(400, 410))
def test_tus12a_coverage_over_seeds(seed):
    spec = SyntheticSpec(str(TUS12A), [
        SyntheticChannel("p_tank", {"chamber": "tank", "quantity": "pressure", "reference": "gauge"}, "pressure",
                         "kPa", 0.02),
        SyntheticChannel("lidar", {"branch": "tank_side"}, "length", "mm", 0.5, offset=3.0, float_sink=2e-3)],
        truth={DRY: 0.5, CD: 0.65}, t_end=15.0, jitter=1e-3, seed=seed, name=f"s{seed}")
    res = fit(TUS12A, [RecordFit(synthetic_record(spec))],
              [ChannelFit("p_tank"), ChannelFit("lidar", offset="estimate", float_sink="estimate")],
              [FreeParameter(DRY, 0.8, 0, 5), FreeParameter(CD, 0.5, 0.05, 1)])
    for path, truth in ((DRY, 0.5), (CD, 0.65)):
        err = res.estimate(path) - truth
        assert abs(err) <= 3.0 * res.std_error(path)  # 3 sigma per seed; the 2-sigma rate is in docs/calibration.md
        assert abs(err) <= 0.03 * truth


TUS1_RELEASES = (("-80 mm", "-78.6 mm"), ("-50 mm", "-51.3 mm"))  # (nominal in the metadata, true)
TUS1_ENSEMBLE_SEEDS = [(7000 + 2 * k, 7001 + 2 * k) for k in range(12)]  # fixed before the first run; never tuned


def _tus1_two_records(seeds: tuple[int, int], add_noise: bool = True) -> list[RecordFit]:
    """The setup of studies/calibrate_tus1.yaml (lidar 0.3 mm, offset +1.5 mm, float 1e-3 s^2, jitter 1 ms)."""
    recs = []
    for k, (seed, (nominal, true)) in enumerate(zip(seeds, TUS1_RELEASES)):
        spec = SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.3, offset=1.5,
                                                          float_sink=1e-3)],
                             truth={DRY: "0.02 N", VISC: "0.1 N*s/m", "columns.main.initial.displacement": true},
                             set={"columns.main.initial.displacement": nominal}, jitter=1e-3, seed=seed,
                             name=f"r{k}", t_end=30.0, add_noise=add_noise)
        recs.append(RecordFit(synthetic_record(spec)))
    return recs


def _fit_tus1(recs: list[RecordFit]):
    return fit(TUS1, recs, [ChannelFit("lidar", offset="estimate", float_sink="estimate")],
               [FreeParameter(DRY, 0.05, 0, 1), FreeParameter(VISC, 0.3, 0, 5),
                FreeParameter("columns.main.initial.displacement", None, -0.2, 0.0, per_record=True)])


@pytest.mark.slow
def test_tus1_noise_free_fit_returns_the_truth():
    """Bias check: the noise-free twins of the shipped TUS1 records (same seeds, hence the same sample jitter;
    the metadata keeps the 0.3 mm noise as weights) must be fitted to the truth far inside one standard error.
    The standard error is that of the noisy records: the covariance of the noise-free fit scaled back to unit
    residual variance.  Measured: -0.024 (dry) and +0.008 (viscous) standard errors, -0.003 % / +0.002 %
    (+0.064 / +0.069 before the synthetic truth was integrated at rtol 1e-10).  Tolerance: 0.2 standard errors
    and 0.05 %."""
    res = _fit_tus1(_tus1_two_records((11, 12), add_noise=False))
    unit_scale = math.sqrt(res.information["residual_variance"])
    for path, truth in ((DRY, 0.02), (VISC, 0.1)):
        err = res.estimate(path) - truth
        z = err / (res.std_error(path) / unit_scale)
        assert abs(z) < 0.2, f"{path}: noise-free estimate {res.estimate(path):.8g} is {z:+.3f} standard errors off"
        assert abs(err) < 5e-4 * truth


@pytest.mark.slow
def test_tus1_two_records_coverage_over_seeds():
    """Coverage of the 2-standard-error intervals over an ensemble of fresh seeds (n = 12 pairs of records).

    Per seed: dry and viscous friction within 3 % of the truth.  Over the ensemble, per parameter (z = error /
    standard error; under a correct estimator z ~ N(0, 1) and the seeds are independent):
    * the number K of seeds with |z| > 2 follows Binomial(n, p0 = 0.0455); the test fails when K >= k_max + 1
      with P(K >= k_max + 1) < 1 %, i.e. k_max = 3 of 12 (P(K >= 4) = 0.16 %, P(K >= 3) = 1.5 %);
    * the same for the joint 95 % region of (dry, viscous) (chi2 with 2 dof > 5.99, p0 = 0.05): at most 3 of 12;
    * the mean z within 2.576 / sqrt(n) = 0.74 (99 %) of 0, so a bias of about one standard error would show;
    * sum z^2 inside the two-sided 99 % interval of chi2(n) = [3.07, 28.3]: standard errors neither too small
      nor too large (z standard deviation between 0.51 and 1.54).
    Measured over 24 other seeds (docs/calibration.md): mean z +0.09 / +0.08, standard deviation 1.03 / 1.00,
    1 of 24 beyond 2 per parameter, worst relative error 0.63 %."""
    from scipy.stats import binom, chi2

    n = len(TUS1_ENSEMBLE_SEEDS)
    p0 = 0.04550026389635839  # P(|N(0, 1)| > 2)
    k_max = int(binom.isf(0.01, n, p0))  # smallest k with P(K > k) <= 1 %
    assert k_max == 3
    zs, chis = [], []
    for seeds in TUS1_ENSEMBLE_SEEDS:
        res = _fit_tus1(_tus1_two_records(seeds))
        z = []
        for path, truth in ((DRY, 0.02), (VISC, 0.1)):
            err = res.estimate(path) - truth
            assert abs(err) <= 0.03 * truth, f"seeds {seeds}: {path} relative error {err / truth:+.2%}"
            z.append(err / res.std_error(path))
        names = res.correlation["names"]
        rho = res.correlation["matrix"][names.index(DRY)][names.index(VISC)]
        zs.append(z)
        chis.append((z[0] ** 2 - 2 * rho * z[0] * z[1] + z[1] ** 2) / (1 - rho ** 2))
    zs = np.array(zs)
    report = f"z per seed (dry, viscous): {np.round(zs, 2).tolist()}"
    for j, path in enumerate((DRY, VISC)):
        assert int(np.sum(np.abs(zs[:, j]) > 2.0)) <= k_max, f"{path}: too many |z| > 2; {report}"
        assert abs(zs[:, j].mean()) < 2.576 / math.sqrt(n), f"{path}: mean z {zs[:, j].mean():+.2f}; {report}"
        ss = float(np.sum(zs[:, j] ** 2))
        assert chi2.ppf(0.005, n) < ss < chi2.ppf(0.995, n), f"{path}: sum z^2 = {ss:.1f}; {report}"
    assert int(np.sum(np.array(chis) > chi2.ppf(0.95, 2))) <= int(binom.isf(0.01, n, 0.05)), report


def test_solver_failure_of_a_study_is_exit_1(tmp_path, capsys):
    """A well-posed study whose solver fails exits 1 with IPOPT's status (bad input exits 2)."""
    from flpee_opt.calibration import calibrate_command

    study = tmp_path / "stalls.yaml"
    study.write_text(yaml.safe_dump({
        "name": "stalls", "engine": str(TUS1), "records": [{"file": str(DATA / "calib_tus1_run1.csv")}],
        "channels": {"lidar": {}}, "parameters": {DRY: {"initial": "0.05 N", "lower": "0 N", "upper": "1 N"}},
        "estimator": {"max_iter": 2, "continuation": False, "stick_schedule": False}}))
    assert calibrate_command(str(study), str(tmp_path / "out")) == 1
    assert "IPOPT failed with status 'Maximum_Iterations_Exceeded'" in capsys.readouterr().err
