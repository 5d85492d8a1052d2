"""Two reporting faults of the paper's model, pinned: a plunger reaching the stop after the
pulse end, and a seized plunger reported as a too short pulse."""

from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.model.elements.faults import apply_fault
from injector_sim.model.params import InjectorParams


def _report(params, width_s):
    stepper = InjectorStepper(params)
    stepper.command_pulse(1e-3, width_s)
    stepper.advance_to(1e-3 + width_s + 0.02)
    return stepper.finish()[0]


def test_stop_reached_after_the_pulse_end_is_full_open():
    p = InjectorParams()
    report = _report(p, 3.0e-3)
    assert report.max_lift_m == p.stroke_m
    assert report.full_open_s is not None and report.full_open_s > 3.0e-3
    assert report.opening_time_s == report.full_open_s - report.opening_delay_s
    assert 'pulse too short to reach the stop' not in report.warnings


def test_stuck_closed_is_not_a_pulse_too_short_to_open():
    report = _report(apply_fault(InjectorParams(), 'stuck_closed'), 5e-3)
    assert report.max_lift_m == 0.0
    assert 'pulse too short to open' not in report.warnings
    assert report.warnings == ['plunger did not open: held on the seat beyond the full coil '
                               'force']
    # A healthy short pulse is still too short.
    assert _report(InjectorParams(), 0.7e-3).warnings == ['pulse too short to open']
