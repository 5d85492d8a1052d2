"""The real-time stepper against the scipy references when the coil idles first: pulses that
start late after an idle lead-in, trains, and re-openings before the plunger is seated, for the
extended preset (analysis/extended_reference.py) and the paper's (analysis/reference.py), over
every driver. Events within 1 us, lift within 0.5 % of the stroke, the coil at rest before the
first pulse. Only the stepper's public API is used (commands, samples, transitions, reports)."""

import math

import numpy as np
import pytest

from injector_sim.analysis.extended_reference import SEAT, STOP, solve_extended
from injector_sim.analysis.reference import solve_reference
from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.params import DRIVER_KINDS, InjectorParams

EVENT_TOLERANCE_S = 1e-6
LIFT_TOLERANCE = 0.005  # of the stroke
SAMPLE_PERIOD_S = 5e-5
EXTENDED = InjectorParams(model='extended')
PAPER = InjectorParams()

SCENARIOS = {
    'late_pulse': [(3.7e-3, 5e-3)],
    'reopen_while_closing': [(1.3e-3, 5e-3), (7.3e-3, 5e-3)],
    'reopen_while_bouncing': [(0.9e-3, 5e-3), (8.7e-3, 3e-3)],
    'train_seating_between': [(2.1e-3, 2.5e-3), (14.6e-3, 4e-3), (27.9e-3, 1.2e-3)],
}
"""Pulse lists ``(start_s, width_s)``: each first pulse starts after an idle lead-in. The second
pulse of ``reopen_while_closing`` starts 1 ms after the first ends, while the plunger falls
(it seats 2-2.5 ms after the end); that of ``reopen_while_bouncing`` 2.8 ms after, after the
extended preset's first seat contact and before its last bounce; ``train_seating_between``
seats between its pulses."""


def _name(mode) -> str:
    return getattr(mode, 'name', mode)


def _stepper(params, pulses, times):
    stepper = stepper_for(params, record_transitions=True)
    for start_s, width_s in pulses:
        stepper.command_pulse(start_s, width_s)
    samples = stepper.sample(times)
    return stepper, samples, stepper.finish()


def _assert_transitions_agree(ours, theirs):
    """Same (from, to, reason) sequence, each instant within the event tolerance."""
    assert [(_name(a), _name(b), r) for _, a, b, r in ours] == \
        [(_name(a), _name(b), r) for _, a, b, r in theirs]
    for mine, reference in zip(ours, theirs, strict=True):
        assert abs(mine[0] - reference[0]) < EVENT_TOLERANCE_S, (mine, reference)


def _windows(pulses):
    """Each pulse with the start of the next (the window its events belong to)."""
    starts = [start for start, _ in pulses[1:]] + [math.inf]
    return [(start, start + width, following) for (start, width), following
            in zip(pulses, starts, strict=True)]


def _extended_pulse_events(solution, pulses):
    """Opening delay, first stop contact (from the start) and first seat contact (from the
    end) of each pulse, from the extended reference's transitions and impacts. A pulse whose
    plunger is still bouncing on the seat when the next one starts has no full close (the
    reports' rule: it did not seat)."""
    events = []
    for start, end, following in _windows(pulses):
        delay = next((t - start for t, _, _, reason in solution.transitions
                      if reason == 'breakaway' and start <= t < end), None)
        full_open = next((t - start for t, where, *_ in solution.impacts
                          if where == STOP and start <= t <= end), None)
        seat_impacts = [(t, captured) for t, where, _, captured in solution.impacts
                        if where == SEAT and end <= t < following]
        full_close = seat_impacts[0][0] - end if any(c for _, c in seat_impacts) else None
        events.append((delay, full_open, full_close))
    return events


def _assert_reports_agree(reports, expected):
    assert len(reports) == len(expected)
    for report, times in zip(reports, expected, strict=True):
        for ours, theirs in zip((report.opening_delay_s, report.full_open_s,
                                 report.full_close_s), times, strict=True):
            assert (ours is None) == (theirs is None), (report, times)
            if theirs is not None:
                assert abs(ours - theirs) < EVENT_TOLERANCE_S, (report, times)


def _assert_at_rest_before(samples, first_start_s):
    idle = [s for s in samples if s.t_s < first_start_s]
    assert idle, 'no sample in the lead-in'
    for s in idle:
        assert s.current_a == 0.0 and s.lift_m == 0.0 and s.velocity_m_per_s == 0.0, s


@pytest.mark.parametrize('driver', DRIVER_KINDS)
@pytest.mark.parametrize('scenario', sorted(SCENARIOS))
def test_extended_preset_agrees_with_its_reference_after_an_idle_lead_in(driver, scenario):
    params = EXTENDED.replace(driver=driver)
    pulses = SCENARIOS[scenario]
    t_end_s = pulses[-1][0] + pulses[-1][1] + 12e-3
    reference = solve_extended(params, pulses, t_end_s, sample_period_s=SAMPLE_PERIOD_S)
    stepper, samples, reports = _stepper(params, pulses, reference.times)
    _assert_transitions_agree([(t.t_s, t.from_mode, t.to_mode, t.reason)
                               for t in stepper.transitions], reference.transitions)
    _assert_reports_agree(reports, _extended_pulse_events(reference, pulses))
    _assert_at_rest_before(samples, pulses[0][0])
    lift = np.array([s.lift_m for s in samples])
    reference_lift = np.clip([state[-2] for state in reference.states], 0.0, params.stroke_m)
    assert np.max(np.abs(lift - reference_lift)) < LIFT_TOLERANCE * params.stroke_m
    assert sum(r.injected_mass_kg for r in reports) == pytest.approx(reference.mass_kg,
                                                                      rel=1e-4)
    if scenario == 'reopen_while_closing':
        second_start = pulses[1][0]
        assert any(t.reason == 'breakaway' for t in stepper.transitions) and not any(
            _name(t.to_mode) == 'SEATED' and pulses[0][0] + pulses[0][1] <= t.t_s < second_start
            for t in stepper.transitions), 'the second pulse must start before the seat'


@pytest.mark.parametrize('driver', DRIVER_KINDS)
@pytest.mark.parametrize('scenario', sorted(SCENARIOS))
def test_paper_preset_agrees_with_its_reference_after_an_idle_lead_in(driver, scenario):
    params = PAPER.replace(driver=driver)
    pulses = SCENARIOS[scenario]
    t_end_s = pulses[-1][0] + pulses[-1][1] + 12e-3
    times = np.arange(0.0, t_end_s, SAMPLE_PERIOD_S)
    reference = solve_reference(params, pulses, t_end_s, method='LSODA')
    stepper, samples, reports = _stepper(params, pulses, times)
    _assert_transitions_agree(
        [(t.t_s, t.from_mode, t.to_mode, t.reason) for t in stepper.transitions],
        [(t.t_s, t.from_mode, t.to_mode, t.reason) for t in reference.transitions])
    _assert_at_rest_before(samples, pulses[0][0])
    lift = np.array([s.lift_m for s in samples])
    assert np.max(np.abs(lift - reference.state_at(times)[:, 1])) < \
        LIFT_TOLERANCE * params.stroke_m
    assert len(reports) == len(pulses)


@pytest.mark.parametrize('driver', DRIVER_KINDS)
def test_extended_reference_keeps_the_coil_at_rest_before_a_late_first_pulse(driver):
    """Regression: the extended reference applied supply minus clamp voltage (-33 V with the
    drain clamp) to the resting coil before the first pulse, so with a pulse at 1 ms the
    current reached -2.5 A at 0.9 ms and the plunger broke away before the pulse."""
    params = EXTENDED.replace(driver=driver)
    solution = solve_extended(params, [(1e-3, 5e-3)], 1e-3, sample_period_s=1e-4)
    assert len(solution.times) >= 10
    for state in solution.states:
        assert state[0] == 0.0 and state[-2] == 0.0 and state[-1] == 0.0, state
    assert solution.transitions == []
    assert solution.energy['supply'] == 0.0
