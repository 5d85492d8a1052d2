"""Each fault changes the physics observably, through the same model."""

import pytest

from injector_sim.analysis.simulate import simulate
from injector_sim.model.automaton.stepper import InjectorModel, InjectorStepper
from injector_sim.model.elements.faults import FAULTS, apply_fault
from injector_sim.model.params import InjectorParams


def _run(fault, width_s=5e-3):
    params = apply_fault(InjectorParams(), fault)
    stepper = InjectorStepper(InjectorModel(params), start_open=FAULTS[fault].starts_open)
    stepper.command_pulse(1e-3, width_s)
    samples = stepper.sample([k * 1e-5 for k in range(1, 1500)])
    (report,) = stepper.finish()
    return samples, report


@pytest.fixture(scope='module')
def healthy():
    return _run('none')


def test_stuck_closed_no_lift_and_no_back_emf_dip(healthy):
    samples, report = _run('stuck_closed')
    assert max(s.lift_m for s in samples) == 0.0 and report.injected_mass_kg == 0.0
    currents = [s.current_a for s in samples if 1e-3 <= s.t_s < 6e-3]
    assert all(b >= a for a, b in zip(currents, currents[1:], strict=False))
    # The moving plunger's back-EMF holds the healthy current below the seized one's.
    t_open = 1e-3 + healthy[1].full_open_s
    at = {round(s.t_s, 7): s.current_a for s in samples}
    healthy_at = {round(s.t_s, 7): s.current_a for s in healthy[0]}
    key = round(round(t_open / 1e-5) * 1e-5, 7)
    assert healthy_at[key] < 0.95 * at[key]


def test_stuck_open_flows_without_a_command():
    samples, report = _run('stuck_open')
    assert all(s.lift_m == InjectorParams().stroke_m for s in samples)
    assert samples[0].mass_flow_kg_per_s > 0.0


def test_open_coil_no_current():
    samples, report = _run('open_coil')
    assert report.peak_current_a < 1e-5 and max(s.lift_m for s in samples) == 0.0


def test_shorted_coil_high_current_no_lift(healthy):
    samples, report = _run('shorted_coil')
    assert report.peak_current_a > 5 * healthy[1].peak_current_a
    assert max(s.lift_m for s in samples) == 0.0


def test_reduced_stroke_less_lift_and_less_mass(healthy):
    samples, report = _run('reduced_stroke')
    assert report.max_lift_m == pytest.approx(0.2e-3)
    assert report.injected_mass_kg < 0.7 * healthy[1].injected_mass_kg
    assert report.full_open_s < healthy[1].full_open_s


def test_unknown_fault_is_refused():
    with pytest.raises(ValueError, match='unknown fault'):
        apply_fault(InjectorParams(), 'melted')


def test_every_fault_simulates():
    for name in FAULTS:
        simulate(apply_fault(InjectorParams(), name), [(1e-3, 3e-3)], sample_period_s=1e-4)
