"""Time-stepping simulator: stiff integration of the engine model with event handling.

The continuous dynamics come from :class:`~flpee_opt.model.Engine` (CasADi-compiled right-hand side
and Jacobian); between events the discrete modes (controlled valves, direction of dry friction, stuck
columns) are constant, so the integrator only ever sees a smooth system.  Events are zero crossings of
``Engine.roots``:

* column velocity = 0: top/bottom of its branches (valve triggers, Poincare section), and a new
  direction of dry friction, or sticking when the driving force is within the dry friction;
* driving force = dry friction of a stuck column: the column breaks loose;
* branch level = trigger level: level-crossing valve triggers;
* check-valve lift at its thresholds: the valve's flow regime;
* physical limits (liquid at a cylinder head, a branch emptied, gas exhausted): the run stops with a
  message and the time, and the output holds only valid states.

Bookkeeping integrals (mass and enthalpy exchanged with the ambient, heat, generator and friction
work, indicated work of every cylinder chamber) are integrated as extra states with the same
integrator, so that cycle integrals and balance residuals are exact to the integration tolerance.

The parts, one job each:

* :mod:`.stepping` (``Stepper``): CVODES between events, in chunks of output steps;
* :mod:`.crossing` (``CrossingLocator``, ``RootSigns``): which root crossed in a chunk, located on
  exact integrations (how: that module's docstring);
* :mod:`.actions` (``TimedActions``): valve openings and closings a constant delay after their trigger;
* :mod:`.periodicity` (``PeriodicityMonitor``): the Poincare sections, the cycle count, the
  periodicity test of ``until_periodic`` and the detection of an engine that has stopped;
* :mod:`.simulator` (``Simulator``): the run loop over these, and what each crossing does to the modes;
* :mod:`.results`: ``Event``, ``Boundary``, ``SimulationResult``, ``SimulationError``, and the
  ``Observation`` records that ``Simulator.run(..., observer=...)`` reports at every event and section.

``flpee_opt.simulate`` re-exports the public names.
"""

from .results import Boundary, Event, Observation, Observer, SimulationError, SimulationResult
from .simulator import Simulator, simulate

__all__ = ["Boundary", "Event", "Observation", "Observer", "SimulationError", "SimulationResult", "Simulator",
           "simulate"]
