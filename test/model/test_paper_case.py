"""The paper's case (Table 2, 5 ms at 12 V) reproduces Sec. 5 and Table 3."""

import json
import subprocess
import sys

import pytest

from injector_sim.analysis.identify import (
    MANUFACTURER_CLOSING_S,
    MANUFACTURER_OPENING_S,
    PAPER_FULL_CLOSE_S,
    PAPER_FULL_OPEN_S,
    PAPER_OPENING_DELAY_S,
    PAPER_OPENING_TIME_S,
    identify,
    pulse_times,
)
from injector_sim.model.params import InjectorParams
from injector_sim.resources import default_params_path, source_root


@pytest.fixture(scope='module')
def report():
    return pulse_times(InjectorParams())


@pytest.mark.parametrize(('name', 'paper_s'), [
    ('opening_delay_s', PAPER_OPENING_DELAY_S), ('opening_time_s', PAPER_OPENING_TIME_S),
    ('full_open_s', PAPER_FULL_OPEN_S), ('full_close_s', PAPER_FULL_CLOSE_S)])
def test_paper_times_within_one_percent(report, name, paper_s):
    assert getattr(report, name) == pytest.approx(paper_s, rel=0.01)


def test_manufacturer_times_within_three_percent(report):
    assert report.full_open_s == pytest.approx(MANUFACTURER_OPENING_S, rel=0.03)
    assert report.full_close_s == pytest.approx(MANUFACTURER_CLOSING_S, rel=0.03)


def test_full_close_is_validation_not_fit(report):
    """Closing was not fitted: it follows from spring, mass and friction with F_e cut off."""
    assert report.full_close_s == pytest.approx(PAPER_FULL_CLOSE_S, rel=0.01)
    assert report.full_close_s != pytest.approx(PAPER_FULL_CLOSE_S, rel=1e-4)


def test_config_carries_the_identified_values():
    fit = identify()
    params = InjectorParams()
    assert params.inductance_at_seat_h == pytest.approx(fit.inductance_at_seat_h, rel=1e-4)
    assert params.seat_area_m2 == pytest.approx(fit.seat_area_m2, rel=1e-4)
    assert fit.opening_delay_s == pytest.approx(PAPER_OPENING_DELAY_S, abs=1e-9)
    assert fit.opening_time_s == pytest.approx(PAPER_OPENING_TIME_S, abs=1e-9)


def test_cli_json_reproduces_the_paper():
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'simulate', '--json', '--params',
         str(default_params_path())], capture_output=True, text=True, check=True,
        cwd=source_root(), timeout=120)
    summary = json.loads(out.stdout)
    assert summary['opening_delay_s'] == pytest.approx(PAPER_OPENING_DELAY_S, rel=0.01)
    assert summary['opening_time_s'] == pytest.approx(PAPER_OPENING_TIME_S, rel=0.01)
    assert summary['full_open_s'] == pytest.approx(PAPER_FULL_OPEN_S, rel=0.01)
    assert summary['full_close_s'] == pytest.approx(PAPER_FULL_CLOSE_S, rel=0.01)
    assert summary['max_lift_m'] == pytest.approx(0.4e-3)
    assert len(summary['pulses']) == 1


def test_cli_short_pulse_reports_nulls_and_a_warning():
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'simulate', '--json', '--pulse-width', '0.001'],
        capture_output=True, text=True, check=True, cwd=source_root(), timeout=120)
    summary = json.loads(out.stdout)
    assert summary['opening_delay_s'] is None and summary['full_open_s'] is None
    assert summary['full_close_s'] is None and summary['max_lift_m'] == 0.0
    assert 'pulse too short to open' in summary['warnings']


def test_cli_train_trace_and_plot(tmp_path):
    trace, plot = tmp_path / 't.csv', tmp_path / 'p.png'
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'simulate', '--json', '--pulses', '3',
         '--period', '0.02', '--trace', str(trace), '--plot', str(plot)],
        capture_output=True, text=True, check=True, cwd=source_root(), timeout=120)
    summary = json.loads(out.stdout)
    assert len(summary['pulses']) == 3
    header = trace.read_text().splitlines()[0].split(',')
    assert header[:6] == ['t_s', 'mode', 'voltage_v', 'current_a', 'lift_m', 'velocity_m_per_s']
    assert plot.stat().st_size > 10000


@pytest.mark.parametrize('argv', [['--supply-voltage', 'nan'], ['--pulse-width', '-1'],
                                  ['--pulses', '2'], ['--params', '/nonexistent.yaml']])
def test_cli_bad_input_is_one_clear_line(argv):
    out = subprocess.run([sys.executable, '-m', 'injector_sim', 'simulate', *argv],
                         capture_output=True, text=True, cwd=source_root(), timeout=120)
    assert out.returncode == 2
    assert out.stderr.startswith('error: ') and 'Traceback' not in out.stderr
