"""Behaviour pinned bit for bit: the ``simulate`` verb and a sim-time node run reproduce the
golden files in ``data/`` (made by ``python test/golden/scenarios.py``)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    'golden_scenarios', Path(__file__).with_name('scenarios.py'))
scenarios = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(scenarios)
DATA, NODE_CASES, SIMULATE_CASES = scenarios.DATA, scenarios.NODE_CASES, scenarios.SIMULATE_CASES
run_node, run_simulate = scenarios.run_node, scenarios.run_simulate


def golden(name: str) -> dict:
    return json.loads((DATA / f'{name}.json').read_text())


@pytest.mark.parametrize('name', sorted(SIMULATE_CASES))
def test_simulate_matches_golden(name, tmp_path):
    assert run_simulate(SIMULATE_CASES[name], tmp_path) == golden(name)


@pytest.mark.parametrize('name', sorted(NODE_CASES))
def test_node_run_matches_golden(name):
    pytest.importorskip('rclpy')
    overrides, script = NODE_CASES[name]
    # JSON round trip: the golden files hold lists where the run returns lists of lists.
    assert json.loads(json.dumps(run_node(overrides, script))) == golden(name)
