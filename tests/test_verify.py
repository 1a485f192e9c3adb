"""The verification suite (the seed paper's unit tests TUS, Table 1) against its independent references.

One test per case asserts every compared quantity of the case against its reference (closed form or a
separately written scipy integration, both computed from the case file's parameters) within the stated
tolerance.  The override tests change a physical parameter of a case and check that the reference moves
with the model: both are computed from the same, overridden parameters.
"""

from __future__ import annotations

import json
import math

import pytest

from flpee_opt import verification as verify


def _report(result: verify.CaseResult) -> str:
    return "\n".join(verify.format_table([result]))


@pytest.mark.parametrize("name", verify.list_cases())
def test_case_against_reference(name: str) -> None:
    result = verify.run_case(name)
    assert result.checks, f"{name}: no quantity compared"
    for check in result.checks:
        assert math.isfinite(check.model) and math.isfinite(check.reference), _report(result)
        assert check.rel_error <= check.tolerance, _report(result)


# a physical parameter of the case changes: model and reference must move together
OVERRIDES = [
    ("TUS1a", {"columns.u.segments.bend.length": "600 mm"}),              # liquid length
    ("TUS1b", {"columns.u.branches.right.diameter": "50 mm"}),            # diameter
    ("TUS1b", {"columns.u.branches.right.rest_level": "200 mm"}),         # unequal rest levels
    ("TUS2", {"gas": "helium"}),                                          # gas: gamma 1.667
    ("TUS2", {"chambers.head_right.dead_volume": "0.2 L"}),               # dead volume (asymmetric springs)
    ("TUS3", {"columns.u.friction.dry_force": "1 N"}),
    ("TUS3", {"columns.u.initial.velocity": "0 m/s",                      # released at rest by a pressure
              "chambers.head_left.initial.pressure": "1.05 bar"}),        # difference
    ("TUS4", {"columns.u.friction.laminar_wall_friction": True,           # + Hagen-Poiseuille wall friction
              "liquid.viscosity": "50 mPa*s"}),
    ("TUS5", {"columns.u.segments.bend.minor_loss_k": 1.5}),              # + minor loss in the bend
    ("TUS11a", {"chambers.tank.wall.conductance": "0.3 W/K"}),
    ("TUS11b", {"valves.discharge.diameter": "0.6 mm"}),
    ("TUS12a", {"valves.discharge.diameter": "2 mm"}),
    ("TUS12b", {"chambers.tank.volume": "5 L", "gas": "argon"}),
    ("TUS12c", {"chambers.tank.volume": "2 L"}),
    ("TUS13", {"gas": "co2"}),
    ("TUS21", {"columns.u.generator.damping": "0.5 N*s/m"}),
    ("WTUBE", {"chambers.middle.dead_volume": "0.4 L"}),
]


@pytest.mark.parametrize("name, overrides", OVERRIDES, ids=[f"{n}-{'+'.join(o)}" for n, o in OVERRIDES])
def test_parameter_change_moves_model_and_reference(name: str, overrides: dict) -> None:
    base = verify.run_case(name)
    changed = verify.run_case(name, overrides)
    assert changed.passed, _report(changed)
    assert len(changed.checks) >= 1
    moved = [abs(c.reference / b.reference - 1.0) for b, c in zip(base.checks, changed.checks) if b.reference]
    assert max(moved) > 0.01, f"{name} {overrides}: no reference moved by more than 1 %\n{_report(changed)}"


def test_override_strings_like_the_cli() -> None:
    result = verify.run_case("TUS1b", ["columns.u.branches.right.diameter=50 mm"])
    assert result.passed, _report(result)
    assert result.config.columns[0].branches[1].diameter == pytest.approx(0.05)


def test_tus1_uniform_is_in_the_paper_band() -> None:
    """The uniform TUS1 case has the paper's rig frequency, 0.7-0.8 Hz (Figure 8)."""
    f = verify.run_case("TUS1a").checks[0].reference
    assert 0.7 <= f <= 0.8


def test_run_suite_outputs(tmp_path) -> None:
    json_path = tmp_path / "out" / "verify.json"
    plots = tmp_path / "plots"
    lines: list[str] = []
    code = verify.run_suite(["TUS1a", "tus11a"], str(json_path), str(plots), echo=lines.append)
    assert code == 0
    rows = json.loads(json_path.read_text())
    assert rows and {r["case"] for r in rows} == {"TUS1a", "TUS11a"}
    for row in rows:
        assert set(row) == {"case", "quantity", "model", "reference", "rel_error", "tolerance", "passed"}
        assert row["passed"] is True
    assert (plots / "TUS1a.png").stat().st_size > 0 and (plots / "TUS11a.png").stat().st_size > 0
    assert any("TUS11a" in line and "pass" in line for line in lines)
    assert all("[" not in line for line in lines)  # safe for rich markup


def test_run_suite_reports_failures(monkeypatch) -> None:
    def failing(name, overrides=None):
        return verify.CaseResult(name, [verify.Check(name, "x", 1.1, 1.0, 1e-3)], [])

    monkeypatch.setattr(verify, "run_case", failing)
    lines: list[str] = []
    assert verify.run_suite(["TUS2"], echo=lines.append) == 1
    assert any("FAIL" in line for line in lines)


def test_run_suite_reports_a_case_that_cannot_run(monkeypatch) -> None:
    def broken(name, overrides=None):
        raise RuntimeError("simulation stopped early: liquid reached the cylinder head")

    monkeypatch.setattr(verify, "run_case", broken)
    lines: list[str] = []
    assert verify.run_suite(["TUS4"], echo=lines.append) == 1
    assert any("ERROR" in line and "TUS4" in line for line in lines)


def test_list_and_unknown_cases() -> None:
    names = verify.list_cases()
    assert names[0] == "TUS1a" and "WTUBE" in names and len(names) == len(set(names))
    assert [d["case"] for d in verify.describe_cases()] == names
    for name in names:
        assert verify.case_file(name).exists()
    with pytest.raises(ValueError, match="unknown verification case"):
        verify.run_suite(["TUS99"], echo=lambda _line: None)


def test_check_error_modes() -> None:
    assert verify.Check("c", "q", 1.01, 1.0, 0.02).rel_error == pytest.approx(0.01)
    assert verify.Check("c", "q", 0.0011, 0.001, 0.5, mode="scaled", scale=0.01).rel_error == pytest.approx(0.01)
    bound = verify.Check("c", "q", 0.9, 1.0, 0.0, mode="bound")
    assert bound.rel_error == 0.0 and bound.passed
    assert not verify.Check("c", "q", 1.1, 1.0, 0.0, mode="bound").passed
    assert not verify.Check("c", "q", math.nan, 1.0, 1.0).passed
