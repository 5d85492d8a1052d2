"""Drive circuits change the physics as documented (docs/model.md, drivers.py)."""

import math

import pytest

from injector_sim.model.automaton.stepper import InjectorStepper, Mode
from injector_sim.model.elements import physics
from injector_sim.model.elements.drivers import DriveSchedule, PwmHold, SwitchLevel
from injector_sim.model.params import InjectorParams


def _stepper(**changes):
    stepper = InjectorStepper(InjectorParams(**changes), record_transitions=True)
    stepper.command_pulse(0.0, 5e-3)
    return stepper


def test_collapse_cuts_the_current_at_switch_off():
    stepper = _stepper()
    assert stepper.advance_to(4.999e-3).current_a > 2.5
    after = stepper.advance_to(5e-3)
    assert after.current_a == 0.0 and after.voltage_v == 0.0


def test_freewheel_current_decays_with_the_coil_time_constant_at_the_stop():
    p = InjectorParams(driver='freewheel')
    stepper = _stepper(driver='freewheel')
    i0 = stepper.advance_to(5e-3).current_a
    tau = physics.inductance_h(p.stroke_m, p) / p.coil_resistance_ohm
    s = stepper.advance_to(5.5e-3)
    assert s.mode == Mode.OPEN and s.voltage_v == 0.0
    assert s.current_a == pytest.approx(i0 * math.exp(-0.5e-3 / tau), rel=1e-12)


def test_flyback_clamps_until_the_current_is_zero_then_blocks():
    stepper = _stepper(driver='flyback', flyback_clamp_voltage_v=40.0)
    assert stepper.advance_to(5.01e-3).voltage_v == -40.0
    stepper.advance_to(8e-3)
    zero = [tr for tr in stepper.transitions if tr.reason == 'current_zero']
    assert len(zero) == 1
    late = stepper.advance_to(9e-3)
    assert late.current_a == 0.0 and late.voltage_v == 0.0


def test_flyback_closes_faster_with_a_higher_clamp_and_collapse_is_the_limit():
    def close(**changes):
        stepper = _stepper(**changes)
        stepper.advance_to(0.02)
        return stepper.finish()[0].full_close_s
    low, high = close(driver='flyback', flyback_clamp_voltage_v=20.0), \
        close(driver='flyback', flyback_clamp_voltage_v=400.0)
    collapse = close()
    assert low > high > collapse
    assert high == pytest.approx(collapse, rel=0.05)


@pytest.mark.parametrize(('duty', 'drops'), [(0.2, True), (0.5, False)])
def test_pwm_hold_below_some_duty_drops_the_plunger(duty, drops):
    """Szpica (2016): too low a hold duty drops the plunger. With freewheeling off phases the
    hold current is about duty * U / R; the stop needs about 1 A here."""
    stepper = InjectorStepper(InjectorParams(driver='peak_hold', pwm_hold_duty=duty),
                              record_transitions=True)
    stepper.command_pulse(0.0, 12e-3)
    stepper.advance_to(11.999e-3)
    released = [tr for tr in stepper.transitions if tr.from_mode == Mode.OPEN]
    assert bool(released) == drops


def test_pwm_schedule_levels_and_edges():
    schedule = DriveSchedule(PwmHold(peak_duration_s=2e-3, period_s=1e-3, on_time_s=0.25e-3))
    schedule.add_interval(0.0, 4.1e-3)
    assert schedule.level_at(1e-3) == SwitchLevel.ON
    assert schedule.level_at(2.1e-3) == SwitchLevel.ON
    assert schedule.level_at(2.3e-3) == SwitchLevel.FREEWHEEL
    assert schedule.level_at(4.1e-3) == SwitchLevel.OFF
    edges, t = [], 0.0
    while (t := schedule.next_edge_after(t)) < math.inf:
        edges.append(round(t * 1e3, 6))
    assert edges == [2.0, 2.25, 3.0, 3.25, 4.0, 4.1]


@pytest.mark.parametrize('duty', [0.1, 0.3, 0.45])
def test_pwm_level_at_each_edge_is_the_level_after_it(duty):
    """Regression: edges computed as start + k * period + on_time landed a rounding error before
    the boundary in level_at, so the switch stayed on through whole PWM periods."""
    schedule = DriveSchedule(PwmHold(peak_duration_s=3.5e-3, period_s=1e-3,
                                     on_time_s=duty * 1e-3))
    schedule.add_interval(0.0, 12e-3)
    t, levels = 3.5e-3, []
    while (t := schedule.next_edge_after(t)) < 12e-3:
        levels.append(schedule.level_at(t))
    assert levels == [SwitchLevel.FREEWHEEL, SwitchLevel.ON] * 8 + [SwitchLevel.FREEWHEEL]
