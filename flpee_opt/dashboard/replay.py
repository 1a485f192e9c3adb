"""Replay an existing record as if it were being acquired: its metadata first, then its CSV lines appended at
the record's own pace (the time column, or the ``acquisition_rate`` when times are unusable), for
demonstrations and tests.  The lines are copied byte for byte, so a finished replay equals the source CSV.

``python -m flpee_opt.dashboard.replay RECORD.csv OUT_DIR [--speed 2]`` (or ``flpee dashboard --replay``).
"""

from __future__ import annotations

import argparse
import math
import threading
import time
from pathlib import Path

import yaml

from ..calibration.records import load_metadata
from ..units import UnitError, to_si


class ReplayError(ValueError):
    pass


def _lines(csv_path: Path) -> tuple[bytes, list[bytes]]:
    data = Path(csv_path).read_bytes()
    lines = data.splitlines(keepends=True)
    if lines and not lines[-1].endswith(b"\n"):
        lines[-1] += b"\n"
    k = 0
    while k < len(lines) and (not lines[k].strip() or lines[k].lstrip().startswith(b"#")):
        k += 1
    if k >= len(lines):
        raise ReplayError(f"{csv_path}: no header line")
    return b"".join(lines[: k + 1]), lines[k + 1:]


def prepare(record: str | Path, out_dir: str | Path, name: str | None = None) -> tuple[Path, Path]:
    """Check the record and the destination; write the sidecar YAML there (``engine`` made absolute).
    Returns (source CSV, destination CSV)."""
    src = Path(record)
    if src.suffix.lower() != ".csv":
        src = src.with_suffix(".csv")
    if not src.is_file():
        raise ReplayError(f"record {str(record)!r}: no such CSV file")
    meta_path = src.with_suffix(".yaml")
    if not meta_path.is_file():
        raise ReplayError(f"record {src}: no metadata {meta_path.name} beside it (a record is RUN.csv plus RUN.yaml)")
    meta = load_metadata(meta_path)  # validated (RecordError names the problem)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dest = out / f"{name or src.stem}.csv"
    if dest.exists() or dest.with_suffix(".yaml").exists():
        raise ReplayError(f"{dest} already exists: replay into an empty folder or give another name")
    raw = yaml.safe_load(meta_path.read_text())
    if meta.engine:
        raw["engine"] = str((meta_path.parent / meta.engine).resolve())
    raw["notes"] = (str(raw.get("notes") or "") + f" [replay of {src}]").strip()
    dest.with_suffix(".yaml").write_text(yaml.safe_dump(raw, sort_keys=False, allow_unicode=True))
    return src, dest


def _rate(meta) -> float | None:
    r = meta.acquisition_rate
    if r is None:
        return None
    try:
        return to_si(r, "frequency")
    except UnitError:
        return None


def stream(src: Path, dest: Path, speed: float = 1.0, batch_s: float = 0.05, stop: threading.Event | None = None,
           echo=None) -> int:
    """Append the lines of ``src`` to ``dest`` at the record's pace (``speed`` times faster), flushing every
    ``batch_s`` of wall time.  Returns the number of data lines written."""
    header, lines = _lines(src)
    meta = load_metadata(src.with_suffix(".yaml"))
    cols = header.decode().strip().split(",")
    k_time = cols.index(meta.time_column) if meta.time_column in cols else None
    rate = _rate(meta)
    period = 1.0 / rate if rate else 0.01

    def stamp(i: int, line: bytes) -> float:
        if k_time is not None:
            try:
                v = float(line.split(b",")[k_time])
                if math.isfinite(v):
                    return v
            except (ValueError, IndexError):
                pass
        return i * period

    t0 = stamp(0, lines[0]) if lines else 0.0
    start = time.monotonic()
    written = 0
    last_t = t0
    with open(dest, "ab", buffering=0) as fh:
        fh.write(header)
        i = 0
        while i < len(lines):
            if stop is not None and stop.is_set():
                break
            now = (time.monotonic() - start) * speed + t0
            chunk = []
            while i < len(lines):
                ti = stamp(i, lines[i])
                ti = max(ti, last_t) if ti < last_t else ti  # a clock going back is replayed at once
                if ti > now:
                    break
                chunk.append(lines[i])
                last_t = ti
                i += 1
            if chunk:
                fh.write(b"".join(chunk))
                written += len(chunk)
                if echo is not None:
                    echo(f"replay: {written}/{len(lines)} samples, t = {last_t:.3f} s")
            time.sleep(batch_s)
    return written


def replay_in_thread(src: Path, dest: Path, speed: float = 1.0, echo=None) -> tuple[threading.Thread, threading.Event]:
    stop = threading.Event()
    th = threading.Thread(target=stream, args=(src, dest, speed), kwargs={"stop": stop, "echo": echo}, daemon=True)
    th.start()
    return th, stop


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("record")
    ap.add_argument("out_dir")
    ap.add_argument("--speed", type=float, default=1.0)
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    if not args.speed > 0:
        print("error: --speed must be positive")
        return 2
    try:
        src, dest = prepare(args.record, args.out_dir, args.name)
    except (ReplayError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    print(f"replaying {src} into {dest} at {args.speed:g}x")
    n = stream(src, dest, args.speed)
    print(f"done: {n} samples")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
