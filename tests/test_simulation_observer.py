"""The observer of ``Simulator.run``: one record per event and per Poincare section, as they happen, that
agree with the run's result.

References: the run's own ``SimulationResult`` (events, sections, convergence, cycles) and its
``progress`` callback; a run without an observer gives the same result, bit for bit.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from flpee_opt.config import load_model
from flpee_opt.model import build_engine
from flpee_opt.simulate import Observation, SimulationResult, Simulator

MODELS = Path(__file__).resolve().parents[1] / "models"


@pytest.fixture(scope="module")
def u_engine():
    return build_engine(load_model(MODELS / "u_engine.yaml"))


def observed_run(sim: Simulator, **options) -> tuple[SimulationResult, list[Observation], list[tuple]]:
    records: list[Observation] = []
    progress: list[tuple] = []
    result = sim.run(observer=records.append, progress=lambda n, t, e: progress.append((n, t, e)), **options)
    return result, records, progress


def check_against_result(result: SimulationResult, records: list[Observation]) -> None:
    events = [r for r in records if r.kind == "event"]
    sections = [r for r in records if r.kind == "section"]
    assert {r.kind for r in records} <= {"event", "section"}
    # every event, in order, the very objects of the result
    assert len(events) == len(result.events) > 0
    for rec, ev in zip(events, result.events):
        assert rec.event is ev
        assert rec.time == ev.time
    # every section, with its state, integrals and the monitor's estimate
    assert len(sections) == len(result.sections)
    for k, (rec, (t, x, q)) in enumerate(zip(sections, result.sections)):
        assert abs(rec.time - t) <= 1e-12
        assert rec.cycles == k
        np.testing.assert_array_equal(rec.x, x)
        np.testing.assert_array_equal(rec.q, q)
    assert sections[-1].cycles == result.cycles
    assert max(r.cycles for r in records) == result.cycles
    # the records come in time order, and the cycle count never goes down
    assert all(b.time >= a.time for a, b in itertools.pairwise(records))
    assert all(b.cycles >= a.cycles for a, b in itertools.pairwise(records))


def test_observer_agrees_with_result_until_periodic(u_engine):
    sim = Simulator(u_engine)
    result, records, progress = observed_run(sim, until_periodic=True, max_cycles=8, keep_cycles=2)
    assert result.status == "not_converged" and result.cycles == 8
    check_against_result(result, records)
    sections = [r for r in records if r.kind == "section"]
    # each section is a top of the Poincare branch, reported right after that event
    branch = u_engine.config.poincare_branch
    kind = u_engine.config.simulation.poincare.event
    for rec in sections:
        at = [e.event for e in records if e.kind == "event" and e.time == rec.time]
        assert any(ev.kind == kind and ev.label == branch for ev in at)
        assert records.index(rec) > max(records.index(e) for e in records if e.kind == "event" and e.time == rec.time)
    # the section values are those of the periodicity monitor: successive differences and the estimate
    assert math.isnan(sections[0].difference) and math.isnan(sections[0].estimate)
    for k in range(1, len(sections)):
        d = float(np.max(np.abs(result.sections[k][1] - result.sections[k - 1][1])))
        assert sections[k].difference == d
        assert sections[k].estimate == result.convergence[k - 1]
    assert all(math.isinf(s.estimate) for s in sections[1:3])  # fewer than three differences
    # the progress callback sees the same sections
    assert [(s.cycles, s.time) for s in sections] == [(n, t) for n, t, _ in progress]
    np.testing.assert_array_equal([s.estimate for s in sections], [e for _, _, e in progress])


def test_observer_changes_nothing(u_engine):
    sim = Simulator(u_engine)
    plain = sim.run(t_end=0.3)
    observed, records, _ = observed_run(sim, t_end=0.3)
    check_against_result(observed, records)
    assert observed.status == plain.status == "finished"
    np.testing.assert_array_equal(observed.t, plain.t)
    np.testing.assert_array_equal(observed.x, plain.x)
    np.testing.assert_array_equal(observed.q, plain.q)
    assert [(e.time, e.kind, e.label) for e in observed.events] == [(e.time, e.kind, e.label) for e in plain.events]
    assert [s[0] for s in observed.sections] == [s[0] for s in plain.sections]


def test_observer_on_section_start_and_delayed_valves():
    # delayed valve actions: their events happen at due times, not at root crossings
    engine = build_engine(load_model(MODELS / "u_engine.yaml", {"valves.admission.open.delay": "1.5 ms",
                                                                "valves.exhaust.open.delay": "0.7 ms"}))
    sim = Simulator(engine)
    first = sim.run(until_periodic=True, max_cycles=4, min_cycles=4)
    result, records, progress = observed_run(sim, until_periodic=True, x0=first.sections[-1][1], u0=first.u_final,
                                             start_on_section=True, max_cycles=3, min_cycles=3)
    check_against_result(result, records)
    assert result.cycles == 3
    # t = 0 is a section of the run (no progress call for it: it was not crossed)
    assert records[0].kind == "section" and records[0].time == 0.0 and records[0].cycles == 0
    assert len(progress) == len(result.sections) - 1
    delayed = [b.time for b in result.boundaries if b.timed]
    assert delayed
    valve_times = {r.time for r in records if r.kind == "event" and r.event.kind.startswith("valve_")}
    assert set(delayed) <= valve_times


def test_observer_sees_stick_and_a_dying_engine():
    engine = build_engine(load_model(MODELS / "u_engine.yaml", {"columns.main.friction.dry_force": "40 N"}))
    result, records, _ = observed_run(Simulator(engine), until_periodic=True)
    assert result.status == "no_cycle"
    check_against_result(result, records)
    kinds = [r.event.kind for r in records if r.kind == "event"]
    assert "stick" in kinds and "unstick" in kinds


def test_observer_exception_stops_the_run(u_engine):
    seen: list[Observation] = []

    def observer(record):
        seen.append(record)
        if record.kind == "section" and record.cycles == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Simulator(u_engine).run(until_periodic=True, observer=observer)
    sections = [r for r in seen if r.kind == "section"]
    assert [s.cycles for s in sections] == [0, 1, 2]
    assert sections[-1].time > sections[-2].time > sections[-3].time > 0.0
