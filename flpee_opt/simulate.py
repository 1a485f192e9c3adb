"""Time-stepping simulator with events: the public names of :mod:`flpee_opt.simulation`.

``Simulator(engine, p).run(...)`` (or ``simulate(engine, ...)``) integrates the engine with CVODES
between events, locates every event on exact integrations, applies the valves' delayed actions, and with
``until_periodic`` stops at the periodic steady state tested at the Poincare section.  The parts live in
:mod:`flpee_opt.simulation` (stepping, crossing location, timed actions, periodicity monitor; that
package's docstring lists them).
"""

from .simulation import Boundary, Event, Observation, Observer, SimulationError, SimulationResult, Simulator, simulate

__all__ = ["Boundary", "Event", "Observation", "Observer", "SimulationError", "SimulationResult", "Simulator",
           "simulate"]
