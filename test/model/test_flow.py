"""Flow model: choked closed form, subsonic branch, gas properties, mass conservation, trends."""

import math

import numpy as np
import pytest

from injector_sim.analysis.simulate import simulate
from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.model.elements import flow
from injector_sim.model.params import InjectorParams


def test_choked_flow_matches_the_closed_form():
    p = InjectorParams(gas='methane', inlet_pressure_pa=3e5)
    gas = flow.gas_properties('methane')
    g, r_gas = gas.heat_capacity_ratio, gas.gas_constant_j_per_kg_k
    assert p.manifold_pressure_pa / p.inlet_pressure_pa < flow.critical_pressure_ratio(g)
    area = flow.flow_area_m2(p.stroke_m, p)
    expected = (p.discharge_coefficient * area * p.inlet_pressure_pa
                / math.sqrt(r_gas * p.gas_temperature_k)
                * math.sqrt(g) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1))))
    assert flow.mass_flow_kg_per_s(p.stroke_m, p) == pytest.approx(expected, rel=1e-12)


def test_choked_flow_does_not_depend_on_downstream_pressure():
    a = InjectorParams(inlet_pressure_pa=4e5, manifold_pressure_pa=0.3e5)
    b = InjectorParams(inlet_pressure_pa=4e5, manifold_pressure_pa=0.9e5)
    assert flow.static_flow_kg_per_s(a) == flow.static_flow_kg_per_s(b)


def test_subsonic_branch_is_continuous_at_the_critical_ratio_and_zero_without_difference():
    g = 1.13
    critical = flow.critical_pressure_ratio(g)
    assert flow.flow_function(critical * (1 + 1e-9), g) == pytest.approx(
        flow.flow_function(critical, g), rel=1e-6)
    assert flow.flow_function(1.0, g) == 0.0
    ratios = np.linspace(critical, 1.0, 50)
    values = [flow.flow_function(r, g) for r in ratios]
    assert all(a >= b for a, b in zip(values, values[1:], strict=False))


def test_gas_properties_of_the_pure_gases():
    propane = flow.gas_properties('propane')
    assert propane.gas_constant_j_per_kg_k == pytest.approx(188.5, rel=1e-3)
    assert propane.heat_capacity_ratio == pytest.approx(1.13, abs=0.01)
    assert flow.gas_properties('methane').heat_capacity_ratio == pytest.approx(1.30, abs=0.01)
    lpg = flow.gas_properties('lpg', 0.6)
    butane = flow.gas_properties('butane')
    assert butane.heat_capacity_ratio < lpg.heat_capacity_ratio < propane.heat_capacity_ratio


def test_flow_area_is_the_curtain_until_the_nozzle_limits_it():
    p = InjectorParams(nozzle_diameter_m=1.5e-3)
    curtain = math.pi * flow.seat_diameter_m(p) * 0.05e-3
    assert flow.flow_area_m2(0.05e-3, p) == pytest.approx(curtain)
    assert flow.flow_area_m2(p.stroke_m, p) == pytest.approx(math.pi * 1.5e-3 ** 2 / 4)
    assert flow.flow_area_m2(0.0, p) == 0.0


@pytest.mark.parametrize('nozzle_m', [2.5e-3, 1.5e-3])
@pytest.mark.parametrize('driver', ['collapse', 'flyback', 'peak_hold'])
def test_mass_conservation_reported_mass_is_the_integral_of_the_flow(nozzle_m, driver):
    p = InjectorParams(nozzle_diameter_m=nozzle_m, driver=driver)
    pulses = [(1e-3, 5e-3), (7.5e-3, 2.8e-3), (13e-3, 8e-3)]
    result = simulate(p, pulses, sample_period_s=2e-6)
    integral = np.trapezoid(result.trace['mass_flow_kg_per_s'], result.trace['t_s'])
    reported = sum(r.injected_mass_kg for r in result.reports)
    assert reported > 0
    assert reported == pytest.approx(integral, rel=2e-4)


def _mass(width_s, **changes):
    stepper = InjectorStepper(InjectorParams(**changes))
    stepper.command_pulse(0.0, width_s)
    stepper.advance_to(width_s + 0.02)
    return stepper.finish()[0].injected_mass_kg


def test_mass_rises_with_pulse_width_and_inlet_pressure():
    widths = [2.5e-3, 3e-3, 4e-3, 6e-3, 10e-3, 20e-3]
    masses = [_mass(w) for w in widths]
    assert all(b > a for a, b in zip(masses, masses[1:], strict=False))
    pressures = [1.5e5, 2e5, 2.5e5, 3e5]
    by_pressure = [_mass(10e-3, inlet_pressure_pa=pr) for pr in pressures]
    assert all(b > a for a, b in zip(by_pressure, by_pressure[1:], strict=False))


def test_long_pulse_slope_is_the_static_flow():
    p = InjectorParams()
    slope = (_mass(20e-3) - _mass(10e-3)) / 10e-3
    assert slope == pytest.approx(flow.static_flow_kg_per_s(p), rel=1e-9)
