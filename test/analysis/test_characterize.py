"""Characterization: dead time falls as supply voltage rises; the tables and plot are written."""

import csv
import math
import subprocess
import sys

import pytest

from injector_sim.analysis.characterize import fit_lines, rusefi_battery_lag_table, sweep
from injector_sim.model.elements import flow
from injector_sim.model.params import InjectorParams
from injector_sim.resources import source_root

WIDTHS = [1e-3, 2e-3, 3e-3, 4e-3, 6e-3, 8e-3, 10e-3, 14e-3]


@pytest.fixture(scope='module')
def fits():
    rows = sweep(InjectorParams(), WIDTHS, [9.0, 11.0, 12.0, 13.0, 16.0], [1.5e5, 2e5])
    return fit_lines(rows)


def test_dead_time_falls_as_supply_voltage_rises(fits):
    for pressure in (1.5e5, 2e5):
        dead = [f.dead_time_s for f in fits if f.inlet_pressure_pa == pressure]
        assert len(dead) == 5
        assert all(b < a for a, b in zip(dead, dead[1:], strict=False))


def test_dead_time_rises_with_rail_pressure(fits):
    at = {(f.supply_voltage_v, f.inlet_pressure_pa): f.dead_time_s for f in fits}
    for voltage in (9.0, 12.0, 16.0):
        assert at[(voltage, 2e5)] > at[(voltage, 1.5e5)]


def test_fitted_slope_is_the_static_flow(fits):
    for f in fits:
        p = InjectorParams(inlet_pressure_pa=f.inlet_pressure_pa)
        assert f.static_flow_kg_per_s == pytest.approx(flow.static_flow_kg_per_s(p), rel=1e-6)


def test_dead_time_lies_between_opening_delay_and_full_opening(fits):
    for f in fits:
        assert f.full_open_s - f.full_close_s < f.dead_time_s < f.full_open_s


def test_rusefi_table_interpolates_and_marks_what_is_out_of_range(fits):
    table = rusefi_battery_lag_table(fits, 2e5)
    by_voltage = dict(table)
    assert math.isnan(by_voltage[8.0])
    at_12 = next(f.dead_time_s for f in fits if (f.supply_voltage_v, f.inlet_pressure_pa)
                 == (12.0, 2e5))
    assert by_voltage[12.0] == pytest.approx(at_12 * 1e3)


def test_cli_writes_tables_and_plot(tmp_path):
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'characterize', '--out', str(tmp_path),
         '--widths', '0.002,0.004,0.008,0.012', '--voltages', '10,12,14',
         '--inlet-pressures', '200000'], capture_output=True, text=True, cwd=source_root(),
        timeout=300)
    assert out.returncode == 0, out.stderr
    assert 'characterize: 12/12 pulses' in out.stderr
    names = {p.name for p in tmp_path.iterdir()}
    assert names == {'pulses.csv', 'characteristic.csv', 'rusefi_battery_lag.csv',
                     'speeduino_injector.csv', 'characteristic.png'}
    with (tmp_path / 'pulses.csv').open() as handle:
        assert len(list(csv.DictReader(handle))) == 12
    lines = (tmp_path / 'speeduino_injector.csv').read_text().splitlines()
    assert lines[1].startswith('injOpen_ms,') and lines[2] == 'brvBins_v,injBatRates_percent'


def test_cli_rejects_bad_sweeps(tmp_path):
    out = subprocess.run(
        [sys.executable, '-m', 'injector_sim', 'characterize', '--out', str(tmp_path),
         '--voltages', '12,99'], capture_output=True, text=True, cwd=source_root(), timeout=60)
    assert out.returncode == 2 and 'supply_voltage_v=99.0' in out.stderr


def test_parallel_sweep_equals_serial_in_order():
    """Worker processes share the operating points; the rows are the serial ones, in order."""
    widths, voltages, pressures = (0.002, 0.004), (10.0, 14.0), (2e5, 3e5)
    calls = []
    serial = sweep(InjectorParams(), widths, voltages, pressures, jobs=1)
    parallel = sweep(InjectorParams(), widths, voltages, pressures,
                     progress=lambda done, total: calls.append((done, total)), jobs=2)
    assert parallel == serial
    assert [(r.inlet_pressure_pa, r.supply_voltage_v) for r in serial[::2]] == [
        (2e5, 10.0), (2e5, 14.0), (3e5, 10.0), (3e5, 14.0)]
    assert calls == [(2, 8), (4, 8), (6, 8), (8, 8)]


def test_cli_writes_the_opening_detection_error(tmp_path):
    """characterize --detect-opening: the detection error over voltage x pressure, against the
    model's true instants (the detector sees a 200 kHz, 12-bit, noisy current sense)."""
    out = tmp_path / 'det'
    subprocess.run([sys.executable, '-m', 'injector_sim', 'characterize', '--quiet',
                    '--detect-opening', '--widths', '0.004,0.008', '--voltages', '10,14',
                    '--inlet-pressures', '200000', '--out', str(out)], check=True,
                   cwd=source_root(), capture_output=True)
    with (out / 'opening_detection.csv').open() as f:
        rows = list(csv.DictReader(f))
    assert [float(r['supply_voltage_v']) for r in rows] == [10.0, 14.0]
    for row in rows:
        assert abs(float(row['full_open_error_s'])) < 50e-6
        assert float(row['detected_full_open_s']) == pytest.approx(
            float(row['true_full_open_s']), abs=50e-6)
