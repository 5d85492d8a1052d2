"""The real-time stepper against the scipy reference: every event within 1 us, lift within
0.5 % of the stroke, over pulse widths 0.5-20 ms, 9-16 V, rail pressure up to the 4.5 bar
maximum, every driver, and trains that re-open before the plunger is seated."""

import itertools

import numpy as np
import pytest

from injector_sim.analysis.reference import solve_reference
from injector_sim.model.automaton.stepper import LEGAL_TRANSITIONS, InjectorStepper, Mode
from injector_sim.model.params import InjectorParams

EVENT_TOLERANCE_S = 1e-6
LIFT_TOLERANCE = 0.005  # of the stroke
MANIFOLD_PA = 1e5


def run_both(params, pulses, t_end_s, method='LSODA', supply_voltages=()):
    stepper = InjectorStepper(params, record_transitions=True)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    for t_s, volts in supply_voltages:
        stepper.set_supply_voltage(t_s, volts)
    times = np.arange(0.0, t_end_s, 2e-5)
    samples = stepper.sample(times)
    reference = solve_reference(params, pulses, t_end_s, method=method,
                                supply_voltages=supply_voltages)
    return stepper, samples, reference, times


def assert_agree(params, pulses, t_end_s, method='LSODA', supply_voltages=()):
    stepper, samples, reference, times = run_both(params, pulses, t_end_s, method,
                                                  supply_voltages)
    ours = [(tr.from_mode, tr.to_mode, tr.reason) for tr in stepper.transitions]
    theirs = [(tr.from_mode, tr.to_mode, tr.reason) for tr in reference.transitions]
    assert ours == theirs
    for a, b in zip(stepper.transitions, reference.transitions, strict=True):
        assert abs(a.t_s - b.t_s) < EVENT_TOLERANCE_S, (a, b)
    lift = np.array([s.lift_m for s in samples])
    reference_lift = reference.state_at(times)[:, 1]
    assert np.max(np.abs(lift - reference_lift)) < LIFT_TOLERANCE * params.stroke_m
    return stepper, samples


def _grid():
    widths_ms = (0.5, 1.0, 2.0, 2.5, 3.0, 5.0, 10.0, 20.0)
    voltages = (9.0, 12.0, 16.0)
    differences = (0.0, 1e5, 2.5e5, 4.5e5)
    return list(itertools.product(widths_ms, voltages, differences))


@pytest.mark.parametrize(('width_ms', 'voltage', 'difference_pa'), _grid())
def test_single_pulse_grid(width_ms, voltage, difference_pa):
    params = InjectorParams(supply_voltage_v=voltage,
                            inlet_pressure_pa=MANIFOLD_PA + difference_pa)
    width = width_ms * 1e-3
    assert_agree(params, [(1e-3, width)], width + 12e-3)


@pytest.mark.parametrize('driver', ['collapse', 'freewheel', 'flyback', 'peak_hold'])
@pytest.mark.parametrize(('width_ms', 'period_ms'), [(5.0, 6.0), (2.5, 3.5), (3.6, 4.0),
                                                     (10.0, 20.0)])
def test_trains_reopening_before_seated(driver, width_ms, period_ms):
    params = InjectorParams(driver=driver)
    pulses = [(1e-3 + k * period_ms * 1e-3, width_ms * 1e-3) for k in range(4)]
    assert_agree(params, pulses, pulses[-1][0] + width_ms * 1e-3 + 20e-3)


def test_radau_agrees_too():
    assert_agree(InjectorParams(), [(1e-3, 5e-3)], 15e-3, method='Radau')


@pytest.mark.parametrize('driver', ['collapse', 'freewheel', 'flyback', 'peak_hold'])
def test_invariants_over_a_train(driver):
    params = InjectorParams(driver=driver, supply_voltage_v=10.0)
    pulses = [(1e-3 + k * 4.3e-3, w) for k, w in enumerate((2.4e-3, 4e-3, 1e-3, 8e-3))]
    stepper, samples = assert_agree(params, pulses, 40e-3)
    for s in samples:
        assert 0.0 <= s.lift_m <= params.stroke_m
        if s.mode != Mode.MOVING:
            assert s.velocity_m_per_s == 0.0
            assert s.lift_m in (0.0, params.stroke_m)
        assert np.isfinite([s.current_a, s.lift_m, s.velocity_m_per_s]).all()
    for tr in stepper.transitions:
        assert (tr.from_mode, tr.to_mode) in LEGAL_TRANSITIONS
    for a, b in itertools.pairwise(stepper.transitions):
        assert a.to_mode == b.from_mode and a.t_s <= b.t_s


def phase_instants(params, start_s, width_s):
    """The middle of each phase of one pulse without a supply change: SEATED energized (the
    dead time), MOVING (opening) and OPEN."""
    probe = InjectorStepper(params, record_transitions=True)
    probe.command_pulse(start_s, width_s)
    probe.advance_to(start_s + width_s)
    lift_off = next(t.t_s for t in probe.transitions if t.reason == 'breakaway')
    at_stop = next(t.t_s for t in probe.transitions if t.to_mode == Mode.OPEN)
    return {Mode.SEATED: 0.5 * (start_s + lift_off), Mode.MOVING: 0.5 * (lift_off + at_stop),
            Mode.OPEN: 0.5 * (at_stop + start_s + width_s)}


@pytest.mark.parametrize('driver', ['collapse', 'freewheel', 'flyback', 'peak_hold'])
@pytest.mark.parametrize('phase', [Mode.SEATED, Mode.MOVING, Mode.OPEN])
@pytest.mark.parametrize('volts', [9.0, 16.0])
def test_supply_step_within_each_phase_agrees(driver, phase, volts):
    """A supply step from 12 V in the dead time, the opening flight or at the stop: every event
    within the tolerances of the reference restarted at the step, and the step acts."""
    params = InjectorParams(driver=driver)
    t_step = phase_instants(params, 1e-3, 5e-3)[phase]
    live = InjectorStepper(params)
    live.command_pulse(1e-3, 5e-3)
    live.advance_to(t_step)
    assert live.mode == phase
    _, samples = assert_agree(params, [(1e-3, 5e-3)], 20e-3, supply_voltages=[(t_step, volts)])
    unchanged = InjectorStepper(params)
    unchanged.command_pulse(1e-3, 5e-3)
    currents = [(s.current_a, unchanged.advance_to(s.t_s).current_a) for s in samples
                if t_step < s.t_s < 6e-3]
    assert max(abs(a - b) for a, b in currents) > 1e-3  # A


@pytest.mark.parametrize('driver', ['collapse', 'peak_hold'])
def test_steps_at_pulse_edges_and_between_pulses_agree(driver):
    """Steps on a pulse's own edges and between pulses, over a train."""
    params = InjectorParams(driver=driver)
    pulses = [(1e-3, 4e-3), (9e-3, 3e-3), (16e-3, 6e-3)]
    steps = [(1e-3, 9.0), (5e-3, 14.0), (7e-3, 10.0), (9e-3, 15.0), (16e-3, 11.0),
             (22e-3, 13.0)]
    assert_agree(params, pulses, 40e-3, supply_voltages=steps)


def test_lower_supply_in_the_dead_time_lifts_off_later_monotonically():
    """Physical invariant: a dip in the middle of the dead time slows the current's rise, so
    the lower the dip the later the lift-off (and no dip, no change)."""
    params = InjectorParams()
    t_dip = phase_instants(params, 1e-3, 5e-3)[Mode.SEATED]
    lift_offs = []
    for volts in (8.0, 9.0, 10.0, 11.0, 12.0):
        stepper = InjectorStepper(params, record_transitions=True)
        stepper.command_pulse(1e-3, 5e-3)
        stepper.set_supply_voltage(t_dip, volts)
        stepper.advance_to(10e-3)
        lift_offs.append(next(t.t_s for t in stepper.transitions if t.reason == 'breakaway'))
    assert all(a > b for a, b in zip(lift_offs, lift_offs[1:], strict=False))
    undipped = InjectorStepper(params, record_transitions=True)
    undipped.command_pulse(1e-3, 5e-3)
    undipped.advance_to(10e-3)
    assert lift_offs[-1] == pytest.approx(
        next(t.t_s for t in undipped.transitions if t.reason == 'breakaway'), abs=1e-12)
