"""Stepper contract: deterministic, independent of sampling and of the trajectory cache,
inputs validated, and reports complete."""

import math

import numpy as np
import pytest

from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper, Mode
from injector_sim.model.params import InjectorParams

PULSES = [(1e-3 + k * 6e-3, w) for k, w in enumerate((5e-3, 5e-3, 2.5e-3, 5e-3, 5e-3, 0.7e-3))]


def _run(model, times, pulses=PULSES):
    stepper = InjectorStepper(model, record_transitions=True)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    samples = stepper.sample(times)
    return stepper, samples, stepper.finish()


def test_trajectory_cache_changes_nothing_bit_for_bit():
    times = np.arange(0.0, 0.05, 1e-4)
    cold = InjectorModel(InjectorParams(), cache_size=0)
    warm = InjectorModel(InjectorParams())
    a = _run(cold, times)
    b = _run(warm, times)
    assert warm.cache_hits > 0 and cold.cache_hits == 0
    assert a[1] == b[1]
    assert a[0].transitions == b[0].transitions
    assert a[2] == b[2]


def test_events_do_not_depend_on_the_sample_instants():
    model = InjectorModel(InjectorParams(), cache_size=0)
    sparse = _run(model, [0.05])[0].transitions
    dense = _run(model, np.arange(0.0, 0.05, 7.3e-6))[0].transitions
    assert sparse == dense


def test_same_inputs_same_outputs():
    times = np.arange(0.0, 0.05, 1e-4)
    assert _run(InjectorModel(InjectorParams()), times)[1] == \
        _run(InjectorModel(InjectorParams()), times)[1]


def test_commands_arriving_while_running_equal_commands_known_in_advance():
    """A real-time caller schedules each pulse on receipt; the result must be the same."""
    times = np.arange(0.0, 0.05, 1e-4)
    _, planned, _ = _run(InjectorModel(InjectorParams()), times)
    stepper = InjectorStepper(InjectorParams())
    live = []
    pending = list(PULSES)
    for t in times:
        while pending and pending[0][0] <= t:
            start, width = pending.pop(0)
            stepper.advance_to(start)
            stepper.command_pulse(start, width)
        live.append(stepper.advance_to(t))
    for a, b in zip(planned, live, strict=True):
        assert a.lift_m == pytest.approx(b.lift_m, abs=1e-12)
        assert a.current_a == pytest.approx(b.current_a, abs=1e-9)


def test_reports_for_each_pulse():
    _, _, reports = _run(InjectorModel(InjectorParams()), [0.06])
    assert [r.start_s for r in reports] == [s for s, _ in PULSES]
    assert 'next pulse started before the plunger seated' in reports[0].warnings
    assert reports[2].full_open_s is None
    assert 'pulse too short to reach the stop' in reports[2].warnings
    assert reports[-1].opening_delay_s is None
    assert 'pulse started with the plunger off the seat' in reports[-1].warnings
    assert reports[1].full_close_s is None
    _, _, (short,) = _run(InjectorModel(InjectorParams()), [0.01], [(1e-3, 0.7e-3)])
    assert short.opening_delay_s is None and short.max_lift_m == 0.0
    assert short.warnings == ['pulse too short to open']
    _, _, (full,) = _run(InjectorModel(InjectorParams()), [0.02], [(1e-3, 5e-3)])
    assert full.full_close_s == pytest.approx(2.137e-3, abs=2e-6) and not full.warnings


def test_overlapping_command_merges_and_is_reported():
    stepper = InjectorStepper(InjectorParams())
    assert not stepper.command_pulse(0.0, 5e-3)
    stepper.advance_to(2e-3)
    assert stepper.command_pulse(2e-3, 5e-3)
    stepper.advance_to(6.9e-3)
    assert stepper.mode == Mode.OPEN
    stepper.advance_to(7.0e-3)
    assert stepper.mode == Mode.MOVING
    (report,) = stepper.finish()
    assert report.width_s == pytest.approx(7e-3)
    assert 'command merged with the active pulse' in report.warnings


def test_gate_drives_the_switch():
    stepper = InjectorStepper(InjectorParams())
    stepper.set_gate(0.0, True)
    assert stepper.advance_to(4e-3).mode == Mode.OPEN
    stepper.set_gate(6e-3, False)
    assert stepper.advance_to(5.9e-3).voltage_v == 12.0
    assert stepper.advance_to(6e-3).voltage_v == 0.0
    assert stepper.advance_to(12e-3).mode == Mode.SEATED
    (report,) = stepper.pop_reports()
    assert report.width_s == pytest.approx(6e-3)


@pytest.mark.parametrize('params', [InjectorParams(), InjectorParams(model='extended')],
                         ids=['paper', 'extended'])
def test_set_switch_is_a_deprecated_alias_of_set_gate(params):
    gated, switched = stepper_for(params), stepper_for(params)
    gated.set_gate(1e-3, True)
    with pytest.warns(DeprecationWarning, match='set_gate'):
        switched.set_switch(1e-3, True)
    assert gated.advance_to(8e-3) == switched.advance_to(8e-3)
    assert gated.advance_to(8e-3).mode == Mode.OPEN


def test_samples_carry_a_mode():
    """``Sample.mode`` is a :class:`Mode` in every mode, on both models."""
    for params in (InjectorParams(), InjectorParams(model='extended')):
        stepper = stepper_for(params)
        stepper.command_pulse(1e-3, 5e-3)
        modes = {stepper.advance_to(k * 1e-4).mode for k in range(1, 150)}
        assert modes == set(Mode)
        assert all(type(mode) is Mode for mode in modes)


@pytest.mark.parametrize(('start', 'width'), [(0.0, math.nan), (0.0, 0.0), (0.0, -1e-3),
                                              (math.inf, 1e-3), (-1.0, 1e-3)])
def test_bad_pulses_are_refused(start, width):
    stepper = InjectorStepper(InjectorParams())
    with pytest.raises(ValueError):
        stepper.command_pulse(start, width)


def test_time_only_goes_forward():
    stepper = InjectorStepper(InjectorParams())
    stepper.advance_to(1e-3)
    with pytest.raises(ValueError, match='back in time'):
        stepper.advance_to(0.5e-3)
