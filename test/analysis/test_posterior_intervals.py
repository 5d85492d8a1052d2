"""The posterior a joint fit writes next to its params file: read back exactly, refused when it is
not of that params file; the predictions plot; ``characterize --params`` with intervals."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from injector_sim.__main__ import main
from injector_sim.analysis.characterize_intervals import (
    characterize_with_intervals,
    moving_parameters,
)
from injector_sim.analysis.datasheet import Target, parse_datasheet
from injector_sim.analysis.identify import CI_Z, write_outputs_atomically
from injector_sim.analysis.joint_fit import identify_joint
from injector_sim.analysis.joint_predict import gradients, predict_with_intervals, sigma_of
from injector_sim.analysis.joint_report import joint_output_files
from injector_sim.analysis.posterior import (
    HEADER_PREFIX,
    POSTERIOR_FILE,
    posterior_of,
    read_posterior,
)
from injector_sim.errors import InputError
from injector_sim.model.params import InjectorParams, load_params_file, render_params_file

SHIPPED = InjectorParams()
CONDITIONS = [{'supply_voltage_v': 10.0, 'inlet_pressure_pa': 2e5},
              {'supply_voltage_v': 14.0, 'inlet_pressure_pa': 2.5e5}]


@pytest.fixture(scope='module')
def fitted(tmp_path_factory):
    """A joint fit of a small datasheet (the free set chosen by the data), written with its
    plots."""
    sheet = parse_datasheet({
        'conditions': {'supply_voltage': '12 V', 'inlet_pressure': '2 bar',
                       'manifold_pressure': '1 bar'},
        'targets': [
            {'quantity': 'coil_resistance', 'value': '3.3 ohm', 'tolerance': '0.03 ohm'},
            {'quantity': 'opening_delay', 'tolerance': '0.03 ms', 'points': [
                {'value': '2.3 ms'}, {'value': '1.85 ms', 'at': {'supply_voltage': '14 V'}}]},
            {'quantity': 'static_flow', 'value': '1.7 g/s', 'tolerance': '2 %'},
            {'quantity': 'injected_mass', 'value': '3.3 mg', 'tolerance': '2 %',
             'at': {'pulse_width': '4 ms'}}]}, base=SHIPPED)
    outcome = identify_joint(SHIPPED, datasheet=sheet)
    out = tmp_path_factory.mktemp('fitted')
    texts, figures, _ = joint_output_files(outcome, out, conditions=CONDITIONS)
    write_outputs_atomically(out, texts, figures)
    return outcome, out


def test_the_posterior_reads_back_exactly_and_predicts_what_the_fit_predicted(fitted):
    outcome, out = fitted
    assert f'{HEADER_PREFIX}{POSTERIOR_FILE}' in (out / 'params.yaml').read_text()
    posterior = read_posterior(out / 'params.yaml')
    written = posterior_of(outcome)
    assert posterior.params == outcome.fit.params
    assert posterior.names == written.names
    assert np.array_equal(posterior.covariance, written.covariance)
    assert posterior.priors == written.priors
    assert posterior.free == [f.name for f in outcome.fit.free]
    assert predict_with_intervals(posterior, CONDITIONS) == \
        predict_with_intervals(outcome, CONDITIONS)
    # A held parameter keeps exactly its prior's spread.
    held = next(n for n in outcome.held if n not in outcome.coupled)
    assert posterior.sigma(held) == pytest.approx(outcome.priors[held].sigma_abs, rel=1e-12)


def test_the_params_file_header_says_what_the_data_determined(fitted):
    outcome, out = fitted
    header = [line for line in (out / 'params.yaml').read_text().splitlines()
              if line.startswith('#')]
    by_data = next(line for line in header if line.startswith('# Determined by the data:'))
    assert 'coil_resistance_ohm' in by_data
    held = ' '.join(line for line in header if line.startswith('# Held'))
    assert 'plunger_mass_kg' in held or 'plunger_mass_kg' in by_data
    assert "'" not in held
    assert sum(line.startswith('#   opening_delay_s at') for line in header) == 2


def test_a_posterior_that_is_not_of_its_params_file_is_refused(fitted, tmp_path):
    _, out = fitted
    text = (out / 'params.yaml').read_text()
    edited = tmp_path / 'params.yaml'
    name = 'coil_resistance_ohm'
    value = load_params_file(out / 'params.yaml').coil_resistance_ohm
    edited.write_text(text.replace(f'{name}: {value!r}', f'{name}: {value * 1.01!r}'))
    with pytest.raises(InputError, match=f'{POSTERIOR_FILE}, which is not in'):
        read_posterior(edited)
    (tmp_path / POSTERIOR_FILE).write_text((out / POSTERIOR_FILE).read_text())
    with pytest.raises(InputError, match='not of this params file'):
        read_posterior(edited)
    (tmp_path / POSTERIOR_FILE).write_text('{"format": "something else"}')
    with pytest.raises(InputError, match='not a posterior file'):
        read_posterior(edited)
    plain = tmp_path / 'plain.yaml'
    plain.write_text(render_params_file(SHIPPED))
    assert read_posterior(plain) is None


def test_the_predictions_plot_is_written(fitted):
    import matplotlib.image

    _, out = fitted
    image = matplotlib.image.imread(out / 'predictions.png')
    assert image.shape[0] > 400 and image.shape[1] > 600
    assert np.mean(image[..., :3] < 0.9) > 0.02          # drawn on, not a blank canvas


def test_characterize_intervals_carry_the_posterior(fitted):
    outcome, out = fitted
    posterior = read_posterior(out / 'params.yaml')
    voltages, pressures = [10.0, 14.0], [2e5]
    widths = [2.5e-3, 3e-3, 4e-3, 5e-3, 6e-3, 8e-3, 10e-3, 12e-3]
    tables = characterize_with_intervals(posterior, widths, voltages, pressures, jobs=1)
    names = moving_parameters(posterior, voltages, pressures)
    assert 'coil_resistance_ohm' in names and 'pwm_hold_duty' not in names  # collapse driver
    assert len(tables.lines) == 2
    # The static flow through the held-open pulses: the identify prediction's own interval.
    flow = tables.lines[0].static_flow_kg_per_s
    target = Target('static_flow_kg_per_s', 'line', 0.0, 0.0, 'kg/s', 'g/s',
                    (('inlet_pressure_pa', 2e5), ('supply_voltage_v', 10.0)))
    value, grad = gradients(posterior.params, posterior.names, posterior.priors, [target])
    assert flow.value == pytest.approx(value[0], rel=2e-3)
    assert flow.sigma == pytest.approx(sigma_of(grad[0], posterior.covariance), rel=0.05)
    for line in tables.lines:
        dead = line.dead_time_s
        assert dead.ci95[0] < dead.value < dead.ci95[1]
        assert dead.ci95[1] - dead.value == pytest.approx(CI_Z * dead.sigma)
    small = [p for p in tables.pulses if not p.on_the_line]
    assert small and all(p.pulse_width_s < 8e-3 for p in small)
    assert {p.injected_mass_kg.flag for p in small} <= {
        '', 'wider than the need', 'not determined', 'does not happen'}
    lax = characterize_with_intervals(posterior, widths, voltages, pressures, jobs=1,
                                      need_rel=10.0)
    assert all(line.dead_time_s.flag == '' for line in lax.lines)


def test_characterize_cli_prints_and_writes_the_tables_with_intervals(fitted, tmp_path, capsys):
    _, out = fitted
    rc = main(['characterize', '--params', str(out / 'params.yaml'), '--widths',
               '0.003,0.004,0.006,0.008,0.012', '--voltages', '10,14', '--inlet-pressures',
               '200000', '--out', str(tmp_path), '--quiet', '--need', '2', '--jobs', '1'])
    assert rc == 0
    printed = capsys.readouterr().out
    assert 'dead time and static flow at 2 bar abs, 95 % intervals' in printed
    assert 'need of 2 %' in printed
    rows = (tmp_path / 'dead_time_intervals.csv').read_text().splitlines()
    assert rows[0].startswith('supply_voltage_v,inlet_pressure_pa,dead_time_s,dead_time_lo95_s')
    assert len(rows) == 3
    for row in rows[1:]:
        cells = row.split(',')
        assert float(cells[3]) < float(cells[2]) < float(cells[4])
    assert (tmp_path / 'small_pulse_intervals.csv').is_file()
    assert (tmp_path / 'intervals.png').stat().st_size > 10_000
    plain = tmp_path / 'plain.yaml'
    plain.write_text(render_params_file(SHIPPED))
    assert main(['characterize', '--params', str(plain), '--need', '2', '--voltages', '12',
                 '--inlet-pressures', '200000', '--out', str(tmp_path / 'p'), '--quiet']) == 2
    assert 'carries no posterior' in capsys.readouterr().err


def test_the_posterior_file_is_plain_json_with_one_row_per_parameter(fitted):
    _, out = fitted
    document = json.loads((out / POSTERIOR_FILE).read_text())
    rows = document['parameters']
    assert len(document['covariance']) == len(rows)
    assert all(len(r) == len(rows) for r in document['covariance'])
    cov = np.array(document['covariance'])
    assert np.allclose(cov, cov.T) and np.all(np.diag(cov) > 0.0)
    assert all(math.isfinite(r['estimate']) for r in rows)
