"""The real-time stepper against the scipy reference: every event within 1 us, lift within
0.5 % of the stroke, over pulse widths 0.5-20 ms, 9-16 V, rail pressure up to the 4.5 bar
maximum, every driver, and trains that re-open before the plunger is seated."""

import itertools

import numpy as np
import pytest

from injector_sim.analysis.reference import solve_reference
from injector_sim.model.params import InjectorParams
from injector_sim.model.stepper import LEGAL_TRANSITIONS, InjectorStepper, Mode

EVENT_TOLERANCE_S = 1e-6
LIFT_TOLERANCE = 0.005  # of the stroke
MANIFOLD_PA = 1e5


def run_both(params, pulses, t_end_s, method='LSODA'):
    stepper = InjectorStepper(params, record_transitions=True)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    times = np.arange(0.0, t_end_s, 2e-5)
    samples = stepper.sample(times)
    reference = solve_reference(params, pulses, t_end_s, method=method)
    return stepper, samples, reference, times


def assert_agree(params, pulses, t_end_s, method='LSODA'):
    stepper, samples, reference, times = run_both(params, pulses, t_end_s, method)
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
