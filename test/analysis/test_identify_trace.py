"""Identification from measured coil traces: round trips over injectors unlike the shipped one
(noise, 12-bit ADCs, 100 kHz to 1 MHz), the shipped example, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from injector_sim.analysis.examples import (
    EXAMPLE_CHANGES,
    BenchPulse,
    synthesize_trace,
    trace_csv_text,
)
from injector_sim.analysis.identify import write_outputs_atomically
from injector_sim.analysis.identify_report import identify_traces, output_files
from injector_sim.analysis.trace_csv import TraceError, read_trace_csv
from injector_sim.analysis.trace_fit import TraceProblem
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import example_path

SHIPPED = InjectorParams()

ROUND_TRIP_SETS = {
    'spring_20_percent_weaker': ({'spring_stiffness_n_per_m': 0.8 * 832.83}, 100e3, False),
    'inductance_50_percent_more': ({'inductance_at_seat_h': 1.5 * 10.392e-3}, 1e6, True),
    'other_coil_seat_and_plunger': ({'coil_resistance_ohm': 3.3, 'seat_area_m2': 9.0e-6,
                                     'plunger_mass_kg': 5.8e-3}, 200e3, False),
}
"""name -> (changes to the shipped parameters, sample rate, with a lift channel)."""

TRACE_TOLERANCE = {
    'coil_resistance_ohm': 0.005, 'inductance_at_seat_h': 0.005, 'seat_area_m2': 0.03,
    'spring_stiffness_n_per_m': 0.08, 'plunger_mass_kg': 0.08}
"""Stated accuracy (relative) of each parameter identified from two 8 ms pulses (12 V at 2 bar,
14 V at 3 bar rail, 1 bar manifold), current 5 mA rms noise and lift 1.5 um rms where
recorded, 12-bit ADCs (0-5 A, 0-20 V, 0-0.5 mm), 100 kHz to 1 MHz. About 3 sigma of the spread
over noise draws, with the edge-timing bias (+-half a sample) included."""

PULSES = (BenchPulse(1.0137e-3, 8e-3, {'supply_voltage_v': 12.0, 'inlet_pressure_pa': 2e5}),
          BenchPulse(15.0291e-3, 8e-3, {'supply_voltage_v': 14.0, 'inlet_pressure_pa': 3e5}))


def _write(path, columns, comments=('manifold_pressure: 1 bar',)):
    path.write_text(trace_csv_text(columns, comments))
    return path


@pytest.fixture(scope='module', params=sorted(ROUND_TRIP_SETS))
def round_trip(request, tmp_path_factory):
    name = request.param
    changes, rate, with_lift = ROUND_TRIP_SETS[name]
    truth = SHIPPED.replace(**changes)
    seed = sorted(ROUND_TRIP_SETS).index(name) + 1
    channels = ('voltage_v', 'current_a', 'inlet_pressure_pa') + (('lift_m',) if with_lift
                                                                   else ())
    columns = synthesize_trace(truth, PULSES, sample_rate_hz=rate, channels=channels, seed=seed,
                               t_end_s=26e-3)
    folder = tmp_path_factory.mktemp(name)
    path = _write(folder / f'{name}.csv', columns)
    outcome = identify_traces([path], SHIPPED, starts=1, seed=seed, max_nfev=30)
    texts, figures, report = output_files(outcome, folder / 'out', plot=False)
    write_outputs_atomically(folder / 'out', texts, figures)
    return name, truth, outcome, folder / 'out', report


def test_round_trip_recovers_each_parameter_within_its_stated_tolerance(round_trip):
    name, truth, outcome, _, _ = round_trip
    assert [e.name for e in outcome.analysis.estimates] == list(TRACE_TOLERANCE)
    for estimate in outcome.analysis.estimates:
        error = estimate.value / getattr(truth, estimate.name) - 1.0
        assert abs(error) <= TRACE_TOLERANCE[estimate.name], (name, estimate.name, error)
        assert estimate.verdict == 'determined', (name, estimate)


def test_identified_params_file_reproduces_the_trace(round_trip):
    name, _, outcome, out_dir, report = round_trip
    loaded = load_params_file(out_dir / 'params.yaml')
    problem = TraceProblem(outcome.problem.traces, SHIPPED)
    residuals = problem.residuals(loaded)
    assert float(residuals @ residuals) / residuals.size < 1.3, name
    for row in problem.rows(loaded):
        assert row['current_rms_residual_a'] < 1.2 * row['current_noise_a'], row
        # the kink detected in the measured current is where the identified model opens
        assert abs(row['detected_full_open_s'] - row['model_full_open_s']) < 60e-6, row
        if 'lift_rms_residual_m' in row:
            assert row['lift_rms_residual_m'] < 1.3 * row['lift_noise_m'], row
    assert len(report['targets']) == 2


def test_shipped_example_trace_gives_the_example_injector():
    outcome = identify_traces([example_path('example_trace.csv')], SHIPPED, starts=1,
                              max_nfev=30)
    for estimate in outcome.analysis.estimates:
        error = estimate.value / EXAMPLE_CHANGES[estimate.name] - 1.0
        assert abs(error) <= TRACE_TOLERANCE[estimate.name], (estimate.name, error)


# --- bad input ---------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def good_columns():
    return synthesize_trace(SHIPPED, PULSES[:1], sample_rate_hz=100e3, seed=7,
                            channels=('voltage_v', 'current_a'), t_end_s=12e-3)


def _csv(tmp_path, header, rows, name='bad.csv'):
    path = tmp_path / name
    path.write_text(header + '\n' + '\n'.join(','.join(f'{v:.9g}' for v in row)
                                              for row in rows) + '\n')
    return path


def _rows(columns, *names, scale=None):
    scale = scale or {}
    return np.column_stack([columns[n] * scale.get(n, 1.0) for n in names])


def test_missing_column(tmp_path, good_columns):
    path = _csv(tmp_path, 'time_s,voltage_v', _rows(good_columns, 't_s', 'voltage_v'))
    with pytest.raises(TraceError, match='missing column current; found: time_s, voltage_v'):
        read_trace_csv(path)


def test_non_monotonic_time(tmp_path, good_columns):
    rows = _rows(good_columns, 't_s', 'voltage_v', 'current_a')
    rows[50, 0] = rows[48, 0]
    path = _csv(tmp_path, 'time_s,voltage_v,current_a', rows)
    with pytest.raises(TraceError, match='time is not increasing at data row 51'):
        read_trace_csv(path)


def test_current_in_milliamperes_labelled_amperes(tmp_path, good_columns):
    rows = _rows(good_columns, 't_s', 'voltage_v', 'current_a', scale={'current_a': 1e3})
    path = _csv(tmp_path, 'time_s,voltage_v,current_a', rows)
    with pytest.raises(TraceError, match=r"column 'current_a': peak current = 3\d{3} A is "
                                         r'outside what an injector can have.*off by a factor '
                                         r'of 1000.*current_ma'):
        read_trace_csv(path)
    # named for what it is, it is read
    path = _csv(tmp_path, 'time_s,voltage_v,current_ma', rows, 'ok.csv')
    trace = read_trace_csv(path)
    assert trace.current_a.max() == pytest.approx(good_columns['current_a'].max())


def test_time_in_milliseconds_labelled_seconds(tmp_path, good_columns):
    rows = _rows(good_columns, 't_s', 'voltage_v', 'current_a', scale={'t_s': 1e3})
    path = _csv(tmp_path, 'time_s,voltage_v,current_a', rows)
    with pytest.raises(TraceError, match=r'sample rate 100 Hz is below 100 kHz.*if the time '
                                         r'column is in ms.*time_ms'):
        read_trace_csv(path)


def test_voltage_never_switches_on(tmp_path, good_columns):
    rows = _rows(good_columns, 't_s', 'voltage_v', 'current_a')
    rows[:, 1] = 0.2  # a floating voltage input, never the supply
    path = _csv(tmp_path, 'time_s,voltage_v,current_a', rows)
    with pytest.raises(TraceError, match='the voltage never switches on: no pulse'):
        identify_traces([path], SHIPPED)


def test_lift_in_millimetres_labelled_metres(tmp_path):
    columns = synthesize_trace(SHIPPED, PULSES[:1], sample_rate_hz=100e3, seed=3,
                               channels=('voltage_v', 'current_a', 'lift_m'), t_end_s=12e-3)
    rows = _rows(columns, 't_s', 'voltage_v', 'current_a', 'lift_m', scale={'lift_m': 1e3})
    path = _csv(tmp_path, 't_s,u [V],i [A],lift_m', rows)
    with pytest.raises(TraceError, match=r"column 'lift_m': peak lift = 40\d\.\d mm is "
                                         r'outside.*0\.40\d* mm would be plausible.*lift_mm'):
        read_trace_csv(path)


def test_pulses_too_close_to_start_from_rest(tmp_path):
    pulses = (BenchPulse(1e-3, 6e-3, {'supply_voltage_v': 12.0}),
              BenchPulse(8e-3, 6e-3, {'supply_voltage_v': 12.0}))
    columns = synthesize_trace(SHIPPED, pulses, sample_rate_hz=100e3, seed=3, t_end_s=20e-3)
    path = _write(tmp_path / 'close.csv', columns)
    with pytest.raises(TraceError, match=r'pulse 2 starts 1 ms after pulse 1 ends, but the '
                                         r'plunger takes about 2.14 ms to close'):
        identify_traces([path], SHIPPED)


def test_header_missing_or_garbled(tmp_path, good_columns):
    rows = _rows(good_columns, 't_s', 'voltage_v', 'current_a')
    path = tmp_path / 'noheader.csv'
    path.write_text('\n'.join(','.join(f'{v:.9g}' for v in row) for row in rows[:100]))
    with pytest.raises(TraceError, match='the first row holds numbers, not column names'):
        read_trace_csv(path)
    path = _csv(tmp_path, 'time_s,voltage_v,current_a', rows)
    text = path.read_text().splitlines()
    cells = text[10].split(',')
    text[10] = ','.join([*cells[:2], 'n/a'])
    path.write_text('\n'.join(text))
    with pytest.raises(TraceError, match=r"data row 10, column 'current_a': 'n/a' is not a "
                                         r'number'):
        read_trace_csv(path)
    path.write_text('time_s,voltage_v,current_mV\n1,2,3\n')
    with pytest.raises(TraceError, match=r"column 'current_mV': unit 'mV' is a voltage, "
                                         r'expected a current'):
        read_trace_csv(path)


def test_a_supply_voltage_between_adc_levels_is_not_rounded_to_one(tmp_path):
    # 14 V lies halfway between two levels of the 12-bit 0-20 V channel: a median of the pulse's
    # readings lands on a level, half a step (2.4 mV) off; the mean does not.
    step_v = 20.0 / 4095
    assert abs(14.0 / step_v % 1.0 - 0.5) < 0.01
    columns = synthesize_trace(SHIPPED, PULSES, sample_rate_hz=200e3, seed=3,
                               channels=('voltage_v', 'current_a', 'inlet_pressure_pa'))
    trace = read_trace_csv(_write(tmp_path / 'trace.csv', columns), base=SHIPPED)
    measured = TraceProblem([trace], SHIPPED).segments[1].conditions
    assert measured['supply_voltage_v'] == pytest.approx(14.0, abs=0.25 * step_v)
    assert measured['inlet_pressure_pa'] == pytest.approx(3e5, rel=1e-3)
