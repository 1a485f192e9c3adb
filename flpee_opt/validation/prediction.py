"""The model's prediction of a record's channels: its periodic cycle (tiled at the record's sample instants)
or the transient simulated from the record's initial conditions, passed through the sensor model.

Sensor model (as in calibration, :mod:`flpee_opt.calibration.measurement`): a channel reads the model
output ``h(x, u, p)`` it measures (minus the ambient pressure for a gauge pressure) minus the float
artefact ``k_f max(0, a)`` of a lidar on a float (``a`` the acceleration of the measured level, the second
Lie derivative of ``h`` along the Engine's right-hand side).  A known constant sensor offset is removed
from the measurement instead (the same thing for every indicator but the values are then physical).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..calibration.measurement import output_and_acceleration
from ..calibration.records import ResolvedChannel
from ..periodic.pss import PSSOptions, PSSResult, periodic_steady_state
from ..simulate import SimulationResult, Simulator

DENSE_STEP = 2e-4  # s: output step of the time-stepped period that densifies the collocation cycle


@dataclass
class SensorChannel:
    """A compared channel: the model output it reads and its sensor model."""

    name: str
    resolved: ResolvedChannel
    quantity: str
    offset: float = 0.0  # SI, removed from the measurement
    float_sink: float = 0.0  # s^2, applied to the model


@dataclass
class Prediction:
    """Model readings at the record's instants (``readings``), the same without the float artefact
    (``physical``), and what produced them."""

    kind: str  # 'periodic' or 'transient'
    t: np.ndarray
    readings: dict[str, np.ndarray]
    physical: dict[str, np.ndarray]
    message: str
    run: SimulationResult | None = None  # the dense cycle (periodic) or the transient simulation
    period: float | None = None


def channel_function(engine, channels: list[SensorChannel]) -> ca.Function:
    """CasADi function (x, u, p) -> [h_1, a_1, h_2, a_2, ...] of the channels' outputs and accelerations."""
    x = ca.SX.sym("x", engine.x.numel())
    u = ca.SX.sym("u", len(engine.modes))
    outs = []
    for ch in channels:
        h, a = output_and_acceleration(engine, ch.resolved.index, x, u, engine.p)
        outs += [h, a]
    return ca.Function("channels", [x, u, engine.p], outs)


def readings_from_states(engine, p: np.ndarray, channels: list[SensorChannel], X: np.ndarray, U: np.ndarray
                         ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Channel readings (sensor model applied) and physical values at states ``X`` (n x nx, scaled) with
    modes ``U`` (n x nu)."""
    n = X.shape[0]
    fn = channel_function(engine, channels).map(n)
    values = fn(X.T, U.T, p)
    p_amb = engine.param_value("ambient.pressure", p)
    readings, physical = {}, {}
    for k, ch in enumerate(channels):
        h = np.asarray(values[2 * k]).ravel()
        a = np.asarray(values[2 * k + 1]).ravel()
        if ch.resolved.gauge:
            h = h - p_amb
        physical[ch.name] = h
        readings[ch.name] = h - ch.float_sink * np.maximum(a, 0.0) if ch.float_sink else h.copy()
    return readings, physical


def states_at(run: SimulationResult, t_query: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States (linear interpolation) and modes (of the sample on the left) of ``run`` at ``t_query``."""
    ts = run.t
    order = np.argsort(ts, kind="stable")
    ts, xs, us = ts[order], run.x[order], run.u[order]
    X = np.column_stack([np.interp(t_query, ts, xs[:, j]) for j in range(xs.shape[1])])
    left = np.clip(np.searchsorted(ts, t_query, side="right") - 1, 0, len(ts) - 1)
    return X, us[left]


def periodic_cycle(engine, p: np.ndarray, options: PSSOptions | None = None, x_start: np.ndarray | None = None,
                   u_start: np.ndarray | None = None) -> tuple[PSSResult, SimulationResult | None]:
    """The periodic cycle (``periodic_steady_state``, from ``x_start``/``u_start`` if given, e.g. the end of a
    transient) and one period time-stepped from its section state on a ``DENSE_STEP`` grid (the collocation
    points are too sparse to resample a 500 Hz record)."""
    result = periodic_steady_state(engine, p, options, x_start=x_start, u_start=u_start)
    if not result.converged or result.cycle is None:
        return result, None
    cycle = result.cycle
    period = float(cycle.t[-1] - cycle.t[0])
    sim = Simulator(engine, p)
    dense = sim.run(t_end=period, x0=cycle.x[0], u0=cycle.u[0], start_on_section=True, output_step=DENSE_STEP)
    return result, dense


def tile_cycle(engine, p: np.ndarray, channels: list[SensorChannel], dense: SimulationResult, period: float,
               t_query: np.ndarray, t_align: float | None = None, align_channel: str | None = None,
               hysteresis: float = 0.0) -> Prediction:
    """The periodic cycle repeated at the instants ``t_query``; with ``t_align`` the phase is chosen so that the
    rising mid-level crossing of ``align_channel`` falls at ``t_align`` (a measured crossing)."""
    from .indicators import rising_crossings

    shift = 0.0
    if t_align is not None and align_channel is not None:
        grid = np.linspace(0.0, 2 * period, 2001)
        Xg, Ug = states_at(dense, np.mod(grid, period))
        rg, _ = readings_from_states(engine, p, channels, Xg, Ug)
        c = rising_crossings(grid, rg[align_channel], hysteresis)
        if len(c):
            shift = float(c[0]) - t_align
    tau = np.mod(np.asarray(t_query) + shift, period)
    X, U = states_at(dense, tau)
    readings, physical = readings_from_states(engine, p, channels, X, U)
    return Prediction("periodic", np.asarray(t_query), readings, physical, "periodic cycle", dense, period)


def transient(engine, p: np.ndarray, channels: list[SensorChannel], t_query: np.ndarray) -> Prediction:
    """The model simulated from its initial state (the record's ``set:`` describes the run) at ``t_query``."""
    sim = Simulator(engine, p)
    dt = float(np.median(np.diff(t_query))) if len(t_query) > 1 else 1e-3
    run = sim.run(t_end=float(t_query[-1]) + 2 * dt, output_step=min(5e-4, dt / 2))
    if run.status == "stopped":
        return Prediction("transient", np.asarray(t_query), {}, {}, f"simulation stopped: {run.message}", run)
    X, U = states_at(run, np.asarray(t_query))
    readings, physical = readings_from_states(engine, p, channels, X, U)
    return Prediction("transient", np.asarray(t_query), readings, physical, run.message, run)
