"""``flpee dashboard``: registered on the main CLI by :func:`register` (one block at the end of ``flpee_opt/cli.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def dashboard(
    records_dir: Annotated[Path | None, typer.Argument(help="Folder of records (RUN.csv + RUN.yaml) to follow; "
                                                            "with --replay, the folder to replay into")] = None,
    port: Annotated[int, typer.Option(help="TCP port on localhost")] = 5006,
    engine: Annotated[Path | None, typer.Option(help="Engine file: overlay its periodic cycle for each run's set: "
                                                     "overrides, with the model's indicators")] = None,
    replay: Annotated[Path | None, typer.Option(help="Stream this record (RUN.csv) into the folder at its "
                                                     "acquisition rate (a fresh temporary folder without RECORDS_DIR)")] = None,
    speed: Annotated[float, typer.Option(help="Replay speed (1 = the record's own pace)")] = 1.0,
    address: Annotated[str, typer.Option(help="Address to listen on (localhost by default)")] = "127.0.0.1",
) -> None:
    """Live bench dashboard: follow a folder of records while they are acquired (metadata, view-only transforms,
    anomaly flags, the model's cycle)."""
    from .command import dashboard_command

    code = dashboard_command(str(records_dir) if records_dir is not None else None, port,
                             str(engine) if engine is not None else None,
                             str(replay) if replay is not None else None, address=address, speed=speed,
                             echo=typer.echo)
    raise typer.Exit(code)


def register(app: typer.Typer) -> None:
    app.command("dashboard")(dashboard)
