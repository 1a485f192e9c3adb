"""The calibration problem specification: the caller's objects are read, never changed; the problem keeps its own
resolved copies (bounds intersected with the engine's, a scale chosen); the result folder of a study carries
the resolved model."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from flpee_opt.calibration import ChannelFit, EstimatorOptions, FreeParameter, RecordFit, load_record
from flpee_opt.calibration.estimator import Estimator
from flpee_opt.calibration.layout import DecisionLayout
from flpee_opt.calibration.problem import CalibrationError, Problem

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
TUS1 = ROOT / "models" / "rigs" / "tus1_open_u.yaml"
DRY = "columns.main.friction.dry_force"
VISC = "columns.main.friction.viscous_coefficient"
X0 = "columns.main.initial.displacement"


def _inputs():
    rec = load_record(DATA / "calib_tus1_run1.csv").trim(0.0, 3.0)
    records = [RecordFit(rec, set={"columns.main.initial.displacement": "-80 mm"})]
    channels = [ChannelFit("lidar", offset="estimate", float_sink="estimate")]
    # open bounds and no scale: the problem intersects them with the engine's (friction >= 0) and picks a scale
    parameters = [FreeParameter(DRY, 0.05), FreeParameter(VISC, 0.3, 0.0, 5.0, scale=0.5),
                  FreeParameter(X0, None, -0.2, 0.0, per_record=True)]
    return records, channels, parameters, EstimatorOptions(interval=0.1, continuation=[2e-3])


def test_the_callers_objects_are_not_mutated():
    records, channels, parameters, options = _inputs()
    before = copy.deepcopy((channels, parameters, options, [(r.initial, r.set) for r in records]))
    est = Estimator(TUS1, records, channels, parameters, options, sets=dict(records[0].record.overrides()))
    est.initial_guess()
    assert (channels, parameters, options, [(r.initial, r.set) for r in records]) == before
    assert parameters[0].lower == -math.inf and parameters[0].scale is None
    # the problem's own copies carry the resolved bounds and scales
    resolved = {fp.path: fp for fp in est.problem.parameters}
    assert resolved[DRY].lower == 0.0 and resolved[DRY].upper == math.inf and resolved[DRY].scale == 0.05
    assert resolved[VISC].scale == 0.5
    assert resolved[X0].scale == pytest.approx(0.08) and resolved[X0].unit == "m"
    assert est.options is not options
    # the same objects serve a second problem unchanged
    Problem(TUS1, records, channels, parameters, options)
    assert (channels, parameters, options) == before[:3]


def test_decision_layout_order_names_and_bounds():
    records, channels, parameters, options = _inputs()
    layout = DecisionLayout(Problem(TUS1, records, channels, parameters, options))
    rec = records[0].record.name
    assert layout.names == [DRY, VISC, f"{X0}@{rec}", f"offset.{rec}.lidar", "float_sink.lidar"]
    assert [e.kind for e in layout.entries] == ["shared", "shared", "per_record", "offset", "float"]
    np.testing.assert_allclose(layout.q_init[:3], [1.0, 0.6, -1.0])
    assert layout.lbw[0] == 0.0 and layout.ubw[1] == pytest.approx(10.0)
    assert layout.records_of(0) is None and layout.records_of(2) == [0]
    s0, s1 = layout.node_slices[0]
    assert s0 == layout.nq and layout.n_w == s1
    assert layout.n_res == int(records[0].record.mask["lidar"].sum())


def test_invalid_specifications_are_clear_errors():
    records, channels, parameters, options = _inputs()
    with pytest.raises(CalibrationError, match="lies outside its bounds"):
        Problem(TUS1, records, channels, [FreeParameter(DRY, -1.0)], options)
    with pytest.raises(CalibrationError, match="listed twice"):
        Problem(TUS1, records, channels, [FreeParameter(DRY, 0.1), FreeParameter(DRY, 0.2)], options)
    with pytest.raises(CalibrationError, match="numerical setting"):
        Problem(TUS1, records, channels, [FreeParameter("smoothing.velocity_width", 1e-3)], options)
    with pytest.raises(CalibrationError, match="integrator 'euler'"):
        Problem(TUS1, records, channels, parameters, EstimatorOptions(integrator="euler"))


def test_study_result_folder_has_the_resolved_model(tmp_path):
    """``flpee calibrate`` writes model_resolved.yaml like ``flpee pss``: every parameter (SI value and unit) at
    the fitted values of the shared parameters, and the structure of the engine."""
    from flpee_opt.calibration import calibrate_command

    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "name": "short", "engine": str(TUS1),
        "records": [{"file": str(DATA / "calib_tus1_run1.csv"), "preprocess": [{"trim": {"end": "8 s"}}]}],
        "channels": {"lidar": {"offset": "estimate", "float_sink": "estimate"}},
        "parameters": {DRY: {"initial": "0.05 N", "lower": "0 N", "upper": "1 N"},
                       VISC: {"initial": "0.3 N*s/m", "lower": "0 N*s/m", "upper": "5 N*s/m"}},
        "plots": False}))
    out = tmp_path / "out"
    calibrate_command(str(study), str(out))
    import json

    result = json.loads((out / "calibration.json").read_text())
    resolved = yaml.safe_load((out / "model_resolved.yaml").read_text())
    assert "model_resolved.yaml" in result["files"]
    for path in (DRY, VISC):
        assert resolved["parameters"][path]["value"] == pytest.approx(result["parameters"][path]["estimate"],
                                                                      rel=1e-12)
    assert resolved["parameters"][DRY]["unit"] == "N"
    assert resolved["definition_si"]["columns"][0]["name"] == "main"
    # the stages as Estimator.solve states them: each once, the final width capped after the continuation
    from flpee_opt.calibration.estimator import FINAL_STAGE_MAX_ITER

    stages = result["solver"]["stages"]
    assert [s["stage"] for s in stages] == ["continuation", "final width"]
    assert [s["velocity_width_m_s"] for s in stages] == [1e-3, 1e-4]
    assert stages[1]["iterations"] <= FINAL_STAGE_MAX_ITER
    assert result["solver"]["iterations"] == sum(s["iterations"] for s in stages)
