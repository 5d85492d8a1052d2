"""ECU core against the model directly (no ROS): demand, timing, adaptation, fault detection."""

import dataclasses

import pytest

from injector_sim.ecu.controller import (
    EngineConfig,
    FaultDetector,
    InjectorCharacteristic,
    cycle_period_s,
    is_linear_region,
    target_gas_mass_kg,
)
from injector_sim.model.faults import FAULTS, apply_fault
from injector_sim.model.params import InjectorParams
from injector_sim.model.stepper import InjectorModel, InjectorStepper


def test_cycle_and_demand():
    assert cycle_period_s(6000.0) == pytest.approx(0.02)
    config = EngineConfig()
    assert target_gas_mass_kg(config, 1.0) == pytest.approx(0.85 * 1.2 * 0.4e-3 / 15.5)
    with pytest.raises(ValueError):
        target_gas_mass_kg(config, 1.5)
    with pytest.raises(ValueError):
        EngineConfig(firing_order=(1, 2, 2, 4))


def _pulse(model, width_s, start_open=False):
    stepper = InjectorStepper(model, start_open=start_open)
    stepper.command_pulse(0.0, width_s)
    stepper.advance_to(width_s + 0.02)
    return dataclasses.asdict(stepper.finish()[0]) | {'warnings': ''}


def test_adaptation_converges_and_follows_a_supply_voltage_change():
    target = target_gas_mass_kg(EngineConfig(), 0.6)
    learned = InjectorCharacteristic(dead_time_s=0.5e-3, flow_kg_per_s=3e-3)
    model = InjectorModel(InjectorParams())
    errors = []
    for voltage, cycles in ((12.0, 60), (9.5, 60)):
        model = InjectorModel(InjectorParams(supply_voltage_v=voltage))
        for _ in range(cycles):
            width = learned.width_for(target, 0.02)
            report = _pulse(model, width)
            if is_linear_region(report):
                learned.update(width, report['injected_mass_kg'])
            errors.append(report['injected_mass_kg'] / target - 1.0)
        assert abs(errors[-1]) < 0.01
    assert abs(errors[60]) > 0.05  # the voltage drop was felt before it was learned


def test_fault_detector_recognises_every_fault():
    for name in FAULTS:
        if name == 'none':
            continue
        model = InjectorModel(apply_fault(InjectorParams(), name))
        detector = FaultDetector()
        found = None
        for _ in range(3):
            report = _pulse(model, 6e-3, start_open=FAULTS[name].starts_open)
            if FAULTS[name].starts_open:
                report['warnings'] = 'pulse started with the plunger off the seat'
            found = detector.observe(report) or found
        assert found == name


def test_healthy_injector_raises_no_fault():
    model = InjectorModel(InjectorParams())
    detector = FaultDetector()
    for width in (3e-3, 5e-3, 8e-3, 2e-3, 12e-3):
        assert detector.observe(_pulse(model, width)) is None
