"""Design spaces: named design variables mapped onto the engine's parameters, with bounds and checks.

A design variable moves one or more parameters of the engine file together: one tube diameter for both
branches and the bend of a U, one water level for both branches.  A *design* is a mapping
``{variable name: SI value}``.  Every design is checked with the engine file's own rules (the pydantic
schema of :mod:`flpee_opt.config`: positive sizes, the rest level below the cylinder head, the initial
levels inside both branches, ...) by validating the engine definition with the design's values written
into it (SI floats, no YAML strings), so that a design the engine file would reject is rejected here
with the same rule, named with the design variable that broke it.

The YAML form, shared by the design studies (``flpee optimize``, ``flpee study``)::

    design:
      variables:
        diameter:                      # one name per variable
          paths: [columns.main.branches.cold.diameter, columns.main.branches.hot.diameter,
                  columns.main.segments.bend.diameter]
          lower: 30 mm                 # a unit string or a bare SI number
          upper: 50 mm
          log: false                   # sample / scale on a log axis (positive bounds)
        rest_level:
          paths: [columns.main.branches.cold.rest_level, columns.main.branches.hot.rest_level]
          lower: 200 mm
          upper: 300 mm
      fixed:                           # parameters set for every design (as --set PATH=VALUE)
        chambers.heater.wall.temperature: 250 degC

:class:`DesignSpaceSpec` is that schema (the single definition, validated with the same error format
as an engine file); :meth:`DesignSpace.from_spec` binds it to an :class:`~flpee_opt.model.Engine`.

Friction that follows the geometry (``friction:``, default ``geometric``).  A variable that changes a
diameter, a length or a rest level of a column's branches or segments changes its wall friction only if
the column's wall law depends on the geometry.  The steady Hagen-Poiseuille law does, but it is the wrong
law for these columns (Womersley numbers 40-120: the wall shear sits in a Stokes layer, docs/friction.md).
So, by default, every column that such a variable touches gets the laminar oscillatory wall law
(``wall_law: oscillatory``, ``frequency_source: cycle``: the pipe's Womersley impedance at the cycle's own
frequency in the periodic solve), on top of the column's other losses, which the engine file keeps (dry
force, absolute coefficients: float guides and seals, minor losses per segment).  The declared frequency
(used by time-stepping and as the periodic solve's starting point) is the engine file's, or else the
baseline cycle's frequency.  These overrides are part of the space (:attr:`DesignSpace.engine_overrides`)
and of every overlay it writes, so that ``flpee pss/simulate --params optimum.yaml`` reproduces the
design.  ``friction: engine`` keeps the engine file's laws as they are.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, model_validator

from ..config import EngineModel, apply_override, cycle_frequency_paths, parameter_table
from ..model import Engine
from ..schema import Strict, format_pydantic_errors, read_yaml_mapping
from ..units import SI_UNITS, UnitError, to_si


class DesignError(ValueError):
    """A design space definition is invalid.  The message names the field, the value and what is allowed."""


# --------------------------------------------------------------------------------------------------
# the YAML schema (single definition, shared by the design study files)
# --------------------------------------------------------------------------------------------------
class VariableSpec(Strict):
    """One design variable in a study file: the parameter paths it sets, its bounds, optional log scale."""

    paths: list[str] = Field(min_length=1)
    lower: float | str
    upper: float | str
    log: bool = False
    initial: float | str | None = None  # default: the engine file's value of the first path


class DesignSpaceSpec(Strict):
    """``design:`` block of a study file: variables by name, fixed parameter values, and the friction
    policy (``geometric``: the oscillatory wall law on every column whose geometry a variable changes, see
    the module docstring; ``engine``: the engine file's laws as they are)."""

    variables: dict[str, VariableSpec] = Field(min_length=1)
    fixed: dict[str, float | str] = Field(default_factory=dict)
    friction: Literal["geometric", "engine"] = "geometric"

    @model_validator(mode="after")
    def _paths_once(self) -> DesignSpaceSpec:
        seen: dict[str, str] = {}
        for name, var in self.variables.items():
            for path in var.paths:
                if path in seen:
                    raise ValueError(f"variables.{name}.paths: {path!r} is already set by variable {seen[path]!r} "
                                     "(each parameter belongs to one variable)")
                seen[path] = name
        for path in self.fixed:
            if path in seen:
                raise ValueError(f"fixed.{path}: the parameter is also set by variable {seen[path]!r}")
        return self


def load_design_spec(data: dict[str, Any] | str | Path, where: str = "design") -> DesignSpaceSpec:
    """Validate a ``design:`` mapping (or read it from the ``design`` key of a YAML file)."""
    if isinstance(data, (str, Path)):
        raw = read_yaml_mapping(data, what="study file", error=DesignError)
        if "design" not in raw:
            raise DesignError(f"{data}: no 'design:' section (design variables)")
        data, where = raw["design"], f"{data}: design"
    if not isinstance(data, dict):
        raise DesignError(f"{where}: expected a mapping with 'variables' (and optionally 'fixed'), got "
                          f"{type(data).__name__}")
    try:
        return DesignSpaceSpec.model_validate(data)
    except ValidationError as exc:
        raise DesignError(format_pydantic_errors(data, exc, f"invalid {where}")) from None


# --------------------------------------------------------------------------------------------------
# the design space bound to an engine
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignVariable:
    """A design variable bound to an engine: SI bounds, the parameter indices it sets, its unit."""

    name: str
    paths: tuple[str, ...]
    indices: tuple[int, ...]
    dimension: str
    lower: float
    upper: float
    log: bool
    baseline: float

    @property
    def unit(self) -> str:
        return SI_UNITS[self.dimension]

    def to_unit(self, value: float) -> float:
        """Position of ``value`` in [0, 1] between the bounds (on a log axis for ``log`` variables)."""
        if self.upper == self.lower:
            return 0.0
        if self.log:
            return (math.log(value) - math.log(self.lower)) / (math.log(self.upper) - math.log(self.lower))
        return (value - self.lower) / (self.upper - self.lower)

    def from_unit(self, z: float) -> float:
        if self.log:
            return math.exp(math.log(self.lower) + z * (math.log(self.upper) - math.log(self.lower)))
        return self.lower + z * (self.upper - self.lower)


@dataclass
class DesignCheck:
    """The outcome of checking a design: ``valid``, the parameter vector ``p`` (SI) if valid, else the
    ``message`` naming the variable and the rule it broke."""

    valid: bool
    message: str
    p: np.ndarray | None = None
    design: dict[str, float] = field(default_factory=dict)


class DesignSpace:
    """Named design variables of an engine (see module docstring).

    ``check(design)`` validates a design against the bounds and the engine file's rules and returns the
    parameter vector; ``sample(n)`` draws designs (uniform or Latin hypercube); ``to_unit`` and
    ``from_unit`` map designs to and from the unit cube (for distances and samplers).
    """

    def __init__(self, engine: Engine, variables: list[DesignVariable], fixed: dict[str, float] | None = None,
                 engine_overrides: dict[str, Any] | None = None, given_engine: Engine | None = None):
        if not variables:
            raise DesignError("a design space needs at least one variable")
        self.engine = engine
        self.variables = list(variables)
        self.fixed = dict(fixed or {})
        # what the space changed in the engine definition it was given (the geometric friction laws), and
        # that engine (``from_spec``; ``engine`` itself when nothing was changed)
        self.engine_overrides = dict(engine_overrides or {})
        self.given_engine = engine if given_engine is None else given_engine
        self._fixed_idx = {path: engine.param_index(path) for path in self.fixed}
        # the engine definition in SI, with the fixed values: every design is validated from a copy of it
        self._raw = engine.config.model_dump(mode="python", by_alias=True)
        for path, value in self.fixed.items():
            apply_override(self._raw, path, value)
        self._p_base = engine.p_values.copy()
        for path, value in self.fixed.items():
            self._p_base[self._fixed_idx[path]] = value

    # ---- construction ------------------------------------------------------------------------------
    @classmethod
    def from_spec(cls, engine: Engine, spec: DesignSpaceSpec | dict[str, Any]) -> DesignSpace:
        """Bind a ``design:`` block (schema :class:`DesignSpaceSpec`) to ``engine``; unknown paths, units of the
        wrong kind, reversed bounds and a baseline outside the bounds are :class:`DesignError`."""
        if not isinstance(spec, DesignSpaceSpec):
            spec = load_design_spec(spec)
        given, overrides = engine, {}
        if spec.friction == "geometric":
            engine, overrides = geometric_friction(engine, [p for v in spec.variables.values() for p in v.paths])
        errors: list[str] = []
        fixed: dict[str, float] = {}
        for path, value in spec.fixed.items():
            info = _parameter(engine, path, f"fixed.{path}", errors)
            if info is not None:
                si = _si(value, info.dimension, f"fixed.{path}", errors)
                if si is not None:
                    fixed[path] = si
        variables = []
        for name, var in spec.variables.items():
            where = f"variables.{name}"
            infos = [_parameter(engine, path, f"{where}.paths", errors) for path in var.paths]
            if any(info is None for info in infos):
                continue
            dims = {info.dimension for info in infos}
            if len(dims) > 1:
                errors.append(f"{where}.paths: the parameters have different dimensions "
                              f"({', '.join(f'{i.path}: {i.dimension}' for i in infos)}); one variable sets one kind "
                              "of quantity")
                continue
            dim = dims.pop()
            lo = _si(var.lower, dim, f"{where}.lower", errors)
            hi = _si(var.upper, dim, f"{where}.upper", errors)
            if lo is None or hi is None:
                continue
            if not lo <= hi:
                errors.append(f"{where}: lower {var.lower!r} is above upper {var.upper!r} (expected lower <= upper)")
                continue
            if var.log and lo <= 0:
                errors.append(f"{where}.log: a log-scaled variable needs positive bounds (got lower {var.lower!r})")
                continue
            base = engine.param_value(var.paths[0]) if var.initial is None else _si(
                var.initial, dim, f"{where}.initial", errors)
            if base is None:
                continue
            if var.initial is not None and not lo <= base <= hi:
                errors.append(f"{where}.initial: {var.initial!r} is outside the bounds [{var.lower}, {var.upper}]")
                continue
            variables.append(DesignVariable(name, tuple(var.paths), tuple(engine.param_index(p) for p in var.paths),
                                            dim, lo, hi, var.log, base))
        if errors:
            raise DesignError("invalid design space:\n" + "\n".join(f"  - {e}" for e in errors))
        return cls(engine, variables, fixed, overrides, given)

    # ---- views ---------------------------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return [v.name for v in self.variables]

    def variable(self, name: str) -> DesignVariable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(f"unknown design variable {name!r} (variables: {self.names})")

    @property
    def baseline(self) -> dict[str, float]:
        """The engine file's design (each variable at the value of its first path, or its ``initial``)."""
        return {v.name: v.baseline for v in self.variables}

    def to_unit(self, design: dict[str, float]) -> np.ndarray:
        """The design as a point of the unit cube [0, 1]^n (log axis for log variables)."""
        return np.array([v.to_unit(float(design[v.name])) for v in self.variables])

    def from_unit(self, z: np.ndarray) -> dict[str, float]:
        return {v.name: v.from_unit(float(zi)) for v, zi in zip(self.variables, z, strict=True)}

    def sample(self, n: int, seed: int = 0, method: str = "uniform") -> list[dict[str, float]]:
        """``n`` designs drawn in the bounds: ``uniform`` (independent draws, the k first designs of a larger
        sample are those of a smaller one) or ``lhs`` (Latin hypercube, space-filling)."""
        rng = np.random.default_rng(seed)
        if method == "uniform":
            Z = rng.uniform(size=(n, len(self.variables)))
        elif method == "lhs":
            Z = (np.argsort(rng.uniform(size=(len(self.variables), n)), axis=1).T + rng.uniform(size=(n, len(
                self.variables)))) / n
        else:
            raise ValueError(f"sample method {method!r}: allowed 'uniform' and 'lhs'")
        return [self.from_unit(z) for z in Z]

    def complete(self, partial: dict[str, float | str]) -> dict[str, float]:
        """A full design from some variables (values in SI or as unit strings), the others at the baseline;
        an unknown name or a value of the wrong kind is a :class:`DesignError`."""
        design = self.baseline
        errors: list[str] = []
        for name, value in partial.items():
            if name not in design:
                errors.append(f"{name}: unknown design variable (variables: {self.names})")
                continue
            si = _si(value, self.variable(name).dimension, name, errors)
            if si is not None:
                design[name] = si
        if errors:
            raise DesignError("invalid design:\n" + "\n".join(f"  - {e}" for e in errors))
        return design

    def overlay(self, design: dict[str, float], period_s: float | None = None) -> dict[str, Any]:
        """The design as a parameter overlay (``--params`` file body): the space's engine overrides (the
        geometric friction laws), its fixed values and every path of every variable.  With ``period_s``
        (the design's cycle period), the declared frequency of the laws tied to the cycle is 1/period_s, so
        that time-stepping the overlay runs the laws at the periodic cycle's own frequency."""
        return design_overlay(design, {v.name: list(v.paths) for v in self.variables}, self.fixed,
                              self.engine_overrides, cycle_frequency_paths(self.engine.config), period_s)

    def describe(self, design: dict[str, float]) -> str:
        return ", ".join(f"{v.name}={design[v.name]:.5g} {v.unit}".rstrip() for v in self.variables if v.name in design)

    # ---- checks --------------------------------------------------------------------------------------
    def check(self, design: dict[str, float]) -> DesignCheck:
        """Validate ``design`` (SI values by variable name): every variable given and finite, inside its
        bounds, and the engine definition with these values valid under the engine file's rules.  Never
        raises for a bad design: the outcome says what is wrong."""
        unknown = sorted(set(design) - set(self.names))
        if unknown:
            return DesignCheck(False, f"unknown design variable(s) {unknown} (variables: {self.names})")
        missing = [v.name for v in self.variables if v.name not in design]
        if missing:
            return DesignCheck(False, f"design variable(s) {missing} not given (variables: {self.names})")
        values: dict[str, float] = {}
        for v in self.variables:
            try:
                value = float(design[v.name])
            except (TypeError, ValueError):
                return DesignCheck(False, f"design variable {v.name!r} = {design[v.name]!r} is not a number")
            if not math.isfinite(value):
                return DesignCheck(False, f"design variable {v.name!r} = {value!r} is not finite")
            if not v.lower - 1e-12 * abs(v.lower) <= value <= v.upper + 1e-12 * abs(v.upper):
                return DesignCheck(False, f"design variable {v.name!r} = {value:.6g} {v.unit} is outside its bounds "
                                          f"[{v.lower:.6g}, {v.upper:.6g}] {v.unit}".replace("  ", " "), design=values)
            values[v.name] = value
        raw = copy.deepcopy(self._raw)
        for v in self.variables:
            for path in v.paths:
                apply_override(raw, path, values[v.name])
        try:
            model = EngineModel.model_validate(raw)
        except ValidationError as exc:
            return DesignCheck(False, self._rule_message(raw, exc, values), design=values)
        p = np.array([info.value for info in parameter_table(model)])
        return DesignCheck(True, "valid design", p=p, design=values)

    def parameters(self, design: dict[str, float]) -> np.ndarray:
        """The parameter vector of a valid design; :class:`DesignError` with the check's message otherwise."""
        result = self.check(design)
        if not result.valid:
            raise DesignError(result.message)
        return result.p

    def _rule_message(self, raw: dict[str, Any], exc: ValidationError, values: dict[str, float]) -> str:
        """The engine file's rule broken by a design, with the design variables that set the failing fields."""
        text = format_pydantic_errors(raw, exc, "engine rule").split("\n")[1:]
        lines = []
        for line in text:
            body = line.strip().removeprefix("- ")
            loc = body.split(":", 1)[0]
            culprits = [v for v in self.variables if any(path.startswith(loc) or loc.startswith(path)
                                                         for path in v.paths)]
            named = ", ".join(f"{v.name}={values[v.name]:.5g} {v.unit}".rstrip() for v in culprits) or self.describe(values)
            lines.append(f"invalid design ({named}): {body}")
        return "; ".join(lines)


def design_overlay(design: dict[str, Any], variables: dict[str, list[str]], fixed: dict[str, Any],
                   engine_overrides: dict[str, Any], tied_paths: list[str], period_s: float | None = None
                   ) -> dict[str, Any]:
    """A design as a ``--params`` overlay: the engine overrides of its space, the fixed values, every path of
    every variable ({name: paths}) at the design's value, and, with the cycle's ``period_s``, 1/period_s
    (Hz) for the frequencies tied to the cycle (``tied_paths``).  For :meth:`DesignSpace.overlay` and the
    study report, which has the space's figures from the study's storage."""
    out: dict[str, Any] = dict(engine_overrides)
    out.update({path: float(value) for path, value in fixed.items()})
    for name, paths in variables.items():
        for path in paths:
            out[path] = float(design[name])
    if period_s:
        out.update(dict.fromkeys(tied_paths, 1.0 / float(period_s)))
    return out


def engine_of(engine: Engine, space: DesignSpace | None) -> Engine:
    """The engine that designs of ``space`` run on: the space's own engine (with the geometric friction laws)
    when ``engine`` is the one the space was bound to, or that engine itself; another engine is an error."""
    if space is None or engine is space.engine:
        return engine
    if engine is space.given_engine:
        return space.engine
    raise DesignError(f"the design space is bound to engine {space.engine.config.name!r}, not to the engine given "
                      f"({engine.config.name!r}): build the space with DesignSpace.from_spec(engine, ...)")


_GEOMETRY = ("diameter", "length", "rest_level")


def geometric_friction(engine: Engine, paths: list[str]) -> tuple[Engine, dict[str, Any]]:
    """The engine with the laminar oscillatory wall law (at the cycle's frequency) on every column whose
    branch or segment diameter, length or rest level is among ``paths``, and the overrides that make it
    (path: value, as ``--set`` would write them).  Columns already on that law keep it; with nothing to
    change the engine is returned as it is.  The declared frequency is the column's own if it has one, else
    the baseline cycle's (one periodic solve of ``engine``), else the column's natural frequency
    sqrt(2 g / L) / (2 pi) (L the liquid length of the column) when that solve fails."""
    touched = {p.split(".")[1] for p in paths
               if p.startswith("columns.") and p.split(".")[2] in ("branches", "segments") and p.endswith(_GEOMETRY)}
    columns = [c for c in engine.config.columns if c.name in touched and not (
        c.friction.laminar_wall_friction and c.friction.wall_law == "oscillatory")]
    if not columns:
        return engine, {}
    cycle_hz = None
    if any(c.friction.frequency is None for c in columns):
        from ..periodic.pss import periodic_steady_state

        period = periodic_steady_state(engine).summary().get("period_s")
        if period:
            cycle_hz = 1.0 / period
    overrides: dict[str, Any] = {}
    for c in columns:
        frequency = c.friction.frequency or cycle_hz or math.sqrt(
            2 * 9.80665 / (sum(b.rest_level for b in c.branches) + sum(s.length for s in c.segments))) / (2 * math.pi)
        prefix = f"columns.{c.name}.friction"
        overrides.update({f"{prefix}.laminar_wall_friction": True, f"{prefix}.wall_law": "oscillatory",
                          f"{prefix}.frequency_source": "cycle", f"{prefix}.frequency": float(frequency)})
    raw = engine.config.model_dump(mode="python", by_alias=True)
    for path, value in overrides.items():
        apply_override(raw, path, value)
    from ..model import build_engine

    try:
        model = EngineModel.model_validate(raw)
    except ValidationError as exc:
        raise DesignError(format_pydantic_errors(raw, exc, "the geometric friction laws (design friction: "
                                                 "geometric; 'friction: engine' keeps the engine file's laws)"))
    return build_engine(model), overrides


def space_from_file(path: str | Path, engine: Engine | None = None) -> tuple[Engine, DesignSpace, dict[str, Any]]:
    """The engine (``engine:``, a path relative to the file, unless given) and the design space
    (``design:``) of a study file; returns (engine, space, the file's raw mapping)."""
    from ..config import load_model
    from ..model import build_engine

    path = Path(path)
    raw = read_yaml_mapping(path, what="study file", error=DesignError)
    if engine is None:
        if "engine" not in raw:
            raise DesignError(f"{path}: no 'engine:' (the engine file, relative to the study file)")
        engine = build_engine(load_model((path.parent / str(raw["engine"])).resolve()))
    if "design" not in raw:
        raise DesignError(f"{path}: no 'design:' section (design variables)")
    space = DesignSpace.from_spec(engine, load_design_spec(raw["design"], where=f"{path}: design"))
    return space.engine, space, raw


def _parameter(engine: Engine, path: str, where: str, errors: list[str]):
    try:
        return engine.parameters[engine.param_index(path)]
    except KeyError:
        close = [n for n in engine.param_names if n.split(".")[-1] == path.split(".")[-1]][:5]
        errors.append(f"{where}: unknown parameter {path!r}" + (f" (parameters ending alike: {close})" if close else
                                                               " (see `flpee check MODEL` for the list)"))
        return None


def _si(value: float | str, dimension: str, where: str, errors: list[str]) -> float | None:
    try:
        out = to_si(value, dimension)
    except UnitError as exc:
        errors.append(f"{where}: {exc}")
        return None
    if not math.isfinite(out):
        errors.append(f"{where}: {value!r} is not a finite number")
        return None
    return out


__all__ = ["DesignCheck", "DesignError", "DesignSpace", "DesignSpaceSpec", "DesignVariable", "VariableSpec",
           "design_overlay", "engine_of", "geometric_friction", "load_design_spec", "space_from_file"]
