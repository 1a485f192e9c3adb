"""Experimental records: loading, validation errors, non-destructive preprocessing, synthetic generation.

References: the known contents of the shipped synthetic records (their metadata holds the truth: sensor
offsets, noise levels), unit conversions fixed by definition (1 kPa = 1000 Pa, 1 mm = 1e-3 m), and an
independent event-driven simulation for the synthetic generator.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from flpee_opt.calibration.records import RecordError, load_record, resolve_channel
from flpee_opt.calibration.synthetic import SyntheticChannel, SyntheticSpec, generate, synthetic_record
from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.simulate import Simulator

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
TUS12A = ROOT / "models" / "rigs" / "tus12a_tank_u.yaml"
TUS1 = ROOT / "models" / "rigs" / "tus1_open_u.yaml"


def _copy_record(tmp_path: Path, name: str = "calib_tus12a_run1") -> tuple[Path, Path]:
    csv, meta = tmp_path / f"{name}.csv", tmp_path / f"{name}.yaml"
    shutil.copy(DATA / f"{name}.csv", csv)
    text = yaml.safe_load((DATA / f"{name}.yaml").read_text())
    text["engine"] = str(TUS12A)
    meta.write_text(yaml.safe_dump(text, sort_keys=False))
    return csv, meta


def test_record_loads_in_si_with_raw_data_kept():
    rec = load_record(DATA / "calib_tus12a_run1.csv", engine=build_engine(load_model(TUS12A)))
    raw = pd.read_csv(DATA / "calib_tus12a_run1.csv")
    assert rec.channels == ["p_tank", "lidar"]
    np.testing.assert_allclose(rec.values["p_tank"], 1e3 * raw["p_tank"].to_numpy())  # kPa -> Pa
    np.testing.assert_allclose(rec.values["lidar"], 1e-3 * raw["lidar"].to_numpy())  # mm -> m
    assert rec.noise == {"p_tank": pytest.approx(20.0), "lidar": pytest.approx(5e-4)}
    assert rec.engine_path == TUS12A.resolve()
    assert not rec.raw["lidar"].flags.writeable and not rec.raw_t.flags.writeable
    assert rec.sample_period == pytest.approx(0.01, rel=0.01)  # 100 Hz with 1 ms jitter


def test_missing_channel_is_a_clear_error(tmp_path):
    csv, _ = _copy_record(tmp_path)
    pd.read_csv(csv).drop(columns=["lidar"]).to_csv(csv, index=False)
    with pytest.raises(RecordError, match=r"channel 'lidar' declared in .* missing from the CSV \(data columns: \['p_tank'\]\)"):
        load_record(csv)


def test_non_monotonic_time_is_a_clear_error(tmp_path):
    csv, _ = _copy_record(tmp_path)
    df = pd.read_csv(csv)
    df.iloc[[10, 11]] = df.iloc[[11, 10]].to_numpy()
    df.to_csv(csv, index=False)
    with pytest.raises(RecordError, match=r"time is not strictly increasing: decreasing time at row 13"):
        load_record(csv)


def test_nan_is_a_clear_error_and_drop_nan_masks_it(tmp_path):
    csv, _ = _copy_record(tmp_path)
    df = pd.read_csv(csv)
    df.loc[500, "p_tank"] = np.nan
    df.to_csv(csv, index=False)
    with pytest.raises(RecordError, match=r"channel 'p_tank': 1 missing/NaN sample, first at row 502 .* 'drop_nan'"):
        load_record(csv)
    rec = load_record(csv, allow_nan=True).apply([{"drop_nan": {}}])
    assert rec.history[-1] == {"step": "drop_nan", "samples_masked": 1}
    assert not rec.mask["p_tank"][500] and rec.mask["p_tank"].sum() == len(rec.t) - 1 and rec.mask["lidar"].all()


def test_unit_mismatch_is_a_clear_error(tmp_path):
    csv, meta = _copy_record(tmp_path)
    data = yaml.safe_load(meta.read_text())
    data["channels"]["lidar"]["unit"] = "bar"
    meta.write_text(yaml.safe_dump(data))
    with pytest.raises(RecordError, match=r"channel 'lidar': unit mismatch: 'bar' is not a length"):
        load_record(csv)
    # a quantity that does not match the model output it measures
    data["channels"]["lidar"].update(unit="kPa", quantity="pressure")
    meta.write_text(yaml.safe_dump(data))
    rec = load_record(csv)
    engine = build_engine(load_model(TUS12A))
    with pytest.raises(RecordError, match=r"unit mismatch: quantity 'pressure' \(Pa\) but the model output "
                                          r"'tank_side.level' is in 'm'"):
        resolve_channel(engine, "lidar", rec.meta.channels["lidar"])


def test_unknown_model_output_lists_the_outputs(tmp_path):
    csv, meta = _copy_record(tmp_path)
    data = yaml.safe_load(meta.read_text())
    data["channels"]["p_tank"]["measures"] = {"chamber": "buffer", "quantity": "pressure"}
    meta.write_text(yaml.safe_dump(data))
    with pytest.raises(RecordError, match=r"unknown chamber 'buffer' \(chambers of 'tus12a_tank_u': \['tank'\]\)"):
        load_record(csv, engine=build_engine(load_model(TUS12A)))


def test_preprocessing_is_non_destructive_and_recorded():
    rec = load_record(DATA / "calib_tus12a_run1.csv")
    raw_before = rec.raw["p_tank"].copy()
    values_before = rec.values["p_tank"].copy()
    out = (rec.trim(start=0.0, end=14.5)
              .remove_offset("p_tank", 12.0, 14.5, 0.0)
              .exclude(1.0, 1.5, channels=["lidar"], reason="test")
              .resample(50.0))
    # the original record and its raw data are unchanged
    np.testing.assert_array_equal(rec.raw["p_tank"], raw_before)
    np.testing.assert_array_equal(rec.values["p_tank"], values_before)
    assert out.raw is rec.raw
    assert [h["step"] for h in out.history] == ["trim", "remove_offset", "exclude", "resample"]
    # the removed offset is the sensor offset the record was generated with (0.15 kPa), within 3 standard errors
    step = out.history[1]
    truth = yaml.safe_load((DATA / "calib_tus12a_run1.yaml").read_text())["synthetic"]["channels"]["p_tank"]["offset"]
    assert step["offset_removed_si"] == pytest.approx(1e3 * truth, abs=3 * step["offset_std_error_si"])
    assert step["offset_std_error_si"] == pytest.approx(20.0 / np.sqrt(step["samples"]))
    t = rec.t[rec.t <= 14.5]
    assert out.history[2]["samples_masked"] == int(((t >= 1.0) & (t <= 1.5)).sum())  # ~0.5 s at 100 Hz
    assert out.sample_period == pytest.approx(0.02)
    assert not out.mask["lidar"][(out.t > 1.05) & (out.t < 1.45)].any()


def test_apply_parses_units_and_rejects_unknown_steps():
    rec = load_record(DATA / "calib_tus12a_run1.csv")
    out = rec.apply([{"trim": {"start": "0.5 s", "end": "10 s"}},
                     {"remove_offset": {"channel": "p_tank", "window": ["8 s", "10 s"], "value": "0 kPa"}}])
    assert out.t[0] >= 0.5 and out.t[-1] <= 10.0
    with pytest.raises(RecordError, match="unknown preprocessing step 'smooth'"):
        rec.apply([{"smooth": {}}])


def test_synthetic_record_matches_an_independent_simulation():
    """Noise-free synthetic channels equal the event-driven simulation at the sample instants, plus the stated
    offset, minus the float sink k_f max(0, a) (a: level acceleration)."""
    k_f, offset = 2e-3, 1.5  # s^2, mm
    spec = SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.0,
                                                      offset=offset, float_sink=k_f),
                                     SyntheticChannel("clean", {"branch": "left"}, "length", "mm", 0.0)],
                         t_end=5.0, rate=100.0, jitter=1e-3, seed=4, name="check")
    t, cols, meta = generate(spec)
    assert np.all(np.diff(t) > 0) and np.std(np.diff(t) - 0.01) > 1e-4  # jittered, monotonic
    engine = build_engine(load_model(TUS1))
    res = Simulator(engine).run(t_end=5.1, output_step=1e-3)
    level = 1e3 * np.interp(t, res.t, res.output("left.level"))
    # mm: a second simulation on another output grid (1 ms, linear interpolation error < 0.3 um) agrees within the
    # integration tolerance accumulated over the simulator's restarts (~ a few um over 5 s)
    np.testing.assert_allclose(cols["clean"], level, atol=5e-3)
    sink = cols["clean"] + offset - cols["lidar"]  # mm
    # independent acceleration: second differences of the simulated level on its 1 ms output grid (it jumps by
    # 2 F_dry / m = 0.036 m/s^2 when the friction reverses at the bottom: 0.04 mm of sink, hence the tolerance)
    tf = np.arange(0.0, 5.0, 1e-3)
    acc = np.gradient(np.gradient(np.interp(tf, res.t, res.output("left.level")), tf), tf)  # m/s^2
    ref = 1e3 * k_f * np.maximum(np.interp(t, tf, acc), 0.0)  # mm
    mid = slice(5, -5)
    np.testing.assert_allclose(sink[mid], ref[mid], atol=0.05)
    assert sink.max() == pytest.approx(ref.max(), rel=0.05)
    assert sink.max() > 1.0  # the float sinks by ~2 mm at the bottom of a 80 mm stroke
    assert meta.synthetic["channels"]["lidar"]["offset"] == offset


def test_synthetic_record_in_memory_validates_like_a_file():
    spec = SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.3)],
                         t_end=2.0, seed=1, name="mem")
    rec = synthetic_record(spec)
    assert rec.name == "mem" and len(rec.t) == 201
    assert rec.noise["lidar"] == pytest.approx(3e-4)
    # the noise has the stated standard deviation: residual against the noise-free truth
    _, clean, _ = generate(SyntheticSpec(str(TUS1), [SyntheticChannel("lidar", {"branch": "left"}, "length", "mm", 0.0)],
                                         t_end=2.0, seed=1, name="c"))
    assert np.std(rec.values["lidar"] - 1e-3 * clean["lidar"]) == pytest.approx(3e-4, rel=0.15)


def test_invalid_metadata_and_study_files_are_clear_errors(tmp_path):
    """Record metadata and study files are validated like engine files (flpee_opt.config): one line per problem
    with the dotted path, the message and the offending value; missing files and invalid YAML name the file."""
    from flpee_opt.calibration.study import StudyError, load_study

    csv, meta = _copy_record(tmp_path)
    data = yaml.safe_load(meta.read_text())
    data["channels"]["lidar"]["nosie"] = 0.5
    del data["channels"]["lidar"]["unit"]
    meta.write_text(yaml.safe_dump(data))
    with pytest.raises(RecordError) as info:
        load_record(csv)
    msg = str(info.value)
    assert msg.startswith(f"invalid record metadata {meta}:")
    assert "  - channels.lidar.unit: required field is missing" in msg
    assert "  - channels.lidar.nosie: unknown key (check the spelling) (got 0.5)" in msg
    meta.write_text("channels: [unclosed")
    with pytest.raises(RecordError, match=r"not valid YAML"):
        load_record(csv)
    meta.unlink()
    with pytest.raises(RecordError, match=r"record metadata .* does not exist \(a record is RUN.csv plus RUN.yaml\)"):
        load_record(csv)
    # a metadata 'set:' list entry that is not PATH=VALUE
    csv, meta = _copy_record(tmp_path)
    data = yaml.safe_load(meta.read_text())
    data["set"] = ["columns.main.initial.displacement"]
    meta.write_text(yaml.safe_dump(data))
    with pytest.raises(RecordError, match=r"set: .*'columns.main.initial.displacement': expected PATH=VALUE"):
        load_record(csv).overrides()
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({"name": "s", "engine": str(TUS12A), "records": [{"file": str(csv), "preproces": []},
                                                                                      {"name": "b"}],
                                     "channels": {"lidar": {"weigth": 2}}, "parameters": {}}))
    with pytest.raises(StudyError) as info:
        load_study(study)
    msg = str(info.value)
    assert msg.startswith(f"invalid study {study}:")
    assert "preproces: unknown key (check the spelling)" in msg
    assert "records.b: a record needs exactly one of 'file'" in msg  # list entries by name
    assert "channels.lidar.weigth: unknown key (check the spelling) (got 2)" in msg
    with pytest.raises(StudyError, match=r"study file .* does not exist"):
        load_study(tmp_path / "none.yaml")
    study.write_text("- a list")
    with pytest.raises(StudyError, match=r"the top level must be a mapping"):
        load_study(study)
