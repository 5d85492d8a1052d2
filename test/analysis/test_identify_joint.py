"""Joint identification with priors: priors from sources, a parameter the data do not see stays
at its prior, a flat direction stays at the prior, and round trips on injectors whose truth the
fit never sees, judged on predictions at conditions the fit did not see."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from injector_sim.__main__ import main
from injector_sim.analysis.characterize import fit_lines, sweep
from injector_sim.analysis.datasheet import parse_datasheet
from injector_sim.analysis.identify import write_outputs_atomically
from injector_sim.analysis.joint_fit import identify_joint
from injector_sim.analysis.joint_predict import (
    NEED_REL,
    gradients,
    parse_conditions,
    predict_with_intervals,
)
from injector_sim.analysis.joint_report import format_joint_report, joint_output_files
from injector_sim.analysis.joint_study import (
    ROUND_TRIPS,
    UNSEEN,
    capture,
    flow_sheet,
    judge,
    summarise,
)
from injector_sim.analysis.posterior import posterior_of, read_posterior
from injector_sim.analysis.priors import (
    ASSUMED_SPREAD,
    CITED_SPREAD,
    IDENTIFIED_SPREAD,
    STANDARD_SPREAD,
    priors_of,
)
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import example_path

SHIPPED = InjectorParams()


def test_every_prior_follows_its_source():
    priors = priors_of(SHIPPED.replace(model='extended'))
    assert priors['discharge_coefficient'].spread == ASSUMED_SPREAD
    assert priors['drain_clamp_voltage_v'].spread == ASSUMED_SPREAD
    assert priors['seat_area_m2'].spread == IDENTIFIED_SPREAD
    assert priors['plunger_mass_kg'].spread == CITED_SPREAD
    assert priors['coil_temperature_coefficient_per_k'].spread == STANDARD_SPREAD
    assert priors['inductance_gradient_curvature_h_per_m3'].log is False
    for condition in ('supply_voltage_v', 'inlet_pressure_pa', 'gravity_m_per_s2'):
        assert condition not in priors
    assert priors['seat_area_m2'].value == SHIPPED.seat_area_m2


def _sheet(targets):
    return parse_datasheet({'conditions': {'supply_voltage': '12 V', 'inlet_pressure': '2 bar',
                                           'manifold_pressure': '1 bar'},
                            'targets': targets}, base=SHIPPED)


def test_a_parameter_no_datum_depends_on_stays_at_its_prior_with_its_spread():
    sheet = _sheet([{'quantity': 'coil_resistance', 'value': '3.3 ohm',
                     'tolerance': '0.01 ohm'}])
    outcome = identify_joint(SHIPPED, datasheet=sheet,
                             free=['coil_resistance', 'discharge_coefficient'])
    estimates = {e.name: e for e in outcome.analysis.estimates}
    prior = outcome.priors['discharge_coefficient']
    cd = estimates['discharge_coefficient']
    assert cd.value == pytest.approx(prior.value, rel=1e-9)
    assert cd.ci95[0] == pytest.approx(prior.ci95()[0], rel=1e-6)
    assert cd.ci95[1] == pytest.approx(prior.ci95()[1], rel=1e-6)
    determined = outcome.determined_by()
    assert determined['discharge_coefficient'][1] == 'prior'
    assert determined['coil_resistance_ohm'][1] == 'data'
    assert estimates['coil_resistance_ohm'].value == pytest.approx(3.3, rel=1e-3)


def test_along_a_flat_direction_the_estimate_stays_at_the_prior():
    # One opening delay for two parameters: only one combination is determined.
    sheet = _sheet([{'quantity': 'opening_delay', 'value': '2.4 ms', 'tolerance': '0.01 ms'}])
    outcome = identify_joint(SHIPPED, datasheet=sheet,
                             free=['inductance_at_seat_h', 'seat_area_m2'])
    sigma = np.array([outcome.priors[f.name].spread for f in outcome.fit.free])
    assert np.linalg.norm(outcome.fit.z / sigma) > 0.05     # the data did move it
    # The joint MAP moves the free and the coupled held parameters, in prior sigmas, along the
    # datum's gradient only: nothing along the directions it does not see.
    names = [f.name for f in outcome.fit.free] + outcome.coupled
    moved = np.array([outcome.priors[n].residual(float(getattr(outcome.fit.params, n)))
                      for n in names])
    _, grad = gradients(outcome.fit.params, names, outcome.priors, sheet.targets)
    direction = grad[0] * np.array([outcome.priors[n].sigma_abs for n in names])
    direction /= np.linalg.norm(direction)
    across = moved - (moved @ direction) * direction
    assert np.linalg.norm(across) < 0.05 * np.linalg.norm(moved)
    gradient = outcome.fit.jacobian[0] * sigma
    flat = np.array([-gradient[1], gradient[0]]) / np.linalg.norm(gradient)
    names, cov = outcome.covariance_u()
    picks = [names.index(f.name) for f in outcome.fit.free]
    cov_scaled = cov[np.ix_(picks, picks)] / np.outer(sigma, sigma)
    assert flat @ cov_scaled @ flat == pytest.approx(1.0, rel=1e-3)


def test_a_measured_quantity_keeps_its_measured_spread_through_held_parameters():
    # Only the coil resistance is free: the static flow is carried by held parameters (seat
    # area, discharge coefficient ...), whose spread the measured static flow conditions.
    sheet = _sheet([{'quantity': 'coil_resistance', 'value': '3.3 ohm', 'tolerance': '0.01 ohm'},
                    {'quantity': 'static_flow', 'value': '1.70 g/s', 'tolerance': '2 %'}])
    outcome = identify_joint(SHIPPED, datasheet=sheet, free=['coil_resistance'])
    posterior = posterior_of(outcome)
    flow = next(t for t in sheet.targets if t.quantity == 'static_flow_kg_per_s')
    values, grad = gradients(posterior.params, posterior.names, posterior.priors, [flow])
    relative = math.sqrt(grad[0] @ posterior.covariance @ grad[0]) / values[0]
    weight = outcome.problem.weights[0]
    assert relative <= 1.02 * 0.02 / weight
    prior_only = np.diag(np.diag(posterior.covariance))
    assert math.sqrt(grad[0] @ prior_only @ grad[0]) / values[0] > 3 * 0.02
    assert 'discharge_coefficient' in outcome.coupled


def test_the_estimate_is_the_joint_map_so_held_parameters_the_data_see_move():
    # The shipped injector flows 2.04 g/s; the sheet says 1.70 (2 %). Only the coil resistance
    # is free: the static flow is carried by held parameters (Cd, seat area ...), which the
    # joint MAP moves with their priors (wide: Cd is assumed) against the sheet's 2 %.
    sheet = _sheet([{'quantity': 'coil_resistance', 'value': '3.3 ohm', 'tolerance': '0.01 ohm'},
                    {'quantity': 'static_flow', 'value': '1.70 g/s', 'tolerance': '2 %'}])
    flow = next(t for t in sheet.targets if t.quantity == 'static_flow_kg_per_s')
    at_prior = gradients(SHIPPED, [], {}, [flow])[0][0]
    assert abs(at_prior / 1.70e-3 - 1.0) > 5 * 0.02
    outcome = identify_joint(SHIPPED, datasheet=sheet, free=['coil_resistance'])
    fitted = gradients(outcome.fit.params, [], {}, [flow])[0][0]
    assert abs(fitted / 1.70e-3 - 1.0) < 0.5 * 0.02
    assert outcome.fit.params.discharge_coefficient < SHIPPED.discharge_coefficient
    assert outcome.fit.params.coil_resistance_ohm == pytest.approx(3.3, rel=1e-3)
    assert any(n.startswith('joint MAP:') for n in outcome.notes)
    # A held parameter the flow hardly depends on stays at its prior.
    assert outcome.fit.params.spring_preload_m == pytest.approx(SHIPPED.spring_preload_m,
                                                                rel=1e-6)


def test_a_wide_bound_does_not_crash(tmp_path):
    sheet = _sheet([{'quantity': 'opening_delay', 'value': '2.4 ms', 'tolerance': '0.01 ms'}])
    outcome = identify_joint(SHIPPED, datasheet=sheet,
                             free=['inductance_at_seat_h', 'discharge_coefficient'],
                             bounds={'discharge_coefficient': (1e-300, 1.0)})
    assert outcome.determined_by()['discharge_coefficient'][1] == 'prior'
    # ... nor do its predictions, its posterior file and reading that back.
    texts, _, report = joint_output_files(outcome, tmp_path, plot=False,
                                          conditions=UNSEEN[:1])
    write_outputs_atomically(tmp_path, texts)
    posterior = read_posterior(tmp_path / 'params.yaml')
    assert posterior.params == outcome.fit.params
    assert len(report['predictions']) == 4


NEED = NEED_REL
"""A prediction not flagged as wider than the need must hold within it."""


@pytest.fixture(scope='module', params=sorted(ROUND_TRIPS))
def round_trip(request, tmp_path_factory):
    name = request.param
    truth = SHIPPED.replace(**ROUND_TRIPS[name])
    seed = sorted(ROUND_TRIPS).index(name) + 1
    folder = tmp_path_factory.mktemp(name)
    path = capture(truth, folder / 'trace.csv', seed)
    both = identify_joint(SHIPPED, traces=[path], datasheet=flow_sheet(truth, seed))
    alone = identify_joint(SHIPPED, traces=[path])
    return name, truth, both, alone, folder


def test_predictions_at_unseen_conditions_hold_within_their_intervals(round_trip):
    name, truth, both, _, _ = round_trip
    rows = judge(both, truth)
    judged = [r for r in rows if r['inside'] is not None]
    for r in rows:
        if r['inside'] is None:      # the event does not happen in the model nor in the truth
            assert r['predicted'] in (None, 0.0) and not r['true'], (name, r)
        elif not r['flag']:
            assert abs(r['error']) <= NEED, (name, r)
    assert len(judged) >= 12
    assert sum(r['inside'] for r in judged) >= math.ceil(0.95 * len(judged)), (name, rows)


def test_with_a_trace_alone_the_mass_is_not_determined(round_trip):
    name, _, _, alone, _ = round_trip
    masses = [p for p in predict_with_intervals(alone, UNSEEN[:2])
              if p.quantity == 'injected_mass_kg']
    assert masses and all(p.flag == 'not determined' for p in masses), (name, masses)
    assert 'discharge_coefficient' in alone.held


def test_the_report_and_params_file_say_what_determined_what(round_trip):
    name, _, both, _, folder = round_trip
    texts, _, report = joint_output_files(both, folder / 'out', plot=False,
                                          conditions=UNSEEN[:1])
    labels = {p['name']: p['determined_by'] for p in report['parameters']}
    assert labels['coil_resistance_ohm'] == 'data'
    assert any(h['would_determine_it'] for h in report['held_at_prior']), name
    assert 'determined by' in format_joint_report(report)
    params_path = folder / 'params.yaml'
    params_path.write_text(texts['params.yaml'])
    assert load_params_file(params_path) == both.fit.params
    assert '# Predictions' in texts['params.yaml']


@pytest.mark.slow
def test_an_extended_preset_round_trip_holds_its_intervals(tmp_path):
    """Data of an extended-model injector (rarely freed parameters moved: dL/dx(0), stroke,
    seat area, Cd, nozzle), fitted on the extended preset: about a minute."""
    base = load_params_file(example_path('valtek_type30_extended.yaml'))
    name = 'rarely_freed_moved'
    truth = base.replace(**ROUND_TRIPS[name])
    seed = sorted(ROUND_TRIPS).index(name) + 1
    path = capture(truth, tmp_path / 'trace.csv', seed)
    outcome = identify_joint(base, traces=[path], datasheet=flow_sheet(truth, seed))
    assert outcome.fit.params.model == 'extended'
    rows = judge(outcome, truth)
    summary = summarise(rows)
    assert summary['judged'] >= 12
    assert summary['inside'] >= math.ceil(0.95 * summary['judged']), rows
    for r in rows:
        if r['inside'] is not None and not r['flag']:
            assert abs(r['error']) <= NEED, r
    # The flow sheet at 12 V carries the mass to 14 V: wide, but determined.
    masses = [r for r in rows if r['quantity'] == 'injected_mass_kg'
              and r['conditions']['supply_voltage_v'] == 14.0]
    assert masses and all(r['flag'] != 'not determined' for r in masses), masses


def test_cli_fits_the_shipped_trace_and_flow_sheet_and_characterizes_with_intervals(
        tmp_path, capsys):
    out = tmp_path / 'out'
    rc = main(['identify', '--trace', str(example_path('example_trace.csv')), '--datasheet',
               str(example_path('example_flow_sheet.yaml')), '--out', str(out), '--quiet',
               '--no-plot', '--predict', '10V/4ms', '--need', '50'])
    assert rc == 0
    report = json.loads((out / 'identify.json').read_text())
    assert report['kind'] == 'joint' and report['free_chosen_by'] == 'data'
    assert [s['kind'] for s in report['sources']] == ['trace', 'datasheet']
    assert 'discharge_coefficient' in report['free']      # only the flow sheet sees it
    assert len(report['predictions']) == 4
    for prediction in report['predictions']:
        assert prediction['conditions']['supply_voltage_v'] == 10.0
        assert prediction['pulse_width_s'] == pytest.approx(4e-3)
        assert prediction['flag'] in ('', 'does not happen', 'not determined')
    assert 'determined by' in capsys.readouterr().out
    assert load_params_file(out / 'params.yaml').model == 'paper'
    # The README's workflow: the identified file, with its posterior, into characterize.
    rc = main(['characterize', '--params', str(out / 'params.yaml'), '--widths',
               '0.003,0.004,0.008,0.012', '--voltages', '12', '--inlet-pressures', '200000',
               '--out', str(tmp_path / 'char'), '--quiet', '--jobs', '1'])
    assert rc == 0
    printed = capsys.readouterr().out
    row = next(line.split() for line in printed.splitlines() if line.startswith('    12 '))
    truth = load_params_file(example_path('example_true_params.yaml'))
    lines = fit_lines(sweep(truth, [8e-3, 12e-3], [12.0], [2e5], jobs=1))
    low, high = (float(v.strip('[],')) for v in row[2:4])
    assert low < lines[0].dead_time_s * 1e3 < high, (row, lines)


def test_cli_refuses_the_detection_table_with_data(capsys):
    assert main(['identify', '--detection-table', '--trace', 'x.csv', '--quiet']) == 2
    assert 'not allowed' in capsys.readouterr().err
    assert main(['identify', '--quiet']) == 2


def test_prediction_conditions_are_read_with_units():
    points = parse_conditions('9V/2.5bar, 14 V/3ms', SHIPPED)
    assert points == [{'supply_voltage_v': 9.0, 'inlet_pressure_pa': 2.5e5},
                      {'supply_voltage_v': 14.0, 'inlet_pressure_pa': SHIPPED.inlet_pressure_pa,
                       'pulse_width_s': pytest.approx(3e-3)}]
    with pytest.raises(ValueError, match='not a voltage, a pressure or a pulse width'):
        parse_conditions('9A', SHIPPED)
    with pytest.raises(ValueError, match='not allowed'):
        parse_conditions('9V/9bar', SHIPPED)
