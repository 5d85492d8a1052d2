"""What the node's start-up imports: the node's module (what `ros2 run injector_sim node`
imports before it serves) pulls in neither the offline rooms nor their libraries, nor the
compiled automaton (events only: offline). A fresh interpreter, so that nothing else this
test run imported counts."""

from __future__ import annotations

NOT_FOR_SERVING = (
    'injector_sim.analysis', 'injector_sim.verbs', 'injector_sim.storage.bag',
    'injector_sim.model.automaton.compiled_automaton',
    'injector_sim.model.automaton.compiled_extended',
    'injector_sim.model.automaton.compiled_reports',
    'scipy.linalg', 'scipy.integrate', 'scipy.optimize', 'scipy.interpolate', 'matplotlib',
    'rosbags', 'mcap',
)
"""Module prefixes the node's module must not import: offline work (analysis, bags, the
compiled automaton) and the libraries only those use."""

LOADED = 'import json, sys; import injector_sim.ros.node; print(json.dumps(sorted(sys.modules)))'


def test_node_module_imports_nothing_it_does_not_serve_with(fresh_process_json):
    loaded = fresh_process_json(LOADED, timeout_s=300)
    assert 'injector_sim.model.automaton.stepper' in loaded  # the test sees the real import
    unwanted = sorted(name for name in loaded
                      if any(name == p or name.startswith(p + '.') for p in NOT_FOR_SERVING))
    assert unwanted == []
