"""flpee dashboard: option checks (exit code 2 with a message naming the option) and --replay end to end."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from flpee_opt.dashboard.cli import register

ROOT = Path(__file__).resolve().parents[1]


def _app() -> typer.Typer:
    app = typer.Typer()

    @app.callback()
    def main() -> None:
        """test app"""

    register(app)
    return app


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(("args", "message"), [
    (["/nonexistent/records"], "RECORDS_DIR '/nonexistent/records' does not exist"),
    (["README.md"], "is not a folder"),
    (["tests/data", "--port", "0"], "--port 0: a TCP port is 1..65535"),
    (["tests/data", "--port", "70000"], "--port 70000"),
    (["tests/data", "--engine", "models/none.yaml"], "--engine 'models/none.yaml': no such engine file"),
    (["tests/data", "--engine", "README.md"], "--engine 'README.md'"),
    ([], "give RECORDS_DIR"),
    (["--replay", "tests/data/none.csv"], "--replay 'tests/data/none.csv': no such CSV file"),
    (["tests/data", "--replay", "tests/data/calib_tus1_run1.csv"], "already exists"),
    (["tests/data", "--speed", "0", "--replay", "x.csv"], "--speed 0"),
])
def test_bad_options_exit_2_with_a_message(args, message, monkeypatch):
    monkeypatch.chdir(ROOT)
    res = CliRunner().invoke(_app(), ["dashboard", *args])
    assert res.exit_code == 2
    assert message in res.output


def test_port_in_use_is_an_option_error(monkeypatch):
    monkeypatch.chdir(ROOT)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        res = CliRunner().invoke(_app(), ["dashboard", "tests/data", "--port", str(port)])
    assert res.exit_code == 2 and f"--port {port}: cannot listen" in res.output


def test_replay_streams_a_record_at_its_rate_into_the_followed_folder(tmp_path):
    src = tmp_path / "src" / "short.csv"
    src.parent.mkdir()
    data = ROOT / "tests" / "data" / "calib_tus1_run1"
    src.write_bytes(b"".join(data.with_suffix(".csv").read_bytes().splitlines(keepends=True)[:151]))  # 1.5 s
    src.with_suffix(".yaml").write_text(data.with_suffix(".yaml").read_text())
    folder = tmp_path / "live"
    folder.mkdir()
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "flpee_opt.dashboard", str(folder), "--port", str(port),
                             "--replay", str(src)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        dest = folder / "short.csv"
        deadline = time.monotonic() + 30
        while not dest.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert dest.exists(), "the replay did not start"
        t_start = time.monotonic()
        sizes = []
        while dest.read_bytes() != src.read_bytes() and time.monotonic() - t_start < 10:
            sizes.append(len(dest.read_bytes()))
            time.sleep(0.1)
        elapsed = time.monotonic() - t_start
        assert dest.read_bytes() == src.read_bytes()  # a finished replay is the record, byte for byte
        assert 1.0 < elapsed < 4.0  # 1.5 s of record at its own 100 Hz
        assert len(set(sizes)) > 5  # it grew in steps
        assert (folder / "short.yaml").exists()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
            assert r.status == 200
    finally:
        proc.terminate()
        proc.wait(10)
