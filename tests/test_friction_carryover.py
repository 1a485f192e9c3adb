"""The friction carry-over study of issue 17 (studies/calibrate_friction_carryover.yaml, docs/friction.md).

A free decay of the open 40 mm U-tube (L = 0.883 m) computed from the exact laminar solution (the dominant root
of the characteristic equation with the Womersley pipe impedance, plus 0.1 mm noise) is fitted for the
oscillatory wall law's multiplier with the calibration API; with that multiplier the model predicts the exact
root's logarithmic decrement of a 30 mm U-tube of another length (L = 0.70 m) within 2 % (the acceptance)."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import flpee_opt as fl
from flpee_opt.calibration import load_record

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _study_module():
    spec = importlib.util.spec_from_file_location("friction_carryover", STUDIES / "friction_carryover.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_record_is_the_exact_dominant_mode(tmp_path):
    """The shipped record is what the generator writes (same seed), and its noise-free part is the exact root's
    mode: the residual against X0 exp(sigma t) cos(omega t) has the stated 0.1 mm standard deviation."""
    fc = _study_module()
    fresh = fc.write_record(tmp_path / "record.csv")
    assert fresh.read_text() == fc.RECORD.read_text()
    delta, f = fc.exact_root(fc.FIT_GEOMETRY)
    record = load_record(fc.RECORD)
    t, x = record.t, record.values["lidar"]  # SI (m)
    mode = fc.RELEASE * np.exp(-delta * f * t) * np.cos(2 * math.pi * f * t)
    assert np.std(x - mode) == pytest.approx(fc.NOISE, rel=0.05)  # 2001 samples: 1.6 % standard error
    assert abs(np.mean(x - mode)) < 4 * fc.NOISE / math.sqrt(t.size)


def test_multiplier_fitted_at_40_mm_predicts_the_exact_decrement_at_30_mm():
    fc = _study_module()
    result = fl.calibrate(str(fc.STUDY))
    assert result.identifiable
    est = result.parameters["columns.u.friction.wall_multiplier"]
    # the exact solution is laminar: the fitted multiplier of the laminar law is 1 to the law's own error
    # (a real-frequency law on a decaying oscillation: ~zeta in the added mass, see docs/friction.md)
    assert est["estimate"] == pytest.approx(1.0, abs=0.02)
    out = fc.predict(est["estimate"])
    delta_ref, f_ref = fc.exact_root(fc.PREDICT_GEOMETRY)
    assert out["decrement_exact"] == delta_ref
    assert abs(out["decrement_error"]) < 0.02, out  # acceptance: 2 %
    assert out["frequency_hz"] == pytest.approx(f_ref, rel=2e-3)
