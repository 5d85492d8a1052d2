"""The steppers' supply voltage input: validation, piecewise-constant schedule, the model per
voltage (each with its own trajectory cache), and nothing changed without a change."""

import math

import pytest

from injector_sim.model.automaton.factory import stepper_for
from injector_sim.model.automaton.stepper import SUPPLY_MODELS, InjectorModel, InjectorStepper
from injector_sim.model.params import InjectorParams

EXTENDED = InjectorParams(model='extended')


@pytest.mark.parametrize('params', [InjectorParams(), EXTENDED])
def test_invalid_inputs_raise(params):
    stepper = stepper_for(params)
    stepper.advance_to(1e-3)
    for t_s, volts in ((0.5e-3, 9.0), (math.nan, 9.0), (2e-3, 0.0), (2e-3, -1.0),
                       (2e-3, math.inf), (2e-3, math.nan), (2e-3, 1e3)):
        with pytest.raises(ValueError):
            stepper.set_supply_voltage(t_s, volts)
    assert stepper.supply_voltage_v == params.supply_voltage_v


@pytest.mark.parametrize('params', [InjectorParams(), EXTENDED])
def test_piecewise_constant_and_the_later_call_for_an_instant_wins(params):
    stepper = stepper_for(params)
    stepper.set_supply_voltage(2e-3, 9.0)
    stepper.set_supply_voltage(4e-3, 14.0)
    stepper.set_supply_voltage(2e-3, 10.0)
    seen = {}
    for t_s in (1e-3, 2e-3, 3e-3, 4e-3, 5e-3):
        stepper.advance_to(t_s)
        seen[t_s] = stepper.supply_voltage_v
    assert seen == {1e-3: params.supply_voltage_v, 2e-3: 10.0, 3e-3: 10.0, 4e-3: 14.0,
                    5e-3: 14.0}
    stepper.set_supply_voltage(5e-3, 11.0)  # at the model time itself
    assert stepper.supply_voltage_v == 11.0
    stepper.command_pulse(6e-3, 1e-3)
    assert stepper.advance_to(6.5e-3).voltage_v == 11.0  # the coil sees it while on


def _train(stepper, t0_s):
    for k in range(4):
        stepper.command_pulse(t0_s + k * 10e-3, 4e-3)
    stepper.advance_to(t0_s + 50e-3)
    return stepper.pop_reports()


def test_a_cached_trajectory_serves_only_its_voltage():
    """A train at 12 V fills the shared model's cache; the same train after a change to 9 V
    gives the timing of a model made at 9 V, not the cached 12 V flights."""
    model = InjectorModel(InjectorParams())
    stepper = InjectorStepper(model)
    at_12 = _train(stepper, 1e-3)
    stepper.set_supply_voltage(stepper.t_s, 9.0)
    at_9 = _train(stepper, stepper.t_s + 1e-3)
    fresh = _train(InjectorStepper(InjectorParams(supply_voltage_v=9.0)), 1e-3)
    assert model.cache_hits > 0
    assert stepper.model is model.at_supply_voltage(9.0) and stepper.model.base is model
    for ours, theirs, before in zip(at_9, fresh, at_12, strict=True):
        assert ours.opening_delay_s == pytest.approx(theirs.opening_delay_s, rel=1e-9)
        assert ours.full_close_s == pytest.approx(theirs.full_close_s, rel=1e-9)
        assert ours.opening_delay_s > before.opening_delay_s * 1.1
    stepper.set_supply_voltage(stepper.t_s, 12.0)
    stepper.advance_to(stepper.t_s)
    assert stepper.model is model


def test_the_models_per_voltage_are_a_bounded_lru_shared_by_the_steppers():
    model = InjectorModel(InjectorParams())
    a, b = InjectorStepper(model), InjectorStepper(model)
    assert model.at_supply_voltage(9.0) is model.at_supply_voltage(9.0)
    for k in range(SUPPLY_MODELS + 3):
        model.at_supply_voltage(9.0 + 0.5 * k)
    assert len(model._at_supply) == SUPPLY_MODELS
    a.set_supply_voltage(0.0, 15.0)
    b.set_supply_voltage(0.0, 15.0)
    a.advance_to(1e-3)
    b.advance_to(1e-3)
    assert a.model is b.model is model.at_supply_voltage(15.0)


def test_with_supply_voltage_equals_the_validated_replace_and_checks_the_range():
    from injector_sim.model.params import InjectorParams, ParameterError

    base = InjectorParams()
    changed = base.with_supply_voltage(9.25)
    assert changed == base.replace(supply_voltage_v=9.25)
    assert changed.seat_pressure_force_n == base.seat_pressure_force_n
    assert base.supply_voltage_v == InjectorParams().supply_voltage_v, 'the base is unchanged'
    for bad in (0.0, -1.0, float('nan'), 1e6):
        with pytest.raises(ParameterError):
            base.with_supply_voltage(bad)


@pytest.mark.parametrize('params', [InjectorParams(), EXTENDED])
def test_the_steppers_params_follow_a_supply_change(params):
    """Regression: ``stepper.params`` kept the old supply after a change swapped the model."""
    stepper = stepper_for(params)
    stepper.set_supply_voltage(2e-3, 9.0)
    stepper.advance_to(3e-3)
    assert stepper.params.supply_voltage_v == 9.0 == stepper.supply_voltage_v
    assert stepper.params == params.with_supply_voltage(9.0)
