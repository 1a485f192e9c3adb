"""The per-component builders of :func:`flpee_opt.model.build_engine`.

Each builder adds the states' rates, the outputs, the bookkeeping rates, the event functions (roots), the
energy and the initial state of one component to one :class:`~.accumulator.Assembly`, which finally builds
the CasADi Functions of the :class:`~flpee_opt.model.Engine`.  Builders only connect: every law they apply
is one function of :mod:`flpee_opt.physics`.

* :mod:`.accumulator` - :class:`Assembly`: parameters, states, modes, the quantities shared between
  components (levels, areas, pressures, flows), what is collected, the Functions; :class:`Signal`,
  :class:`RootInfo`
* :mod:`.column`      - a U column: branch geometry (levels, areas), loss laws, momentum balance, generator
* :mod:`.gas_space`   - a chamber: volume, pressure, mass and energy balance, initial state
* :mod:`.wall`        - wall heat exchange of a chamber
* :mod:`.valve`       - a valve (check, controlled, orifice): its flow between two spaces, check-valve events,
  level triggers of controlled valves, the pneumatic power of an output valve

The order of the calls (``build_engine``) is the order of the outputs, rates and roots of the Engine.
"""

from .accumulator import Assembly, RootInfo, Signal

__all__ = ["Assembly", "RootInfo", "Signal"]
