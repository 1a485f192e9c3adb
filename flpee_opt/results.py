"""Result folders: every run writes what is needed to trace and reproduce its figures.

``DIR/model_resolved.yaml``  every parameter with its SI value and unit, and the structure of the engine
``DIR/run.json``             command line, package and library versions, date, solver settings
``DIR/summary.json``         the cycle summary (``flpee_opt.summary``) with solver statistics
``DIR/timeseries.csv``       ``time_s`` then every output, named ``name[unit]``
``DIR/*.png``                plots (``flpee_opt.plots``)

Crash safety (:class:`ResultFolder`): a command writes its files into a hidden staging folder beside ``DIR``
(``.DIR.partial-PID``), every file to a temporary name moved into place, ``summary.json`` last; only then is
the staging folder moved to ``DIR`` (an earlier result there is moved aside first and removed after).  A run
that is interrupted or killed at any point leaves either no ``DIR``, the earlier complete result, or the new
complete result; leftovers of killed runs are cleaned up by the next run into the same ``DIR``.  A rerun says
what it replaces, and a folder that holds anything but an earlier run's result files is never replaced.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import platform
import shutil
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, Self

import numpy as np
import yaml

from . import __version__
from .cli_errors import RESULT_MARKERS, RESULT_SUFFIXES, InputError, output_dir_problem
from .model import Engine


def json_ready(obj: Any) -> Any:
    """``obj`` with numpy scalars and arrays as Python numbers and lists, non-finite floats as None (JSON
    null) and mapping keys as strings: what ``json.dumps``, YAML and Optuna's storages accept."""
    if isinstance(obj, dict):
        return {str(k): json_ready(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_ready(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_ready(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to a temporary name beside ``path`` and move it into place (never a half-written file)."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with tmp.open("w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        _fault_point(f"write:{path.name}")
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: Path, data: Any) -> None:
    write_text(path, json.dumps(json_ready(data), indent=2) + "\n")


def resolved_model(engine: Engine, p: np.ndarray | None = None) -> dict[str, Any]:
    """The engine as run: parameters (SI value and unit) and the structure (names, kinds, triggers)."""
    values = engine.p_values if p is None else p
    config = engine.config
    parameters = {
        info.path: {"value": float(values[i]), "unit": info.unit} for i, info in enumerate(engine.parameters)
    }
    structure = config.model_dump(mode="json", by_alias=True, include={"name", "gas", "columns", "chambers", "valves",
                                                                      "simulation"})
    return {"name": config.name, "description": config.description, "parameters": parameters,
            "definition_si": structure}


def run_metadata(command: list[str] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    import casadi
    import scipy

    meta = {
        "command": " ".join(command if command is not None else sys.argv),
        "flpee_opt_version": __version__,
        "python": platform.python_version(),
        "casadi": casadi.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "date_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "machine": platform.machine(),
    }
    meta.update(extra or {})
    return meta


def prepare_dir(out: str | Path) -> Path:
    """The folder to write the results for ``out`` into: the staging folder while a :class:`ResultFolder` for
    ``out`` is open (so that writers like ``calibration.study`` become crash-safe without knowing it), else
    ``out`` itself, created.  A path that is a file, or lies under one, is an :class:`InputError`."""
    path = Path(out)
    active = _ACTIVE.get(_key(path))
    if active is not None and active.staging is not None:
        return active.staging
    problem = output_dir_problem(path)
    if problem:
        raise InputError([("--out", problem, path)], "invalid result folder")
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_common(out: Path, engine: Engine, p: np.ndarray, extra_meta: dict[str, Any] | None = None) -> None:
    write_text(out / "model_resolved.yaml", yaml.safe_dump(json_ready(resolved_model(engine, p)), sort_keys=False))
    write_json(out / "run.json", run_metadata(extra=extra_meta))


# --------------------------------------------------------------------------------------------------
# crash-safe result folders
# --------------------------------------------------------------------------------------------------
_ACTIVE: dict[str, ResultFolder] = {}
_PARTIAL, _OLD = "partial", "old"


def _key(path: Path) -> str:
    return str(path.expanduser().absolute().resolve())


def _fault_point(name: str) -> None:
    """Fault injection for the crash-safety test: ``FLPEE_KILL_AT=NAME`` kills the process here with SIGKILL."""
    if os.environ.get("FLPEE_KILL_AT") == name:
        os.kill(os.getpid(), signal.SIGKILL)


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - another user's process
        return True
    return True


def _describe(folder: Path) -> str:
    """'flpee pss ..., 2026-12-15T20:53:51+00:00; 6 files: summary.json, ...' for a result folder."""
    files = sorted(p.name for p in folder.iterdir())
    what = ""
    try:
        meta = json.loads((folder / "run.json").read_text())
        command = Path(str(meta.get("command", "")).split(" ")[0]).name
        rest = " ".join(str(meta.get("command", "")).split(" ")[1:3])
        what = f"{command} {rest}".strip() + (f" of {meta['date_utc']}" if meta.get("date_utc") else "") + "; "
    except (OSError, ValueError, AttributeError):
        pass
    if not any((folder / name).exists() for name in RESULT_MARKERS if name != "run.json"):
        what += "incomplete; "  # written by a version before the staging folders, or by hand
    shown = ", ".join(files[:6]) + (", ..." if len(files) > 6 else "")
    return f"{what}{len(files)} file{'s' if len(files) != 1 else ''}: {shown}"


class ResultFolder:
    """A result folder written crash-safely (see the module docstring).

    ::

        folder = ResultFolder(out)            # checks out (InputError, exit code 2) and says what it replaces
        with folder:                          # creates the staging folder; removed again on any exception
            frame.to_csv(folder.path / "cycle.csv")     # write every file into folder.path
            write_common(folder.path, engine, p, meta)
            folder.commit(summary)            # summary.json last, then the folder moves into place

    Leaving the ``with`` block without :meth:`commit` (an error, Ctrl-C, :class:`typer.Exit`) discards the
    staging folder and keeps an earlier result.  ``option`` names the command-line option in errors,
    ``echo`` prints the notes (the earlier result replaced; None to stay silent).
    """

    def __init__(self, out: str | Path, option: str = "--out", echo: Callable[[str], None] | None = None):
        self.out = Path(out)
        self.option = option
        self.echo = echo
        self.staging: Path | None = None
        self.committed = False
        self.replaced: str | None = None
        problem = output_dir_problem(self.out)
        if problem is None and _key(self.out) in {_key(Path.cwd()), *map(_key, Path.cwd().parents)}:
            problem = "is the current folder or one of its parents: give a folder for the results"
        if problem is None and self.out.is_dir():
            problem = self._replaceable()
        if problem:
            raise InputError([(option, problem, self.out)], "invalid result folder")

    # -- checks -----------------------------------------------------------------------------------
    def _replaceable(self) -> str | None:
        entries = list(self.out.iterdir())
        if not entries:
            return None
        names = [p.name for p in entries]
        foreign = [p.name + ("/" if p.is_dir() else "") for p in entries
                   if p.is_dir() or p.suffix.lower() not in RESULT_SUFFIXES
                   and not (p.name.startswith(".") and ".tmp-" in p.name)]
        if foreign or not any(name in RESULT_MARKERS for name in names):
            shown = ", ".join(sorted(foreign or names)[:5])
            return (f"the folder exists and holds files that are not an earlier flpee result ({shown}): "
                    "give a new or empty folder")
        self.replaced = _describe(self.out)
        return None

    # -- staging ------------------------------------------------------------------------------------
    def _siblings(self, kind: str) -> list[tuple[Path, int]]:
        parent = self.out.parent
        prefix = f".{self.out.name}.{kind}-"
        found = []
        if parent.is_dir():
            for p in parent.iterdir():
                if p.name.startswith(prefix) and p.name[len(prefix):].isdigit():
                    found.append((p, int(p.name[len(prefix):])))
        return found

    def _clean_leftovers(self) -> None:
        """Remove what killed runs into the same folder left behind; an earlier result moved aside by a run
        killed between the two renames of :meth:`commit` is put back first."""
        for path, pid in self._siblings(_OLD):
            if _pid_alive(pid):
                continue
            if not self.out.exists():
                os.replace(path, self.out)
                self.replaced = _describe(self.out)
            else:
                shutil.rmtree(path, ignore_errors=True)
        for path, pid in self._siblings(_PARTIAL):
            if not _pid_alive(pid):
                shutil.rmtree(path, ignore_errors=True)

    def __enter__(self) -> Self:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self._clean_leftovers()
        if self.replaced and self.echo:
            self.echo(f"note: {self.option} {self.out} holds an earlier result ({self.replaced}); "
                      "it is replaced when this run completes")
        self.staging = self.out.parent / f".{self.out.name}.{_PARTIAL}-{os.getpid()}"
        if self.staging.exists():
            shutil.rmtree(self.staging)
        self.staging.mkdir()
        _ACTIVE[_key(self.out)] = self
        _fault_point("staging")
        return self

    @property
    def path(self) -> Path:
        """Where to write the files (the staging folder while open)."""
        if self.staging is None:
            raise RuntimeError("ResultFolder.path is only available inside 'with ResultFolder(...)'")
        return self.staging

    def commit(self, summary: dict[str, Any] | None = None, name: str = "summary.json") -> Path:
        """Write ``summary`` (as ``name``) last, then move the folder into place.  Returns the result folder."""
        staging = self.path
        for leftover in staging.glob(".*.tmp-*"):
            leftover.unlink(missing_ok=True)
        _fault_point("before-summary")
        if summary is not None:
            write_json(staging / name, summary)
        _fault_point("before-commit")
        changed = output_dir_problem(self.out) or (self._replaceable() if self.out.is_dir() else None)
        if changed:  # the folder changed during the run (a file put there): keep both, replace nothing
            keep = self.out.with_name(f"{self.out.name}.new-{os.getpid()}")
            os.replace(staging, keep)
            self.staging, self.committed = None, True
            raise InputError([(self.option, f"{changed}; this run's result is in {str(keep)!r}", self.out)],
                             "the result folder changed during the run")
        old = None
        if self.out.exists():
            old = self.out.parent / f".{self.out.name}.{_OLD}-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            os.replace(self.out, old)
            _fault_point("moved-aside")
        os.replace(staging, self.out)
        _fault_point("committed")
        self.committed = True
        self.staging = None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
            if self.echo:
                self.echo(f"note: replaced the earlier result in {self.out}")
        return self.out

    def discard(self) -> None:
        if self.staging is not None:
            shutil.rmtree(self.staging, ignore_errors=True)
            self.staging = None

    def __exit__(self, exc_type, exc, tb) -> None:
        _ACTIVE.pop(_key(self.out), None)
        if not self.committed:
            self.discard()
