"""Scheduled injections (``~/schedule``): exact starts, lateness, the horizon and the bound."""

from __future__ import annotations

import math

import pytest

from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.serving import InputStatus

MS = 1_000_000
T0_NS = 1_000_000_000


def schedule(f, reference_ns, points, joints=('',)):
    outcome = f.server.schedule(reference_ns, list(joints), points)
    f.take(outcome.batches)
    return outcome


def test_an_in_time_injection_starts_exactly_at_its_instant_between_grid_instants(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 2 * MS)
    start_ns = T0_NS + 7 * MS + 333_333
    outcome = schedule(f, T0_NS + 2 * MS, [(start_ns - T0_NS - 2 * MS, [0.002])])
    assert (outcome.accepted, outcome.late, outcome.rejected) == (1, 0, 0)
    assert f.injector().counters['scheduled_commands'] == 1
    assert len(f.injector().scheduled) == 1
    f.run_to(T0_NS + 40 * MS)
    (served,) = f.reports['']
    assert served.start_ns == start_ns
    assert served.lateness_s == 0.0
    assert served.report.width_s == pytest.approx(0.002, abs=1e-12)
    # the same as a stepper given the pulse at that model time: bit for bit on the grid
    reference = InjectorStepper(f.server.params, t0_s=0.0)
    reference.command_pulse((start_ns - T0_NS) / 1e9, 0.002)
    stamps = f.stamps()
    expected = reference.sample([(t - T0_NS) / 1e9 for t in stamps])
    assert f.values('lift_m') == [s.lift_m for s in expected]
    assert f.values('current_a') == [s.current_a for s in expected]
    assert f.injector().counters['late_commands'] == 0


def test_injections_all_ahead_take_no_sampling_at_receipt_and_start_exactly(feed):
    """A schedule whose injections all start later changes nothing at its receipt: no grid
    sample is taken there (the sampler's next batch takes them all, in order), and each
    starts exactly at its instant; one already due is sampled at receipt as before."""
    f = feed()
    f.at(T0_NS)
    f.clock.t_ns = T0_NS + 6 * MS  # grid instants due, the sampler not yet run
    outcome = schedule(f, T0_NS + 6 * MS, [(3 * MS, [0.002]), (30 * MS, [0.002])])
    assert outcome.accepted == 2 and outcome.late == 0
    assert all(not b.samples for b in outcome.batches)
    f.run_to(T0_NS + 80 * MS)
    assert [s.start_ns for s in f.reports['']] == [T0_NS + 9 * MS, T0_NS + 36 * MS]
    assert f.stamps() == [T0_NS + k * MS for k in range(81)]  # every grid instant once
    f.clock.t_ns += 5 * MS
    late = schedule(f, T0_NS + 82 * MS, [(0, [0.002])])
    assert late.late == 1 and sum(len(b.samples) for b in late.batches) >= 5


def test_a_late_injection_starts_at_once_and_is_counted_with_its_lateness(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    outcome = schedule(f, T0_NS, [(MS, [0.002])])
    assert outcome.late == 1 and outcome.lateness_s == [pytest.approx(0.004, abs=1e-12)]
    injector = f.injector()
    assert injector.counters['late_commands'] == 1
    assert injector.last_lateness_s == pytest.approx(0.004, abs=1e-12)
    f.run_to(T0_NS + 40 * MS)
    (served,) = f.reports['']
    assert served.start_ns == T0_NS + 5 * MS
    assert served.lateness_s == pytest.approx(0.004, abs=1e-12)
    values = f.server.summary()[0]
    assert values.values['max_lateness_s'] == pytest.approx(0.004, abs=1e-12)
    assert values.rises.get('late_commands') == 1


def test_the_status_says_how_much_of_the_lead_was_left(feed):
    """``min_schedule_margin_s``: since the previous status, the least time a new injection
    arrived before its start (copies are not new), negative for a late one."""
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    (first,) = f.server.summary()
    assert first.values['min_schedule_margin_s'] is None
    schedule(f, T0_NS + 5 * MS, [(30 * MS, [0.002]), (10 * MS, [0.002])])
    schedule(f, T0_NS, [(15 * MS, [0.002])])  # a copy of the one 10 ms ahead
    (ahead,) = f.server.summary()
    assert ahead.values['min_schedule_margin_s'] == pytest.approx(0.010, abs=1e-12)
    f.run_to(T0_NS + 60 * MS)
    schedule(f, T0_NS + 56 * MS, [(0, [0.002])])
    (late,) = f.server.summary()
    assert late.values['min_schedule_margin_s'] == pytest.approx(-0.004, abs=1e-12)
    assert f.server.summary()[0].values['min_schedule_margin_s'] is None


def test_beyond_the_horizon_is_rejected_and_counted(feed):
    f = feed(max_schedule_horizon_s=0.5)
    f.at(T0_NS)
    outcome = schedule(f, T0_NS, [(600 * MS, [0.002]), (400 * MS, [0.002])])
    assert (outcome.accepted, outcome.beyond_horizon) == (1, 1)
    counters = f.injector().counters
    assert counters['beyond_horizon_commands'] == 1 and counters['scheduled_commands'] == 1
    assert len(f.injector().scheduled) == 1


def test_a_flood_is_bounded(feed):
    f = feed(max_scheduled=10)
    f.at(T0_NS)
    for k in range(50):
        schedule(f, T0_NS, [((100 + 10 * k) * MS, [0.001]), ((104 + 10 * k) * MS, [0.001])])
    injector = f.injector()
    assert len(injector.scheduled) == 10
    assert injector.counters['schedule_overflows'] == 90
    assert injector.counters['scheduled_commands'] == 10
    f.run_to(T0_NS + 300 * MS, step_ns=5 * MS)
    assert len(injector.scheduled) == 0
    assert len(f.reports['']) == 10
    starts = sorted(r.start_ns for r in f.reports[''])
    assert starts == sorted(T0_NS + t * MS for t in (100, 104, 110, 114, 120, 124, 130, 134,
                                                    140, 144))
    assert schedule(f, 0, [(10 * MS, [0.001])]).accepted == 1, 'room again'


def test_widths_zero_nan_are_none_bad_ones_are_rejected(feed):
    f = feed()
    f.at(T0_NS)
    outcome = schedule(f, T0_NS, [(MS, [0.0]), (2 * MS, [math.nan]), (3 * MS, [-1.0]),
                                  (4 * MS, [1.0]), (5 * MS, [math.inf])])
    assert (outcome.accepted, outcome.rejected) == (0, 3)
    assert f.injector().counters['rejected_commands'] == 3
    assert f.injector().counters['commands'] == 0


def test_joint_names_single_and_named(feed):
    f = feed()
    f.at(T0_NS)
    assert schedule(f, T0_NS, [(MS, [0.001])], joints=['plunger']).accepted == 1
    assert schedule(f, T0_NS, [(2 * MS, [0.001])], joints=['inj9']).rejected == 1
    g = feed(injector_names=['inj1', 'inj2'])
    g.at(T0_NS)
    outcome = schedule(g, T0_NS, [(MS, [0.001, 0.0]), (3 * MS, [math.nan, 0.002])],
                       joints=['inj1', 'inj2'])
    assert outcome.accepted == 2
    assert len(g.injector('inj1').scheduled) == 1 and len(g.injector('inj2').scheduled) == 1
    assert schedule(g, T0_NS, [(MS, [0.001])], joints=['plunger']).rejected == 1
    g.run_to(T0_NS + 30 * MS)
    assert [r.start_ns for r in g.reports['inj1']] == [T0_NS + MS]
    assert [r.start_ns for r in g.reports['inj2']] == [T0_NS + 3 * MS]


def test_reference_zero_is_the_receipt_instant(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 3 * MS)
    schedule(f, 0, [(2 * MS + 500, [0.001])])
    f.run_to(T0_NS + 30 * MS)
    assert [r.start_ns for r in f.reports['']] == [T0_NS + 5 * MS + 500]


def test_before_the_clock_started_nothing_is_scheduled(feed):
    f = feed()
    assert schedule(f, T0_NS, [(MS, [0.001])]).status == InputStatus.NO_CLOCK


def test_a_clock_jump_back_drops_the_schedule_counted(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 10 * MS)
    schedule(f, T0_NS, [(100 * MS, [0.001]), (200 * MS, [0.001])])
    f.at(T0_NS + 5 * MS)
    assert f.injector().scheduled == [] and f.injector().counters['dropped_scheduled'] == 2


def test_scheduled_injections_survive_a_fault_change(feed):
    f = feed()
    f.at(T0_NS)
    schedule(f, T0_NS, [(20 * MS, [0.002])])
    f.run_to(T0_NS + 5 * MS)
    f.reconfigure(faults=['reduced_stroke'])
    f.reconfigure(faults=[''])
    f.run_to(T0_NS + 60 * MS)
    assert [r.start_ns for r in f.reports['']] == [T0_NS + 20 * MS]


def test_a_rolling_horizon_injects_each_injection_once_whenever_its_copies_arrive(feed):
    """Every message repeats the upcoming injections (an ECU's rolling horizon): copies before
    the start, and after it (a delayed message), are duplicates; each injection starts once,
    exactly at its instant."""
    f = feed(max_scheduled=2)
    f.at(T0_NS)
    starts_ns = [T0_NS + 20 * MS, T0_NS + 35 * MS]
    copies = 0
    while f.clock.t_ns < T0_NS + 60 * MS:
        points = [(s - T0_NS, [0.002]) for s in starts_ns if s > f.clock.t_ns - 10 * MS]
        outcome = schedule(f, T0_NS, points)
        copies += len(points)
        assert outcome.overflowed == 0 and outcome.late == 0, 'a copy is not a new injection'
        f.run_to(f.clock.t_ns + 3 * MS)
    f.run_to(T0_NS + 100 * MS)
    assert [r.start_ns for r in f.reports['']] == starts_ns
    assert all(r.lateness_s == 0.0 for r in f.reports[''])
    c = f.injector().counters
    assert (c['commands'], c['scheduled_commands'], c['pulses']) == (2, 2, 2)
    assert c['duplicate_scheduled'] == copies - 2 and c['merged_commands'] == 0


def test_a_changed_width_replaces_a_waiting_injection_and_is_ignored_once_started(feed):
    f = feed()
    f.at(T0_NS)
    assert schedule(f, T0_NS, [(20 * MS, [0.002])]).accepted == 1
    outcome = schedule(f, T0_NS, [(20 * MS, [0.003])])
    assert (outcome.accepted, outcome.revised) == (0, 1)
    f.run_to(T0_NS + 25 * MS)
    outcome = schedule(f, T0_NS, [(20 * MS, [0.004])])
    assert (outcome.accepted, outcome.late, outcome.revised_too_late) == (0, 0, 1)
    f.run_to(T0_NS + 60 * MS)
    (served,) = f.reports['']
    assert served.start_ns == T0_NS + 20 * MS
    assert served.report.width_s == pytest.approx(0.003, abs=1e-12)
    c = f.injector().counters
    assert (c['commands'], c['revised_scheduled'], c['late_revisions']) == (1, 1, 1)
    assert f.server.summary()[0].rises.get('late_revisions') == 1
    assert any('after it had started: ignored' in text for _, text in f.logs)


def test_a_late_injection_is_remembered_by_its_intended_start(feed):
    f = feed()
    f.at(T0_NS)
    f.run_to(T0_NS + 5 * MS)
    assert schedule(f, T0_NS, [(MS, [0.002])]).late == 1
    f.run_to(T0_NS + 7 * MS)
    assert schedule(f, T0_NS, [(MS, [0.002])]).duplicates == 1, 'its copy, later still'
    f.run_to(T0_NS + 40 * MS)
    assert len(f.reports['']) == 1 and f.injector().counters['late_commands'] == 1


def test_the_memory_of_started_injections_is_bounded_and_a_clock_jump_back_clears_it(feed):
    from injector_sim.serving.injector import STARTED_MEMORY

    f = feed()
    f.at(T0_NS)
    injector = f.injector()
    for k in range(STARTED_MEMORY + 10):
        injector.start_scheduled(T0_NS + k, T0_NS + k, 1e-6)
    assert len(injector.started_widths) == STARTED_MEMORY
    assert T0_NS not in injector.started_widths and T0_NS + 10 in injector.started_widths
    f.run_to(T0_NS + 10 * MS)
    f.at(T0_NS + 5 * MS)
    assert injector.started_widths == {} and injector.scheduled_widths == {}
