"""ReportTracker on its own: the events of a pulse in, one PulseReport out."""

import pytest

from injector_sim.model.automaton.reports import PulseReport, ReportTracker


def test_a_full_pulse_gives_its_timings_peaks_and_mass():
    tracker = ReportTracker()
    tracker.start(1.0, 0.5, lifted=False)
    tracker.track(2.0, 0.0)
    tracker.lifted_off(1.25)
    tracker.track(3.0, 1e-4)
    tracker.reached_stop(1.75)
    tracker.track(2.5, 4e-4)
    tracker.end(5.0, 2.0, seated=False)
    assert tracker.pop_completed() == []
    tracker.track(0.0, 3e-4)
    tracker.lifted_off(5.5)  # no seat left after the pulse: nothing changes
    tracker.seated(7.0, 2.5)
    [report] = tracker.pop_completed()
    assert report == PulseReport(start_s=1.0, width_s=4.0, opening_delay_s=0.25,
                                 opening_time_s=0.5, full_open_s=0.75, full_close_s=2.0,
                                 max_lift_m=4e-4, peak_current_a=3.0, injected_mass_kg=2.0)
    assert tracker.report is None
    assert tracker.pop_completed() == []


def test_events_without_an_open_report_change_nothing():
    tracker = ReportTracker()
    tracker.track(1.0, 1e-4)
    tracker.lifted_off(0.1)
    tracker.reached_stop(0.2)
    tracker.seated(0.3, 1.0)
    tracker.end(0.4, 1.0, seated=True)
    tracker.merged_command()
    assert tracker.report is None
    assert tracker.pop_completed() == []


def test_a_pulse_that_ends_seated_is_too_short_to_open():
    tracker = ReportTracker()
    tracker.start(0.0, 0.0, lifted=False)
    tracker.merged_command()
    tracker.end(1e-4, 0.0, seated=True)
    [report] = tracker.pop_completed()
    assert report.width_s == 1e-4
    assert report.warnings == ['command merged with the active pulse', 'pulse too short to open']


def test_landing_during_the_pulse_does_not_complete_the_report():
    tracker = ReportTracker()
    tracker.start(0.0, 0.0, lifted=False)
    tracker.lifted_off(1.0)
    tracker.seated(2.0, 0.1)
    assert tracker.report is not None
    tracker.end(3.0, 0.1, seated=True)
    [report] = tracker.pop_completed()
    assert report.full_close_s is None
    assert report.warnings == ['plunger seated again before the pulse ended',
                               'pulse too short to reach the stop']


def test_next_pulse_before_seating_completes_the_previous_report():
    tracker = ReportTracker()
    tracker.start(0.0, 1.0, lifted=False)
    tracker.lifted_off(0.5)
    tracker.reached_stop(1.0)
    tracker.end(2.0, 3.0, seated=False)
    tracker.reached_stop(2.5)  # after the pulse: not a full opening
    tracker.start(4.0, 4.0, lifted=True)
    first, = tracker.pop_completed()
    assert first.full_open_s == 1.0
    assert first.injected_mass_kg == 3.0
    assert first.warnings == ['next pulse started before the plunger seated']
    assert tracker.report.warnings == ['pulse started with the plunger off the seat']
    assert tracker.mass_start_kg == 4.0


def test_lift_off_after_the_stop_does_not_set_an_opening_delay():
    tracker = ReportTracker()
    tracker.start(0.0, 0.0, lifted=True)
    tracker.reached_stop(0.5)
    tracker.lifted_off(1.0)
    assert tracker.report.opening_delay_s is None
    assert tracker.report.opening_time_s is None
    assert tracker.report.full_open_s == 0.5


def test_finalize_takes_the_mass_given():
    tracker = ReportTracker()
    tracker.start(0.0, 0.25, lifted=False)
    tracker.finalize(1.0)
    [report] = tracker.pop_completed()
    assert report.injected_mass_kg == pytest.approx(0.75)
    assert report.warnings == ['pulse too short to open']


def test_report_dict_is_asdict():
    """``simulate --json``'s report dict is ``dataclasses.asdict``'s, key order included, with
    its own copy of the warnings."""
    import dataclasses

    from injector_sim.storage.report_codec import report_dict

    report = PulseReport(start_s=1e-3, width_s=5e-3, full_open_s=3.4e-3, stop_bounces=2,
                         warnings=['pulse too short to reach the stop'])
    values = report_dict(report)
    assert list(values.items()) == list(dataclasses.asdict(report).items())
    values['warnings'].append('x')
    assert report.warnings == ['pulse too short to reach the stop']
