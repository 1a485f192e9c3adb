"""Bad input: every invalid engine definition raises ModelError with a message that names the field
path and the offending value; run-time physical limits stop a simulation cleanly.

The base of every case is the shipped models/u_engine.yaml (raw YAML), with one thing broken.
"""

from __future__ import annotations

import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from flpee_opt.config import ModelError, apply_override, build_model, load_model
from flpee_opt.model import build_engine
from flpee_opt.simulate import Simulator

ROOT = Path(__file__).resolve().parents[1]
U_ENGINE = ROOT / "models" / "u_engine.yaml"
DATA = Path(__file__).parent / "data"
G = 9.80665  # m/s^2


@pytest.fixture()
def raw() -> dict:
    return copy.deepcopy(yaml.safe_load(U_ENGINE.read_text()))


def error_of(data: dict) -> str:
    with pytest.raises(ModelError) as info:
        build_model(data)
    return str(info.value)


def assert_names(message: str, *fragments: str) -> None:
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} missing from the error message:\n{message}"


def test_the_base_file_is_valid(raw):
    build_model(raw)  # every case below breaks exactly one thing of a valid file


# --------------------------------------------------------------------------------------------------
# schema errors
# --------------------------------------------------------------------------------------------------
def test_unknown_key_typo(raw):
    raw["columns"][0]["branches"][0]["diamter"] = "41 mm"
    msg = error_of(raw)
    assert_names(msg, "columns.main.branches.cold.diamter", "unknown key", "'41 mm'")


def test_unknown_top_level_section(raw):
    raw["valvs"] = []
    assert_names(error_of(raw), "valvs: unknown key")


def test_wrong_unit(raw):
    raw["columns"][0]["branches"][0]["diameter"] = "40 kg"
    assert_names(error_of(raw), "columns.main.branches.cold.diameter", "'40 kg'", "is not a length", "'m'")


@pytest.mark.parametrize("text, why", [("40 furlongz", "unknown unit 'furlongz'"),
                                       ("forty mm", "cannot read 'forty mm'")])
def test_unparseable_unit(raw, text, why):
    raw["valves"][0]["diameter"] = text
    assert_names(error_of(raw), "valves.inlet.diameter", repr(text), why)


@pytest.mark.parametrize(
    "where, value, path, rule",
    [
        (("columns", 0, "branches", 0, "diameter"), "-40 mm", "columns.main.branches.cold.diameter",
         "greater than 0"),
        (("columns", 0, "branches", 1, "diameter"), 0, "columns.main.branches.hot.diameter", "greater than 0"),
        (("valves", 0, "diameter"), "0 mm", "valves.inlet.diameter", "greater than 0"),
        (("chambers", 2, "volume"), "0 L", "chambers.tank.volume", "greater than 0"),
        (("chambers", 0, "dead_volume"), "-1 L", "chambers.compression.dead_volume", "greater than or equal to 0"),
        (("columns", 0, "segments", 0, "length"), "-383 mm", "columns.main.segments.bend.length", "greater than 0"),
        (("liquid", "density"), "0 kg/m^3", "liquid.density", "greater than 0"),
    ],
)
def test_negative_and_zero_sizes(raw, where, value, path, rule):
    node = raw
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    assert_names(error_of(raw), path, rule, f"(got {value!r})")


def test_boolean_is_not_a_quantity(raw):
    # pydantic's lax float parsing would read YAML 'true' as 1.0 (here: a 1 m diameter)
    raw["columns"][0]["branches"][0]["diameter"] = True
    assert_names(error_of(raw), "columns.main.branches.cold.diameter", "boolean", "(got True)")


def test_missing_required_field(raw):
    del raw["columns"][0]["branches"][1]["cylinder_height"]
    assert_names(error_of(raw), "columns.main.branches.hot.cylinder_height", "required field is missing")


@pytest.mark.parametrize("end", ["from", "to"])
def test_valve_naming_an_unknown_chamber(raw, end):
    raw["valves"][1][end] = "tnak"
    msg = error_of(raw)
    assert_names(msg, f"valves.delivery.{end}", "unknown chamber 'tnak'", "'tank'")
    assert "(top level)" not in msg  # the line starts with the field path itself


def test_chamber_naming_an_unknown_branch(raw):
    raw["chambers"][0]["branches"] = ["colt"]
    assert_names(error_of(raw), "chambers.compression.branches", "unknown branch 'colt'")


@pytest.mark.parametrize("rest", ["450 mm", "500 mm"])
def test_rest_level_at_or_above_the_cylinder_head(raw, rest):
    raw["columns"][0]["branches"][1]["rest_level"] = rest
    value = f"{float(rest.split()[0]) / 1000:g} m"
    assert_names(error_of(raw), "columns.main.branches.hot", "rest_level", value,
                 "more liquid than the branch can hold")


@pytest.mark.parametrize("gas", ["xenonium", {"name": "xenonium"}])
def test_unknown_gas(raw, gas):
    raw["gas"] = gas
    assert_names(error_of(raw), "gas:", "unknown gas 'xenonium'", "'helium'")


def test_column_with_three_branches(raw):
    raw["columns"][0]["branches"].append(
        {"name": "third", "diameter": "40 mm", "cylinder_height": "450 mm", "rest_level": "250 mm"})
    assert_names(error_of(raw), "columns.main.branches", "exactly 2 branches", "got 3")


@pytest.mark.parametrize("displacement, branch, where", [("0.5 m", "cold", "above its cylinder head"),
                                                          ("-0.3 m", "cold", "below its bottom"),
                                                          ("-0.21 m", "hot", "above its cylinder head")])
def test_initial_displacement_outside_the_branches(raw, displacement, branch, where):
    # cold: rest 250 mm in a 450 mm cylinder; hot moves opposite: -x (equal diameters)
    raw["columns"][0]["initial"]["displacement"] = displacement
    value = f"{float(displacement.split()[0]):g} m"
    assert_names(error_of(raw), "columns.main", "initial.displacement", value, f"branch {branch!r}", where)


# --------------------------------------------------------------------------------------------------
# --set overrides
# --------------------------------------------------------------------------------------------------
def test_bad_set_path_unknown_section():
    with pytest.raises(ModelError) as info:
        load_model(U_ENGINE, ["no.such.path=1"])
    assert_names(str(info.value), "no: unknown key", "--set no.such.path=1")


def test_bad_set_path_misspelt_field():
    with pytest.raises(ModelError) as info:
        load_model(U_ENGINE, ["columns.main.friction.dry_forse=1 N"])
    assert_names(str(info.value), "columns.main.friction.dry_forse", "unknown key", "'1 N'")


def test_bad_set_path_unknown_list_entry():
    with pytest.raises(ModelError) as info:
        load_model(U_ENGINE, ["columns.mian.friction.dry_force=1 N"])
    assert_names(str(info.value), "columns.mian.friction.dry_force", "no entry named 'mian'", "['main']")


def test_bad_set_value_unit():
    with pytest.raises(ModelError) as info:
        load_model(U_ENGINE, ["valves.discharge.diameter=4 kg"])
    assert_names(str(info.value), "valves.discharge.diameter", "'4 kg'", "is not a length")


def test_bad_set_path_through_a_value(raw):
    with pytest.raises(ModelError) as info:
        apply_override(raw, "columns.main.branches.cold.diameter.inner", 0.03)
    assert_names(str(info.value), "columns.main.branches.cold.diameter.inner", "is a value, not a section")
    with pytest.raises(ModelError) as info:
        load_model(U_ENGINE, ["columns.main.friction.dry_force"])  # no '='
    assert_names(str(info.value), "'columns.main.friction.dry_force'", "PATH=VALUE")


def test_good_set_is_applied():
    # the counterpart of the cases above: a valid override changes the SI value (3 mm -> 0.003 m)
    model = load_model(U_ENGINE, ["valves.discharge.diameter=3 mm"])
    assert next(v for v in model.valves if v.name == "discharge").diameter == pytest.approx(0.003, rel=1e-12)


# --------------------------------------------------------------------------------------------------
# run-time limits: the run stops at the physical limit, names branch and time, keeps only valid states
# --------------------------------------------------------------------------------------------------
OPEN_U = DATA / "phys_open_u.yaml"


def stop_time(message: str) -> float:
    match = re.search(r"at t = ([0-9.eE+-]+) s", message)
    assert match, message
    return float(match.group(1))


def check_stopped(result, branch: str, what: str) -> float:
    assert result.status == "stopped", result.message
    assert_names(result.message, f"branch {branch!r}", what)
    t_stop = stop_time(result.message)
    assert not np.isnan(result.x).any() and not np.isnan(result.q).any()
    assert result.t[-1] == pytest.approx(t_stop, rel=1e-5)  # samples end at the limit ...
    assert result.events[-1].kind == "limit"  # ... which is the last event
    return t_stop


@pytest.mark.parametrize("v0, branch, what, travel", [(3.0, "b1", "cylinder head", 0.20),
                                                       (-3.0, "b1", "emptied", 0.25)])
def test_liquid_reaches_a_limit_of_the_open_u(v0, branch, what, travel):
    """Frictionless open U of equal branches is a linear oscillator: x = (v0/omega) sin(omega t); the level
    of b1 reaches its head (clearance 0.20 m) or its bottom (0.25 m) at t = asin(omega travel/|v0|)/omega."""
    sets = {"columns.u.initial.displacement": 0, "columns.u.initial.velocity": f"{v0} m/s",
            "columns.u.branches.b2.cylinder_height": "700 mm"}  # b2 long enough not to be the first limit
    engine = build_engine(load_model(OPEN_U, sets))
    result = Simulator(engine).run(t_end=2.0)
    t_stop = check_stopped(result, branch, what)
    omega = math.sqrt(2 * G / 0.883)  # liquid length 0.25 + 0.25 + 0.383 m
    t_ref = math.asin(omega * travel / abs(v0)) / omega  # 0.0678 s (head), 0.0856 s (bottom)
    assert t_stop == pytest.approx(t_ref, rel=1e-5)  # event location ~1e-13 s, integration rtol 1e-8
    ix = engine.state_index("u.x")
    x_end = result.x[-1, ix] * engine.x_scale[ix]
    assert x_end == pytest.approx(math.copysign(travel, v0), rel=1e-6)  # level exactly at the limit


def test_large_pressure_difference_drives_the_liquid_to_the_head():
    """3 bar over b1, b2 open: the equilibrium would be 10 m away, so b2's level reaches its head."""
    raw = yaml.safe_load(OPEN_U.read_text())
    raw["chambers"] = [{"name": "c1", "branches": ["b1"], "dead_volume": "0.05 L",
                        "initial": {"pressure": "3 bar"}}]
    engine = build_engine(build_model(raw))
    result = Simulator(engine).run(t_end=2.0)
    t_stop = check_stopped(result, "b2", "cylinder head")
    assert 0.0 < t_stop < 1.0
    ix = engine.state_index("u.x")
    # b2 rises by -x (equal diameters) up to its clearance 450 - 250 mm
    assert result.x[-1, ix] * engine.x_scale[ix] == pytest.approx(-0.20, rel=1e-6)
    assert np.all(result.output("c1.V") > 0) and np.all(result.output("c1.p") > 0)  # only valid states


def test_simulator_start_vectors_of_the_wrong_length_are_clear_errors():
    engine = build_engine(load_model(Path(__file__).resolve().parents[1] / "models" / "u_engine.yaml"))
    with pytest.raises(ValueError, match=r"u0 has 3 entries; engine 'u_engine' has 7: .*discharge.regime"):
        Simulator(engine).run(t_end=0.1, u0=np.zeros(3))
    with pytest.raises(ValueError, match=r"x0 has 2 entries; engine 'u_engine' has 10: main.x, main.v"):
        Simulator(engine).run(t_end=0.1, x0=np.zeros(2))
