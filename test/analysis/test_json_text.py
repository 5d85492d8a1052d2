"""``indented_json`` is ``json.dumps(value, indent=2)`` byte for byte (``simulate --json``'s
text), on the summary of a train and on the shapes the fast path must not mistake."""

import json

import pytest

from injector_sim.analysis.json_text import indented_json
from injector_sim.analysis.simulate import pulse_train, simulate
from injector_sim.model.params import InjectorParams

SHAPES = [
    1, -0.0, 1e-300, float('nan'), float('inf'), None, True, 'a\nb "c" {d}, [e]', 'é',
    [], {}, (), [[]], [{}], {'a': []}, {'a': {}},
    [1, [2, []], {'a': {}}], (1, (2,)),
    {'a': [1, 2], 'b': {'c': None, 'd': [True, 'x']}},
    {1: 'x', 'y': [1], None: {2.5: 'z'}},
    {'outer': {3: [1, {'k': []}]}},
    [{'warnings': ['one', 'two'], 'v': 1.0}, {'warnings': [], 'v': 2.0}],
]


@pytest.mark.parametrize('value', SHAPES, ids=range(len(SHAPES)))
def test_indented_json_is_the_standard_librarys_text(value):
    assert indented_json(value) == json.dumps(value, indent=2)


def test_a_trains_summary_with_warnings_is_the_same_text():
    # 2 ms apart: every pulse after the first starts before the plunger seated (a warning).
    summary = simulate(InjectorParams(), pulse_train(0.001, 4, 0.002),
                       sample_period_s=None).summary()
    assert any(pulse['warnings'] for pulse in summary['pulses'])
    assert indented_json(summary) == json.dumps(summary, indent=2)
