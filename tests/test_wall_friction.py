"""Laminar oscillatory wall friction (friction.wall_law: oscillatory): the law against its limits and the
engine file's checks.  The decrement of an open U-tube against the exact Womersley root is the
verification case TUS1c (tests/test_verify.py runs it)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from flpee_opt.config import ModelError, load_model
from flpee_opt.physics.friction import oscillatory_wall_friction
from flpee_opt.verification import womersley_decrement

CASE = Path(__file__).resolve().parents[1] / "flpee_opt" / "data" / "tus" / "tus1c_oscillatory_wall.yaml"


@pytest.mark.parametrize("diameter", [0.02, 0.04, 0.2])
def test_leading_order_is_the_stokes_layer_law(diameter):
    """For Wo >> 1: c = pi D L sqrt(rho mu omega / 2) and m = c / omega, to relative order 1/Wo."""
    rho, mu, omega, length = 998.0, 1e-3, 2 * math.pi * 5.0, 0.8
    area = math.pi * diameter**2 / 4
    c, m = oscillatory_wall_friction(rho, mu, omega, [(length, area)], area)
    stokes = math.pi * diameter * length * math.sqrt(rho * mu * omega / 2)
    wo = diameter / 2 * math.sqrt(omega * rho / mu)
    assert c == pytest.approx(stokes, rel=3.0 / wo)
    assert m == pytest.approx(stokes / omega, rel=3.0 / wo)
    assert abs(c / stokes - 1) > 0.1 / wo  # the second-order term is there (it is what TUS1c needs)


def test_referral_to_the_first_branch_keeps_the_power():
    """A piece of area A_s moves at v A1/A_s: its damping counts (A1/A_s)^2 times, like the other losses."""
    rho, mu, omega = 998.0, 1e-3, 2 * math.pi
    a1, a2 = math.pi * 0.04**2 / 4, math.pi * 0.03**2 / 4
    c_ref, m_ref = oscillatory_wall_friction(rho, mu, omega, [(0.5, a2)], a1)
    c_own, m_own = oscillatory_wall_friction(rho, mu, omega, [(0.5, a2)], a2)
    assert c_ref == pytest.approx(c_own * (a1 / a2) ** 2, rel=1e-12)
    assert m_ref == pytest.approx(m_own * (a1 / a2) ** 2, rel=1e-12)


def test_exact_reference_tends_to_the_inviscid_u_tube():
    """The characteristic-equation root: f -> sqrt(2 g / L) / (2 pi) and the decrement -> 0 as nu -> 0."""
    delta, f = womersley_decrement(0.9, 0.02, 1e-11)
    # what remains is the Stokes layer's added mass, of relative order sqrt(2 nu / omega) / R ~ 1.2e-4
    assert f == pytest.approx(math.sqrt(2 * 9.80665 / 0.9) / (2 * math.pi), rel=3e-4)
    # and the decrement -> its Stokes-layer limit 2 pi zeta, zeta = c / (2 sqrt(k m)), c = pi D L rho sqrt(nu w / 2)
    rho, diameter, length, nu = 1.0, 0.04, 0.9, 1e-11
    area, omega = math.pi * diameter**2 / 4, 2 * math.pi * f
    c = math.pi * diameter * length * rho * math.sqrt(nu * omega / 2)
    zeta = c / (2 * math.sqrt(2 * rho * 9.80665 * area * rho * area * length))
    assert delta == pytest.approx(2 * math.pi * zeta, rel=1e-2)


def test_engine_file_checks_of_the_law():
    with pytest.raises(ModelError, match=r"wall_law 'oscillatory' needs friction.frequency"):
        load_model(CASE, ["columns.u.friction.frequency=null"])
    with pytest.raises(ModelError, match=r"Womersley number .* and 'left' has 1\.[0-9]+"):
        load_model(CASE, ["columns.u.branches.left.diameter=2 mm", "columns.u.friction.frequency=0.2 Hz"])
    with pytest.raises(ModelError, match=r"friction.frequency: .*'3 kg' is not a frequency"):
        load_model(CASE, ["columns.u.friction.frequency=3 kg"])
    cfg = load_model(CASE, ["columns.u.friction.frequency=1.5 Hz"])
    assert cfg.columns[0].friction.frequency == pytest.approx(1.5)
