"""Behaviour pinned bit for bit: the ``simulate`` verb and a sim-time node run reproduce the
golden files in ``data/`` (made by ``python test/golden/scenarios.py``)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    'golden_scenarios', Path(__file__).with_name('scenarios.py'))
scenarios = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scenarios)
DATA, NODE_CASES, SIMULATE_CASES = scenarios.DATA, scenarios.NODE_CASES, scenarios.SIMULATE_CASES
run_node, run_simulate = scenarios.run_node, scenarios.run_simulate
without_added = scenarios.without_added


def golden(name: str) -> dict:
    return json.loads((DATA / f'{name}.json').read_text())


@pytest.mark.parametrize('name', sorted(SIMULATE_CASES))
def test_simulate_matches_golden(name, tmp_path):
    run, pinned = run_simulate(SIMULATE_CASES[name], tmp_path), golden(name)
    run['summary'] = without_added(run['summary'], pinned['summary'])
    assert run == pinned


@pytest.mark.parametrize('name', sorted(NODE_CASES))
def test_node_run_matches_golden(name):
    pytest.importorskip('rclpy')
    overrides, script = NODE_CASES[name]
    # JSON round trip: the golden files hold lists where the run returns lists of lists.
    pinned = golden(name)
    assert without_added(json.loads(json.dumps(run_node(overrides, script))), pinned) == pinned


def _without_peak_current(summary: dict) -> tuple[dict, list[float]]:
    peaks = [summary['peak_current_a'], *(p['peak_current_a'] for p in summary['pulses'])]
    rest = {k: v for k, v in summary.items() if k not in ('peak_current_a', 'pulses')}
    rest['pulses'] = [{k: v for k, v in p.items() if k != 'peak_current_a'}
                      for p in summary['pulses']]
    return rest, peaks


@pytest.mark.parametrize('name', sorted(SIMULATE_CASES))
def test_json_only_simulate_is_events_only_and_agrees(name):
    """``simulate --json`` alone samples nothing (it costs the events only), and its summary is
    the sampled run's: samples are read off the dense output and never change the integration.
    Only the peak current may differ, in the last digits: it is also taken from the samples, and
    a sample between two integration steps can read a little above both."""
    out = subprocess.run([sys.executable, '-m', 'injector_sim', 'simulate', '--json',
                          *SIMULATE_CASES[name]], check=True, capture_output=True,
                         text=True).stdout
    pinned = golden(name)['summary']
    events_only, peaks = _without_peak_current(without_added(json.loads(out), pinned))
    sampled, sampled_peaks = _without_peak_current(pinned)
    assert events_only == sampled
    assert peaks == pytest.approx(sampled_peaks, rel=1e-12, abs=0.0)
    assert all(p <= s for p, s in zip(peaks, sampled_peaks, strict=True))
