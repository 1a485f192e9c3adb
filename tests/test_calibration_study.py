"""The estimator block of a calibration study file has one definition, the fields of ``EstimatorOptions``: every
option can be set in a study, with units where it is a quantity, and a study without the block runs with the
options' defaults."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from flpee_opt.calibration import EstimatorOptions
from flpee_opt.calibration.study import EstimatorEntry, StudyError, build_problem, estimator_options, load_study

ROOT = Path(__file__).resolve().parents[1]
TUS1 = ROOT / "models" / "rigs" / "tus1_open_u.yaml"
RECORD = ROOT / "tests" / "data" / "calib_tus1_run1.csv"


def _study(tmp_path: Path, estimator: dict | None) -> Path:
    data = {"name": "s", "engine": str(TUS1), "records": [{"file": str(RECORD)}], "channels": {"lidar": {}},
            "parameters": {"columns.main.friction.dry_force": {"initial": "0.05 N"}}}
    if estimator is not None:
        data["estimator"] = estimator
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_study_schema_is_the_options_dataclass():
    assert list(EstimatorEntry.model_fields) == [f.name for f in dataclasses.fields(EstimatorOptions)]
    assert estimator_options(EstimatorEntry()) == EstimatorOptions()


def test_estimator_block_with_units_and_auto(tmp_path):
    study, base = load_study(_study(tmp_path, {
        "interval": "50 ms", "velocity_width": "0.2 mm/s", "substeps": "auto", "continuation": [2e-3, 1e-3],
        "max_iter": 40, "correlation_limit": 0.9}))
    options = build_problem(study, base)["options"]
    assert options == EstimatorOptions(interval=pytest.approx(0.05), velocity_width=pytest.approx(2e-4),
                                       substeps=None, continuation=[2e-3, 1e-3], max_iter=40,
                                       correlation_limit=0.9)
    study, base = load_study(_study(tmp_path, {"substeps": 4, "interval": 0.2}))
    options = build_problem(study, base)["options"]
    assert options.substeps == 4 and options.interval == 0.2
    study, base = load_study(_study(tmp_path, None))
    assert build_problem(study, base)["options"] == EstimatorOptions()


def test_estimator_block_errors_name_the_field(tmp_path):
    study, base = load_study(_study(tmp_path, {"interval": "5 kg"}))
    with pytest.raises(StudyError, match=r"^estimator.interval: '5 kg' is not a time"):
        build_problem(study, base)
    with pytest.raises(StudyError, match=r"estimator.intervl: unknown key \(check the spelling\) \(got 1\)"):
        load_study(_study(tmp_path, {"intervl": 1}))
    with pytest.raises(StudyError, match=r"estimator.substeps.literal\['auto'\]: Input should be 'auto' \(got 'many'\)"):
        load_study(_study(tmp_path, {"substeps": "many"}))
