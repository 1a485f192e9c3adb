"""Dashboard view: transforms applied to a copy through the calibration module's steps, their export as a
study's preprocess block (which reproduces the view on the loaded record), indicators, and the model's cycle
for --engine."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml

from flpee_opt.calibration.records import RecordMeta, load_record
from flpee_opt.dashboard.reader import LiveRecord
from flpee_opt.dashboard.view import export_block, indicators, model_cycle, tile_cycle, view_record

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def live(tmp_path):
    src = ROOT / "tests" / "data" / "calib_tus12a_run1"
    shutil.copy(src.with_suffix(".csv"), tmp_path / "run.csv")
    (tmp_path / "run.yaml").write_text(src.with_suffix(".yaml").read_text().replace("../../models", str(ROOT / "models")))
    rec = LiveRecord(tmp_path / "run.csv")
    rec.poll()
    return rec


def test_view_steps_export_reproduce_the_view_on_the_record(live):
    before = live.csv_path.read_bytes()
    steps = [{"trim": {"start": 0.5, "end": 14.0}},
             {"remove_offset": {"channel": "p_tank", "window": [12.0, 14.0], "value": "0 kPa"}},
             {"lowpass": {"cutoff": 10.0}}, {"normalise": {}}]
    view, errors = view_record(live, steps)
    assert errors == []
    assert [h["step"] for h in view.history] == ["trim", "remove_offset", "lowpass"]
    text = export_block(steps)
    block = yaml.safe_load(text)["preprocess"]
    assert [next(iter(s)) for s in block] == ["trim", "remove_offset", "lowpass"]  # normalise: view only
    again = load_record(live.csv_path).apply(block)
    for ch in ("p_tank", "lidar"):
        np.testing.assert_allclose(again.values[ch], view.values[ch], rtol=0, atol=1e-12)
    assert live.csv_path.read_bytes() == before
    assert live.reading("p_tank")[0] == pytest.approx(4.03769911)  # the reader's samples are untouched


def test_a_bad_step_is_reported_and_the_others_still_apply(live):
    view, errors = view_record(live, [{"lowpass": {"cutoff": 80.0}}, {"trim": {"start": 1.0}}])
    assert len(errors) == 1 and "Nyquist" in errors[0]
    assert view.t[0] >= 1.0


def test_indicators_of_a_clean_swing():
    t = np.arange(0, 6, 0.002)
    x = 0.06 * np.sin(2 * np.pi * 5 * t) + 0.005
    p = 1.6e5 + 2e3 * np.cos(2 * np.pi * 5 * t)
    ind = indicators(t, {"lidar": x, "p": p}, "lidar", ["p"])
    assert ind["frequency_hz"] == pytest.approx(5.0, rel=1e-3)
    assert ind["stroke"] == pytest.approx(0.12, rel=1e-3)
    assert ind["top"] == pytest.approx(0.065, rel=1e-3) and ind["bottom"] == pytest.approx(-0.055, rel=1e-3)
    assert ind["p.max"] == pytest.approx(1.62e5, rel=1e-4) and ind["p.mean"] == pytest.approx(1.6e5, rel=1e-4)


def test_model_cycle_of_the_u_engine_on_the_record_channels():
    meta = RecordMeta.model_validate({"channels": {
        "lidar": {"quantity": "length", "unit": "mm", "noise": 0.3, "measures": {"branch": "hot"}},
        "p_tank": {"quantity": "pressure", "unit": "kPa", "noise": 0.05,
                   "measures": {"chamber": "tank", "quantity": "pressure", "reference": "gauge"}},
        "nowhere": {"quantity": "pressure", "unit": "kPa", "noise": 0.05,
                    "measures": {"chamber": "nowhere", "quantity": "pressure"}}}})
    cyc = model_cycle(str(ROOT / "models" / "u_engine.yaml"), {}, meta)
    assert cyc.status == "cycle", cyc.message
    assert 1 / cyc.period == pytest.approx(5.43, rel=0.02)  # the README's 5.426 Hz
    assert set(cyc.signals) == {"lidar", "p_tank"} and "nowhere" in cyc.unresolved["nowhere"]
    assert 0.5e5 < np.mean(cyc.signals["p_tank"]) < 0.7e5  # gauge: ~0.6 bar above the ambient
    t, sig = tile_cycle(cyc, 10.0, 9.0, 10.5)
    assert t[0] >= 9.0 and t[-1] <= 10.5 and np.all(np.diff(t) >= 0)
    k = np.searchsorted(t, 10.0)
    assert sig["lidar"][k] == pytest.approx(cyc.signals["lidar"][0], abs=1e-3)


def test_model_cycle_reports_an_engine_that_does_not_run():
    meta = RecordMeta.model_validate({"channels": {
        "lidar": {"quantity": "length", "unit": "mm", "noise": 0.3, "measures": {"branch": "tank_side"}}}})
    cyc = model_cycle(str(ROOT / "models" / "rigs" / "tus12a_tank_u.yaml"), {}, meta)
    assert cyc.status != "cycle" and cyc.message
