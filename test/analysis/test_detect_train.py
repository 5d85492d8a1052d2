"""simulate --detect-opening: each pulse carries the opening an ECU would detect from the coil
current next to the model's true instants."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from injector_sim.analysis.detection import detect_train
from injector_sim.analysis.simulate import pulse_train
from injector_sim.model.params import InjectorParams


def test_detected_opening_is_near_the_true_one_for_every_pulse():
    pulses = pulse_train(0.005, 3, 0.02)
    found = detect_train(InjectorParams(), pulses)
    assert len(found) == 3
    for detection in found:
        assert detection.full_open_s == pytest.approx(3.470e-3, abs=20e-6)


def test_a_pulse_that_never_reaches_the_stop_has_no_detected_full_open():
    (detection,) = detect_train(InjectorParams(), [(1e-3, 1.0e-3)])
    assert detection is None or detection.full_open_s is None


def test_simulate_json_carries_detection_next_to_the_truth():
    out = subprocess.run([sys.executable, '-m', 'injector_sim', 'simulate', '--json',
                          '--detect-opening', '--pulses', '2', '--period', '0.02'],
                         check=True, capture_output=True, text=True).stdout
    summary = json.loads(out)
    for pulse in summary['pulses']:
        assert pulse['detected_full_open_s'] == pytest.approx(pulse['full_open_s'], abs=20e-6)
        assert pulse['detected_motion_start_s'] > 0.9 * pulse['opening_delay_s']
