"""The compiled events-only automaton on the extended model against the extended stepper (the
reference implementation): the same transitions and reports, bit for bit, over every element
combination (electrical kinds, iron, bounces, drain clamp and the paper's drivers, seat force,
series flow, coil temperature), trains that re-open before seating, pulses too short to open,
voltages and pressures; the same source run as Python (``INJECTOR_SIM_JIT=0``); and the
analysis entry points that run it (``simulate`` events only, ``characterize``, ``identify``'s
pulse times)."""

import json
import random

import pytest

from injector_sim.analysis.characterize import sweep
from injector_sim.analysis.identify import pulse_times
from injector_sim.analysis.simulate import pulse_train, simulate
from injector_sim.analysis.workloads import model_params
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
from injector_sim.model.automaton.extended_stepper import ExtendedModel, ExtendedStepper

PRESET = model_params('extended')
"""config/examples/valtek_type30_extended.yaml: every extension on."""

COMBINATIONS = {
    'preset': {},
    'paper magnetics': {'magnetic_model': 'paper'},
    'network without eddy currents': {'eddy_current_model': 'none'},
    'linear iron': {'iron_characteristic': 'linear'},
    'inelastic contacts': {'contact_model': 'paper'},
    'lively bounces': {'seat_restitution_coefficient': 0.7,
                       'stop_restitution_coefficient': 0.7},
    'paper switch-off': {'switch_off_model': 'paper'},
    'flyback': {'driver': 'flyback'},
    'freewheel': {'driver': 'freewheel'},
    'peak_hold': {'driver': 'peak_hold'},
    'paper seat force': {'seat_force_model': 'paper'},
    'paper flow': {'flow_area_model': 'paper'},
    'hot coil': {'coil_temperature_k': 373.15},
    'contacts alone': {'seat_force_model': 'paper', 'magnetic_model': 'paper',
                       'coil_resistance_model': 'paper', 'switch_off_model': 'paper',
                       'flow_area_model': 'paper'},
    'drain clamp alone': {'seat_force_model': 'paper', 'magnetic_model': 'paper',
                          'coil_resistance_model': 'paper', 'contact_model': 'paper',
                          'flow_area_model': 'paper'},
}


def stepper_run(params, pulses, targets):
    """The extended stepper given every command first, advanced to each target, finished."""
    model = ExtendedModel(params)
    stepper = ExtendedStepper(model, record_transitions=True)
    for start, width in pulses:
        stepper.command_pulse(start, width)
    for t in targets:
        stepper.advance_to(t)
    return stepper.transitions, stepper.finish(), model.rhs_evaluations


def assert_same(params, pulses, targets):
    """The compiled run is the stepper's, bit for bit (two runs of one automaton too)."""
    transitions, reports, rhs = stepper_run(params, pulses, targets)
    automaton = CompiledAutomaton(params)
    assert automaton.extended
    first = automaton.run(pulses, targets)
    again = automaton.run(pulses, targets)
    assert first.rhs_evaluations == rhs  # the same integration, step for step
    assert first.transitions == transitions
    assert first.reports == reports
    assert again.transition_rows.tobytes() == first.transition_rows.tobytes()
    assert again.report_rows.tobytes() == first.report_rows.tobytes()
    return first


def targets_for(t_end_s, count=7):
    return [t_end_s * k / count for k in range(1, count + 1)]


@pytest.mark.parametrize('name', COMBINATIONS)
@pytest.mark.parametrize(('width_ms', 'period_ms'), [(5.0, 20.0), (5.0, 6.0), (2.5, 3.5)])
def test_trains_over_element_combinations(name, width_ms, period_ms):
    params = PRESET.replace(**COMBINATIONS[name])
    pulses = [(1e-3 + k * period_ms * 1e-3, width_ms * 1e-3) for k in range(4)]
    assert_same(params, pulses, targets_for(pulses[-1][0] + width_ms * 1e-3 + 20e-3))


@pytest.mark.parametrize('seed', [1, 2])
def test_widths_and_gaps_varied_every_pulse(seed):
    rng = random.Random(seed)
    pulses, t = [], 1e-3
    for _ in range(10):
        width = rng.uniform(0.3e-3, 8e-3)
        pulses.append((t, width))
        t += width + rng.uniform(0.2e-3, 12e-3)
    params = PRESET.replace(supply_voltage_v=rng.choice((9.0, 12.0, 14.0)))
    assert_same(params, pulses, targets_for(t + 20e-3, 11))


@pytest.mark.parametrize('voltage', [9.0, 16.0])
@pytest.mark.parametrize('gauge_pa', [0.0, 4.5e5])
@pytest.mark.parametrize('width_ms', [0.3, 2.0, 20.0])
def test_single_pulses_over_voltage_and_pressure(voltage, gauge_pa, width_ms):
    params = PRESET.replace(supply_voltage_v=voltage,
                            inlet_pressure_pa=PRESET.manifold_pressure_pa + gauge_pa)
    assert_same(params, [(1e-3, width_ms * 1e-3)], targets_for(width_ms * 1e-3 + 15e-3))


def test_bounces_are_counted_as_the_stepper_counts_them():
    run = assert_same(PRESET.replace(**COMBINATIONS['lively bounces']), [(1e-3, 5e-3)],
                      [0.03])
    (report,) = run.reports
    assert report.stop_bounces > 0 and report.seat_bounces > 0
    assert any(t.reason == 'bounce' for t in run.transitions)


def test_pulses_too_short_to_open_and_a_run_ending_inside_a_pulse():
    run = assert_same(PRESET, [(1e-3 + k * 5e-3, 0.1e-3 * (k + 1)) for k in range(3)], [0.02])
    assert run.reports[0].warnings == ['pulse too short to open']
    run = assert_same(PRESET, [(1e-3, 5e-3), (21e-3, 5e-3)], [0.01, 0.0235])
    assert run.reports[-1].width_s is None


SCRIPT = r"""
import json
from injector_sim.analysis.workloads import model_params
from injector_sim.model.solver import jit
from injector_sim.model.automaton.compiled_automaton import CompiledAutomaton
out = {'jit': jit.ENABLED, 'runs': []}
for driver in ('collapse', 'flyback'):
    automaton = CompiledAutomaton(model_params('extended').replace(driver=driver))
    run = automaton.run([(1e-4 + k * 6e-3, (1.5e-3, 5e-3)[k]) for k in range(2)], [0.01, 0.03])
    out['runs'].append([[float(v).hex() for v in row]
                        for row in (*run.transition_rows, *run.report_rows)])
print(json.dumps(out))
"""


def test_compiled_and_python_runs_agree_bit_for_bit(compiled_and_python):
    """``INJECTOR_SIM_JIT=0`` runs the same source as Python: the same numbers."""
    compiled, python = compiled_and_python(SCRIPT, timeout_s=900)
    assert compiled['runs'] == python['runs']
    assert compiled['runs'] and all(compiled['runs'])


def test_events_only_simulate_is_the_steppers_bit_for_bit():
    """``simulate`` events only runs the compiled automaton on the extended preset too;
    asking for progress keeps the stepper: the same summary, every bit."""
    pulses = pulse_train(4.5e-3, 4, 6.5e-3)
    compiled = simulate(PRESET, pulses, sample_period_s=None).summary()
    stepper = simulate(PRESET, pulses, sample_period_s=None, progress=lambda _: None).summary()
    assert json.dumps(compiled) == json.dumps(stepper)


def test_characterize_rows_are_the_steppers():
    widths = (0.3e-3, 2.5e-3, 8e-3)
    rows = sweep(PRESET, widths_s=widths, voltages_v=(10.0, 14.0),
                 inlet_pressures_pa=(3e5,), jobs=1)
    assert len(rows) == 2 * len(widths)
    for row in rows:
        params = PRESET.replace(supply_voltage_v=row.supply_voltage_v,
                                inlet_pressure_pa=row.inlet_pressure_pa)
        _, (report,), _ = stepper_run(params, [(0.0, row.pulse_width_s)],
                                      [row.pulse_width_s + 0.03])
        assert (row.injected_mass_kg, row.opening_delay_s, row.full_open_s, row.full_close_s) \
            == (report.injected_mass_kg, report.opening_delay_s, report.full_open_s,
                report.full_close_s)


@pytest.mark.parametrize('params', [PRESET, PRESET.replace(model='paper')],
                         ids=['extended', 'paper'])
def test_identify_pulse_times_are_the_steppers(params):
    _, (report,), _ = stepper_run(params, [(0.0, 5e-3)], [0.025]) if params.model != 'paper' \
        else (None, [_paper_report(params)], None)
    assert pulse_times(params) == report


def _paper_report(params):
    from injector_sim.model.automaton.stepper import InjectorStepper

    stepper = InjectorStepper(params)
    stepper.command_pulse(0.0, 5e-3)
    stepper.advance_to(0.025)
    return stepper.finish()[0]
