"""Identification from a datasheet: round trips over injectors unlike the shipped one, the
paper's numbers give the shipped values back, what the data cannot determine, bad input."""

from __future__ import annotations

import json
import math

import pytest
import yaml

from injector_sim.__main__ import main
from injector_sim.analysis.datasheet import (
    DatasheetError,
    load_datasheet,
    parse_datasheet,
    predict,
)
from injector_sim.analysis.examples import DatasheetSpec, synthesize_datasheet
from injector_sim.analysis.identify import (
    CI_Z,
    IdentificationError,
    analyse,
    fit_problem,
    free_parameters,
    identify,
    write_outputs_atomically,
)
from injector_sim.analysis.identify_report import identify_datasheet, output_files
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import default_params_path, example_path

SHIPPED = InjectorParams()

ROUND_TRIP_SETS = {
    'spring_20_percent_weaker': {
        'spring_stiffness_n_per_m': 0.8 * SHIPPED.spring_stiffness_n_per_m},
    'inductance_50_percent_more': {'inductance_at_seat_h': 1.5 * SHIPPED.inductance_at_seat_h},
    'other_coil_seat_and_plunger': {'coil_resistance_ohm': 3.3, 'seat_area_m2': 9.0e-6,
                                    'plunger_mass_kg': 5.8e-3, 'discharge_coefficient': 0.72},
}
"""Three injectors unlike the shipped one (every other value as shipped)."""

DATASHEET_TOLERANCE = {
    'coil_resistance_ohm': 0.03, 'inductance_at_seat_h': 0.08, 'seat_area_m2': 0.08,
    'spring_stiffness_n_per_m': 0.12, 'plunger_mass_kg': 0.12, 'discharge_coefficient': 0.05}
"""Stated accuracy (relative) of each parameter identified from a datasheet like SPEC: coil
resistance +-0.05 ohm, 6 opening delays or dead times (3 voltages x 2 rail pressures)
+-0.03 ms, full open and full close +-0.05 ms, static flow and masses per pulse +-2 %, every
value with noise of 0.3 tolerance (rms) and rounded to 3 digits. About 3 sigma of the spread
over noise draws (largest errors over 9 draws: 1.0, 4.7, 4.6, 7.2, 7.7, 2.2 %)."""

SPEC = DatasheetSpec(voltages_v=(10.0, 12.0, 14.0), inlet_pressures_pa=(1.5e5, 2.5e5),
                     timing_quantity='opening_delay', mass_widths_s=(6e-3, 9e-3))


@pytest.fixture(scope='module', params=sorted(ROUND_TRIP_SETS))
def round_trip(request, tmp_path_factory):
    name = request.param
    truth = SHIPPED.replace(**ROUND_TRIP_SETS[name])
    seed = sorted(ROUND_TRIP_SETS).index(name) + 1
    spec = SPEC if name != 'other_coil_seat_and_plunger' else DatasheetSpec(
        voltages_v=(10.0, 12.0, 14.0), inlet_pressures_pa=(1.5e5, 2.5e5),
        timing_quantity='dead_time', mass_widths_s=(6e-3,))
    document = synthesize_datasheet(truth, spec, seed=seed, name=name)
    path = tmp_path_factory.mktemp(name) / f'{name}.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    outcome = identify_datasheet(path, SHIPPED, starts=2, seed=seed, max_nfev=30)
    out_dir = path.parent / 'out'
    texts, figures, report = output_files(outcome, out_dir, plot=False)
    write_outputs_atomically(out_dir, texts, figures)
    return name, truth, outcome, out_dir, report


def test_round_trip_recovers_each_parameter_within_its_stated_tolerance(round_trip):
    name, truth, outcome, _, _ = round_trip
    assert [e.name for e in outcome.analysis.estimates] == list(DATASHEET_TOLERANCE)
    for estimate in outcome.analysis.estimates:
        true_value = getattr(truth, estimate.name)
        error = estimate.value / true_value - 1.0
        assert abs(error) <= DATASHEET_TOLERANCE[estimate.name], (name, estimate.name, error)
        # and the reported 95 % interval holds the truth
        assert estimate.ci95[0] <= true_value <= estimate.ci95[1], (name, estimate)


def test_identified_params_file_reproduces_the_datasheet(round_trip):
    _, _, outcome, out_dir, report = round_trip
    loaded = load_params_file(out_dir / 'params.yaml')
    assert loaded == outcome.fit.params
    for target in outcome.problem.targets:
        value, _ = predict(loaded, target, outcome.problem.cache)
        assert abs(value - target.value) <= 2.0 * target.tolerance, target.label
    saved = json.loads((out_dir / 'identify.json').read_text())
    assert saved['free'] == report['free']
    assert {row['quantity'] for row in saved['targets']} >= {'coil_resistance_ohm', 'full_open'}


def test_paper_numbers_give_the_shipped_values_back():
    """Table 1 resistance, Sec. 5 opening delay, Table 3 full open and close, from a start far
    from the shipped values."""
    start = SHIPPED.replace(inductance_at_seat_h=7e-3, seat_area_m2=15e-6)
    outcome = identify_datasheet(example_path('paper_table3.yaml'), start, starts=2)
    fitted = outcome.fit.params
    shipped = load_params_file(default_params_path())
    for name in ('inductance_at_seat_h', 'seat_area_m2'):
        assert getattr(fitted, name) == pytest.approx(getattr(shipped, name), rel=1e-4)
        assert getattr(fitted, name) == pytest.approx(getattr(SHIPPED, name), rel=1e-4)
    paper = identify()
    assert fitted.inductance_at_seat_h == pytest.approx(paper.inductance_at_seat_h, rel=1e-6)
    assert fitted.seat_area_m2 == pytest.approx(paper.seat_area_m2, rel=1e-6)
    assert all(e.verdict == 'determined' for e in outcome.analysis.estimates)
    # full close is not fitted: L(0) and the seat area do not change it
    close = next(r for r in outcome.problem.rows(fitted) if r['quantity'] == 'full_close')
    assert close['fitted'] == pytest.approx(2.137e-3, abs=1e-6)


def test_one_number_for_two_parameters_is_reported_as_a_flat_direction():
    sheet = parse_datasheet({'conditions': {'supply_voltage': '12 V'}, 'targets': [
        {'quantity': 'full_open', 'value': '3.47 ms', 'tolerance': '0.01 ms'}]})
    from injector_sim.analysis.datasheet import DatasheetProblem

    problem = DatasheetProblem(sheet)
    free = free_parameters(SHIPPED, ['inductance_at_seat_h', 'seat_area_m2'])
    result = fit_problem(problem, SHIPPED, free, starts=1)
    analysis = analyse(result, problem.scale_mode)
    assert [e.verdict for e in analysis.estimates] == ['not determined'] * 2
    (flat,) = analysis.flat_directions
    assert math.isinf(flat.sigma_rel)
    assert set(flat.components) == {'inductance_at_seat_h', 'seat_area_m2'}
    # along it L(0) and the seat area trade against each other
    assert flat.components['inductance_at_seat_h'] * flat.components['seat_area_m2'] < 0


def test_cli_end_to_end_on_the_paper_datasheet(tmp_path, capsys):
    out = tmp_path / 'paper'
    rc = main(['identify', '--datasheet', str(example_path('paper_table3.yaml')), '--out',
               str(out), '--starts', '1', '--quiet'])
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ['fit.png', 'identify.json', 'params.yaml']
    assert load_params_file(out / 'params.yaml').inductance_at_seat_h == pytest.approx(
        SHIPPED.inductance_at_seat_h, rel=1e-4)
    printed = capsys.readouterr().out
    assert 'inductance_at_seat_h' in printed and '95 % interval' in printed
    report = json.loads((out / 'identify.json').read_text())
    assert report['kind'] == 'datasheet' and report['free'] == ['inductance_at_seat_h',
                                                                'seat_area_m2']


# --- bad input ---------------------------------------------------------------------------------
def _sheet(*targets, **extra):
    return {'conditions': {'supply_voltage': '12 V'}, 'targets': list(targets), **extra}


@pytest.mark.parametrize(('target', 'message'), [
    ({'quantity': 'coil_resistance', 'value': '3000 ohm'},
     r'coil_resistance\): value = 3000 ohm is outside what an injector can have.*3 ohm would be '
     r'plausible: is the unit off by a factor of 1000'),
    ({'quantity': 'opening_delay', 'value': '2.17 mA'},
     r"unit 'mA' is a current, expected a time"),
    ({'quantity': 'opening_delay', 'value': 2.17}, r"has no unit; write e.g. '2.17 s'"),
    ({'quantity': 'opening_delay', 'value': '2170 ms'},
     r'2170 ms is outside what an injector can have'),
    ({'quantity': 'openning_delay', 'value': '2 ms'}, r"unknown quantity 'openning_delay'"),
    ({'quantity': 'full_open', 'value': '3 ms', 'at': {'supply_voltage': '12 kV'}},
     r'supply_voltage = 1.2e\+04 V is outside'),
    ({'quantity': 'full_open', 'value': '3 ms', 'tolerance': '0 ms'}, r'tolerance must be > 0'),
])
def test_bad_targets_are_refused_with_a_clear_message(target, message):
    with pytest.raises(DatasheetError, match=message):
        parse_datasheet(_sheet(target))


def test_a_datasheet_without_targets_is_refused(tmp_path):
    path = tmp_path / 'empty.yaml'
    path.write_text('injector: nothing\ntargets: []\n')
    with pytest.raises(DatasheetError, match='no targets.*nothing to identify from'):
        load_datasheet(path)
    path.write_text('targets: [\n')
    with pytest.raises(DatasheetError, match='is not valid YAML'):
        load_datasheet(path)


def test_data_that_cannot_determine_anything_are_refused():
    # closing is spring-driven: neither L(0) nor the seat area changes it
    sheet = parse_datasheet(_sheet({'quantity': 'full_close', 'value': '2.2 ms'}))
    with pytest.raises(IdentificationError, match='cannot determine anything: no datum depends '
                                                  'on inductance_at_seat_h, seat_area_m2'):
        identify_datasheet(sheet, SHIPPED, free=['inductance_at_seat_h', 'seat_area_m2'])


def test_a_chosen_free_parameter_no_datum_depends_on_is_refused():
    sheet = parse_datasheet(_sheet({'quantity': 'opening_delay', 'value': '2.2 ms'}))
    with pytest.raises(IdentificationError, match='cannot determine discharge_coefficient: no '
                                                  'datum depends on it'):
        identify_datasheet(sheet, SHIPPED, free=['inductance_at_seat_h',
                                                 'discharge_coefficient'])


def test_default_free_set_drops_what_the_data_do_not_touch():
    sheet = parse_datasheet(_sheet({'quantity': 'opening_delay', 'value': '2.3 ms'},
                                   {'quantity': 'full_open', 'value': '3.6 ms'}))
    outcome = identify_datasheet(sheet, SHIPPED, starts=1, max_nfev=10)
    assert 'discharge_coefficient' in outcome.dropped
    assert 'discharge_coefficient' not in [f.name for f in outcome.fit.free]


def test_unknown_free_parameter_is_refused_with_a_suggestion():
    with pytest.raises(IdentificationError, match="unknown parameter 'spring_stifness'.*did you "
                                                  "mean 'spring_stiffness_n_per_m'"):
        free_parameters(SHIPPED, ['spring_stifness'])


def test_cli_error_exits_2_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / 'bad.yaml'
    path.write_text(yaml.safe_dump(_sheet({'quantity': 'coil_resistance', 'value': '3000 ohm'})))
    out = tmp_path / 'out'
    assert main(['identify', '--datasheet', str(path), '--out', str(out), '--quiet']) == 2
    assert 'error: ' in capsys.readouterr().err
    assert not out.exists()


def test_outputs_are_all_or_nothing(tmp_path):
    out = tmp_path / 'out'
    out.mkdir()
    (out / 'params.yaml').write_text('old\n')

    def failing_plot(path):
        path.write_bytes(b'half a png')
        raise RuntimeError('plot failed')

    with pytest.raises(RuntimeError, match='plot failed'):
        write_outputs_atomically(out, {'params.yaml': 'new\n', 'identify.json': '{}'},
                                 {'fit.png': failing_plot})
    assert sorted(p.name for p in out.iterdir()) == ['params.yaml']
    assert (out / 'params.yaml').read_text() == 'old\n'


def test_wide_interval_of_a_log_parameter_is_its_bounds_not_an_overflow():
    """Regression: a half-width beyond exp's range raised OverflowError (math range error)
    instead of reporting the parameter as not determined."""
    import numpy as np

    from injector_sim.analysis.identify import FitResult

    free = free_parameters(SHIPPED, ['inductance_at_seat_h', 'seat_area_m2'],
                           bounds={'seat_area_m2': (1e-9, 1e-3)})
    assert free[1].log
    jacobian = np.array([[1.0, 0.0], [0.0, 1e-9], [0.0, 0.0]])
    z = np.array([f.to_z(getattr(SHIPPED, f.name)) for f in free])
    result = FitResult(SHIPPED, SHIPPED, free, z, np.ones(3), jacobian, 3.0, [], 0, 0.0)
    analysis = analyse(result)
    wide = analysis.estimates[1]
    assert math.isfinite(wide.sigma_rel) and _exp_overflows(CI_Z * wide.sigma_rel)
    assert wide.ci95 == (free[1].lower, free[1].upper)
    assert wide.verdict.startswith('not determined')


def _exp_overflows(argument: float) -> bool:
    try:
        math.exp(argument)
    except OverflowError:
        return True
    return False
