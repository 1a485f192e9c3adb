"""Builder of the wall heat exchange of a chamber (none without a ``wall`` section)."""

from __future__ import annotations

import casadi as ca

from ..config import Chamber
from ..physics.heat import wall_heat_flow
from .accumulator import Assembly, Signal


def add_wall(asm: Assembly, chamber: Chamber) -> ca.SX:
    """The heat flow into the chamber's gas (W), added to the heat input; the indicated heat (J)."""
    if chamber.wall is None:
        q_dot = ca.SX(0.0)
    else:
        prefix = f"chambers.{chamber.name}.wall"
        q_dot = wall_heat_flow(asm.P[f"{prefix}.conductance"], asm.P[f"{prefix}.temperature"],
                               asm.temperature[chamber.name])
        asm.indicated.append((Signal(f"{chamber.name}.heat", "J"), q_dot))
        asm.heat_flows.append(q_dot)
    asm.add("heat", q_dot)
    return q_dot
