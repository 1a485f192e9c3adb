"""End-to-end: the dashboard on a free local port, driven by headless Chromium (Debian's package, through
Playwright), while the test appends rows to a record: the rows appear, injected anomalies (a noise burst, a
NaN, a timestamp going back) are flagged with their channel and time, a transform is applied to the view
only, the page loads nothing from outside localhost, and the files on disk stay byte for byte as written.
A screenshot is saved (tmp path, and results/test-artefacts/dashboard.png)."""

from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]

playwright_api = pytest.importorskip("playwright.sync_api", reason="playwright is installed by the dev extra")
if not Path(CHROMIUM).exists():  # pragma: no cover - .ci/run installs it
    pytest.skip("Debian's chromium is not installed (.ci/run installs it: apt-get install chromium)",
                allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def records(tmp_path):
    """A records folder with one run being acquired: its metadata and the first 300 rows."""
    folder = tmp_path / "records"
    folder.mkdir()
    src = ROOT / "tests" / "data" / "calib_tus12a_run1"
    meta = src.with_suffix(".yaml").read_text().replace("../../models", str(ROOT / "models"))
    (folder / "bench_run.yaml").write_text(meta)
    lines = src.with_suffix(".csv").read_bytes().splitlines(keepends=True)
    csv = folder / "bench_run.csv"
    csv.write_bytes(b"".join(lines[:301]))
    return folder, csv, lines


@pytest.fixture
def dashboard(records):
    folder = records[0]
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "flpee_opt.dashboard", str(folder), "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    url = f"http://127.0.0.1:{port}/"
    deadline = time.monotonic() + 30
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            out = proc.stdout.read().decode() if proc.poll() is not None else ""
            proc.kill()
            pytest.fail(f"the dashboard did not start: {out}")
        time.sleep(0.2)
    yield url
    proc.terminate()
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:  # pragma: no cover
        proc.kill()


def _append(csv: Path, rows: list[bytes]) -> None:
    with open(csv, "ab") as fh:
        fh.write(b"".join(rows))


def _text(page, selector: str) -> str:
    return page.locator(selector).first.inner_text()


def _wait_text(page, selector: str, pattern: str, timeout: float = 15.0) -> str:
    deadline = time.monotonic() + timeout
    text = ""
    while time.monotonic() < deadline:
        text = _text(page, selector) if page.locator(selector).count() else ""
        if re.search(pattern, text):
            return text
        page.wait_for_timeout(200)
    raise AssertionError(f"{selector}: {pattern!r} not shown within {timeout} s (shows {text!r})")


def test_dashboard_follows_a_growing_record(dashboard, records, tmp_path):
    folder, csv, lines = records
    yaml_before = (folder / "bench_run.yaml").read_bytes()
    written = bytearray(csv.read_bytes())
    external: list[str] = []
    with playwright_api.sync_playwright() as pw:
        ctx = pw.chromium.launch_persistent_context(tempfile.mkdtemp(prefix="flpee-chromium-"), headless=True,
                                                    executable_path=CHROMIUM, args=FLAGS,
                                                    viewport={"width": 1400, "height": 1000})
        try:
            page = ctx.new_page()
            page.on("request", lambda r: external.append(r.url)
                    if not re.match(r"^(https?|wss?)://(127\.0\.0\.1|localhost)[:/]|^(data|blob):", r.url) else None)
            page.goto(dashboard)
            _wait_text(page, ".live-status", r"samples: 300\b")
            assert "p_tank" in _text(page, "table.channel-meta") and "piezoresistive" in _text(page, "table.channel-meta")
            assert "no anomaly" in _text(page, ".anomalies-none")

            # rows arrive: clean ones first
            _append(csv, lines[301:501])
            written += b"".join(lines[301:501])
            t500 = float(lines[500].split(b",")[0])
            _wait_text(page, ".live-status", rf"samples: 500\b.*last t = {t500:.4g} s")

            # then a noise burst on p_tank (1 s of +-1 kPa), a NaN on the lidar, a timestamp going back
            rng = np.random.default_rng(3)
            rows = []
            for k in range(501, 701):
                t, p, lid = lines[k].decode().strip().split(",")
                if 520 <= k < 620:
                    p = f"{float(p) + rng.normal(0, 1.0):.6g}"
                if k == 650:
                    lid = "nan"
                if k == 680:
                    t = f"{float(t) - 1.0:.9g}"
                rows.append(f"{t},{p},{lid}\n".encode())
            t_burst = float(lines[520].split(b",")[0])
            t_nan = float(lines[650].split(b",")[0])
            t_back = float(rows[680 - 501].split(b",")[0])
            for k in range(0, len(rows), 50):  # in pieces, as an acquisition writes
                _append(csv, rows[k:k + 50])
                page.wait_for_timeout(150)
            written += b"".join(rows)
            _wait_text(page, ".live-status", r"samples: 700\b")
            flags = _wait_text(page, "table.anomalies", r"timestamp[\s\S]*", timeout=10)
            _wait_text(page, "table.anomalies", r"noise")
            table = page.locator("table.anomalies tr")
            got = [table.nth(i).inner_text().split("\t") for i in range(1, table.count())]
            by_rule = {r[2].strip(): (float(r[0].split("..")[0]), r[1].strip(), r[3]) for r in got}
            assert by_rule["noise"][1] == "p_tank" and abs(by_rule["noise"][0] - t_burst) <= 0.55
            assert by_rule["nan"][1] == "lidar" and abs(by_rule["nan"][0] - t_nan) < 0.011
            assert by_rule["timestamp"][1] == "time_s" and abs(by_rule["timestamp"][0] - t_back) < 1e-3
            assert "decreasing" in by_rule["timestamp"][2]
            assert set(by_rule) == {"noise", "nan", "timestamp"}, flags

            # a transform, applied to the view only and exported as a study's preprocess block
            page.get_by_label("low-pass cutoff (Hz)").fill("5")
            page.get_by_role("button", name="apply to the view").click()
            _wait_text(page, "pre", r"lowpass:.*cutoff: 5")
            steps = _wait_text(page, "ul", r"lowpass")
            assert "drop_nan" in steps  # the NaN is masked for the filter, in the view only

            # a new file is a new run: the page follows it, with its own metadata and samples
            second = folder / "bench_run2.csv"
            (folder / "bench_run2.yaml").write_text(
                (folder / "bench_run.yaml").read_text().replace("record: calib_tus12a_run1", "record: second_run"))
            second.write_bytes(b"".join(lines[:121]))
            _wait_text(page, "table.run-meta", r"second_run")
            _wait_text(page, ".live-status", r"samples: 120\b.*flags: 0")
            page.get_by_role("combobox").first.select_option(label="calib_tus12a_run1 (bench_run.csv)")  # back
            _wait_text(page, ".live-status", r"samples: 700\b.*flags: 3")

            page.wait_for_timeout(500)
            shot = tmp_path / "dashboard.png"
            page.screenshot(path=str(shot), full_page=True)
            keep = ROOT / "results" / "test-artefacts"
            keep.mkdir(parents=True, exist_ok=True)
            shutil.copy(shot, keep / "dashboard.png")
        finally:
            ctx.close()
    assert external == []
    assert csv.read_bytes() == bytes(written)  # unchanged byte for byte: only the test wrote
    assert (folder / "bench_run.yaml").read_bytes() == yaml_before
    assert second.read_bytes() == b"".join(lines[:121])
    assert sorted(p.name for p in folder.iterdir()) == ["bench_run.csv", "bench_run.yaml", "bench_run2.csv",
                                                        "bench_run2.yaml"]
