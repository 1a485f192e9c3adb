"""Result folders: every run writes what is needed to trace and reproduce its figures.

``DIR/model_resolved.yaml``  every parameter with its SI value and unit, and the structure of the engine
``DIR/run.json``             command line, package and library versions, date, solver settings
``DIR/summary.json``         the cycle summary (``flpee_opt.summary``) with solver statistics
``DIR/timeseries.csv``       ``time_s`` then every output, named ``name[unit]``
``DIR/*.png``                plots (``flpee_opt.plots``)
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import platform
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from . import __version__
from .model import Engine


def _clean(obj: Any) -> Any:
    """Make numpy scalars, arrays and non-finite floats JSON-friendly."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def write_json(path: Path, data: Any) -> None:
    path.write_text(json.dumps(_clean(data), indent=2) + "\n")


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
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_common(out: Path, engine: Engine, p: np.ndarray, extra_meta: dict[str, Any] | None = None) -> None:
    (out / "model_resolved.yaml").write_text(yaml.safe_dump(_clean(resolved_model(engine, p)), sort_keys=False))
    write_json(out / "run.json", run_metadata(extra=extra_meta))
