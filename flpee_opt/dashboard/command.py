"""``flpee dashboard [RECORDS_DIR] [--port P] [--engine MODEL] [--replay RECORD]``: options checked, then served.

Exit codes: 0 stopped normally; 2 invalid option (port out of range or taken, folder missing, engine or
record invalid), with a message that says which and why.
"""

from __future__ import annotations

import math
import socket
import sys
import tempfile
from pathlib import Path


class OptionError(ValueError):
    pass


def check_options(records_dir: str | None, port: int, engine: str | None, replay: str | None,
                  address: str = "127.0.0.1", speed: float = 1.0) -> tuple[Path | None, str | None]:
    """Validate the options; returns (records folder or None for a fresh replay folder, engine path)."""
    if not 1 <= int(port) <= 65535:
        raise OptionError(f"--port {port}: a TCP port is 1..65535")
    if not (speed > 0 and math.isfinite(speed)):
        raise OptionError(f"--speed {speed}: must be a positive, finite factor of the acquisition rate (got {speed!r})")
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((address, int(port)))
        except OSError as exc:
            raise OptionError(f"--port {port}: cannot listen on {address}:{port} ({exc.strerror}); "
                              "choose another port") from None
    folder = None
    if records_dir is not None:
        folder = Path(records_dir)
        if not folder.exists():
            raise OptionError(f"RECORDS_DIR {records_dir!r} does not exist")
        if not folder.is_dir():
            raise OptionError(f"RECORDS_DIR {records_dir!r} is not a folder (give the folder of the records; "
                              "to stream one record, use --replay RECORD)")
    elif replay is None:
        raise OptionError("give RECORDS_DIR (a folder of RUN.csv + RUN.yaml records) or --replay RECORD")
    engine_path = None
    if engine is not None:
        from ..config import ModelError, load_model

        if not Path(engine).is_file():
            raise OptionError(f"--engine {engine!r}: no such engine file")
        try:
            load_model(engine)
        except ModelError as exc:
            raise OptionError(f"--engine {engine!r}: {exc}") from None
        engine_path = str(Path(engine).resolve())
    if replay is not None:
        from ..calibration.records import RecordError
        from .replay import ReplayError

        target = folder if folder is not None else Path(tempfile.mkdtemp(prefix="flpee_replay_"))
        try:
            src = Path(replay)
            if src.suffix.lower() != ".csv":
                src = src.with_suffix(".csv")
            if not src.is_file():
                raise ReplayError("no such CSV file")
            if not src.with_suffix(".yaml").is_file():
                raise ReplayError(f"no metadata {src.with_suffix('.yaml').name} beside it")
            if (target / src.name).exists():
                raise ReplayError(f"{target / src.name} already exists (a replay never overwrites a record)")
            from ..calibration.records import load_metadata
            load_metadata(src.with_suffix(".yaml"))
        except (ReplayError, RecordError) as exc:
            raise OptionError(f"--replay {replay!r}: {exc}") from None
        folder = target
    return folder, engine_path


def dashboard_command(records_dir: str | None = None, port: int = 5006, engine: str | None = None,
                      replay: str | None = None, address: str = "127.0.0.1", speed: float = 1.0,
                      echo=print) -> int:
    try:
        folder, engine_path = check_options(records_dir, port, engine, replay, address, speed)
    except OptionError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from .app import serve

    def started(server, bench) -> None:
        echo(f"flpee dashboard: http://{'localhost' if address == '127.0.0.1' else address}:{port}/ "
             f"following {folder}" + (f", model {engine_path}" if engine_path else ""))
        if replay is not None:
            from .replay import prepare, replay_in_thread

            src, dest = prepare(replay, folder)
            echo(f"replaying {src} into {dest} at {speed:g}x its acquisition rate")
            replay_in_thread(src, dest, speed)
        sys.stdout.flush()

    serve(folder, port, engine_path, address, on_start=started)
    return 0
