"""ECU core against the model directly (no ROS): demand, timing, adaptation, fault detection,
the accounting of scheduled injections against their reports."""

import dataclasses

import pytest

from injector_sim.ecu.accounting import MAX_PENDING, CommandLedger
from injector_sim.ecu.controller import (
    EngineConfig,
    FaultDetector,
    InjectorCharacteristic,
    cycle_period_s,
    firing_order_for,
    is_linear_region,
    target_gas_mass_kg,
)
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.elements.faults import FAULTS, apply_fault
from injector_sim.model.params import InjectorParams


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


def test_firing_order_adapts_to_the_number_of_injectors():
    assert firing_order_for(4, (1, 3, 4, 2)) == (1, 3, 4, 2)
    assert firing_order_for(4, (1, 2, 4, 3)) == (1, 2, 4, 3)  # a valid one is kept
    assert firing_order_for(1, (1, 3, 4, 2)) == (1,)
    assert firing_order_for(6, (1, 3, 4, 2)) == (1, 5, 3, 6, 2, 4)
    assert firing_order_for(7, (1, 3, 4, 2)) == tuple(range(1, 8))  # no standard one: in order
    for n in range(1, 17):
        assert sorted(firing_order_for(n, (1, 3, 4, 2))) == list(range(1, n + 1))


MS = 1_000_000


def test_ledger_matches_in_time_reports_exactly_and_late_ones_by_their_lateness():
    ledger = CommandLedger()
    ledger.sent(100 * MS, 0.004, 1e-5)
    ledger.sent(130 * MS + 7, 0.005, 2e-5)
    sent = ledger.report(100 * MS, 0.004, 0.0)  # in time: started at its intended instant
    assert sent.intended_ns == 100 * MS and sent.target_kg == 1e-5
    late = ledger.report(130 * MS + 7 + 3_456_789, 0.005, 0.003456789)  # started on receipt
    assert late.intended_ns == 130 * MS + 7 and late.target_kg == 2e-5
    assert (ledger.in_time, ledger.late, ledger.missing_reports, ledger.unmatched_reports,
            ledger.merged_reports) == (1, 1, 0, 0, 0)
    assert list(ledger.start_errors_s) == [0.0, pytest.approx(0.003456789, abs=1e-9)]
    assert list(ledger.lateness_s) == [0.003456789]
    assert not ledger.pending


def test_ledger_counts_lost_merged_and_foreign_reports():
    ledger = CommandLedger()
    for k in range(3):
        ledger.sent((100 + 30 * k) * MS, 0.004, 1e-5)
    assert ledger.report(50 * MS, 0.002, None) is None  # before every command: not ours
    assert ledger.unmatched_reports == 1
    # the first command's report was lost: the second's report drops it as missing
    assert ledger.report(130 * MS, 0.004, 0.0).intended_ns == 130 * MS
    assert ledger.missing_reports == 1
    # the third merged with something else: its width differs; not used, counted
    assert ledger.report(160 * MS, 0.009, 0.0) is None
    assert ledger.merged_reports == 1 and ledger.in_time == 2 and not ledger.pending
    assert ledger.report(None, 0.004, 0.0) is None and ledger.unmatched_reports == 2
    for k in range(MAX_PENDING + 5):  # reports stopped: memory stays bounded, counted
        ledger.sent((200 + 30 * k) * MS, 0.004, 1e-5)
    assert len(ledger.pending) == MAX_PENDING and ledger.missing_reports == 6
