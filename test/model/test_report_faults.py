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


def test_can_open_is_the_model_in_force_at_the_report_end():
    """The extended model works out whether its coil can lift the plunger only when a report
    needs it, and for the supply in force then: a variant at 4 V cannot, the one at 12 V can
    (a variant copied from a base that computed it must not inherit its answer)."""
    from injector_sim.model.automaton.factory import model_for, stepper_for

    model = model_for(InjectorParams(model='extended'))
    assert model.can_open
    low = model.at_supply_voltage(4.0)
    assert 'can_open' not in low.__dict__ and not low.can_open
    stepper = stepper_for(model)
    stepper.set_supply_voltage(0.0, 4.0)
    stepper.command_pulse(1e-3, 5e-3)
    stepper.set_supply_voltage(0.03, 12.0)
    stepper.command_pulse(0.031, 0.1e-3)
    stepper.advance_to(0.06)
    held, short = stepper.finish()
    assert held.warnings == ['plunger did not open: held on the seat beyond the full coil '
                             'force']
    assert short.warnings == ['pulse too short to open']
