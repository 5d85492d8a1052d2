"""The extended model's reference solver: the paper when everything is off, energy balance,
bounces, and the drain clamp's closing time in the physical direction."""

import dataclasses

import pytest

from injector_sim.analysis.extended_reference import pulse_events, solve_extended
from injector_sim.analysis.reference import pulse_times, solve_reference
from injector_sim.model.params import InjectorParams

P = InjectorParams()
PULSE = [(0.0, 5e-3)]


def _events(p=P, enable=True, width_s=5e-3):
    solution = solve_extended(p, [(0.0, width_s)], width_s + 0.012, enable=enable)
    return pulse_events(solution, 0.0, width_s), solution


def test_every_extension_off_reproduces_the_paper_reference():
    paper = pulse_times(solve_reference(P, PULSE, 0.012).transitions, PULSE)[0]
    events, solution = _events(enable=False)
    for name in ('opening_delay_s', 'full_open_s', 'full_close_s'):
        assert events[name] == pytest.approx(paper[name], abs=1e-9), name
    assert events['stop_bounces'] == events['seat_bounces'] == 0
    # The paper's cut: 43 % of the pulse's electrical energy vanishes at switch-off.
    assert solution.energy['cut'] / solution.energy['supply'] == pytest.approx(0.434, abs=0.005)


def test_energy_balance_of_the_extended_model_closes():
    events, solution = _events()
    assert abs(solution.energy_residual()) < 1e-8
    assert solution.energy['cut'] == 0.0  # the clamp takes what the collapse lost
    assert solution.energy['eddy'] > 0.0 and solution.energy['clamp'] > 0.0
    assert events['full_open_s'] is not None and events['full_close_s'] is not None


@pytest.mark.parametrize('restitution', [0.0, 0.3])
def test_bounces_for_restitution_above_zero_none_at_zero(restitution):
    p = dataclasses.replace(P, seat_restitution_coefficient=restitution,
                            stop_restitution_coefficient=restitution)
    events, solution = _events(p, {'contacts'})
    bounces = events['stop_bounces'] + events['seat_bounces']
    assert (bounces > 0) == (restitution > 0.0)
    if restitution == 0.0:
        assert events['settled_s'] == events['full_close_s']
    else:
        assert events['settled_s'] > events['full_close_s']
    assert abs(solution.energy_residual()) < 1e-8


def test_closing_time_rises_with_supply_and_falls_with_clamp_voltage():
    def closing(supply, clamp):
        p = dataclasses.replace(P, supply_voltage_v=supply, drain_clamp_voltage_v=clamp)
        return _events(p, {'switch_off'})[0]['full_close_s']

    assert closing(12.0, 45.0) < closing(16.0, 45.0)
    assert closing(12.0, 60.0) < closing(12.0, 45.0)
    paper = _events(enable=False)[0]['full_close_s']
    assert closing(12.0, 1000.0) == pytest.approx(paper, rel=0.05)  # collapse = infinite clamp
