"""Opening detection from the coil current against the model's true instants."""

from __future__ import annotations

import numpy as np
import pytest

from injector_sim.analysis.detection import (
    detect_opening,
    detection_error_table,
    format_detection_table,
    pulse_edges,
    quantize,
)
from injector_sim.model.automaton.stepper import InjectorStepper
from injector_sim.model.params import InjectorParams, load_params_file
from injector_sim.resources import example_path

VOLTAGES = (9.0, 12.0, 16.0)
PRESSURES = (1.5e5, 3e5)


@pytest.fixture(scope='module')
def noisy_rows():
    """1 MHz, 5 mA rms, 12-bit ADC over 0-5 A, two noise draws per point."""
    return detection_error_table(InjectorParams(), VOLTAGES, PRESSURES, realisations=2, seed=3)


def test_full_open_detected_within_40_us_over_voltage_and_pressure(noisy_rows):
    """Measured over the 5 x 4 grid with 10 draws: mean within +-8 us, worst 30 us."""
    assert len(noisy_rows) == len(VOLTAGES) * len(PRESSURES)
    for row in noisy_rows:
        assert row.true_full_open_s is not None
        assert abs(row.full_open_error_s) <= 15e-6, row
        assert row.full_open_error_spread_s <= 40e-6, row


def test_motion_start_within_a_quarter_millisecond_early_to_half_late(noisy_rows):
    """Measured over the 4 x 3 grid with 6 draws: single draws -226 to +428 us, rms 111 us."""
    for row in noisy_rows:
        assert -250e-6 <= row.motion_error_s <= 450e-6, row


def test_clean_100_khz_current(noisy_rows):
    rows = detection_error_table(InjectorParams(), VOLTAGES, (2e5,), sample_rate_hz=100e3,
                                 noise_a=0.0)
    for row in rows:
        assert abs(row.full_open_error_s) <= 15e-6, row
        assert abs(row.motion_error_s) <= 100e-6, row
    table = format_detection_table(noisy_rows + rows)
    assert table.count('\n') == len(noisy_rows) + len(rows) + 1


def _pulse(params, start=1e-3, width=8e-3, rate=1e6, seed=0):
    t = np.arange(0.0, start + width + 2e-3, 1.0 / rate)
    stepper = InjectorStepper(params)
    stepper.command_pulse(start, width)
    samples = stepper.sample(t)
    (report,) = stepper.finish()
    rng = np.random.default_rng(seed)
    current = quantize(np.array([s.current_a for s in samples]) + rng.normal(0, 5e-3, t.size),
                       5.0)
    voltage = quantize(np.array([s.voltage_v for s in samples]) + rng.normal(0, 0.02, t.size),
                       20.0)
    return t, current, voltage, report


def test_pulse_from_the_voltage_or_from_the_current_alone():
    t, current, voltage, report = _pulse(InjectorParams())
    ((start, end),) = pulse_edges(t, voltage)
    assert start == pytest.approx(1e-3, abs=1e-6) and end == pytest.approx(9e-3, abs=1e-6)
    with_voltage = detect_opening(t, current, voltage)
    current_only = detect_opening(t, current)
    assert with_voltage.full_open_s == pytest.approx(report.full_open_s, abs=20e-6)
    # the start inferred from the current is a few us off, and the instant with it
    assert current_only.pulse_start_s == pytest.approx(1e-3, abs=20e-6)
    assert (current_only.pulse_start_s + current_only.full_open_s
            == pytest.approx(1e-3 + report.full_open_s, abs=20e-6))


def test_no_opening_no_detection():
    t, current, voltage, report = _pulse(InjectorParams(), width=1.5e-3)  # closes before moving
    assert report.opening_delay_s is None
    found = detect_opening(t, current, voltage)
    assert found.full_open_s is None and found.motion_start_s is None
    assert detect_opening(t, np.zeros_like(t)) is None


@pytest.fixture(scope='module')
def extended_rows():
    """The extended preset (eddy currents, bounce, face-pressure seat force), 5 ms pulses."""
    return detection_error_table(load_params_file(example_path('valtek_type30_extended.yaml')),
                                 (12.0, 16.0), (2e5,), realisations=2, seed=3,
                                 pulse_widths_s=(5e-3,))


def test_extended_preset_opening_detected(extended_rows):
    """Measured over 9-16 V x 1.5-4 bar x 5/10 ms, 3 draws (docs/identification.md): full
    open +32 to +62 us late on average (the core's eddy current spreads the slope jump), worst
    73 us; motion start +330 to +770 us late (its deficit stays under the noise ~0.9 ms)."""
    for row in extended_rows:
        assert row.true_full_open_s is not None
        assert abs(row.full_open_error_s) <= 80e-6, row
        assert row.full_open_error_spread_s <= 100e-6, row
        assert 0.0 <= row.motion_error_s <= 900e-6, row


def test_the_current_cannot_show_the_full_close(noisy_rows, extended_rows):
    """After a full opening the drive has taken the current to zero before the plunger seats."""
    for row in noisy_rows + extended_rows:
        assert row.true_full_close_s is not None, row
        assert row.current_at_full_close_a == 0.0, row
