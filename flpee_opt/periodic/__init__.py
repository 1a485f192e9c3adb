"""Periodic steady state: schedule of the cycle, collocation, shooting, stability, continuation."""

from .collocation import CollocationProblem, CollocationSolution
from .pss import PeriodicSolveError, PSSOptions, PSSResult, periodic_steady_state
from .schedule import CycleSchedule, ScheduleError, schedule_from_simulation
from .shooting import CycleShooting, ShootingSolution

__all__ = ["CollocationProblem", "CollocationSolution", "CycleSchedule", "CycleShooting", "PSSOptions", "PSSResult",
           "PeriodicSolveError", "ScheduleError", "ShootingSolution", "periodic_steady_state", "schedule_from_simulation"]
