"""Dashboard anomaly rules on constructed data: each rule fires on its anomaly (naming channel, time and rule)
and stays quiet on clean data; the live reader never modifies what it reads; the replay copies a record."""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
import pytest

from flpee_opt.calibration.records import RecordMeta
from flpee_opt.config import load_model
from flpee_opt.dashboard.anomalies import AnomalyMonitor, channel_limits, noise_residuals
from flpee_opt.dashboard.reader import ChannelScale, LiveRecord

ROOT = Path(__file__).resolve().parents[1]
RIG = ROOT / "models" / "rigs" / "tus12a_tank_u.yaml"  # branch tank_side: 1000 mm high, rest level 500 mm
RATE = 100.0


def _meta(**extra_p) -> RecordMeta:
    return RecordMeta.model_validate({
        "record": "constructed", "acquisition_rate": "100 Hz",
        "channels": {
            "p_tank": {"quantity": "pressure", "unit": "kPa", "noise": 0.02, "range": [-5, 20],
                       "measures": {"chamber": "tank", "quantity": "pressure", "reference": "gauge"}, **extra_p},
            "lidar": {"quantity": "length", "unit": "mm", "noise": 0.5, "measures": {"branch": "tank_side"}},
        }})


def _clean(n: int = 1500, seed: int = 0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A running engine as it should look (SI): a 2 Hz level swing of +-80 mm, a tank at 6 kPa gauge
    with a 1 kPa cycle ripple, white noise at the declared levels, a 1 ms clock jitter."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE + rng.uniform(-1e-3, 1e-3, n)
    t[0] = 0.0
    lidar = 0.08 * np.sin(2 * np.pi * 2 * t) + rng.normal(0, 0.5e-3, n)
    p = 6000 + 1000 * np.sin(2 * np.pi * 2 * t + 1) + rng.normal(0, 20, n)
    return t, {"p_tank": p, "lidar": lidar}


def _monitor(meta: RecordMeta, config=None) -> AnomalyMonitor:
    scales = {k: ChannelScale.from_meta(k, m) for k, m in meta.channels.items()}
    return AnomalyMonitor(channel_limits(meta, scales, config), "time_s", 1 / RATE)


def _run(monitor: AnomalyMonitor, t, values, chunk: int = 37):
    """Feed the samples in chunks, as a growing file delivers them."""
    for k in range(chunk, len(t) + chunk, chunk):
        monitor.update(t[:k], {c: v[:k] for c, v in values.items()})
    return monitor.flags


def _only(flags, rule):
    return [f for f in flags if f.rule == rule]


def test_clean_data_raises_no_flag():
    config = load_model(RIG)
    meta = _meta(steady=True)
    t, v = _clean()
    assert _run(_monitor(meta, config), t, v) == []


def test_shipped_records_raise_no_flag():
    for csv in sorted((ROOT / "tests" / "data").glob("calib_*.csv")):
        live = LiveRecord(csv)
        live.poll()
        config = load_model((csv.parent / live.meta.engine).resolve())
        mon = AnomalyMonitor(channel_limits(live.meta, live.channels, config), "time_s", 0.01)
        assert _run(mon, live.time(), live.values_si()) == [], csv.name


def test_noise_residual_has_the_noise_level_despite_motion_and_jitter():
    t, v = _clean(n=5000)
    r = noise_residuals(t, v["lidar"])
    assert np.sqrt(np.nanmean(r**2)) == pytest.approx(0.5e-3, rel=0.1)


def test_noise_burst_is_flagged_on_its_channel_and_time():
    t, v = _clean()
    burst = (t >= 8.0) & (t < 9.0)
    v["lidar"] = v["lidar"] + np.where(burst, np.random.default_rng(1).normal(0, 5e-3, len(t)), 0)
    flags = _run(_monitor(_meta()), t, v)
    assert [f.rule for f in flags] == ["noise"]
    f = flags[0]
    assert f.channel == "lidar" and 7.5 <= f.t <= 8.1 and 8.9 <= f.t_end <= 9.6
    assert "declared 0.5 mm" in f.message


def test_nan_is_flagged():
    t, v = _clean()
    v["p_tank"][700:703] = np.nan
    flags = _run(_monitor(_meta()), t, v)
    nan = _only(flags, "nan")
    assert len(nan) == 1 and nan[0].channel == "p_tank"
    assert nan[0].t == pytest.approx(t[700]) and nan[0].t_end == pytest.approx(t[702])
    assert _only(flags, "noise") == []  # the residuals next to a NaN are left out, not inflated


@pytest.mark.parametrize("kind", ["repeated", "decreasing"])
def test_timestamp_repeated_or_going_back_is_flagged(kind):
    t, v = _clean()
    t = t.copy()
    t[900] = t[899] if kind == "repeated" else t[899] - 0.5
    flags = _run(_monitor(_meta()), t, v)
    ts = _only(flags, "timestamp")
    assert len(ts) == 1 and ts[0].channel == "time_s" and ts[0].row == 900
    assert ts[0].t == pytest.approx(t[900]) and kind in ts[0].message


def test_gap_is_flagged():
    t, v = _clean()
    t = np.concatenate([t[:600], t[600:] + 0.4])
    flags = _run(_monitor(_meta()), t, v)
    gaps = _only(flags, "gap")
    assert len(gaps) == 1 and gaps[0].channel == "time_s" and gaps[0].t == pytest.approx(t[600])
    assert [f.rule for f in flags] == ["gap"]


def test_drift_of_a_steady_channel_is_flagged_and_not_otherwise():
    t, v = _clean()
    drift = np.clip(t - 8.0, 0, None) * 500.0  # +0.5 kPa/s from t = 8 s
    v["p_tank"] = v["p_tank"] + drift
    flags = _run(_monitor(_meta(steady="0.5 kPa")), t, v)
    d = _only(flags, "drift")
    assert len(d) == 1 and d[0].channel == "p_tank" and 8.0 <= d[0].t <= 10.0
    assert "allowed 0.5 kPa" in d[0].message
    # not declared steady: no drift flag; and the same data without the drift: none either
    assert _only(_run(_monitor(_meta()), t, v), "drift") == []
    t, v = _clean()
    assert _only(_run(_monitor(_meta(steady=True)), t, v), "drift") == []


def test_out_of_sensor_range_is_flagged():
    t, v = _clean()
    v["p_tank"][1000:1010] = 25e3  # 25 kPa on a 20 kPa gauge
    flags = _run(_monitor(_meta()), t, v)
    r = _only(flags, "range")
    assert len(r) == 1 and r[0].channel == "p_tank" and r[0].t == pytest.approx(t[1000])
    assert "outside the sensor range [-5 kPa, 20 kPa]" in r[0].message


def test_level_outside_the_cylinder_is_flagged():
    config = load_model(RIG)
    t, v = _clean()
    v["lidar"] = v["lidar"].copy()
    v["lidar"][1200:1205] = 0.55  # 550 mm above the rest level of a 1000 mm cylinder filled to 500 mm
    flags = _run(_monitor(_meta(), config), t, v)
    c = _only(flags, "cylinder")
    assert len(c) == 1 and c[0].channel == "lidar" and c[0].t == pytest.approx(t[1200])
    assert "above the top" in c[0].message
    assert _only(_run(_monitor(_meta()), t, v), "cylinder") == []  # no engine file: no cylinder to check


def test_live_reader_takes_complete_lines_only_and_never_writes(tmp_path):
    src = ROOT / "tests" / "data" / "calib_tus12a_run1"
    csv = tmp_path / "run.csv"
    (tmp_path / "run.yaml").write_text(src.with_suffix(".yaml").read_text().replace("../../models", str(ROOT / "models")))
    lines = src.with_suffix(".csv").read_bytes().splitlines(keepends=True)
    csv.write_bytes(b"".join(lines[:11]) + lines[11][:7])  # header, 10 rows and half a row
    before = (hashlib.sha256(csv.read_bytes()).hexdigest(), csv.stat().st_mtime_ns)
    live = LiveRecord(csv)
    assert live.poll() == 10
    assert (hashlib.sha256(csv.read_bytes()).hexdigest(), csv.stat().st_mtime_ns) == before
    with open(csv, "ab") as fh:
        fh.write(lines[11][7:] + b"".join(lines[12:21]))
    assert live.poll() == 10 and len(live) == 20
    assert live.time()[10] == pytest.approx(float(lines[11].split(b",")[0]))
    with open(csv, "ab") as fh:
        fh.write(b"0.25,oops,\n")  # a bad row: NaNs, kept for the rules
    assert live.poll() == 1 and math.isnan(live.reading("p_tank")[-1]) and math.isnan(live.reading("lidar")[-1])
    csv.write_bytes(b"".join(lines[:4]))  # rewritten shorter: read again
    assert live.poll() == -1 and len(live) == 3


def test_replay_copies_the_record_byte_for_byte(tmp_path):
    from flpee_opt.dashboard.replay import ReplayError, prepare, stream

    src_csv = ROOT / "tests" / "data" / "calib_tus1_run1.csv"
    short = tmp_path / "src" / "short.csv"
    short.parent.mkdir()
    short.write_bytes(b"".join(src_csv.read_bytes().splitlines(keepends=True)[:51]))  # 0.5 s at 100 Hz
    short.with_suffix(".yaml").write_text(src_csv.with_suffix(".yaml").read_text())
    src, dest = prepare(short, tmp_path / "out")
    import time

    t0 = time.monotonic()
    assert stream(src, dest, speed=2.0, batch_s=0.02) == 50
    assert 0.2 <= time.monotonic() - t0 < 2.0  # 0.5 s of record at 2x: about 0.25 s
    assert dest.read_bytes() == short.read_bytes()
    with pytest.raises(ReplayError, match="already exists"):
        prepare(short, tmp_path / "out")
