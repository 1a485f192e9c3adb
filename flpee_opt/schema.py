"""The shared schema layer of every YAML file the toolkit reads: engine files (:mod:`flpee_opt.config`),
record metadata (:mod:`flpee_opt.calibration.records`), calibration, validation and design study files
(:mod:`flpee_opt.calibration.study`, :mod:`flpee_opt.validation.study`, :mod:`flpee_opt.design.study`,
:mod:`flpee_opt.design.space`).

Each file kind has its pydantic models, the single definition of its format, next to the code that uses
it; they are built from the pieces here, so that every file converts quantities and reports errors the
same way:

- :class:`Strict`: the base model (unknown keys are errors, instances are frozen);
- :func:`Q`, :data:`Positive`, :data:`NonNegative`: a float field holding a quantity of a dimension (a key
  of :data:`flpee_opt.units.SI_UNITS`), given as a bare SI number or a unit string (``"40 mm"``), SI
  after validation;
- :func:`read_yaml_mapping`: the top-level mapping of a YAML file, with plain errors for a missing file,
  invalid YAML, binary data or another top level;
- :func:`format_pydantic_errors`: one line per validation error, with the dotted path (list entries by
  their ``name``), the message and the offending value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import yaml
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError

from .units import UnitError, to_si


class SchemaError(ValueError):
    """A YAML file does not follow its schema (the file kinds raise their own subclasses)."""


@dataclass(frozen=True)
class Dim:
    """Metadata attached to a quantity field: its physical dimension (a key of ``SI_UNITS``)."""

    dimension: str


def _parser(dimension: str):
    def parse(value: Any) -> Any:
        if isinstance(value, (int, float, str)):  # bools included: to_si rejects them (YAML yes/true)
            try:
                si = to_si(value, dimension)
            except UnitError as exc:
                raise ValueError(str(exc)) from None
            if not math.isfinite(si):
                raise ValueError("must be a finite number")
            return si
        return value

    return parse


def Q(dimension: str, **constraints: Any) -> Any:
    """Annotated float field holding a quantity of ``dimension``, converted to SI on input."""
    return Annotated[float, BeforeValidator(_parser(dimension)), Field(**constraints), Dim(dimension)]


Positive = lambda dim: Q(dim, gt=0)
NonNegative = lambda dim: Q(dim, ge=0)


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


def _location(raw: dict[str, Any], loc: tuple[Any, ...], tags: tuple[str, ...] = ()) -> str:
    """Turn a pydantic error location into a dotted path with list entries shown by name (``tags``: the
    discriminator tags pydantic inserts in the locations of a union, left out)."""
    parts: list[str] = []
    node: Any = raw
    for item in loc:
        if isinstance(item, int) and isinstance(node, list):
            entry = node[item] if item < len(node) else None
            label = entry.get("name") if isinstance(entry, dict) and entry.get("name") else f"[{item}]"
            parts.append(str(label))
            node = entry
        elif isinstance(item, str) and item in tags and isinstance(node, dict):
            continue  # discriminator tag inserted by pydantic
        else:
            parts.append(str(item))
            node = node.get(item) if isinstance(node, dict) else None
    return ".".join(parts) if parts else "(top level)"


def format_pydantic_errors(raw: dict[str, Any], exc: ValidationError, title: str,
                           overrides: list[tuple[str, Any]] | None = None,
                           unknown_key: str = "unknown key (check the spelling)",
                           tags: tuple[str, ...] = ()) -> str:
    """The message of a pydantic ``ValidationError`` of any YAML-backed schema (engine, record metadata,
    calibration study): the line ``title:``, then one line per error with the dotted path (list entries by
    their ``name``), the message and the offending value; ``overrides`` (``--set`` items) that wrote into the
    failing field are named; ``unknown_key`` is the message for a key the schema does not know; ``tags``
    are discriminator tags to leave out of the paths."""
    lines = [f"{title}:"]
    for err in exc.errors():
        loc = _location(raw, tuple(err["loc"]), tags)
        msg = err["msg"].removeprefix("Value error, ")
        value = err.get("input")
        if err["type"] == "extra_forbidden":
            msg = unknown_key
        elif err["type"] == "missing":
            msg = "required field is missing"
        shown = "" if isinstance(value, (dict, list)) or value is None else f" (got {value!r})"
        for path, set_value in overrides or []:
            if path == loc or path.startswith(loc + "."):
                shown += f" [from --set {path}={set_value!r}]"
        if loc == "(top level)" and err["type"] == "value_error":
            # cross-reference errors: each already starts with its own dotted path
            lines += [f"  - {part}" for part in msg.split("; ")]
        else:
            lines.append(f"  - {loc}: {msg}{shown}")
    return "\n".join(lines)


def read_yaml_mapping(path: str | Path, what: str = "engine file", error: type[Exception] = SchemaError,
                      missing_hint: str = "", not_mapping: str = "the top level must be a mapping of sections"
                      ) -> dict[str, Any]:
    """The mapping at the top of a YAML file; a missing file, invalid YAML or another top level raise
    ``error`` naming the file (``what`` and ``missing_hint`` for a missing file, ``not_mapping`` for a top
    level that is not a mapping)."""
    path = Path(path)
    if not path.exists():
        raise error(f"{what} {str(path)!r} does not exist{f' ({missing_hint})' if missing_hint else ''}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise error(f"{path}: not valid YAML: {exc}") from None
    except UnicodeDecodeError:
        raise error(f"{path}: not a text file (binary data?), expected {what} (YAML)") from None
    except OSError as exc:  # a folder, no permission
        raise error(f"{path}: cannot be read as {what} ({exc.strerror or type(exc).__name__})") from None
    if not isinstance(raw, dict):
        raise error(f"{path}: {not_mapping}")
    return raw
