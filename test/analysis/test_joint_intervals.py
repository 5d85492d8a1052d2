"""The joint posterior's intervals on a capture with several pulses: a trace at two rail
pressures (the measurement that determines the seat force) must not make the intervals
overconfident."""

from __future__ import annotations

import pytest

from injector_sim.analysis.identify import free_parameters
from injector_sim.analysis.joint_fit import SENSITIVITY_STEP, relative_step_z
from injector_sim.analysis.joint_study import judge, summarise
from injector_sim.model.params import InjectorParams

SHIPPED = InjectorParams()


def test_a_signed_parameter_is_stepped_by_its_share_of_its_own_value():
    """z of a signed parameter is value / (4 |start|): a unit-z step would move it by 4 %."""
    (gradient,) = free_parameters(SHIPPED, ['inductance_gradient_h_per_m'])
    z = gradient.to_z(SHIPPED.inductance_gradient_h_per_m)
    moved = gradient.from_z(z + relative_step_z(gradient, z))
    assert moved / SHIPPED.inductance_gradient_h_per_m - 1.0 == pytest.approx(SENSITIVITY_STEP)
    (mass,) = free_parameters(SHIPPED, ['plunger_mass_kg'])
    assert relative_step_z(mass, 0.3) == SENSITIVITY_STEP


@pytest.mark.slow
def test_a_capture_at_two_rail_pressures_holds_its_intervals(second_pressure_round_trip):
    """The paper preset's first round trip with a second pulse at 3 bar: the fit's 4 %-of-value
    steps of the Eq. 9 coefficients made the full close's interval miss the truth at all four
    unseen conditions (12 of 16 held)."""
    truth, outcome = second_pressure_round_trip
    rows = judge(outcome, truth)
    summary = summarise(rows)
    assert summary['judged'] == 16
    assert summary['inside'] == summary['judged'], rows
