"""Engine definition files (YAML): schema, validation, overrides and the parameter table.

An engine file describes the ambient state, the gas, the liquid, the liquid columns (U-tubes), the gas
chambers and the valves.  It is validated by the pydantic models below.  Every physical number may be
given with a unit string; after validation all numbers are SI floats.

Overrides ``--set PATH=VALUE`` address the raw YAML by a dotted path in which list entries are selected
by their ``name``: ``columns.main.friction.dry_force=1.5 N`` or ``valves.discharge.diameter=3 mm``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from .gas import GAS_LIBRARY, GasProperties
from .physics.geometry import circle_area
from .schema import Dim, NonNegative, Positive, Q, SchemaError, Strict, format_pydantic_errors, read_yaml_mapping
from .units import SI_UNITS


class ModelError(SchemaError):
    """An engine definition is invalid.  The message names the field, the value and what is allowed."""


# --------------------------------------------------------------------------------------------------
# ambient, gas, liquid
# --------------------------------------------------------------------------------------------------
class Ambient(Strict):
    pressure: Positive("pressure") = 101325.0
    temperature: Positive("temperature") = 293.15


class Gas(Strict):
    """Working gas: an ideal gas with constant heat capacities."""

    name: str = "air"
    gamma: Q("dimensionless", gt=1.0, le=1.7)
    gas_constant: Positive("specific_gas_constant")

    @model_validator(mode="before")
    @classmethod
    def _from_library(cls, data: Any) -> Any:
        if isinstance(data, str):
            data = {"name": data}
        if isinstance(data, dict) and ("gamma" not in data or "gas_constant" not in data):
            name = str(data.get("name", "air")).lower()
            if name not in GAS_LIBRARY:
                raise ValueError(
                    f"unknown gas {name!r}: use one of {sorted(GAS_LIBRARY)} or give 'gamma' and 'gas_constant'"
                )
            lib: GasProperties = GAS_LIBRARY[name]
            data = {"name": name, "gamma": lib.gamma, "gas_constant": lib.gas_constant, **data}
        return data


class Liquid(Strict):
    name: str = "water"
    density: Positive("density") = 998.0
    viscosity: NonNegative("dynamic_viscosity") = 1.0e-3


# --------------------------------------------------------------------------------------------------
# liquid columns
# --------------------------------------------------------------------------------------------------
class Branch(Strict):
    """A vertical cylinder of a U column.  Heights are measured from the bottom of the cylinder."""

    name: str
    diameter: Positive("length")
    cylinder_height: Positive("length")
    rest_level: Positive("length")

    @model_validator(mode="after")
    def _fits(self) -> Branch:
        if self.rest_level >= self.cylinder_height:
            raise ValueError(
                f"rest_level {self.rest_level:.4g} m must be below cylinder_height {self.cylinder_height:.4g} m "
                "(more liquid than the branch can hold)"
            )
        return self

    @property
    def area(self) -> float:
        """Cross-section pi D^2 / 4 (m^2)."""
        return circle_area(self.diameter)


class Segment(Strict):
    """A connecting pipe between the two branches of a U, full of liquid at all times."""

    name: str = ""
    length: Positive("length")
    diameter: Positive("length")
    minor_loss_k: NonNegative("dimensionless") = 0.0


class Friction(Strict):
    """Losses of a column, referred to the velocity of its first branch (see ``physics.friction``)."""

    dry_force: NonNegative("force") = 0.0
    viscous_coefficient: NonNegative("damping") = 0.0
    turbulent_coefficient: NonNegative("quadratic_damping") = 0.0
    minor_loss_k: NonNegative("dimensionless") = 0.0
    laminar_wall_friction: bool = True
    # which laminar wall-friction law: 'steady' (Hagen-Poiseuille) or 'oscillatory' (the pipe's laminar
    # impedance at ``frequency``, the column's oscillation frequency: see physics.friction)
    wall_law: Literal["steady", "oscillatory"] = "steady"
    # the oscillatory law's frequency: time-stepping (simulate, verify, calibrate) always uses this declared
    # value; the periodic solve uses the cycle's own frequency 1/period with frequency_source 'cycle' (the
    # declared value is then its starting point only) or the declared value with 'declared'
    frequency: Positive("frequency") | None = None
    frequency_source: Literal["cycle", "declared"] = "cycle"
    # dimensionless multiplier of the laminar wall law's shear (damping, and added mass of the oscillatory law)
    wall_multiplier: NonNegative("dimensionless") = 1.0
    # turbulent wall friction added to the laminar law: 'none', 'darcy' (the given darcy_factor, dp = f L/D
    # rho u|u|/2) or 'blasius' (smooth pipe, f = 0.3164 Re^-1/4 on the instantaneous Reynolds number)
    turbulent_wall_law: Literal["none", "darcy", "blasius"] = "none"
    darcy_factor: Positive("dimensionless") | None = None
    turbulent_multiplier: NonNegative("dimensionless") = 1.0

    @model_validator(mode="after")
    def _turbulent_wall_law(self) -> Friction:
        if self.turbulent_wall_law == "darcy" and self.darcy_factor is None:
            raise ValueError("turbulent_wall_law 'darcy' needs darcy_factor, the Darcy friction factor f_D of the "
                             "pipes (e.g. 0.03; dp = f_D L/D rho u|u|/2)")
        if self.darcy_factor is not None and self.turbulent_wall_law != "darcy":
            raise ValueError(f"darcy_factor {self.darcy_factor:.6g} only applies to turbulent_wall_law 'darcy' "
                             f"(got turbulent_wall_law {self.turbulent_wall_law!r}; allowed: 'none', 'darcy', "
                             "'blasius')")
        return self


class Generator(Strict):
    """Linear generator on the column: force -c_g v, electrical power c_g v^2."""

    damping: NonNegative("damping") = 0.0


class ColumnInitial(Strict):
    displacement: Q("length") = 0.0
    velocity: Q("velocity") = 0.0


class Column(Strict):
    """A U-tube of liquid: exactly two vertical branches joined by connecting segments.

    Engines with more branches (W-tube, ...) are built from several columns whose branches share gas
    chambers.  The column's coordinate ``x`` is the rise of the liquid level in its first branch.
    """

    name: str
    branches: list[Branch]
    segments: list[Segment] = Field(default_factory=list)
    friction: Friction = Friction()
    generator: Generator = Generator()
    initial: ColumnInitial = ColumnInitial()

    @model_validator(mode="before")
    @classmethod
    def _name_segments(cls, data: Any) -> Any:
        if isinstance(data, dict) and isinstance(data.get("segments"), list):
            segments = []
            for i, seg in enumerate(data["segments"]):
                if isinstance(seg, dict) and not seg.get("name"):
                    seg = {**seg, "name": f"segment{i + 1}"}
                segments.append(seg)
            data = {**data, "segments": segments}
        return data

    @field_validator("branches")
    @classmethod
    def _two_branches(cls, value: list[Branch]) -> list[Branch]:
        if len(value) != 2:
            raise ValueError(
                f"a column has exactly 2 branches (got {len(value)}); build W-tubes and other multi-branch "
                "engines from several columns whose branches share a gas chamber"
            )
        return value

    @model_validator(mode="after")
    def _oscillatory_wall_law(self) -> Column:
        """The oscillatory wall law needs the frequency (its Womersley-number range: ``EngineModel``)."""
        friction = self.friction
        if not friction.laminar_wall_friction or friction.wall_law != "oscillatory":
            return self
        if friction.frequency is None:
            raise ValueError("friction.wall_law 'oscillatory' needs friction.frequency, the column's oscillation "
                             "frequency (e.g. '0.75 Hz')")
        return self

    @model_validator(mode="after")
    def _initial_levels_inside(self) -> Column:
        """The initial displacement must leave liquid in both branches and below both cylinder heads."""
        b1, b2 = self.branches
        x0 = self.initial.displacement
        for branch, rise in ((b1, x0), (b2, -x0 * b1.area / b2.area)):
            level = branch.rest_level + rise
            if not 0.0 < level < branch.cylinder_height:
                where = "above its cylinder head" if level >= branch.cylinder_height else "below its bottom (empty)"
                raise ValueError(
                    f"initial.displacement {x0:.6g} m puts the liquid level of branch {branch.name!r} at "
                    f"{level:.4g} m, {where}: the level must stay between 0 and cylinder_height "
                    f"{branch.cylinder_height:.4g} m (rest_level {branch.rest_level:.4g} m)"
                )
        return self


# --------------------------------------------------------------------------------------------------
# gas chambers
# --------------------------------------------------------------------------------------------------
class Wall(Strict):
    """Heat exchange with a wall at fixed temperature: Q = conductance * (T_wall - T_gas)."""

    conductance: NonNegative("conductance") = 0.0
    temperature: Positive("temperature") = 293.15


class ChamberInitial(Strict):
    pressure: Positive("pressure") | None = None
    temperature: Positive("temperature") | None = None


class Chamber(Strict):
    """A gas space: above one or more branches (variable volume) or of fixed volume.

    ``branches`` lists the branches whose liquid surface bounds the chamber; the volume is then
    ``dead_volume + sum(A_i * (cylinder_height_i - rest_level_i - z_i))``.  A chamber without branches
    has the fixed volume ``volume`` (buffer tank, heater).
    """

    name: str
    branches: list[str] = Field(default_factory=list)
    dead_volume: NonNegative("volume") = 0.0
    volume: Positive("volume") | None = None
    wall: Wall | None = None
    initial: ChamberInitial = ChamberInitial()

    @model_validator(mode="after")
    def _kind(self) -> Chamber:
        if self.branches and self.volume is not None:
            raise ValueError("give either 'branches' (a cylinder chamber) or 'volume' (a fixed volume), not both")
        if not self.branches and self.volume is None:
            raise ValueError("a chamber needs 'branches' (cylinder chamber) or 'volume' (fixed volume)")
        if self.name == "ambient":
            raise ValueError("'ambient' is reserved for the surroundings")
        return self


# --------------------------------------------------------------------------------------------------
# valves
# --------------------------------------------------------------------------------------------------
class Trigger(Strict):
    """A piston event that opens or closes a controlled valve after a constant delay.

    * ``top`` / ``bottom``: the liquid level in ``branch`` reaches its highest / lowest point;
    * ``level``: the liquid level in ``branch`` (rise from its rest level) crosses ``level`` going
      ``rising``, ``falling`` or ``either``;
    * ``opened``: ``delay`` after this valve opened (only for ``close``).
    """

    event: Literal["top", "bottom", "level", "opened"]
    branch: str | None = None
    level: Q("length") | None = None
    direction: Literal["rising", "falling", "either"] = "either"
    delay: NonNegative("time") = 0.0

    @model_validator(mode="after")
    def _consistent(self) -> Trigger:
        if self.event in ("top", "bottom", "level") and not self.branch:
            raise ValueError(f"trigger on {self.event!r} needs 'branch'")
        if self.event == "level" and self.level is None:
            raise ValueError("trigger on 'level' needs 'level'")
        if self.event != "level" and self.level is not None:
            raise ValueError(f"'level' only applies to triggers on 'level', not {self.event!r}")
        return self


class ValveBase(Strict):
    name: str
    from_: str = Field(alias="from")
    to: str
    diameter: Positive("length")
    discharge_coefficient: Q("dimensionless", gt=0, le=1.0) = 0.7
    output: bool = False

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    @model_validator(mode="after")
    def _ends(self) -> ValveBase:
        if self.from_ == self.to:
            raise ValueError(f"valve connects {self.from_!r} to itself")
        return self

    @property
    def area(self) -> float:
        """Cross-section pi D^2 / 4 (m^2)."""
        return circle_area(self.diameter)


class CheckValve(ValveBase):
    """Opens when p_from - p_to exceeds ``cracking_pressure``; fully open at ``full_open_pressure``."""

    kind: Literal["check"]
    cracking_pressure: NonNegative("pressure") = 0.0
    full_open_pressure: Positive("pressure") = 2000.0

    @model_validator(mode="after")
    def _pressures(self) -> CheckValve:
        if self.full_open_pressure <= self.cracking_pressure:
            raise ValueError(
                f"full_open_pressure {self.full_open_pressure:.6g} Pa must exceed cracking_pressure "
                f"{self.cracking_pressure:.6g} Pa"
            )
        return self


class ControlledValve(ValveBase):
    """Opened and closed by piston events (each with a constant delay); flow in both directions."""

    kind: Literal["controlled"]
    open: Trigger
    close: Trigger
    initially_open: bool = False

    @model_validator(mode="after")
    def _triggers(self) -> ControlledValve:
        if self.open.event == "opened":
            raise ValueError("'open' cannot be triggered by 'opened'")
        return self


class Orifice(ValveBase):
    """A fixed orifice, always open (e.g. the discharge to the external expander)."""

    kind: Literal["orifice"]


Valve = Annotated[CheckValve | ControlledValve | Orifice, Field(discriminator="kind")]


# --------------------------------------------------------------------------------------------------
# numerics
# --------------------------------------------------------------------------------------------------
class Smoothing(Strict):
    """Widths of the smoothed non-smooth laws (see ``physics.smoothing``), one per kind of law.

    - ``pressure_width`` (Pa, default 20 Pa): the orifice law (Saint-Venant-Wantzel flow through every
      valve) is regularised within this pressure difference of equal pressures, and a check valve's
      opening within this much of its crack pressure.  20 Pa is 1e-4 of the working pressure; the
      verification cases see it at the 1e-4 level only where the flow reverses (TUS12c), but the shipped
      engines' valves run at pressure drops of tens to hundreds of Pa, where it is not negligible: their
      net power rises by about 1 % at 5 Pa and 1.6 % at 1.25 Pa (U-engine 3.234 / 3.264 / 3.282 W,
      W-engine 26.39 / 26.66 / 26.82 W).  Smaller widths cost the periodic solve more map steps.
    - ``velocity_width`` (m/s, default 1 mm/s): the sign of the column velocity in the dry-friction
      force of the smooth formulations (collocation, calibration) and the |v| of the Blasius wall law.
      The time-stepping simulator uses the sharp sign (it locates the stops as events).

    Smaller widths give laws closer to the sharp ones; each is set on its own (``--set
    smoothing.pressure_width=2``), and calibration sets ``velocity_width`` through its own continuation.
    """

    pressure_width: Positive("pressure") = 20.0
    velocity_width: Positive("velocity") = 1.0e-3


class PoincareSection(Strict):
    event: Literal["top", "bottom"] = "top"
    branch: str | None = None


class Simulation(Strict):
    rtol: Q("dimensionless", gt=0, lt=1e-2) = 1e-8
    atol: Q("dimensionless", gt=0, lt=1e-2) = 1e-9
    max_step: Positive("time") = 0.01
    t_end: Positive("time") = 10.0
    max_cycles: int = Field(default=2000, gt=1)
    min_cycles: int = Field(default=10, ge=2)
    periodic_tolerance: Q("dimensionless", gt=0, lt=1) = 1e-5
    poincare: PoincareSection = PoincareSection()
    output_step: Positive("time") = 1.0e-3


class EngineModel(Strict):
    name: str
    description: str = ""
    ambient: Ambient = Ambient()
    gas: Gas = Field(default_factory=lambda: Gas.model_validate("air"))
    liquid: Liquid = Liquid()
    columns: list[Column] = Field(default_factory=list)
    chambers: list[Chamber] = Field(default_factory=list)
    valves: list[Valve] = Field(default_factory=list)
    smoothing: Smoothing = Smoothing()
    simulation: Simulation = Simulation()

    @model_validator(mode="after")
    def _cross_references(self) -> EngineModel:
        errors: list[str] = []
        for kind, items in (("column", self.columns), ("chamber", self.chambers), ("valve", self.valves)):
            names = [item.name for item in items]
            for name in {n for n in names if names.count(n) > 1}:
                errors.append(f"{kind} name {name!r} is used more than once")
        if not self.columns and not self.chambers:
            errors.append("the engine needs at least one liquid column or one gas chamber")
        branch_names = [b.name for c in self.columns for b in c.branches]
        for name in {n for n in branch_names if branch_names.count(n) > 1}:
            errors.append(f"branch name {name!r} is used more than once (branch names are global)")
        owner: dict[str, str] = {}
        for chamber in self.chambers:
            for branch in chamber.branches:
                if branch not in branch_names:
                    errors.append(
                        f"chambers.{chamber.name}.branches: unknown branch {branch!r} (known: {branch_names})"
                    )
                elif branch in owner:
                    errors.append(
                        f"chambers.{chamber.name}.branches: branch {branch!r} already lies under chamber "
                        f"{owner[branch]!r}"
                    )
                else:
                    owner[branch] = chamber.name
        chamber_names = [c.name for c in self.chambers] + ["ambient"]
        for valve in self.valves:
            for end, value in (("from", valve.from_), ("to", valve.to)):
                if value not in chamber_names:
                    errors.append(
                        f"valves.{valve.name}.{end}: unknown chamber {value!r} (allowed: {chamber_names})"
                    )
            if isinstance(valve, ControlledValve):
                for which in ("open", "close"):
                    trig: Trigger = getattr(valve, which)
                    if trig.branch is not None and trig.branch not in branch_names:
                        errors.append(
                            f"valves.{valve.name}.{which}.branch: unknown branch {trig.branch!r} "
                            f"(known: {branch_names})"
                        )
        sec = self.simulation.poincare
        if sec.branch is not None and sec.branch not in branch_names:
            errors.append(f"simulation.poincare.branch: unknown branch {sec.branch!r} (known: {branch_names})")
        nu = self.liquid.viscosity / self.liquid.density
        for column in self.columns:
            friction = column.friction
            if not (friction.laminar_wall_friction and friction.wall_law == "oscillatory" and friction.frequency):
                continue
            for piece, diameter in [(b.name, b.diameter) for b in column.branches] + [
                    (seg.name, seg.diameter) for seg in column.segments]:
                wo = 0.5 * diameter * math.sqrt(2 * math.pi * friction.frequency / nu) if nu > 0 else math.inf
                if wo < 5.0:
                    errors.append(f"columns.{column.name}.friction.wall_law: 'oscillatory' needs a Womersley number "
                                  f"R sqrt(omega/nu) of at least 5 in every pipe, and {piece!r} has {wo:.3g} (the law's "
                                  "expansion does not hold there: use wall_law 'steady')")
        if errors:
            raise ValueError("; ".join(errors))
        return self

    # convenience --------------------------------------------------------------------------------
    def branch(self, name: str) -> tuple[int, int, Branch]:
        """Return (column index, branch index within the column, branch) for a branch name."""
        for ci, column in enumerate(self.columns):
            for bi, branch in enumerate(column.branches):
                if branch.name == name:
                    return ci, bi, branch
        raise KeyError(name)

    def chamber_above(self, branch_name: str) -> Chamber | None:
        for chamber in self.chambers:
            if branch_name in chamber.branches:
                return chamber
        return None

    @property
    def poincare_branch(self) -> str | None:
        if self.simulation.poincare.branch:
            return self.simulation.poincare.branch
        return self.columns[0].branches[0].name if self.columns else None


def cycle_frequency_paths(model: EngineModel) -> list[str]:
    """Parameter paths of the oscillatory wall law's frequency that the periodic solve replaces by the
    cycle's own frequency 1/period (columns with ``wall_law: oscillatory`` and ``frequency_source: cycle``)."""
    return [f"columns.{c.name}.friction.frequency" for c in model.columns
            if c.friction.laminar_wall_friction and c.friction.wall_law == "oscillatory"
            and c.friction.frequency_source == "cycle"]


# --------------------------------------------------------------------------------------------------
# loading, overrides, error formatting
# --------------------------------------------------------------------------------------------------
def _parse_override_value(text: str) -> Any:
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def apply_override(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``value`` at dotted ``path`` in the raw engine dict; list entries are addressed by name."""
    if not path:
        raise ModelError("--set: empty path")
    keys = path.split(".")
    node: Any = data
    walked: list[str] = []
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        if isinstance(node, list):
            matches = [entry for entry in node if isinstance(entry, dict) and entry.get("name") == key]
            if not matches:
                names = [entry.get("name") for entry in node if isinstance(entry, dict)]
                raise ModelError(f"--set {path}: no entry named {key!r} in {'.'.join(walked)} (names: {names})")
            if last:
                raise ModelError(f"--set {path}: cannot replace a whole list entry; name one of its fields")
            node = matches[0]
        elif isinstance(node, dict):
            if last:
                node[key] = value
                return
            if key not in node or node[key] is None:
                node[key] = {}
            node = node[key]
        else:
            raise ModelError(f"--set {path}: {'.'.join(walked)} is a value, not a section")
        walked.append(key)


_VALVE_TAGS = ("check", "controlled", "orifice")  # discriminator tags pydantic inserts in valve error locations


def format_validation_error(raw: dict[str, Any], exc: ValidationError, source: str = "",
                            overrides: list[tuple[str, Any]] | None = None) -> str:
    """One line per error: dotted path, message, offending value; ``overrides`` (``--set`` items) that
    wrote into the failing field are named, so that a mistyped ``--set`` path is recognisable."""
    return format_pydantic_errors(raw, exc, f"invalid engine definition{f' {source}' if source else ''}", overrides,
                                  unknown_key="unknown key (check the spelling; see the schema in flpee_opt/config.py)",
                                  tags=_VALVE_TAGS)


def build_model(raw: dict[str, Any], source: str = "",
                overrides: list[tuple[str, Any]] | None = None) -> EngineModel:
    try:
        return EngineModel.model_validate(raw)
    except ValidationError as exc:
        raise ModelError(format_validation_error(raw, exc, source, overrides)) from None


def load_raw(path: str | Path) -> dict[str, Any]:
    return read_yaml_mapping(path, what="engine file", error=ModelError)


def load_model(
    path: str | Path,
    overrides: list[str] | dict[str, Any] | None = None,
    params_files: list[str | Path] | None = None,
) -> EngineModel:
    """Load and validate an engine file, applying ``--params`` overlay files then ``--set`` overrides."""
    raw = copy.deepcopy(load_raw(path))
    for overlay in params_files or []:
        for key, value in overlay_items(overlay):
            apply_override(raw, key, value)
    items = _override_items(overrides)
    for key, value in items:
        apply_override(raw, key, value)
    return build_model(raw, source=str(path), overrides=items)


def overlay_items(path: str | Path) -> list[tuple[str, Any]]:
    """The (dotted path, value) pairs of a ``--params`` overlay file: a mapping of parameter paths, nested
    or dotted, optionally under ``parameters:`` (e.g. the ``calibrated.yaml`` of a calibration)."""
    data = load_raw(path)
    return list(_flatten_overlay(data.get("parameters", data)).items())


def _flatten_overlay(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.update(_flatten_overlay(value, full))
        else:
            out[full] = value
    return out


def override_items(overrides: list[str] | dict[str, Any] | None) -> list[tuple[str, Any]]:
    """``--set`` overrides as (dotted path, value) pairs: a mapping as it is, a list of ``PATH=VALUE`` strings
    split (values read as YAML scalars, e.g. ``1.5`` or ``'1.5 N'``); a string without ``=`` is a
    :class:`ModelError`."""
    return _override_items(overrides)


def _override_items(overrides: list[str] | dict[str, Any] | None) -> list[tuple[str, Any]]:
    if overrides is None:
        return []
    if isinstance(overrides, dict):
        return list(overrides.items())
    items = []
    for text in overrides:
        if "=" not in text:
            raise ModelError(f"--set {text!r}: expected PATH=VALUE, e.g. columns.main.friction.dry_force='1 N'")
        key, value = text.split("=", 1)
        items.append((key.strip(), _parse_override_value(value.strip())))
    return items


# --------------------------------------------------------------------------------------------------
# parameter table
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParameterInfo:
    """One numeric model parameter: its dotted path, SI value, unit and bounds."""

    path: str
    value: float
    dimension: str
    lower: float
    upper: float

    @property
    def unit(self) -> str:
        return SI_UNITS[self.dimension]


_SKIP_SECTIONS = {"simulation"}


def parameter_table(model: EngineModel) -> list[ParameterInfo]:
    """All numeric physical quantities of the model, in a fixed order, with SI units and bounds."""
    out: list[ParameterInfo] = []

    def walk(obj: BaseModel, prefix: str) -> None:
        for name, info in type(obj).model_fields.items():
            if name in _SKIP_SECTIONS and not prefix:
                continue
            value = getattr(obj, name)
            key = info.alias or name
            path = f"{prefix}.{key}" if prefix else key
            dims = [m for m in info.metadata if isinstance(m, Dim)]
            if not dims:
                # Optional[Q] fields keep their metadata inside the union member
                ann = info.annotation
                for arg in getattr(ann, "__args__", ()) or ():
                    dims += [m for m in getattr(arg, "__metadata__", ()) if isinstance(m, Dim)]
            if dims and isinstance(value, float):
                lower, upper = _bounds(info)
                out.append(ParameterInfo(path, value, dims[0].dimension, lower, upper))
            elif isinstance(value, BaseModel):
                walk(value, path)
            elif isinstance(value, list):
                for entry in value:
                    if isinstance(entry, BaseModel):
                        walk(entry, f"{path}.{getattr(entry, 'name', '')}")

    walk(model, "")
    return out


def _bounds(info: Any) -> tuple[float, float]:
    lower, upper = -math.inf, math.inf
    for meta in info.metadata:
        for attr in ("gt", "ge"):
            if getattr(meta, attr, None) is not None:
                lower = float(getattr(meta, attr))
        for attr in ("lt", "le"):
            if getattr(meta, attr, None) is not None:
                upper = float(getattr(meta, attr))
    return lower, upper
