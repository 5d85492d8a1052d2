"""Drain-clamped switch-off: coil voltage, blocking, decay time in the physical direction."""

import dataclasses
import math

import pytest

from injector_sim.model.elements.drivers import (
    DrainClampCircuit,
    DriveCircuit,
    SwitchLevel,
    drive_circuit_for,
)
from injector_sim.model.params import InjectorParams

P = InjectorParams()


def test_coil_voltage_and_blocking():
    d = DrainClampCircuit(12.0, 45.0)
    assert d.coil_voltage_v(SwitchLevel.ON, 2.0) == 12.0
    assert d.coil_voltage_v(SwitchLevel.OFF, 2.0) == -33.0
    assert d.coil_voltage_v(SwitchLevel.OFF, 0.0) == 0.0
    assert d.blocks_at_zero(SwitchLevel.OFF) and not d.blocks_at_zero(SwitchLevel.ON)
    assert d.current_after_edge_a(SwitchLevel.OFF, 2.0) == 2.0  # no collapse


def test_supply_power_is_coil_power_plus_clamp_loss():
    d = DrainClampCircuit(14.0, 45.0)
    for level, current in ((SwitchLevel.ON, 3.0), (SwitchLevel.OFF, 1.7), (SwitchLevel.OFF, 0.0)):
        coil = d.coil_voltage_v(level, current) * current
        assert d.supply_power_w(level, current) == pytest.approx(
            coil + d.clamp_power_w(level, current), abs=1e-12)


def test_the_clamp_must_exceed_the_supply():
    with pytest.raises(ValueError, match='must exceed'):
        DrainClampCircuit(16.0, 15.0)


def test_paper_drivers_are_unchanged():
    assert drive_circuit_for(P) == DriveCircuit.from_params(P)
    assert isinstance(drive_circuit_for(P, True), DrainClampCircuit)
    for driver in ('freewheel', 'flyback', 'peak_hold'):
        p = dataclasses.replace(P, driver=driver)
        assert drive_circuit_for(p, True) == DriveCircuit.from_params(p)


def _decay_time_s(supply_v, clamp_v, current_a, inductance_h=11.168e-3, resistance_ohm=3.0):
    """Linear RL decay with the coil at U - U_clamp: time for the current to reach zero."""
    tau = inductance_h / resistance_ohm
    return tau * math.log(1.0 + resistance_ohm * current_a / (clamp_v - supply_v))


def test_decay_is_faster_for_a_higher_clamp_and_slower_for_a_higher_supply():
    """The decay voltage is U_clamp - U_supply: the physical direction of the closing time."""
    base = _decay_time_s(12.0, 45.0, 4.0)
    assert _decay_time_s(12.0, 60.0, 4.0) < base < _decay_time_s(16.0, 45.0, 4.0)
    assert _decay_time_s(12.0, 45.0, 16.0 / 3.0) > base  # more current at release
    assert DrainClampCircuit(16.0, 45.0).coil_voltage_v(SwitchLevel.OFF, 1.0) > \
        DrainClampCircuit(12.0, 45.0).coil_voltage_v(SwitchLevel.OFF, 1.0)
